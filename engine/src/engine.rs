//! The engine: a Vulkan context, the compiled passes, the scene on the device, and `render`.
//!
//! Drop order (explicit in `Drop`): wait for the device, destroy pipelines, descriptor pool and
//! command pool, free every buffer, drop the allocator; the context (device, messenger,
//! instance) goes last, as the final field.

use ash::vk;

use crate::error::{Error, Result};
use crate::gpu_scene::{self, GpuScene, SceneParams, FLAG_FRESNEL, FLAG_PIXEL_CENTER};
use crate::scene::{Camera, Focus, Scene};
use crate::gpu::Gpu;
use crate::primary::{self, LayerSettings, NBufferPrecision, PrimaryLayers};
use crate::secondary::frame::{SecondaryFrame, SecondaryPasses, SecondaryReport};
use crate::settings::{Glass, PixelFilter, RenderSettings, Tracer};
use crate::vk::commands::{merge_timings, Commands};
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Context, ContextDesc, DeviceInfo, DeviceSelector, Memory, MemoryLocation, MemoryReport, PassTiming, PipelineVariants};
use crate::{reference, resolve};

/// How to create an engine on a device of its own choosing.
#[derive(Clone, Debug, Default)]
pub struct EngineDesc {
    /// Khronos validation layer on, every warning and error recorded (`validation_messages`).
    pub validation: bool,
    pub device: DeviceSelector,
    /// Device memory budget in bytes; `None` for the device's default
    /// (`vk::memory::default_budget`: 3/4 of its largest device-local heap). Every buffer is
    /// checked against it before it is allocated.
    pub memory_budget: Option<u64>,
}

/// A rendered frame, read back to the host.
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Linear RGB, row-major, top row first.
    pub pixels: Vec<[f32; 3]>,
    /// Lens samples whose radiance was NaN or infinite (counted as black). Zero in a sound frame.
    pub nonfinite_samples: u64,
    /// GPU time per named pass, summed over its submissions.
    pub timings: Vec<PassTiming>,
    /// Device memory during the frame, per buffer and in total.
    pub memory: MemoryReport,
    /// The focus distance the frame used (resolved from autofocus where asked).
    pub focus_distance: f32,
    /// Wall-clock time of the whole render on the host, seconds.
    pub wall_seconds: f64,
    /// What building the camera's layered image counted (layered tracer only).
    pub layer_stats: Option<primary::LayerStats>,
    /// What the layered trace pass counted (layered tracer only).
    pub trace_stats: Option<primary::trace::TraceStats>,
    /// What the secondary stage did (layered tracer, scenes with specular materials).
    pub secondary: Option<SecondaryReport>,
}

struct Passes {
    reference_trace: ComputePipeline,
    /// `primary/trace`, one pipeline per `LensVariant` a frame asked for.
    layered_trace: PipelineVariants<primary::trace::LensVariant>,
    resolve: ComputePipeline,
}

pub struct Engine {
    passes: Passes,
    primary: PrimaryLayers,
    secondary: SecondaryPasses,
    arena: DescriptorArena,
    commands: Commands,
    scene: Option<GpuScene>,
    memory: Memory,
    // Last: dropped after everything above has been destroyed.
    ctx: Context,
}

impl Engine {
    pub fn new(desc: &EngineDesc) -> Result<Self> {
        let ctx = Context::new(&ContextDesc { validation: desc.validation, device: desc.device.clone() })?;
        Self::with_context(ctx, desc.memory_budget)
    }

    /// Creates the engine on an application's own instance and device (see
    /// `Context::from_external` for what the device must have enabled).
    ///
    /// # Safety
    /// The handles must be valid and outlive the engine; the engine does not destroy them.
    pub unsafe fn from_external(
        entry: ash::Entry,
        instance: ash::Instance,
        physical_device: vk::PhysicalDevice,
        device: ash::Device,
        queue_family: u32,
        debug_utils: bool,
        memory_budget: Option<u64>,
    ) -> Result<Self> {
        let ctx = unsafe { Context::from_external(entry, instance, physical_device, device, queue_family, debug_utils)? };
        Self::with_context(ctx, memory_budget)
    }

    fn with_context(ctx: Context, budget: Option<u64>) -> Result<Self> {
        let memory = Memory::new(&ctx, budget)?;
        // If a later step fails, everything made so far is destroyed here, so that nothing is
        // left alive when the context destroys the device.
        let mut arena = DescriptorArena::new(&ctx, 64)?;
        let mut commands = match Commands::new(&ctx) {
            Ok(c) => c,
            Err(e) => {
                arena.destroy(&ctx);
                return Err(e);
            }
        };
        let mut made: Vec<ComputePipeline> = Vec::new();
        let mut fail = |made: &mut Vec<ComputePipeline>, e: Error| {
            for p in made.iter_mut() {
                p.destroy(&ctx);
            }
            commands.destroy(&ctx);
            arena.destroy(&ctx);
            e
        };
        let builds: [&dyn Fn(&Context) -> Result<ComputePipeline>; 2] = [&reference::pipeline, &resolve::pipeline];
        for build in builds {
            match build(&ctx) {
                Ok(p) => made.push(p),
                Err(e) => return Err(fail(&mut made, e)),
            }
        }
        let mut primary = match PrimaryLayers::new(&ctx) {
            Ok(p) => p,
            Err(e) => return Err(fail(&mut made, e)),
        };
        let secondary = match SecondaryPasses::new(&ctx) {
            Ok(s) => s,
            Err(e) => {
                primary.destroy(&ctx);
                return Err(fail(&mut made, e));
            }
        };
        let resolve = made.pop().expect("two pipelines");
        let reference_trace = made.pop().expect("two pipelines");
        let layered_trace = PipelineVariants::new(primary::trace::pipeline);
        Ok(Engine { passes: Passes { reference_trace, layered_trace, resolve }, primary, secondary, arena, commands, scene: None, memory, ctx })
    }

    pub fn device_info(&self) -> &DeviceInfo {
        &self.ctx.info
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// Validation-layer messages so far (warnings and errors); empty without validation.
    pub fn validation_messages(&self) -> Vec<String> {
        self.ctx.validation_messages()
    }

    pub fn memory_report(&self) -> MemoryReport {
        self.memory.report()
    }

    /// How long one submission may run before `render` fails with `Error::Timeout` naming its
    /// passes (default `vk::commands::DEFAULT_FENCE_TIMEOUT`, 120 s).
    pub fn set_fence_timeout(&mut self, timeout: std::time::Duration) {
        self.commands.set_timeout(timeout);
    }

    pub fn set_memory_budget(&mut self, budget: Option<u64>) {
        self.memory.set_budget(budget);
    }

    /// Borrowed access to the device, memory, command recording and scene, for stages that own
    /// their passes outside this file (`crate::primary`).
    pub fn gpu(&mut self) -> Gpu<'_> {
        Gpu::new(&self.ctx, &mut self.memory, &self.commands, self.scene.as_ref())
    }

    /// Builds the BVH and uploads the scene, replacing any previous one.
    /// The scene is checked first (`scene::validate`): a scene built through the API with an
    /// index out of range or an absurd value is refused with an error, and the current scene
    /// is kept.
    pub fn set_scene(&mut self, scene: &Scene) -> Result<()> {
        crate::scene::validate::validate_scene(scene, std::path::Path::new("<scene given to set_scene>"))?;
        if let Some(old) = self.scene.take() {
            old.destroy(&self.ctx, &mut self.memory);
        }
        let commands = &self.commands;
        let mut upload = |ctx: &Context, memory: &mut Memory, name: &str, bytes: &[u8]| upload_buffer(ctx, memory, commands, name, bytes);
        self.scene = Some(gpu_scene::build(scene, &self.ctx, &mut self.memory, &mut upload)?);
        Ok(())
    }

    /// Uploads `scene` and renders it from its own camera.
    pub fn render_scene(&mut self, scene: &Scene, settings: &RenderSettings) -> Result<Frame> {
        self.set_scene(scene)?;
        self.render(&scene.camera, settings, None)
    }

    /// The view-axis depth of the surface seen through image point (x, y) by the pinhole
    /// camera, for autofocus.
    pub fn depth_at_pixel(&self, camera: &Camera, width: u32, height: u32, x: f32, y: f32) -> Result<f32> {
        let scene = self.scene.as_ref().ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?;
        if !(x >= 0.0 && y >= 0.0 && x <= width as f32 && y <= height as f32) {
            return Err(Error::Settings(format!("autofocus pixel ({x}, {y}) lies outside the {width}x{height} image")));
        }
        let t = (camera.yfov * 0.5).tan();
        let aspect = width as f32 / height as f32;
        let ndc_x = 2.0 * x / width as f32 - 1.0;
        let ndc_y = 1.0 - 2.0 * y / height as f32;
        let d = camera.forward + ndc_x * t * aspect * camera.right() + ndc_y * t * camera.up;
        let dir = d.normalize();
        let hit = scene
            .bvh
            .intersect(&scene.geometry, camera.position, dir, 0.0, f32::INFINITY)
            .ok_or_else(|| Error::Settings(format!("autofocus pixel ({x}, {y}) sees no surface")))?;
        Ok(hit.t * dir.dot(camera.forward))
    }

    fn scene_params(&self, camera: &Camera, settings: &RenderSettings, focus: f32) -> Result<SceneParams> {
        let scene = self.scene.as_ref().ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?;
        let radius = camera.aperture.radius();
        crate::scene::validate::validate_camera(camera).map_err(Error::Settings)?;
        if !(focus.is_finite() && focus > 0.0) {
            return Err(Error::Settings(format!("focus distance {focus} must be positive and finite")));
        }
        let forward = camera.forward.normalize();
        let right = forward.cross(camera.up).normalize();
        let up = right.cross(forward);
        if !right.is_finite() {
            return Err(Error::Settings("camera up vector is parallel to its view direction".into()));
        }
        let mut p = scene.base_params;
        p.cam_position = camera.position.extend(radius).into();
        p.cam_forward = forward.extend(focus).into();
        p.cam_right = right.extend((camera.yfov * 0.5).tan()).into();
        p.cam_up = up.extend(settings.width as f32 / settings.height as f32).into();
        p.counts[3] = if settings.pixel_filter == PixelFilter::Center { FLAG_PIXEL_CENTER } else { 0 }
            | if settings.glass == Glass::Fresnel { FLAG_FRESNEL } else { 0 };
        p.image = [settings.width, settings.height, settings.lens_samples, settings.seed];
        Ok(p)
    }

    /// Checks `settings`, resolves the focus and writes the scene's parameters uniform (set 0,
    /// binding 7) for a frame of `settings` seen from `camera`, as `render` does first; for
    /// stages driven outside `render` (the secondary stage's tests). Returns the focus distance.
    pub fn prepare_frame_params(&mut self, camera: &Camera, settings: &RenderSettings) -> Result<f32> {
        settings.validate()?;
        let focus = match camera.focus {
            Focus::Distance(d) => d,
            Focus::Pixel { x, y } => self.depth_at_pixel(camera, settings.width, settings.height, x, y)?,
        };
        let params = self.scene_params(camera, settings, focus)?;
        let scene = self.scene.as_mut().expect("checked by scene_params");
        scene.params.mapped_mut().expect("params are host-visible").copy_from_slice(bytemuck::bytes_of(&params));
        Ok(focus)
    }

    /// Renders the current scene from `camera`. `progress`, if given, is called after each
    /// submission with (lens rays done, lens rays in all).
    pub fn render(&mut self, camera: &Camera, settings: &RenderSettings, mut progress: Option<&mut dyn FnMut(u64, u64)>) -> Result<Frame> {
        let started = std::time::Instant::now();
        let focus = self.prepare_frame_params(camera, settings)?;
        self.memory.reset_peaks();
        let (w, h, n) = (settings.width, settings.height, settings.lens_samples);
        let pixels = w as u64 * h as u64;

        let mut timings = Vec::new();
        // The camera's layered image, for the image-space tracer.
        let mut layers = None;
        let mut secondary: Option<SecondaryFrame> = None;
        if settings.tracer == Tracer::Layered {
            let view = primary::trace::layer_view(camera, w, h, primary::trace::guard_band(&settings.layered, w, h));
            let ls = LayerSettings {
                layers: settings.layered.layers,
                subintervals: settings.layered.subintervals,
                nbuffer_precision: if settings.layered.nbuffer_half { NBufferPrecision::F16 } else { NBufferPrecision::F32 },
                nbuffer_levels: primary::nbuffer::capped_levels(settings.layered.nbuffer_levels, view.width, view.height),
                depth_bounds: settings.layered.depth_bounds,
                ..LayerSettings::default()
            };
            let mut gpu = Gpu::new(&self.ctx, &mut self.memory, &self.commands, self.scene.as_ref());
            let mut image = self.primary.build(&mut gpu, &view, &ls)?;
            merge_timings(&mut timings, &image.timings);
            // Only the layers and N-buffers are read from here on: the build's records, bins,
            // histogram and depth ranges go before the secondary stage allocates its own.
            image.release_build_buffers(&mut gpu);
            // The secondary stage, for scenes with mirrors or glass seen as such.
            let specular = self.scene.as_ref().is_some_and(|s| s.materials_diffuse.is_some()) && !settings.all_diffuse;
            if settings.secondary.enabled && specular {
                let margin = (image.width - w) / 2;
                let mut gpu = Gpu::new(&self.ctx, &mut self.memory, &self.commands, self.scene.as_ref());
                match self.secondary.prepare(&mut gpu, &image, margin, settings, &mut timings) {
                    Ok(f) => secondary = f,
                    Err(e) => {
                        image.destroy(&mut gpu);
                        return Err(e);
                    }
                }
            }
            layers = Some(image);
        }
        let variant = primary::trace::LensVariant::new(settings, self.scene.as_ref().expect("checked by prepare_frame_params"), secondary.is_some());
        if let Err(e) = self.passes.layered_trace.ensure(&self.ctx, variant) {
            let mut gpu = Gpu::new(&self.ctx, &mut self.memory, &self.commands, self.scene.as_ref());
            if let Some(sf) = secondary {
                sf.destroy(&mut gpu);
            }
            if let Some(l) = layers {
                l.destroy(&mut gpu);
            }
            return Err(e);
        }
        let ctx = &self.ctx;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let mut frame_buffers: Vec<Buffer> = Vec::new();
        let result = (|| -> Result<Frame> {
            let (accum_name, trace_pipeline, trace_pass) = match settings.tracer {
                Tracer::Reference => ("reference.accum", &self.passes.reference_trace, reference::PASS),
                Tracer::Layered => ("primary.accum", self.passes.layered_trace.get(variant).expect("built above"), primary::trace::PASS),
            };
            // Indices into frame_buffers: 0 accum; with the layers 1 stats, 2 stats readback, 3
            // the stand-in set 2 (secondary stage off); the readback comes last (see below).
            frame_buffers.push(self.memory.create_buffer(ctx, accum_name, pixels * 16, storage, MemoryLocation::GpuOnly)?);
            if layers.is_some() {
                let stat_bytes = (primary::trace::STAT_WORDS * 4) as u64;
                frame_buffers.push(self.memory.create_buffer(ctx, "primary.trace_stats", stat_bytes, storage, MemoryLocation::GpuOnly)?);
                frame_buffers.push(self.memory.create_buffer(ctx, "primary.trace_stats_readback", stat_bytes, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?);
                if secondary.is_none() {
                    frame_buffers.push(self.memory.create_buffer(ctx, "primary.no_clusters", 256, storage, MemoryLocation::GpuOnly)?);
                }
            }
            let accum = &frame_buffers[0];
            self.arena.reset(ctx)?;
            let scene = self.scene.as_ref().expect("checked");
            let scene_set = self.arena.bind(ctx, trace_pipeline, 0, &scene.buffers(settings.all_diffuse))?;
            let pass_set = match &layers {
                None => self.arena.bind(ctx, trace_pipeline, 1, &[accum.info()])?,
                Some(l) => {
                    let stats = &frame_buffers[1];
                    self.arena.bind(ctx, trace_pipeline, 1, &[accum.info(), l.layers_info(), l.bounds_info(), stats.info()])?
                }
            };
            // Set 2 of the layered trace: the clusters it marks, or stand-ins it never reads.
            let cluster_set = match (&layers, &secondary) {
                (None, _) => None,
                (Some(_), Some(sf)) => Some(self.arena.bind(ctx, trace_pipeline, 2, &sf.marks_set())?),
                (Some(_), None) => {
                    let stand_in = &frame_buffers[3];
                    Some(self.arena.bind(ctx, trace_pipeline, 2, &[stand_in.info(); primary::trace::MARKS_SET_BINDINGS])?)
                }
            };
            let resolve_set = self.arena.bind(ctx, &self.passes.resolve, 0, &[accum.info()])?;

            // The reference tracer's submissions are bounded by what their rays may cost (a lens
            // sample sends at most 3 rays: camera, and reflected + refracted at Fresnel glass),
            // not by their count alone; the layered trace's by rays.
            let submissions: Vec<reference::Submission> = match &layers {
                None => reference::submissions(n, w, h, settings.rays_per_submission, 3.0 * scene.bvh.expected_cost()),
                Some(_) => reference::chunks(n, pixels, settings.rays_per_submission)
                    .into_iter()
                    .map(|samples| reference::Submission { samples, rows: (0, h) })
                    .collect(),
            };
            let total_rays = pixels * n as u64;
            for (i, sub) in submissions.into_iter().enumerate() {
                let (begin, end) = sub.samples;
                let mut rec = self.commands.begin(ctx)?;
                if i == 0 {
                    if layers.is_some() {
                        rec.fill(frame_buffers[1].raw, 0);
                    }
                    if let Some(sf) = &secondary {
                        sf.record_clear(&rec);
                    }
                    rec.barrier();
                }
                rec.begin_pass(trace_pass);
                match &layers {
                    None => {
                        let tp = reference::TraceParams { sample_begin: begin, sample_end: end, sample_count: n, row_begin: sub.rows.0 };
                        rec.dispatch(trace_pipeline, &[scene_set, pass_set], &tp, [w, sub.rows.1 - sub.rows.0, 1]);
                    }
                    Some(l) => {
                        let margin = (l.width - w) / 2;
                        let tp = primary::trace::LayeredTraceParams::new(&settings.layered, (begin, end, n), l.levels, (l.width, l.height), margin);
                        let sets = [scene_set, pass_set, cluster_set.expect("bound with the layers")];
                        rec.dispatch(trace_pipeline, &sets, &tp, [w, h, 1]);
                    }
                }
                rec.end_pass();
                merge_timings(&mut timings, &self.commands.submit_and_wait(rec)?);
                if let Some(p) = progress.as_deref_mut() {
                    p(pixels * begin as u64 + w as u64 * sub.rows.1 as u64 * (end - begin) as u64, total_rays);
                }
            }
            if let (Some(sf), Some(l)) = (secondary.as_mut(), layers.as_mut()) {
                let margin = (l.width - w) / 2;
                let tp = primary::trace::LayeredTraceParams::new(&settings.layered, (0, n, n), l.levels, (l.width, l.height), margin);
                // The secondary stage's lens rays start from the primary trace's stored tile
                // bounds: the camera's depth bounds go before the cluster images come (the
                // layers stand in for them in the set).
                {
                    let mut gpu = Gpu::new(ctx, &mut self.memory, &self.commands, self.scene.as_ref());
                    l.release_bounds(&mut gpu);
                }
                let camera_set = [accum.info(), l.layers_info(), l.layers_info(), frame_buffers[1].info()];
                let scene_buffers = scene.buffers(settings.all_diffuse);
                let mut gpu = Gpu::new(ctx, &mut self.memory, &self.commands, self.scene.as_ref());
                self.secondary.run(&mut gpu, &mut self.primary, sf, &scene_buffers, &camera_set, tp, settings, &mut timings)?;
            }
            // What the secondary stage and the layers have to say, read before they go: the
            // readback is allocated after them, so that it never adds to the frame's peak.
            let secondary_report = match secondary.take() {
                Some(sf) => {
                    let mut gpu = Gpu::new(ctx, &mut self.memory, &self.commands, self.scene.as_ref());
                    let report = sf.report(&mut gpu);
                    sf.destroy(&mut gpu);
                    Some(report?)
                }
                None => None,
            };
            let layer_stats = layers.as_ref().map(|l| l.stats);
            if let Some(l) = layers.take() {
                let mut gpu = Gpu::new(ctx, &mut self.memory, &self.commands, self.scene.as_ref());
                l.destroy(&mut gpu);
            }
            let readback = self.memory.create_buffer(ctx, "readback", pixels * 16, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
            frame_buffers.push(readback);
            let (accum, readback) = (&frame_buffers[0], frame_buffers.last().expect("just pushed"));
            let mut rec = self.commands.begin(ctx)?;
            rec.barrier();
            rec.begin_pass(resolve::PASS);
            let rp = resolve::ResolveParams { pixel_count: pixels as u32, sample_count: n, _pad: [0; 2] };
            rec.dispatch_linear(&self.passes.resolve, &[resolve_set], &rp, pixels);
            rec.end_pass();
            rec.barrier();
            rec.copy_buffer(accum.raw, readback.raw, pixels * 16);
            if layer_stats.is_some() {
                rec.copy_buffer(frame_buffers[1].raw, frame_buffers[2].raw, (primary::trace::STAT_WORDS * 4) as u64);
            }
            rec.barrier_to_host();
            merge_timings(&mut timings, &self.commands.submit_and_wait(rec)?);

            let raw: &[[f32; 4]] = bytemuck::cast_slice(readback.mapped().expect("readback is host-visible"));
            let nonfinite_samples = raw.iter().map(|p| p[3] as u64).sum();
            let trace_stats = layer_stats.map(|_| {
                let words: &[u32] = bytemuck::cast_slice(frame_buffers[2].mapped().expect("host-visible"));
                primary::trace::TraceStats::from_words(words)
            });
            Ok(Frame {
                width: w,
                height: h,
                pixels: raw.iter().map(|p| [p[0], p[1], p[2]]).collect(),
                nonfinite_samples,
                timings: std::mem::take(&mut timings),
                memory: self.memory.report(),
                focus_distance: focus,
                wall_seconds: started.elapsed().as_secs_f64(),
                layer_stats,
                trace_stats,
                secondary: secondary_report,
            })
        })();
        for b in frame_buffers {
            self.memory.free(ctx, b);
        }
        let mut gpu = Gpu::new(&self.ctx, &mut self.memory, &self.commands, self.scene.as_ref());
        if let Some(sf) = secondary {
            sf.destroy(&mut gpu);
        }
        if let Some(l) = layers {
            l.destroy(&mut gpu);
        }
        result
    }
}

/// Copies `bytes` into a new device-local storage buffer through a staging buffer.
fn upload_buffer(ctx: &Context, memory: &mut Memory, commands: &Commands, name: &str, bytes: &[u8]) -> Result<Buffer> {
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
    let buffer = memory.create_buffer(ctx, name, bytes.len() as u64, usage, MemoryLocation::GpuOnly)?;
    if bytes.is_empty() {
        return Ok(buffer);
    }
    let staging_name = format!("{name}.staging");
    let mut staging = match memory.create_buffer(ctx, &staging_name, bytes.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC, MemoryLocation::CpuToGpu) {
        Ok(s) => s,
        Err(e) => {
            memory.free(ctx, buffer);
            return Err(e);
        }
    };
    staging.mapped_mut().expect("staging is host-visible")[..bytes.len()].copy_from_slice(bytes);
    let result = (|| {
        let rec = commands.begin(ctx)?;
        rec.copy_buffer(staging.raw, buffer.raw, bytes.len() as u64);
        rec.barrier();
        commands.submit_and_wait(rec)
    })();
    memory.free(ctx, staging);
    match result {
        Ok(_) => Ok(buffer),
        Err(e) => {
            memory.free(ctx, buffer);
            Err(e)
        }
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        let ctx = &self.ctx;
        // A submission timed out and may still be running (lavapipe has no watchdog): nothing
        // it might use is destroyed, everything is leaked (Error::Timeout says the engine is
        // done); waiting here would be the very hang the timeout exists to avoid.
        if ctx.is_abandoned() {
            self.memory.abandon();
            return;
        }
        unsafe {
            let _ = ctx.device.device_wait_idle();
        }
        self.passes.reference_trace.destroy(ctx);
        self.passes.layered_trace.destroy(ctx);
        self.passes.resolve.destroy(ctx);
        self.primary.destroy(ctx);
        self.secondary.destroy(ctx);
        self.arena.destroy(ctx);
        self.commands.destroy(ctx);
        if let Some(s) = self.scene.take() {
            s.destroy(ctx, &mut self.memory);
        }
        self.memory.destroy();
    }
}
