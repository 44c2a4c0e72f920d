// The layered image as every pass after the primary stage reads it (engine/src/primary/).
//
// Layer texels: per pixel `layers` consecutive 64-bit words, nearest first, (depth bits << 32 |
// tag << 31 | extent << 25 | triangle id), LAYER_EMPTY (all ones) for "no surface". Depth is the linear view-axis depth
// (f32, always positive); the triangle id indexes the scene's BVH-ordered triangle arrays. The
// empty texels of a pixel are always its last ones. In a cluster image the triangle id of a
// specular surface's texel (mirror, refractor) carries SPECULAR_TAG, so that the secondary
// rays' test knows a texel's kind without reading its material, and every texel of a layered
// image peeled with conservative ranges its extent (EXTENT_SHIFT: a bound on how far its
// triangle's depth strays from the texel's over its pixel grown by a pixel on each side, as a
// power of two of the depth), so that a test can pass over a texel whose triangle cannot be
// where the ray is without reading the triangle. 0 there: no bound known.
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
// The triangle id's bits (MAX_TRIANGLES in engine/src/scene/mesh.rs is below 2^25), then six
// bits of extent.
#define TRIANGLE_MASK 0x01ffffffu
#define EXTENT_SHIFT 25u

// Texel I of a layered image bound as an rg32ui texel buffer IMAGE (a macro: GLSL does not pass
// a format-qualified image to a function). The passes read layers as texel buffers: imageLoad
// gathers the lanes' texels at once where a storage buffer's load loops over the lanes, on
// lavapipe.
#define LAYER_TEXEL(IMAGE, I) packUint2x32(imageLoad(IMAGE, int(I)).xy)

bool layer_is_empty(uint64_t t) { return t == LAYER_EMPTY; }
float layer_depth(uint64_t t) { return uintBitsToFloat(uint(t >> 32)); }
uint layer_triangle(uint64_t t) { return uint(t) & TRIANGLE_MASK; }
bool layer_is_specular(uint64_t t) { return (uint(t) & SPECULAR_TAG) != 0u; }

// The extent field of a texel whose triangle's depth over the pixel (grown by one pixel on each
// side) stays within [depth (1 - rel), depth (1 + rel)]: f with 2^(8 - f) >= rel, in 1 to 63
// (past the range, 1: no bound to speak of).
uint layer_extent_field(float rel) {
    if (!(rel < 64.0)) return 1u;
    // ceil(log2(rel)) from the bits of a positive normal float: its exponent, one more where
    // its mantissa is not zero.
    uint b = floatBitsToUint(max(rel, 1e-30));
    int c = int(b >> 23) - 127 + ((b & 0x7fffffu) != 0u ? 1 : 0);
    return uint(clamp(8 - c, 1, 63));
}

// The depth range a texel's triangle can have where a ray crossing its pixel meets it (the
// extent above): the whole line where the texel holds no bound.
vec2 layer_depth_range(uint64_t t) {
    float d = layer_depth(t);
    uint f = (uint(t) >> EXTENT_SHIFT) & 63u;
    if (f == 0u) return vec2(-uintBitsToFloat(0x7f800000u), uintBitsToFloat(0x7f800000u));
    float rel = uintBitsToFloat((135u - f) << 23);  // 2^(8 - f)
    return vec2(d - d * rel, d + d * rel);
}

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
