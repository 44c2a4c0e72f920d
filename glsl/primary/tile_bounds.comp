#version 460
// Pass `primary/tile_bounds` (engine/src/primary/tile_bounds.rs), before the primary trace: per
// 8x8 screen tile and lens sector, the depth bound that the tile's lens rays of that sector
// start from (`tile_sector_bound`, primary/lens_trace.glsl), once a frame, for every submission
// of primary/trace and for secondary/spawn, which re-traces the marked pixels' lens rays from
// the same bounds. One invocation per tile and sector: computed inside the trace, the bound cost
// every SIMD group of a tile's workgroup the whole narrowing, at every submission.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

// Set 1 binding 5: the camera's depth bounds again, two words a texel (lens_trace.glsl).
#define CAMERA_PAIRS_BINDING 5
#include "primary/lens_trace.glsl"

// Per tile (row-major over the frame's tiles) and sector: the bound, (+inf, -inf) where the
// tile's rays of that sector can meet nothing.
layout(std430, set = 1, binding = 4) writeonly buffer TileBounds { vec2 tile_bounds[]; };

void main() {
    uint sectors = clamp(SECTORS, 1u, 16u);
    uvec2 tiles = (scene.image.xy + LENS_TILE - 1u) / LENS_TILE;
    uint i = gl_GlobalInvocationID.x;
    if (i < tiles.x * tiles.y * sectors) {
        uint tile = i / sectors, k = i - tile * sectors;
        tile_bounds[i] = tile_sector_bound(uvec2(tile % tiles.x, tile / tiles.x), k);
    }
    flush_lens_tallies();
}
