//! Pass `primary/tile_bounds` (glsl/primary/tile_bounds.comp): per 8x8 screen tile and lens
//! sector, the depth bound that the tile's lens rays of that sector start from. Place in the
//! frame: after the camera's layered image and its depth bounds, before the first submission of
//! `primary/trace`, which reads the bounds at every submission; `secondary/spawn` re-traces the
//! marked pixels' lens rays from them. Computed once a frame, one invocation per tile and
//! sector, rather than inside each submission of the trace, where every SIMD group of a tile's
//! workgroup ran the whole narrowing under a mask to give one lane per sector its bound.

use crate::error::Result;
use crate::primary::trace::{LayeredTraceParams, LensVariant, LENS_TILE};
use crate::vk::{ComputePipeline, Context};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "primary/tile_bounds";

/// Bytes of one tile's bound for one sector (a vec2).
const BOUND_BYTES: u64 = 8;

/// The pass for `variant` (its sectors and depth bounds; the trace's push constants).
pub(crate) fn pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    ComputePipeline::new_specialized::<LayeredTraceParams>(ctx, PASS, &variant.constants())
}

/// Bounds the pass writes for a `width` x `height` frame with `sectors` lens sectors.
pub fn bound_count(width: u32, height: u32, sectors: u32) -> u64 {
    width.div_ceil(LENS_TILE) as u64 * height.div_ceil(LENS_TILE) as u64 * sectors as u64
}

/// Bytes of the bounds' buffer: whole 16-byte texels, as primary/trace reads it (two bounds to
/// an rgba32f texel).
pub fn buffer_bytes(width: u32, height: u32, sectors: u32) -> u64 {
    bound_count(width, height, sectors).div_ceil(2) * 2 * BOUND_BYTES
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_buffer_holds_whole_texels() {
        // 3 x 2 tiles of one sector: six bounds, three texels; 5 x 5 tiles: 25, thirteen texels.
        assert_eq!(buffer_bytes(24, 16, 1), 48);
        assert_eq!(buffer_bytes(33, 40, 1), 13 * 16);
        assert_eq!(buffer_bytes(800, 600, 4), 100 * 75 * 4 * 8);
    }

    #[test]
    fn push_constants_match_the_shader() {
        crate::assert_block_layout!(
            "primary/tile_bounds.comp",
            "LayeredTraceParams",
            LayeredTraceParams,
            [sample_begin, sample_end, sample_count, layers_per_pixel, levels, half_precision, iterations, max_steps, thickness, layer_width, layer_height, margin]
        );
    }
}
