//! Image comparison: relative MSE, MSE, PSNR, SSIM and FLIP between a test image and a reference,
//! a false-colour difference image, and thresholds that gate a CI job (`dofray compare`).
//!
//! Every function takes the **test image first and the reference second** (`a`, `b`): relative MSE
//! divides by the reference and FLIP treats `b` as its reference. Both images must have the same
//! size; a mismatch is an [`Error`], never a panic.
//!
//! What each metric sees (the images are linear RGB, possibly HDR):
//! - [`mse`], [`rel_mse`] and the maximum absolute error: the raw linear values.
//! - [`psnr`]: linear values clamped to [0, 1], peak 1.
//! - [`ssim`] and [`flip`]: the image as it is shown, i.e. clamped and sRGB-encoded with
//!   [`linear_to_srgb`] (exposure 1), as in the PNG that
//!   `write_png` writes. SSIM uses those sRGB values as floats; FLIP takes 8-bit sRGB
//!   ([`tonemap_srgb8`]), since `nv-flip` takes RGB8 input.
//!
//! Non-finite input values (NaN, ±inf) propagate into the raw-value metrics (so that a threshold
//! on them fails) and are counted in [`Comparison::nonfinite_values`]; the clamped metrics treat
//! them as 0, like `linear_to_srgb`.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::image_io::{linear_to_srgb, tonemap_srgb8, Image};

/// The ε of relative MSE: (a - b)² / (b² + ε). It keeps dark reference pixels from dominating.
pub const REL_MSE_EPSILON: f64 = 0.01;

/// SSIM (Wang et al. 2004): an 11 x 11 Gaussian window of standard deviation 1.5 pixels.
pub const SSIM_WINDOW_RADIUS: usize = 5;
/// SSIM's Gaussian window: standard deviation, pixels.
pub const SSIM_SIGMA: f64 = 1.5;
/// SSIM stabilising constants: C1 = (K1 L)², C2 = (K2 L)², with dynamic range L = 1.
pub const SSIM_K1: f64 = 0.01;
/// SSIM's K2 (C2 = (K2 L)²).
pub const SSIM_K2: f64 = 0.03;

/// FLIP's observer: 67 pixels per degree of visual angle (a 0.7 m wide 4K monitor seen from
/// 0.7 m), the default of the paper and of NVlabs' tool.
pub const FLIP_PIXELS_PER_DEGREE: f32 = nv_flip::DEFAULT_PIXELS_PER_DEGREE;

/// The range of per-pixel relative error that [`false_colour_difference`] spreads over its colour
/// map, on a log scale: at or below 0.1 % is black, at or above 100 % (and non-finite) is the
/// map's brightest colour; each factor of 10 in between is a third of the map.
pub const DIFF_RANGE: (f64, f64) = (1e-3, 1.0);

/// Every figure of one comparison. Serialises to JSON with these field names; an infinite PSNR
/// (identical images) becomes `null` there, since JSON has no infinity.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// Width of the images compared, pixels.
    pub width: u32,
    /// Height of the images compared, pixels.
    pub height: u32,
    /// Mean over pixels and channels of (a - b)² / (b² + 0.01), on raw linear values.
    pub rel_mse: f64,
    /// Mean over pixels and channels of (a - b)², on raw linear values.
    pub mse: f64,
    /// 10 log10(1 / MSE) in dB, on linear values clamped to [0, 1]; infinite when they agree.
    pub psnr: f64,
    /// Mean SSIM over pixels, averaged over the R, G and B channels of the sRGB-encoded images.
    pub ssim: f64,
    /// Mean of FLIP's per-pixel error map (LDR-FLIP, [`FLIP_PIXELS_PER_DEGREE`]), in [0, 1].
    pub flip: f64,
    /// Largest |a - b| over pixels and channels, on raw linear values.
    pub max_abs_error: f64,
    /// Number of non-finite channel values in the two images together.
    pub nonfinite_values: u64,
}

/// Limits that a [`Comparison`] must meet; `None` is no limit. A NaN figure fails every limit on it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Thresholds {
    /// Largest relative MSE allowed.
    pub max_rel_mse: Option<f64>,
    /// Smallest PSNR allowed, dB.
    pub min_psnr: Option<f64>,
    /// Smallest mean SSIM allowed.
    pub min_ssim: Option<f64>,
    /// Largest mean FLIP allowed.
    pub max_flip: Option<f64>,
}

impl Thresholds {
    /// One line per limit that `c` does not meet (empty when it passes). Equality passes.
    pub fn failures(&self, c: &Comparison) -> Vec<String> {
        let mut out = Vec::new();
        let mut max = |name: &str, flag: &str, value: f64, limit: Option<f64>| {
            if let Some(l) = limit {
                if value.is_nan() || value > l {
                    out.push(format!("{name} {value:.6e} exceeds the maximum {l:.6e} (--{flag})"));
                }
            }
        };
        max("relative MSE", "max-rel-mse", c.rel_mse, self.max_rel_mse);
        max("FLIP", "max-flip", c.flip, self.max_flip);
        let mut min = |name: &str, flag: &str, value: f64, limit: Option<f64>| {
            if let Some(l) = limit {
                if value.is_nan() || value < l {
                    out.push(format!("{name} {value:.6} is below the minimum {l:.6} (--{flag})"));
                }
            }
        };
        min("PSNR", "min-psnr", c.psnr, self.min_psnr);
        min("SSIM", "min-ssim", c.ssim, self.min_ssim);
        out
    }
}

fn check(a: &Image, b: &Image) -> Result<()> {
    let err = |m: String| Err(Error::Settings(format!("image comparison: {m}")));
    if a.width != b.width || a.height != b.height {
        return err(format!("image sizes differ: {} x {} (test) and {} x {} (reference)", a.width, a.height, b.width, b.height));
    }
    if a.width == 0 || a.height == 0 {
        return err(format!("the images are empty ({} x {})", a.width, a.height));
    }
    for (img, which) in [(a, "test"), (b, "reference")] {
        let n = img.width as u64 * img.height as u64;
        if img.pixels.len() as u64 != n {
            return err(format!("the {which} image has {} pixels, not {} x {} = {n}", img.pixels.len(), img.width, img.height));
        }
    }
    Ok(())
}

/// A linear value clamped to [0, 1]; non-finite values are 0 (as in `linear_to_srgb`).
fn unit(v: f32) -> f64 {
    if v.is_finite() {
        v.clamp(0.0, 1.0) as f64
    } else {
        0.0
    }
}

/// Mean over pixels and channels of f(test, reference).
fn mean_of(a: &Image, b: &Image, f: impl Fn(f64, f64) -> f64) -> f64 {
    let sum: f64 = a.pixels.iter().zip(&b.pixels).map(|(p, q)| (0..3).map(|c| f(p[c] as f64, q[c] as f64)).sum::<f64>()).sum();
    sum / (3 * a.pixels.len()) as f64
}

/// Mean squared error over pixels and channels, on raw linear values.
pub fn mse(a: &Image, b: &Image) -> Result<f64> {
    check(a, b)?;
    Ok(mean_of(a, b, |x, y| (x - y) * (x - y)))
}

/// Relative MSE: mean over pixels and channels of (a - b)² / (b² + 0.01), `b` the reference.
pub fn rel_mse(a: &Image, b: &Image) -> Result<f64> {
    check(a, b)?;
    Ok(mean_of(a, b, |x, y| (x - y) * (x - y) / (y * y + REL_MSE_EPSILON)))
}

/// Largest absolute difference over pixels and channels (NaN if any difference is NaN).
pub fn max_abs_error(a: &Image, b: &Image) -> Result<f64> {
    check(a, b)?;
    let mut m = 0.0f64;
    for (p, q) in a.pixels.iter().zip(&b.pixels) {
        for c in 0..3 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            if d.is_nan() || d > m {
                m = d;
            }
        }
    }
    Ok(m)
}

/// PSNR in dB = 10 log10(1 / MSE), the MSE taken on linear values clamped to [0, 1] (peak 1 in
/// linear units). Identical images (after clamping) give `f64::INFINITY`.
pub fn psnr(a: &Image, b: &Image) -> Result<f64> {
    check(a, b)?;
    let m = mean_of(a, b, |x, y| {
        let d = unit(x as f32) - unit(y as f32);
        d * d
    });
    Ok(if m == 0.0 { f64::INFINITY } else { -10.0 * m.log10() })
}

/// The normalised 1D Gaussian of SSIM's window, index k = offset + radius.
fn ssim_kernel() -> [f64; 2 * SSIM_WINDOW_RADIUS + 1] {
    let mut g = [0.0; 2 * SSIM_WINDOW_RADIUS + 1];
    for (i, w) in g.iter_mut().enumerate() {
        let k = i as f64 - SSIM_WINDOW_RADIUS as f64;
        *w = (-k * k / (2.0 * SSIM_SIGMA * SSIM_SIGMA)).exp();
    }
    let s: f64 = g.iter().sum();
    g.map(|w| w / s)
}

/// Gaussian-weighted local means of several planes at once (separable). At the border the window
/// is cut to the image and renormalised, so every pixel has a full set of weighted statistics.
fn blur(planes: &mut [Vec<f64>], w: usize, h: usize) {
    let g = ssim_kernel();
    let r = SSIM_WINDOW_RADIUS as isize;
    let mut tmp = vec![0.0; w.max(h)];
    for plane in planes.iter_mut() {
        // Rows.
        for y in 0..h {
            let row = &mut plane[y * w..(y + 1) * w];
            for (x, out) in tmp[..w].iter_mut().enumerate() {
                let (mut s, mut ws) = (0.0, 0.0);
                for k in -r..=r {
                    let xx = x as isize + k;
                    if xx >= 0 && (xx as usize) < w {
                        let wk = g[(k + r) as usize];
                        s += wk * row[xx as usize];
                        ws += wk;
                    }
                }
                *out = s / ws;
            }
            row.copy_from_slice(&tmp[..w]);
        }
        // Columns.
        for x in 0..w {
            for (y, out) in tmp[..h].iter_mut().enumerate() {
                let (mut s, mut ws) = (0.0, 0.0);
                for k in -r..=r {
                    let yy = y as isize + k;
                    if yy >= 0 && (yy as usize) < h {
                        let wk = g[(k + r) as usize];
                        s += wk * plane[yy as usize * w + x];
                        ws += wk;
                    }
                }
                *out = s / ws;
            }
            for (y, v) in tmp[..h].iter().enumerate() {
                plane[y * w + x] = *v;
            }
        }
    }
}

/// Per-pixel SSIM of one channel of the sRGB-encoded images, row-major.
fn ssim_channel_map(a: &Image, b: &Image, c: usize) -> Vec<f64> {
    let (w, h) = (a.width as usize, a.height as usize);
    let x: Vec<f64> = a.pixels.iter().map(|p| linear_to_srgb(p[c]) as f64).collect();
    let y: Vec<f64> = b.pixels.iter().map(|p| linear_to_srgb(p[c]) as f64).collect();
    let xx = x.iter().map(|v| v * v).collect();
    let yy = y.iter().map(|v| v * v).collect();
    let xy = x.iter().zip(&y).map(|(u, v)| u * v).collect();
    let mut planes = [x, y, xx, yy, xy];
    blur(&mut planes, w, h);
    let [mx, my, mxx, myy, mxy] = planes;
    let c1 = SSIM_K1 * SSIM_K1;
    let c2 = SSIM_K2 * SSIM_K2;
    (0..w * h)
        .map(|i| {
            let (ux, uy) = (mx[i], my[i]);
            let vx = mxx[i] - ux * ux;
            let vy = myy[i] - uy * uy;
            let cxy = mxy[i] - ux * uy;
            ((2.0 * ux * uy + c1) * (2.0 * cxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
        })
        .collect()
}

/// Per-pixel SSIM (Wang et al. 2004), averaged over the three channels, row-major.
///
/// Each of R, G, B is taken separately on the sRGB-encoded image (values in [0, 1], L = 1); the
/// window is an 11 x 11 Gaussian with σ = 1.5, cut to the image and renormalised at the border
/// (Wang's reference code instead drops the 5-pixel border); K1 = 0.01, K2 = 0.03.
pub fn ssim_map(a: &Image, b: &Image) -> Result<Vec<f64>> {
    check(a, b)?;
    let maps = [0, 1, 2].map(|c| ssim_channel_map(a, b, c));
    Ok((0..maps[0].len()).map(|i| (maps[0][i] + maps[1][i] + maps[2][i]) / 3.0).collect())
}

/// Mean SSIM over pixels, averaged over R, G and B (see [`ssim_map`]). 1 for identical images.
pub fn ssim(a: &Image, b: &Image) -> Result<f64> {
    let m = ssim_map(a, b)?;
    Ok(m.iter().sum::<f64>() / m.len() as f64)
}

/// FLIP's per-pixel error map (LDR-FLIP, Andersson et al. 2020, through NVlabs' C++ code in the
/// `nv-flip` crate), values in [0, 1], row-major. The inputs are the 8-bit sRGB images that
/// `tonemap_srgb8` gives, `b` as FLIP's reference; [`FLIP_PIXELS_PER_DEGREE`].
pub fn flip_map(a: &Image, b: &Image) -> Result<Vec<f32>> {
    check(a, b)?;
    let (w, h) = (a.width, a.height);
    if w as u64 * h as u64 * 3 > u32::MAX as u64 {
        return Err(Error::Settings(format!("image comparison: {w} x {h} is too large for FLIP")));
    }
    let test = nv_flip::FlipImageRgb8::with_data(w, h, &tonemap_srgb8(a));
    let reference = nv_flip::FlipImageRgb8::with_data(w, h, &tonemap_srgb8(b));
    Ok(nv_flip::flip(reference, test, FLIP_PIXELS_PER_DEGREE).to_vec())
}

/// Mean FLIP error (see [`flip_map`]): 0 for identical images, at most 1.
pub fn flip(a: &Image, b: &Image) -> Result<f64> {
    let m = flip_map(a, b)?;
    Ok(m.iter().map(|&v| v as f64).sum::<f64>() / m.len() as f64)
}

/// All figures of [`Comparison`] for test image `a` against reference `b`.
pub fn compare(a: &Image, b: &Image) -> Result<Comparison> {
    check(a, b)?;
    let nonfinite_values = a.pixels.iter().chain(&b.pixels).flatten().filter(|v| !v.is_finite()).count() as u64;
    Ok(Comparison {
        width: a.width,
        height: a.height,
        rel_mse: rel_mse(a, b)?,
        mse: mse(a, b)?,
        psnr: psnr(a, b)?,
        ssim: ssim(a, b)?,
        flip: flip(a, b)?,
        max_abs_error: max_abs_error(a, b)?,
        nonfinite_values,
    })
}

/// Per-pixel relative error: sqrt(mean over channels of (a - b)² / (b² + 0.01)), i.e. the root of
/// the pixel's relative MSE (0.05 is an error of about 5 % of the reference), row-major.
pub fn relative_error_map(a: &Image, b: &Image) -> Result<Vec<f64>> {
    check(a, b)?;
    Ok(a.pixels
        .iter()
        .zip(&b.pixels)
        .map(|(p, q)| {
            let s: f64 = (0..3)
                .map(|c| {
                    let (x, y) = (p[c] as f64, q[c] as f64);
                    (x - y) * (x - y) / (y * y + REL_MSE_EPSILON)
                })
                .sum();
            (s / 3.0).sqrt()
        })
        .collect())
}

/// Position in [0, 1] of a relative error on the log scale of [`DIFF_RANGE`]; non-finite is 1.
pub fn diff_scale(r: f64) -> f64 {
    let (lo, hi) = DIFF_RANGE;
    if !r.is_finite() {
        1.0
    } else if r <= lo {
        0.0
    } else {
        ((r / lo).log10() / (hi / lo).log10()).min(1.0)
    }
}

/// The 256-entry magma colour map (matplotlib's, as shipped with FLIP), RGB8.
pub fn magma() -> Vec<[u8; 3]> {
    nv_flip::magma_lut().to_vec().chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// A false-colour picture of [`relative_error_map`]: RGB8, row-major, width x height x 3 bytes,
/// ready for `image_io::write_png_rgb8`. Magma colour map on the log scale of [`DIFF_RANGE`]
/// (black: 0.1 % or less; pale yellow: 100 % or more, or a non-finite error).
pub fn false_colour_difference(a: &Image, b: &Image) -> Result<Vec<u8>> {
    let lut = magma();
    Ok(relative_error_map(a, b)?.into_iter().flat_map(|r| lut[(diff_scale(r) * 255.0).round() as usize]).collect())
}

/// [`flip_map`] through the magma colour map (linear, 0 black, 1 pale yellow), as NVlabs' tool shows it.
pub fn flip_false_colour(a: &Image, b: &Image) -> Result<Vec<u8>> {
    let lut = magma();
    Ok(flip_map(a, b)?.into_iter().flat_map(|v| lut[(v.clamp(0.0, 1.0) * 255.0).round() as usize]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> Image {
        Image { width: w, height: h, pixels: (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect() }
    }

    fn pattern(x: u32, y: u32) -> [f32; 3] {
        let v = ((x * 37 + y * 91) % 17) as f32 / 16.0;
        [v, 0.5 * v + 0.2, (1.0 - v) * 0.8]
    }

    #[test]
    fn kernel_is_normalised_and_symmetric() {
        let g = ssim_kernel();
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for k in 0..SSIM_WINDOW_RADIUS {
            assert_eq!(g[k], g[2 * SSIM_WINDOW_RADIUS - k]);
        }
    }

    #[test]
    fn blur_keeps_constants_and_means_of_linear_ramps() {
        let (w, h) = (23, 17);
        let mut planes = [vec![0.75; w * h], (0..w * h).map(|i| (i % w) as f64).collect()];
        blur(&mut planes, w, h);
        assert!(planes[0].iter().all(|v| (v - 0.75).abs() < 1e-12));
        // Away from the border the symmetric window keeps a linear ramp.
        for y in 0..h {
            for x in SSIM_WINDOW_RADIUS..w - SSIM_WINDOW_RADIUS {
                assert!((planes[1][y * w + x] - x as f64).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn identical_images() {
        let a = img(31, 19, pattern);
        let c = compare(&a, &a).unwrap();
        assert_eq!((c.mse, c.rel_mse, c.max_abs_error, c.flip), (0.0, 0.0, 0.0, 0.0));
        assert_eq!(c.psnr, f64::INFINITY);
        assert!((c.ssim - 1.0).abs() < 1e-12, "{}", c.ssim);
        assert!(Thresholds { max_rel_mse: Some(0.0), min_psnr: Some(1e9), min_ssim: Some(1.0 - 1e-9), max_flip: Some(0.0) }.failures(&c).is_empty());
    }

    #[test]
    fn ssim_of_constants_is_closed_form() {
        let (p, q) = (0.3f32, 0.6f32);
        let c = ssim(&img(13, 12, |_, _| [p; 3]), &img(13, 12, |_, _| [q; 3])).unwrap();
        let (x, y) = (linear_to_srgb(p) as f64, linear_to_srgb(q) as f64);
        let c1 = SSIM_K1 * SSIM_K1;
        let want = (2.0 * x * y + c1) / (x * x + y * y + c1);
        assert!((c - want).abs() < 1e-9, "{c} vs {want}");
    }

    #[test]
    fn sizes_must_match() {
        let e = compare(&img(4, 4, pattern), &img(4, 5, pattern)).unwrap_err().to_string();
        assert!(e.contains("4 x 4") && e.contains("4 x 5"), "{e}");
        assert!(false_colour_difference(&img(0, 3, pattern), &img(0, 3, pattern)).is_err());
    }

    #[test]
    fn nan_fails_every_threshold_on_raw_values() {
        let a = img(8, 8, |x, y| if (x, y) == (3, 3) { [f32::NAN; 3] } else { pattern(x, y) });
        let c = compare(&a, &img(8, 8, pattern)).unwrap();
        assert_eq!(c.nonfinite_values, 3);
        assert!(c.rel_mse.is_nan() && c.max_abs_error.is_nan());
        assert_eq!(Thresholds { max_rel_mse: Some(1e30), ..Default::default() }.failures(&c).len(), 1);
    }

    #[test]
    fn false_colour_scale() {
        assert_eq!(diff_scale(0.0), 0.0);
        assert_eq!(diff_scale(1e-3), 0.0);
        assert!((diff_scale(1e-2) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(diff_scale(5.0), 1.0);
        assert_eq!(diff_scale(f64::NAN), 1.0);
        let lut = magma();
        assert_eq!(lut.len(), 256);
        let a = img(5, 3, pattern);
        let rgb = false_colour_difference(&a, &a).unwrap();
        assert_eq!(rgb.len(), 5 * 3 * 3);
        assert!(rgb.chunks(3).all(|p| p == lut[0]));
    }
}
