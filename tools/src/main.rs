//! `dofray`: the command-line program over the engine (`view`, the interactive window, in view/).

mod bench;
mod compare;
mod value_args;
mod view;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use dofray_engine::vk::{context, shaders, DeviceSelector};
use value_args::{CullArg, DepthBoundsArg, FresnelReflectionsArg, GlassArg, HitTestArg, TracerArg};
use dofray_engine::{image_io, scene, Engine, EngineDesc, LayeredSettings, PixelFilter, RenderSettings, SecondarySettings};

#[derive(Parser)]
#[command(name = "dofray", version, about = "Depth of field through mirrors and glass, on Vulkan compute")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a linear EXR and a tone-mapped PNG beside it.
    Render(RenderArgs),
    /// A window where depth of field is explored live: click to focus, orbit, aperture, tracer (keys: --help).
    View(view::ViewArgs),
    /// List the Vulkan devices the loader sees.
    Devices,
    /// Time a suite of cases (per-pass GPU time, memory, error against the reference); write a table, JSON, CSV and plots.
    Bench(bench::BenchArgs),
    /// Compare a test EXR with a reference EXR: relative MSE, PSNR, SSIM, FLIP; exit 1 over a threshold, 2 on error.
    Compare(compare::CompareArgs),
    /// Compile every shader with glslang and check each SPIR-V module with spirv-val.
    ValidateShaders {
        /// A glsl/ directory to compile instead of the sources built into the binary.
        #[arg(long)]
        dir: Option<PathBuf>,
        /// The spirv-val program.
        #[arg(long, default_value = "spirv-val")]
        spirv_val: String,
    },
    /// Write a scene as Mitsuba 3 XML with PLY meshes, for an independent check of the reference.
    ExportMitsuba {
        scene: PathBuf,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long, default_value = "320x240", value_parser = parse_size)]
        size: (u32, u32),
        #[arg(long, default_value_t = 1024)]
        spp: u32,
        /// Export diffuse materials as emitters of their albedo (for scenes in unlit mode).
        #[arg(long)]
        unlit: bool,
        /// The reference render's `--bounces` to match: the path integrator's max_depth is one
        /// more (1: one mirror bounce, max_depth 2).
        #[arg(long, default_value_t = dofray_engine::settings::DEFAULT_BOUNCES)]
        bounces: u32,
    },
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file (TOML); the bundled mirror-teapot scene when omitted.
    scene: Option<PathBuf>,
    /// Tracer: the BVH reference or the paper's layered method.
    #[arg(long, value_enum, default_value_t = TracerArg::Reference)]
    tracer: TracerArg,
    /// Lens samples per pixel.
    #[arg(long, default_value_t = 100)]
    spp: u32,
    #[arg(long, default_value = "800x600", value_parser = parse_size)]
    size: (u32, u32),
    /// Output EXR (the name must end in .exr); the PNG goes beside it.
    #[arg(short, long, default_value = "out/render.exr", value_parser = parse_output)]
    output: PathBuf,
    /// Device index or part of its name (see `dofray devices`).
    #[arg(long)]
    device: Option<String>,
    /// Khronos validation layer on; any message makes the command fail.
    #[arg(long)]
    validate: bool,
    /// Focus distance along the view axis, metres, instead of the scene's (the value `dofray view`
    /// prints after a click reproduces its view).
    #[arg(long)]
    focus: Option<f32>,
    /// Render mirrors and refractors as diffuse.
    #[arg(long)]
    all_diffuse: bool,
    /// Refractors: the refracted ray alone (the paper), or reflected and refracted rays weighted
    /// by the Fresnel reflectance.
    #[arg(long, value_enum, default_value_t = GlassArg::Refract)]
    glass: GlassArg,
    /// Specular interactions a path may take, both tracers (1: the paper's one bounce; the
    /// layered tracer clusters and traces each later bounce's rays as it does the first's).
    #[arg(long, default_value_t = dofray_engine::settings::DEFAULT_BOUNCES)]
    bounces: u32,
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Sample pixel centres instead of box-filtering over each pixel.
    #[arg(long)]
    pixel_center: bool,
    /// Device memory budget in MiB (default: 3/4 of the device's largest memory heap).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_BUDGET_MIB))]
    budget_mib: Option<u64>,
    /// Frames rendered and thrown away first, so that the reported frame is a warm one: the
    /// first use of each pipeline pays for its shader's JIT compilation on lavapipe.
    #[arg(long, default_value_t = 0)]
    warmup: u32,
    /// Layered tracer: depth layers per pixel.
    #[arg(long, default_value_t = LayeredSettings::default().layers)]
    layers: u32,
    /// Layered tracer: lens sectors sharing a footprint bound (1, 4 or 16).
    #[arg(long, default_value_t = LayeredSettings::default().sectors)]
    sectors: u32,
    /// Layered tracer: footprint narrowing iterations.
    #[arg(long, default_value_t = LayeredSettings::default().narrowing_iterations)]
    narrowing: u32,
    /// Secondary stage: footprint narrowing iterations of each secondary ray.
    #[arg(long, default_value_t = SecondarySettings::default().narrowing_iterations)]
    secondary_narrowing: u32,
    /// Layered tracer: how a lens ray meets a layer texel.
    #[arg(long, value_enum, default_value_t = HitTestArg::Exact)]
    hit_test: HitTestArg,
    /// Layered tracer: depth-rule slack, in units of the ray's depth span over a pixel.
    #[arg(long, default_value_t = LayeredSettings::default().thickness)]
    thickness: f32,
    /// Layered tracer: guard band of the layered image, fraction of the longer side.
    #[arg(long, default_value_t = LayeredSettings::default().guard_band)]
    guard_band: f32,
    /// Secondary stage off: specular surfaces take the environment in their specular direction.
    #[arg(long)]
    no_secondary: bool,
    /// Walk the camera's and the clusters' layered images pixel by pixel instead of over their depth pyramids.
    #[arg(long)]
    unit_walk: bool,
    /// Layered tracer: one depth range a texel of the camera's pyramid, instead of the near and
    /// far sides of its widest depth gap (same image; for comparing the two).
    #[arg(long)]
    no_gap_pyramid: bool,
    /// Layered tracer: every screen tile of the primary trace with the frame's one kernel,
    /// instead of each with a kernel built for what its lens rays can do: without specular code
    /// where none can meet a mirror or glass, pixel by pixel where their segments are short,
    /// without a walk where none can meet a layer (same image; for comparing the two).
    #[arg(long)]
    no_tile_classes: bool,
    /// Layered tracer, by tile classes: the screen tiles whose lens rays cross at most this
    /// many pixels walk them pixel by pixel, the others over the depth pyramid (0: all over the
    /// pyramid; same image).
    #[arg(long, default_value_t = LayeredSettings::default().unit_walk_cells)]
    unit_walk_cells: u32,
    /// Secondary stage: one depth pyramid per cluster image over all its texels, instead of the
    /// specular texels' apart (same image; for comparing the two).
    #[arg(long)]
    joined_pyramid: bool,
    /// Secondary stage: side of each cluster's layered image.
    #[arg(long, default_value_t = SecondarySettings::default().image_size)]
    cluster_size: u32,
    /// Layered tracer: shade each diffuse texel of the camera's layers once, as the mean over
    /// N x N points of its pixel, for every lens ray that meets it (0: every ray shades its hit).
    #[arg(long, default_value_t = LayeredSettings::default().shade_texels)]
    shade_texels: u32,
    /// Secondary stage: rays a later bounce's queue holds at most (48 bytes each); a frame whose
    /// bounce sends more is rendered in parts of its lens samples.
    #[arg(long, default_value_t = SecondarySettings::default().bounce_rays)]
    bounce_rays: u32,
    /// Secondary stage: secondary rays a ray batch holds at most (67 bytes of device memory
    /// each, 91 with --glass fresnel); more means fewer submissions.
    #[arg(long, default_value_t = SecondarySettings::default().ray_batch)]
    ray_batch: u32,
    /// Secondary stage: side of the cluster images of the bounces past the first.
    #[arg(long, default_value_t = SecondarySettings::default().later_image_size)]
    later_cluster_size: u32,
    /// Secondary stage: the clusters (of any bounce) that can send fewer secondary rays than
    /// this many per pixel of their layered image trace them against the scene's BVH instead of
    /// building the image (0: every cluster is imaged, the paper's method throughout).
    #[arg(long, default_value_t = SecondarySettings::default().image_ray_ratio)]
    image_ray_ratio: f32,
    /// Secondary stage, --glass fresnel: a refractor's reflected ray goes with its refracted
    /// ray's batch and is traced against the BVH (one re-trace a pixel, no images of the
    /// reflections), or to its own cluster's image (the paper's rule for both rays).
    #[arg(long, value_enum, default_value_t = FresnelReflectionsArg::Bvh)]
    fresnel_reflections: FresnelReflectionsArg,
    /// Secondary stage: clusters in all (1 to 3 a face).
    #[arg(long, default_value_t = SecondarySettings::default().clusters.target_clusters)]
    clusters: u32,
    /// Secondary stage: culls to apply, comma-separated ("none" for none).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "near,surface,cone")]
    culls: Vec<CullArg>,
    /// Layered tracer: N-buffers in f32 instead of f16 (rounded outward).
    #[arg(long)]
    nbuffer_f32: bool,
    /// Layered tracer: most N-buffer levels of the camera's layered image (0: all it needs)
    #[arg(long)]
    nbuffer_levels: Option<u32>,
    /// Layered tracer: the camera's depth bounds.
    #[arg(long, value_enum, default_value_t = DepthBoundsArg::Pyramid)]
    depth_bounds: DepthBoundsArg,
}


/// Largest `--budget-mib`: 2^40 MiB (an exbibyte), so that the bytes fit in 64 bits with room.
const MAX_BUDGET_MIB: u64 = 1 << 40;

/// `-o`: an EXR name. The PNG is written beside it with the extension replaced, so any other
/// extension would have the PNG overwrite the EXR (`-o x.png`).
fn parse_output(s: &str) -> Result<PathBuf, String> {
    let p = PathBuf::from(s);
    match p.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("exr") => Ok(p),
        _ => Err(format!("{s:?} must end in .exr (the tone-mapped PNG is written beside it, with .png)")),
    }
}

pub(crate) fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("size {s:?} must look like 800x600"))?;
    let w = w.parse::<u32>().map_err(|e| format!("width in {s:?}: {e}"))?;
    let h = h.parse::<u32>().map_err(|e| format!("height in {s:?}: {e}"))?;
    Ok((w, h))
}

/// The bundled default scene: relative to the working directory, else to the source tree.
pub(crate) fn default_scene() -> PathBuf {
    let local = PathBuf::from("scenes/teapot_mirror.toml");
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/teapot_mirror.toml")
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => render(args),
        Command::View(args) => view::run(args),
        Command::Devices => devices(),
        Command::Bench(args) => bench::run(args),
        Command::Compare(args) => Ok(compare::run(&args)),
        Command::ValidateShaders { dir, spirv_val } => validate_shaders(dir.as_deref(), &spirv_val),
        Command::ExportMitsuba { scene, output, size, spp, unlit, bounces } => export_mitsuba(&scene, &output, size, spp, unlit, bounces),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("dofray: {e}");
            ExitCode::FAILURE
        }
    }
}

type CliResult = Result<ExitCode, Box<dyn std::error::Error>>;

fn devices() -> CliResult {
    for d in context::list_devices()? {
        let status = d.unsupported.as_deref().map(|w| format!("  (unusable: {w})")).unwrap_or_default();
        println!("{}: {} [{}] Vulkan {} — {}{status}", d.index, d.name, d.kind, d.api_version, d.driver);
    }
    Ok(ExitCode::SUCCESS)
}

fn validate_shaders(dir: Option<&Path>, spirv_val: &str) -> CliResult {
    let tree = match dir {
        Some(d) => shaders::SourceTree::Dir(d),
        None => shaders::SourceTree::Embedded,
    };
    let checks = shaders::validate_all(&tree, spirv_val);
    let mut failed = 0;
    for c in &checks {
        match &c.error {
            None => println!("ok      {} ({} words)", c.path, c.words),
            Some(e) => {
                failed += 1;
                println!("FAILED  {}\n{e}", c.path);
            }
        }
    }
    println!("{} shaders, {} passed, {failed} failed", checks.len(), checks.len() - failed);
    Ok(if failed == 0 && !checks.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

fn export_mitsuba(scene_path: &Path, out: &Path, size: (u32, u32), spp: u32, unlit: bool, bounces: u32) -> CliResult {
    let scene = scene::file::load_scene(scene_path)?;
    if !(1..=dofray_engine::settings::MAX_BOUNCES).contains(&bounces) {
        return Err(format!("--bounces {bounces} must be between 1 and {}", dofray_engine::settings::MAX_BOUNCES).into());
    }
    let opts = dofray_engine::export::mitsuba::MitsubaOptions { width: size.0, height: size.1, spp, unlit, max_depth: bounces + 1 };
    dofray_engine::export::mitsuba::export_mitsuba(&scene, &opts, out)?;
    println!("wrote {}", out.join("scene.xml").display());
    Ok(ExitCode::SUCCESS)
}

fn render(args: RenderArgs) -> CliResult {
    let scene_path = args.scene.clone().unwrap_or_else(default_scene);
    let mut scene = scene::file::load_scene(&scene_path)?;
    if let Some(d) = args.focus {
        scene.camera.focus = scene::Focus::Distance(d);
    }
    let settings = RenderSettings {
        width: args.size.0,
        height: args.size.1,
        lens_samples: args.spp,
        tracer: args.tracer.into(),
        seed: args.seed,
        pixel_filter: if args.pixel_center { PixelFilter::Center } else { PixelFilter::Box },
        all_diffuse: args.all_diffuse,
        glass: args.glass.into(),
        bounces: args.bounces,
        layered: LayeredSettings {
            layers: args.layers,
            sectors: args.sectors,
            narrowing_iterations: args.narrowing,
            hit_test: args.hit_test.into(),
            thickness: args.thickness,
            nbuffer_half: !args.nbuffer_f32,
            nbuffer_levels: args.nbuffer_levels.unwrap_or(LayeredSettings::default().nbuffer_levels),
            depth_bounds: args.depth_bounds.into(),
            hierarchical_walk: !args.unit_walk,
            gap_pyramid: !args.no_gap_pyramid,
            tile_classes: !args.no_tile_classes,
            unit_walk_cells: args.unit_walk_cells,
            guard_band: args.guard_band,
            shade_texels: args.shade_texels,
            ..LayeredSettings::default()
        },
        secondary: {
            let culls = &args.culls;
            let mut s = SecondarySettings {
                enabled: !args.no_secondary,
                hierarchical_walk: !args.unit_walk,
                split_specular: !args.joined_pyramid,
                narrowing_iterations: args.secondary_narrowing,
                image_size: args.cluster_size,
                later_image_size: args.later_cluster_size,
                bounce_rays: args.bounce_rays,
                ray_batch: args.ray_batch,
                image_ray_ratio: args.image_ray_ratio,
                fresnel_reflections: args.fresnel_reflections.into(),
                cull_near: culls.contains(&CullArg::Near),
                cull_surface: culls.contains(&CullArg::Surface),
                cull_normal_cone: culls.contains(&CullArg::Cone),
                ..SecondarySettings::default()
            };
            s.clusters.target_clusters = args.clusters;
            s
        },
        ..RenderSettings::default()
    };
    let device = args.device.as_deref().map(|d| d.parse::<DeviceSelector>().unwrap()).unwrap_or_default();
    let mut engine = Engine::new(&EngineDesc {
        validation: args.validate,
        device,
        memory_budget: args.budget_mib.map(dofray_engine::vk::memory::mib_to_bytes).transpose()?,
    })?;
    eprintln!("device: {} ({})", engine.device_info().name, engine.device_info().driver);
    engine.set_scene(&scene)?;
    let bar = indicatif::ProgressBar::new(100);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {elapsed_precise} (eta {eta})").unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for _ in 0..args.warmup {
        engine.render(&scene.camera, &settings, None)?;
    }
    let mut progress = |done: u64, total: u64| bar.set_position(done * 100 / total.max(1));
    let frame = engine.render(&scene.camera, &settings, Some(&mut progress))?;
    bar.finish_and_clear();
    // A frame the validation layer complained about, or with non-finite samples, is not
    // written: an error exit must not leave a plausible-looking image behind.
    let messages = engine.validation_messages();
    if !messages.is_empty() {
        for m in &messages {
            eprintln!("validation: {m}");
        }
        return Err(format!("the validation layer reported {} message(s); nothing was written", messages.len()).into());
    }
    if frame.nonfinite_samples > 0 {
        return Err(format!(
            "{} lens samples had non-finite radiance (NaN or infinity); nothing was written",
            frame.nonfinite_samples
        )
        .into());
    }
    if let Some(dir) = args.output.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)?;
        }
    }
    image_io::write_exr(&args.output, &frame)?;
    let png = args.output.with_extension("png");
    image_io::write_png(&png, &image_io::Image::from(&frame))?;
    println!("{} x {}, {} lens samples, {} triangles, focus at {:.3} m", frame.width, frame.height, settings.lens_samples, scene.triangles.len(), frame.focus_distance);
    println!("specular paths of up to {} bounces", settings.bounces);
    if frame.parts > 1 {
        println!("rendered in {} parts of its lens samples: a later bounce sent more rays than its queue holds (--bounce-rays)", frame.parts);
    }
    for t in &frame.timings {
        println!("  {:<24} {:>10.2} ms  (x{})", t.name, t.ms, t.count);
    }
    println!("  {:<24} {:>10.2} ms", "wall clock", frame.wall_seconds * 1e3);
    println!("  peak device memory      {:>10.2} MiB", frame.memory.peak_bytes as f64 / (1 << 20) as f64);
    let mut buffers: Vec<(&String, &u64)> = frame.memory.at_peak_by_name.iter().collect();
    buffers.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    let top: Vec<String> = buffers.iter().map(|(n, b)| format!("{n} {:.2}", **b as f64 / (1 << 20) as f64)).collect();
    println!("  held at the peak (MiB): {}", top.join(", "));
    if let Some(s) = &frame.layer_stats {
        println!("  layers: {} fragments, {} collisions, {} beyond the kept layers", s.fragments, s.collisions, s.beyond_layers);
    }
    if let Some(s) = &frame.secondary {
        println!(
            "  secondary: {} specular pixel records, {} clusters; {} rays, {} hits, {} misses, {} outside their frustum",
            s.specular_pixels,
            s.clusters.len(),
            s.stats.rays,
            s.stats.hits,
            s.stats.misses,
            s.stats.outside_frustum
        );
        // Each cluster re-traces the lens rays of the pixels marked for it: their sum over the
        // clusters is what the secondary stage's re-tracing costs, in frames of marked pixels.
        let marked: u64 = s.stats.marked_pixels.iter().map(|&m| m as u64).sum();
        // The walks' counters are over the rays that walked a cluster image.
        let walked = s.stats.rays.saturating_sub(s.stats.bvh_rays).max(1) as f64;
        println!(
            "  marked pixels: {marked} over the clusters ({:.2} re-traces per pixel of the frame); a secondary ray through a cluster image: {:.1} walk steps, {:.1} pixels tested, {:.1} texels read, {:.1} triangle tests, {:.1} pyramid reads",
            marked as f64 / (frame.width as f64 * frame.height as f64),
            s.stats.walk_steps as f64 / walked,
            s.stats.pixel_tests as f64 / walked,
            s.stats.texels_read as f64 / walked,
            s.stats.triangle_tests as f64 / walked,
            s.stats.pyramid_reads as f64 / walked
        );
        let bvh_clusters = s.per_cluster.iter().filter(|w| w.bvh).count();
        if bvh_clusters > 0 {
            println!(
                "  first bounce: {bvh_clusters} clusters with fewer than --image-ray-ratio rays a pixel of their image, traced against the BVH together: {:.2} ms",
                s.bvh_ms
            );
        }
        if s.stats.bvh_rays > 0 {
            println!("  {} rays of every bounce traced against the BVH", s.stats.bvh_rays);
        }
        for (i, (w, info)) in s.per_cluster.iter().zip(&s.clusters).enumerate() {
            println!(
                "    cluster {i:>2}: {:>6} members, {:>7} triangles set up, {:>8} fragments, {:>7} texels kept; build {:>7.2} ms, trace {:>8.2} ms{}",
                info.members, w.triangles, w.fragments, w.layer_texels, w.build_ms, w.trace_ms, if w.bvh { " (BVH)" } else { "" }
            );
        }
        for b in &s.later_bounces {
            println!(
                "  bounce {}: {} rays, {} clusters imaged, {} through the BVH; classification {:.2} ms, images {:.2} ms, trace {:.2} ms",
                b.bounce, b.rays, b.clusters, b.bvh_clusters, b.classify_ms, b.build_ms, b.trace_ms
            );
        }
        if s.stats.nonfinite_bounces > 0 {
            println!("  later bounces: {} radiance values not finite (dropped)", s.stats.nonfinite_bounces);
        }
        let c = &s.culls;
        let pct = |a: u64, b: u64| 100.0 * a as f64 / b.max(1) as f64;
        println!(
            "  culls: the normal cone {} of {} triangles ({:.1}%), the surface {} of {} fragments ({:.1}%); {} texels kept",
            c.culled_by_normal_cone,
            c.triangles,
            pct(c.culled_by_normal_cone, c.triangles),
            c.culled_by_surface,
            c.fragments,
            pct(c.culled_by_surface, c.fragments),
            c.texels
        );
    }
    if let Some(s) = &frame.trace_stats {
        let rays = (s.exact_hits + s.depth_hits + s.misses).max(1) as f64;
        println!(
            "  primary trace: {} DDA steps, {} exact hits, {} depth-rule hits, {} misses, {} capped; a lens ray: {:.2} steps, {:.2} texels read, {:.2} triangle tests; {} N-buffer reads",
            s.dda_steps,
            s.exact_hits,
            s.depth_hits,
            s.misses,
            s.step_capped,
            s.dda_steps as f64 / rays,
            s.texels_read as f64 / rays,
            s.triangle_tests as f64 / rays,
            s.bound_reads
        );
        if s.classified_tiles > 0 {
            println!(
                "  tile classes: of {} screen tiles, {} traced by a kernel without specular code, {} pixel by pixel, {} without a walk (no ray can meet a layer)",
                s.classified_tiles, s.plain_tiles, s.unit_walk_tiles, s.miss_tiles
            );
        }
    }
    println!("wrote {} and {}", args.output.display(), png.display());
    Ok(ExitCode::SUCCESS)
}
