//! The TOML scene loader (`scene::file::parse_scene`) on arbitrary text, with the glTF files,
//! images, environment map and hostile files of the fixture directory to name.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Err(e) = dofray_engine::scene::file::parse_scene(text, dofray_fuzz::fixture_dir()) {
        dofray_fuzz::check_error(&e);
    }
});
