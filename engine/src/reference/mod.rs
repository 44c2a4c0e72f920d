//! The reference tracer: pass `reference/trace` (glsl/reference/trace.comp).
//!
//! Place in the frame: it replaces the whole image-space frame when `Tracer::Reference` is
//! chosen. It traces the same lens samples as the layered tracer against the BVH of
//! `gpu_scene`, split into submissions of at most `rays_per_submission` rays so that no single
//! dispatch runs for seconds; `resolve` then divides by the sample count.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};

pub const PASS: &str = "reference/trace";

/// Mirrors `TraceParams` (push constants) in glsl/reference/trace.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct TraceParams {
    pub sample_begin: u32,
    pub sample_end: u32,
    pub sample_count: u32,
    pub _pad: u32,
}

pub fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<TraceParams>(ctx, PASS)
}

/// Splits `samples` lens samples per pixel into chunks of at most `max_rays` rays over a frame
/// of `pixels` pixels; each chunk is [begin, end).
pub fn chunks(samples: u32, pixels: u64, max_rays: u64) -> Vec<(u32, u32)> {
    let per_chunk = (max_rays / pixels.max(1)).clamp(1, samples as u64) as u32;
    (0..samples).step_by(per_chunk as usize).map(|b| (b, (b + per_chunk).min(samples))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_every_sample_once() {
        for (samples, pixels, max) in [(100, 480_000, 1 << 20), (16, 12_288, 1 << 20), (7, 10, 3), (1, 1 << 30, 1)] {
            let c = chunks(samples, pixels, max);
            assert_eq!(c.first().unwrap().0, 0);
            assert_eq!(c.last().unwrap().1, samples);
            for w in c.windows(2) {
                assert_eq!(w[0].1, w[1].0);
            }
            assert!(c.iter().all(|(b, e)| e > b));
        }
    }
}
