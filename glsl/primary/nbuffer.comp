#version 460
// N-buffers (Decoret 2005) over the layered image (engine/src/primary/nbuffer.rs): one dispatch
// per level. Level 0 is each pixel's (min, max) over its occupied layers; level i combines four
// texels of level i - 1 at offsets 0 and 2^(i-1) in x and y, clamped to the image, so that texel
// p covers the 2^i x 2^i square anchored at p. After the last level, two words hold the bound
// of the whole image (nbuffer_global in common/layers.glsl), gathered with atomics at level 0
// so that no query of the whole image has to read a grid of top-level squares when the levels
// are capped. Layout and encodings: common/layers.glsl. Level 0 also tallies the pixels with
// more occupied subintervals than layers, from the peeling's histogram, when it is bound.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "common/layers.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Layers { uint64_t layers[]; };
layout(std430, set = 0, binding = 1) buffer Levels { uint levels[]; };
layout(std430, set = 0, binding = 2) readonly buffer Histogram { uint histogram[]; };
// The layered image's build counters (STAT_TRUNCATED_PIXELS of primary/raster_common.glsl).
layout(std430, set = 0, binding = 3) buffer Stats { uint stats[]; };

layout(push_constant) uniform NBufferParams {
    uint width;
    uint height;
    uint layers_per_pixel;
    uint level;
    uint half_precision;  // 1: two f16 per texel, rounded outward; 0: two f32
    uint level_count;     // levels stored: the global bound follows them
    uint histogram_words; // per pixel; 0: no histogram bound, no tally
    uint _pad2;
} params;

#define STAT_TRUNCATED_PIXELS 7

#define INF uintBitsToFloat(0x7f800000u)

vec2 load(uint level, uint p) {
    uint pixels = params.width * params.height;
    if (params.half_precision != 0u) return nbuffer_decode_f16(levels[level * pixels + p]);
    uint i = 2u * (level * pixels + p);
    return vec2(uintBitsToFloat(levels[i]), uintBitsToFloat(levels[i + 1u]));
}

void store(uint level, uint p, vec2 v) {
    uint pixels = params.width * params.height;
    if (params.half_precision != 0u) {
        levels[level * pixels + p] = nbuffer_encode_f16(v);
    } else {
        uint i = 2u * (level * pixels + p);
        levels[i] = floatBitsToUint(v.x);
        levels[i + 1u] = floatBitsToUint(v.y);
    }
}

void main() {
    uvec2 pix = gl_GlobalInvocationID.xy;
    if (pix.x >= params.width || pix.y >= params.height) return;
    uint p = pix.y * params.width + pix.x;
    vec2 v = vec2(INF, -INF);
    if (params.level == 0u) {
        for (uint k = 0u; k < params.layers_per_pixel; ++k) {
            uint64_t t = layers[p * params.layers_per_pixel + k];
            if (layer_is_empty(t)) continue;
            float d = layer_depth(t);
            v = vec2(min(v.x, d), max(v.y, d));
        }
        if (v.x <= v.y) {
            uint g = nbuffer_global_index(params.level_count, params.width * params.height, params.half_precision != 0u);
            atomicMin(levels[g], floatBitsToUint(v.x));
            atomicMin(levels[g + 1u], ~floatBitsToUint(v.y));
        }
        if (params.histogram_words != 0u) {
            uint occupied = 0u;
            for (uint w = 0u; w < params.histogram_words; ++w) occupied += uint(bitCount(histogram[p * params.histogram_words + w]));
            if (occupied > params.layers_per_pixel) atomicAdd(stats[STAT_TRUNCATED_PIXELS], 1u);
        }
    } else {
        uint o = 1u << (params.level - 1u);
        uint x1 = min(pix.x + o, params.width - 1u);
        uint y1 = min(pix.y + o, params.height - 1u);
        uint prev = params.level - 1u;
        vec2 a = load(prev, p);
        vec2 b = load(prev, pix.y * params.width + x1);
        vec2 c = load(prev, y1 * params.width + pix.x);
        vec2 d = load(prev, y1 * params.width + x1);
        v = vec2(min(min(a.x, b.x), min(c.x, d.x)), max(max(a.y, b.y), max(c.y, d.y)));
    }
    store(params.level, p, v);
}
