//! The PNG/JPEG decoding of base colour textures exactly as the glTF importer calls it
//! (`textures::decode_base_color`: the header's size charged to the texel budget, then the
//! decode under limits from that size).
#![no_main]

use libfuzzer_sys::fuzz_target;
use dofray_engine::scene::{mesh::Budget, textures};

fuzz_target!(|data: &[u8]| {
    let mut budget = Budget::default();
    match textures::decode_base_color(data, std::path::Path::new("fuzz.img"), "fuzzed image", &mut budget) {
        Ok(t) => assert_eq!(t.texels.len(), t.width as usize * t.height as usize),
        Err(e) => dofray_fuzz::check_error(&e),
    }
});
