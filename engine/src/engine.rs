//! The engine: a Vulkan context, the compiled passes, the scene on the device, and `render`.
//!
//! Place in the frame: on top. `render` runs the frame's steps in order, each a method below
//! named for its step of the paper's Fig. 4: the camera's layered image with its depth bounds
//! (primary layers, N-buffers), the classification of its specular pixels, the primary trace
//! (which also marks the clusters each lens ray reaches, so the classification runs first),
//! per cluster its layered image and trace, the resolve, the readback and the statistics. A
//! frame's buffers live in `FrameBuffers` and the stages' frame objects, and are freed when they
//! drop, however the frame ends.
//!
//! Ownership: every GPU object frees itself when dropped and keeps a `Context` handle, so the
//! device goes last whatever the order; `Drop` for the engine only waits for the device first.

use ash::vk;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::gpu_scene::{self, GpuScene, SceneParams, FLAG_FRESNEL, FLAG_FRESNEL_PAIRED, FLAG_PIXEL_CENTER};
use crate::primary::tile_classes::TilePlan;
use crate::primary::trace::{LayeredTraceParams, LensVariant, TraceStats};
use crate::primary::{self, LayerImage, LayerSettings, LayerStats, PrimaryLayers};
use crate::scene::{Camera, Focus, Scene};
use crate::secondary::frame::{SecondaryFrame, SecondaryPasses, SecondaryReport};

mod parts;
use crate::settings::{Glass, PixelFilter, RenderSettings, Tracer};
use crate::vk::commands::{merge_timings, Commands, Recorder};
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{transfer, Buffer, Grid, ComputePipeline, Context, ContextDesc, DeviceInfo, DeviceSelector, Memory, MemoryLocation, MemoryReport, PassTiming, PipelineVariants};
use crate::{progressive, reference, resolve, submissions};

/// How to create an engine on a device of its own choosing.
#[derive(Clone, Debug, Default)]
pub struct EngineDesc {
    /// Khronos validation layer on, every warning and error recorded (`validation_messages`).
    pub validation: bool,
    /// Which device to run on (`DeviceSelector::Best` by default).
    pub device: DeviceSelector,
    /// Device memory budget in bytes; `None` for the device's default
    /// (`vk::memory::default_budget`: 3/4 of its largest device-local heap). Every buffer is
    /// checked against it before it is allocated.
    pub memory_budget: Option<u64>,
}

/// A rendered frame, read back to the host.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Width of the image, pixels.
    pub width: u32,
    /// Height of the image, pixels.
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
    pub layer_stats: Option<LayerStats>,
    /// What the layered trace pass counted (layered tracer only).
    pub trace_stats: Option<TraceStats>,
    /// What the secondary stage did (layered tracer, scenes with specular materials); of the
    /// last part where the frame was rendered in parts.
    pub secondary: Option<SecondaryReport>,
    /// Parts of its lens samples the frame was rendered in: 1, or more where a later bounce
    /// sent more rays than its queue holds (`SecondarySettings::bounce_rays`).
    pub parts: u32,
}

struct Passes {
    reference_trace: ComputePipeline,
    /// `primary/trace`, one pipeline per `LensVariant` a frame asked for.
    layered_trace: PipelineVariants<LensVariant>,
    /// `primary/tile_bounds`, built for the same variants as `layered_trace`.
    tile_bounds: PipelineVariants<LensVariant>,
    /// `primary/specular_blocks` and `primary/tile_classes`, for the frames whose trace runs
    /// by tile classes (`LayeredSettings::tile_classes`).
    specular_blocks: PipelineVariants<LensVariant>,
    tile_classes: PipelineVariants<LensVariant>,
    resolve: ComputePipeline,
    texel_shading: primary::texel_shading::TexelShading,
}

/// The renderer: a device context, the pipelines of every pass, the scene on the device and the
/// memory it allocates from. Create it once, set a scene, render frames; every GPU object is
/// freed when it drops.
pub struct Engine {
    passes: Passes,
    primary: PrimaryLayers,
    secondary: SecondaryPasses,
    arena: DescriptorArena,
    commands: Commands,
    scene: Option<GpuScene>,
    memory: Memory,
    /// The sums of a `lens_sample_range` frame, kept for the range that continues it.
    carried: Option<Buffer>,
    ctx: Context,
}

/// The buffers of one frame that the engine itself owns, by name; freed when dropped.
struct FrameBuffers {
    /// Per pixel, the radiance summed over its lens samples and the count of non-finite ones.
    accum: Buffer,
    /// The layered trace's own (layered tracer only).
    layered: Option<LayeredTraceBuffers>,
}

struct LayeredTraceBuffers {
    /// The primary trace's counters (`TraceStats`), and their host-visible copy.
    stats: Buffer,
    stats_readback: Buffer,
    /// Set 2 of the primary trace when the secondary stage is off: the marks' bindings, which
    /// the trace then never reads, all pointed at this.
    no_clusters: Option<Buffer>,
    /// The tiles' bounds (`primary/tile_bounds`) when the secondary stage is off; with it on,
    /// its frame holds them, for `secondary/spawn`.
    tile_bounds: Option<Buffer>,
    /// The tiles' classes and list, when the trace runs by tile classes (`classified`).
    tile_classes: Option<primary::tile_classes::TileClassBuffers>,
}

impl LayeredTraceBuffers {
    /// The buffer of the tiles' bounds: the trace's own, or the secondary stage's.
    fn tile_bounds<'a>(&'a self, layered: &'a LayeredFrame) -> &'a Buffer {
        match (&self.tile_bounds, &layered.secondary) {
            (Some(b), _) => b,
            (None, Some(sf)) => &sf.tile_bounds,
            (None, None) => unreachable!("allocated without a secondary stage"),
        }
    }
}

/// The camera's layered image and the secondary stage's frame, while a frame of the layered
/// tracer runs.
struct LayeredFrame {
    layers: LayerImage,
    /// The diffuse texels' shading (`LayeredSettings::shade_texels`), until the primary trace
    /// is done.
    texel_shade: Option<Buffer>,
    /// `None`: no secondary stage (off, no specular material, or no specular pixel in view).
    secondary: Option<SecondaryFrame>,
}

impl LayeredFrame {
    /// The guard band of the camera's layered image.
    fn margin(&self, width: u32) -> u32 {
        guard_margin(&self.layers, width)
    }

    /// The primary trace's parameters for lens samples [begin, end) of the frame's.
    fn trace_params(&self, settings: &RenderSettings, (begin, end): (u32, u32)) -> LayeredTraceParams {
        let l = &self.layers;
        LayeredTraceParams::new(&settings.layered, (begin, end, settings.lens_samples), l.levels, (l.width, l.height), self.margin(settings.width))
    }
}

impl Engine {
    /// Creates the engine on a device it picks itself (`EngineDesc::device`), with its own instance,
    /// and builds the passes' pipelines (specialized variants on first use).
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
        // What is made before a step fails is dropped with its owner.
        Ok(Engine {
            passes: Passes {
                reference_trace: reference::pipeline(&ctx)?,
                layered_trace: PipelineVariants::new(primary::trace::pipeline),
                tile_bounds: PipelineVariants::new(primary::tile_bounds::pipeline),
                specular_blocks: PipelineVariants::new(primary::tile_classes::blocks_pipeline),
                tile_classes: PipelineVariants::new(primary::tile_classes::pipeline),
                resolve: resolve::pipeline(&ctx)?,
                texel_shading: primary::texel_shading::TexelShading::new(&ctx)?,
            },
            primary: PrimaryLayers::new(&ctx)?,
            secondary: SecondaryPasses::new(&ctx)?,
            arena: DescriptorArena::new(&ctx, 64)?,
            commands: Commands::new(&ctx)?,
            scene: None,
            memory: Memory::new(&ctx, budget)?,
            carried: None,
            ctx,
        })
    }

    /// The device the engine runs on, as listed to the user.
    pub fn device_info(&self) -> &DeviceInfo {
        &self.ctx.info
    }

    /// The Vulkan context (instance, device, queue), for an application that records its own work
    /// on the engine's device (`dofray view` presents through it).
    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// Validation-layer messages so far (warnings and errors); empty without validation.
    pub fn validation_messages(&self) -> Vec<String> {
        self.ctx.validation_messages()
    }

    /// Device memory now and at its peak, per buffer name.
    pub fn memory_report(&self) -> MemoryReport {
        self.memory.report()
    }

    /// How long one submission may run before `render` fails with `Error::Timeout` naming its
    /// passes (default `vk::commands::DEFAULT_FENCE_TIMEOUT`, 120 s).
    pub fn set_fence_timeout(&mut self, timeout: std::time::Duration) {
        self.commands.set_timeout(timeout);
    }

    /// Replaces the device memory budget, bytes (`None`: the device's default); checked at the next
    /// allocation.
    pub fn set_memory_budget(&mut self, budget: Option<u64>) {
        self.memory.set_budget(budget);
    }

    /// Borrowed access to the device, memory, command recording and scene, for stages that own
    /// their passes outside this file (`crate::primary`).
    pub fn gpu(&self) -> Gpu<'_> {
        Gpu::new(&self.ctx, &self.memory, &self.commands, self.scene.as_ref())
    }

    /// Builds the BVH and uploads the scene, replacing any previous one.
    /// The scene is checked first (`scene::validate`): a scene built through the API with an
    /// index out of range or an absurd value is refused with an error, and the current scene
    /// is kept.
    pub fn set_scene(&mut self, scene: &Scene) -> Result<()> {
        crate::scene::validate::validate_scene(scene, std::path::Path::new("<scene given to set_scene>"))?;
        // The old scene's buffers go before the new one's come.
        self.scene = None;
        let (ctx, memory, commands) = (&self.ctx, &self.memory, &self.commands);
        let mut upload = |name: &str, bytes: &[u8]| transfer::upload(ctx, memory, commands, name, bytes);
        self.scene = Some(gpu_scene::build(scene, memory, &mut upload)?);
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
            | if settings.glass == Glass::Fresnel { FLAG_FRESNEL } else { 0 }
            | if settings.fresnel_paired() { FLAG_FRESNEL_PAIRED } else { 0 };
        p.image = [settings.width, settings.height, settings.lens_samples, settings.seed];
        Ok(p)
    }

    /// Checks `settings`, resolves the focus and writes the scene's parameters uniform (set 0,
    /// binding 7) and its lens table (binding 8, `lens_table`) for a frame of `settings` seen
    /// from `camera`, as `render` does first; for stages driven outside `render` (the secondary
    /// stage's tests). Returns the focus distance.
    pub fn prepare_frame_params(&mut self, camera: &Camera, settings: &RenderSettings) -> Result<f32> {
        settings.validate()?;
        let focus = match camera.focus {
            Focus::Distance(d) => d,
            Focus::Pixel { x, y } => self.depth_at_pixel(camera, settings.width, settings.height, x, y)?,
        };
        let params = self.scene_params(camera, settings, focus)?;
        let scene = self.scene.as_mut().expect("checked by scene_params");
        let (ctx, memory, commands) = (&self.ctx, &self.memory, &self.commands);
        let mut write = |buffer: &Buffer, bytes: &[u8]| transfer::write(ctx, memory, commands, buffer, 0, bytes, "scene.lens_table.staging");
        let mut upload = |name: &str, bytes: &[u8]| transfer::upload(ctx, memory, commands, name, bytes);
        scene.lens_table.update(settings.lens_samples, settings.seed, &mut write, &mut upload)?;
        scene.params.mapped_mut().expect("params are host-visible").copy_from_slice(bytemuck::bytes_of(&params));
        Ok(focus)
    }

    /// Renders the current scene from `camera`. `progress`, if given, is called after each
    /// submission with (lens rays done, lens rays in all).
    pub fn render(&mut self, camera: &Camera, settings: &RenderSettings, progress: Option<&mut dyn FnMut(u64, u64)>) -> Result<Frame> {
        if settings.tracer == Tracer::Layered && settings.bounces > 1 {
            // A later bounce may send more rays than its queue holds: then the frame is
            // rendered again in parts of its lens samples (parts.rs).
            return self.render_in_parts(camera, settings, progress);
        }
        Ok(self.render_range(camera, settings, progress)?.0)
    }

    /// `render` of the settings' range of lens samples in one go; with it the rays a later
    /// bounce's queue was asked to hold past its capacity (then the frame is incomplete), and
    /// that capacity.
    fn render_range<'p>(&mut self, camera: &Camera, settings: &RenderSettings, progress: Option<&mut (dyn FnMut(u64, u64) + 'p)>) -> Result<(Frame, Option<(u64, u32)>)> {
        let started = std::time::Instant::now();
        let focus = self.prepare_frame_params(camera, settings)?;
        self.memory.reset_peaks();
        let mut timings = Vec::new();
        let mut layered = match settings.tracer {
            Tracer::Reference => None,
            Tracer::Layered => {
                let layers = self.camera_layers(camera, settings, &mut timings)?;
                let secondary = self.classify(&layers, settings, &mut timings)?;
                let texel_shade = self.shade_texels(&layers, settings, &mut timings)?;
                Some(LayeredFrame { layers, texel_shade, secondary })
            }
        };
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        let variant = LensVariant::new(settings, scene, layered.as_ref().is_some_and(|l| l.secondary.is_some()));
        self.passes.layered_trace.ensure(&self.ctx, variant)?;
        if layered.is_some() {
            self.passes.tile_bounds.ensure(&self.ctx, variant)?;
        }
        if classified(settings) {
            for v in primary::tile_classes::kernels(LensVariant { tile_list: true, ..variant }).0 {
                self.passes.layered_trace.ensure(&self.ctx, v)?;
            }
            if variant.specular {
                self.passes.specular_blocks.ensure(&self.ctx, variant)?;
            }
            self.passes.tile_classes.ensure(&self.ctx, variant)?;
        }
        let mut buffers = self.frame_buffers(settings, layered.as_ref())?;
        let plan = self.primary_trace(settings, variant, &mut buffers, layered.as_ref(), progress, &mut timings)?;
        // The tiles' classes serve the primary trace alone: gone before the clusters come.
        if let Some(t) = buffers.layered.as_mut() {
            t.tile_classes = None;
        }
        if let Some(l) = layered.as_mut() {
            l.texel_shade = None;
            self.cluster_trace(settings, &buffers, l, &mut timings)?;
        }
        let overflow = layered.as_ref().and_then(|l| l.secondary.as_ref()).and_then(|sf| sf.bounce_overflow());
        // What the secondary stage and the layers have to say, read before they go: the
        // readback is allocated after them, so that it never adds to the frame's peak.
        let secondary = match layered.as_mut().and_then(|l| l.secondary.take()) {
            Some(sf) => Some(sf.report(&mut self.gpu())?),
            None => None,
        };
        let layer_stats = layered.take().map(|l| l.layers.stats);
        let readback = self.resolve_and_read_back(settings, &buffers, &mut timings)?;
        let (pixels, nonfinite_samples) = decode_pixels(&readback);
        let trace_stats = buffers.layered.as_ref().map(|t| {
            let mut stats = TraceStats::from_words(bytemuck::cast_slice(t.stats_readback.mapped().expect("readback is host-visible")));
            if let Some(p) = &plan {
                use primary::tile_classes::{TILE_MISSES, TILE_SHORT, TILE_SPECULAR};
                stats.classified_tiles = p.tiles;
                stats.plain_tiles = p.tiles_with(TILE_SPECULAR, true);
                stats.unit_walk_tiles = p.tiles_with(TILE_SHORT, false);
                stats.miss_tiles = p.tiles_with(TILE_MISSES, false);
            }
            stats
        });
        let frame = Frame {
            width: settings.width,
            height: settings.height,
            pixels,
            nonfinite_samples,
            timings,
            // Taken while the frame's buffers (and the readback) are still held.
            memory: self.memory.report(),
            focus_distance: focus,
            wall_seconds: started.elapsed().as_secs_f64(),
            layer_stats,
            trace_stats,
            secondary,
            parts: 1,
        };
        if progressive::carries(settings.lens_sample_range, settings.lens_samples) {
            self.carried = Some(buffers.accum);
        }
        Ok((frame, overflow))
    }

    /// Primary layers and N-buffers: the camera's guard-banded layered image with its depth
    /// bounds; only the layers and the bounds are read from here on, so the build's records,
    /// bins, histogram and depth ranges go before the secondary stage allocates its own.
    fn camera_layers(&mut self, camera: &Camera, settings: &RenderSettings, timings: &mut Vec<PassTiming>) -> Result<LayerImage> {
        let (w, h) = (settings.width, settings.height);
        let view = primary::trace::layer_view(camera, w, h, primary::trace::guard_band(&settings.layered, w, h));
        let ls = LayerSettings::for_camera(&settings.layered, view.width, view.height);
        let mut gpu = Gpu::new(&self.ctx, &self.memory, &self.commands, self.scene.as_ref());
        let mut image = self.primary.build(&mut gpu, &view, &ls)?;
        merge_timings(timings, &image.timings);
        image.release_build_buffers();
        Ok(image)
    }

    /// Shading once per layer texel (`LayeredSettings::shade_texels` above 0): the diffuse
    /// texels' shading for the primary trace; `None` when off.
    fn shade_texels(&mut self, layers: &LayerImage, settings: &RenderSettings, timings: &mut Vec<PassTiming>) -> Result<Option<Buffer>> {
        let n = settings.layered.shade_texels;
        if n == 0 {
            return Ok(None);
        }
        let margin = guard_margin(layers, settings.width);
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        let buffers = scene.buffers(settings.all_diffuse);
        let mut gpu = Gpu::new(&self.ctx, &self.memory, &self.commands, Some(scene));
        Ok(Some(self.passes.texel_shading.shade(&mut gpu, &buffers, layers, margin, n, timings)?))
    }

    /// Classification: the camera's specular pixels in clusters and the secondary stage's
    /// buffers, for scenes with mirrors or glass seen as such; `None` without any.
    fn classify(&mut self, layers: &LayerImage, settings: &RenderSettings, timings: &mut Vec<PassTiming>) -> Result<Option<SecondaryFrame>> {
        let specular = self.scene.as_ref().is_some_and(|s| s.materials_diffuse.is_some()) && !settings.all_diffuse;
        if !(settings.secondary.enabled && specular) {
            return Ok(None);
        }
        let margin = guard_margin(layers, settings.width);
        let mut gpu = Gpu::new(&self.ctx, &self.memory, &self.commands, self.scene.as_ref());
        self.secondary.prepare(&mut gpu, layers, margin, settings, timings)
    }

    /// The frame's own buffers: the accumulation, and with the layers the trace's counters
    /// (and the stand-in of set 2 when there is no secondary stage).
    fn frame_buffers(&mut self, settings: &RenderSettings, layered: Option<&LayeredFrame>) -> Result<FrameBuffers> {
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let pixels = settings.width as u64 * settings.height as u64;
        let accum_name = if layered.is_some() { "primary.accum" } else { "reference.accum" };
        let first = settings.lens_sample_range.map_or(0, |r| r.0);
        let accum = progressive::accumulation(&mut self.carried, &self.memory, first, accum_name, pixels * 16, storage)?;
        let layered = match layered {
            None => None,
            Some(l) => {
                let stat_bytes = (primary::trace::STAT_WORDS * 4) as u64;
                let stats = self.memory.create_buffer("primary.trace_stats", stat_bytes, storage, MemoryLocation::GpuOnly)?;
                let stats_readback =
                    self.memory.create_buffer("primary.trace_stats_readback", stat_bytes, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
                let (no_clusters, tile_bounds) = match l.secondary {
                    None => {
                        let bytes = primary::tile_bounds::buffer_bytes(settings.width, settings.height, settings.layered.sectors);
                        (
                            Some(self.memory.create_buffer("primary.no_clusters", 256, storage, MemoryLocation::GpuOnly)?),
                            Some(self.memory.create_buffer("primary.tile_bounds", bytes, storage, MemoryLocation::GpuOnly)?),
                        )
                    }
                    Some(_) => (None, None),
                };
                let tile_classes = match classified(settings) {
                    true => Some(primary::tile_classes::TileClassBuffers::new(&self.memory, settings.width, settings.height, (l.layers.width, l.layers.height))?),
                    false => None,
                };
                Some(LayeredTraceBuffers { stats, stats_readback, no_clusters, tile_bounds, tile_classes })
            }
        };
        Ok(FrameBuffers { accum, layered })
    }

    /// Primary trace: every lens sample of every pixel, through the reference tracer's BVH or
    /// against the camera's layered image (marking the clusters its specular hits reach), in
    /// submissions of bounded cost; by tile classes (`classified`), each submission runs its
    /// band's tiles with the kernels of their classes (`tile_classes::kernel_variant`), and then
    /// the plan of the frame's tiles.
    fn primary_trace(
        &self,
        settings: &RenderSettings,
        variant: LensVariant,
        buffers: &mut FrameBuffers,
        layered: Option<&LayeredFrame>,
        mut progress: Option<&mut (dyn FnMut(u64, u64) + '_)>,
        timings: &mut Vec<PassTiming>,
    ) -> Result<Option<TilePlan>> {
        let (w, h, n) = (settings.width, settings.height, settings.lens_samples);
        let pixels = w as u64 * h as u64;
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        self.arena.reset()?;
        // The reference tracer's submissions are bounded by what their rays may cost, not by
        // their count alone (the layered trace's by rays). A lens sample sends the camera ray
        // and, as an estimate, two rays a bounce (reflected and refracted at Fresnel glass):
        // three at one bounce. With deeper paths in the Fresnel mode a tree of paths (through
        // every interface of a closed object, both ways) costs more, 8 rays a bounce: the
        // estimate that keeps the glass dragon's samples within lavapipe's loop budget
        // (`submissions::LOOP_ITERATIONS_PER_DISPATCH`).
        let per_bounce = if settings.glass == Glass::Fresnel && settings.bounces > 1 { 8.0 } else { 2.0 };
        let rays_per_sample = 1.0 + per_bounce * settings.bounces as f64;
        let limits = match layered {
            None => reference::limits(settings.rays_per_submission, rays_per_sample * scene.bvh.expected_cost()),
            Some(_) => primary::trace::limits(settings.rays_per_submission),
        };
        // A progressive frame's range of lens samples (`RenderSettings::lens_sample_range`) is
        // split as a frame of that many samples would be, from its first.
        let (first, last) = settings.lens_sample_range.unwrap_or((0, n));
        let submissions: Vec<_> = submissions::submissions(last - first, w, h, limits).into_iter().map(|s| s.starting_at(first)).collect();
        // By tile classes, the classes come first, in a submission of their own that also
        // clears what the trace adds to and computes the tiles' bounds.
        let plan = match layered {
            Some(l) if buffers.layered.as_ref().is_some_and(|t| t.tile_classes.is_some()) => {
                let bands: Vec<(u32, u32)> = submissions.iter().map(|s| s.rows).collect();
                Some(self.classify_tiles(settings, variant, buffers, l, &bands, timings)?)
            }
            _ => None,
        };
        let buffers = &*buffers;
        // The pipelines a submission dispatches, each with its sets: one, or by tile classes
        // the one and then each class's kernel over listed tiles.
        let kernels: Vec<(&ComputePipeline, Vec<vk::DescriptorSet>)> = match layered {
            None => {
                let pipeline = &self.passes.reference_trace;
                let scene_set = self.arena.bind(pipeline, 0, &scene.buffers(settings.all_diffuse))?;
                vec![(pipeline, vec![scene_set, self.arena.bind(pipeline, 1, &[buffers.accum.info()])?])]
            }
            Some(l) => {
                // The whole band's grid first (a band the list could not hold takes it too).
                let mut variants = vec![variant];
                if plan.is_some() {
                    variants.extend(primary::tile_classes::kernels(LensVariant { tile_list: true, ..variant }).0);
                }
                let mut kernels = Vec::new();
                for v in variants {
                    let pipeline = self.passes.layered_trace.get(v).expect("ensured by render");
                    kernels.push((pipeline, self.layered_trace_sets(pipeline, settings, buffers, l)?));
                }
                kernels
            }
        };
        let pass = if layered.is_some() { primary::trace::PASS } else { reference::PASS };
        let total_rays = pixels * n as u64;
        for (i, sub) in submissions.into_iter().enumerate() {
            let (begin, end) = sub.samples;
            let mut rec = self.commands.begin(&self.ctx)?;
            if i == 0 && plan.is_none() {
                self.record_trace_prologue(&mut rec, settings, variant, buffers, layered)?;
            }
            match (layered, plan.as_ref().and_then(|p| p.band(sub.rows))) {
                (None, _) => {
                    let tp = reference::TraceParams { sample_begin: begin, sample_end: end, sample_count: n, row_begin: sub.rows.0, row_end: sub.rows.1, bounces: settings.bounces };
                    let (pipeline, sets) = &kernels[0];
                    rec.pass_without_barrier(pass, pipeline, sets, &tp, Grid::Threads([w, sub.rows.1 - sub.rows.0, 1]));
                }
                (Some(l), None) => {
                    let base = [0, sub.rows.0 / primary::trace::LENS_TILE, 0];
                    let grid = Grid::From { base, invocations: [w, sub.rows.1 - sub.rows.0, 1] };
                    let (pipeline, sets) = &kernels[0];
                    rec.pass_without_barrier(pass, pipeline, sets, &l.trace_params(settings, (begin, end)), grid);
                }
                (Some(l), Some(band)) => {
                    // The kernels write the accumulation of different tiles: no barrier
                    // between them.
                    let tile = primary::trace::LENS_TILE;
                    for ((pipeline, sets), &(offset, count)) in kernels[1..].iter().zip(&band.kernels) {
                        for (base, n) in primary::tile_classes::list_dispatches(offset, count) {
                            let grid = Grid::From { base, invocations: [n * tile, tile, 1] };
                            rec.pass_without_barrier(pass, pipeline, sets, &l.trace_params(settings, (begin, end)), grid);
                        }
                    }
                }
            }
            merge_timings(timings, &self.commands.submit_and_wait(rec)?);
            if let Some(p) = progress.as_deref_mut() {
                p(pixels * begin as u64 + w as u64 * sub.rows.1 as u64 * (end - begin) as u64, total_rays);
            }
        }
        Ok(plan)
    }

    /// Sets 0 to 2 of `primary/trace` (`pipeline`, one of its variants) for a frame.
    fn layered_trace_sets(&self, pipeline: &ComputePipeline, settings: &RenderSettings, buffers: &FrameBuffers, l: &LayeredFrame) -> Result<Vec<vk::DescriptorSet>> {
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        let t = buffers.layered.as_ref().expect("a layered frame has its trace buffers");
        let scene_set = self.arena.bind(pipeline, 0, &scene.buffers(settings.all_diffuse))?;
        // Binding 4: the texels' shading, or the counters as a stand-in it never reads; binding
        // 7: the tile list, or the same stand-in.
        let shade = l.texel_shade.as_ref().unwrap_or(&t.stats).info();
        let list = t.tile_classes.as_ref().map_or(&t.stats, |c| &c.list).info();
        let bounds = t.tile_bounds(l).info();
        let pass_set = self.arena.bind(pipeline, 1, &[buffers.accum.info(), l.layers.layers_info(), l.layers.bounds_info(), t.stats.info(), shade, bounds, l.layers.bounds_info(), list])?;
        // Set 2: the clusters it marks, or stand-ins it never reads.
        let cluster_set = match (&l.secondary, &t.no_clusters) {
            (Some(sf), _) => self.arena.bind(pipeline, 2, &sf.marks_set())?,
            (None, Some(stand_in)) => self.arena.bind(pipeline, 2, &[stand_in.info(); primary::trace::MARKS_SET_BINDINGS])?,
            (None, None) => unreachable!("a stand-in is allocated without a secondary stage"),
        };
        Ok(vec![scene_set, pass_set, cluster_set])
    }

    /// `primary/specular_blocks` and `primary/tile_classes` in a submission of their own, after
    /// what the trace's first submission would record before it (the counters and marks
    /// cleared, `primary/tile_bounds`); then the list of each band's tiles (`bands`, the
    /// submissions' rows) by the classes read back.
    fn classify_tiles(&self, settings: &RenderSettings, variant: LensVariant, buffers: &mut FrameBuffers, l: &LayeredFrame, bands: &[(u32, u32)], timings: &mut Vec<PassTiming>) -> Result<TilePlan> {
        use primary::tile_classes::{block_grid, kernels, plan, tile_grid, BLOCKS_PASS, PASS};
        let (tx, ty) = tile_grid(settings.width, settings.height);
        let tiles = (tx * ty) as usize;
        {
            let t = buffers.layered.as_ref().expect("a layered frame has its trace buffers");
            let c = t.tile_classes.as_ref().expect("allocated by tile classes");
            let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
            let mut rec = self.commands.begin(&self.ctx)?;
            self.record_trace_prologue(&mut rec, settings, variant, buffers, Some(l))?;
            let params = l.trace_params(settings, (0, settings.lens_samples));
            let lens = lens_trace_bindings(buffers, l);
            // Without specular materials no tile is specular: the blocks are not flagged (nor read).
            if variant.specular {
                let blocks = self.passes.specular_blocks.get(variant).expect("ensured by render");
                let scene_set = self.arena.bind(blocks, 0, &scene.buffers(settings.all_diffuse))?;
                let set = self.arena.bind(blocks, 1, &[lens[0], lens[1], lens[2], lens[3], c.blocks.info()])?;
                let (bx, by) = block_grid((l.layers.width, l.layers.height));
                rec.pass(BLOCKS_PASS, blocks, &[scene_set, set], &params, Grid::Linear(bx as u64 * by as u64));
            }
            let classes = self.passes.tile_classes.get(variant).expect("ensured by render");
            let scene_set = self.arena.bind(classes, 0, &scene.buffers(settings.all_diffuse))?;
            let set = self.arena.bind(classes, 1, &[lens[0], lens[1], lens[2], lens[3], t.tile_bounds(l).info(), c.blocks.info(), c.classes.info()])?;
            rec.pass(PASS, classes, &[scene_set, set], &params, Grid::Linear(tiles as u64));
            rec.barrier_to_host();
            merge_timings(timings, &self.commands.submit_and_wait(rec)?);
        }
        let c = buffers.layered.as_mut().and_then(|t| t.tile_classes.as_mut()).expect("allocated by tile classes");
        let classes: Vec<u32> = bytemuck::cast_slice(&c.classes.mapped().expect("host-visible")[..tiles * 4]).to_vec();
        let list: &mut [u32] = bytemuck::cast_slice_mut(&mut c.list.mapped_mut().expect("host-visible")[..tiles * 4]);
        let (kernels, kernel_of) = kernels(LensVariant { tile_list: true, ..variant });
        Ok(plan(&classes, tx, bands, list, &kernel_of, kernels.len()))
    }

    /// What the first submission of the trace records before its rays: the counters and the
    /// marks cleared, then, with the layers, `primary/tile_bounds`.
    fn record_trace_prologue(&self, rec: &mut Recorder, settings: &RenderSettings, variant: LensVariant, buffers: &FrameBuffers, layered: Option<&LayeredFrame>) -> Result<()> {
        if let Some(t) = &buffers.layered {
            rec.fill(t.stats.raw, 0);
        }
        if let Some(sf) = layered.and_then(|l| l.secondary.as_ref()) {
            sf.record_clear(rec);
        }
        rec.barrier();
        if let Some(l) = layered {
            self.record_tile_bounds(rec, settings, variant, buffers, l)?;
        }
        Ok(())
    }

    /// `primary/tile_bounds`: the lens rays' bound per screen tile and lens sector, once a frame,
    /// before the first submission of the trace (recorded into it, with the barrier the trace
    /// waits at).
    fn record_tile_bounds(&self, rec: &mut Recorder, settings: &RenderSettings, variant: LensVariant, buffers: &FrameBuffers, l: &LayeredFrame) -> Result<()> {
        let t = buffers.layered.as_ref().expect("a layered frame has its trace buffers");
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        let pipeline = self.passes.tile_bounds.get(variant).expect("ensured by render");
        let scene_set = self.arena.bind(pipeline, 0, &scene.buffers(settings.all_diffuse))?;
        let bounds = t.tile_bounds(l).info();
        // Bindings 0 to 3 are primary/lens_trace.glsl's; the pass reads the depth bounds alone
        // and adds to the trace's counters (the depth-bound reads).
        let [accum, layers, levels, stats] = lens_trace_bindings(buffers, l);
        let set = self.arena.bind(pipeline, 1, &[accum, layers, levels, stats, bounds, l.layers.bounds_info()])?;
        let params = l.trace_params(settings, (0, settings.lens_samples));
        let count = primary::tile_bounds::bound_count(settings.width, settings.height, settings.layered.sectors);
        rec.pass(primary::tile_bounds::PASS, pipeline, &[scene_set, set], &params, Grid::Linear(count));
        Ok(())
    }

    /// Per-cluster images and trace: each marked cluster's layered image, then its secondary
    /// rays, gathered into the accumulation (a frame without a secondary stage skips this).
    fn cluster_trace(&mut self, settings: &RenderSettings, buffers: &FrameBuffers, layered: &mut LayeredFrame, timings: &mut Vec<PassTiming>) -> Result<()> {
        // Every lens sample of the frame (or of its range): the ray batches split them themselves.
        let tp = layered.trace_params(settings, settings.lens_sample_range.unwrap_or((0, settings.lens_samples)));
        let (Some(sf), Some(t)) = (layered.secondary.as_mut(), &buffers.layered) else { return Ok(()) };
        let l = &mut layered.layers;
        // The secondary stage's lens rays start from the primary trace's stored tile bounds:
        // the camera's depth bounds go before the cluster images come (the layers stand in for
        // them in the set).
        l.release_bounds();
        let camera_set = [buffers.accum.info(), l.layers_info(), l.layers_info(), t.stats.info()];
        let scene = self.scene.as_ref().expect("checked by prepare_frame_params");
        let scene_buffers = scene.buffers(settings.all_diffuse);
        let mut gpu = Gpu::new(&self.ctx, &self.memory, &self.commands, Some(scene));
        self.secondary.run(&mut gpu, &mut self.primary, sf, &scene_buffers, &camera_set, tp, settings, timings)
    }

    /// Resolve and readback: the accumulation divided by the sample count, copied to the host
    /// with the primary trace's counters.
    fn resolve_and_read_back(&self, settings: &RenderSettings, buffers: &FrameBuffers, timings: &mut Vec<PassTiming>) -> Result<Buffer> {
        let pixels = settings.width as u64 * settings.height as u64;
        let resolve_set = self.arena.bind(&self.passes.resolve, 0, &[buffers.accum.info()])?;
        let readback = self.memory.create_buffer("readback", pixels * 16, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
        let mut rec = self.commands.begin(&self.ctx)?;
        rec.barrier();
        let rp = resolve::ResolveParams { pixel_count: pixels as u32, sample_count: progressive::resolve_divisor(settings.lens_sample_range.map_or(settings.lens_samples, |r| r.1), settings.lens_samples), _pad: [0; 2] };
        rec.pass(resolve::PASS, &self.passes.resolve, &[resolve_set], &rp, Grid::Linear(pixels));
        rec.copy_buffer(buffers.accum.raw, 0, readback.raw, 0, pixels * 16);
        if let Some(t) = &buffers.layered {
            rec.copy_buffer(t.stats.raw, 0, t.stats_readback.raw, 0, (primary::trace::STAT_WORDS * 4) as u64);
        }
        rec.barrier_to_host();
        merge_timings(timings, &self.commands.submit_and_wait(rec)?);
        Ok(readback)
    }
}

/// Bindings 0 to 3 of set 1 of the passes built on glsl/primary/lens_trace.glsl: the
/// accumulation, the camera's layers, its depth bounds and the trace's counters.
fn lens_trace_bindings(buffers: &FrameBuffers, l: &LayeredFrame) -> [vk::DescriptorBufferInfo; 4] {
    let t = buffers.layered.as_ref().expect("a layered frame has its trace buffers");
    [buffers.accum.info(), l.layers.layers_info(), l.layers.bounds_info(), t.stats.info()]
}

/// Whether a frame's primary trace runs by tile classes (`LayeredSettings::tile_classes`): every
/// layered frame, unless the settings turn them off.
fn classified(settings: &RenderSettings) -> bool {
    settings.tracer == Tracer::Layered && settings.layered.tile_classes
}

/// The guard band of the camera's layered image of an output `width` pixels wide: output pixel
/// (x, y) is layer pixel (x + margin, y + margin).
fn guard_margin(layers: &LayerImage, width: u32) -> u32 {
    (layers.width - width) / 2
}

/// Statistics: the resolved pixels and the count of non-finite lens samples, from the readback.
fn decode_pixels(readback: &Buffer) -> (Vec<[f32; 3]>, u64) {
    let raw: &[[f32; 4]] = bytemuck::cast_slice(readback.mapped().expect("readback is host-visible"));
    (raw.iter().map(|p| [p[0], p[1], p[2]]).collect(), raw.iter().map(|p| p[3] as u64).sum())
}

impl Drop for Engine {
    fn drop(&mut self) {
        // A submission timed out and may still be running (lavapipe has no watchdog): every
        // owner leaks what it holds instead (`Context::is_abandoned`; Error::Timeout says the
        // engine is done); waiting here would be the very hang the timeout exists to avoid.
        if !self.ctx.is_abandoned() {
            unsafe {
                let _ = self.ctx.device.device_wait_idle();
            }
        }
        // The fields drop next, each freeing its own objects.
    }
}
