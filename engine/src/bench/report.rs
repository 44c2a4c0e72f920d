//! The bench report: its structs (serialised as `report.json`, fields documented in the module
//! docs of [`crate::bench`]), the flattened CSV, and the terminal table.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::cache::CacheEntry;
use crate::metrics::Comparison;

/// The schema name and version written into every report.
pub const SCHEMA: &str = "dofray-bench/1";

/// A bench run's report: `report.json` (the schema in the docs of [`crate::bench`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// `SCHEMA`.
    pub schema: String,
    /// The engine's crate version.
    pub dofray_version: String,
    /// The suite's name (`quick`, `full`, or the caller's).
    pub suite: String,
    /// The command line that produced the report (`None` from the library).
    pub command: Option<String>,
    /// Seconds since 1970 when the report was finished.
    pub created_unix: u64,
    /// Wall-clock time of the whole run, reference renders included.
    pub total_seconds: f64,
    /// The device the run measured.
    pub device: DeviceReport,
    /// How the cases were run.
    pub options: OptionsReport,
    /// The reference-image cache's use in the run.
    pub cache: CacheReport,
    /// One per scene, in the suite's order.
    pub scenes: Vec<SceneReport>,
    /// One per case, in the suite's order.
    pub cases: Vec<CaseReport>,
    /// What the validation layer said during the run (empty when silent).
    pub validation_messages: Vec<String>,
}

/// The device of a run, as `vk::DeviceInfo` lists it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeviceReport {
    /// Index in the loader's order (as `dofray devices` lists it).
    pub index: usize,
    /// The device's name.
    pub name: String,
    /// Device type (discrete, integrated, virtual, cpu, other).
    pub kind: String,
    /// Driver name and info.
    pub driver: String,
    /// Vulkan version the device reports.
    pub api_version: String,
}

/// The options of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptionsReport {
    /// Timed frames per case.
    pub runs: u32,
    /// Frames rendered and thrown away before the timed ones.
    pub warmup: u32,
    /// Whether the Khronos validation layer was on.
    pub validation: bool,
    /// The engine's memory budget (`None`: the device's default).
    pub memory_budget_bytes: Option<u64>,
}

/// The reference-image cache during a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheReport {
    /// The cache's directory.
    pub dir: String,
    /// References found in the cache.
    pub hits: u32,
    /// References rendered and written to it.
    pub misses: u32,
    /// One per distinct reference of the run.
    pub entries: Vec<CacheEntry>,
}

/// One scene of a run: its load and upload.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneReport {
    /// The file's stem.
    pub name: String,
    /// The scene file.
    pub file: String,
    /// Triangles after loading (`None` when it did not load).
    pub triangles: Option<u64>,
    /// Time to parse and import it.
    pub load_seconds: Option<f64>,
    /// Time to build its BVH and upload it.
    pub upload_seconds: Option<f64>,
    /// `ok` or `skipped`.
    pub status: String,
    /// Why it was skipped.
    pub reason: Option<String>,
}

/// Median, minimum and maximum of a figure over the timed runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Median (the mean of the middle two for an even count).
    pub median: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stat {
    /// `None` for no values. The median of an even count is the mean of the middle two.
    pub fn of(values: &[f64]) -> Option<Stat> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        let n = v.len();
        let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
        Some(Stat { median, min: v[0], max: v[n - 1] })
    }
}

/// One pass's GPU time over the timed frames of a case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PassReport {
    /// The pass (`<stage>/<pass>`, its GLSL file).
    pub name: String,
    /// Median over the timed frames, ms.
    pub median_ms: f64,
    /// Smallest, ms.
    pub min_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
    /// Times the pass was recorded in one frame (submissions, clusters).
    pub count: u32,
}

/// Device memory of a case's last timed frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemoryFigures {
    /// Peak bytes in total (the scene's buffers included).
    pub peak_bytes: u64,
    /// Each buffer name's own peak, bytes.
    pub peak_by_name: BTreeMap<String, u64>,
    /// What each buffer held at the moment the total peaked: the buffers that make the peak
    /// (reports written before this field read as empty).
    #[serde(default)]
    pub at_peak_by_name: BTreeMap<String, u64>,
    /// The budget the frame ran under, bytes.
    pub budget_bytes: Option<u64>,
}

/// The error of a test image against the reference (`metrics::compare(test, reference)`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorFigures {
    /// Relative MSE (`metrics::Comparison::rel_mse`).
    pub rel_mse: f64,
    /// MSE on raw linear values.
    pub mse: f64,
    /// dB; `null` in JSON (and `inf` in CSV) when the images are identical.
    pub psnr: Option<f64>,
    /// Mean SSIM.
    pub ssim: f64,
    /// Mean FLIP error.
    pub flip: f64,
    /// Largest absolute error over pixels and channels.
    pub max_abs_error: f64,
}

impl From<&Comparison> for ErrorFigures {
    fn from(c: &Comparison) -> Self {
        ErrorFigures {
            rel_mse: c.rel_mse,
            mse: c.mse,
            psnr: c.psnr.is_finite().then_some(c.psnr),
            ssim: c.ssim,
            flip: c.flip,
            max_abs_error: c.max_abs_error,
        }
    }
}

/// One case of a run: what was rendered, how long it took, how far from the reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// The case's label (tracer and the settings that differ from the default).
    pub label: String,
    /// The scene's name (file stem).
    pub scene: String,
    /// The scene file.
    pub scene_file: String,
    /// The scene's triangles.
    pub triangles: Option<u64>,
    /// Width of the frame, pixels.
    pub width: u32,
    /// Height of the frame, pixels.
    pub height: u32,
    /// Lens samples per pixel.
    pub lens_samples: u32,
    /// The sampler's seed.
    pub seed: u32,
    /// `reference` or `layered`.
    pub tracer: String,
    /// Whether every specular material was rendered as diffuse.
    pub all_diffuse: bool,
    /// `refract` or `fresnel` (reports written before the mode existed read as `refract`).
    #[serde(default = "default_glass")]
    pub glass: String,
    /// `box` or `center`.
    pub pixel_filter: String,
    /// Drawn in the per-pass and triangle plots.
    pub headline: bool,
    /// `LayeredSettings` as serialised (an object; kept untyped so that reports written by
    /// another version, with other fields, still read).
    pub layered: Option<serde_json::Value>,
    /// `ok` or `skipped`.
    pub status: String,
    /// Why it was skipped, or why an ok case has no error figures.
    pub reason: Option<String>,
    /// Timed frames.
    pub runs: u32,
    /// Frames thrown away before them.
    pub warmup: u32,
    /// Host wall-clock time of `Engine::render`, ms.
    pub wall_ms: Option<Stat>,
    /// The sum of a frame's pass times, ms.
    pub gpu_ms: Option<Stat>,
    /// Each pass's time, in the frame's order.
    pub passes: Vec<PassReport>,
    /// Device memory of the last timed frame.
    pub memory: Option<MemoryFigures>,
    /// Lens samples with NaN or infinite radiance in the last frame.
    pub nonfinite_samples: Option<u64>,
    /// Layered cases: fragments the camera's bucket peeling lost to a shared bucket, of all it
    /// rasterized (last frame).
    pub layer_collisions: Option<u64>,
    /// Fragments the camera's peeling rasterized (of which `layer_collisions` were lost).
    pub layer_fragments: Option<u64>,
    /// Layered cases with mirrors or glass: clusters; the triangles cull 3 kept from being set
    /// up, of the scene's triangles once per cluster; the fragments cull 2 dropped, of all the
    /// clusters rasterized (last frame).
    pub clusters: Option<u64>,
    /// Triangles cull 3 kept from being set up.
    pub cull_cone_triangles: Option<u64>,
    /// The scene's triangles once per cluster built.
    pub cull_triangles: Option<u64>,
    /// Fragments cull 2 dropped before the peeling.
    pub cull_surface_fragments: Option<u64>,
    /// Fragments the clusters rasterized in all.
    pub cull_fragments: Option<u64>,
    /// Layered cases: what the primary trace (`primary::trace::TraceStats`) and the secondary
    /// stage (`secondary::trace::SecondaryStats`: rays, walk steps, pixels tested, texels read,
    /// triangle tests, pyramid reads) counted in the last frame.
    #[serde(default)]
    pub counters: Option<serde_json::Value>,
    /// The error against the reference (non-reference cases).
    pub error: Option<ErrorFigures>,
    /// Cache key of the reference `error` was measured against.
    pub reference_key: Option<String>,
    /// The wall-clock median of the reference case of this run at the same scene, size, lens
    /// samples, seed, pixel filter, glass mode and diffuse setting over this case's: how many
    /// times faster it is (absent where the run has no such reference).
    #[serde(default)]
    pub speedup_vs_reference: Option<f64>,
}

impl CaseReport {
    /// Whether the case rendered (status `ok`).
    pub fn ok(&self) -> bool {
        self.status == "ok"
    }

    /// Whether `reference` is the reference tracer's case of the frame this case renders.
    fn is_reference_of(&self, reference: &CaseReport) -> bool {
        reference.tracer == "reference"
            && reference.ok()
            && (reference.scene_file.as_str(), reference.width, reference.height, reference.lens_samples, reference.seed)
                == (self.scene_file.as_str(), self.width, self.height, self.lens_samples, self.seed)
            && (reference.all_diffuse, reference.glass.as_str(), reference.pixel_filter.as_str())
                == (self.all_diffuse, self.glass.as_str(), self.pixel_filter.as_str())
    }

    /// The time the plots use: the GPU time where the device has timestamps, else wall clock.
    pub fn time_ms(&self) -> Option<f64> {
        match (self.gpu_ms, self.wall_ms) {
            (Some(g), _) if g.median > 0.0 => Some(g.median),
            (_, Some(w)) => Some(w.median),
            _ => None,
        }
    }
}

/// Fills each image-space case's `speedup_vs_reference` from the reference case of the same
/// frame in `cases`, measured in the same run.
pub fn fill_speedups(cases: &mut [CaseReport]) {
    let speedups: Vec<Option<f64>> = cases
        .iter()
        .map(|c| {
            if c.tracer == "reference" || !c.ok() {
                return None;
            }
            let reference = cases.iter().find(|r| c.is_reference_of(r))?;
            match (reference.wall_ms, c.wall_ms) {
                (Some(r), Some(t)) if t.median > 0.0 => Some(r.median / t.median),
                _ => None,
            }
        })
        .collect();
    for (c, s) in cases.iter_mut().zip(speedups) {
        c.speedup_vs_reference = s;
    }
}

/// The layered settings as (serialised field name, value) pairs.
fn layered_fields(l: &serde_json::Value) -> Vec<(String, String)> {
    match l {
        serde_json::Value::Object(m) => m
            .iter()
            .map(|(k, v)| {
                let text = match v {
                    serde_json::Value::String(t) => t.clone(),
                    other => other.to_string(),
                };
                (k.clone(), text)
            })
            .collect(),
        _ => Vec::new(),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn num(v: Option<f64>) -> String {
    match v {
        None => String::new(),
        Some(x) if x.is_infinite() => if x > 0.0 { "inf" } else { "-inf" }.into(),
        Some(x) => format!("{x}"),
    }
}

/// The fixed columns of `report.csv`, before the layered settings (`layered.<field>`, empty for
/// the reference), per-pass (`pass_ms:<name>`, medians) and per-buffer (`mem_bytes:<name>`,
/// peaks) columns.
pub const CSV_COLUMNS: &[&str] = &[
    "suite",
    "device",
    "driver",
    "api_version",
    "scene",
    "triangles",
    "label",
    "tracer",
    "width",
    "height",
    "lens_samples",
    "seed",
    "all_diffuse",
    "glass",
    "pixel_filter",
    "headline",
    "status",
    "reason",
    "runs",
    "warmup",
    "wall_ms_median",
    "wall_ms_min",
    "wall_ms_max",
    "gpu_ms_median",
    "gpu_ms_min",
    "gpu_ms_max",
    "peak_bytes",
    "nonfinite_samples",
    "layer_collisions",
    "layer_fragments",
    "clusters",
    "cull_cone_triangles",
    "cull_triangles",
    "cull_surface_fragments",
    "cull_fragments",
    "speedup_vs_reference",
    "rel_mse",
    "mse",
    "psnr",
    "ssim",
    "flip",
    "max_abs_error",
    "reference_key",
];

impl Report {
    /// Pass names over all cases, in first-seen order.
    pub fn pass_names(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for c in &self.cases {
            for p in &c.passes {
                if !names.contains(&p.name) {
                    names.push(p.name.clone());
                }
            }
        }
        names
    }

    /// `report.csv`: a header and one row per case, in the order of `cases`.
    pub fn to_csv(&self) -> String {
        let passes = self.pass_names();
        let buffers: Vec<String> = {
            let mut b: Vec<String> = self.cases.iter().filter_map(|c| c.memory.as_ref()).flat_map(|m| m.peak_by_name.keys().cloned()).collect();
            b.sort();
            b.dedup();
            b
        };
        let mut layered_keys: Vec<String> = Vec::new();
        for c in &self.cases {
            for (k, _) in c.layered.as_ref().map(layered_fields).unwrap_or_default() {
                if !layered_keys.contains(&k) {
                    layered_keys.push(k);
                }
            }
        }
        let mut header: Vec<String> = CSV_COLUMNS.iter().map(|s| s.to_string()).collect();
        header.extend(layered_keys.iter().map(|k| format!("layered.{k}")));
        header.extend(passes.iter().map(|p| format!("pass_ms:{p}")));
        header.extend(buffers.iter().map(|b| format!("mem_bytes:{b}")));
        let mut out = header.iter().map(|h| csv_field(h)).collect::<Vec<_>>().join(",");
        out.push('\n');
        for c in &self.cases {
            let l = c.layered.as_ref().map(layered_fields).unwrap_or_default();
            let e = c.error.as_ref();
            let stat = |s: Option<Stat>, f: fn(&Stat) -> f64| num(s.as_ref().map(f));
            let mut row: Vec<String> = vec![
                self.suite.clone(),
                self.device.name.clone(),
                self.device.driver.clone(),
                self.device.api_version.clone(),
                c.scene.clone(),
                c.triangles.map(|t| t.to_string()).unwrap_or_default(),
                c.label.clone(),
                c.tracer.clone(),
                c.width.to_string(),
                c.height.to_string(),
                c.lens_samples.to_string(),
                c.seed.to_string(),
                c.all_diffuse.to_string(),
                c.glass.clone(),
                c.pixel_filter.clone(),
                c.headline.to_string(),
                c.status.clone(),
                c.reason.clone().unwrap_or_default(),
                c.runs.to_string(),
                c.warmup.to_string(),
                stat(c.wall_ms, |s| s.median),
                stat(c.wall_ms, |s| s.min),
                stat(c.wall_ms, |s| s.max),
                stat(c.gpu_ms, |s| s.median),
                stat(c.gpu_ms, |s| s.min),
                stat(c.gpu_ms, |s| s.max),
                c.memory.as_ref().map(|m| m.peak_bytes.to_string()).unwrap_or_default(),
                c.nonfinite_samples.map(|n| n.to_string()).unwrap_or_default(),
                c.layer_collisions.map(|n| n.to_string()).unwrap_or_default(),
                c.layer_fragments.map(|n| n.to_string()).unwrap_or_default(),
                c.clusters.map(|n| n.to_string()).unwrap_or_default(),
                c.cull_cone_triangles.map(|n| n.to_string()).unwrap_or_default(),
                c.cull_triangles.map(|n| n.to_string()).unwrap_or_default(),
                c.cull_surface_fragments.map(|n| n.to_string()).unwrap_or_default(),
                c.cull_fragments.map(|n| n.to_string()).unwrap_or_default(),
                num(c.speedup_vs_reference),
                num(e.map(|e| e.rel_mse)),
                num(e.map(|e| e.mse)),
                // Identical images: an infinite PSNR, which JSON writes as null.
                e.map(|e| num(Some(e.psnr.unwrap_or(f64::INFINITY)))).unwrap_or_default(),
                num(e.map(|e| e.ssim)),
                num(e.map(|e| e.flip)),
                num(e.map(|e| e.max_abs_error)),
                c.reference_key.clone().unwrap_or_default(),
            ];
            debug_assert_eq!(row.len(), CSV_COLUMNS.len());
            for k in &layered_keys {
                row.push(l.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone()).unwrap_or_default());
            }
            for p in &passes {
                row.push(num(c.passes.iter().find(|q| &q.name == p).map(|q| q.median_ms)));
            }
            for b in &buffers {
                row.push(c.memory.as_ref().and_then(|m| m.peak_by_name.get(b)).map(|v| v.to_string()).unwrap_or_default());
            }
            out.push_str(&row.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    }

    /// The readable summary printed on the terminal.
    pub fn table(&self) -> String {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        let mut s = String::new();
        let d = &self.device;
        let _ = writeln!(s, "dofray bench ({} suite), dofray {}", self.suite, self.dofray_version);
        let _ = writeln!(s, "device {}: {} [{}], driver {}, Vulkan {}", d.index, d.name, d.kind, d.driver, d.api_version);
        let _ = writeln!(s, "{} timed run(s) after {} warm-up run(s) per case; medians\n", self.options.runs, self.options.warmup);
        let label_w = self.cases.iter().map(|c| c.label.len()).max().unwrap_or(5).max(5);
        let scene_w = self.cases.iter().map(|c| c.scene.len()).max().unwrap_or(5).max(5);
        let _ = writeln!(
            s,
            "{:<scene_w$}  {:<label_w$}  {:>9}  {:>4}  {:>10}  {:>10}  {:>8}  {:>8}  {:>7}  {:>6}  {:>6}  {:>9}",
            "scene", "case", "size", "spp", "wall ms", "GPU ms", "speed-up", "peak MiB", "PSNR", "SSIM", "FLIP", "rel MSE"
        );
        for c in &self.cases {
            let size = format!("{}x{}", c.width, c.height);
            let head = format!("{:<scene_w$}  {:<label_w$}  {:>9}  {:>4}", c.scene, c.label, size, c.lens_samples);
            if !c.ok() {
                let _ = writeln!(s, "{head}  skipped: {}", c.reason.as_deref().unwrap_or("?"));
                continue;
            }
            let f = |v: Option<f64>, p: usize| v.map(|v| format!("{v:.p$}")).unwrap_or_else(|| "-".into());
            let (psnr, ssim, flip, rel) = match &c.error {
                Some(e) => (e.psnr.map(|p| format!("{p:.2}")).unwrap_or_else(|| "inf".into()), format!("{:.4}", e.ssim), format!("{:.4}", e.flip), format!("{:.3e}", e.rel_mse)),
                None => ("-".into(), "-".into(), "-".into(), "-".into()),
            };
            let _ = writeln!(
                s,
                "{head}  {:>10}  {:>10}  {:>8}  {:>8}  {:>7}  {:>6}  {:>6}  {:>9}",
                f(c.wall_ms.map(|w| w.median), 2),
                f(c.gpu_ms.map(|w| w.median), 2),
                f(c.speedup_vs_reference, 2),
                f(c.memory.as_ref().map(|m| mib(m.peak_bytes)), 2),
                psnr,
                ssim,
                flip,
                rel
            );
        }
        let _ = writeln!(s, "\nGPU time per pass (median ms, submissions in brackets):");
        for c in self.cases.iter().filter(|c| c.ok()) {
            let passes: Vec<String> = c.passes.iter().map(|p| format!("{} {:.2} ({})", p.name, p.median_ms, p.count)).collect();
            let _ = writeln!(s, "  {:<scene_w$}  {:<label_w$}  {}", c.scene, c.label, if passes.is_empty() { "no timestamps".into() } else { passes.join(", ") });
        }
        let _ = writeln!(s, "\nlargest buffers held at the peak (MiB):");
        for c in self.cases.iter().filter(|c| c.ok() && c.headline) {
            if let Some(m) = &c.memory {
                let mut v: Vec<(&String, &u64)> = m.at_peak_by_name.iter().collect();
                v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
                let top: Vec<String> = v.iter().take(5).map(|(n, b)| format!("{n} {:.2}", mib(**b))).collect();
                let _ = writeln!(s, "  {:<scene_w$}  {:<label_w$}  {}", c.scene, c.label, top.join(", "));
            }
        }
        let skipped = self.cases.iter().filter(|c| !c.ok()).count();
        let _ = writeln!(
            s,
            "\n{} case(s), {} ok, {skipped} skipped; reference cache {}: {} hit(s), {} miss(es); {:.1} s in all",
            self.cases.len(),
            self.cases.len() - skipped,
            self.cache.dir,
            self.cache.hits,
            self.cache.misses,
            self.total_seconds
        );
        if !self.validation_messages.is_empty() {
            let _ = writeln!(s, "validation layer: {} message(s); first: {}", self.validation_messages.len(), self.validation_messages[0]);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_min_max() {
        assert_eq!(Stat::of(&[]), None);
        assert_eq!(Stat::of(&[3.0, 1.0, 2.0]), Some(Stat { median: 2.0, min: 1.0, max: 3.0 }));
        assert_eq!(Stat::of(&[4.0, 1.0, 2.0, 3.0]).unwrap().median, 2.5);
    }

    #[test]
    fn speedups_come_from_the_reference_of_the_same_frame() {
        let case = |tracer: &str, label: &str, wall: f64, spp: u32| {
            let mut c: CaseReport = serde_json::from_value(serde_json::json!({
                "label": label, "scene": "s", "scene_file": "s.toml", "triangles": null, "width": 8, "height": 6,
                "lens_samples": spp, "seed": 0, "tracer": tracer, "all_diffuse": false, "glass": "refract",
                "pixel_filter": "box", "headline": true, "layered": null, "status": "ok", "reason": null, "runs": 1,
                "warmup": 0, "wall_ms": null, "gpu_ms": null, "passes": [], "memory": null, "nonfinite_samples": null,
                "layer_collisions": null, "layer_fragments": null, "clusters": null, "cull_cone_triangles": null,
                "cull_triangles": null, "cull_surface_fragments": null, "cull_fragments": null, "error": null,
                "reference_key": null
            }))
            .unwrap();
            c.wall_ms = Some(Stat { median: wall, min: wall, max: wall });
            c
        };
        let mut cases = vec![case("reference", "reference", 300.0, 16), case("layered", "layered", 100.0, 16), case("layered", "layered", 50.0, 36)];
        fill_speedups(&mut cases);
        assert_eq!(cases[0].speedup_vs_reference, None);
        assert_eq!(cases[1].speedup_vs_reference, Some(3.0));
        // No reference at 36 samples in the run.
        assert_eq!(cases[2].speedup_vs_reference, None);
    }

    #[test]
    fn csv_quotes() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(num(Some(f64::INFINITY)), "inf");
        assert_eq!(num(None), "");
    }
}

fn default_glass() -> String {
    "refract".into()
}
