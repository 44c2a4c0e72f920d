//! The EXR reader of `dofray compare` (and of environment maps): `image_io::decode_exr_rgba`
//! is what `read_exr` runs on the file's bytes once they are read within their cap.
#![no_main]

use libfuzzer_sys::fuzz_target;
use dofray_engine::image_io;

fuzz_target!(|data: &[u8]| {
    match image_io::decode_exr_rgba(data, image_io::MAX_EXR_PIXELS) {
        Ok((w, h, px)) => assert_eq!(px.len(), w * h),
        Err(e) => dofray_fuzz::check_error(&e),
    }
});
