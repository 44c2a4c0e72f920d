//! Indirect dispatches sized on the device: pass `primary/dispatch_args`
//! (glsl/primary/dispatch_args.comp) writes the workgroup counts of a pass over a number of
//! items that an earlier pass counted (small triangles, setup records, queued rays), and
//! `Recorder::dispatch_indirect` runs it. Place in the frame: between a pass that counts and the
//! pass over what it counted.

use ash::vk;
use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context, Grid, Recorder};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "primary/dispatch_args";

/// Bytes of one `VkDispatchIndirectCommand` entry of an args buffer (x, y, z and a pad word).
pub const ENTRY_BYTES: u64 = 16;

/// Mirrors `DispatchArgsParams` (push constants) in glsl/primary/dispatch_args.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct DispatchArgsParams {
    /// Word of the counts buffer that holds the number of items.
    pub count_word: u32,
    /// Most items the dispatch covers (the capacity of what was counted into).
    pub capacity: u32,
    /// Invocations per workgroup of the pass it sizes.
    pub group_size: u32,
    /// Entry of the args buffer the command is written to.
    pub entry: u32,
    /// 0: the workgroups in one row; else rows of this many (for a pass whose workgroups may
    /// outnumber `maxComputeWorkGroupCount[0]`; it finds its index as y * row_groups + x).
    pub row_groups: u32,
}

/// The pass's pipeline.
pub(crate) fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<DispatchArgsParams>(ctx, PASS)
}

/// Records the pass that writes entry `entry` of the args buffer of `set` (bound as
/// counts, args) for `counts[count_word]` items (at most `capacity`) in workgroups of
/// `group_size`, and the barrier after it.
pub fn record(rec: &mut Recorder, pipeline: &ComputePipeline, set: vk::DescriptorSet, count_word: u32, capacity: u32, group_size: u32, entry: u32) {
    record_rows(rec, pipeline, set, count_word, capacity, group_size, entry, 0);
}

/// `record` for a grid of rows of `row_groups` workgroups (0: one row).
#[allow(clippy::too_many_arguments)]
pub fn record_rows(rec: &mut Recorder, pipeline: &ComputePipeline, set: vk::DescriptorSet, count_word: u32, capacity: u32, group_size: u32, entry: u32, row_groups: u32) {
    rec.pass(PASS, pipeline, &[set], &DispatchArgsParams { count_word, capacity, group_size, entry, row_groups }, Grid::Threads([1, 1, 1]));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader() {
        crate::assert_block_layout!("primary/dispatch_args.comp", "DispatchArgsParams", DispatchArgsParams, [count_word, capacity, group_size, entry, row_groups]);
    }
}
