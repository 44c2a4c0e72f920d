#version 460
// Pass `primary/tile_classes` (engine/src/primary/tile_classes.rs), after primary/tile_bounds
// and primary/specular_blocks, before the first submission of primary/trace: per 8x8 screen
// tile, 1 if a lens ray of the tile may meet a mirror or a refractor, else 0. The trace runs
// the tiles of class 0 with a kernel built without the code of specular hits and of the
// marking (on lavapipe a kernel pays for every line compiled into it, taken or not); the host
// reads the classes back and lists the tiles of each class.
//
// A lens ray of sector k of the tile walks the segment its lens point sweeps between the
// depths of the tile's bound for k (primary/lens_trace.glsl, trace_lens_ray): at depth z it
// is at the image point plus k r L (1/z - 1/focus), so every pixel it tests lies in the
// rectangle of the tile shifted by those offsets over the sector's box of lens points and the
// bound's depths, as `narrow` computes it; the pixels tested are those the walk's rounded
// points fall in and, with the neighbour test, their four neighbours: two pixels of slack.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "primary/lens_trace.glsl"
#include "primary/tile_classes.glsl"

// primary/tile_bounds.comp's output: tile t's bound for sector k at t * sectors + k.
layout(std430, set = 1, binding = 4) readonly buffer TileBounds { vec2 tile_bounds[]; };
layout(std430, set = 1, binding = 5) readonly buffer SpecularBlocks { uint specular_blocks[]; };
layout(std430, set = 1, binding = 6) writeonly buffer TileClasses { uint tile_classes[]; };

// Past this many blocks under its rectangle a tile is given class 1 without looking (a
// frame out of focus everywhere would otherwise search most of the image per tile).
#define MOST_BLOCKS 1024u

void main() {
    uvec2 tiles = (scene.image.xy + LENS_TILE - 1u) / LENS_TILE;
    uint t = gl_GlobalInvocationID.x;
    if (t >= tiles.x * tiles.y) return;
    uvec2 first = uvec2(t % tiles.x, t / tiles.x) * LENS_TILE;
    vec2 tile_lo = vec2(first) + float(params.margin);
    vec2 tile_hi = min(vec2(first + LENS_TILE), vec2(scene.image.xy)) + float(params.margin);
    uint sectors = clamp(SECTORS, 1u, 16u);
    vec2 k = lens_scale() * scene.cam_position.w;
    float inv_f = 1.0 / scene.cam_forward.w;
    vec2 lo = vec2(INF), hi = vec2(-INF);
    for (uint s = 0u; s < sectors; ++s) {
        vec2 z = tile_bounds[t * sectors + s];
        // As trace_lens_ray: such a bound's rays test nothing.
        if (!(z.x <= z.y) || !(z.x > 0.0)) continue;
        vec2 delta = vec2(1.0 / z.y - inv_f, 1.0 / z.x - inv_f);
        vec4 box = sector_box(s, sectors);
        vec2 ox = imul(k.x * vec2(box.x, box.z), delta);
        vec2 oy = imul(k.y * vec2(box.y, box.w), delta);
        lo = min(lo, tile_lo + vec2(ox.x, oy.x));
        hi = max(hi, tile_hi + vec2(ox.y, oy.y));
    }
    uint tile_class = 0u;
    if (lo.x <= hi.x && lo.y <= hi.y) {
        if (!(all(lessThan(abs(lo), vec2(1e7))) && all(lessThan(abs(hi), vec2(1e7))))) {
            tile_class = 1u;
        } else {
            ivec2 last = ivec2(LAYER_SIZE) - 1;
            ivec2 b0 = clamp(ivec2(floor(lo)) - 2, ivec2(0), last) / int(SPECULAR_BLOCK);
            ivec2 b1 = clamp(ivec2(floor(hi)) + 2, ivec2(0), last) / int(SPECULAR_BLOCK);
            uint count = uint(b1.x - b0.x + 1) * uint(b1.y - b0.y + 1);
            uint row = specular_block_grid().x;
            if (count > MOST_BLOCKS) {
                tile_class = 1u;
            } else {
                for (int y = b0.y; y <= b1.y; ++y) {
                    for (int x = b0.x; x <= b1.x; ++x) tile_class |= specular_blocks[uint(y) * row + uint(x)];
                }
            }
        }
    }
    tile_classes[t] = tile_class;
}
