// The layered image as every pass after the primary stage reads it (engine/src/primary/).
//
// Layer texels: per pixel `layers` consecutive 64-bit words, nearest first, (depth bits << 32 |
// triangle id), LAYER_EMPTY (all ones) for "no surface". Depth is the linear view-axis depth
// (f32, always positive); the triangle id indexes the scene's BVH-ordered triangle arrays. The
// empty texels of a pixel are always its last ones. In a cluster image the triangle id of a
// specular surface's texel (mirror, refractor) carries SPECULAR_TAG, so that the secondary
// rays' test knows a texel's kind without reading its material.
//
// N-buffers: `levels` full-resolution levels; texel p of level i holds the (min, max) layer depth
// over the 2^i x 2^i square whose top-left pixel is p (clamped to the image). An empty window holds
// (+inf, -inf). Stored level after level, each width x height texels, as either two f32 (8 bytes,
// exact) or two f16 in one uint (4 bytes, min rounded down and max rounded up, so a bound stays a
// bound).
#ifndef DOFRAY_LAYERS_GLSL
#define DOFRAY_LAYERS_GLSL

#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#define LAYER_EMPTY 0xfffffffffffffffful
#define MAX_LAYERS 16
#define SPECULAR_TAG 0x80000000u

// Texel I of a layered image bound as an rg32ui texel buffer IMAGE (a macro: GLSL does not pass
// a format-qualified image to a function). The passes read layers as texel buffers: imageLoad
// gathers the lanes' texels at once where a storage buffer's load loops over the lanes, on
// lavapipe.
#define LAYER_TEXEL(IMAGE, I) packUint2x32(imageLoad(IMAGE, int(I)).xy)

bool layer_is_empty(uint64_t t) { return t == LAYER_EMPTY; }
float layer_depth(uint64_t t) { return uintBitsToFloat(uint(t >> 32)); }
uint layer_triangle(uint64_t t) { return uint(t & 0x7ffffffful); }
bool layer_is_specular(uint64_t t) { return (uint(t) & SPECULAR_TAG) != 0u; }

// The half nearest to x on the side of -inf (down) or +inf (up): whatever rounding mode
// packHalf2x16 uses, step one half-ULP when it rounded the wrong way.
uint half_round(float x, bool up) {
    uint h = packHalf2x16(vec2(x, 0.0)) & 0xffffu;
    float back = unpackHalf2x16(h).x;
    bool wrong = up ? back < x : back > x;
    if (!wrong) return h;
    bool negative = (h & 0x8000u) != 0u;
    // Moving away from zero increments the magnitude, towards zero decrements it; -0 and +0
    // step to the smallest subnormal of the needed sign.
    bool away = up != negative;
    if ((h & 0x7fffu) == 0u) return away ? (up ? 0x0001u : 0x8001u) : h;
    return away ? h + 1u : h - 1u;
}

uint nbuffer_encode_f16(vec2 min_max) {
    return half_round(min_max.x, false) | (half_round(min_max.y, true) << 16);
}

vec2 nbuffer_decode_f16(uint v) { return unpackHalf2x16(v); }

// The N-buffer's global bound: two words after `level_count` levels of `pixels` texels, the
// min depth's bits and the complement of the max depth's bits (both gathered with atomicMin
// from 0xffffffff; depths are non-negative, so their bits order as the depths do).
uint nbuffer_global_index(uint level_count, uint pixels, bool half_precision) {
    return level_count * pixels * (half_precision ? 1u : 2u);
}

vec2 nbuffer_global_decode(uint min_bits, uint not_max_bits) {
    if (min_bits == 0xffffffffu) return vec2(uintBitsToFloat(0x7f800000u), -uintBitsToFloat(0x7f800000u));
    return vec2(uintBitsToFloat(min_bits), uintBitsToFloat(~not_max_bits));
}

#endif
