#version 460
// Pass `primary/tile_classes` (engine/src/primary/tile_classes.rs), after primary/tile_bounds
// and primary/specular_blocks, before the first submission of primary/trace: per 8x8 screen
// tile, what its lens rays can do, as the bits below. The trace runs each class's tiles with a
// kernel built for it alone (on lavapipe a kernel pays for every line compiled into it, taken
// or not): without the code of specular hits and of the marking where no ray can meet a mirror
// or a refractor, walking pixel by pixel where every ray's segment is short (fewer steps of a
// smaller loop than the pyramid's walk), without any walk where no ray can meet a layer. The
// host reads the classes back and lists the tiles of each kernel.
//
// A lens ray of sector k of the tile walks the segment its lens point sweeps between the
// depths of the tile's bound for k (primary/lens_trace.glsl, trace_lens_ray): at depth z it
// is at the image point plus k r L (1/z - 1/focus), so every pixel it tests lies in the
// rectangle of the tile shifted by those offsets over the sector's box of lens points and the
// bound's depths, as `narrow` computes it; the pixels tested are those the walk's rounded
// points fall in and, with the neighbour test, their four neighbours: two pixels of slack.
// The segment itself moves by k r L (1/z_near - 1/z_far) from end to end, so it crosses at
// most that many columns plus rows, and one pixel more.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "primary/lens_trace.glsl"
#include "primary/tile_classes.glsl"

// primary/tile_bounds.comp's output: tile t's bound for sector k at t * sectors + k.
layout(std430, set = 1, binding = 4) readonly buffer TileBounds { vec2 tile_bounds[]; };
layout(std430, set = 1, binding = 5) readonly buffer SpecularBlocks { uint specular_blocks[]; };
layout(std430, set = 1, binding = 6) writeonly buffer TileClasses { uint tile_classes[]; };

// The class bits. Host mirror: TILE_* in engine/src/primary/tile_classes.rs.
#define TILE_SPECULAR 1u  // a lens ray may meet a mirror or a refractor
#define TILE_SHORT 2u     // every lens ray's segment crosses at most UNIT_WALK_CELLS pixels
#define TILE_MISSES 4u    // no lens ray can meet a layer: no sector has a depth bound

// The longest segment, in pixels crossed, that a tile's rays walk pixel by pixel
// (`LayeredSettings::unit_walk_cells`); 0: none.
layout(constant_id = 21) const uint UNIT_WALK_CELLS = 0u;

// Past this many blocks under its rectangle a tile is given TILE_SPECULAR without looking (a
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
    float cells = 0.0;
    bool bounded = false;
    for (uint s = 0u; s < sectors; ++s) {
        vec2 z = tile_bounds[t * sectors + s];
        // As trace_lens_ray: such a bound's rays test nothing.
        if (!(z.x <= z.y) || !(z.x > 0.0)) continue;
        bounded = true;
        vec2 delta = vec2(1.0 / z.y - inv_f, 1.0 / z.x - inv_f);
        vec4 box = sector_box(s, sectors);
        vec2 ox = imul(k.x * vec2(box.x, box.z), delta);
        vec2 oy = imul(k.y * vec2(box.y, box.w), delta);
        lo = min(lo, tile_lo + vec2(ox.x, oy.x));
        hi = max(hi, tile_hi + vec2(ox.y, oy.y));
        vec2 reach = abs(k) * max(abs(box.xy), abs(box.zw)) * (delta.y - delta.x);
        cells = max(cells, reach.x + reach.y + 1.0);
    }
    if (!bounded) {
        tile_classes[t] = TILE_MISSES;
        return;
    }
    uint tile_class = cells <= float(UNIT_WALK_CELLS) ? TILE_SHORT : 0u;
    if (SPECULAR_PIPELINE) {
        // A rectangle out of range (or not a number) may meet anything.
        if (!(all(lessThan(abs(lo), vec2(1e7))) && all(lessThan(abs(hi), vec2(1e7))) && lo.x <= hi.x && lo.y <= hi.y)) {
            tile_class |= TILE_SPECULAR;
        } else {
            ivec2 last = ivec2(LAYER_SIZE) - 1;
            ivec2 b0 = clamp(ivec2(floor(lo)) - 2, ivec2(0), last) / int(SPECULAR_BLOCK);
            ivec2 b1 = clamp(ivec2(floor(hi)) + 2, ivec2(0), last) / int(SPECULAR_BLOCK);
            uint count = uint(b1.x - b0.x + 1) * uint(b1.y - b0.y + 1);
            uint row = specular_block_grid().x;
            uint specular = count > MOST_BLOCKS ? 1u : 0u;
            if (specular == 0u) {
                for (int y = b0.y; y <= b1.y; ++y) {
                    for (int x = b0.x; x <= b1.x; ++x) specular |= specular_blocks[uint(y) * row + uint(x)];
                }
            }
            if (specular != 0u) tile_class |= TILE_SPECULAR;
        }
    }
    tile_classes[t] = tile_class;
}
