//! Passes `primary/specular_blocks` and `primary/tile_classes` (glsl/primary/specular_blocks.comp,
//! glsl/primary/tile_classes.comp): what the lens rays of each 8x8 screen tile can do (the
//! `TILE_*` bits). Place in the frame: after `primary/tile_bounds` and before the first
//! submission of `primary/trace`, in a submission of their own. The host reads the classes back
//! and lists the tiles band by band and kernel by kernel (`plan`); each submission of the trace
//! then runs each kernel over its listed tiles (`kernel_variant`): without the code of specular
//! hits and of the marking where no ray can meet a mirror or a refractor, walking pixel by pixel
//! where every ray's segment is short, with no walk at all where no ray can meet a layer. On
//! lavapipe a kernel pays for the code compiled into it whether a lane takes it or not; the
//! classes are conservative and both walks find the same hits, so the hits and the image are
//! those of the full kernel everywhere.

use crate::error::Result;
use crate::primary::trace::{LayeredTraceParams, LensVariant, LENS_TILE};
use crate::vk::{Buffer, ComputePipeline, Context, Memory, MemoryLocation};
use ash::vk;

/// `primary/specular_blocks`: its GLSL file and timing row.
pub const BLOCKS_PASS: &str = "primary/specular_blocks";
/// `primary/tile_classes`: its GLSL file and timing row.
pub const PASS: &str = "primary/tile_classes";

/// Side of the layered image's blocks that `primary/specular_blocks` flags
/// (`SPECULAR_BLOCK` in glsl/primary/tile_classes.glsl).
pub const SPECULAR_BLOCK: u32 = 8;

/// A lens ray of the tile may meet a mirror or a refractor (`TILE_SPECULAR` in
/// glsl/primary/tile_classes.comp).
pub const TILE_SPECULAR: u32 = 1;
/// Every lens ray's segment crosses at most `LensVariant::unit_walk_cells` pixels: walked
/// pixel by pixel (`TILE_SHORT`).
pub const TILE_SHORT: u32 = 2;
/// No lens ray of the tile can meet a layer: no lens sector has a depth bound (`TILE_MISSES`).
pub const TILE_MISSES: u32 = 4;
/// Class words take values below this.
pub const CLASSES: usize = 8;

/// The kernel that traces the tiles of `class` for a frame of `listed` (its variant with
/// `tile_list`): `listed` where a ray may meet a mirror or a refractor, else `plain`; pixel by
/// pixel for `TILE_SHORT`; without the walk for `TILE_MISSES`. Bits the frame's
/// `primary/tile_classes` cannot set (specular ones without specular materials, short ones
/// without `unit_walk_cells`) are ignored, so that no kernel is built for them.
pub fn kernel_variant(listed: LensVariant, class: u32) -> LensVariant {
    if class & TILE_MISSES != 0 {
        return LensVariant { camera_misses: true, camera_hierarchical: false, ..listed.plain() };
    }
    let v = if class & TILE_SPECULAR != 0 && listed.specular { listed } else { listed.plain() };
    match class & TILE_SHORT != 0 && listed.unit_walk_cells > 0 {
        true => LensVariant { camera_hierarchical: false, ..v },
        false => v,
    }
}

/// The distinct kernels of a frame of `listed` (`kernel_variant` of every class) and, for each
/// class, the index of its kernel among them.
pub fn kernels(listed: LensVariant) -> (Vec<LensVariant>, [usize; CLASSES]) {
    let mut out: Vec<LensVariant> = Vec::new();
    let mut of = [0; CLASSES];
    for (class, k) in of.iter_mut().enumerate() {
        let v = kernel_variant(listed, class as u32);
        *k = out.iter().position(|&o| o == v).unwrap_or_else(|| {
            out.push(v);
            out.len() - 1
        });
    }
    (out, of)
}

/// `primary/specular_blocks` for `variant` (the trace's push constants and bindings 0 to 3).
pub(crate) fn blocks_pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    ComputePipeline::new_specialized::<LayeredTraceParams>(ctx, BLOCKS_PASS, &variant.constants())
}

/// `primary/tile_classes` for `variant` (its sectors).
pub(crate) fn pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    ComputePipeline::new_specialized::<LayeredTraceParams>(ctx, PASS, &variant.constants())
}

/// Screen tiles of a `width` x `height` frame, across and down.
pub fn tile_grid(width: u32, height: u32) -> (u32, u32) {
    (width.div_ceil(LENS_TILE), height.div_ceil(LENS_TILE))
}

/// Blocks of a layered image of `layer_size`, across and down.
pub fn block_grid(layer_size: (u32, u32)) -> (u32, u32) {
    (layer_size.0.div_ceil(SPECULAR_BLOCK), layer_size.1.div_ceil(SPECULAR_BLOCK))
}

/// The passes' buffers, freed when dropped: the blocks' flags, the tiles' classes (read by the
/// host) and the list of tiles the trace's dispatches take theirs from (written by it).
pub struct TileClassBuffers {
    /// Per block of the layered image, 1 where a texel holds a mirror or a refractor.
    pub blocks: Buffer,
    /// Per tile, row-major: 1 where a lens ray may meet one, else 0.
    pub classes: Buffer,
    /// The tiles of each band and kernel (`plan`), row-major indices.
    pub list: Buffer,
}

impl TileClassBuffers {
    /// The buffers for a `width` x `height` frame whose layered image is `layer_size`.
    pub fn new(memory: &Memory, width: u32, height: u32, layer_size: (u32, u32)) -> Result<Self> {
        let (tx, ty) = tile_grid(width, height);
        let (bx, by) = block_grid(layer_size);
        let tiles = tx as u64 * ty as u64 * 4;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
        Ok(TileClassBuffers {
            blocks: memory.create_buffer("primary.specular_blocks", bx as u64 * by as u64 * 4, storage, MemoryLocation::GpuOnly)?,
            classes: memory.create_buffer("primary.tile_classes", tiles, storage, MemoryLocation::GpuToCpu)?,
            list: memory.create_buffer("primary.tile_list", tiles, storage, MemoryLocation::CpuToGpu)?,
        })
    }
}

/// Entries of the tile list a row of workgroup ids covers (`TILE_LIST_ROW` in
/// glsl/primary/trace.comp): workgroup (x, y) of a listed dispatch traces entry
/// y * TILE_LIST_ROW + x, so that ids stay within maxComputeWorkGroupCount (65535 at least)
/// however long the list.
pub const TILE_LIST_ROW: u32 = 32768;

/// The dispatches that trace entries [first, first + count) of the tile list: each its base
/// workgroup id and its workgroups across, within one row of `TILE_LIST_ROW` entries.
pub fn list_dispatches(first: u32, count: u32) -> Vec<([u32; 3], u32)> {
    let mut out = Vec::new();
    let (mut at, end) = (first, first.saturating_add(count));
    while at < end {
        let n = (end - at).min(TILE_LIST_ROW - at % TILE_LIST_ROW);
        out.push(([at % TILE_LIST_ROW, at / TILE_LIST_ROW, 0], n));
        at += n;
    }
    out
}

/// The listed tiles of one band of the trace's submissions: ranges (first, count) of the list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BandTiles {
    /// The band's rows of pixels, as the submissions give them.
    pub rows: (u32, u32),
    /// Per kernel (`kernels`' order), its tiles of the band.
    pub kernels: Vec<(u32, u32)>,
}

/// The list of tiles for the bands of a frame, and what it holds.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TilePlan {
    /// Each band's listed tiles, in the order first named.
    pub bands: Vec<BandTiles>,
    /// Listed tiles of each class, over the frame's tiles.
    pub class_tiles: [u64; CLASSES],
    /// The frame's tiles.
    pub tiles: u64,
}

impl TilePlan {
    /// The listed tiles of the band of pixel rows `rows`.
    pub fn band(&self, rows: (u32, u32)) -> Option<&BandTiles> {
        self.bands.iter().find(|b| b.rows == rows)
    }

    /// Listed tiles whose classes have every bit of `bits` (and, with `without`, none of it).
    pub fn tiles_with(&self, bits: u32, without: bool) -> u64 {
        let has = |c: usize| match without {
            false => c as u32 & bits == bits,
            true => c as u32 & bits == 0,
        };
        (0..CLASSES).filter(|&c| has(c)).map(|c| self.class_tiles[c]).sum()
    }
}

/// Lists the tiles of a frame `tiles_x` tiles across by their `classes` (row-major, one word a
/// tile), for each band of pixel rows in `bands` (whole tile rows, as the trace's submissions
/// make them; a band named twice is listed once): its tiles of kernel 0, then those of kernel
/// 1 and so on (`kernel_of` a class's kernel, of `kernels`), each row-major, into `list`. A
/// band past what `list` can still hold (bands that overlap without being the same) is left
/// out of the plan, and the trace dispatches its whole grid.
pub fn plan(classes: &[u32], tiles_x: u32, bands: &[(u32, u32)], list: &mut [u32], kernel_of: &[usize; CLASSES], kernels: usize) -> TilePlan {
    let tiles_y = (classes.len() as u32).checked_div(tiles_x).unwrap_or(0);
    let mut out = TilePlan { tiles: classes.len() as u64, ..Default::default() };
    let mut next = 0usize;
    // A word past the classes (none is) takes the full kernel: a ray may meet anything.
    let class_of = |t: usize| match classes[t] as usize {
        c if c < CLASSES => c,
        _ => TILE_SPECULAR as usize,
    };
    for &rows in bands {
        let (r0, r1) = ((rows.0 / LENS_TILE).min(tiles_y), rows.1.div_ceil(LENS_TILE).min(tiles_y));
        let band_tiles = (r0 * tiles_x) as usize..(r1.max(r0) * tiles_x) as usize;
        if out.band(rows).is_some() || next + band_tiles.len() > list.len() {
            continue;
        }
        let mut ranges = Vec::with_capacity(kernels);
        for k in 0..kernels {
            let first = next;
            for t in band_tiles.clone() {
                if kernel_of[class_of(t)] == k {
                    list[next] = t as u32;
                    next += 1;
                    out.class_tiles[class_of(t)] += 1;
                }
            }
            ranges.push((first as u32, (next - first) as u32));
        }
        out.bands.push(BandTiles { rows, kernels: ranges });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_band_lists_its_tiles_once_kernel_by_kernel() {
        // 3 x 3 tiles (24 x 24 pixels) of two kernels (class 1 the first's); bands of one and
        // two tile rows, one named twice.
        let mut of = [1; CLASSES];
        of[1] = 0;
        let classes = [0, 1, 0, 1, 1, 0, 0, 0, 1];
        let mut list = [u32::MAX; 9];
        let p = plan(&classes, 3, &[(0, 8), (8, 24), (0, 8)], &mut list, &of, 2);
        assert_eq!(p.bands.len(), 2);
        assert_eq!(p.bands[0], BandTiles { rows: (0, 8), kernels: vec![(0, 1), (1, 2)] });
        assert_eq!(p.bands[1], BandTiles { rows: (8, 24), kernels: vec![(3, 3), (6, 3)] });
        assert_eq!(list, [1, 0, 2, 3, 4, 8, 5, 6, 7]);
        assert_eq!((p.class_tiles[0], p.class_tiles[1], p.tiles), (5, 4, 9));
        assert_eq!((p.tiles_with(TILE_SPECULAR, true), p.tiles_with(TILE_SPECULAR, false)), (5, 4));
        // A band whose last row of pixels ends inside a tile row takes that tile row.
        let p = plan(&classes, 3, &[(0, 20)], &mut list, &of, 2);
        assert_eq!(p.bands[0], BandTiles { rows: (0, 20), kernels: vec![(0, 4), (4, 5)] });
        // Bands that overlap: the one the list cannot hold too is left to the whole grid.
        let p = plan(&classes, 3, &[(0, 16), (8, 24)], &mut list, &of, 2);
        assert_eq!(p.bands.len(), 1);
        assert!(p.band((8, 24)).is_none());
        assert_eq!(p.tiles_with(TILE_SPECULAR, true), 3);
        // Three kernels, a word out of range taking the full one's.
        let of = [2, 0, 1, 0, 2, 2, 2, 2];
        let p = plan(&[4, 9, 2, 0], 2, &[(0, 16)], &mut list, &of, 3);
        assert_eq!(p.bands[0].kernels, vec![(0, 1), (1, 1), (2, 2)]);
        assert_eq!(&list[..4], &[1, 2, 0, 3]);
    }

    #[test]
    fn each_class_gets_the_kernel_built_for_it() {
        let scene_variant = |specular: bool, cells: u32| LensVariant {
            fresnel: false,
            environment: 1,
            hit_test: crate::settings::HitTest::Exact,
            marking: specular,
            hierarchical: true,
            sectors: 4,
            camera_pyramid: true,
            camera_hierarchical: true,
            camera_gap: true,
            multi_bounce: false,
            thin: false,
            shade_texels: false,
            cluster_pow2: true,
            polyhedron: 0,
            bvh_rays: false,
            specular,
            textured: false,
            lights: 1,
            tile_list: true,
            fresnel_paired: false,
            camera_misses: false,
            unit_walk_cells: cells,
        };
        let full = scene_variant(true, 8);
        let (k, of) = kernels(full);
        // Full and plain, each by the pyramid and pixel by pixel, and the misses'.
        assert_eq!(k.len(), 5);
        assert_eq!(k[of[TILE_SPECULAR as usize]], full);
        assert_eq!(k[of[0]], full.plain());
        assert_eq!(k[of[(TILE_SPECULAR | TILE_SHORT) as usize]], LensVariant { camera_hierarchical: false, ..full });
        let misses = k[of[TILE_MISSES as usize]];
        assert!(misses.camera_misses && !misses.marking && !misses.specular);
        // Without specular materials or the unit walk, the bits that cannot be set build nothing.
        assert_eq!(kernels(scene_variant(false, 8)).0.len(), 3);
        assert_eq!(kernels(scene_variant(false, 0)).0.len(), 2);
        assert_eq!(kernels(scene_variant(true, 0)).0.len(), 3);
    }

    #[test]
    fn the_shaders_agree_on_the_block_and_the_list_row() {
        let src = crate::vk::shaders::SourceTree::Embedded.read("primary/tile_classes.glsl").unwrap();
        assert!(src.contains(&format!("#define SPECULAR_BLOCK {SPECULAR_BLOCK}u")));
        let src = crate::vk::shaders::SourceTree::Embedded.read("primary/tile_classes.comp").unwrap();
        for (name, bit) in [("TILE_SPECULAR", TILE_SPECULAR), ("TILE_SHORT", TILE_SHORT), ("TILE_MISSES", TILE_MISSES)] {
            assert!(src.contains(&format!("#define {name} {bit}u")), "{name}");
        }
        let src = crate::vk::shaders::SourceTree::Embedded.read("primary/trace.comp").unwrap();
        assert!(src.contains(&format!("#define TILE_LIST_ROW {TILE_LIST_ROW}u")));
    }

    #[test]
    fn listed_dispatches_stay_within_a_row_of_ids() {
        assert_eq!(list_dispatches(5, 0), vec![]);
        assert_eq!(list_dispatches(5, 10), vec![([5, 0, 0], 10)]);
        // 75625 tiles (a 2200 x 2200 frame), from entry 64900: past one row of ids.
        let d = list_dispatches(64900, 10725);
        assert_eq!(d, vec![([32132, 1, 0], 636), ([0, 2, 0], 10089)]);
        for (base, n) in list_dispatches(1, 3 * TILE_LIST_ROW) {
            assert!(base[0] + n <= TILE_LIST_ROW && base[1] <= 3);
        }
        let covered: u32 = list_dispatches(7, 100_000).iter().map(|(_, n)| n).sum();
        assert_eq!(covered, 100_000);
    }

    #[test]
    fn push_constants_match_the_shaders() {
        for shader in ["primary/tile_classes.comp", "primary/specular_blocks.comp"] {
            crate::assert_block_layout!(
                shader,
                "LayeredTraceParams",
                LayeredTraceParams,
                [sample_begin, sample_end, sample_count, layers_per_pixel, levels, half_precision, iterations, max_steps, thickness, layer_width, layer_height, margin]
            );
        }
    }
}
