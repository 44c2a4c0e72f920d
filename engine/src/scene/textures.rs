//! Texture sources: procedural checkerboards, PNG/JPEG decoding for glTF base colour textures,
//! and latitude-longitude EXR environment maps.
//!
//! Place in the frame: upstream of everything. All results are linear RGBA f32, first row at
//! v = 0, which is what the shaders' bilinear lookups read without any conversion. Sizes are
//! checked against [`MAX_TEXTURE_SIZE`] from the file headers, before the decoder allocates.

use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use glam::Vec3;

use super::error::SceneError;
use super::files::read_file;
use super::mesh::{Budget, MAX_TEXTURE_SIZE};
use super::Texture;

/// sRGB transfer function to linear (IEC 61966-2-1).
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A checkerboard of `squares` x `squares` squares over uv [0, 1]^2, `color_a` at the square
/// containing uv (0, 0). Each square spans a whole number of texels (at least 512 texels along
/// each side in all) so that bilinear filtering blurs only a one-texel seam at each edge: the
/// squares stay crisp at any viewing distance a scene uses. Colours are linear RGB.
pub fn checker(squares: u32, color_a: Vec3, color_b: Vec3) -> Texture {
    let squares = squares.clamp(1, MAX_TEXTURE_SIZE);
    let per_square = 512u32.div_ceil(squares).max(1);
    let size = checker_size(squares);
    let mut texels = Vec::with_capacity((size * size) as usize);
    for y in 0..size {
        for x in 0..size {
            let odd = ((x / per_square) + (y / per_square)) % 2 == 1;
            let c = if odd { color_b } else { color_a };
            texels.push([c.x, c.y, c.z, 1.0]);
        }
    }
    Texture { width: size, height: size, texels }
}

/// Width (= height) in texels of [`checker`]'s texture for `squares` squares.
pub fn checker_size(squares: u32) -> u32 {
    let squares = squares.clamp(1, MAX_TEXTURE_SIZE);
    (512u32.div_ceil(squares).max(1) * squares).min(MAX_TEXTURE_SIZE)
}

/// Decodes a base colour texture (sRGB PNG or JPEG) as the glTF importer does: the size from the
/// header charged to the budget's texels first, then the decode under limits from that size.
pub fn decode_base_color(bytes: &[u8], path: &Path, what: &str, budget: &mut Budget) -> Result<Texture, SceneError> {
    let (w, h) = image_dimensions(bytes, path, what)?;
    let texels = w as usize * h as usize;
    budget
        .take("texels", texels, &format!("{what}: {w} x {h} texels"))
        .map_err(|message| SceneError::TooLarge { path: path.to_owned(), message })?;
    let texture = decode_image(bytes, true, path, what)?;
    if texture.texels.len() != texels {
        return Err(SceneError::Image {
            path: path.to_owned(),
            what: what.to_owned(),
            message: format!("decodes to {} x {} texels, not the {w} x {h} of its header", texture.width, texture.height),
        });
    }
    Ok(texture)
}

/// The format of a PNG or JPEG and its width and height, from its header alone: what the
/// loaders charge to the texel budget before anything is decoded.
pub fn image_dimensions(bytes: &[u8], path: &Path, what: &str) -> Result<(u32, u32), SceneError> {
    let (format, (w, h)) = header(bytes, path, what)?;
    let _ = format;
    Ok((w, h))
}

fn header(bytes: &[u8], path: &Path, what: &str) -> Result<(image::ImageFormat, (u32, u32)), SceneError> {
    let err = |message: String| SceneError::Image { path: path.to_owned(), what: what.to_owned(), message };
    let format = image::guess_format(bytes).map_err(|e| err(e.to_string()))?;
    if !matches!(format, image::ImageFormat::Png | image::ImageFormat::Jpeg) {
        return Err(SceneError::Unsupported {
            path: path.to_owned(),
            message: format!("{what}: only PNG and JPEG images are supported, not {format:?}"),
        });
    }
    let mut r = image::ImageReader::new(Cursor::new(bytes));
    r.set_format(format);
    let (w, h) = catch_unwind(AssertUnwindSafe(|| r.into_dimensions()))
        .map_err(|_| err("the image decoder panicked (corrupt image?)".into()))?
        .map_err(|e| err(e.to_string()))?;
    check_size(w, h, path, what)?;
    Ok((format, (w, h)))
}

/// Decodes a PNG or JPEG (format guessed from its bytes) to linear RGBA f32. `srgb` says
/// whether the colour channels are sRGB-encoded (glTF base colour textures are); alpha is always
/// linear. `path` and `what` only name the image in errors.
pub fn decode_image(bytes: &[u8], srgb: bool, path: &Path, what: &str) -> Result<Texture, SceneError> {
    let err = |message: String| SceneError::Image { path: path.to_owned(), what: what.to_owned(), message };
    // Read the size from the header first, so that an absurd size is refused before anything
    // is allocated for it.
    let (format, (w, h)) = header(bytes, path, what)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    // The decoder's own buffers: at most 16 bytes a pixel (RGBA f32) of the declared size, plus
    // slack for its line buffers.
    limits.max_alloc = Some(16 * u64::from(w) * u64::from(h) + (1 << 20));
    let mut reader = image::ImageReader::new(Cursor::new(bytes));
    reader.set_format(format);
    reader.limits(limits);
    // The decoders are third-party code fed with untrusted bytes: a panic becomes an error.
    let decoded = catch_unwind(AssertUnwindSafe(|| reader.decode()))
        .map_err(|_| err("the image decoder panicked (corrupt image?)".into()))?
        .map_err(|e| err(e.to_string()))?;
    let (width, height) = (decoded.width(), decoded.height());
    check_size(width, height, path, what)?;
    let texels = match decoded {
        // 8-bit images (nearly all): a 256-entry table instead of a powf per channel.
        image::DynamicImage::ImageLuma8(_)
        | image::DynamicImage::ImageLumaA8(_)
        | image::DynamicImage::ImageRgb8(_)
        | image::DynamicImage::ImageRgba8(_) => {
            let lut: Vec<f32> = (0..256)
                .map(|i| {
                    let c = i as f32 / 255.0;
                    if srgb {
                        srgb_to_linear(c)
                    } else {
                        c
                    }
                })
                .collect();
            decoded
                .to_rgba8()
                .pixels()
                .map(|p| {
                    let [r, g, b, a] = p.0;
                    [lut[r as usize], lut[g as usize], lut[b as usize], a as f32 / 255.0]
                })
                .collect()
        }
        other => other
            .to_rgba32f()
            .pixels()
            .map(|p| {
                let [r, g, b, a] = p.0;
                let f = |c: f32| {
                    let c = if c.is_finite() { c.clamp(0.0, 1.0) } else { 0.0 };
                    if srgb {
                        srgb_to_linear(c)
                    } else {
                        c
                    }
                };
                [f(r), f(g), f(b), a.clamp(0.0, 1.0)]
            })
            .collect(),
    };
    Ok(Texture { width, height, texels })
}

fn check_size(w: u32, h: u32, path: &Path, what: &str) -> Result<(), SceneError> {
    if w == 0 || h == 0 {
        return Err(SceneError::Image {
            path: path.to_owned(),
            what: what.to_owned(),
            message: format!("empty image ({w} x {h})"),
        });
    }
    if w > MAX_TEXTURE_SIZE || h > MAX_TEXTURE_SIZE {
        return Err(SceneError::TooLarge {
            path: path.to_owned(),
            message: format!("{what} is {w} x {h} texels, over the limit of {MAX_TEXTURE_SIZE} x {MAX_TEXTURE_SIZE}"),
        });
    }
    Ok(())
}

/// Reads a latitude-longitude environment map: the first RGB(A) layer of an OpenEXR file, at its
/// largest resolution level, as linear f32 (row 0 at the top, v = 0, the zenith). A missing
/// alpha channel reads as 1. Negative radiance (which some filters leave behind) is clamped to
/// zero; NaN or infinite texels are an error rather than a NaN that would spread over the image.
/// The file is read within the budget's bytes and its size, from the headers, charged to its
/// texels before any pixel is decoded.
pub fn load_exr(path: &Path, budget: &mut Budget) -> Result<(u32, u32, Vec<[f32; 4]>), SceneError> {
    let what = "environment map";
    let bytes = read_file(path, budget)?;
    let (w, h) = crate::image_io::exr_size(&bytes, MAX_EXR_PIXELS)
        .map_err(|message| SceneError::Image { path: path.to_owned(), what: what.to_owned(), message })?;
    check_size(u32::try_from(w).unwrap_or(u32::MAX), u32::try_from(h).unwrap_or(u32::MAX), path, what)?;
    budget
        .take("texels", w * h, &format!("{what}: {w} x {h} texels"))
        .map_err(|message| SceneError::TooLarge { path: path.to_owned(), message })?;
    let (width, height, mut texels) = crate::image_io::decode_exr_rgba(&bytes, (w * h) as u64)
        .map_err(|message| SceneError::Image { path: path.to_owned(), what: what.to_owned(), message })?;
    if let Some(i) = texels.iter().position(|t| t.iter().any(|c| !c.is_finite())) {
        return Err(SceneError::NonFinite {
            path: path.to_owned(),
            what: format!("{what} texel ({}, {})", i % width, i / width),
        });
    }
    for t in &mut texels {
        for c in &mut t[..3] {
            *c = c.max(0.0);
        }
    }
    Ok((width as u32, height as u32, texels))
}

/// Most pixels of an environment map: the texture size limit squared.
const MAX_EXR_PIXELS: u64 = MAX_TEXTURE_SIZE as u64 * MAX_TEXTURE_SIZE as u64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_curve_endpoints() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        assert!((srgb_to_linear(0.5) - 0.21404).abs() < 1e-4);
    }

    #[test]
    fn checker_squares_align_with_texels() {
        let a = Vec3::new(1.0, 0.0, 0.0);
        let b = Vec3::new(0.0, 0.0, 1.0);
        let t = checker(8, a, b);
        assert_eq!((t.width, t.height), (512, 512));
        let at = |x: u32, y: u32| t.texels[(y * t.width + x) as usize];
        assert_eq!(at(0, 0), [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(at(63, 63), [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(at(64, 0), [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(at(64, 64), [1.0, 0.0, 0.0, 1.0]);
        // A count that does not divide 512 still gives whole squares.
        let t = checker(10, a, b);
        assert_eq!(t.width % 10, 0);
        assert!(t.width >= 512);
    }

    #[test]
    fn decodes_srgb_png_to_linear() {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 2, 1);
            enc.set_color(png::ColorType::Rgba);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[255, 128, 0, 255, 0, 0, 0, 128]).unwrap();
        }
        let t = decode_image(&bytes, true, Path::new("mem.png"), "test image").unwrap();
        assert_eq!((t.width, t.height), (2, 1));
        assert!((t.texels[0][1] - srgb_to_linear(128.0 / 255.0)).abs() < 1e-6);
        assert_eq!(t.texels[0][0], 1.0);
        assert!((t.texels[1][3] - 128.0 / 255.0).abs() < 1e-6);
        let t = decode_image(&bytes, false, Path::new("mem.png"), "test image").unwrap();
        assert!((t.texels[0][1] - 128.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn rejects_garbage_and_huge_images() {
        let e = decode_image(b"definitely not an image", true, Path::new("x"), "t").unwrap_err();
        assert!(matches!(e, SceneError::Unsupported { .. } | SceneError::Image { .. }), "{e}");
        // A PNG of 100000 x 1 pixels: refused from its header, over the size limit.
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 100_000, 1);
            enc.set_color(png::ColorType::Grayscale);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&vec![0u8; 100_000]).unwrap();
        }
        let e = decode_image(&bytes, true, Path::new("x"), "t").unwrap_err();
        assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
        // Truncated real PNG.
        let mut ok = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut ok, 16, 16);
            enc.set_color(png::ColorType::Rgb);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[7u8; 16 * 16 * 3]).unwrap();
        }
        for cut in [8, 20, 33, ok.len() / 2, ok.len() - 13] {
            assert!(decode_image(&ok[..cut], true, Path::new("x"), "t").is_err());
        }
    }

    #[test]
    fn reads_exr_environment() {
        let path = std::env::temp_dir().join(format!("dofray_env_{}.exr", std::process::id()));
        exr::prelude::write_rgba_file(&path, 4, 2, |x, y| (x as f32, y as f32, -1.0f32, 1.0f32)).unwrap();
        let load_exr = |p: &Path| load_exr(p, &mut Budget::default());
        let (w, h, t) = load_exr(&path).unwrap();
        assert_eq!((w, h), (4, 2));
        assert_eq!(t[4 + 3], [3.0, 1.0, 0.0, 1.0]);
        exr::prelude::write_rgba_file(&path, 2, 2, |x, _| {
            (if x == 1 { f32::NAN } else { 0.0 }, 0.0f32, 0.0f32, 1.0f32)
        })
        .unwrap();
        assert!(matches!(load_exr(&path), Err(SceneError::NonFinite { .. })));
        std::fs::write(&path, b"v/1\x01 truncated").unwrap();
        assert!(matches!(load_exr(&path), Err(SceneError::Image { .. })));
        let _ = std::fs::remove_file(&path);
        assert!(matches!(load_exr(&path), Err(SceneError::Io { .. })));
    }
}
