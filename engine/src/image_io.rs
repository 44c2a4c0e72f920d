//! Writing and reading frames: linear EXR (the `exr` crate) and a tone-mapped sRGB PNG for
//! people to look at. Place in the frame: after `resolve`, on the host.

use std::path::Path;

use crate::error::{Error, Result};
use crate::Frame;

/// A linear RGB image on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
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

pub fn write_exr(path: &Path, frame: &Frame) -> Result<()> {
    write_exr_image(path, &Image::from(frame))
}

pub fn write_exr_image(path: &Path, img: &Image) -> Result<()> {
    let w = img.width as usize;
    exr::prelude::write_rgb_file(path, w, img.height as usize, |x, y| {
        let p = img.pixels[y * w + x];
        (p[0], p[1], p[2])
    })
    .map_err(|e| out_err(path, e))
}

/// Reads the first RGB(A) layer of an EXR file as linear RGB.
pub fn read_exr(path: &Path) -> Result<Image> {
    use exr::prelude::read_first_rgba_layer_from_file;
    let image = read_first_rgba_layer_from_file(
        path,
        |resolution, _| (resolution.width(), vec![[0f32; 3]; resolution.width() * resolution.height()]),
        |(w, px), pos, (r, g, b, _a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b],
    )
    .map_err(|e| out_err(path, e))?;
    let size = image.layer_data.size;
    Ok(self::Image { width: size.width() as u32, height: size.height() as u32, pixels: image.layer_data.channel_data.pixels.1 })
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

pub fn write_png(path: &Path, img: &Image) -> Result<()> {
    write_png_rgb8(path, img.width, img.height, &tonemap_srgb8(img))
}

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
