//! The glTF/GLB importer on arbitrary bytes, as a file of the fixture directory would be
//! imported: its external buffers and images resolved there (`import_gltf_bytes` with that
//! directory is what `import_gltf` does after reading the file).
#![no_main]

use libfuzzer_sys::fuzz_target;
use dofray_engine::scene::{gltf_import, mesh::Budget};

fuzz_target!(|data: &[u8]| {
    let dir = dofray_fuzz::fixture_dir();
    let path = dir.join("fuzz.gltf");
    if let Err(e) = gltf_import::import_gltf_bytes(data, Some(dir), &path, &Budget::default()) {
        dofray_fuzz::check_error(&e);
    }
});
