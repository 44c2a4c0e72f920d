//! The secondary stage of one frame (the paper's Fig. 4; engine/ARCHITECTURE.md): classify
//! the camera's specular pixels, mark the clusters each pixel's lens rays reach, then per cluster
//! in turn build its compact layered image (near-plane cull, peeling, culls 2 and 3, N-buffers)
//! into buffers reused from one cluster to the next, and trace its secondary rays; the clusters
//! with too few rays for an image (`SecondarySettings::image_ray_ratio`) trace theirs against
//! the BVH instead, all in one group of batches after the others. A frame with no specular
//! pixels runs none of this but the classification's first pass.

use ash::vk;

use crate::error::Result;
use crate::primary::trace::{LayeredTraceParams, LensVariant};
use crate::secondary::trace::ClusterTraceParams;
use crate::gpu::Gpu;
use crate::primary::{LayerImage, LayerSettings, PrimaryLayers, RasterView, ViewCulls};
use crate::settings::DepthBounds;
use crate::secondary::classify::{Classification, Classifier};
use crate::secondary::culls::{self, CullParams, CullStats};
use crate::secondary::trace::{self as strace, SecondaryStats};
use crate::secondary::{ClusterInfo, ClusterSettings};
use crate::settings::RenderSettings;
use crate::vk::commands::merge_timings;
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Grid, Context, MemoryLocation, PassTiming, PipelineVariants};

/// What the secondary stage did in a frame.
#[derive(Clone, Debug, Default)]
pub struct SecondaryReport {
    /// Records clustered: one a specular pixel of layer 0, two a glass pixel in the Fresnel mode.
    pub specular_pixels: u32,
    /// The clusters of the frame, in table order.
    pub clusters: Vec<ClusterInfo>,
    /// What the secondary passes counted.
    pub stats: SecondaryStats,
    /// What the culls removed from the clusters' images.
    pub culls: CullStats,
    /// Bytes of one cluster's layered image (reused by every cluster).
    pub cluster_image_bytes: u64,
    /// What each cluster's layered image and trace cost, in cluster order.
    pub per_cluster: Vec<ClusterWork>,
    /// GPU time of the batches that traced the rays of the clusters without an image
    /// (`ClusterWork::bvh`) against the BVH, all of them together, ms.
    pub bvh_ms: f64,
    /// What each bounce past the first did (paths of several bounces), in bounce order.
    pub later_bounces: Vec<super::bounces::BounceReport>,
}

/// One cluster's share of the secondary stage.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ClusterWork {
    /// Setup records of its view (triangles that survived clipping and its pre-raster culls).
    pub triangles: u32,
    /// Fragments its geometry passes rasterized.
    pub fragments: u32,
    /// Layer texels its image kept.
    pub layer_texels: u32,
    /// GPU time of building its layered image (raster, peeling, culls, depth bounds), ms.
    pub build_ms: f64,
    /// GPU time of its ray batches, ms (0 for a cluster traced against the BVH: see
    /// `SecondaryReport::bvh_ms`).
    pub trace_ms: f64,
    /// Its rays were traced against the scene's BVH, with the other such clusters', and it had
    /// no image (`SecondarySettings::image_ray_ratio`).
    pub bvh: bool,
}

/// The secondary stage's pipelines.
pub struct SecondaryPasses {
    /// The classification's pipelines (used by the engine for the frame's clusters).
    pub classifier: Classifier,
    /// The ray batches' passes (`trace`), one pipeline per `LensVariant` a frame asked for.
    marked: PipelineVariants<LensVariant>,
    spawn: PipelineVariants<LensVariant>,
    trace: PipelineVariants<LensVariant>,
    gather: PipelineVariants<LensVariant>,
    /// The later bounces' passes (engine/src/secondary/bounces.rs).
    pub(super) bounce_select: PipelineVariants<LensVariant>,
    pub(super) bounce_trace: PipelineVariants<LensVariant>,
    pub(super) bounce_resolve: PipelineVariants<LensVariant>,
    surface: ComputePipeline,
    points: ComputePipeline,
    dispatch_args: ComputePipeline,
    pub(super) arena: DescriptorArena,
}

/// The buffers of one frame's secondary stage.
pub struct SecondaryFrame {
    /// The frame's cluster table and specular records.
    pub classification: Classification,
    /// The specular records' points and clusters, for cull 2 (`secondary/surface_points`).
    surface_points: Option<Buffer>,
    per_cluster: Vec<ClusterWork>,
    /// GPU time of the batches of the clusters traced against the BVH, together, ms.
    bvh_ms: f64,
    culls: CullStats,
    marks: Buffer,
    pub(super) stats: Buffer,
    readback: Buffer,
    /// The lens rays' footprint bounds per 8x8 tile and lens sector (written by
    /// `primary/tile_bounds`, read by the primary trace and by `secondary/spawn`).
    pub(crate) tile_bounds: Buffer,
    /// The ray batches' buffers, while `run` traces a cluster.
    batch: Option<RayBatch>,
    pub(super) cluster_image: LayerImage,
    /// The later bounces' queue and sums (paths of several bounces), and what they did.
    pub(super) bounces: BounceBuffers,
}

/// The buffers that carry a path past its first bounce (engine/src/secondary/bounces.rs).
pub(super) struct BounceBuffers {
    /// The next bounce's queue (a header, then `QueuedRay`s), while a bounce traces.
    pub next: Option<Buffer>,
    /// Rays `next` holds.
    pub next_capacity: u32,
    /// Bound in place of the buffers a pass does not use.
    pub stand_in: Buffer,
    /// What each later bounce did.
    pub report: Vec<super::bounces::BounceReport>,
    /// Rays a queue was asked to hold past its capacity (the rays past it were dropped): the
    /// frame is rendered again in parts (`Engine::render`).
    pub overflow: Option<u64>,
}

/// The buffers of one cluster's ray batches.
struct RayBatch {
    /// The marked pixels of the cluster (a count, then their indices).
    marked_pixels: Buffer,
    /// The rays the spawn pass queued (a header, then the rays).
    queue: Buffer,
    /// Each queued ray's radiance, for the gather pass.
    results: Buffer,
    /// The rays the trace found outside the cluster's frustum (the queue's layout), for the BVH.
    outside: Buffer,
    /// The indirect dispatches of the trace (entry 0) and of the outside rays' (entry 1).
    args: Buffer,
}

impl SecondaryPasses {
    /// Compiles the stage's pipelines (the ray batches' are built per variant on first use).
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(SecondaryPasses {
            classifier: Classifier::new(ctx)?,
            marked: PipelineVariants::new(strace::marked_pipeline),
            spawn: PipelineVariants::new(strace::spawn_pipeline),
            trace: PipelineVariants::new(strace::trace_pipeline),
            gather: PipelineVariants::new(strace::gather_pipeline),
            bounce_select: PipelineVariants::new(strace::bounce_select_pipeline),
            bounce_trace: PipelineVariants::new(strace::bounce_trace_pipeline),
            bounce_resolve: PipelineVariants::new(strace::bounce_resolve_pipeline),
            surface: culls::surface_pipeline(ctx)?,
            points: culls::points_pipeline(ctx)?,
            dispatch_args: crate::vk::indirect::pipeline(ctx)?,
            arena: DescriptorArena::new(ctx, 16)?,
        })
    }

    /// Classifies the frame's specular pixels and allocates the stage's buffers; `None` when the
    /// frame has no cluster (no specular pixel), so that it runs no cluster work at all.
    pub fn prepare(
        &mut self,
        gpu: &mut Gpu,
        camera_layers: &LayerImage,
        margin: u32,
        settings: &RenderSettings,
        timings: &mut Vec<PassTiming>,
    ) -> Result<Option<SecondaryFrame>> {
        let sec = &settings.secondary;
        let cs = ClusterSettings { keep_pixels: sec.cull_surface, ..sec.clusters.clone() };
        let mut classification = self.classifier.classify(gpu, camera_layers, margin, settings.width, settings.height, &cs)?;
        merge_timings(timings, &classification.timings);
        if classification.clusters.is_empty() {
            return Ok(None);
        }
        let surface_points = self.surface_points(gpu, &mut classification, timings)?;
        let pixels = settings.width as u64 * settings.height as u64;
        let size = sec.image_size;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let buffer = |name: &str, bytes: u64| gpu.memory.create_buffer(name, bytes, storage, MemoryLocation::GpuOnly);
        let tile_bounds = buffer("secondary.tile_bounds", crate::primary::tile_bounds::buffer_bytes(settings.width, settings.height, settings.layered.sectors))?;
        // One word a pixel for up to 32 clusters, two for more (mark_words in
        // glsl/common/marks.glsl).
        let marks = buffer("secondary.marks", pixels * 4 * if classification.clusters.len() > 32 { 2 } else { 1 })?;
        let stats = buffer("secondary.trace_stats", (strace::STAT_WORDS * 4) as u64)?;
        let readback = gpu.memory.create_buffer(
            "secondary.readback",
            (strace::STAT_WORDS * 4) as u64,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        let triangles = gpu.scene.map(|s| s.triangle_count).unwrap_or(0);
        let ls = LayerSettings {
            layers: sec.layers,
            subintervals: sec.subintervals,
            depth_bounds: DepthBounds::Pyramid,
            split_specular: sec.split_specular,
            paired_pyramid: true,
            record_capacity: Some(cluster_record_capacity(triangles)),
            ..LayerSettings::default()
        };
        // The image holds its layers and depth pyramid between clusters; its build buffers come
        // and go around each cluster's build (`run`). Made here to check its settings, it holds
        // nothing until `run`: the camera's depth pyramid, which the primary trace reads, goes
        // first.
        let cluster_image = LayerImage::unallocated("secondary.cluster", size, size, &ls, triangles)?;
        let stand_in = buffer("secondary.stand_in", 256)?;
        Ok(Some(SecondaryFrame {
            classification,
            surface_points,
            per_cluster: Vec::new(),
            bvh_ms: 0.0,
            culls: CullStats::default(),
            marks,
            stats,
            readback,
            tile_bounds,
            batch: None,
            cluster_image,
            bounces: BounceBuffers { next: None, next_capacity: 0, stand_in, report: Vec::new(), overflow: None },
        }))
    }

    /// What cull 2 needs of the classification's records (their points and clusters, 16 bytes
    /// each), the records themselves freed: `None` without them (cull 2 off).
    pub(super) fn surface_points(&mut self, gpu: &mut Gpu, classification: &mut Classification, timings: &mut Vec<PassTiming>) -> Result<Option<Buffer>> {
        let Some(records) = classification.pixels.take() else { return Ok(None) };
        let n = classification.total_pixels;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
        let points = gpu.memory.create_buffer("secondary.surface_points", n.max(1) as u64 * culls::POINT_BYTES, storage, MemoryLocation::GpuOnly)?;
        self.arena.reset()?;
        let set = self.arena.bind(&self.points, 0, &[records.info(), points.info()])?;
        let groups = n.div_ceil(64);
        let rows = groups.div_ceil(culls::ROW_GROUPS).max(1);
        let p = culls::SurfacePointsParams { records: n, row_groups: culls::ROW_GROUPS, ..Default::default() };
        let mut rec = gpu.commands.begin(gpu.ctx)?;
        rec.barrier();
        rec.pass(culls::POINTS_PASS, &self.points, &[set], &p, Grid::Threads([culls::ROW_GROUPS.min(groups.max(1)) * 64, rows, 1]));
        merge_timings(timings, &gpu.commands.submit_and_wait(rec)?);
        // The records go here, once their points are taken.
        drop(records);
        Ok(Some(points))
    }

    /// Builds and traces every cluster in turn (after the primary trace marked them). `trace_params` are the frame's
    /// primary-trace parameters (samples filled per submission here); `scene_set_buffers` and
    /// `camera_set` are the bindings of sets 0 and 1 that the primary trace used.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        gpu: &mut Gpu,
        primary: &mut PrimaryLayers,
        frame: &mut SecondaryFrame,
        scene_set_buffers: &[vk::DescriptorBufferInfo],
        camera_set: &[vk::DescriptorBufferInfo; 4],
        trace_params: LayeredTraceParams,
        settings: &RenderSettings,
        timings: &mut Vec<PassTiming>,
    ) -> Result<()> {
        let ctx = gpu.ctx;
        let (w, h, n) = (settings.width, settings.height, settings.lens_samples);
        let sec = &settings.secondary;
        frame.cluster_image.allocate_held(gpu)?;
        let image = &frame.cluster_image;
        let params = ClusterTraceParams {
            lens: trace_params,
            cluster_count: frame.classification.clusters.len() as u32,
            cluster_layers: image.settings.layers,
            cluster_levels: image.levels,
            cluster_size: image.width,
            cluster_narrowing: sec.narrowing_iterations,
            ..ClusterTraceParams::default()
        };
        let image_pixels = u64::from(image.width) * u64::from(image.height);

        let scene = gpu.scene.ok_or_else(|| crate::error::Error::Usage("no scene: call set_scene first".into()))?;
        // The camera's depth bounds are gone by now (the layers stand in for them): the
        // re-traced lens rays walk the camera's layers pixel by pixel, which finds the same hits
        // as the primary trace's walk over its pyramid.
        let variant = LensVariant { camera_hierarchical: false, camera_gap: false, shade_texels: false, ..LensVariant::new(settings, scene, false) };
        for v in [&mut self.marked, &mut self.spawn, &mut self.trace, &mut self.gather] {
            v.ensure(ctx, variant)?;
        }
        let bvh_variant = LensVariant { bvh_rays: true, ..variant };
        // The BVH's trace serves the group of clusters without images and every imaged
        // cluster's rays that start outside its frustum.
        self.trace.ensure(ctx, bvh_variant)?;
        // Marked pixels per cluster, to size each cluster's batches by the pixels it traces.
        let counted = frame.read(gpu)?;
        let marked = counted.marked_pixels;
        let most = frame.classification.clusters.iter().enumerate().map(|(c, _)| marked.get(c).copied().unwrap_or(0)).max().unwrap_or(0);
        let capacity = sec.ray_batch;
        let rays = if settings.glass == crate::settings::Glass::Fresnel { 2 } else { 1 };
        let (first, last) = settings.lens_sample_range.unwrap_or((0, n));
        if variant.multi_bounce {
            // Every first-bounce ray (as the primary trace counted them) could send one or two
            // on: the queue holds that many, up to `SecondarySettings::bounce_rays`.
            frame.allocate_next_queue(gpu, counted.first_bounce_rays * rays as u64, sec.bounce_rays)?;
        }
        // The clusters whose marked pixels can send fewer rays than `image_ray_ratio` rays a
        // pixel of their image get none: an image would cost more than the rays it serves.
        // Their rays are traced against the BVH, all of them in one group of batches (each
        // marked pixel re-traced once for all of them, a set of passes for all of them).
        let clusters = frame.classification.clusters.clone();
        // The most rays a cluster's marked pixels can send over the frame's lens samples (not
        // this call's range, so that a frame rendered in parts chooses as a whole one does).
        let through_bvh = |c: usize| sec.traces_without_image(marked.get(c).copied().unwrap_or(0) as u64 * u64::from(n) * u64::from(rays), image_pixels);
        let group = strace::cluster_mask((0..clusters.len()).filter(|&c| through_bvh(c)));
        let group_marked: u64 = (0..clusters.len()).filter(|&c| through_bvh(c)).map(|c| marked[c] as u64).sum();
        // A pixel marked for several of the group's clusters is listed once.
        let group_marked = group_marked.min(u64::from(w) * u64::from(h));
        let c_params = ClusterTraceParams {
            ray_capacity: capacity,
            bounce: 1,
            bounces: settings.bounces,
            next_capacity: frame.bounces.next_capacity,
            ..params
        };
        let ranges = |count: u64, capacity: u32| {
            // A progressive frame's range of lens samples (`RenderSettings::lens_sample_range`).
            strace::batches(count as u32, last - first, rays, capacity, settings.rays_per_submission)
                .into_iter()
                .map(|b| strace::Batch { samples: (b.samples.0 + first, b.samples.1 + first), ..b })
                .collect::<Vec<_>>()
        };
        for (c, info) in clusters.iter().enumerate() {
            let count = marked.get(c).copied().unwrap_or(0) as u64;
            if count == 0 || through_bvh(c) {
                // No lens ray reaches the cluster: its image would serve nothing; or its rays
                // go through the BVH with the group's, below.
                frame.per_cluster.push(ClusterWork { bvh: count > 0, ..ClusterWork::default() });
                continue;
            }
            let mut work = self.build_cluster_image(gpu, primary, frame, BounceImage::First, c, info, settings, timings)?;
            // The batches' buffers come after the build's are gone and go before the next
            // build, so that the two sets never add up.
            let capacity = grown_capacity(gpu, sec, count * u64::from(last - first) * u64::from(rays), most, variant.fresnel_paired);
            frame.allocate_batch(gpu, most, capacity, variant.fresnel_paired)?;
            let p = ClusterTraceParams { cluster: c as u32, ray_capacity: capacity, ..c_params };
            work.trace_ms = self.trace_batches(gpu, frame, scene_set_buffers, camera_set, [variant, variant, bvh_variant], p, &ranges(count, capacity), [w, h, rays], timings)?;
            frame.batch = None;
            frame.per_cluster.push(work);
        }
        if group != [0, 0] {
            // The last cluster's submissions are done: its sets can go (a build resets the
            // arena itself).
            self.arena.reset()?;
            let capacity = grown_capacity(gpu, sec, group_marked * u64::from(last - first) * u64::from(rays), group_marked as u32, variant.fresnel_paired);
            frame.allocate_batch(gpu, group_marked as u32, capacity, variant.fresnel_paired)?;
            let p = ClusterTraceParams { group, ray_capacity: capacity, ..c_params };
            frame.bvh_ms = self.trace_batches(gpu, frame, scene_set_buffers, camera_set, [variant, bvh_variant, bvh_variant], p, &ranges(group_marked, capacity), [w, h, rays], timings)?;
            frame.batch = None;
        }
        if variant.multi_bounce {
            self.later_bounces(gpu, primary, frame, scene_set_buffers, camera_set, params, variant, settings, timings)?;
        }
        Ok(())
    }
}

impl SecondaryPasses {
    /// Records and runs the ray batches of `p` (one cluster, or the group of the BVH's,
    /// `ClusterTraceParams::group`) over `batches` of its marked pixels and samples, for a
    /// frame of `width` x `height` whose specular hits send `rays` rays each at most: the list
    /// of its marked pixels, then per batch spawn, trace and gather (`variant`'s pipelines, but
    /// the trace's `trace_variant`: `bvh_rays` for the group), and between the trace and the
    /// gather of a cluster image's batch, the rays it found outside the cluster's frustum
    /// traced by `bvh_variant`'s. Returns their GPU time, ms.
    #[allow(clippy::too_many_arguments)]
    fn trace_batches(
        &mut self,
        gpu: &mut Gpu,
        frame: &mut SecondaryFrame,
        scene_set_buffers: &[vk::DescriptorBufferInfo],
        camera_set: &[vk::DescriptorBufferInfo; 4],
        [variant, trace_variant, bvh_variant]: [LensVariant; 3],
        p: ClusterTraceParams,
        batches: &[strace::Batch],
        [width, height, rays]: [u32; 3],
        timings: &mut Vec<PassTiming>,
    ) -> Result<f64> {
        let ctx = gpu.ctx;
        let mut passes = [&self.marked, &self.spawn, &self.trace, &self.gather].map(|v| v.get(variant).expect("built before the batches"));
        passes[2] = self.trace.get(trace_variant).expect("built before the batches");
        let set2 = frame.batch_set();
        // One layout serves the four passes: sets bound for one bind for all, but for the
        // gather's set 2, whose results are a texel buffer there (RAY_RESULTS_TEXELS).
        let sets = [
            self.arena.bind(passes[0], 0, scene_set_buffers)?,
            self.arena.bind(passes[0], 1, camera_set)?,
            self.arena.bind(passes[0], 2, &set2)?,
        ];
        let gather_sets = [sets[0], sets[1], self.arena.bind(passes[3], 2, &set2)?];
        let batch = frame.batch.as_ref().expect("allocated before the batches");
        let (list, queue, results, args) = (&batch.marked_pixels, &batch.queue, &batch.results, &batch.args);
        let args_set = self.arena.bind(&self.dispatch_args, 0, &[queue.info(), args.info()])?;
        // A cluster image's batches send the rays outside its frustum to the BVH's trace: its
        // pipeline, its sets, and the set of the dispatch_args pass that sizes it.
        let outside = match trace_variant.bvh_rays {
            true => None,
            false => Some((
                self.trace.get(bvh_variant).expect("built before the batches"),
                [sets[0], sets[1], self.arena.bind(passes[0], 2, &frame.outside_set())?],
                self.arena.bind(&self.dispatch_args, 0, &[batch.outside.info(), args.info()])?,
            )),
        };
        let mut ms = 0.0;
        for (k, b) in batches.iter().enumerate() {
            let bp = ClusterTraceParams {
                lens: LayeredTraceParams { sample_begin: b.samples.0, sample_end: b.samples.1, ..p.lens },
                marked_begin: b.pixels.0,
                marked_end: b.pixels.1,
                ..p
            };
            let pixels = b.pixels.1 - b.pixels.0;
            let slots = pixels as u64 * (b.samples.1 - b.samples.0) as u64 * rays as u64;
            let mut rec = gpu.commands.begin(ctx)?;
            if k == 0 {
                rec.fill_range(list.raw, 0, 4, 0);
                rec.barrier();
                rec.pass_without_barrier(strace::MARKED_PASS, passes[0], &sets, &p, Grid::Threads([width, height, 1]));
            }
            rec.fill_range(queue.raw, 0, strace::QUEUE_HEADER_BYTES, 0);
            if outside.is_some() {
                rec.fill_range(batch.outside.raw, 0, strace::QUEUE_HEADER_BYTES, 0);
            }
            rec.fill_range(results.raw, 0, slots * strace::RESULT_BYTES, 0);
            rec.barrier();
            rec.pass(strace::SPAWN_PASS, passes[1], &sets, &bp, Grid::Threads([pixels, 1, 1]));
            // As many workgroups as rays were queued (word 0 of the queue).
            crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, 0, p.ray_capacity, 64, 0);
            let trace_name = if trace_variant.bvh_rays { strace::BVH_TRACE_PASS } else { strace::TRACE_PASS };
            rec.pass(trace_name, passes[2], &sets, &bp, Grid::Indirect(args.raw, 0));
            if let Some((bvh_trace, outside_sets, outside_args_set)) = &outside {
                crate::vk::indirect::record(&mut rec, &self.dispatch_args, *outside_args_set, 0, strace::outside_capacity(p.ray_capacity, variant.fresnel_paired), 64, 1);
                rec.pass(strace::BVH_TRACE_PASS, bvh_trace, outside_sets, &bp, Grid::Indirect(args.raw, crate::vk::indirect::ENTRY_BYTES));
            }
            rec.pass_without_barrier(strace::GATHER_PASS, passes[3], &gather_sets, &bp, Grid::Threads([pixels, 1, 1]));
            let t = gpu.commands.submit_and_wait(rec)?;
            ms += total_ms(&t);
            merge_timings(timings, &t);
        }
        Ok(ms)
    }
}

/// Whose records a cluster image's cull 2 draws: the first bounce's (the classification's
/// surface points), or a later bounce's (its table and its rays' points).
pub(super) enum BounceImage<'a> {
    First,
    Later { table: &'a Buffer, points: &'a Buffer, records: u32 },
}

impl SecondaryPasses {
    /// Builds cluster `c`'s compact layered image into the frame's cluster image: cull 2's
    /// surface, then the culled raster and peeling (cull 1 the near plane at its closest
    /// point, cull 3 the normal cone); returns what the build cost.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn build_cluster_image(
        &mut self,
        gpu: &mut Gpu,
        primary: &mut PrimaryLayers,
        frame: &mut SecondaryFrame,
        records: BounceImage,
        c: usize,
        info: &ClusterInfo,
        settings: &RenderSettings,
        timings: &mut Vec<PassTiming>,
    ) -> Result<ClusterWork> {
        let ctx = gpu.ctx;
        let sec = &settings.secondary;
        let size = frame.cluster_image.width;
        let near = if sec.cull_near { info.near } else { (info.near * 1e-3).max(1e-4) };
        let view = RasterView { near, ..info.raster_view(size) };
        let mut work = ClusterWork::default();
        // Cull 2 needs the cluster's own surface in its view before the peeling.
        self.arena.reset()?;
        let (table, points, count) = match records {
            BounceImage::First => (&frame.classification.table, frame.surface_points.as_ref(), frame.classification.total_pixels),
            BounceImage::Later { table, points, records } => (table, Some(points), records),
        };
        let points = points.filter(|_| sec.cull_surface);
        // The cluster's surface depths live for its build alone: the batches that follow hold
        // the memory instead.
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
        let surface = points.map(|_| gpu.memory.create_buffer("secondary.surface_depth", u64::from(size) * u64::from(size) * 4, storage, MemoryLocation::GpuOnly)).transpose()?;
        if let (Some(r), Some(surface)) = (points, &surface) {
            let set = self.arena.bind(&self.surface, 0, &[table.info(), r.info(), surface.info()])?;
            let cp = CullParams { cluster: c as u32, size, records: count, ..Default::default() };
            let mut rec = gpu.commands.begin(ctx)?;
            rec.barrier();
            rec.begin_pass(culls::SURFACE_PASS);
            rec.fill(surface.raw, u32::MAX);
            rec.barrier();
            rec.dispatch_linear(&self.surface, &[set], &cp, cp.records.into());
            rec.end_pass();
            rec.barrier();
            let t = gpu.commands.submit_and_wait(rec)?;
            work.build_ms += total_ms(&t);
            merge_timings(timings, &t);
        }
        let view_culls = ViewCulls {
            cone: (sec.cull_normal_cone).then(|| culls::cone_cull(info)).flatten(),
            surface: surface.as_ref().map(|s| s.info()),
        };
        primary.render_culled(gpu, &view, &mut frame.cluster_image, &view_culls)?;
        frame.cluster_image.release_build_buffers();
        merge_timings(timings, &rename(&frame.cluster_image.timings, "secondary/layers"));
        let st = frame.cluster_image.stats;
        frame.culls.add(&st, gpu.scene.map(|s| s.triangle_count).unwrap_or(0));
        work.triangles = st.records;
        work.fragments = st.fragments;
        work.layer_texels = st.layer_texels;
        work.build_ms += total_ms(&frame.cluster_image.timings);
        Ok(work)
    }
}

/// `strace::grown_capacity` of `sec.ray_batch` over the memory the frame has held beyond what it
/// holds now (the batch's buffers are not allocated yet), less a margin for the allocations'
/// alignment; `sec.ray_batch` itself without `sec.grow_ray_batches`.
fn grown_capacity(gpu: &Gpu, sec: &crate::settings::SecondarySettings, slots: u64, most: u32, paired: bool) -> u32 {
    let floor = sec.ray_batch;
    if !sec.grow_ray_batches {
        return floor;
    }
    let memory = gpu.memory.report();
    let room = memory.peak_bytes.saturating_sub(memory.current_bytes).saturating_sub(BATCH_ALIGNMENT_MARGIN);
    strace::grown_capacity(floor, room, slots, most, paired)
}

/// Bytes kept back from a grown batch's room: the five buffers' sizes as the device rounds them.
const BATCH_ALIGNMENT_MARGIN: u64 = 64 * 1024;

/// Setup records of a cluster image's first build: half the scene's triangles. A virtual view
/// sees only part of the scene (`SecondaryReport::per_cluster` gives what each cluster set up);
/// a cluster that needs more grows the buffers to what it asked, 1.125x, and builds again, and
/// the later clusters keep the larger buffers.
fn cluster_record_capacity(triangles: u32) -> u32 {
    (triangles as u64 / 2 + 1024).min(1 << 19) as u32
}

fn total_ms(t: &[PassTiming]) -> f64 {
    t.iter().map(|p| p.ms).filter(|ms| ms.is_finite()).sum()
}

/// `primary/raster_setup` of a cluster's image build becomes `secondary/layers/raster_setup`.
fn rename(t: &[PassTiming], prefix: &str) -> Vec<PassTiming> {
    t.iter()
        .map(|p| PassTiming { name: format!("{prefix}/{}", p.name.rsplit('/').next().unwrap_or(&p.name)), ..p.clone() })
        .collect()
}

impl SecondaryFrame {
    /// Allocates the ray batches' buffers: the marked-pixel list for up to `most` pixels, the
    /// queue and results of `capacity` rays, the list for the BVH (with `paired`, room for the
    /// refractors' reflected rays too), the trace's indirect dispatch.
    fn allocate_batch(&mut self, gpu: &mut Gpu, most: u32, capacity: u32, paired: bool) -> Result<()> {
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
        let buffer = |name: &str, bytes: u64, usage| gpu.memory.create_buffer(name, bytes, usage, MemoryLocation::GpuOnly);
        // The sizes `strace::grown_capacity` reckons with.
        let [list, queue, results, outside, args] = strace::batch_buffer_bytes(capacity, most, paired);
        self.batch = Some(RayBatch {
            marked_pixels: buffer("secondary.marked_pixels", list, storage)?,
            queue: buffer("secondary.ray_queue", queue, storage)?,
            results: buffer("secondary.ray_results", results, storage)?,
            outside: buffer("secondary.outside_rays", outside, storage)?,
            args: buffer("secondary.trace_args", args, storage | vk::BufferUsageFlags::INDIRECT_BUFFER)?,
        });
        Ok(())
    }

    /// Set 2 of the primary trace: the marks (glsl/common/marks.glsl): the cluster table, the
    /// marks, the secondary counters, the tile bounds.
    pub fn marks_set(&self) -> [vk::DescriptorBufferInfo; crate::primary::trace::MARKS_SET_BINDINGS] {
        [self.classification.table.info(), self.marks.info(), self.stats.info(), self.tile_bounds.info()]
    }

    /// Set 2 of the ray batches (glsl/secondary/cluster_trace.glsl): the marks' four, the
    /// cluster image's layers and depth pyramid, the batches' marked-pixel list, queue and
    /// results, and the list of the rays outside the cluster's frustum.
    fn batch_set(&self) -> [vk::DescriptorBufferInfo; strace::SET2_BINDINGS] {
        let batch = self.batch.as_ref().expect("allocated before binding");
        self.trace_set(&self.classification.table, [Some(&batch.marked_pixels), Some(&batch.queue), Some(&batch.results), None, None, Some(&batch.outside)])
    }

    /// Set 2 of the BVH's trace of a batch's rays outside the cluster's frustum: `batch_set`
    /// with their list as the queue.
    fn outside_set(&self) -> [vk::DescriptorBufferInfo; strace::SET2_BINDINGS] {
        let batch = self.batch.as_ref().expect("allocated before binding");
        self.trace_set(&self.classification.table, [Some(&batch.marked_pixels), Some(&batch.outside), Some(&batch.results), None, None, None])
    }

    /// Set 2 of a pass of the secondary stage (glsl/secondary/cluster_trace.glsl): `table`,
    /// then the frame's marks, counters and tile bounds, the cluster image's layers and pyramid,
    /// the pass's list, queue, results, the next bounce's queue (the frame's), the pass's
    /// later-bounce sums and ray points, the list of rays outside the cluster's frustum; a
    /// binding given `None` (and the next queue while there is none) is a stand-in the pass
    /// does not read.
    pub(super) fn trace_set(&self, table: &Buffer, [list, queue, results, sums, points, outside]: [Option<&Buffer>; 6]) -> [vk::DescriptorBufferInfo; strace::SET2_BINDINGS] {
        let image = &self.cluster_image;
        let b = &self.bounces;
        let or_stand_in = |x: Option<&Buffer>| x.unwrap_or(&b.stand_in).info();
        let [_, marks, stats, tiles] = self.marks_set();
        [
            table.info(),
            marks,
            stats,
            tiles,
            image.layers_info(),
            image.bounds_info(),
            or_stand_in(list),
            or_stand_in(queue),
            or_stand_in(results),
            or_stand_in(b.next.as_ref()),
            or_stand_in(sums),
            or_stand_in(points),
            or_stand_in(outside),
        ]
    }

    /// Frees what only the first bounce's clusters need (cull 2's points of the camera's
    /// specular pixels), before the later bounces allocate theirs.
    pub(super) fn release_first_bounce(&mut self) {
        self.surface_points = None;
    }

    /// Replaces the cluster image by one of `size` x `size` pixels, its other settings kept (the
    /// old one freed first).
    pub(super) fn resize_cluster_image(&mut self, gpu: &mut Gpu, size: u32) -> Result<()> {
        let (settings, triangles) = (self.cluster_image.settings.clone(), self.cluster_image.triangle_count);
        self.cluster_image.release_all();
        self.cluster_image = LayerImage::held(gpu, "secondary.cluster", size, size, &settings, triangles)?;
        Ok(())
    }

    /// Rays the bounce just traced queued for the next (0 without a queue); a count past the
    /// queue's capacity is kept in `bounces.overflow`.
    pub(super) fn next_count(&mut self, gpu: &mut Gpu) -> Result<u32> {
        let Some(next) = &self.bounces.next else { return Ok(0) };
        let words = gpu.read(next, 0, 4, "secondary.bounce_count_readback")?;
        let count = u32::from_le_bytes([words[0], words[1], words[2], words[3]]);
        if count > self.bounces.next_capacity {
            self.bounces.overflow = Some(self.bounces.overflow.unwrap_or(0).max(count as u64));
        }
        Ok(count.min(self.bounces.next_capacity))
    }

    /// Rays a bounce queue was asked to hold past its capacity, if any (the frame is then
    /// incomplete: `Engine::render` renders it again in parts).
    pub fn bounce_overflow(&self) -> Option<(u64, u32)> {
        self.bounces.overflow.map(|n| (n, self.bounces.next_capacity.max(1)))
    }

    /// The next bounce's queue, for at most `most` rays and `limit` (its header cleared).
    pub(super) fn allocate_next_queue(&mut self, gpu: &mut Gpu, most: u64, limit: u32) -> Result<()> {
        let capacity = most.clamp(1, limit.max(1) as u64) as u32;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST | vk::BufferUsageFlags::TRANSFER_SRC;
        self.bounces.next = None;
        let next = gpu.memory.create_buffer("secondary.bounce_queue", strace::QUEUE_HEADER_BYTES + capacity as u64 * strace::QUEUED_RAY_BYTES, storage, MemoryLocation::GpuOnly)?;
        let rec = gpu.commands.begin(gpu.ctx)?;
        rec.fill_range(next.raw, 0, strace::QUEUE_HEADER_BYTES, 0);
        gpu.commands.submit_and_wait(rec)?;
        self.bounces.next = Some(next);
        self.bounces.next_capacity = capacity;
        Ok(())
    }

    /// Records the clearing of the marks and statistics: before the frame's primary trace.
    pub fn record_clear(&self, rec: &crate::vk::Recorder) {
        rec.fill(self.marks.raw, 0);
        rec.fill(self.stats.raw, 0);
    }

    /// Reads the statistics back (after the frame's last submission).
    pub fn report(&self, gpu: &mut Gpu) -> Result<SecondaryReport> {
        let stats = self.read(gpu)?;
        Ok(SecondaryReport {
            specular_pixels: self.classification.specular_pixels,
            clusters: self.classification.clusters.clone(),
            stats,
            culls: self.culls,
            cluster_image_bytes: self.cluster_image.memory().iter().map(|(_, b)| b).sum(),
            per_cluster: self.per_cluster.clone(),
            bvh_ms: self.bvh_ms,
            later_bounces: self.bounces.report.clone(),
        })
    }

    fn read(&self, gpu: &mut Gpu) -> Result<SecondaryStats> {
        // Into the frame's own readback buffer, allocated with the stage's others: the report
        // comes when the frame's memory is at its fullest.
        gpu.read_into(&self.stats, 0, &self.readback, (strace::STAT_WORDS * 4) as u64)?;
        let words: &[u32] = bytemuck::cast_slice(self.readback.mapped().expect("readback is host-visible"));
        Ok(SecondaryStats::from_words(&words[..strace::STAT_WORDS]))
    }
}
