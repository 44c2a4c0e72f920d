//! Writing and reading frames: linear EXR (the `exr` crate) and a tone-mapped sRGB PNG for
//! people to look at. Place in the frame: after `resolve`, on the host.

use std::path::Path;

use crate::error::{Error, Result};
use crate::Frame;

/// A linear RGB image on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Linear RGB, row-major, top row first (`width * height` of them).
    pub pixels: Vec<[f32; 3]>,
}

impl From<&Frame> for Image {
    fn from(f: &Frame) -> Self {
        Image { width: f.width, height: f.height, pixels: f.pixels.clone() }
    }
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output { path: path.display().to_string(), message: e.to_string() }
}

/// Writes a frame as a linear RGB EXR (f32 channels).
pub fn write_exr(path: &Path, frame: &Frame) -> Result<()> {
    write_exr_image(path, &Image::from(frame))
}

/// Writes an image as a linear RGB EXR (f32 channels).
pub fn write_exr_image(path: &Path, img: &Image) -> Result<()> {
    let w = img.width as usize;
    exr::prelude::write_rgb_file(path, w, img.height as usize, |x, y| {
        let p = img.pixels[y * w + x];
        (p[0], p[1], p[2])
    })
    .map_err(|e| out_err(path, e))
}

/// Largest EXR file read by [`read_exr`], bytes.
pub const MAX_EXR_BYTES: u64 = 2 << 30;
/// Most pixels of an image read by [`read_exr`] (8192 x 8192: 768 MiB as RGB f32). Beyond it,
/// [`read_exr_limited`] (`dofray compare --max-pixels`) takes another limit.
pub const MAX_EXR_PIXELS: u64 = 8192 * 8192;

/// Largest side of an EXR tile read, unless the layer itself is larger.
const MAX_EXR_TILE_SIDE: u64 = 1024;

fn in_err(path: &Path, message: impl std::fmt::Display) -> Error {
    Error::Input { path: path.display().to_string(), message: message.to_string() }
}

/// Reads the first RGB(A) layer of an EXR file as linear RGB, within [`MAX_EXR_BYTES`] and
/// [`MAX_EXR_PIXELS`].
pub fn read_exr(path: &Path) -> Result<Image> {
    read_exr_limited(path, MAX_EXR_PIXELS)
}

/// [`read_exr`] with another pixel limit. Only a regular file is read (not a FIFO or device),
/// and no more than [`MAX_EXR_BYTES`] of it whatever length the OS reports.
pub fn read_exr_limited(path: &Path, max_pixels: u64) -> Result<Image> {
    let bytes = crate::files::read_capped(path, MAX_EXR_BYTES).map_err(|e| in_err(path, e))?;
    let (w, h, rgba) = decode_exr_rgba(&bytes, max_pixels).map_err(|m| in_err(path, m))?;
    Ok(Image { width: w as u32, height: h as u32, pixels: rgba.into_iter().map(|[r, g, b, _]| [r, g, b]).collect() })
}

/// Width and height of the first layer of EXR bytes, from the headers alone, after checking
/// every layer's size against `max_pixels`: nothing is allocated for the pixels before this.
pub fn exr_size(bytes: &[u8], max_pixels: u64) -> std::result::Result<(usize, usize), String> {
    use std::panic::{catch_unwind, AssertUnwindSafe};
    let meta = catch_unwind(AssertUnwindSafe(|| exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(bytes), false)))
        .map_err(|_| "the EXR reader panicked on the headers (corrupt file?)".to_string())?
        .map_err(|e| format!("EXR headers: {e}"))?;
    let mut first = None;
    let mut total = 0u64;
    for header in meta.headers.iter() {
        let (w, h) = (header.layer_size.width() as u64, header.layer_size.height() as u64);
        if w == 0 || h == 0 {
            return Err(format!("an EXR layer of {w} x {h} pixels"));
        }
        // The decoder sizes its buffers by the tile, not by the part of it inside the layer.
        if let exr::meta::BlockDescription::Tiles(t) = header.blocks {
            let (tw, th) = (t.tile_size.width() as u64, t.tile_size.height() as u64);
            if tw > w.max(MAX_EXR_TILE_SIDE) || th > h.max(MAX_EXR_TILE_SIDE) {
                return Err(format!("EXR tiles of {tw} x {th} pixels on a layer of {w} x {h}: a tile larger than its layer and than {MAX_EXR_TILE_SIDE} pixels a side"));
            }
        }
        total = total.saturating_add(w.saturating_mul(h));
        if total > max_pixels {
            return Err(format!(
                "the EXR's layers hold {total} pixels or more, over the limit of {max_pixels} (image_io::MAX_EXR_PIXELS; `dofray compare --max-pixels` raises it)"
            ));
        }
        first.get_or_insert((w as usize, h as usize));
    }
    // Every chunk of every part has an 8-byte entry in the offset tables after the headers, so a
    // file shorter than its tables is truncated: refused here, before a decoder allocates the
    // pixels its headers declare (a few hundred bytes can declare the whole pixel limit).
    let table_bytes = meta.headers.iter().fold(0u64, |n, h| n.saturating_add((h.chunk_count as u64).saturating_mul(8)));
    if table_bytes > bytes.len() as u64 {
        return Err(format!(
            "a truncated EXR: its headers declare {table_bytes} bytes of chunk offset tables, more than the file's {} bytes",
            bytes.len()
        ));
    }
    first.ok_or_else(|| "an EXR file with no layer".to_string())
}

/// Decodes the first RGB(A) layer of EXR bytes (largest resolution level) to RGBA f32, row
/// major, top row first; a missing alpha reads as 1. The sizes are checked from the headers
/// first ([`exr_size`]), and a panic in the decoder becomes an error.
pub fn decode_exr_rgba(bytes: &[u8], max_pixels: u64) -> std::result::Result<(usize, usize, Vec<[f32; 4]>), String> {
    use exr::prelude::{ReadChannels, ReadLayers};
    use std::panic::{catch_unwind, AssertUnwindSafe};
    exr_size(bytes, max_pixels)?;
    struct Pixels {
        width: usize,
        texels: Vec<[f32; 4]>,
    }
    let image = catch_unwind(AssertUnwindSafe(|| {
        exr::prelude::read()
            .no_deep_data()
            .largest_resolution_level()
            .rgba_channels(
                move |size: exr::math::Vec2<usize>, _: &exr::image::RgbaChannels| {
                    // The layer read is one of those checked above; the guard keeps an
                    // inconsistent file from allocating past the limit all the same.
                    let n = if (size.width() as u64).saturating_mul(size.height() as u64) <= max_pixels { size.width() * size.height() } else { 0 };
                    Pixels { width: size.width(), texels: vec![[0.0; 4]; n] }
                },
                |px: &mut Pixels, pos: exr::math::Vec2<usize>, (r, g, b, a): (f32, f32, f32, f32)| {
                    if let Some(t) = px.texels.get_mut(pos.y() * px.width + pos.x()) {
                        *t = [r, g, b, a];
                    }
                },
            )
            .first_valid_layer()
            .all_attributes()
            // Strict about the headers: a corrupted header read leniently goes on to decode
            // chunks sized by fields that no valid file has.
            .pedantic()
            .from_buffered(std::io::Cursor::new(bytes))
    }))
    .map_err(|_| "the EXR reader panicked (corrupt file?)".to_string())?
    .map_err(|e| format!("EXR: {e}"))?;
    let size = image.layer_data.size;
    let texels = image.layer_data.channel_data.pixels.texels;
    if texels.len() != size.width() * size.height() {
        return Err(format!("an EXR layer of {} x {} pixels over the limit of {max_pixels}", size.width(), size.height()));
    }
    Ok((size.width(), size.height(), texels))
}

/// sRGB transfer function of a linear value clamped to [0, 1].
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// 8-bit sRGB bytes of a linear image (exposure 1, clamped): what the PNG shows.
pub fn tonemap_srgb8(img: &Image) -> Vec<u8> {
    img.pixels.iter().flat_map(|p| p.map(|c| (linear_to_srgb(c) * 255.0 + 0.5) as u8)).collect()
}

/// Writes an image as an 8-bit sRGB PNG for people to look at (`tonemap_srgb8`).
pub fn write_png(path: &Path, img: &Image) -> Result<()> {
    write_png_rgb8(path, img.width, img.height, &tonemap_srgb8(img))
}

/// Writes `width * height` 8-bit sRGB pixels (`rgb`, 3 bytes each, row-major) as a PNG.
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| out_err(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    let mut writer = enc.write_header().map_err(|e| out_err(path, e))?;
    writer.write_image_data(rgb).map_err(|e| out_err(path, e))?;
    writer.finish().map_err(|e| out_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_is_exact() {
        let img = Image { width: 3, height: 2, pixels: vec![[0.0, 0.5, 1.0], [2.0, 1e-3, 7.5], [0.1, 0.2, 0.3], [1.0; 3], [0.0; 3], [100.0, 0.0, 3.0]] };
        let path = std::env::temp_dir().join(format!("dofray-io-{}.exr", std::process::id()));
        write_exr_image(&path, &img).unwrap();
        let back = read_exr(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(back, img);
    }

    #[test]
    fn srgb_curve_endpoints_and_midpoint() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        assert!((linear_to_srgb(0.2140) - 0.5).abs() < 1e-3);
        assert_eq!(linear_to_srgb(f32::NAN), 0.0);
        assert_eq!(linear_to_srgb(5.0), linear_to_srgb(1.0));
    }
}
