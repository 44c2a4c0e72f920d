//! `dofray bench` through its library entry (`dofray_engine::bench::run`), on a tiny suite
//! (32x24, 2 lens samples, one bundled scene) with the validation layer on: the JSON report has
//! every documented field, the CSV has the same rows and figures, the plots are written, and the
//! reference cache is reused by a second run and missed by a change of settings.
//!
//! A layered case is in each suite: until the layered tracer renders, it must be reported as
//! `skipped` with a reason (not fail the run); once it does, it must carry error figures.

use std::path::{Path, PathBuf};

use dofray_engine::bench::{self, Case, Options, Suite};
use dofray_engine::{LayeredSettings, SecondarySettings, Tracer};
use dofray_tests::repo_root;
use serde_json::Value;

fn scratch(name: &str) -> PathBuf {
    let d = repo_root().join("target/test-output/bench").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scene() -> PathBuf {
    repo_root().join("scenes/teapot_mirror.toml")
}

fn case(label: &str, tracer: Tracer, seed: u32, spp: u32) -> Case {
    // Cluster images to scale with the 32x24 frame: the default 512x512 ones would make each
    // layered render of the mirror teapot take seconds on lavapipe.
    let mut secondary = SecondarySettings { image_size: 32, ..SecondarySettings::default() };
    secondary.clusters.target_clusters = 4;
    Case { seed, headline: true, secondary, ..Case::new(label, &scene(), (32, 24), spp, tracer) }
}

fn tiny_suite() -> Suite {
    Suite {
        name: "tiny".into(),
        cases: vec![
            case("reference", Tracer::Reference, 0, 2),
            case("layered", Tracer::Layered, 0, 2),
            Case { label: "layered sectors=1".into(), layered: LayeredSettings { sectors: 1, ..LayeredSettings::default() }, headline: false, ..case("", Tracer::Layered, 0, 2) },
            // Settings the engine refuses: reported as skipped, with the engine's reason.
            Case { label: "layered sectors=3".into(), layered: LayeredSettings { sectors: 3, ..LayeredSettings::default() }, headline: false, ..case("", Tracer::Layered, 0, 2) },
        ],
    }
}

fn options(cache: &Path) -> Options {
    let device = std::env::var("DOFRAY_TEST_DEVICE").ok().map(|d| d.parse().unwrap()).unwrap_or_default();
    Options { device, validation: true, runs: 2, warmup: 1, cache_dir: cache.to_path_buf(), ..Options::default() }
}

fn run(suite: &Suite, cache: &Path) -> bench::Report {
    let r = bench::run(suite, &options(cache)).expect("bench run");
    assert!(r.validation_messages.is_empty(), "validation layer said:\n{}", r.validation_messages.join("\n"));
    r
}

fn keys(v: &Value, what: &str, expected: &[&str]) {
    let obj = v.as_object().unwrap_or_else(|| panic!("{what} is not an object: {v}"));
    for k in expected {
        assert!(obj.contains_key(*k), "{what} lacks the documented field {k:?}: {v}");
    }
}

/// serde_json parses floats to within an ulp or so (without its `float_roundtrip` feature).
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

/// A CSV line split into fields (RFC 4180 quotes).
fn csv_split(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted, mut chars) = (Vec::new(), String::new(), false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

#[test]
fn json_report_has_every_documented_field_and_csv_the_same_rows() {
    let dir = scratch("fields");
    let report = run(&tiny_suite(), &dir.join("cache"));
    let out = bench::write_outputs(&report, &dir).expect("write outputs");

    let json: Value = serde_json::from_str(&std::fs::read_to_string(&out.json).unwrap()).unwrap();
    keys(
        &json,
        "report",
        &["schema", "dofray_version", "suite", "command", "created_unix", "total_seconds", "device", "options", "cache", "scenes", "cases", "validation_messages"],
    );
    assert_eq!(json["schema"], "dofray-bench/1");
    keys(&json["device"], "device", &["index", "name", "kind", "driver", "api_version"]);
    for k in ["name", "driver", "api_version"] {
        assert!(!json["device"][k].as_str().unwrap().is_empty(), "device {k} is empty");
    }
    keys(&json["options"], "options", &["runs", "warmup", "validation", "memory_budget_bytes"]);
    keys(&json["cache"], "cache", &["dir", "hits", "misses", "entries"]);
    let entries = json["cache"]["entries"].as_array().unwrap();
    assert_eq!(entries.len(), 1, "one distinct reference");
    keys(
        &entries[0],
        "cache entry",
        &[
            "key", "status", "file", "scene", "scene_hash", "width", "height", "lens_samples", "seed", "all_diffuse", "pixel_filter",
            "rays_per_submission", "engine_version", "shader_hash", "device", "driver",
        ],
    );
    let scenes = json["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 1);
    keys(&scenes[0], "scene", &["name", "file", "triangles", "load_seconds", "upload_seconds", "status", "reason"]);
    assert_eq!(scenes[0]["status"], "ok");
    assert!(scenes[0]["triangles"].as_u64().unwrap() > 1000);

    let cases = json["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4);
    assert_eq!(cases[3]["status"], "skipped");
    assert!(cases[3]["reason"].as_str().unwrap().contains("sectors"), "{}", cases[3]);
    let case_fields = [
        "label", "scene", "scene_file", "triangles", "width", "height", "lens_samples", "seed", "tracer", "all_diffuse", "pixel_filter",
        "headline", "layered", "status", "reason", "runs", "warmup", "wall_ms", "gpu_ms", "passes", "memory", "nonfinite_samples", "layer_collisions", "layer_fragments", "clusters",
        "cull_cone_triangles", "cull_triangles", "cull_surface_fragments", "cull_fragments", "counters", "error",
        "reference_key", "speedup_vs_reference",
    ];
    for c in cases {
        keys(c, "case", &case_fields);
        match c["status"].as_str().unwrap() {
            "ok" => {
                keys(&c["wall_ms"], "wall_ms", &["median", "min", "max"]);
                keys(&c["gpu_ms"], "gpu_ms", &["median", "min", "max"]);
                keys(&c["memory"], "memory", &["peak_bytes", "peak_by_name", "budget_bytes"]);
                assert!(c["memory"]["peak_bytes"].as_u64().unwrap() > 0);
                assert!(!c["memory"]["peak_by_name"].as_object().unwrap().is_empty());
                let passes = c["passes"].as_array().unwrap();
                assert!(!passes.is_empty());
                for p in passes {
                    keys(p, "pass", &["name", "median_ms", "min_ms", "max_ms", "count"]);
                    assert!(p["min_ms"].as_f64().unwrap() <= p["median_ms"].as_f64().unwrap());
                    assert!(p["median_ms"].as_f64().unwrap() <= p["max_ms"].as_f64().unwrap());
                }
                assert_eq!(c["nonfinite_samples"], 0);
                if c["tracer"] == "reference" {
                    assert!(c["error"].is_null() && c["layered"].is_null());
                    let names: Vec<&str> = passes.iter().map(|p| p["name"].as_str().unwrap()).collect();
                    assert_eq!(names, ["reference/trace", "resolve/resolve"]);
                } else {
                    keys(&c["error"], "error", &["rel_mse", "mse", "psnr", "ssim", "flip", "max_abs_error"]);
                    keys(&c["layered"], "layered", &["layers", "sectors", "narrowing_iterations", "hit_test"]);
                    assert!(c["error"]["ssim"].as_f64().unwrap() > 0.0, "{c}");
                    assert_eq!(c["reference_key"], entries[0]["key"]);
                }
            }
            "skipped" => {
                assert_ne!(c["tracer"], "reference", "the reference must render: {c}");
                assert!(!c["reason"].as_str().unwrap().is_empty());
                eprintln!("skipped as expected until it renders: {} ({})", c["label"], c["reason"]);
            }
            s => panic!("unknown status {s}"),
        }
    }
    assert_eq!(cases[0]["status"], "ok");

    // The CSV: a header and the same rows, in the same order, with the same figures.
    let csv = std::fs::read_to_string(&out.csv).unwrap();
    let mut lines = csv.lines();
    let header = csv_split(lines.next().unwrap());
    for col in bench::report::CSV_COLUMNS {
        assert!(header.iter().any(|h| h == col), "CSV lacks column {col}");
    }
    assert!(header.iter().any(|h| h == "pass_ms:reference/trace"), "{header:?}");
    assert!(header.iter().any(|h| h == "layered.sectors"), "{header:?}");
    let rows: Vec<Vec<String>> = lines.map(csv_split).collect();
    assert_eq!(rows.len(), cases.len());
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for (row, c) in rows.iter().zip(cases) {
        assert_eq!(row.len(), header.len());
        assert_eq!(row[col("label")], c["label"].as_str().unwrap());
        assert_eq!(row[col("status")], c["status"].as_str().unwrap());
        assert_eq!(row[col("device")], json["device"]["name"].as_str().unwrap());
        if c["status"] == "ok" {
            assert!(same(row[col("wall_ms_median")].parse().unwrap(), c["wall_ms"]["median"].as_f64().unwrap()));
            assert_eq!(row[col("peak_bytes")].parse::<u64>().unwrap(), c["memory"]["peak_bytes"].as_u64().unwrap());
            let trace = c["passes"].as_array().unwrap().iter().find(|p| p["name"] == "reference/trace");
            if let Some(t) = trace {
                assert!(same(row[col("pass_ms:reference/trace")].parse().unwrap(), t["median_ms"].as_f64().unwrap()));
            }
            if !c["error"].is_null() {
                assert!(same(row[col("ssim")].parse().unwrap(), c["error"]["ssim"].as_f64().unwrap()));
            }
        } else {
            assert_eq!(row[col("wall_ms_median")], "");
        }
    }

    assert!(report.table().contains(&report.device.name));
    assert!(report.table().contains("skipped"));
    // The plots, and again with every image-space case skipped (as before the layered tracer).
    let mut bare = report.clone();
    for c in bare.cases.iter_mut().filter(|c| c.tracer != "reference") {
        (c.status, c.reason, c.error, c.wall_ms, c.gpu_ms) = ("skipped".into(), Some("test".into()), None, None, None);
        c.passes.clear();
    }
    let bare_out = bench::write_outputs(&bare, &dir.join("bare")).expect("plots without image-space results");
    assert_eq!(out.plots.len(), 6);
    for p in out.plots.iter().chain(&bare_out.plots) {
        let bytes = std::fs::read(p).unwrap();
        assert!(bytes.len() > 1000, "{} is {} bytes", p.display(), bytes.len());
        match p.extension().and_then(|e| e.to_str()) {
            Some("png") => assert_eq!(&bytes[1..4], b"PNG"),
            Some("svg") => assert!(String::from_utf8_lossy(&bytes).contains("<svg")),
            e => panic!("unexpected plot {e:?}"),
        }
    }
}

#[test]
fn reference_cache_is_reused_and_missed_by_a_change_of_settings() {
    let dir = scratch("cache");
    let cache = dir.join("cache");

    let first = run(&tiny_suite(), &cache);
    assert_eq!((first.cache.hits, first.cache.misses), (0, 1), "a fresh cache misses once");
    let key = &first.cache.entries[0].key;
    assert!(cache.join(format!("{key}.exr")).is_file() && cache.join(format!("{key}.json")).is_file());

    let second = run(&tiny_suite(), &cache);
    assert_eq!((second.cache.hits, second.cache.misses), (1, 0), "the second run reuses the cache");
    assert_eq!(&second.cache.entries[0].key, key);
    for (a, b) in first.cases.iter().zip(&second.cases) {
        assert_eq!(a.error, b.error, "{}: the cached reference gives the same error", a.label);
    }

    let reseeded = Suite { name: "tiny".into(), cases: vec![case("reference", Tracer::Reference, 7, 2), case("layered", Tracer::Layered, 7, 2)] };
    let third = run(&reseeded, &cache);
    assert_eq!((third.cache.hits, third.cache.misses), (0, 1), "another seed misses");
    assert_ne!(&third.cache.entries[0].key, key);

    let more_samples = Suite { name: "tiny".into(), cases: vec![case("layered", Tracer::Layered, 0, 3)] };
    let fourth = run(&more_samples, &cache);
    // Without a timed reference case the reference is needed only for an image-space case that
    // rendered; until the layered tracer does, no reference is looked up.
    if fourth.cases[0].status == "ok" {
        assert_eq!((fourth.cases[0].error.is_some(), fourth.cache.hits, fourth.cache.misses), (true, 0, 1), "other lens samples miss");
        let again = run(&more_samples, &cache);
        assert_eq!((again.cache.hits, again.cache.misses), (1, 0));
    } else {
        assert_eq!((fourth.cache.hits, fourth.cache.misses), (0, 0));
    }
    assert_eq!(std::fs::read_dir(&cache).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "exr")).count(), 2 + (fourth.cases[0].status == "ok") as usize);
}
