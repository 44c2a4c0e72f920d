//! The compute rasterizer: passes `primary/cull_triangles`, `primary/raster_setup`,
//! `primary/bin_scan` and `primary/bin_scatter` (glsl/primary/), whose rasters then run inside
//! the two peeling passes of `peel`.
//!
//! Place in the frame: the first work of the primary stage, and of each cluster's virtual
//! viewpoint later. Setup transforms every triangle to view space (linear depth), clips it against
//! the near plane and a guard band, snaps it to 1/256 pixel and counts it into the 16x16 bins it
//! may cover; the scan lays out one contiguous list per bin; the scatter fills the lists. The
//! record and pair buffers are bounded: what does not fit is counted, never written.
//!
//! Fill rule. Vertices are snapped to 1/256 pixel (`floor(s * 256 + 0.5)`, y down, origin at the
//! image's top-left corner) and each edge a -> b becomes the integer function
//! E(p) = (b - a) x (p - a), evaluated in 64 bits at pixel centres (256 x + 128, 256 y + 128):
//! exact, no rounding. A triangle (oriented so that its area is positive) covers a centre where
//! all three E > 0, or E = 0 on a top-left edge (going up, or horizontal going right). A shared
//! edge appears in its two triangles with opposite directions, so one's E is exactly the other's
//! negated at every centre: a centre strictly on one side goes to one triangle, and a centre on
//! the edge goes to the one whose direction is top-left, and an edge and its reverse never both
//! are. Around a shared vertex the same argument covers a centre on the vertex exactly once. Near-
//! and guard-band clipping compute each new vertex from the edge's inside end, so the two
//! triangles of a clipped shared edge get the same bits. Depth is the screen-space barycentric
//! interpolation of 1 / z with these integer weights, so it is perspective-correct, lies within the
//! vertices' depths, and is a pure function of the snapped triangle: both geometry passes see the
//! same bits.

use crate::error::Result;
use crate::vk::{ComputePipeline, Context};
use bytemuck::{Pod, Zeroable};

/// Pass (GLSL file and timing row) that culls 64-triangle chunks by their boxes.
pub const CHUNK_CULL_PASS: &str = "primary/cull_chunks";
/// Pass that culls the kept chunks' triangles one by one (and cull 3).
pub const CULL_PASS: &str = "primary/cull_triangles";

/// Mirrors `CullChunksParams` (push constants) in glsl/primary/cull_chunks.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct CullChunksParams {
    /// Chunks of the scene (64 BVH-ordered triangles each).
    pub chunks: u32,
    /// Padding to 16 bytes.
    pub _pad: [u32; 3],
}
/// Pass that snaps, clips and sets up the kept triangles as records.
pub const SETUP_PASS: &str = "primary/raster_setup";
/// Pass that turns the bins' record counts into list offsets.
pub const SCAN_PASS: &str = "primary/bin_scan";
/// Pass that writes each bin's list of records.
pub const SCATTER_PASS: &str = "primary/bin_scatter";

/// Side of a bin in pixels (`BIN_SIZE` in glsl/primary/raster_common.glsl): one workgroup of
/// 16x16 invocations rasterizes one bin.
pub const BIN_SIZE: u32 = 16;
/// Fixed-point sub-pixel bits of snapped vertex positions.
pub const SUBPIXEL_BITS: u32 = 8;
/// Half-width of the guard band in pixels beyond the image centre: clipping there keeps every
/// snapped coordinate under 2^29 (with 8 sub-pixel bits), so that the edge functions fit in 64 bits.
pub const GUARD_BAND_PIXELS: f32 = (1u32 << 20) as f32;
/// Bytes of one setup record (3 uvec4).
pub const RECORD_BYTES: u64 = 48;
/// Bytes per bin of the bin list: the pair count, first pair and cursor (a uvec4).
pub const BIN_BYTES: u64 = 16;
/// Bytes per bin of the bins' depth ranges (2 uint).
pub const BIN_RANGE_BYTES: u64 = 8;

/// Mirrors `RasterParams` (std140 uniform) in glsl/primary/raster_common.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RasterParams {
    /// xyz: viewpoint; w: near plane.
    pub eye: [f32; 4],
    /// xyz: unit right; w: tan of the half field of view along x.
    pub right: [f32; 4],
    /// xyz: unit up; w: tan of the half field of view along y.
    pub up: [f32; 4],
    /// xyz: unit view direction; w unused.
    pub forward: [f32; 4],
    /// x, y: guard-band slopes; z, w: half width and half height in pixels.
    pub guard: [f32; 4],
    /// width, height, bins along x, bins along y.
    pub size: [u32; 4],
    /// setup-record capacity, pair capacity, scene triangles, layers per pixel.
    pub caps: [u32; 4],
    /// subintervals per pixel, histogram words per pixel, flags, unused.
    pub peel: [u32; 4],
    /// Cull 3 of a virtual viewpoint: xyz the cone's axis, w the threshold (2: off).
    pub cull: [f32; 4],
}

/// `FLAG_CULL_SURFACE` in glsl/primary/raster_common.glsl.
pub const FLAG_CULL_SURFACE: u32 = 1;
/// `FLAG_TAG_SPECULAR` in glsl/primary/raster_common.glsl.
pub const FLAG_TAG_SPECULAR: u32 = 2;
/// `FLAG_SPLIT_SPECULAR` in glsl/primary/raster_common.glsl.
pub const FLAG_SPLIT_SPECULAR: u32 = 4;
/// `FLAG_GAP_SPLIT` in glsl/primary/raster_common.glsl.
pub const FLAG_GAP_SPLIT: u32 = 8;

/// The rasterizer's pipelines (culls, setup, binning).
pub(crate) struct RasterPasses {
    pub cull_chunks: ComputePipeline,
    pub cull: ComputePipeline,
    /// The setup without and with the clipping code (`CLIPPING` in raster_setup.comp).
    pub setup: ComputePipeline,
    pub setup_clipping: ComputePipeline,
    pub scan: ComputePipeline,
    pub scatter: ComputePipeline,
}

impl RasterPasses {
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(RasterPasses {
            cull_chunks: ComputePipeline::new::<CullChunksParams>(ctx, CHUNK_CULL_PASS)?,
            cull: ComputePipeline::new::<()>(ctx, CULL_PASS)?,
            // The setup twice: without the clipping code, then with it.
            setup: ComputePipeline::new::<()>(ctx, SETUP_PASS)?,
            setup_clipping: ComputePipeline::new_specialized::<()>(ctx, SETUP_PASS, &[1])?,
            scan: ComputePipeline::new::<()>(ctx, SCAN_PASS)?,
            scatter: ComputePipeline::new::<()>(ctx, SCATTER_PASS)?,
        })
    }
}

/// Pixel indices whose centres can lie inside the snapped bounds [lo, hi] (1/256 pixel units):
/// the same integer rule as raster_setup.comp.
pub fn covered_pixel_range(lo: i32, hi: i32) -> (i32, i32) {
    let half = 1 << (SUBPIXEL_BITS - 1);
    ((lo + half - 1) >> SUBPIXEL_BITS, (hi - half) >> SUBPIXEL_BITS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raster_params_match_the_shaders() {
        assert_eq!(std::mem::size_of::<RasterParams>(), 144);
        for shader in ["primary/cull_chunks.comp", "primary/cull_triangles.comp", "primary/raster_setup.comp", "primary/peel_histogram.comp", "primary/peel_buckets_small.comp"] {
            crate::assert_block_layout!(shader, "RasterData", RasterParams, [eye, right, up, forward, guard, size, caps, peel, cull]);
        }
    }

    #[test]
    fn pixel_range_of_snapped_bounds() {
        // Centre of pixel 3 is 3 * 256 + 128 = 896.
        assert_eq!(covered_pixel_range(896, 896), (3, 3));
        assert_eq!(covered_pixel_range(897, 1151), (4, 3)); // between two centres: empty
        assert_eq!(covered_pixel_range(-1000, 895), (-4, 2));
    }
}
