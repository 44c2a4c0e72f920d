//! Pass `resolve/resolve` (glsl/resolve/resolve.comp): the last step of every frame, turning the
//! per-pixel sums of lens samples into the linear RGB image (alpha carries the count of
//! non-finite samples, which the engine reports and tests require to be zero), in place in the
//! tracer's accumulation buffer.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};

pub const PASS: &str = "resolve/resolve";

/// Mirrors `ResolveParams` in glsl/resolve/resolve.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ResolveParams {
    pub pixel_count: u32,
    pub sample_count: u32,
    pub _pad: [u32; 2],
}

pub fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<ResolveParams>(ctx, PASS)
}
