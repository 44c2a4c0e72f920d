//! What the fuzz targets share: a directory of external files for the inputs to name (the
//! glTF importer's buffers and images, the scene loader's glTF objects and environment map),
//! and the check that turns an error that came from a caught panic into a finding.
//!
//! The directory holds, beside well-formed files, the hostile ones the loaders must refuse: a
//! FIFO (a read would block), a link to /dev/zero (a read would never end), a link out of the
//! directory and a subdirectory. Mutated inputs that name them exercise the refusals.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The seed files the fixture is made of (written by `make_seeds`).
const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/seeds/fixture");

/// The fixture directory, made once per process.
pub fn fixture_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = std::env::temp_dir().join(format!("dofray_fuzz_{}", std::process::id()));
        let dir = root.join("scene");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(dir.join("sub")).expect("fixture directory");
        let read = |name: &str| std::fs::read(Path::new(FIXTURE).join(name)).expect("fixture seed (run make_seeds)");
        for name in ["quad.bin", "quad.gltf", "tex.png", "tex.jpg", "sky.exr"] {
            std::fs::write(dir.join(name), read(name)).expect("fixture file");
        }
        std::fs::write(dir.join("sub/quad.bin"), read("quad.bin")).expect("fixture file");
        std::fs::write(root.join("outside.bin"), read("quad.bin")).expect("fixture file");
        let _ = std::os::unix::fs::symlink("/dev/zero", dir.join("zero.bin"));
        let _ = std::os::unix::fs::symlink(root.join("outside.bin"), dir.join("out.bin"));
        let _ = std::process::Command::new("mkfifo").arg(dir.join("fifo.bin")).status();
        dir
    })
}

/// Every error must be one of the loaders' own checks: one that says a third-party decoder
/// panicked (caught by a `catch_unwind` backstop) is a check that is missing, so it is made a
/// crash here for libFuzzer to keep the input.
pub fn check_error(e: &dyn std::fmt::Display) {
    let text = e.to_string();
    assert!(!text.contains("panicked"), "an error from a caught panic: {text}");
}
