//! A min/max depth pyramid over a layered image: pass `primary/depth_pyramid`
//! (glsl/primary/depth_pyramid.comp), one dispatch per level. The depth bounds of the secondary
//! stage's cluster images, in place of N-buffers: a third of one image's texels instead of ten
//! full levels, and the shape a hierarchical walk wants (secondary rays skip the blocks whose
//! range their depth span misses, glsl/secondary/cluster_trace.glsl).
//!
//! Place in the frame: the last pass of a cluster image's build, after the peeling, whose pass 2
//! gathers each pixel's conservative depth range (every kept fragment's triangle over the pixel
//! grown by a pixel on each side) into level 0. Layout (glsl/common/pyramid.glsl): a header of
//! `HEADER_WORDS` level offsets, then level k of ceil(w / 2^k) x ceil(h / 2^k) texels, each two
//! f16 rounded outward, down to a single texel. A cluster image's pyramid is paired
//! (`LayerSettings::paired_pyramid`): two ranges a texel, its non-specular texels' and its
//! specular ones', one read for both; its level 0 is the peeling's own gather, four f32 words a
//! pixel, which the pass empties where a pixel holds no layer. The camera's pyramid has the
//! paired layout with the gap split (`LayerSettings::gap_split`): each texel's two ranges are the
//! near and far sides of the widest depth gap under it, so that the lens rays' walk skips the
//! blocks whose gap their depth span falls into (a thin post before a far wall); its level 0
//! ends as two f16 ranges in the first two of each pixel's four words.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "primary/depth_pyramid";

/// Words before level 0: each level's word offset (`PYRAMID_HEADER` in the GLSL).
pub const HEADER_WORDS: u32 = 16;

/// Mirrors `PyramidParams` (push constants) in glsl/primary/depth_pyramid.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct PyramidParams {
    /// Width of the layered image (level 0), pixels.
    pub width: u32,
    /// Height of the layered image (level 0), pixels.
    pub height: u32,
    /// Layers per pixel.
    pub layers_per_pixel: u32,
    /// The level this dispatch builds.
    pub level: u32,
    /// Levels of the whole pyramid.
    pub level_count: u32,
    /// Histogram words per pixel (0: no histogram bound, no tally of truncated pixels).
    pub histogram_words: u32,
}

/// Levels down to one texel: ceil(log2(max(w, h))) + 1.
pub fn levels(width: u32, height: u32) -> u32 {
    width.max(height).max(1).next_power_of_two().trailing_zeros() + 1
}

/// Size of level `k` of a `width` x `height` image.
pub fn level_size(width: u32, height: u32, k: u32) -> (u32, u32) {
    (width.div_ceil(1 << k), height.div_ceil(1 << k))
}

/// The header: the word offset of each level (unused entries 0).
pub fn header(width: u32, height: u32) -> [u32; HEADER_WORDS as usize] {
    let mut h = [0; HEADER_WORDS as usize];
    let mut offset = HEADER_WORDS;
    for (k, slot) in h.iter_mut().enumerate().take(levels(width, height) as usize) {
        *slot = offset;
        let (w, hh) = level_size(width, height, k as u32);
        offset += w * hh;
    }
    h
}

/// Bytes of the whole pyramid, header included.
pub fn bytes(width: u32, height: u32) -> u64 {
    let n = levels(width, height);
    let texels: u64 = (0..n).map(|k| level_size(width, height, k)).map(|(w, h)| w as u64 * h as u64).sum();
    (HEADER_WORDS as u64 + texels) * 4
}

/// Words of level 0 of a paired pyramid, a pixel's: the (smallest, ~largest) depth bits of its
/// non-specular texels, then of its specular ones (`PAIRED_LEVEL0_WORD`).
pub const PAIRED_LEVEL0_WORDS: u32 = 4;

/// The header of a paired pyramid (`paired_pow2_level_offset` in glsl/common/pyramid.glsl):
/// level 0 after the header, four words a pixel, then two words a texel above it.
pub fn paired_header(width: u32, height: u32) -> [u32; HEADER_WORDS as usize] {
    let mut h = [0; HEADER_WORDS as usize];
    let mut offset = HEADER_WORDS;
    for (k, slot) in h.iter_mut().enumerate().take(levels(width, height) as usize) {
        *slot = offset;
        let (w, hh) = level_size(width, height, k as u32);
        offset += w * hh * if k == 0 { PAIRED_LEVEL0_WORDS } else { 2 };
    }
    h
}

/// Bytes of a paired pyramid, header included, rounded up to whole four-word reads (the
/// secondary stage reads it as uvec4).
pub fn paired_bytes(width: u32, height: u32) -> u64 {
    let n = levels(width, height);
    let words: u64 = (0..n).map(|k| level_size(width, height, k)).enumerate().map(|(k, (w, h))| w as u64 * h as u64 * if k == 0 { PAIRED_LEVEL0_WORDS as u64 } else { 2 }).sum();
    (HEADER_WORDS as u64 + words).div_ceil(4) * 16
}

/// The pass's pipelines, depth_pyramid.comp specialized by `LEVEL_ZERO`, `PAIRED`,
/// `FOLD_LEVEL_ZERO` and `GAP_MERGE`: for level 0 and for the levels above it, of the plain
/// layout, then of the paired one, then for level 1 of a paired pyramid of several levels, which
/// does level 0's work too; then the paired pyramid's two above level 0 that merge by the gap
/// split (the camera's, `LayerSettings::gap_split`; its level 0 is the paired one's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LevelPipeline {
    PlainLevelZero,
    Plain,
    PairedLevelZero,
    Paired,
    PairedLevelOneFoldingZero,
    Gap,
    GapLevelOneFoldingZero,
    GapLevelZero,
}

impl LevelPipeline {
    /// Every pipeline, in the order of their declaration, which `Pipelines` holds them in.
    const ALL: [LevelPipeline; 8] = [
        Self::PlainLevelZero,
        Self::Plain,
        Self::PairedLevelZero,
        Self::Paired,
        Self::PairedLevelOneFoldingZero,
        Self::Gap,
        Self::GapLevelOneFoldingZero,
        Self::GapLevelZero,
    ];

    /// The specialization constants (`LEVEL_ZERO`, `PAIRED`, `FOLD_LEVEL_ZERO`, `GAP_MERGE`).
    fn constants(self) -> [u32; 4] {
        let (level_zero, paired, fold, gap) = match self {
            Self::PlainLevelZero => (true, false, false, false),
            Self::Plain => (false, false, false, false),
            Self::PairedLevelZero => (true, true, false, false),
            Self::Paired => (false, true, false, false),
            Self::PairedLevelOneFoldingZero => (false, true, true, false),
            Self::Gap => (false, true, false, true),
            Self::GapLevelOneFoldingZero => (false, true, true, true),
            Self::GapLevelZero => (true, true, false, true),
        };
        [level_zero as u32, paired as u32, fold as u32, gap as u32]
    }

    /// The pipeline that builds `level` of a pyramid of `levels` (paired, and with the gap
    /// split), or none where that level has no dispatch of its own: a paired pyramid's level 1
    /// builds level 0 too.
    pub(crate) fn for_level(paired: bool, gap: bool, level: u32, levels: u32) -> Option<LevelPipeline> {
        match (paired, level) {
            (false, 0) => Some(Self::PlainLevelZero),
            (false, _) => Some(Self::Plain),
            (true, 0) => (levels == 1).then_some(if gap { Self::GapLevelZero } else { Self::PairedLevelZero }),
            (true, 1) => Some(if gap { Self::GapLevelOneFoldingZero } else { Self::PairedLevelOneFoldingZero }),
            (true, _) => Some(if gap { Self::Gap } else { Self::Paired }),
        }
    }
}

/// The pass's pipelines, one of each `LevelPipeline`.
pub(crate) struct Pipelines([ComputePipeline; 8]);

impl Pipelines {
    pub(crate) fn new(ctx: &Context) -> Result<Pipelines> {
        let p = |which: LevelPipeline| ComputePipeline::new_specialized::<PyramidParams>(ctx, PASS, &which.constants());
        let [a, b, c, d, e, f, g, h] = LevelPipeline::ALL;
        Ok(Pipelines([p(a)?, p(b)?, p(c)?, p(d)?, p(e)?, p(f)?, p(g)?, p(h)?]))
    }

    pub(crate) fn get(&self, which: LevelPipeline) -> &ComputePipeline {
        &self.0[which as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader() {
        crate::assert_block_layout!(
            "primary/depth_pyramid.comp",
            "PyramidParams",
            PyramidParams,
            [width, height, layers_per_pixel, level, level_count, histogram_words]
        );
    }

    #[test]
    fn a_paired_pyramid_builds_level_zero_in_level_ones_dispatch() {
        use LevelPipeline::*;
        let plan = |paired: bool, levels: u32| (0..levels).map(|k| LevelPipeline::for_level(paired, false, k, levels)).collect::<Vec<_>>();
        // Plain: every level its own dispatch, level 0 with the level-0 pipeline.
        assert_eq!(plan(false, 3), [Some(PlainLevelZero), Some(Plain), Some(Plain)]);
        // Paired, several levels: no level-0 dispatch, level 1 with the folding pipeline.
        assert_eq!(plan(true, 4), [None, Some(PairedLevelOneFoldingZero), Some(Paired), Some(Paired)]);
        // Paired, one level (a 1 x 1 image): level 0 keeps its dispatch.
        assert_eq!(plan(true, 1), [Some(PairedLevelZero)]);
        // The gap split: the paired plan with the gap merges above level 0.
        let gap = (0..4).map(|k| LevelPipeline::for_level(true, true, k, 4)).collect::<Vec<_>>();
        assert_eq!(gap, [None, Some(GapLevelOneFoldingZero), Some(Gap), Some(Gap)]);
        assert_eq!(LevelPipeline::for_level(true, true, 0, 1), Some(GapLevelZero));
        // Each pipeline is specialized as its name says, and no two alike.
        let constants: Vec<[u32; 4]> = LevelPipeline::ALL.iter().map(|k| k.constants()).collect();
        assert_eq!(constants, [[1, 0, 0, 0], [0, 0, 0, 0], [1, 1, 0, 0], [0, 1, 0, 0], [0, 1, 1, 0], [0, 1, 0, 1], [0, 1, 1, 1], [1, 1, 0, 1]]);
        // `Pipelines::get` indexes by the declaration order that ALL follows.
        assert!(LevelPipeline::ALL.iter().enumerate().all(|(i, &k)| k as usize == i));
    }

    #[test]
    fn square_power_of_two_pyramids_have_the_shaders_computed_level_offsets() {
        // pyramid_pow2_level_offset and paired_pow2_level_offset in glsl/common/pyramid.glsl
        // (the camera's walk; a cluster image's, CLUSTER_POW2), in the shaders' u32 arithmetic.
        let computed = |size: u32, k: u32| HEADER_WORDS + 4 * (size * size - (size >> k) * (size >> k)) / 3;
        let paired = |size: u32, k: u32| HEADER_WORDS + 2 * size * size + 8 * (size * size - (size >> k) * (size >> k)) / 3;
        for size in [16u32, 128, 256, 512, 4096] {
            let h = header(size, size);
            let ph = paired_header(size, size);
            for k in 0..levels(size, size) {
                assert_eq!(h[k as usize], computed(size, k), "size {size} level {k}");
                if k > 0 {
                    assert_eq!(ph[k as usize], paired(size, k), "paired, size {size} level {k}");
                    assert_eq!(ph[k as usize] % 2, 0, "a paired texel's two words share a four-word read");
                }
            }
        }
    }

    #[test]
    fn layout_of_a_cluster_image() {
        // 512 x 512: ten levels, 349,525 texels, a third more than level 0.
        assert_eq!(levels(512, 512), 10);
        let h = header(512, 512);
        assert_eq!(&h[..3], &[16, 16 + 262_144, 16 + 262_144 + 65_536]);
        assert_eq!(h[9], 16 + 349_524);
        assert_eq!(bytes(512, 512), (16 + 349_525) * 4);
        // Odd sizes round up at each level, down to one texel.
        assert_eq!(levels(5, 3), 4);
        assert_eq!([level_size(5, 3, 1), level_size(5, 3, 2), level_size(5, 3, 3)], [(3, 2), (2, 1), (1, 1)]);
        assert_eq!(header(5, 3)[..5], [16, 31, 37, 39, 0]);
        assert_eq!(bytes(5, 3), (16 + 15 + 6 + 2 + 1) * 4);
        assert_eq!(levels(1, 1), 1);
        // Paired, 512 x 512: four words a pixel at level 0, two a texel above; the top texel's
        // two words end the buffer, rounded up to a four-word read.
        let p = paired_header(512, 512);
        assert_eq!(&p[..3], &[16, 16 + 4 * 262_144, 16 + 4 * 262_144 + 2 * 65_536]);
        assert_eq!(p[9], 16 + 4 * 262_144 + 2 * 87_380);
        assert_eq!(p[10], 0);
        assert_eq!(paired_bytes(512, 512), (16 + 4 * 262_144 + 2 * 87_381 + 2) * 4);
        assert_eq!(paired_header(5, 3)[..5], [16, 76, 88, 92, 0]);
        assert_eq!(paired_bytes(5, 3), (16 + 60 + 12 + 4 + 2 + 2) * 4);
    }
}
