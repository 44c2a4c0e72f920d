//! Pass `secondary/trace` (glsl/secondary/trace.comp): the per-cluster half of the secondary
//! stage (the paper's section 3.4, Fig. 4). Place in the frame: after the primary trace, which
//! leaves specular hits to the clusters and marks the clusters each pixel's lens rays reach (the
//! paper's extra marking pass, folded into it). Then, per cluster in turn, the cluster's layered
//! image is built into buffers reused from one cluster to the next, and `trace` re-traces the
//! marked pixels' lens rays and sends the secondary rays that the cluster owns against it. It
//! shares the primary trace's push constants (`primary::trace::LayeredTraceParams`) and binds
//! the cluster table, the cluster's layers and N-buffers, the marks and the statistics as set 2.

use crate::error::Result;
use crate::primary::trace::{lens_pipeline, LensVariant};
use crate::vk::{ComputePipeline, Context};

pub const TRACE_PASS: &str = "secondary/trace";

/// Words of `SecondaryStats` in glsl/secondary/cluster_trace.glsl: sixteen counters, then the
/// marked pixels of each of up to 64 clusters.
pub const STAT_WORDS: usize = 16 + 64;

/// `secondary/trace` for `variant` (its `marking` is unused by this pass: always false).
pub fn trace_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    lens_pipeline(ctx, TRACE_PASS, variant)
}

/// What the secondary passes counted over a frame.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SecondaryStats {
    pub rays: u64,
    pub hits: u64,
    pub misses: u64,
    /// Rays that never enter their cluster's frustum (they take the environment).
    pub outside_frustum: u64,
    /// Steps of the rays' walks: pyramid blocks visited (the hierarchical walk) or pixels.
    pub walk_steps: u64,
    /// Pixels whose layers the walks tested (each up to the cluster image's layers).
    pub pixel_tests: u64,
    /// Layer texels the tests read.
    pub texels_read: u64,
    /// Exact ray/triangle tests against the texels' triangles.
    pub triangle_tests: u64,
    /// Depth-pyramid texels read (narrowing and walks).
    pub pyramid_reads: u64,
    /// Specular hits of lens rays that no cluster owns (none exist in the frame).
    pub unowned: u64,
    /// Output pixels marked for each cluster (a pixel near a border counts for several).
    pub marked_pixels: Vec<u32>,
}

impl SecondaryStats {
    pub fn from_words(w: &[u32]) -> Self {
        SecondaryStats {
            rays: w[0] as u64,
            hits: w[1] as u64,
            misses: w[2] as u64,
            outside_frustum: w[3] as u64,
            walk_steps: w[4] as u64,
            unowned: w[5] as u64,
            pixel_tests: w[6] as u64,
            texels_read: w[7] as u64,
            triangle_tests: w[8] as u64,
            pyramid_reads: w[9] as u64,
            marked_pixels: w[16..].to_vec(),
        }
    }
}
