//! `dofray bench`: time a [`Suite`] of render cases on one device, measure each image-space
//! render against the reference tracer, and write the figures as a terminal table, JSON, CSV and
//! plots.
//!
//! ```no_run
//! use dofray_engine::bench::{self, Options, Suite};
//! let suite = Suite::quick(&bench::suite::bundled_scenes("scenes".as_ref()));
//! let report = bench::run(&suite, &Options::default())?;
//! print!("{}", report.table());
//! bench::write_outputs(&report, "out/bench".as_ref())?;
//! # Ok::<(), dofray_engine::Error>(())
//! ```
//!
//! # How a case is measured
//! Cases are run scene by scene on one engine: the scene is loaded and uploaded once (its BVH
//! built), then each case renders `warmup` frames that are thrown away and `runs` timed frames.
//! Per-pass GPU times come from `Frame::timings` (timestamp queries; a pass is named as its GLSL
//! file, e.g. `reference/trace`, `primary/trace`, `resolve/resolve`), summed over a frame's
//! submissions; the report gives the median (the mean of the middle two for an even count),
//! minimum and maximum over the timed frames, of each pass, of their total, and of the host's
//! wall-clock time of `Engine::render`. Peak device memory, in total and per buffer name, is the
//! engine's tracked peak during the last timed frame (it includes the scene's own buffers).
//!
//! A case that does not render (the engine refuses its settings, its frame exceeds the memory
//! budget, or a device error) is reported as `skipped` with the error as its reason, and the run
//! goes on. So is a layered case whose frame shows no pass outside `reference/` and `resolve/`,
//! so that a figure labelled layered is never the reference tracer's.
//!
//! Each non-reference case is compared (`metrics::compare(test, reference)`, first timed frame)
//! with the reference tracer's image at the same scene, size, lens samples, seed, pixel filter
//! and `all_diffuse`. Those images come from the on-disk cache ([`cache`]): found there a *hit*,
//! else a *miss*, rendered (or taken from the run's own timed reference case) and written there.
//! Each distinct reference counts once per run.
//!
//! # `report.json`
//! Every field is always present; one that does not apply is `null`.
//! - `schema`: `"dofray-bench/1"`.
//! - `dofray_version`: the engine's crate version.
//! - `suite`: the suite's name (`quick`, `full`, or the caller's).
//! - `command`: the command line that produced the report (`null` from the library).
//! - `created_unix`: seconds since 1970 when the report was finished.
//! - `total_seconds`: wall-clock time of the whole run, reference renders included.
//! - `device`: `index` (in the loader's order, as `dofray devices` lists it), `name`, `kind`
//!   (discrete, integrated, virtual, cpu, other), `driver` (driver name and info), `api_version`
//!   (Vulkan version the device reports).
//! - `options`: `runs`, `warmup`, `validation` (Khronos layer on), `memory_budget_bytes`.
//! - `cache`: `dir`, `hits`, `misses`, and `entries`, one per distinct reference of the run:
//!   `key` (32 hex digits), `status` (`hit` or `miss`), `file` (the EXR), and what the key hashes:
//!   `scene`, `scene_hash`, `width`, `height`, `lens_samples`, `seed`, `all_diffuse`,
//!   `pixel_filter`, `rays_per_submission`, `engine_version`, `shader_hash`, `device`, `driver`.
//! - `scenes`, one per scene: `name` (file stem), `file`, `triangles`, `load_seconds` (parse and
//!   import), `upload_seconds` (BVH build and upload), `status` (`ok` or `skipped`), `reason`.
//! - `cases`, one per case in the suite's order:
//!   - what was rendered: `label`, `scene`, `scene_file`, `triangles`, `width`, `height`,
//!     `lens_samples`, `seed`, `tracer` (`reference` or `layered`), `all_diffuse`,
//!     `pixel_filter` (`box` or `center`), `headline` (drawn in the per-pass and triangle plots),
//!     `layered` (for a layered case its `LayeredSettings` as serialised: `layers`, `sectors`,
//!     `narrowing_iterations`, `hit_test` and the rest of that struct's fields);
//!   - `status` (`ok` or `skipped`) and `reason` (why it was skipped, or why an ok case has no
//!     error figures);
//!   - `runs`, `warmup`;
//!   - `wall_ms` and `gpu_ms` (the sum of a frame's passes), each `{median, min, max}` in ms;
//!   - `passes`: `[{name, median_ms, min_ms, max_ms, count}]` in the frame's order, `count`
//!     being how many times the pass was recorded in a frame;
//!   - `memory`: `{peak_bytes, peak_by_name: {buffer: bytes}, at_peak_by_name: {buffer: bytes},
//!     budget_bytes}` (each buffer's own peak, and what it held when the total peaked);
//!   - `nonfinite_samples`: lens samples with NaN or infinite radiance in the last frame;
//!   - `layer_collisions`, `layer_fragments`: layered cases, fragments the camera's bucket
//!     peeling lost to a shared bucket and all it rasterized; `clusters`,
//!     `cull_cone_triangles` of `cull_triangles` (the scene's triangles once per cluster) and
//!     `cull_surface_fragments` of `cull_fragments`: the secondary stage's clusters and what its
//!     culls 3 and 2 removed before peeling (null where they do not apply);
//!   - `error` (non-reference cases): `{rel_mse, mse, psnr, ssim, flip, max_abs_error}` as in
//!     `metrics::Comparison` (`psnr` is `null` for identical images), and `reference_key`, the
//!     cache key of the reference it was measured against.
//! - `validation_messages`: what the validation layer said during the run (empty when silent).
//!
//! # `report.csv`
//! One row per case, in the same order as `cases`: the columns of [`report::CSV_COLUMNS`]
//! (device, case settings, status, time statistics, `peak_bytes`, error figures; an infinite
//! PSNR is `inf`, a missing figure empty), then `layered.<field>` for every `LayeredSettings`
//! field (empty for the reference), `pass_ms:<pass>` (median) for every pass of the run and
//! `mem_bytes:<buffer>` (peak) for every buffer name.
//!
//! # Plots
//! [`write_outputs`] writes each as SVG and PNG ([`plots`]): `time_vs_error` (per scene, time
//! against PSNR, the Pareto front drawn), `pass_times` (stacked per-pass GPU time of each
//! headline case: the paper's Table 2 as a picture) and `time_vs_triangles`.

pub mod cache;
pub mod plots;
pub mod report;
pub mod suite;

use std::path::{Path, PathBuf};
use std::time::Instant;

pub use report::{CaseReport, Report};
pub use suite::{Case, Suite};

use crate::error::{Error, Result};
use crate::image_io::Image;
use crate::scene::Scene;
use crate::settings::{PixelFilter, Tracer};
use crate::vk::{DeviceSelector, PassTiming};
use crate::{metrics, Engine, EngineDesc};
use cache::{KeyDescription, ReferenceCache};
use report::{CacheReport, DeviceReport, ErrorFigures, MemoryFigures, OptionsReport, PassReport, SceneReport, Stat};

/// How to run a suite.
#[derive(Clone, Debug)]
pub struct Options {
    /// Which device to run on.
    pub device: DeviceSelector,
    /// Khronos validation layer on; its messages go into the report.
    pub validation: bool,
    /// The engine's memory budget, bytes (`None`: the device's default).
    pub memory_budget: Option<u64>,
    /// Timed frames per case (at least 1): the report gives their median.
    pub runs: u32,
    /// Frames rendered and thrown away before the timed ones.
    pub warmup: u32,
    /// Where reference renders are cached.
    pub cache_dir: PathBuf,
    /// The command line, recorded in the report.
    pub command: Option<String>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            device: DeviceSelector::Best,
            validation: false,
            memory_budget: None,
            runs: 3,
            warmup: 1,
            cache_dir: PathBuf::from("out/bench/cache"),
            command: None,
        }
    }
}

/// What [`run_with_progress`] reports as it goes.
pub enum Progress<'a> {
    /// A scene was loaded and uploaded (or failed to).
    Scene(&'a SceneReport),
    /// Case `index` (from 0) of `total` starts.
    CaseStarted {
        /// The case's index in the suite.
        index: usize,
        /// Cases in the suite.
        total: usize,
        /// The case.
        case: &'a Case,
    },
    /// Case `index` is done.
    CaseDone {
        /// The case's index in the suite.
        index: usize,
        /// Cases in the suite.
        total: usize,
        /// What it measured.
        report: &'a CaseReport,
    },
}

/// Runs `suite` and returns every figure. Fails only when the engine cannot be created or the
/// cache directory cannot be made; a case that cannot render is `skipped` in the report.
pub fn run(suite: &Suite, opts: &Options) -> Result<Report> {
    run_with_progress(suite, opts, &mut |_| {})
}

/// `run`, calling `progress` before and after each case.
pub fn run_with_progress(suite: &Suite, opts: &Options, progress: &mut dyn FnMut(Progress)) -> Result<Report> {
    let started = Instant::now();
    if opts.runs == 0 {
        return Err(Error::Settings("bench: --runs must be at least 1".into()));
    }
    let mut engine = Engine::new(&EngineDesc { validation: opts.validation, device: opts.device.clone(), memory_budget: opts.memory_budget })?;
    let info = engine.device_info().clone();
    let mut cache = ReferenceCache::new(&opts.cache_dir)?;
    let shaders = cache::shader_hash();
    let total = suite.cases.len();
    let mut results: Vec<Option<CaseReport>> = vec![None; total];
    let mut scenes = Vec::new();

    for path in suite.scenes() {
        let indices: Vec<usize> = (0..total).filter(|&i| suite.cases[i].scene == path).collect();
        let name = suite::scene_name(&path);
        let mut sr = SceneReport {
            name: name.clone(),
            file: path.display().to_string(),
            triangles: None,
            load_seconds: None,
            upload_seconds: None,
            status: "ok".into(),
            reason: None,
        };
        let t0 = Instant::now();
        let loaded = std::fs::read_to_string(&path)
            .map_err(|e| Error::Settings(format!("cannot read scene {}: {e}", path.display())))
            .and_then(|text| Ok((crate::scene::file::load_scene(&path)?, text)));
        let loaded = loaded.and_then(|(scene, text)| {
            sr.load_seconds = Some(t0.elapsed().as_secs_f64());
            sr.triangles = Some(scene.triangles.len() as u64);
            let t1 = Instant::now();
            engine.set_scene(&scene)?;
            sr.upload_seconds = Some(t1.elapsed().as_secs_f64());
            Ok((scene, text))
        });
        let (scene, scene_hash) = match loaded {
            Ok((scene, text)) => {
                let h = cache::scene_hash(&text, &scene);
                (Some(scene), h)
            }
            Err(e) => {
                sr.status = "skipped".into();
                sr.reason = Some(e.to_string());
                (None, String::new())
            }
        };
        progress(Progress::Scene(&sr));
        for &i in &indices {
            let case = &suite.cases[i];
            progress(Progress::CaseStarted { index: i, total, case });
            let mut r = blank_report(case, sr.triangles, opts);
            match &scene {
                None => skip(&mut r, format!("scene did not load: {}", sr.reason.as_deref().unwrap_or("?"))),
                // The Fresnel mode changes only refractors: elsewhere it would time the same
                // frame twice.
                Some(scene) if case.glass == crate::settings::Glass::Fresnel && !scene.materials.iter().any(|m| m.kind() == crate::scene::MaterialKind::Refractor) => {
                    skip(&mut r, "glass=fresnel: the scene has no refractor".into())
                }
                Some(scene) => {
                    let ctx = CaseContext { scene, scene_name: &name, scene_hash: &scene_hash, shaders: &shaders, info: &info };
                    measure(&mut engine, &mut cache, &ctx, case, opts, &mut r);
                }
            }
            progress(Progress::CaseDone { index: i, total, report: &r });
            results[i] = Some(r);
        }
        scenes.push(sr);
    }

    let validation_messages = engine.validation_messages();
    drop(engine);
    let mut cases: Vec<CaseReport> = results.into_iter().map(|r| r.expect("every case ran")).collect();
    report::fill_speedups(&mut cases);
    Ok(Report {
        schema: report::SCHEMA.into(),
        dofray_version: env!("CARGO_PKG_VERSION").into(),
        suite: suite.name.clone(),
        command: opts.command.clone(),
        created_unix: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        total_seconds: started.elapsed().as_secs_f64(),
        device: DeviceReport { index: info.index, name: info.name.clone(), kind: info.kind.clone(), driver: info.driver.clone(), api_version: info.api_version.clone() },
        options: OptionsReport { runs: opts.runs, warmup: opts.warmup, validation: opts.validation, memory_budget_bytes: opts.memory_budget },
        cache: CacheReport { dir: cache.dir().display().to_string(), hits: cache.hits, misses: cache.misses, entries: cache.entries.clone() },
        scenes,
        cases,
        validation_messages,
    })
}

struct CaseContext<'a> {
    scene: &'a Scene,
    scene_name: &'a str,
    scene_hash: &'a str,
    shaders: &'a str,
    info: &'a crate::vk::DeviceInfo,
}

fn tracer_name(t: Tracer) -> String {
    match t {
        Tracer::Reference => "reference".into(),
        Tracer::Layered => "layered".into(),
    }
}

fn filter_name(f: PixelFilter) -> String {
    match f {
        PixelFilter::Box => "box".into(),
        PixelFilter::Center => "center".into(),
    }
}

/// The layered and secondary settings of a case as one flat JSON object (`secondary.<field>`
/// keys for the secondary stage), so that the CSV gets one column each.
fn layered_value(case: &Case) -> serde_json::Value {
    let mut v = serde_json::to_value(&case.layered).expect("LayeredSettings serialises");
    let sec = &case.secondary;
    if let Some(o) = v.as_object_mut() {
        let c = &sec.clusters;
        for (k, val) in [
            ("secondary.enabled", serde_json::json!(sec.enabled)),
            ("secondary.polyhedron", serde_json::to_value(c.polyhedron).unwrap_or_default()),
            ("secondary.target_clusters", serde_json::json!(c.target_clusters)),
            ("secondary.fov_degrees", serde_json::json!(c.fov_degrees)),
            ("secondary.image_size", serde_json::json!(sec.image_size)),
            ("secondary.layers", serde_json::json!(sec.layers)),
            ("secondary.cull_near", serde_json::json!(sec.cull_near)),
            ("secondary.cull_surface", serde_json::json!(sec.cull_surface)),
            ("secondary.cull_normal_cone", serde_json::json!(sec.cull_normal_cone)),
            ("secondary.split_specular", serde_json::json!(sec.split_specular)),
            ("secondary.narrowing_iterations", serde_json::json!(sec.narrowing_iterations)),
        ] {
            o.insert(k.to_string(), val);
        }
    }
    v
}

fn blank_report(case: &Case, triangles: Option<u64>, opts: &Options) -> CaseReport {
    CaseReport {
        label: case.label.clone(),
        scene: case.scene_name(),
        scene_file: case.scene.display().to_string(),
        triangles,
        width: case.width,
        height: case.height,
        lens_samples: case.lens_samples,
        seed: case.seed,
        tracer: tracer_name(case.tracer),
        all_diffuse: case.all_diffuse,
        glass: case.glass.name().to_string(),
        pixel_filter: filter_name(case.pixel_filter),
        headline: case.headline,
        layered: (case.tracer == Tracer::Layered).then(|| layered_value(case)),
        status: "ok".into(),
        reason: None,
        runs: opts.runs,
        warmup: opts.warmup,
        wall_ms: None,
        gpu_ms: None,
        passes: Vec::new(),
        memory: None,
        nonfinite_samples: None,
        layer_collisions: None,
        layer_fragments: None,
        clusters: None,
        cull_cone_triangles: None,
        cull_triangles: None,
        cull_surface_fragments: None,
        cull_fragments: None,
        counters: None,
        error: None,
        reference_key: None,
        speedup_vs_reference: None,
    }
}

fn skip(r: &mut CaseReport, reason: String) {
    r.status = "skipped".into();
    r.reason = Some(reason);
}

/// True when the frame ran some pass of its own, not only the reference tracer and the resolve.
fn has_image_space_pass(timings: &[PassTiming]) -> bool {
    timings.iter().any(|t| !t.name.starts_with("reference/") && !t.name.starts_with("resolve/"))
}

fn measure(engine: &mut Engine, cache: &mut ReferenceCache, ctx: &CaseContext, case: &Case, opts: &Options, r: &mut CaseReport) {
    let settings = case.settings();
    let camera = &ctx.scene.camera;
    for _ in 0..opts.warmup {
        if let Err(e) = engine.render(camera, &settings, None) {
            return skip(r, e.to_string());
        }
    }
    let mut frames = Vec::new();
    for _ in 0..opts.runs {
        match engine.render(camera, &settings, None) {
            Ok(f) => frames.push(f),
            Err(e) => return skip(r, e.to_string()),
        }
    }
    let first = &frames[0];
    let last = frames.last().expect("runs >= 1");
    if case.tracer == Tracer::Layered && !has_image_space_pass(&first.timings) {
        let names: Vec<&str> = first.timings.iter().map(|t| t.name.as_str()).collect();
        return skip(r, format!("the engine ran only {} for a layered case: the layered tracer is not wired into Engine::render", names.join(", ")));
    }
    r.wall_ms = Stat::of(&frames.iter().map(|f| f.wall_seconds * 1e3).collect::<Vec<_>>());
    let gpu: Vec<f64> = frames.iter().map(|f| f.timings.iter().map(|t| t.ms).sum()).collect();
    r.gpu_ms = if first.timings.is_empty() { None } else { Stat::of(&gpu) };
    for t in &first.timings {
        let v: Vec<f64> = frames.iter().filter_map(|f| f.timings.iter().find(|u| u.name == t.name).map(|u| u.ms)).collect();
        let s = Stat::of(&v).expect("the first frame has it");
        r.passes.push(PassReport { name: t.name.clone(), median_ms: s.median, min_ms: s.min, max_ms: s.max, count: t.count });
    }
    r.memory = Some(MemoryFigures {
        peak_bytes: last.memory.peak_bytes,
        peak_by_name: last.memory.peak_by_name.clone(),
        at_peak_by_name: last.memory.at_peak_by_name.clone(),
        budget_bytes: last.memory.budget_bytes,
    });
    r.nonfinite_samples = Some(last.nonfinite_samples);
    if let Some(l) = &last.layer_stats {
        r.layer_collisions = Some(l.collisions as u64);
        r.layer_fragments = Some(l.fragments as u64);
    }
    if let Some(sec) = &last.secondary {
        r.clusters = Some(sec.clusters.len() as u64);
        r.cull_cone_triangles = Some(sec.culls.culled_by_normal_cone);
        r.cull_triangles = Some(sec.culls.triangles);
        r.cull_surface_fragments = Some(sec.culls.culled_by_surface);
        r.cull_fragments = Some(sec.culls.fragments);
    }
    if last.trace_stats.is_some() || last.secondary.is_some() {
        r.counters = Some(serde_json::json!({
            "primary": last.trace_stats,
            "secondary": last.secondary.as_ref().map(|s| &s.stats),
            "per_cluster": last.secondary.as_ref().map(|s| &s.per_cluster),
            "bvh_ms": last.secondary.as_ref().map(|s| s.bvh_ms),
        }));
    }

    let ref_settings = case.reference_settings();
    let desc = KeyDescription::new(ctx.scene_name, ctx.scene_hash, &ref_settings, ctx.info, ctx.shaders);
    let image = Image::from(first);
    if case.tracer == Tracer::Reference {
        if let Err(e) = cache.offer(&desc, &image) {
            r.reason = Some(format!("could not write the reference cache: {e}"));
        }
        return;
    }
    let reference = cache.get_or_render(&desc, || engine.render(camera, &ref_settings, None).map(|f| Image::from(&f)));
    match reference.and_then(|reference| metrics::compare(&image, &reference)) {
        Ok(c) => {
            r.error = Some(ErrorFigures::from(&c));
            r.reference_key = Some(desc.key());
        }
        Err(e) => r.reason = Some(format!("no error figures: {e}")),
    }
}

/// The files [`write_outputs`] wrote.
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    /// `report.json`.
    pub json: PathBuf,
    /// `report.csv`.
    pub csv: PathBuf,
    /// `table.txt`: the terminal table.
    pub table: PathBuf,
    /// Every plot, SVG and PNG.
    pub plots: Vec<PathBuf>,
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::Output { path: path.display().to_string(), message: e.to_string() })
}

/// Writes `report.json`, `report.csv`, `table.txt` and the plots (SVG and PNG) into `dir`.
pub fn write_outputs(report: &Report, dir: &Path) -> Result<Outputs> {
    write_reports(report, dir)?;
    let mut out = Outputs { json: dir.join("report.json"), csv: dir.join("report.csv"), table: dir.join("table.txt"), plots: Vec::new() };
    out.plots = plots::write_all(report, dir)?;
    Ok(out)
}

/// Writes `report.json`, `report.csv` and `table.txt` only (no plots).
pub fn write_reports(report: &Report, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Output { path: dir.display().to_string(), message: e.to_string() })?;
    let json = serde_json::to_string_pretty(report).map_err(|e| Error::Output { path: "report.json".into(), message: e.to_string() })?;
    write_file(&dir.join("report.json"), &json)?;
    write_file(&dir.join("report.csv"), &report.to_csv())?;
    write_file(&dir.join("table.txt"), &report.table())
}
