//! `dofray bench`: run a suite of render cases on one device and write the figures
//! (`dofray_engine::bench`): a table on the terminal, `report.json`, `report.csv`, `table.txt`
//! and the plots (SVG and PNG) under `--out`.
//!
//! Exit status: 0 when every case ran or was skipped for a reason of its own (a layered case
//! before the layered tracer exists); 1 when a reference case was skipped, the validation layer
//! (`--validate`) said anything, or an error stopped the run (no device, an unwritable output).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use dofray_engine::bench::{self, suite, Options, Progress, Suite};
use dofray_engine::vk::DeviceSelector;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// 160x120, 16 lens samples, the bundled scenes, the reference and a few layered settings
    /// (the default; under 5 minutes on lavapipe with 2 cores).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// The paper's settings: 800x600, 100 lens samples, and sweeps of lens samples (16/36/100),
    /// lens sectors (1/4/16), narrowing iterations (0-4) and layers (2/4/8).
    #[arg(long, conflicts_with = "preset")]
    pub full: bool,
    /// A named suite instead: "primary" (the primary stage alone, every surface diffuse, at
    /// 320x240 and 100 lens samples, with the discontinuity and triangle-count scenes),
    /// "secondary" (the whole frame at 800x600 and 100 lens samples, with the paper's Table 1
    /// and Fig. 6 sweeps on the first scene; --size sets a smaller frame) or "memory" (the whole
    /// frame at 800x600 and 100 lens samples with the N-buffer levels capped and a narrower
    /// guard band: memory against time and error).
    #[arg(long)]
    pub preset: Option<String>,
    /// Only these scenes: bundled scene names (teapot_mirror, water, dragon_mirror,
    /// sphere_mirror) or paths of scene files, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub scenes: Vec<String>,
    /// Device index or part of its name (see `dofray devices`).
    #[arg(long)]
    pub device: Option<String>,
    /// Timed frames per case; the report gives their median (default 5).
    #[arg(long)]
    pub runs: Option<u32>,
    /// Frames rendered and thrown away before the timed ones (default 1 quick, 2 full).
    #[arg(long)]
    pub warmup: Option<u32>,
    /// Output directory.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Reference image cache (default: OUT/cache).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Every case at this size instead of the preset's (e.g. a full sweep at 320x240).
    #[arg(long, value_parser = crate::parse_size)]
    pub size: Option<(u32, u32)>,
    /// Khronos validation layer on; any message makes the command fail.
    #[arg(long)]
    pub validate: bool,
    /// Device memory budget in MiB.
    #[arg(long)]
    pub budget_mib: Option<u64>,
    /// Write the JSON, CSV and table but no plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Print the cases of the suite and exit without rendering.
    #[arg(long)]
    pub list: bool,
    /// Render nothing: read a report.json written before, print its table and rewrite its CSV,
    /// table and plots under --out.
    #[arg(long, value_name = "REPORT_JSON")]
    pub from_report: Option<PathBuf>,
}

/// A scene argument: a bundled scene's name, or a path to a scene file.
fn resolve_scene(name: &str, dir: &Path) -> Result<PathBuf, String> {
    if suite::BUNDLED_SCENES.contains(&name) {
        return Ok(dir.join(format!("{name}.toml")));
    }
    let p = PathBuf::from(name);
    if p.is_file() {
        return Ok(p);
    }
    Err(format!("no scene {name:?}: expected one of {} or a scene file", suite::BUNDLED_SCENES.join(", ")))
}

fn write(report: &bench::Report, args: &BenchArgs) -> Result<(), Box<dyn std::error::Error>> {
    if args.no_plots {
        bench::write_reports(report, &args.out)?;
        println!("wrote {}, {} and {}", args.out.join("report.json").display(), args.out.join("report.csv").display(), args.out.join("table.txt").display());
    } else {
        let out = bench::write_outputs(report, &args.out)?;
        println!("wrote {}, {}, {}", out.json.display(), out.csv.display(), out.table.display());
        for p in &out.plots {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

pub fn run(args: BenchArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    if let Some(path) = &args.from_report {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let report: bench::Report = serde_json::from_str(&text).map_err(|e| format!("{}: not a bench report: {e}", path.display()))?;
        println!("{}", report.table());
        write(&report, &args)?;
        return Ok(ExitCode::SUCCESS);
    }
    let dir = suite::default_scene_dir();
    let mut scenes = if args.scenes.is_empty() {
        suite::bundled_scenes(&dir)
    } else {
        args.scenes.iter().map(|s| resolve_scene(s.trim(), &dir)).collect::<Result<Vec<_>, _>>()?
    };
    let mut s: Suite = match args.preset.as_deref() {
        Some("primary") => {
            if args.scenes.is_empty() {
                scenes.extend(["thin_posts", "scaling_10k", "scaling_100k", "scaling_1m"].map(|n| dir.join(format!("{n}.toml"))));
            }
            Suite::primary(&scenes)
        }
        Some("secondary") => Suite::secondary(&scenes, args.size.unwrap_or((800, 600)), 100),
        Some("memory") => Suite::memory(&scenes, args.size.unwrap_or((800, 600)), 100),
        Some(other) => return Err(format!("unknown preset {other:?}: expected \"primary\", \"secondary\" or \"memory\"").into()),
        None if args.full => Suite::full(&scenes),
        None => Suite::quick(&scenes),
    };
    if let Some((w, h)) = args.size {
        s.set_size(w, h);
    }
    let (runs, warmup) = if args.full { (5, 2) } else { (5, 1) };
    let opts = Options {
        device: args.device.as_deref().map(|d| d.parse::<DeviceSelector>().unwrap()).unwrap_or_default(),
        validation: args.validate,
        memory_budget: args.budget_mib.map(|m| m << 20),
        runs: args.runs.unwrap_or(runs),
        warmup: args.warmup.unwrap_or(warmup),
        cache_dir: args.cache.clone().unwrap_or_else(|| args.out.join("cache")),
        command: Some(std::env::args().collect::<Vec<_>>().join(" ")),
    };
    if args.list {
        for c in &s.cases {
            println!("{:<14} {:<32} {}x{} {:>3} spp{}", c.scene_name(), c.label, c.width, c.height, c.lens_samples, if c.headline { "  (headline)" } else { "" });
        }
        println!("{} cases", s.cases.len());
        return Ok(ExitCode::SUCCESS);
    }
    let started = std::time::Instant::now();
    let mut progress = |p: Progress| match p {
        Progress::Scene(sr) => match &sr.reason {
            None => eprintln!(
                "scene {}: {} triangles, loaded in {:.2} s, uploaded in {:.2} s",
                sr.name,
                sr.triangles.unwrap_or(0),
                sr.load_seconds.unwrap_or(0.0),
                sr.upload_seconds.unwrap_or(0.0)
            ),
            Some(r) => eprintln!("scene {}: {r}", sr.name),
        },
        Progress::CaseStarted { .. } => {}
        Progress::CaseDone { index, total, report } => {
            let what = match (&report.status[..], report.wall_ms) {
                ("ok", Some(w)) => format!("{:.1} ms", w.median),
                _ => format!("skipped: {}", report.reason.as_deref().unwrap_or("?")),
            };
            eprintln!("[{:>3}/{total}] {:>6.1} s  {:<14} {:<30} {what}", index + 1, started.elapsed().as_secs_f64(), report.scene, report.label);
        }
    };
    let report = bench::run_with_progress(&s, &opts, &mut progress)?;
    println!("\n{}", report.table());
    write(&report, &args)?;
    let bad_reference: Vec<&bench::CaseReport> = report.cases.iter().filter(|c| c.tracer == "reference" && !c.ok()).collect();
    for c in &bad_reference {
        eprintln!("dofray bench: reference case {} / {} failed: {}", c.scene, c.label, c.reason.as_deref().unwrap_or("?"));
    }
    for m in &report.validation_messages {
        eprintln!("validation: {m}");
    }
    Ok(if bad_reference.is_empty() && report.validation_messages.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
