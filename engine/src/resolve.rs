//! Pass `resolve/resolve` (glsl/resolve/resolve.comp): the last step of every frame, turning the
//! per-pixel sums of lens samples into the linear RGB image (alpha carries the count of
//! non-finite samples, which the engine reports and tests require to be zero), in place in the
//! tracer's accumulation buffer.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "resolve/resolve";

/// Mirrors `ResolveParams` in glsl/resolve/resolve.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ResolveParams {
    /// Pixels of the frame.
    pub pixel_count: u32,
    /// Lens samples each pixel's sum is divided by.
    pub sample_count: u32,
    /// Padding to 16 bytes.
    pub _pad: [u32; 2],
}

/// The pass's pipeline.
pub fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<ResolveParams>(ctx, PASS)
}
