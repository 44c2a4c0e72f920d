//! The secondary stage of one frame (the paper's Fig. 4; DESIGN.md frame steps 4 and 5): classify
//! the camera's specular pixels, mark the clusters each pixel's lens rays reach, then per cluster
//! in turn build its compact layered image (near-plane cull, peeling, culls 2 and 3, N-buffers)
//! into buffers reused from one cluster to the next, and trace its secondary rays. A frame with
//! no specular pixels runs none of this but the classification's first pass.

use ash::vk;

use crate::error::Result;
use crate::primary::trace::{LayeredTraceParams, LensVariant};
use crate::primary::{Gpu, LayerImage, LayerSettings, NBufferPrecision, PrimaryLayers, RasterView};
use crate::reference;
use crate::secondary::classify::{Classification, Classifier};
use crate::secondary::culls::{self, CullParams, CullStats};
use crate::secondary::trace::{self as strace, SecondaryStats};
use crate::secondary::{ClusterInfo, ClusterSettings};
use crate::settings::RenderSettings;
use crate::vk::commands::merge_timings;
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Context, MemoryLocation, PassTiming, PipelineVariants};

/// What the secondary stage did in a frame.
#[derive(Clone, Debug, Default)]
pub struct SecondaryReport {
    /// Records clustered: one a specular pixel of layer 0, two a glass pixel in the Fresnel mode.
    pub specular_pixels: u32,
    pub clusters: Vec<ClusterInfo>,
    pub stats: SecondaryStats,
    pub culls: CullStats,
    /// Bytes of one cluster's layered image (reused by every cluster).
    pub cluster_image_bytes: u64,
}

/// The secondary stage's pipelines.
pub struct SecondaryPasses {
    pub classifier: Classifier,
    /// `secondary/trace`, one pipeline per `LensVariant` a frame asked for.
    trace: PipelineVariants<LensVariant>,
    surface: ComputePipeline,
    cull: ComputePipeline,
    arena: DescriptorArena,
}

/// The buffers of one frame's secondary stage.
pub struct SecondaryFrame {
    pub classification: Classification,
    marks: Buffer,
    stats: Buffer,
    cull_stats: Buffer,
    surface: Buffer,
    readback: Buffer,
    cluster_image: LayerImage,
}

impl SecondaryPasses {
    pub fn new(ctx: &Context) -> Result<Self> {
        let mut made: Vec<ComputePipeline> = Vec::new();
        let cleanup = |made: &mut Vec<ComputePipeline>| {
            for p in made.iter_mut() {
                p.destroy(ctx);
            }
        };
        let builds: [&dyn Fn(&Context) -> Result<ComputePipeline>; 2] = [&culls::surface_pipeline, &culls::cull_pipeline];
        for build in builds {
            match build(ctx) {
                Ok(p) => made.push(p),
                Err(e) => {
                    cleanup(&mut made);
                    return Err(e);
                }
            }
        }
        let classifier = match Classifier::new(ctx) {
            Ok(c) => c,
            Err(e) => {
                cleanup(&mut made);
                return Err(e);
            }
        };
        let arena = match DescriptorArena::new(ctx, 16) {
            Ok(a) => a,
            Err(e) => {
                cleanup(&mut made);
                let mut c = classifier;
                c.destroy(ctx);
                return Err(e);
            }
        };
        let cull = made.pop().expect("two pipelines");
        let surface = made.pop().expect("two pipelines");
        let trace = PipelineVariants::new(strace::trace_pipeline);
        Ok(SecondaryPasses { classifier, trace, surface, cull, arena })
    }

    pub fn destroy(&mut self, ctx: &Context) {
        self.classifier.destroy(ctx);
        self.trace.destroy(ctx);
        for p in [&mut self.surface, &mut self.cull] {
            p.destroy(ctx);
        }
        self.arena.destroy(ctx);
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
        let classification = self.classifier.classify(gpu, camera_layers, margin, settings.width, settings.height, &cs)?;
        merge_timings(timings, &classification.timings);
        if classification.clusters.is_empty() {
            classification.destroy(gpu);
            return Ok(None);
        }
        let pixels = settings.width as u64 * settings.height as u64;
        let size = sec.image_size;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let mut made: Vec<Buffer> = Vec::new();
        let specs: [(&str, u64, MemoryLocation, vk::BufferUsageFlags); 5] = [
            ("secondary.marks", pixels * 8, MemoryLocation::GpuOnly, storage),
            ("secondary.trace_stats", (strace::STAT_WORDS * 4) as u64, MemoryLocation::GpuOnly, storage),
            ("secondary.cull_stats", 16, MemoryLocation::GpuOnly, storage),
            ("secondary.surface_depth", size as u64 * size as u64 * 4, MemoryLocation::GpuOnly, storage),
            ("secondary.readback", (strace::STAT_WORDS * 4) as u64 + 16, MemoryLocation::GpuToCpu, vk::BufferUsageFlags::TRANSFER_DST),
        ];
        for (name, bytes, location, usage) in specs {
            match gpu.memory.create_buffer(gpu.ctx, name, bytes, usage, location) {
                Ok(b) => made.push(b),
                Err(e) => {
                    for b in made {
                        gpu.memory.free(gpu.ctx, b);
                    }
                    classification.destroy(gpu);
                    return Err(e);
                }
            }
        }
        let ls = LayerSettings {
            layers: sec.layers,
            subintervals: settings.layered.subintervals,
            nbuffer_precision: if settings.layered.nbuffer_half { NBufferPrecision::F16 } else { NBufferPrecision::F32 },
            nbuffer_levels: crate::primary::nbuffer::capped_levels(sec.nbuffer_levels, size, size),
            nbuffers_in_build: false,
            record_capacity: Some(cluster_record_capacity(gpu.scene.map(|s| s.triangle_count).unwrap_or(0))),
            ..LayerSettings::default()
        };
        let triangles = gpu.scene.map(|s| s.triangle_count).unwrap_or(0);
        // The image holds its layers and N-buffers between clusters; its build buffers come and
        // go around each cluster's build (`run`), so the two sets never add up.
        let cluster_image = match LayerImage::new(gpu, "secondary.cluster", size, size, &ls, triangles).and_then(|mut i| {
            i.release_build_buffers(gpu);
            match i.allocate_nbuffers(gpu) {
                Ok(()) => Ok(i),
                Err(e) => {
                    i.destroy(gpu);
                    Err(e)
                }
            }
        }) {
            Ok(i) => i,
            Err(e) => {
                for b in made {
                    gpu.memory.free(gpu.ctx, b);
                }
                classification.destroy(gpu);
                return Err(e);
            }
        };
        let readback = made.pop().expect("five buffers");
        let surface = made.pop().expect("five buffers");
        let cull_stats = made.pop().expect("five buffers");
        let stats = made.pop().expect("five buffers");
        let marks = made.pop().expect("five buffers");
        Ok(Some(SecondaryFrame { classification, marks, stats, cull_stats, surface, readback, cluster_image }))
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
        let image = &frame.cluster_image;
        let mut params = trace_params;
        params.cluster_count = frame.classification.clusters.len() as u32;
        params.cluster_layers = image.settings.layers;
        params.cluster_levels = image.levels;
        params.cluster_size = image.width;
        params.cluster_half = (image.settings.nbuffer_precision == NBufferPrecision::F16) as u32;

        let scene = gpu.scene.ok_or_else(|| crate::error::Error::Settings("no scene: call set_scene first".into()))?;
        let variant = LensVariant::new(settings, scene, false);
        self.trace.ensure(ctx, variant)?;
        // Marked pixels per cluster, to size each cluster's submissions by the pixels it traces.
        let marked = frame.read(gpu)?.0.marked_pixels;
        let size = frame.cluster_image.width;
        let cull_flags = (sec.cull_surface as u32 * culls::CULL_SURFACE) | (sec.cull_normal_cone as u32 * culls::CULL_NORMAL_CONE);
        for (c, info) in frame.classification.clusters.clone().iter().enumerate() {
            // The cluster's compact layered image: cull 1 is the near plane at its closest point.
            let near = if sec.cull_near { info.near } else { (info.near * 1e-3).max(1e-4) };
            let view = RasterView {
                eye: info.eye,
                forward: info.forward,
                up: info.up,
                tan_half_fovy: info.tan_half_fov,
                aspect: 1.0,
                near,
                width: size,
                height: size,
            };
            // Build phase: the build buffers in, the N-buffers out.
            frame.cluster_image.release_nbuffers(gpu);
            primary.render(gpu, &view, &mut frame.cluster_image)?;
            frame.cluster_image.release_build_buffers(gpu);
            merge_timings(timings, &rename(&frame.cluster_image.timings, "secondary/layers"));
            let image = &frame.cluster_image;
            // Bound here, after the build, because the N-buffers are a new buffer each cluster.
            self.arena.reset(ctx)?;
            let records = frame.classification.pixels.as_ref().filter(|_| sec.cull_surface);
            let surface_set = match records {
                Some(r) => Some(self.arena.bind(ctx, &self.surface, 0, &[frame.classification.table.info(), r.info(), frame.surface.info()])?),
                None => None,
            };
            let cull_sets = [
                self.arena.bind(ctx, &self.cull, 0, scene_set_buffers)?,
                self.arena.bind(ctx, &self.cull, 1, &[frame.classification.table.info(), image.layers_info(), frame.surface.info(), frame.cull_stats.info()])?,
            ];
            if cull_flags != 0 {
                let cp = CullParams {
                    cluster: c as u32,
                    size,
                    layers: image.settings.layers,
                    records: frame.classification.total_pixels,
                    flags: cull_flags,
                    ..Default::default()
                };
                let mut rec = gpu.commands.begin(ctx)?;
                rec.barrier();
                if let Some(set) = surface_set {
                    rec.begin_pass(culls::SURFACE_PASS);
                    rec.fill(frame.surface.raw, u32::MAX);
                    rec.barrier();
                    rec.dispatch(&self.surface, &[set], &cp, [cp.records, 1, 1]);
                    rec.end_pass();
                } else {
                    rec.fill(frame.surface.raw, u32::MAX);
                }
                rec.barrier();
                rec.begin_pass(culls::CULL_PASS);
                rec.dispatch(&self.cull, &cull_sets, &cp, [size, size, 1]);
                rec.end_pass();
                rec.barrier();
                merge_timings(timings, &gpu.commands.submit_and_wait(rec)?);
            }
            primary.build_nbuffers(gpu, &mut frame.cluster_image)?;
            merge_timings(timings, &rename(&frame.cluster_image.timings, "secondary/layers"));
            let trace = self.trace.get(variant).expect("built before the clusters");
            let trace_sets = [
                self.arena.bind(ctx, trace, 0, scene_set_buffers)?,
                self.arena.bind(ctx, trace, 1, camera_set)?,
                self.arena.bind(ctx, trace, 2, &frame.set2())?,
            ];
            let count = marked.get(c).copied().unwrap_or(0) as u64;
            if count == 0 {
                continue;
            }
            for (begin, end) in reference::chunks(n, count, settings.rays_per_submission) {
                let mut rec = gpu.commands.begin(ctx)?;
                rec.barrier();
                rec.begin_pass(strace::TRACE_PASS);
                let p = LayeredTraceParams { sample_begin: begin, sample_end: end, cluster: c as u32, ..params };
                rec.dispatch(trace, &trace_sets, &p, [w, h, 1]);
                rec.end_pass();
                merge_timings(timings, &gpu.commands.submit_and_wait(rec)?);
            }
        }
        Ok(())
    }
}

/// Setup records of a cluster image's first build: half the scene's triangles. A virtual view
/// sees part of the scene (the most any cluster used at 800x600: 45% on the teapot, 55% on the
/// dragon, 28% on the water scene); a cluster that needs more grows the buffers to what it
/// asked, 1.125x, and builds again, and the later clusters keep the larger buffers.
fn cluster_record_capacity(triangles: u32) -> u32 {
    (triangles as u64 / 2 + 1024).min(1 << 19) as u32
}

/// `primary/raster_setup` of a cluster's image build becomes `secondary/layers/raster_setup`.
fn rename(t: &[PassTiming], prefix: &str) -> Vec<PassTiming> {
    t.iter()
        .map(|p| PassTiming { name: format!("{prefix}/{}", p.name.rsplit('/').next().unwrap_or(&p.name)), ..p.clone() })
        .collect()
}

impl SecondaryFrame {
    /// Set 2 of the primary and secondary traces: cluster table, the cluster image's layers and
    /// N-buffers, the marks, the statistics.
    pub fn set2(&self) -> [vk::DescriptorBufferInfo; 5] {
        let image = &self.cluster_image;
        [self.classification.table.info(), image.layers_info(), image.nbuffer_info(), self.marks.info(), self.stats.info()]
    }

    /// Records the clearing of the marks and statistics: before the frame's primary trace.
    pub fn record_clear(&self, rec: &crate::vk::Recorder) {
        rec.fill(self.marks.raw, 0);
        rec.fill(self.stats.raw, 0);
        rec.fill(self.cull_stats.raw, 0);
    }

    /// Reads the statistics back (after the frame's last submission).
    pub fn report(&self, gpu: &mut Gpu) -> Result<SecondaryReport> {
        let (stats, culls) = self.read(gpu)?;
        Ok(SecondaryReport {
            specular_pixels: self.classification.specular_pixels,
            clusters: self.classification.clusters.clone(),
            stats,
            culls,
            cluster_image_bytes: self.cluster_image.memory().iter().map(|(_, b)| b).sum(),
        })
    }

    fn read(&self, gpu: &mut Gpu) -> Result<(SecondaryStats, CullStats)> {
        let stat_bytes = (strace::STAT_WORDS * 4) as u64;
        let rec = gpu.commands.begin(gpu.ctx)?;
        rec.barrier();
        let regions = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: stat_bytes }];
        unsafe { gpu.ctx.device.cmd_copy_buffer(rec.cb, self.stats.raw, self.readback.raw, &regions) };
        let regions = [vk::BufferCopy { src_offset: 0, dst_offset: stat_bytes, size: 16 }];
        unsafe { gpu.ctx.device.cmd_copy_buffer(rec.cb, self.cull_stats.raw, self.readback.raw, &regions) };
        rec.barrier_to_host();
        gpu.commands.submit_and_wait(rec)?;
        let words: &[u32] = bytemuck::cast_slice(self.readback.mapped().expect("readback is host-visible"));
        let mut culls = CullStats::default();
        culls.add_words(&words[strace::STAT_WORDS..strace::STAT_WORDS + 4]);
        Ok((SecondaryStats::from_words(&words[..strace::STAT_WORDS]), culls))
    }

    pub fn destroy(self, gpu: &mut Gpu) {
        for b in [self.marks, self.stats, self.cull_stats, self.surface, self.readback] {
            gpu.memory.free(gpu.ctx, b);
        }
        self.cluster_image.destroy(gpu);
        self.classification.destroy(gpu);
    }
}
