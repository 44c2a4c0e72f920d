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
// A cluster image's pyramid (`LayerSettings::paired_pyramid`) is paired: each texel holds two
// ranges, that of the non-specular texels and that of the specular ones (mirror and water
// surfaces; without `LayerSettings::split_specular` the first holds theirs too), so that a
// block can hold what a ray meets only if the ray's depth span meets one of them: the gap
// between a mirror or water surface and what lies beyond it is skipped too, and one read a
// step fetches both. Its level 0 is what the peeling gathered, exact: per pixel four words at
// PYRAMID_HEADER + 4 p, (smallest depth bits, ~largest depth bits) of the non-specular texels,
// then of the specular ones (f32; all ones where nothing was gathered: read as empty); level
// k >= 1 at the header's offset, two words a texel, each two f16 as above (non-specular, then
// specular).
//
// The camera's pyramid (`LayerSettings::gap_split`, `LayeredSettings::gap_pyramid`) has the
// paired layout with another pair: the near and far sides of the widest depth gap under the
// texel. The peeling splits each pixel's kept layers at the widest gap between their occupied
// subintervals; a level above merges its children's eight ranges into the two sides of the
// widest gap among them, in 1 / depth (primary/depth_pyramid.comp's gap_merge). A lens ray
// whose depth span falls between a thin post and the wall behind it meets neither side and
// skips the block. Level 0 ends as two f16 ranges in the first two of each pixel's four words
// (the pass writes them over the gather once it has read it).
#ifndef DOFRAY_PYRAMID_GLSL
#define DOFRAY_PYRAMID_GLSL

#define PYRAMID_HEADER 16u
#define PYRAMID_INF uintBitsToFloat(0x7f800000u)

uvec2 pyramid_level_size(uvec2 size, uint level) {
    uvec2 d = uvec2(1u << level) - 1u;
    return (size + d) >> level;
}

// The word offset of level `level` of the pyramid whose header is at word `header`, its word i
// read by READ(i) (a macro: GLSL cannot pass a buffer to a function).
#define pyramid_level_offset(READ, header, level) READ((header) + (level))

// The same for a square pyramid of `size` x `size`, size a power of two, without reading the
// header: level k of (size >> k)^2 texels follows 16 header words and the levels before it,
// sum over j < k of (size >> j)^2 = 4 (size^2 - (size >> k)^2) / 3 words. A walk reads a
// texel a step, and on CPU devices the header read before it is a second dependent gather.
#define pyramid_pow2_level_offset(header, size, level) \
    ((header) + PYRAMID_HEADER + (4u * (uint(size) * uint(size) - (uint(size) >> (level)) * (uint(size) >> (level)))) / 3u)

// The paired layout: the first word of pixel p's ranges at level 0, and for a square pyramid of
// `size` x `size`, size a power of two, the word offset of level k >= 1 without reading the
// header: 4 size^2 words of level 0 after the header, then two words a texel of the levels
// between, 2 (4 (size^2 - (size >> k)^2) / 3 - size^2) words.
#define PAIRED_LEVEL0_WORD(p) (PYRAMID_HEADER + 4u * (p))
#define paired_pow2_level_offset(size, level) \
    (PYRAMID_HEADER + 2u * uint(size) * uint(size) + (8u * (uint(size) * uint(size) - (uint(size) >> (level)) * (uint(size) >> (level)))) / 3u)

// A range gathered as (smallest bits, ~largest bits) of non-negative f32 depths by atomicMin
// from all ones: (+inf, -inf) where nothing was gathered.
vec2 gathered_range(uint lo_bits, uint not_hi_bits) {
    vec2 r = vec2(uintBitsToFloat(lo_bits), uintBitsToFloat(~not_hi_bits));
    return r.x <= r.y ? r : vec2(PYRAMID_INF, -PYRAMID_INF);
}

// Defines vec2 NAME(ivec2 lo, ivec2 hi): the range over the pixel rectangle [lo, hi] of a
// WIDTH x HEIGHT image's pyramid of LEVELS levels, the union of TEXEL(uint k, ivec2 q) (a
// texel's (min, max)) over the texels of level k that cover it: at the level where the
// rectangle spans two blocks at most (hi - lo < 2^k), lowered by FINE, so that it reads up to
// (2^(FINE+1))^2 texels for a tighter cover (FINE 0: four reads, for a query per ray; 2: up to
// 64, for a query shared by a tile's rays).
#define DEFINE_PYRAMID_RECT(NAME, TEXEL, WIDTH, HEIGHT, LEVELS, FINE) \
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
            vec2 t = TEXEL(uint(k), ivec2(x, y)); \
            r = vec2(min(r.x, t.x), max(r.y, t.y)); \
        } \
    } \
    return r; \
}

// Defines the queries of a pyramid whose word i is READ(i), its header at word HEADER, over a
// WIDTH x HEIGHT image of LEVELS levels (GLSL cannot pass a buffer to a function, so each
// pyramid gets its own; READ is a function or a function-like macro); SQUARE_POW2 (a constant
// expression) says that the image is square with a power-of-two side, so that the level
// offsets are computed, not read:
//   vec2 NAME_texel(uint k, ivec2 q): texel q of level k, as (min, max);
//   vec2 NAME(ivec2 lo, ivec2 hi): DEFINE_PYRAMID_RECT's range over [lo, hi] with FINE.
// TALLY is a statement run at each texel read (a counter).
#define DEFINE_PYRAMID_BOUNDS(NAME, READ, HEADER, WIDTH, HEIGHT, LEVELS, FINE, TALLY, SQUARE_POW2) \
vec2 NAME##_texel(uint k, ivec2 q) { \
    TALLY; \
    uint w = (uint(WIDTH) + (1u << k) - 1u) >> k; \
    uint offset = (SQUARE_POW2) ? pyramid_pow2_level_offset(HEADER, WIDTH, k) : pyramid_level_offset(READ, HEADER, k); \
    return nbuffer_decode_f16(READ(offset + uint(q.y) * w + uint(q.x))); \
} \
DEFINE_PYRAMID_RECT(NAME, NAME##_texel, WIDTH, HEIGHT, LEVELS, FINE)

#endif
