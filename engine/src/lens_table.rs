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
//! lens rays that one texel read a sample removes. The table holds `patterns` stratified sets
//! of `n` samples, each sample (lens point on the unit disk, pixel jitter in [0, 1)^2) one
//! RGBA32F texel. A pixel takes one pattern by a hash, turns its lens points by a small angle
//! and shifts its jitters on the torus by amounts of its own: its lens points are one per
//! stratum of the concentric map (turned), its jitters one per stratum of the square
//! (shifted), jittered apart from its neighbours'.
//!
//! Why one order of the lens strata for every pattern: lock-step lanes (lavapipe's 8, a GPU's
//! 32) trace sample s of neighbouring pixels together, and a lane's walk through the layers
//! lasts as long as the longest of theirs. Drawn from one stratum, their rays leave one part
//! of the lens, run nearly parallel and walk alike, and their reads fall close together.
//! Each pixel's estimate is the same stratified one; only the order of its samples is shared.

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
    let strata = Strata::new(n);
    let order = lens_order(strata);
    let mut out = Vec::with_capacity(table_texels(n) as usize);
    for p in 0..patterns(n) {
        let lens = stratified(strata, Some(&order), p, DIM_LENS, seed);
        let jitter = stratified(strata, None, p, DIM_PIXEL, seed);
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

/// The strata of `n` samples: equal areas of the unit square in rows, m = floor(sqrt(n)) to a
/// row and the rest (1 to m) in the last, whose height is set so that every stratum has area
/// 1 / n (square counts: the m x m grid).
#[derive(Clone, Copy)]
struct Strata {
    n: u32,
    m: u32,
    /// Strata of the last row, and where it starts.
    last: u32,
    last_y: f64,
}

impl Strata {
    fn new(n: u32) -> Self {
        let m = ((n as f64).sqrt() + 1e-9).floor().max(1.0) as u32;
        let full = (n - 1) / m;
        Strata { n, m, last: n - full * m, last_y: (full * m) as f64 / n as f64 }
    }

    /// Stratum j's box: (x0, y0, width, height).
    fn cell(&self, j: u32) -> [f64; 4] {
        let row_h = self.m as f64 / self.n as f64;
        let (row, col) = (j / self.m, j % self.m);
        if (row as f64) * row_h + 1e-12 < self.last_y {
            [col as f64 / self.m as f64, row as f64 * row_h, 1.0 / self.m as f64, row_h]
        } else {
            let col = j - (self.n - self.last);
            [col as f64 / self.last as f64, self.last_y, 1.0 / self.last as f64, 1.0 - self.last_y]
        }
    }

    /// The stratum holding point (x, y) of the unit square.
    fn at(&self, x: f64, y: f64) -> u32 {
        if y < self.last_y {
            let row = ((y * self.n as f64 / self.m as f64) as u32).min((self.n - self.last) / self.m - 1);
            row * self.m + ((x * self.m as f64) as u32).min(self.m - 1)
        } else {
            self.n - self.last + ((x * self.last as f64) as u32).min(self.last - 1)
        }
    }

    /// A point of stratum j at offset (jx, jy) in [0, 1)^2 of its box, kept inside [0, 1).
    fn point(&self, j: u32, jx: f32, jy: f32) -> [f32; 2] {
        let [x0, y0, w, h] = self.cell(j);
        let below_one = 1.0 - f32::EPSILON / 2.0;
        [((x0 + jx as f64 * w) as f32).min(below_one), ((y0 + jy as f64 * h) as f32).min(below_one)]
    }
}

/// The i-th point of the Halton sequence in bases 2 and 3.
fn halton(i: u32) -> (f64, f64) {
    let radical = |mut i: u32, b: u32| {
        let (mut f, mut r) = (1.0, 0.0);
        while i > 0 {
            f /= b as f64;
            r += f * (i % b) as f64;
            i /= b;
        }
        r
    };
    (radical(i, 2), radical(i, 3))
}

/// The lens strata in the order every pattern takes them: the order in which the Halton points
/// first reach each, so that the first samples of a pixel already spread over the lens (the
/// viewer's first batches), and sample s of neighbouring pixels lies in one stratum: the rays
/// that lock-step lanes trace together start from one part of the lens and walk the layers
/// alike.
fn lens_order(strata: Strata) -> Vec<u32> {
    let mut taken = vec![false; strata.n as usize];
    let mut order = Vec::with_capacity(strata.n as usize);
    let mut i = 1u32;
    while order.len() < strata.n as usize {
        // Halton points fill the square evenly: the last strata are reached within a few n
        // points; a stratum still missing after 64 n is taken in index order (never, in tests).
        if i > 64 * strata.n + 1 {
            order.extend((0..strata.n).filter(|&j| !taken[j as usize]));
            break;
        }
        let (x, y) = halton(i);
        let j = strata.at(x, y);
        if !taken[j as usize] {
            taken[j as usize] = true;
            order.push(j);
        }
        i += 1;
    }
    order
}

/// Pattern `pattern`'s samples of one use (`dim`), one per stratum of `strata`: in `shared`
/// order where given (the lens's, `lens_order`, made once for every pattern), else in an order
/// shuffled per pattern and use (the pixel jitter's); each jittered inside its stratum by the
/// hash of (pattern, sample, use).
fn stratified(strata: Strata, shared: Option<&[u32]>, pattern: u32, dim: u32, seed: u32) -> Vec<[f32; 2]> {
    let shuffled: Vec<u32>;
    let order = match shared {
        Some(order) => order,
        None => {
            let mut order: Vec<u32> = (0..strata.n).collect();
            // Fisher-Yates, by the hash of (pattern, position, use).
            for i in (1..strata.n).rev() {
                let j = (hash4(pattern, i, dim, seed) as u64 * (i as u64 + 1) >> 32) as usize;
                order.swap(i as usize, j);
            }
            shuffled = order;
            &shuffled
        }
    };
    order
        .iter()
        .enumerate()
        .map(|(s, &j)| strata.point(j, to_unit(hash4(pattern, s as u32, dim + 1, seed)), to_unit(hash4(pattern, s as u32, dim + 2, seed))))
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

    /// Pattern p's samples of one use for n samples, as `texels` makes them.
    fn stratified(n: u32, p: u32, dim: u32, seed: u32) -> Vec<[f32; 2]> {
        let strata = Strata::new(n);
        let order = (dim == DIM_LENS).then(|| lens_order(strata));
        super::stratified(strata, order.as_deref(), p, dim, seed)
    }

    #[test]
    fn every_pattern_fills_each_stratum_once() {
        for n in [1u32, 2, 5, 16, 32, 100, 101, 1024, 2048] {
            let strata = Strata::new(n);
            // Every stratum has area 1 / n, and they tile the square.
            let area: f64 = (0..n).map(|j| strata.cell(j)[2] * strata.cell(j)[3]).sum();
            assert!((area - 1.0).abs() < 1e-9 && (0..n).all(|j| (strata.cell(j)[2] * strata.cell(j)[3] * n as f64 - 1.0).abs() < 1e-9), "n {n}");
            for p in [0, 7, patterns(n) - 1] {
                for dim in [DIM_LENS, DIM_PIXEL] {
                    let mut seen = vec![0u32; n as usize];
                    for s in stratified(n, p, dim, 3) {
                        assert!((0.0..1.0).contains(&s[0]) && (0.0..1.0).contains(&s[1]), "{s:?}");
                        seen[strata.at(s[0] as f64, s[1] as f64) as usize] += 1;
                    }
                    assert!(seen.iter().all(|&c| c == 1), "n {n}: not one sample a stratum");
                }
            }
        }
    }

    #[test]
    fn lens_sample_s_lies_in_one_stratum_for_every_pattern_and_the_first_spread() {
        let n = 100;
        let strata = Strata::new(n);
        let at = |p: u32| -> Vec<u32> { stratified(n, p, DIM_LENS, 0).iter().map(|s| strata.at(s[0] as f64, s[1] as f64)).collect() };
        assert_eq!(at(0), at(5));
        assert_eq!(at(0), lens_order(strata));
        // The pixel jitters' order is each pattern's own.
        assert_ne!(stratified(n, 0, DIM_PIXEL, 0), stratified(n, 5, DIM_PIXEL, 0));
        // The first quarter of the samples: a fair share in each quadrant of the square.
        let first = &stratified(n, 0, DIM_LENS, 0)[..25];
        for q in 0..4 {
            let inside = first.iter().filter(|s| (s[0] >= 0.5) == (q & 1 == 1) && (s[1] >= 0.5) == (q & 2 == 2)).count();
            assert!((4..=9).contains(&inside), "quadrant {q}: {inside} of the first 25");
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
