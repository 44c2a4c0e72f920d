//! Adaptive bucket depth peeling (Liu et al. 2009): passes `primary/peel_histogram`,
//! `primary/peel_histogram_small`, `primary/peel_buckets` and `primary/peel_buckets_small`
//! (glsl/primary/).
//!
//! Place in the frame: after the raster's binning, before the N-buffers. Two geometry passes, each
//! a raster with its own fragment operation (glsl/primary/peel_fragment.glsl): the first builds an
//! occupancy histogram of depth subintervals per pixel (atomic OR); the second sends each fragment
//! to the bucket of its subinterval's rank among the occupied ones, with a 64-bit atomicMin of
//! (depth bits, triangle id). Buckets are the layer texels, occupied first by construction. Each geometry pass is two dispatches: the per-bin raster for
//! the triangles of more than a few pixels (raster_bins.glsl), and one invocation per small
//! triangle over its own bounds (raster_small.glsl), which finds the same fragments at a fraction
//! of the cost (a bin's workgroup tests each of its records at all its 256 pixels).
//!
//! The subintervals cut each 16x16 bin's depth range, known before pass 1 from the setup (the
//! depth of every triangle's plane at the bin's corners, clamped to its vertices): so the range
//! and the histogram are built in the same pass, and the two passes are all the geometry work.
//! They are equal runs of float bit patterns, uniform in log depth to within a factor of two.

use crate::error::Result;
use crate::vk::{ComputePipeline, Context, PipelineVariants};

/// Pass 1 of the peeling (the occupancy histogram) over the binned records.
pub const HISTOGRAM_PASS: &str = "primary/peel_histogram";
/// Pass 1 over the small records, each drawn over its own bounds.
pub const HISTOGRAM_SMALL_PASS: &str = "primary/peel_histogram_small";
/// Pass 2 of the peeling (the layers, by histogram bucket) over the binned records.
pub const BUCKETS_PASS: &str = "primary/peel_buckets";
/// Pass 2 over the small records.
pub const BUCKETS_SMALL_PASS: &str = "primary/peel_buckets_small";

/// Most layers a pixel can keep (`MAX_LAYERS` in glsl/common/layers.glsl).
pub const MAX_LAYERS: u32 = 16;
/// Bytes of one layer texel: depth bits << 32 | triangle id.
pub const TEXEL_BYTES: u64 = 8;
/// The value of an empty layer texel ("no surface").
pub const EMPTY_TEXEL: u64 = u64::MAX;

/// The peeling's pipelines, each built per variant on first use.
pub(crate) struct PeelPasses {
    /// Pass 1 by bins and for small triangles, without and with the debug buffers
    /// (`LayerSettings::debug_buffers`, `PEEL_DEBUG` in glsl/primary/peel_common.glsl).
    histogram: PipelineVariants<bool>,
    histogram_small: PipelineVariants<bool>,
    /// Pass 2, without and with the conservative depth ranges of a pyramid (`PEEL_RANGES`),
    /// gathered into a paired pyramid's level 0 (`PEEL_PAIRED`): key (ranges, paired).
    buckets: PipelineVariants<(bool, bool)>,
    buckets_small: PipelineVariants<(bool, bool)>,
}

/// A geometry pass's pipeline with its specialization constants 0 (`PEEL_DEBUG`), 1
/// (`PEEL_RANGES`) and 2 (`PEEL_PAIRED`).
fn geometry_pipeline(ctx: &Context, name: &str, debug: bool, ranges: bool, paired: bool) -> Result<ComputePipeline> {
    ComputePipeline::new_specialized::<()>(ctx, name, &[debug as u32, ranges as u32, paired as u32])
}

impl PeelPasses {
    /// The passes; pipelines for the debug buffers and the conservative ranges are built on
    /// first use (`ensure`).
    pub fn new() -> Self {
        PeelPasses {
            histogram: PipelineVariants::new(|c, d| geometry_pipeline(c, HISTOGRAM_PASS, d, false, false)),
            histogram_small: PipelineVariants::new(|c, d| geometry_pipeline(c, HISTOGRAM_SMALL_PASS, d, false, false)),
            buckets: PipelineVariants::new(|c, (r, s)| geometry_pipeline(c, BUCKETS_PASS, false, r, s)),
            buckets_small: PipelineVariants::new(|c, (r, s)| geometry_pipeline(c, BUCKETS_SMALL_PASS, false, r, s)),
        }
    }

    /// Builds the pipelines of a build with (`debug`) or without the debug buffers, with
    /// (`ranges`) or without the conservative ranges, gathered into a paired pyramid (`paired`)
    /// or not, if missing.
    pub fn ensure(&mut self, ctx: &Context, debug: bool, ranges: bool, paired: bool) -> Result<()> {
        self.histogram.ensure(ctx, debug)?;
        self.histogram_small.ensure(ctx, debug)?;
        self.buckets.ensure(ctx, (ranges, paired))?;
        self.buckets_small.ensure(ctx, (ranges, paired))
    }

    /// Pass 1 by bins, after `ensure`.
    pub fn histogram(&self, debug: bool) -> &ComputePipeline {
        self.histogram.get(debug).expect("ensured before recording")
    }

    /// Pass 1 for small triangles, after `ensure`.
    pub fn histogram_small(&self, debug: bool) -> &ComputePipeline {
        self.histogram_small.get(debug).expect("ensured before recording")
    }

    /// Pass 2 by bins, after `ensure`.
    pub fn buckets(&self, ranges: bool, paired: bool) -> &ComputePipeline {
        self.buckets.get((ranges, paired)).expect("ensured before recording")
    }

    /// Pass 2 for small triangles, after `ensure`.
    pub fn buckets_small(&self, ranges: bool, paired: bool) -> &ComputePipeline {
        self.buckets_small.get((ranges, paired)).expect("ensured before recording")
    }
}

impl Default for PeelPasses {
    fn default() -> Self {
        Self::new()
    }
}

/// Words of 32 occupancy bits per pixel for `subintervals` subintervals.
pub fn histogram_words(subintervals: u32) -> u32 {
    subintervals.div_ceil(32)
}

/// A layer texel's depth, or `None` for an empty one.
pub fn texel_depth(t: u64) -> Option<f32> {
    (t != EMPTY_TEXEL).then(|| f32::from_bits((t >> 32) as u32))
}

/// Bit of a cluster image's texel that marks a specular surface's (`SPECULAR_TAG` in
/// glsl/common/layers.glsl), beside the triangle id.
pub const SPECULAR_TAG: u32 = 1 << 31;

/// The bits of a texel's triangle id (`TRIANGLE_MASK` in glsl/common/layers.glsl): above them,
/// six bits of the texel's depth extent, then `SPECULAR_TAG`.
pub const TRIANGLE_MASK: u32 = (1 << 25) - 1;
const _: () = assert!(crate::scene::mesh::MAX_TRIANGLES <= TRIANGLE_MASK as usize + 1, "a texel's triangle id must fit its bits");

/// A layer texel's triangle id (BVH order), or `None` for an empty one.
pub fn texel_triangle(t: u64) -> Option<u32> {
    (t != EMPTY_TEXEL).then_some(t as u32 & TRIANGLE_MASK)
}

/// Whether a cluster image's texel is a specular surface's (mirror, refractor).
pub fn texel_is_specular(t: u64) -> bool {
    t != EMPTY_TEXEL && t as u32 & SPECULAR_TAG != 0
}

/// The texel of a surface at `depth` (positive) from triangle `tri`.
pub fn texel(depth: f32, tri: u32) -> u64 {
    ((depth.to_bits() as u64) << 32) | tri as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texel_bits_match_glsl() {
        // The texel's layout, written in glsl/common/layers.glsl: the tag, then the extent's six
        // bits right above the triangle id's.
        let src = include_str!("../../../glsl/common/layers.glsl");
        assert!(src.contains(&format!("#define SPECULAR_TAG {SPECULAR_TAG:#010x}u")));
        assert!(src.contains(&format!("#define TRIANGLE_MASK {TRIANGLE_MASK:#010x}u")));
        assert!(src.contains(&format!("#define EXTENT_SHIFT {}u", TRIANGLE_MASK.count_ones())));
        assert_eq!(SPECULAR_TAG >> (TRIANGLE_MASK.count_ones() + 6), 1, "six bits of extent between the id and the tag");
    }
}
