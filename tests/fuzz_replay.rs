//! Replays, through the fuzz targets' own entry points, every input kept for them: the seed
//! corpora (tools/fuzz/seeds/TARGET, bundled assets and hand-made hostile files) and every
//! crashing input a fuzzing run found (tests/fuzz_regressions/TARGET). Each must end in Ok or in
//! one of the loaders' own errors, never a panic, caught or not. No fuzzing engine needed: this
//! is the regression half of tools/fuzz.sh.

use std::path::{Path, PathBuf};

use dofray_engine::image_io;
use dofray_engine::scene::{file, gltf_import, mesh::Budget, textures};
use dofray_tests::repo_root;

fn inputs(target: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in [repo_root().join("tools/fuzz/seeds").join(target), repo_root().join("tests/fuzz_regressions").join(target)] {
        if let Ok(entries) = std::fs::read_dir(&dir) {
            out.extend(entries.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()));
        }
    }
    out.sort();
    out
}

/// An error is fine unless a caught panic made it.
fn clean(input: &Path, e: &dyn std::fmt::Display) {
    assert!(!e.to_string().contains("panicked"), "{}: error from a caught panic: {e}", input.display());
}

/// The fixture directory the fuzz targets resolve names in: the seeds' fixture files.
fn fixture() -> PathBuf {
    repo_root().join("tools/fuzz/seeds/fixture")
}

#[test]
fn scene_toml_inputs() {
    let seeds = inputs("scene_toml");
    assert!(!seeds.is_empty(), "no seeds: run `bash tools/fuzz.sh seeds`");
    for p in seeds {
        let Ok(text) = String::from_utf8(std::fs::read(&p).unwrap()) else { continue };
        if let Err(e) = file::parse_scene(&text, &fixture()) {
            clean(&p, &e);
        }
    }
}

#[test]
fn gltf_import_inputs() {
    let seeds = inputs("gltf_import");
    assert!(seeds.len() > 10);
    for p in seeds {
        let bytes = std::fs::read(&p).unwrap();
        if let Err(e) = gltf_import::import_gltf_bytes(&bytes, Some(&fixture()), &fixture().join("fuzz.gltf"), &Budget::default()) {
            clean(&p, &e);
        }
    }
}

#[test]
fn image_decode_inputs() {
    for p in inputs("image_decode") {
        let bytes = std::fs::read(&p).unwrap();
        match textures::decode_base_color(&bytes, &p, "replayed image", &mut Budget::default()) {
            Ok(t) => assert_eq!(t.texels.len(), (t.width * t.height) as usize),
            Err(e) => clean(&p, &e),
        }
    }
}

#[test]
fn exr_compare_inputs() {
    for p in inputs("exr_compare") {
        let bytes = std::fs::read(&p).unwrap();
        match image_io::decode_exr_rgba(&bytes, image_io::MAX_EXR_PIXELS) {
            Ok((w, h, px)) => assert_eq!(px.len(), w * h),
            Err(e) => clean(&p, &e),
        }
    }
}
