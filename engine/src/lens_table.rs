//! The lens sample table: set 0, binding 8 (`scene_lens_table` in glsl/common/scene.glsl), read
//! by `camera_sample` in glsl/common/camera.glsl.
//!
//! Place in the frame: made with the scene (`gpu_scene::build`), and written again on the host
//! before the first pass of a frame whose lens sample count or seed differs from the last one's
//! (`Engine::prepare_frame_params`); read by every pass
//! that makes lens rays (`reference/trace`, `primary/trace`, `secondary/spawn`), so both tracers
//! still draw the same rays.
//!
//! Why a table: drawn where it is used, a lens ray's sample costs hashes, two cycle-walked
//! permutations and the concentric map's trigonometry, a share of the layered trace's short
//! lens rays that the table's one texel read a sample removes. The table holds `patterns`
//! stratified sets of `n` samples, each sample
//! (lens point on the unit disk, pixel jitter in [0, 1)^2) as one RGBA32F texel; a pixel takes
//! one pattern by a hash, turns its lens points by an angle and shifts its jitters on the torus
//! by amounts of its own. Each pixel's lens points are still one per stratum of the concentric
//! map (turned), its jitters one per stratum of the square (shifted), independent of its
//! neighbours'; a sample costs one texel read.

use crate::error::Result;
use crate::vk::Buffer;

/// Texels the table holds for any sample count up to this (128 KiB, allocated once a scene, so
/// that a frame of another sample count leaves the device memory as it found it); a count
/// beyond it gets a table of one pattern of its own size.
pub const CAPACITY: u32 = 1 << 13;

/// Texels of the table for `samples` samples a pixel.
pub fn table_texels(samples: u32) -> u32 {
    CAPACITY.max(samples)
}

/// Patterns the table holds for `samples` samples a pixel (at least one). The shader finds it
/// the same way, from the table's size (`pixel_samples` in glsl/common/camera.glsl).
pub fn patterns(samples: u32) -> u32 {
    (table_texels(samples) / samples.max(1)).max(1)
}

/// The table on the device, with what it holds.
pub struct LensTable {
    pub samples: u32,
    pub seed: u32,
    pub buffer: Buffer,
}

impl LensTable {
    /// The table for `samples` lens samples and `seed`, uploaded by `upload`.
    pub fn new(samples: u32, seed: u32, upload: &mut dyn FnMut(&str, &[u8]) -> Result<Buffer>) -> Result<Self> {
        let texels = texels(samples, seed);
        Ok(LensTable { samples, seed, buffer: upload("scene.lens_table", bytemuck::cast_slice(&texels))? })
    }

    /// Makes the table hold `samples` and `seed`: written over in place (`write`) where it is
    /// of the size they need, else made anew (`upload`). Nothing changes on an error.
    pub fn update(
        &mut self,
        samples: u32,
        seed: u32,
        write: &mut dyn FnMut(&Buffer, &[u8]) -> Result<()>,
        upload: &mut dyn FnMut(&str, &[u8]) -> Result<Buffer>,
    ) -> Result<()> {
        if (self.samples, self.seed) == (samples, seed) {
            return Ok(());
        }
        if table_texels(samples) == table_texels(self.samples) {
            write(&self.buffer, bytemuck::cast_slice(&texels(samples, seed)))?;
            (self.samples, self.seed) = (samples, seed);
        } else {
            *self = LensTable::new(samples, seed, upload)?;
        }
        Ok(())
    }
}

/// The table's texels, `table_texels(samples)` of them: pattern p's sample s at p * samples + s,
/// (lens x, lens y, jitter x, jitter y); zero past the last pattern.
pub fn texels(samples: u32, seed: u32) -> Vec<[f32; 4]> {
    let n = samples.max(1);
    let mut out = Vec::with_capacity(table_texels(n) as usize);
    for p in 0..patterns(n) {
        let lens = stratified(n, p, DIM_LENS, seed);
        let jitter = stratified(n, p, DIM_PIXEL, seed);
        out.extend(lens.iter().zip(&jitter).map(|(l, j)| {
            let d = concentric_disk(*l);
            [d[0], d[1], j[0], j[1]]
        }));
    }
    out.resize(table_texels(n) as usize, [0.0; 4]);
    out
}

const DIM_LENS: u32 = 0;
const DIM_PIXEL: u32 = 8;

/// The same finaliser as `mix32` in glsl/common/sampling.glsl.
fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x21f0_aaad);
    x ^= x >> 15;
    x = x.wrapping_mul(0xd35a_2d97);
    x ^= x >> 15;
    x
}

fn hash4(a: u32, b: u32, c: u32, d: u32) -> u32 {
    [a, b, c].into_iter().fold(mix32(d ^ 0x9e37_79b9), |h, v| mix32(h ^ v))
}

/// [0, 1) with 24 bits.
fn to_unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `n` samples on an m x ceil(n / m) grid (m = floor(sqrt(n))), one per stratum in an order
/// shuffled per pattern and use (`dim`), each jittered inside its stratum. Square counts fill
/// every stratum once.
fn stratified(n: u32, pattern: u32, dim: u32, seed: u32) -> Vec<[f32; 2]> {
    let m = ((n as f64).sqrt() + 1e-9).floor().max(1.0) as u32;
    let rows = n.div_ceil(m);
    let mut strata: Vec<u32> = (0..n).collect();
    // Fisher-Yates, by the hash of (pattern, position, use).
    for i in (1..n).rev() {
        let j = (hash4(pattern, i, dim, seed) as u64 * (i as u64 + 1) >> 32) as usize;
        strata.swap(i as usize, j);
    }
    strata
        .iter()
        .enumerate()
        .map(|(s, &j)| {
            let (cx, cy) = (j % m, j / m);
            let jx = to_unit(hash4(pattern, s as u32, dim + 1, seed));
            let jy = to_unit(hash4(pattern, s as u32, dim + 2, seed));
            [(cx as f32 + jx) / m as f32, (cy as f32 + jy) / rows as f32]
        })
        .collect()
}

/// Shirley and Chiu's concentric map from the unit square to the unit disk.
fn concentric_disk(u: [f32; 2]) -> [f32; 2] {
    let (ax, ay) = (2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0);
    if ax == 0.0 && ay == 0.0 {
        return [0.0, 0.0];
    }
    let quarter = std::f32::consts::FRAC_PI_4;
    let (r, phi) = if ax.abs() > ay.abs() { (ax, quarter * (ay / ax)) } else { (ay, 2.0 * quarter - quarter * (ax / ay)) };
    [r * phi.cos(), r * phi.sin()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pattern_fills_each_stratum_once() {
        for n in [1u32, 16, 100, 101, 1024] {
            let m = ((n as f64).sqrt() + 1e-9).floor() as u32;
            let rows = n.div_ceil(m);
            for p in [0, 7, patterns(n) - 1] {
                for dim in [DIM_LENS, DIM_PIXEL] {
                    let mut seen = vec![0u32; (m * rows) as usize];
                    for s in stratified(n, p, dim, 3) {
                        assert!((0.0..1.0).contains(&s[0]) && (0.0..1.0).contains(&s[1]), "{s:?}");
                        seen[((s[1] * rows as f32) as u32 * m + (s[0] * m as f32) as u32) as usize] += 1;
                    }
                    assert!(seen.iter().all(|&c| c <= 1), "n {n}: a stratum taken twice");
                    assert_eq!(seen.iter().sum::<u32>(), n);
                }
            }
        }
    }

    #[test]
    fn patterns_differ_and_fill_the_disk() {
        let t = texels(100, 0);
        assert_eq!(t.len(), CAPACITY as usize);
        assert_eq!(patterns(100), 81);
        assert_ne!(t[..100], t[100..200]);
        assert!(t.iter().all(|s| s[0] * s[0] + s[1] * s[1] <= 1.0 + 1e-6));
        // The mean lens point of a stratified set lies near the disk's centre; its mean squared
        // radius near the disk's 1/2.
        for p in t[..8100].chunks(100) {
            let (mx, my) = p.iter().fold((0.0, 0.0), |(x, y), s| (x + s[0] / 100.0, y + s[1] / 100.0));
            let r2 = p.iter().map(|s| s[0] * s[0] + s[1] * s[1]).sum::<f32>() / 100.0;
            assert!(mx.abs() < 0.05 && my.abs() < 0.05 && (r2 - 0.5).abs() < 0.03, "{mx} {my} {r2}");
        }
        assert!(t[8100..].iter().all(|s| *s == [0.0; 4]));
        assert_ne!(texels(100, 1), t, "the seed changes the table");
    }

    #[test]
    fn the_table_keeps_its_size_up_to_its_capacity() {
        assert_eq!(patterns(1), CAPACITY);
        assert_eq!(patterns(CAPACITY), 1);
        assert_eq!((table_texels(1 << 16), patterns(1 << 16)), (1 << 16, 1));
        for n in [1u32, 16, 100, 1024, 3000, CAPACITY] {
            assert_eq!(table_texels(n), CAPACITY);
            assert!(patterns(n) * n <= CAPACITY);
        }
    }
}
