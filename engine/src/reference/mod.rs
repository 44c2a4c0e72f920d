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
    /// First image row of the dispatch (`Submission::rows`).
    pub row_begin: u32,
    /// One past its last row (`Submission::rows`): a band's last workgroups reach past it, into
    /// rows the next band traces.
    pub row_end: u32,
    /// Specular interactions a path may take (`RenderSettings::bounces`).
    pub bounces: u32,
}

/// Ray-triangle tests (and node visits) one submission may be expected to cost: about what
/// `RenderSettings::rays_per_submission` (2^20) rays cost in a scene of 256 expected tests per
/// ray, several times the bundled scenes' (which therefore split as before). A scene whose rays
/// cost more (a stack of thousands of overlapping triangles makes every ray test them all) gets
/// fewer rays per submission, down to bands of image rows, so that no submission runs long
/// enough to reach the fence timeout or a driver watchdog.
pub const TESTS_PER_SUBMISSION: f64 = (1u64 << 28) as f64;

/// Loop iterations one invocation of the trace may be expected to run, at most, in one dispatch:
/// a quarter of what lavapipe allows. llvmpipe (gallivm) counts the iterations of every loop of
/// a shader invocation against one shared limit, 65535 (`LP_MAX_TGSI_LOOP_ITERATIONS`), and
/// past it breaks out of every loop: the invocation's later samples are silently lost (found as
/// workgroup-sized blocks of too-dark pixels in glass with deep paths). A lens sample costs about
/// `cost_per_ray` iterations (the BVH's expected tests per ray times the rays a sample may
/// send); the quarter leaves room for a SIMD group's slowest lane, which every loop waits for.
pub const LOOP_ITERATIONS_PER_DISPATCH: f64 = 2048.0;

/// One submission of the reference trace: samples [begin, end) of rows [row_begin, row_end).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Submission {
    pub samples: (u32, u32),
    pub rows: (u32, u32),
}

/// The submissions of a frame of `width` x `height` pixels and `samples` lens samples, each of
/// at most `max_rays` rays and `TESTS_PER_SUBMISSION / cost_per_ray` rays (`cost_per_ray`: the
/// BVH's expected tests per ray, `Bvh::expected_cost`, times the rays a lens sample may send).
/// Every pixel gets its samples in order (bands of rows within one sample), so that the image is
/// the same bits however the frame is split. No submission gives a pixel more samples than
/// `LOOP_ITERATIONS_PER_DISPATCH / cost_per_ray` (at least one).
pub fn submissions(samples: u32, width: u32, height: u32, max_rays: u64, cost_per_ray: f64) -> Vec<Submission> {
    let pixels = width as u64 * height as u64;
    let by_cost = (TESTS_PER_SUBMISSION / cost_per_ray.max(1.0)).max(1.0) as u64;
    let rays = max_rays.min(by_cost).max(1);
    if rays >= pixels {
        let per_pixel = (LOOP_ITERATIONS_PER_DISPATCH / cost_per_ray.max(1.0)).max(1.0) as u64;
        let rays = rays.min(per_pixel.saturating_mul(pixels));
        return chunks(samples, pixels, rays).into_iter().map(|s| Submission { samples: s, rows: (0, height) }).collect();
    }
    let rows = (rays / width.max(1) as u64).clamp(1, height as u64) as u32;
    let mut out = Vec::new();
    for s in 0..samples {
        for r in (0..height).step_by(rows as usize) {
            out.push(Submission { samples: (s, s + 1), rows: (r, (r + rows).min(height)) });
        }
    }
    out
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
    fn costly_rays_split_into_bands_of_rows_in_sample_order() {
        // Cheap rays: whole frames of samples, as `chunks`.
        let s = submissions(16, 100, 50, 1 << 20, 30.0);
        assert_eq!(s, vec![Submission { samples: (0, 16), rows: (0, 50) }]);
        // Rays costing 2^20 tests each: 256 rays a submission, 2 rows of 100 pixels.
        let s = submissions(3, 100, 5, 1 << 20, (1u64 << 20) as f64);
        assert_eq!(s.len(), 3 * 3);
        assert_eq!(s[0], Submission { samples: (0, 1), rows: (0, 2) });
        assert_eq!(s[2], Submission { samples: (0, 1), rows: (4, 5) });
        assert_eq!(s[3], Submission { samples: (1, 2), rows: (0, 2) });
        // At worst one row a submission.
        let s = submissions(1, 100, 5, 1 << 20, 1e30);
        assert_eq!(s.len(), 5);
    }

    #[test]
    fn no_submission_runs_past_the_loop_budget() {
        // 100 x 100 pixels, 1024 samples, samples of a quarter of the budget: 4 a submission.
        let s = submissions(1024, 100, 100, 1 << 30, LOOP_ITERATIONS_PER_DISPATCH / 4.0);
        assert!(s.iter().all(|s| s.samples.1 - s.samples.0 <= 4), "{:?}", &s[..2]);
        assert_eq!(s.len(), 256);
        // Rays too costly for one sample still get one a submission.
        assert!(submissions(4, 10, 10, 1 << 20, 1e6).iter().all(|s| s.samples.1 - s.samples.0 == 1));
    }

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
