//! N-buffers (Décoret 2005) over the layered image: pass `primary/nbuffer`
//! (glsl/primary/nbuffer.comp), one dispatch per level.
//!
//! Place in the frame: after the peeling, before the tracing, which bounds each lens sector's
//! footprint with four reads of one level. Every level has the full resolution; texel p of level
//! i holds the (min, max) layer depth over the 2^i x 2^i square anchored at p, clamped to the
//! image; empty windows hold (+inf, -inf).
//!
//! Precision: a bound only has to stay a bound, so by default each level stores two f16 in one
//! u32, min rounded down and max rounded up (4 bytes a texel, half of f32 pairs): at 800x600 with
//! 10 levels, 19.2 MB instead of 38.4 MB. f16 has 11 significant bits, so the bound is loose by
//! at most 1/1024 of the depth (5 mm at 5 m); depths above 65504 round to 65504 (min) or +inf
//! (max), which is still conservative.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "primary/nbuffer";

/// How each N-buffer texel stores its (min, max).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NBufferPrecision {
    /// Two f32: exact, 8 bytes a texel.
    F32,
    /// Two f16 rounded outward: 4 bytes a texel, the bound loosened by at most 2^-10 relative.
    #[default]
    F16,
}

impl NBufferPrecision {
    /// Bytes of one texel: two f32 or two f16.
    pub fn texel_bytes(self) -> u64 {
        match self {
            NBufferPrecision::F32 => 8,
            NBufferPrecision::F16 => 4,
        }
    }
}

/// Mirrors `NBufferParams` (push constants) in glsl/primary/nbuffer.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct NBufferParams {
    /// Width of the layered image, pixels.
    pub width: u32,
    /// Height of the layered image, pixels.
    pub height: u32,
    /// Layers per pixel.
    pub layers_per_pixel: u32,
    /// The level this dispatch builds.
    pub level: u32,
    /// 1: two f16 per texel, rounded outward; 0: two f32.
    pub half_precision: u32,
    /// Levels stored; the two words of the global bound follow them.
    pub level_count: u32,
    /// Histogram words per pixel at level 0 (0: no histogram bound, no tally).
    pub histogram_words: u32,
    /// Padding to 32 bytes.
    pub _pad2: u32,
}

/// Levels needed for one read of a level to bound any window up to the whole image:
/// floor(log2(max(w, h))) + 1 (10 at 800x600: level 9 covers 512-pixel squares).
pub fn full_levels(width: u32, height: u32) -> u32 {
    32 - width.max(height).max(1).leading_zeros()
}

/// The levels of a `width` x `height` image under a cap from the settings (0: no cap, all
/// `full_levels`), as `LayerSettings::nbuffer_levels` takes them.
pub fn capped_levels(cap: u32, width: u32, height: u32) -> Option<u32> {
    (cap != 0).then(|| cap.min(full_levels(width, height)))
}

/// Bytes of the global bound stored after the levels (see glsl/primary/nbuffer.comp).
pub const GLOBAL_BYTES: u64 = 8;

/// Byte offset of the global bound: just after `levels` levels of `pixels` texels.
pub fn global_offset(levels: u32, pixels: u64, precision: NBufferPrecision) -> u64 {
    levels as u64 * pixels * precision.texel_bytes()
}

/// The pass's pipeline.
pub(crate) fn pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<NBufferParams>(ctx, PASS)
}

/// Decodes one level read back from the device into (min, max) pairs.
pub fn decode_level(words: &[u32], precision: NBufferPrecision) -> Vec<[f32; 2]> {
    match precision {
        NBufferPrecision::F32 => words.chunks_exact(2).map(|w| [f32::from_bits(w[0]), f32::from_bits(w[1])]).collect(),
        NBufferPrecision::F16 => words.iter().map(|&w| [half_to_f32(w as u16), half_to_f32((w >> 16) as u16)]).collect(),
    }
}

/// IEEE binary16 to f32 (exact).
pub fn half_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0f32 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let mant = (h & 0x3ff) as f32;
    match exp {
        0 => sign * mant * 2f32.powi(-24),
        31 if mant == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        _ => sign * (1.0 + mant / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// The N-buffer bound of the window [x0, x1] x [y0, y1] (inclusive) from levels read back to the
/// host: reads of level n = floor(log2(longest side)) at the window's corners (shifted inward by
/// 2^n - 1, never before the window's start): four reads when the levels reach n, a grid of
/// top-level squares when they stop short. Covers the window, and more where its short side is
/// under 2^n: a bound, which is all the tracer needs. The host mirror of the tracer's query.
pub fn query(levels: &[Vec<[f32; 2]>], width: u32, x0: u32, y0: u32, x1: u32, y1: u32) -> [f32; 2] {
    let side = (x1 - x0 + 1).max(y1 - y0 + 1);
    let n = (31 - side.leading_zeros()).min(levels.len() as u32 - 1);
    let s = 1u32 << n;
    // Anchors whose squares [p, p + s - 1] cover [lo, hi].
    let anchors = |lo: u32, hi: u32| {
        let last = if hi + 1 >= lo + s { hi + 1 - s } else { lo };
        let mut v: Vec<u32> = (lo..last).step_by(s as usize).collect();
        v.push(last);
        v
    };
    let level = &levels[n as usize];
    let mut v = [f32::INFINITY, f32::NEG_INFINITY];
    for &y in &anchors(y0, y1) {
        for &x in &anchors(x0, x1) {
            let t = level[(y * width + x) as usize];
            v = [v[0].min(t[0]), v[1].max(t[1])];
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nbuffer_params_match_the_shader() {
        assert_eq!(std::mem::size_of::<NBufferParams>(), 32);
        crate::assert_block_layout!(
            "primary/nbuffer.comp",
            "NBufferParams",
            NBufferParams,
            [width, height, layers_per_pixel, level, half_precision, level_count, histogram_words, _pad2]
        );
    }

    #[test]
    fn level_counts() {
        assert_eq!(full_levels(800, 600), 10);
        assert_eq!(full_levels(512, 512), 10);
        assert_eq!(full_levels(1, 1), 1);
        assert_eq!(full_levels(128, 96), 8);
    }

    #[test]
    fn halves_decode() {
        assert_eq!(half_to_f32(0x3c00), 1.0);
        assert_eq!(half_to_f32(0x7bff), 65504.0);
        assert_eq!(half_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(half_to_f32(0x7c00), f32::INFINITY);
        assert_eq!(half_to_f32(0xfc00), f32::NEG_INFINITY);
        assert_eq!(half_to_f32(0xc000), -2.0);
    }
}
