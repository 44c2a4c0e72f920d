//! Passes `secondary/marked_pixels`, `secondary/spawn`, `secondary/trace` and
//! `secondary/gather` (glsl/secondary/): the per-cluster half of the secondary stage (the
//! paper's section 3.4, Fig. 4). Place in the frame: after the primary trace, which leaves
//! specular hits to the clusters, marks the clusters each pixel's lens rays reach (the paper's
//! extra marking pass, folded into it) and keeps its tiles' footprint bounds. Then, per cluster
//! in turn, once its layered image is built: `marked_pixels` lists the pixels marked for it, and
//! ray batches follow, each over a range of those pixels and of the lens samples: `spawn`
//! re-traces the lens rays and queues the secondary rays the cluster owns, `trace` traces the
//! queue (every lane busy), `gather` adds each pixel's results in sample order. The clusters
//! without an image run the same passes once, as a group (`ClusterTraceParams::group`), with
//! `trace` built to traverse the BVH (`LensVariant::bvh_rays`). The passes share
//! their push constants (`ClusterTraceParams`: the lens rays' and the cluster's) and set 2
//! (glsl/secondary/cluster_trace.glsl).

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::primary::trace::{LayeredTraceParams, LensVariant};
use crate::vk::{ComputePipeline, Context};

/// Mirrors the push constants of glsl/secondary/cluster_trace.glsl: the lens rays'
/// (`LayeredTraceParams`, which they re-trace), then the cluster's (`LENS_PARAMS_MORE`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ClusterTraceParams {
    /// The lens rays' parameters, which the secondary passes re-trace (`LayeredTraceParams`).
    pub lens: LayeredTraceParams,
    /// The cluster in turn, of `cluster_count`.
    pub cluster: u32,
    /// Clusters in the table.
    pub cluster_count: u32,
    /// Its layered image: layers a pixel, depth-pyramid levels, side.
    pub cluster_layers: u32,
    /// Depth-pyramid levels of the cluster's image.
    pub cluster_levels: u32,
    /// Side of the cluster's square image, pixels.
    pub cluster_size: u32,
    /// The batch's range of the cluster's marked pixels.
    pub marked_begin: u32,
    /// One past the batch's last marked pixel.
    pub marked_end: u32,
    /// Rays a batch holds at most (`SecondarySettings::ray_batch`).
    pub ray_capacity: u32,
    /// Footprint narrowing iterations of a secondary ray (`SecondarySettings::narrowing_iterations`).
    pub cluster_narrowing: u32,
    /// Specular interactions the traced rays have taken: 1 for the first bounce's
    /// (secondary/trace), k for bounce k's (secondary/bounce_trace).
    pub bounce: u32,
    /// `RenderSettings::bounces`: a specular hit of a ray of bounce `bounces` takes the
    /// environment.
    pub bounces: u32,
    /// Rays the next bounce's queue holds (set 2, binding 9).
    pub next_capacity: u32,
    /// The clusters a batch of the BVH's serves at once, bit c for cluster c (words 0 and 1:
    /// clusters 0-31, 32-63); 0 and 0: the batch serves `cluster` alone.
    pub group: [u32; 2],
}

/// Rays a batch of `capacity` lists for the BVH at most (`OUTSIDE_CAPACITY` in
/// glsl/secondary/cluster_trace.glsl): with `paired` (`LensVariant::fresnel_paired`) the
/// refractors' reflected rays, at most half the batch's slots, then a sixteenth of the batch
/// for the rays outside the cluster's frustum; past it they take the environment.
pub fn outside_capacity(capacity: u32, paired: bool) -> u32 {
    (if paired { capacity >> 1 } else { 0 } + (capacity >> 4)).max(1)
}

/// Bindings of set 2 of the secondary passes: the marks' four (glsl/common/marks.glsl), then the
/// cluster image's layers and pyramid, the marked-pixel list, the ray queue and the results,
/// then the later bounces' three (the next bounce's queue, their sums, a bounce's ray origins),
/// then the batch's rays that start outside the cluster's frustum.
pub const SET2_BINDINGS: usize = 13;

fn pipeline(ctx: &Context, name: &str, variant: LensVariant) -> Result<ComputePipeline> {
    ComputePipeline::new_specialized::<ClusterTraceParams>(ctx, name, &variant.constants())
}

/// Pass that lists the pixels marked for the cluster in turn.
pub const MARKED_PASS: &str = "secondary/marked_pixels";
/// Pass that re-traces the batch's lens rays and queues the secondary rays the cluster owns.
pub const SPAWN_PASS: &str = "secondary/spawn";
/// Pass that walks the queued rays over the cluster's layered image.
pub const TRACE_PASS: &str = "secondary/trace";
/// `secondary/trace` built with `BVH_RAYS` (the same glsl/secondary/trace.comp), timed apart: a
/// batch's rays against the scene's BVH, those of the clusters without images and those an
/// image's batch lists (outside its frustum, and glass's reflected rays in the Fresnel mode).
pub const BVH_TRACE_PASS: &str = "secondary/bvh/trace";
/// Pass that adds each ray's weighted radiance into the accumulation, in sample order.
pub const GATHER_PASS: &str = "secondary/gather";

/// Bytes of one queued secondary ray (`QueuedRay`: three vec4).
pub const QUEUED_RAY_BYTES: u64 = 48;
/// Bytes of the queue's header (the count, padded to 16 bytes).
pub const QUEUE_HEADER_BYTES: u64 = 16;
/// Bytes of one ray's result slot (a vec4).
pub const RESULT_BYTES: u64 = 16;

/// Sizes of a ray batch's five buffers (engine/src/secondary/frame.rs, `allocate_batch`, in
/// this order): the list of up to `most` marked pixels, the queue and results of `capacity`
/// rays, the list for the BVH (`outside_capacity`), the trace's indirect dispatch.
pub fn batch_buffer_bytes(capacity: u32, most: u32, paired: bool) -> [u64; 5] {
    let c = u64::from(capacity);
    [
        (u64::from(most) + 1) * 4,
        QUEUE_HEADER_BYTES + c * QUEUED_RAY_BYTES,
        c * RESULT_BYTES,
        QUEUE_HEADER_BYTES + u64::from(outside_capacity(capacity, paired)) * QUEUED_RAY_BYTES,
        2 * crate::vk::indirect::ENTRY_BYTES,
    ]
}

/// Device bytes of a ray batch's buffers: `batch_buffer_bytes`, each at least 16 bytes, as
/// `Memory::create_buffer` makes them.
pub fn batch_bytes(capacity: u32, most: u32, paired: bool) -> u64 {
    batch_buffer_bytes(capacity, most, paired).iter().map(|&b| b.max(16)).sum()
}

/// The most rays one batch may hold, grown or not (`SecondarySettings::ray_batch` has the same
/// bound).
pub const MAX_BATCH_RAYS: u32 = 1 << 21;

/// The rays each batch of a cluster holds: `floor` (`SecondarySettings::ray_batch`), or more
/// where `room` bytes, memory the frame has already held beyond what it holds now, take more (a
/// cluster image's build frees its buffers before its batches come): fewer, larger batches,
/// fewer dispatches, without raising the frame's peak. Never more than `slots`, the result slots
/// the cluster's rays can fill, nor `MAX_BATCH_RAYS`.
pub fn grown_capacity(floor: u32, room: u64, slots: u64, most: u32, paired: bool) -> u32 {
    let most_useful = slots.min(u64::from(MAX_BATCH_RAYS)) as u32;
    if most_useful <= floor || batch_bytes(floor, most, paired) >= room {
        return floor;
    }
    // The largest capacity whose buffers fit in `room` (batch_bytes grows with it).
    let (mut fits, mut over) = (floor, most_useful + 1);
    while over - fits > 1 {
        let mid = fits + (over - fits) / 2;
        if batch_bytes(mid, most, paired) <= room {
            fits = mid;
        } else {
            over = mid;
        }
    }
    fits
}

/// The four passes' pipelines for `variant` (its `marking` is unused by them: always false).
pub(crate) fn marked_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, MARKED_PASS, variant)
}

/// Pass that lists a later bounce's rays of the cluster in turn.
pub const BOUNCE_SELECT_PASS: &str = "secondary/bounce_select";
/// Pass that traces a later bounce's listed rays over the cluster's layered image.
pub const BOUNCE_TRACE_PASS: &str = "secondary/bounce_trace";
/// Pass that adds the later bounces' sums into the accumulation.
pub const BOUNCE_RESOLVE_PASS: &str = "secondary/bounce_resolve";

/// `secondary/bounce_select`'s pipeline for `variant`.
pub(crate) fn bounce_select_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, BOUNCE_SELECT_PASS, variant)
}

/// `secondary/bounce_trace`'s pipeline for `variant`.
pub(crate) fn bounce_trace_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, BOUNCE_TRACE_PASS, variant)
}

/// `secondary/bounce_resolve`'s pipeline for `variant`.
pub(crate) fn bounce_resolve_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, BOUNCE_RESOLVE_PASS, variant)
}

/// `secondary/spawn`'s pipeline for `variant`.
pub(crate) fn spawn_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, SPAWN_PASS, variant)
}

/// `secondary/trace`'s pipeline for `variant`.
pub(crate) fn trace_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, TRACE_PASS, variant)
}

/// `secondary/gather`'s pipeline for `variant`.
pub(crate) fn gather_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    pipeline(ctx, GATHER_PASS, variant)
}

/// One ray batch: marked pixels [pixels.0, pixels.1) of the cluster's list, lens samples
/// [samples.0, samples.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Batch {
    /// Range of the cluster's marked pixels, [begin, end).
    pub pixels: (u32, u32),
    /// Range of lens samples, [begin, end).
    pub samples: (u32, u32),
}

/// Lens samples a batch gives each of its pixels where the pixels are more than the batch can
/// take at once: a pixel's re-traced lens rays share their layer texels and footprint bounds
/// while they are in the cache (a batch of one sample for each of 65536 pixels streams the
/// camera's layers once a sample).
pub const BATCH_SAMPLES: u32 = 32;

/// `ClusterTraceParams::group` of `clusters` (each below `MAX_CLUSTERS`): bit c for cluster c.
pub fn cluster_mask(clusters: impl IntoIterator<Item = usize>) -> [u32; 2] {
    let mut mask = [0u32; 2];
    for c in clusters {
        mask[c / 32] |= 1 << (c % 32);
    }
    mask
}

/// The batches of a cluster with `marked` pixels, `samples` lens samples and `rays` secondary
/// rays a sample at most (2 with Fresnel glass): each holds at most `capacity` result slots and
/// `max_lens_rays` lens rays; every pixel's samples come in order, each exactly once.
pub fn batches(marked: u32, samples: u32, rays: u32, capacity: u32, max_lens_rays: u64) -> Vec<Batch> {
    // At most BATCH_SAMPLES a pixel, in chunks as even as that allows (36: two of 18).
    let per_pixel = crate::submissions::even_chunk(samples, BATCH_SAMPLES);
    let pixels = marked.min((capacity / (rays.max(1) * per_pixel)).max(1)).max(1);
    let chunk = ((capacity / (pixels * rays.max(1))) as u64).min(max_lens_rays / pixels as u64).clamp(1, samples.max(1) as u64) as u32;
    let mut out = Vec::new();
    for p0 in (0..marked).step_by(pixels as usize) {
        for s0 in (0..samples).step_by(chunk as usize) {
            out.push(Batch { pixels: (p0, (p0 + pixels).min(marked)), samples: (s0, (s0 + chunk).min(samples)) });
        }
    }
    out
}

/// Words of `SecondaryStats` in glsl/secondary/cluster_trace.glsl: sixteen counters, then the
/// marked pixels of each of up to 64 clusters.
pub const STAT_WORDS: usize = 16 + 64;

/// What the secondary passes counted over a frame.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SecondaryStats {
    /// Secondary rays traced.
    pub rays: u64,
    /// Rays that found a surface (in their cluster's image, or against the BVH).
    pub hits: u64,
    /// Rays that found none (they take the environment).
    pub misses: u64,
    /// Rays that meet no part of their cluster's frustum, whose hit its image cannot hold: the
    /// first bounce's are traced against the BVH instead (and counted there as rays, hits or
    /// misses, and BVH rays); a later bounce's take the environment.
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
    /// Secondary rays traced against the scene's BVH, not a cluster image (those of the
    /// clusters below `SecondarySettings::image_ray_ratio`, and those outside their cluster's
    /// frustum).
    pub bvh_rays: u64,
    /// Later bounces' radiance that was not finite (dropped).
    pub nonfinite_bounces: u64,
    /// Secondary rays the primary trace's specular hits send (the first bounce's).
    pub first_bounce_rays: u64,
    /// Output pixels marked for each cluster (a pixel near a border counts for several).
    pub marked_pixels: Vec<u32>,
}

impl SecondaryStats {
    /// Decodes the passes' `STAT_WORDS` counters as read back.
    pub fn from_words(w: &[u32]) -> Self {
        SecondaryStats {
            rays: w[0] as u64,
            hits: w[1] as u64,
            misses: w[2] as u64,
            outside_frustum: w[3] as u64,
            walk_steps: w[4] as u64,
            bvh_rays: w[5] as u64,
            pixel_tests: w[6] as u64,
            texels_read: w[7] as u64,
            triangle_tests: w[8] as u64,
            pyramid_reads: w[9] as u64,
            nonfinite_bounces: w[10] as u64,
            first_bounce_rays: w[11] as u64,
            marked_pixels: w[16..].to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grown_batch_fits_its_room_and_serves_no_more_slots_than_its_rays() {
        let floor = 1 << 16;
        for paired in [false, true] {
            let base = batch_bytes(floor, 5000, paired);
            // No room beyond the floor's own buffers: the floor.
            assert_eq!(grown_capacity(floor, base, 1 << 30, 5000, paired), floor);
            assert_eq!(grown_capacity(floor, 0, 1 << 30, 5000, paired), floor);
            // Room for more: the largest capacity that fits, and one more ray would not.
            let room = base + 6 * 1024 * 1024;
            let c = grown_capacity(floor, room, 1 << 30, 5000, paired);
            assert!(c > floor, "{c}");
            assert!(batch_bytes(c, 5000, paired) <= room);
            assert!(batch_bytes(c + 1, 5000, paired) > room);
            // Never past the slots the rays can fill, nor the bound.
            assert_eq!(grown_capacity(floor, room, u64::from(floor) + 1000, 5000, paired), floor + 1000);
            assert_eq!(grown_capacity(floor, room, 100, 5000, paired), floor);
            assert_eq!(grown_capacity(floor, u64::MAX, u64::MAX, 5000, paired), MAX_BATCH_RAYS);
        }
        // The Fresnel mode's list for the BVH takes more of the room.
        let room = batch_bytes(floor, 0, false) + (8 << 20);
        assert!(grown_capacity(floor, room, 1 << 30, 0, true) < grown_capacity(floor, room, 1 << 30, 0, false));
    }

    #[test]
    fn batches_cover_every_pixel_and_sample_once_within_the_capacity() {
        for (marked, samples, rays, capacity, max) in [(2000, 100, 1, 65536, 1 << 20), (46_000, 100, 2, 65536, 1 << 20), (1, 1, 1, 4, 1), (70_000, 16, 2, 65536, 1000), (5, 7, 2, 3, 1 << 20)] {
            let b = batches(marked, samples, rays, capacity, max);
            let mut seen = vec![0u32; (marked * samples) as usize];
            for x in &b {
                let (p, s) = (x.pixels.1 - x.pixels.0, x.samples.1 - x.samples.0);
                assert!(p >= 1 && s >= 1);
                assert!(p * s * rays <= capacity.max(rays), "{x:?} over {capacity}");
                for i in x.pixels.0..x.pixels.1 {
                    for j in x.samples.0..x.samples.1 {
                        seen[(i * samples + j) as usize] += 1;
                    }
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{marked} {samples} {rays} {capacity}");
            // A pixel's samples come in order.
            for w in b.windows(2) {
                if w[0].pixels == w[1].pixels {
                    assert_eq!(w[0].samples.1, w[1].samples.0);
                }
            }
        }
    }

    #[test]
    fn many_pixels_take_their_samples_in_few_even_chunks() {
        // 70000 marked pixels, 36 samples, 65536 slots: two chunks of 18 samples over 3640
        // pixels at a time, not one sample over 65536 at a time.
        let b = batches(70_000, 36, 1, 65536, 1 << 20);
        assert!(b.iter().all(|x| x.samples.1 - x.samples.0 == 18), "{:?}", &b[..2]);
        assert_eq!(b[0].pixels, (0, 3640));
        assert_eq!(b.len(), 2 * 70_000usize.div_ceil(3640));
    }

    #[test]
    fn push_constants_match_the_shaders() {
        let words = crate::vk::shaders::compile_with_names("secondary/trace.comp").unwrap();
        let got = crate::vk::reflect::block_offsets(&words, "LayeredTraceParams").unwrap();
        let lens = std::mem::offset_of!(ClusterTraceParams, lens) as u32;
        let l = |o: usize| lens + o as u32;
        use std::mem::offset_of as off;
        let want: Vec<(&str, u32)> = vec![
            ("sample_begin", l(off!(LayeredTraceParams, sample_begin))),
            ("sample_end", l(off!(LayeredTraceParams, sample_end))),
            ("sample_count", l(off!(LayeredTraceParams, sample_count))),
            ("layers_per_pixel", l(off!(LayeredTraceParams, layers_per_pixel))),
            ("levels", l(off!(LayeredTraceParams, levels))),
            ("half_precision", l(off!(LayeredTraceParams, half_precision))),
            ("iterations", l(off!(LayeredTraceParams, iterations))),
            ("max_steps", l(off!(LayeredTraceParams, max_steps))),
            ("thickness", l(off!(LayeredTraceParams, thickness))),
            ("layer_width", l(off!(LayeredTraceParams, layer_width))),
            ("layer_height", l(off!(LayeredTraceParams, layer_height))),
            ("margin", l(off!(LayeredTraceParams, margin))),
            ("cluster", off!(ClusterTraceParams, cluster) as u32),
            ("cluster_count", off!(ClusterTraceParams, cluster_count) as u32),
            ("cluster_layers", off!(ClusterTraceParams, cluster_layers) as u32),
            ("cluster_levels", off!(ClusterTraceParams, cluster_levels) as u32),
            ("cluster_size", off!(ClusterTraceParams, cluster_size) as u32),
            ("marked_begin", off!(ClusterTraceParams, marked_begin) as u32),
            ("marked_end", off!(ClusterTraceParams, marked_end) as u32),
            ("ray_capacity", off!(ClusterTraceParams, ray_capacity) as u32),
            ("cluster_narrowing", off!(ClusterTraceParams, cluster_narrowing) as u32),
            ("bounce", off!(ClusterTraceParams, bounce) as u32),
            ("bounces", off!(ClusterTraceParams, bounces) as u32),
            ("next_capacity", off!(ClusterTraceParams, next_capacity) as u32),
            ("group_lo", off!(ClusterTraceParams, group) as u32),
            ("group_hi", off!(ClusterTraceParams, group) as u32 + 4),
        ];
        let got: Vec<(&str, u32)> = got.iter().map(|(n, o)| (n.as_str(), *o)).collect();
        assert_eq!(got, want);
    }
}
