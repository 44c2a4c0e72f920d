//! The reference tracer: pass `reference/trace` (glsl/reference/trace.comp).
//!
//! Place in the frame: it replaces the whole image-space frame when `Tracer::Reference` is
//! chosen. It traces the same lens samples as the layered tracer against the BVH of
//! `gpu_scene`, split into submissions of at most `rays_per_submission` rays so that no single
//! dispatch runs for seconds; `resolve` then divides by the sample count.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::submissions::{Limits, LOOP_ITERATIONS_PER_DISPATCH};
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

/// The bounds of the reference trace's submissions (`submissions::submissions`): at most
/// `max_rays` rays and `TESTS_PER_SUBMISSION / cost_per_ray` rays (`cost_per_ray`: the BVH's
/// expected tests per ray, `Bvh::expected_cost`, times the rays a lens sample may send), and no
/// more than `LOOP_ITERATIONS_PER_DISPATCH / cost_per_ray` samples a pixel (at least one).
pub fn limits(max_rays: u64, cost_per_ray: f64) -> Limits {
    let cost = cost_per_ray.max(1.0);
    let by_cost = (TESTS_PER_SUBMISSION / cost).max(1.0) as u64;
    let per_pixel = (LOOP_ITERATIONS_PER_DISPATCH / cost).clamp(1.0, u32::MAX as f64) as u32;
    Limits { rays: max_rays.min(by_cost).max(1), samples_per_pixel: per_pixel, row_align: 1 }
}

pub fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<TraceParams>(ctx, PASS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::submissions::{submissions, Submission};

    #[test]
    fn costly_rays_split_into_bands_of_rows_in_sample_order() {
        // Cheap rays: whole frames of samples.
        let s = submissions(16, 100, 50, limits(1 << 20, 30.0));
        assert_eq!(s, vec![Submission { samples: (0, 16), rows: (0, 50) }]);
        // Rays costing 2^20 tests each: 256 rays a submission, 2 rows of 100 pixels.
        let s = submissions(3, 100, 5, limits(1 << 20, (1u64 << 20) as f64));
        assert_eq!(s.len(), 3 * 3);
        assert_eq!(s[0], Submission { samples: (0, 1), rows: (0, 2) });
        assert_eq!(s[2], Submission { samples: (0, 1), rows: (4, 5) });
        assert_eq!(s[3], Submission { samples: (1, 2), rows: (0, 2) });
        // At worst one row a submission.
        assert_eq!(submissions(1, 100, 5, limits(1 << 20, 1e30)).len(), 5);
    }

    #[test]
    fn no_submission_runs_past_the_loop_budget() {
        // 100 x 100 pixels, 1024 samples, samples of a quarter of the budget: 4 a submission.
        let s = submissions(1024, 100, 100, limits(1 << 30, LOOP_ITERATIONS_PER_DISPATCH / 4.0));
        assert!(s.iter().all(|s| s.samples.1 - s.samples.0 <= 4), "{:?}", &s[..2]);
        assert_eq!(s.len(), 256);
        // Rays too costly for one sample still get one a submission.
        assert!(submissions(4, 10, 10, limits(1 << 20, 1e6)).iter().all(|s| s.samples.1 - s.samples.0 == 1));
    }
}
