// The min/max depth pyramid of a layered image (primary/depth_pyramid.comp builds it; the
// secondary stage's passes read the cluster images' pyramids). Host mirror:
// engine/src/primary/pyramid.rs.
//
// Words [0, PYRAMID_HEADER) hold the word offset of each level (level k at pyramid[k]); level k
// is ceil(w / 2^k) x ceil(h / 2^k) texels, row-major, each the (min, max) depth of the block of
// level 0 it covers as two f16 in one word (min rounded down, max rounded up: a bound stays a
// bound; common/layers.glsl's encoding). An empty block holds (+inf, -inf). The last level is
// 1 x 1: the bound of the whole image.
//
// A cluster image's pyramid covers its non-specular texels alone, and a second pyramid follows
// it in the same buffer, with its own header at the word offset held in word
// PYRAMID_SPECULAR_WORD of the first (0: none): that of the specular texels, over 2 x 2 blocks
// of pixels (its level k is the first's level k + 1). A block can hold what a ray meets only if
// the ray's depth span meets one of its two ranges: the gap between a mirror or water surface
// and what lies beyond it is skipped too.
#ifndef DOFRAY_PYRAMID_GLSL
#define DOFRAY_PYRAMID_GLSL

#define PYRAMID_HEADER 16u
#define PYRAMID_SPECULAR_WORD 15u
#define PYRAMID_INF uintBitsToFloat(0x7f800000u)

uvec2 pyramid_level_size(uvec2 size, uint level) {
    uvec2 d = uvec2(1u << level) - 1u;
    return (size + d) >> level;
}

// The word offset of level `level` of the pyramid whose header is at word `header` (a macro:
// GLSL cannot pass a buffer to a function).
#define pyramid_level_offset(buf, header, level) (buf[(header) + (level)])

// The same for a square pyramid of `size` x `size`, size a power of two, without reading the
// header: level k of (size >> k)^2 texels follows 16 header words and the levels before it,
// sum over j < k of (size >> j)^2 = 4 (size^2 - (size >> k)^2) / 3 words. A walk reads a
// texel a step, and on CPU devices the header read before it is a second dependent gather.
#define pyramid_pow2_level_offset(header, size, level) \
    ((header) + PYRAMID_HEADER + (4u * (uint(size) * uint(size) - (uint(size) >> (level)) * (uint(size) >> (level)))) / 3u)

// Defines the queries of a pyramid held in buffer array BUF, its header at word HEADER, over a
// WIDTH x HEIGHT image of LEVELS levels (GLSL cannot pass a buffer to a function, so each
// pyramid gets its own); SQUARE_POW2 (a constant expression) says that the image is square with
// a power-of-two side, so that the level offsets are computed, not read:
//   vec2 NAME_texel(uint k, ivec2 q): texel q of level k, as (min, max);
//   vec2 NAME(ivec2 lo, ivec2 hi): the range over the pixel rectangle [lo, hi], from the texels
//   of level k that cover it: at the level where the rectangle spans two blocks at most
//   (hi - lo < 2^k), lowered by FINE, so that it reads up to (2^(FINE+1))^2 texels for a tighter
//   cover (FINE 0: four reads, for a query per ray; 2: up to 64, for a query shared by a tile's
//   rays). TALLY is a statement run at each texel read (a counter).
#define DEFINE_PYRAMID_BOUNDS(NAME, BUF, HEADER, WIDTH, HEIGHT, LEVELS, FINE, TALLY, SQUARE_POW2) \
vec2 NAME##_texel(uint k, ivec2 q) { \
    TALLY; \
    uint w = (uint(WIDTH) + (1u << k) - 1u) >> k; \
    uint offset = (SQUARE_POW2) ? pyramid_pow2_level_offset(HEADER, WIDTH, k) : pyramid_level_offset(BUF, HEADER, k); \
    return nbuffer_decode_f16(BUF[offset + uint(q.y) * w + uint(q.x)]); \
} \
vec2 NAME(ivec2 lo, ivec2 hi) { \
    ivec2 last = ivec2(int(WIDTH) - 1, int(HEIGHT) - 1); \
    lo = clamp(lo, ivec2(0), last); \
    hi = clamp(hi, ivec2(0), last); \
    int k = min(findMSB(uint(max(hi.x - lo.x, hi.y - lo.y))) + 1, int(LEVELS) - 1); \
    k = max(k - int(FINE), 0); \
    ivec2 a = lo >> k, b = hi >> k; \
    vec2 r = vec2(PYRAMID_INF, -PYRAMID_INF); \
    for (int y = a.y; y <= b.y; ++y) { \
        for (int x = a.x; x <= b.x; ++x) { \
            vec2 t = NAME##_texel(uint(k), ivec2(x, y)); \
            r = vec2(min(r.x, t.x), max(r.y, t.y)); \
        } \
    } \
    return r; \
}

#endif
