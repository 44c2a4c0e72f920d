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

/// Found by fuzzing: EXR files of a few hundred bytes whose headers, read leniently, declare
/// tiles of millions of pixels on a layer of 8 x 4 made the decoder allocate half a gigabyte to
/// two gigabytes. They are refused from the headers, before anything is allocated for pixels.
#[test]
fn exr_headers_declaring_huge_tiles_are_refused() {
    let dir = repo_root().join("tests/fuzz_regressions/exr_compare");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        let bytes = std::fs::read(&p).unwrap();
        let e = image_io::decode_exr_rgba(&bytes, image_io::MAX_EXR_PIXELS).unwrap_err();
        clean(&p, &e);
        seen += 1;
    }
    assert!(seen >= 2);
    let p = dir.join("small_file_declaring_the_pixel_limit.exr");
    let e = image_io::exr_size(&std::fs::read(&p).unwrap(), image_io::MAX_EXR_PIXELS).unwrap_err();
    assert!(e.contains("tiles of 973078592 x 64"), "{e}");
}

/// A file cut short after its headers: the chunk offset tables the headers declare do not fit
/// in what is left, which the headers alone show.
#[test]
fn exr_cut_short_after_its_headers_is_refused_from_them() {
    let dir = tempfile_dir("exr_cut_short");
    let path = dir.join("tall.exr");
    let img = image_io::Image { width: 1, height: 16384, pixels: vec![[0.5, 0.25, 1.0]; 16384] };
    image_io::write_exr_image(&path, &img).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(image_io::decode_exr_rgba(&bytes, image_io::MAX_EXR_PIXELS).is_ok());
    let cut = &bytes[..600.min(bytes.len())];
    let e = image_io::exr_size(cut, image_io::MAX_EXR_PIXELS).unwrap_err();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(e.contains("truncated EXR"), "{e}");
}

fn tempfile_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dofray_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A header claiming 10^12 pixels is refused from the headers, naming the limit and the flag
/// that raises it, before anything is allocated.
#[test]
fn exr_header_claiming_more_pixels_than_the_limit_names_the_limit() {
    let p = repo_root().join("tools/fuzz/seeds/exr_compare/claims_1e12_pixels.exr");
    let bytes = std::fs::read(&p).unwrap();
    let e = image_io::exr_size(&bytes, image_io::MAX_EXR_PIXELS).unwrap_err();
    assert!(e.contains("pixels or more, over the limit of 67108864") && e.contains("--max-pixels"), "{e}");
    assert!(image_io::decode_exr_rgba(&bytes, image_io::MAX_EXR_PIXELS).is_err());
}
