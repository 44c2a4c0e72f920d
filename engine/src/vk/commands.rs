//! Recording and submitting command buffers.
//!
//! Every pass is recorded between `begin_pass` and `end_pass` (`pass` does the three steps and
//! the barrier after them for a pass of one dispatch), which put a debug label and a timestamp
//! pair around it; after the submission completes, `Commands::submit_and_wait` turns
//! the timestamps into per-pass GPU times. Barriers are synchronization2 only, through the two
//! helpers here: compute-to-compute and transfer/compute hand-offs.

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::{ComputePipeline, Context};

/// GPU time of one named pass (summed over every time it ran in a frame).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PassTiming {
    /// The pass's name (`<stage>/<pass>`).
    pub name: String,
    /// GPU time, milliseconds (NaN where the queue has no timestamps).
    pub ms: f64,
    /// How many times the pass was recorded (dispatch chunks, clusters).
    pub count: u32,
}

/// Adds `t` into `total`, merging by pass name and keeping first-seen order.
pub fn merge_timings(total: &mut Vec<PassTiming>, t: &[PassTiming]) {
    for p in t {
        match total.iter_mut().find(|q| q.name == p.name) {
            Some(q) => {
                q.ms += p.ms;
                q.count += p.count;
            }
            None => total.push(p.clone()),
        }
    }
}

const MAX_QUERIES: u32 = 256;

/// Workgroups (x, y) covering `count` invocations of `local` each, with x at most `max_x`; y
/// saturates at u32::MAX (which `dispatch` then refuses as over the limit).
pub fn linear_grid(count: u64, local: u32, max_x: u32) -> [u32; 2] {
    let groups = count.div_ceil(local.max(1) as u64).max(1);
    let x = groups.min(max_x.max(1) as u64);
    let y = groups.div_ceil(x);
    [x as u32, u32::try_from(y).unwrap_or(u32::MAX)]
}

/// How long a submission may run before `submit_and_wait` gives up on it: far past any
/// submission of the bundled scenes (each under a few seconds on lavapipe, whose frames are
/// split so that no dispatch runs long), short enough that a pathological scene on a device
/// without a watchdog (lavapipe) ends in an error instead of a silent hang.
pub const DEFAULT_FENCE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(120);

/// A command pool, one reusable command buffer, a timestamp query pool and a fence.
pub struct Commands {
    pool: vk::CommandPool,
    cb: vk::CommandBuffer,
    queries: vk::QueryPool,
    fence: vk::Fence,
    timeout: std::cell::Cell<std::time::Duration>,
    /// Set when a submission timed out: its command buffer may still be running, so neither it
    /// nor the fence may be reused.
    timed_out: std::cell::Cell<bool>,
    ctx: Context,
}

/// One command buffer being recorded.
pub struct Recorder<'a> {
    /// The context it records on.
    pub ctx: &'a Context,
    /// The command buffer being recorded.
    pub cb: vk::CommandBuffer,
    queries: vk::QueryPool,
    passes: Vec<(String, u32)>,
    open: Option<(String, u32)>,
    next_query: u32,
    /// Every pass begun, for the error of a timeout (`passes` holds only the timed ones).
    names: Vec<String>,
    /// A dispatch over the device's workgroup-count limit: refused at submission, not sent.
    over_limit: std::cell::RefCell<Option<String>>,
}

impl Commands {
    /// Creates the pool, the command buffer, the timestamp queries and the fence.
    pub fn new(ctx: &Context) -> Result<Self> {
        let d = &ctx.device;
        // Filled in as each object is made: on an early return, `Drop` destroys what exists
        // (destroying a null handle is a no-op; the command buffer goes with its pool).
        let mut c = Commands {
            pool: vk::CommandPool::null(),
            cb: vk::CommandBuffer::null(),
            queries: vk::QueryPool::null(),
            fence: vk::Fence::null(),
            timeout: std::cell::Cell::new(DEFAULT_FENCE_TIMEOUT),
            timed_out: std::cell::Cell::new(false),
            ctx: ctx.clone(),
        };
        c.pool = unsafe {
            d.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(ctx.queue_family)
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )
        }
        .vk("vkCreateCommandPool")?;
        c.cb = unsafe {
            d.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default().command_pool(c.pool).level(vk::CommandBufferLevel::PRIMARY).command_buffer_count(1),
            )
        }
        .vk("vkAllocateCommandBuffers")?[0];
        c.queries = unsafe {
            d.create_query_pool(&vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(MAX_QUERIES), None)
        }
        .vk("vkCreateQueryPool")?;
        c.fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }.vk("vkCreateFence")?;
        Ok(c)
    }

    /// How long a submission may run before it fails with `Error::Timeout`.
    pub fn set_timeout(&self, timeout: std::time::Duration) {
        self.timeout.set(timeout);
    }

    /// How long a submission may run (`set_timeout`).
    pub fn timeout(&self) -> std::time::Duration {
        self.timeout.get()
    }

    /// Begins recording the command buffer; refused after a submission timed out.
    pub fn begin<'a>(&self, ctx: &'a Context) -> Result<Recorder<'a>> {
        if self.timed_out.get() {
            return Err(Error::Usage(
                "an earlier submission timed out and may still be running: this engine cannot record more work; create a new one".into(),
            ));
        }
        unsafe {
            ctx.device.reset_command_buffer(self.cb, vk::CommandBufferResetFlags::empty()).vk("vkResetCommandBuffer")?;
            ctx.device
                .begin_command_buffer(self.cb, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT))
                .vk("vkBeginCommandBuffer")?;
            if ctx.timestamp_period_ns.is_some() {
                ctx.device.cmd_reset_query_pool(self.cb, self.queries, 0, MAX_QUERIES);
            }
        }
        Ok(Recorder {
            ctx,
            cb: self.cb,
            queries: self.queries,
            passes: Vec::new(),
            open: None,
            next_query: 0,
            names: Vec::new(),
            over_limit: std::cell::RefCell::new(None),
        })
    }

    /// Ends, submits and waits for the recording; returns the GPU time of each pass.
    pub fn submit_and_wait(&self, rec: Recorder) -> Result<Vec<PassTiming>> {
        let ctx = rec.ctx;
        assert!(rec.open.is_none(), "pass {:?} was begun and not ended", rec.open);
        unsafe {
            ctx.device.end_command_buffer(rec.cb).vk("vkEndCommandBuffer")?;
            if let Some(message) = rec.over_limit.borrow_mut().take() {
                return Err(Error::DeviceLimit(message));
            }
            let cbs = [rec.cb];
            let submit = [vk::SubmitInfo::default().command_buffers(&cbs)];
            ctx.device.queue_submit(ctx.queue, &submit, self.fence).vk("vkQueueSubmit")?;
            let timeout = self.timeout.get();
            let nanos = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
            match ctx.device.wait_for_fences(&[self.fence], true, nanos) {
                Ok(()) => {}
                Err(vk::Result::TIMEOUT) => {
                    self.timed_out.set(true);
                    ctx.abandoned.store(true, std::sync::atomic::Ordering::Relaxed);
                    let mut names = rec.names.clone();
                    names.dedup();
                    return Err(Error::Timeout { passes: names.join(", "), seconds: timeout.as_secs_f64() });
                }
                Err(result) => {
                    let _ = ctx.device.reset_fences(&[self.fence]);
                    return Err(Error::Vulkan { call: "vkWaitForFences", result });
                }
            }
            ctx.device.reset_fences(&[self.fence]).vk("vkResetFences")?;
        }
        let Some(period) = ctx.timestamp_period_ns else {
            return Ok(rec.passes.iter().map(|(n, _)| PassTiming { name: n.clone(), ms: f64::NAN, count: 1 }).collect());
        };
        let mut stamps = vec![0u64; rec.next_query as usize];
        if !stamps.is_empty() {
            unsafe {
                ctx.device.get_query_pool_results(self.queries, 0, &mut stamps, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT)
            }
            .vk("vkGetQueryPoolResults")?;
        }
        let mut out = Vec::new();
        for (name, q) in &rec.passes {
            let ticks = stamps[*q as usize + 1].wrapping_sub(stamps[*q as usize]);
            merge_timings(&mut out, &[PassTiming { name: name.clone(), ms: ticks as f64 * period * 1e-6, count: 1 }]);
        }
        Ok(out)
    }

}

impl Drop for Commands {
    fn drop(&mut self) {
        let ctx = &self.ctx;
        if ctx.is_abandoned() {
            return;
        }
        unsafe {
            ctx.device.destroy_fence(self.fence, None);
            ctx.device.destroy_query_pool(self.queries, None);
            ctx.device.destroy_command_pool(self.pool, None);
        }
    }
}

/// How many workgroups a pass dispatches (`Recorder::pass`).
pub enum Grid {
    /// Enough to cover these invocations in each dimension (`Recorder::dispatch`).
    Threads([u32; 3]),
    /// `count` invocations of a one-dimensional pass (`Recorder::dispatch_linear`).
    Linear(u64),
    /// The counts an earlier pass wrote at byte `offset` of the buffer (`Recorder::dispatch_indirect`).
    Indirect(vk::Buffer, u64),
    /// `Threads(invocations)` starting at workgroup `base` (`Recorder::dispatch_from`): the
    /// shader sees `gl_WorkGroupID` from `base`. For pipelines made with
    /// `ComputePipeline::new_with_dispatch_base`.
    From {
        /// The first workgroup's id.
        base: [u32; 3],
        /// Invocations to cover from there.
        invocations: [u32; 3],
    },
}

impl Recorder<'_> {
    /// One timed pass of one dispatch: `begin_pass(name)`, the dispatch, `end_pass`, then a
    /// `barrier`, so that the next pass sees what it wrote.
    pub fn pass<T: bytemuck::Pod>(&mut self, name: &str, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, grid: Grid) {
        self.pass_without_barrier(name, pipeline, sets, constants, grid);
        self.barrier();
    }

    /// `pass` without the barrier: for a pass whose writes the next one does not read (the two
    /// run side by side), or the last of a submission.
    pub fn pass_without_barrier<T: bytemuck::Pod>(&mut self, name: &str, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, grid: Grid) {
        self.begin_pass(name);
        match grid {
            Grid::Threads(invocations) => self.dispatch(pipeline, sets, constants, invocations),
            Grid::Linear(count) => self.dispatch_linear(pipeline, sets, constants, count),
            Grid::Indirect(args, offset) => self.dispatch_indirect(pipeline, sets, constants, args, offset),
            Grid::From { base, invocations } => self.dispatch_from(pipeline, sets, constants, base, invocations),
        }
        self.end_pass();
    }

    /// Opens a named pass: a debug label and its first timestamp.
    pub fn begin_pass(&mut self, name: &str) {
        assert!(self.open.is_none(), "pass {name} begun inside {:?}", self.open);
        if let Some(du) = &self.ctx.debug_utils {
            let cname = std::ffi::CString::new(name).unwrap_or_default();
            let label = vk::DebugUtilsLabelEXT::default().label_name(&cname);
            unsafe { du.cmd_begin_debug_utils_label(self.cb, &label) };
        }
        let mut q = u32::MAX;
        if self.ctx.timestamp_period_ns.is_some() && self.next_query + 2 <= MAX_QUERIES {
            q = self.next_query;
            self.next_query += 2;
            unsafe { self.ctx.device.cmd_write_timestamp(self.cb, vk::PipelineStageFlags::TOP_OF_PIPE, self.queries, q) };
        }
        self.open = Some((name.to_string(), q));
        self.names.push(name.to_string());
    }

    /// Closes the pass `begin_pass` opened: its second timestamp and the end of its label.
    pub fn end_pass(&mut self) {
        let (name, q) = self.open.take().expect("end_pass without begin_pass");
        if q != u32::MAX {
            unsafe { self.ctx.device.cmd_write_timestamp(self.cb, vk::PipelineStageFlags::BOTTOM_OF_PIPE, self.queries, q + 1) };
            self.passes.push((name, q));
        }
        if let Some(du) = &self.ctx.debug_utils {
            unsafe { du.cmd_end_debug_utils_label(self.cb) };
        }
    }

    /// Binds `pipeline` and its sets, pushes `constants` (checked against the declared size) and
    /// dispatches enough workgroups for `invocations` threads.
    pub fn dispatch<T: bytemuck::Pod>(&self, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, invocations: [u32; 3]) {
        self.dispatch_from(pipeline, sets, constants, [0; 3], invocations);
    }

    /// `dispatch` with workgroup ids starting at `base` (vkCmdDispatchBase): a submission that
    /// covers a band of a frame keeps the ids, and so the tiles, that the whole frame's dispatch
    /// gives its pixels. A nonzero base needs a pipeline made with
    /// `ComputePipeline::new_with_dispatch_base`.
    pub fn dispatch_from<T: bytemuck::Pod>(&self, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, base: [u32; 3], invocations: [u32; 3]) {
        assert!(base == [0; 3] || pipeline.dispatch_base, "{} is not made for a dispatch base", pipeline.name);
        let g = pipeline.groups_for(invocations);
        // A dispatch beyond maxComputeWorkGroupCount is undefined behaviour on the device: it is
        // not recorded, and the submission fails with an error naming it (every pass sizes its
        // grids within the limit; this is the net under them). With a base, the last id must be
        // within it too.
        let max = self.ctx.limits.max_compute_work_group_count;
        if (0..3).any(|i| base[i] as u64 + g[i] as u64 > max[i] as u64) {
            let pass = self.open.as_ref().map_or("?", |(n, _)| n.as_str());
            self.over_limit.borrow_mut().get_or_insert(format!(
                "pass {pass}: {} dispatches {g:?} workgroups from {base:?}, over the device's maxComputeWorkGroupCount {max:?}",
                pipeline.name
            ));
            return;
        }
        self.bind(pipeline, sets, constants);
        if base == [0; 3] {
            unsafe { self.ctx.device.cmd_dispatch(self.cb, g[0], g[1], g[2]) };
        } else {
            unsafe { self.ctx.device.cmd_dispatch_base(self.cb, base[0], base[1], base[2], g[0], g[1], g[2]) };
        }
    }

    /// Dispatches `count` invocations of a one-dimensional pass as a 2D grid of workgroups, so
    /// that a count past `maxComputeWorkGroupCount[0]` x the workgroup size (65535 x 64 on
    /// lavapipe: a 4K frame's pixels) still fits: the shader takes its index as
    /// `gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x + gl_GlobalInvocationID.x`
    /// and returns past `count`.
    pub fn dispatch_linear<T: bytemuck::Pod>(&self, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, count: u64) {
        let [gx, gy] = linear_grid(count, pipeline.local_size[0], self.ctx.limits.max_compute_work_group_count[0]);
        self.dispatch(pipeline, sets, constants, [gx.saturating_mul(pipeline.local_size[0]), gy, 1]);
    }

    /// Dispatches `pipeline` as `dispatch` does, with the workgroup counts read from `args` at
    /// byte `offset` (a `VkDispatchIndirectCommand` written by an earlier pass, `indirect`): the
    /// work a pass has is often known only on the device, and a dispatch sized for the most it
    /// could have runs, on lavapipe, the whole kernel for every idle lane.
    pub fn dispatch_indirect<T: bytemuck::Pod>(&self, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T, args: vk::Buffer, offset: u64) {
        self.bind(pipeline, sets, constants);
        unsafe { self.ctx.device.cmd_dispatch_indirect(self.cb, args, offset) };
    }

    /// Binds `pipeline` and its sets and pushes `constants`, checked against the size the
    /// shader's block declares.
    fn bind<T: bytemuck::Pod>(&self, pipeline: &ComputePipeline, sets: &[vk::DescriptorSet], constants: &T) {
        let bytes = bytemuck::bytes_of(constants);
        assert_eq!(
            bytes.len() as u32,
            pipeline.push_constant_bytes,
            "push constants of {} are {} bytes, the pipeline declares {}",
            pipeline.name,
            bytes.len(),
            pipeline.push_constant_bytes
        );
        let d = &self.ctx.device;
        unsafe {
            d.cmd_bind_pipeline(self.cb, vk::PipelineBindPoint::COMPUTE, pipeline.pipeline);
            if !sets.is_empty() {
                d.cmd_bind_descriptor_sets(self.cb, vk::PipelineBindPoint::COMPUTE, pipeline.layout, 0, sets, &[]);
            }
            if !bytes.is_empty() {
                d.cmd_push_constants(self.cb, pipeline.layout, vk::ShaderStageFlags::COMPUTE, 0, bytes);
            }
        }
    }

    /// Makes earlier compute and transfer writes visible to later compute and transfer work and
    /// to indirect dispatches.
    pub fn barrier(&self) {
        let stages = vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::TRANSFER;
        let mb = [vk::MemoryBarrier2::default()
            .src_stage_mask(stages)
            .src_access_mask(vk::AccessFlags2::SHADER_WRITE | vk::AccessFlags2::TRANSFER_WRITE)
            .dst_stage_mask(stages | vk::PipelineStageFlags2::DRAW_INDIRECT)
            .dst_access_mask(
                vk::AccessFlags2::SHADER_READ
                    | vk::AccessFlags2::SHADER_WRITE
                    | vk::AccessFlags2::TRANSFER_READ
                    | vk::AccessFlags2::TRANSFER_WRITE
                    | vk::AccessFlags2::INDIRECT_COMMAND_READ,
            )];
        self.ctx.cmd_barrier2(self.cb, &vk::DependencyInfo::default().memory_barriers(&mb));
    }

    /// Makes compute and transfer writes visible to the host after the submission completes.
    pub fn barrier_to_host(&self) {
        let mb = [vk::MemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::TRANSFER)
            .src_access_mask(vk::AccessFlags2::SHADER_WRITE | vk::AccessFlags2::TRANSFER_WRITE)
            .dst_stage_mask(vk::PipelineStageFlags2::HOST)
            .dst_access_mask(vk::AccessFlags2::HOST_READ)];
        self.ctx.cmd_barrier2(self.cb, &vk::DependencyInfo::default().memory_barriers(&mb));
    }

    /// Copies `bytes` from byte `src_offset` of `src` to byte `dst_offset` of `dst`.
    pub fn copy_buffer(&self, src: vk::Buffer, src_offset: u64, dst: vk::Buffer, dst_offset: u64, bytes: u64) {
        let region = [vk::BufferCopy { src_offset, dst_offset, size: bytes }];
        unsafe { self.ctx.device.cmd_copy_buffer(self.cb, src, dst, &region) };
    }

    /// Fills the whole of `buffer` with the word `value`.
    pub fn fill(&self, buffer: vk::Buffer, value: u32) {
        unsafe { self.ctx.device.cmd_fill_buffer(self.cb, buffer, 0, vk::WHOLE_SIZE, value) };
    }

    /// Writes `data` (at most 65536 bytes, a multiple of 4) at `offset` of `buffer`.
    pub fn update(&self, buffer: vk::Buffer, offset: u64, data: &[u8]) {
        unsafe { self.ctx.device.cmd_update_buffer(self.cb, buffer, offset, data) };
    }

    /// Fills `size` bytes at `offset` (both multiples of 4) with `value`.
    pub fn fill_range(&self, buffer: vk::Buffer, offset: u64, size: u64, value: u32) {
        unsafe { self.ctx.device.cmd_fill_buffer(self.cb, buffer, offset, size, value) };
    }
}

#[cfg(test)]
mod tests {
    use super::linear_grid;

    #[test]
    fn linear_grids_stay_within_the_limit_and_cover_the_count() {
        for (count, local, max) in [(0u64, 64u32, 65535u32), (1, 64, 65535), (3840 * 2160, 64, 65535), (u32::MAX as u64 * 3, 64, 65535), (100, 64, 1)] {
            let [x, y] = linear_grid(count, local, max);
            assert!(x >= 1 && x <= max, "{count}: {x}");
            assert!(x as u64 * y as u64 * local as u64 >= count, "{count}: {x} x {y} groups of {local}");
            // No whole row of groups to spare.
            assert!((x as u64 * (y as u64 - 1)) * (local as u64) < count.max(1), "{count}: {x} x {y}");
        }
    }
}
