//! Specular paths of several bounces in the layered tracer (`RenderSettings::bounces` above 1;
//! engine/ARCHITECTURE.md, "Later bounces"): the paper's machinery applied again to each bounce
//! past the first. Place in the frame: after the first bounce's clusters (frame.rs `run`), whose
//! secondary rays, where they meet a mirror or glass before the cap, queued the rays that
//! surface sends (secondary/trace.comp, `continue_path` in glsl/secondary/cluster_trace.glsl).
//! Then, bounce by bounce while rays remain:
//!
//! | pass | what |
//! |---|---|
//! | `secondary/classify_rays` + the classification's | the queued rays are the records: dodecahedron faces, k-means, virtual viewpoints |
//! | `secondary/surface_points` | their origins and clusters (cull 2, and the lists below) |
//! | per cluster: `secondary/cluster_surface`, `secondary/layers/*` | its compact layered image, as the first bounce's |
//! | per cluster: `secondary/bounce_select` | the rays of the cluster, listed |
//! | per cluster: `secondary/bounce_trace` | traced over its image: shading, environment, or the next bounce's rays |
//! | the clusters with too few rays for an image, together: `bounce_select`, `bounce_trace` against the BVH | as the first bounce's (`SecondarySettings::image_ray_ratio`) |
//!
//! and at the end `secondary/bounce_resolve` adds the later bounces' sums to the accumulation.
//!
//! What a later bounce's cluster images hold: the whole scene as the first bounce's do, back
//! faces included, since a ray inside a glass object meets the inside of its far wall. Its rays
//! that passed through a surface or travel inside a volume make their cluster a refraction
//! cluster, which cull 3 (the normal cone) leaves alone for that reason; culls 1 and 2 hold as
//! for the first bounce, since every ray of the cluster starts on its surface and goes away from
//! the virtual viewpoint.
//!
//! Each ray carries its output pixel, its weight (the product of the path's weights so far) and
//! its medium; its radiance goes to its pixel's 64-bit fixed-point sums with integer atomics, so
//! that the image does not depend on the order the GPU runs the rays in. A bounce with no rays
//! ends the path work: a frame whose first bounce meets no specular surface pays one word read.
//! Buffers (`crate::vk::Memory`): `secondary.bounce_queue` (48 bytes a ray, two at a time: the
//! bounce's and the next's, each at most `SecondarySettings::bounce_rays`),
//! `secondary.bounce_sums` (24 bytes an output pixel), `secondary.bounce_records` and
//! `secondary.surface_points` (48 bytes a ray, the records freed once clustered),
//! `secondary.bounce_list` (4 bytes a ray of the largest cluster, or of the BVH's group).

use ash::vk;

use crate::error::Result;
use crate::gpu::Gpu;
use crate::primary::trace::LensVariant;
use crate::primary::PrimaryLayers;
use crate::secondary::frame::{BounceImage, SecondaryFrame, SecondaryPasses};
use crate::secondary::trace::{self as strace, ClusterTraceParams};
use crate::secondary::ClusterSettings;
use crate::settings::{Glass, RenderSettings};
use crate::vk::commands::merge_timings;
use crate::vk::{Grid, MemoryLocation, PassTiming};

/// Bytes of one output pixel's later-bounce sums (three u64, glsl `deep_accum`).
pub const SUM_BYTES_PER_PIXEL: u64 = 24;

/// What one bounce past the first did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BounceReport {
    /// Specular interactions of the bounce's rays before they were traced (2: the rays the
    /// first bounce's specular hits sent).
    pub bounce: u32,
    /// Rays the bounce traced.
    pub rays: u32,
    /// Clusters its classification made and imaged (those with rays).
    pub clusters: u32,
    /// Clusters whose rays were too few for an image (`SecondarySettings::image_ray_ratio`),
    /// traced against the BVH together.
    pub bvh_clusters: u32,
    /// GPU time of its classification, ms.
    pub classify_ms: f64,
    /// GPU time of its cluster images, ms.
    pub build_ms: f64,
    /// GPU time of its `bounce_select` and `bounce_trace` submissions, ms.
    pub trace_ms: f64,
}

fn total_ms(t: &[PassTiming]) -> f64 {
    t.iter().map(|p| p.ms).filter(|ms| ms.is_finite()).sum()
}

impl SecondaryPasses {
    /// The bounces past the first, once the first bounce's clusters queued their rays (the
    /// frame's `bounces.next`), then the resolve of their sums into the accumulation
    /// (`camera_set`'s first binding). Sets `bounces.overflow` to the rays a queue was asked to
    /// hold where that was more than it could: the caller renders the frame again in parts.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn later_bounces(
        &mut self,
        gpu: &mut Gpu,
        primary: &mut PrimaryLayers,
        frame: &mut SecondaryFrame,
        scene_set_buffers: &[vk::DescriptorBufferInfo],
        camera_set: &[vk::DescriptorBufferInfo; 4],
        params: ClusterTraceParams,
        variant: LensVariant,
        settings: &RenderSettings,
        timings: &mut Vec<PassTiming>,
    ) -> Result<()> {
        let ctx = gpu.ctx;
        for v in [&mut self.bounce_select, &mut self.bounce_trace, &mut self.bounce_resolve] {
            v.ensure(ctx, variant)?;
        }
        let bvh_variant = LensVariant { bvh_rays: true, ..variant };
        self.bounce_trace.ensure(ctx, bvh_variant)?;
        let sec = &settings.secondary;
        let rays_per_hit: u64 = if settings.glass == Glass::Fresnel { 2 } else { 1 };
        let mut count = frame.next_count(gpu)?;
        if count == 0 || frame.bounces.overflow.is_some() {
            frame.bounces.next = None;
            return Ok(());
        }
        frame.release_first_bounce();
        if sec.later_image_size != frame.cluster_image.width {
            frame.resize_cluster_image(gpu, sec.later_image_size)?;
        }
        let image = &frame.cluster_image;
        let params = ClusterTraceParams { cluster_size: image.width, cluster_levels: image.levels, cluster_layers: image.settings.layers, ..params };
        let image_pixels = u64::from(image.width) * u64::from(image.height);
        let pixels = settings.width as u64 * settings.height as u64;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
        let sums = gpu.memory.create_buffer("secondary.bounce_sums", pixels * SUM_BYTES_PER_PIXEL, storage, MemoryLocation::GpuOnly)?;
        let rec = gpu.commands.begin(ctx)?;
        rec.fill(sums.raw, 0);
        gpu.commands.submit_and_wait(rec)?;
        let cs = ClusterSettings { keep_pixels: true, ..sec.clusters.clone() };
        for bounce in 2..=settings.bounces {
            if count == 0 {
                break;
            }
            let current = frame.bounces.next.take().expect("queued by the bounce before");
            let mut report = BounceReport { bounce, rays: count, ..Default::default() };
            let mut classification = self.classifier.classify_rays(gpu, &current, count, &cs)?;
            report.classify_ms = total_ms(&classification.timings);
            merge_timings(timings, &classification.timings);
            let points = self.surface_points(gpu, &mut classification, timings)?.expect("the records were kept");
            if bounce < settings.bounces {
                frame.allocate_next_queue(gpu, count as u64 * rays_per_hit, sec.bounce_rays)?;
            } else {
                frame.bounces.next_capacity = 0;
            }
            // As the first bounce's: a cluster of fewer rays than its image has pixels (times
            // `image_ray_ratio`) gets no image, and its rays are traced against the BVH with the
            // bounce's other such clusters', in one group after the imaged ones. Its rays add to
            // integer sums, so the grouping changes no bit.
            let through_bvh = |members: u32| sec.traces_without_image(members.into(), image_pixels);
            let grouped = || classification.clusters.iter().enumerate().filter(|(_, i)| through_bvh(i.members));
            let group = strace::cluster_mask(grouped().map(|(c, _)| c));
            let group_rays: u32 = grouped().map(|(_, i)| i.members).sum();
            let most = classification.clusters.iter().map(|c| c.members).max().unwrap_or(0).max(group_rays);
            let list = gpu.memory.create_buffer("secondary.bounce_list", (most as u64 + 1) * 4, storage, MemoryLocation::GpuOnly)?;
            let p = ClusterTraceParams {
                cluster_count: classification.clusters.len() as u32,
                bounce,
                bounces: settings.bounces,
                next_capacity: frame.bounces.next_capacity,
                marked_begin: 0,
                marked_end: count,
                ..params
            };
            for (c, info) in classification.clusters.iter().enumerate() {
                if info.members == 0 || through_bvh(info.members) {
                    continue;
                }
                let images = BounceImage::Later { table: &classification.table, points: &points, records: count };
                let work = self.build_cluster_image(gpu, primary, frame, images, c, info, settings, timings)?;
                report.build_ms += work.build_ms;
                report.clusters += 1;
                let set2 = frame.trace_set(&classification.table, [Some(&list), Some(&current), None, Some(&sums), Some(&points), None]);
                let q = ClusterTraceParams { cluster: c as u32, ..p };
                report.trace_ms += self.trace_bounce_rays(gpu, [scene_set_buffers, camera_set, &set2], [variant, variant], q, info.members, sec.ray_batch, &list, timings)?;
            }
            if group != [0, 0] {
                // The last cluster's submissions are done: its sets can go.
                self.arena.reset()?;
                let set2 = frame.trace_set(&classification.table, [Some(&list), Some(&current), None, Some(&sums), Some(&points), None]);
                let q = ClusterTraceParams { group, ..p };
                report.trace_ms += self.trace_bounce_rays(gpu, [scene_set_buffers, camera_set, &set2], [variant, bvh_variant], q, group_rays, sec.ray_batch, &list, timings)?;
                report.bvh_clusters = group.iter().map(|w| w.count_ones()).sum();
            }
            frame.bounces.report.push(report);
            drop((current, points, list, classification));
            count = if frame.bounces.next.is_some() { frame.next_count(gpu)? } else { 0 };
            if frame.bounces.overflow.is_some() {
                return Ok(());
            }
        }
        frame.bounces.next = None;
        // The sums into the accumulation, once.
        let resolve = self.bounce_resolve.get(variant).expect("built above");
        let set2 = frame.trace_set(&frame.classification.table, [None, None, None, Some(&sums), None, None]);
        let sets = [self.arena.bind(resolve, 0, scene_set_buffers)?, self.arena.bind(resolve, 1, camera_set)?, self.arena.bind(resolve, 2, &set2)?];
        let mut rec = gpu.commands.begin(ctx)?;
        rec.barrier();
        rec.pass(strace::BOUNCE_RESOLVE_PASS, resolve, &sets, &params, Grid::Linear(pixels));
        merge_timings(timings, &gpu.commands.submit_and_wait(rec)?);
        Ok(())
    }

    /// Lists the bounce's rays of `p`'s cluster (or group) in `list` (`bounce_select`), then
    /// traces those `rays` in submissions of at most `batch` each (`bounce_trace`,
    /// `trace_variant`'s pipeline: `bvh_rays` for a group) with sets 0 to 2 bound to `sets`.
    /// Returns their GPU time, ms.
    #[allow(clippy::too_many_arguments)]
    fn trace_bounce_rays(
        &mut self,
        gpu: &mut Gpu,
        sets: [&[vk::DescriptorBufferInfo]; 3],
        [variant, trace_variant]: [LensVariant; 2],
        p: ClusterTraceParams,
        rays: u32,
        batch: u32,
        list: &crate::vk::Buffer,
        timings: &mut Vec<PassTiming>,
    ) -> Result<f64> {
        let ctx = gpu.ctx;
        let select = self.bounce_select.get(variant).expect("built by later_bounces");
        let trace = self.bounce_trace.get(trace_variant).expect("built by later_bounces");
        // One layout serves the bounce passes, as the first bounce's.
        let bound = [self.arena.bind(select, 0, sets[0])?, self.arena.bind(select, 1, sets[1])?, self.arena.bind(select, 2, sets[2])?];
        // The list goes with the first submission; then submissions of at most a ray batch
        // each, as the first bounce's.
        let mut first = gpu.commands.begin(ctx)?;
        first.fill_range(list.raw, 0, 4, 0);
        first.barrier();
        first.pass(strace::BOUNCE_SELECT_PASS, select, &bound, &p, Grid::Linear(p.marked_end as u64));
        let mut first = Some(first);
        let mut ms = 0.0;
        let mut begin = 0;
        while begin < rays {
            let end = (begin + batch).min(rays);
            let mut rec = match first.take() {
                Some(rec) => rec,
                None => gpu.commands.begin(ctx)?,
            };
            let q = ClusterTraceParams { marked_begin: begin, marked_end: end, ..p };
            rec.pass(strace::BOUNCE_TRACE_PASS, trace, &bound, &q, Grid::Threads([end - begin, 1, 1]));
            let t = gpu.commands.submit_and_wait(rec)?;
            ms += total_ms(&t);
            merge_timings(timings, &t);
            begin = end;
        }
        Ok(ms)
    }
}
