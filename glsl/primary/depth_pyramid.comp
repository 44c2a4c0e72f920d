#version 460
// Pass `primary/depth_pyramid` (engine/src/primary/pyramid.rs): a min/max depth pyramid over a
// layered image, one dispatch per level, the depth bounds of the secondary stage's cluster
// images and, by default, of the camera's (or N-buffers, primary/nbuffer.comp). Level 0 holds
// each pixel's conservative depth range (the range of every kept fragment's triangle over the
// pixel grown by a pixel on each side, gathered by the peeling's pass 2), so that a ray whose
// depth span at a pixel misses it can meet none of the pixel's layers there, by the exact test
// or the depth rule; level k holds the range of the 2^k x 2^k block of level 0 that its texel
// covers. The top level is one texel: the bound of the whole image. Layout and encoding:
// common/pyramid.glsl.
//
// The camera's pyramid is paired too, with the gap split (GAP_MERGE; common/pyramid.glsl): its
// levels above 0 merge by the widest gap, and level 1's dispatch turns level 0 into f16.
//
// A cluster image's pyramid is paired (PAIRED; common/pyramid.glsl): its level 0 is what the
// peeling gathered (peel_common.glsl's PEEL_PAIRED), which is only emptied where a pixel holds
// no layer; level 1 pairs up the f32 ranges of 2 x 2 pixels, the levels above the pairs of the
// level below. Level 1's dispatch does level 0's work for its four pixels too (FOLD_LEVEL_ZERO:
// a quarter of the invocations, and on lavapipe an invocation has a fixed cost); level 0 has a
// dispatch of its own only where it is the only level.
//
// Level 0 (of a paired pyramid, level 1's dispatch) also tallies the pixels with more occupied
// subintervals than layers, from the peeling's histogram (the peeling's pass 2 counts the texels
// and covered pixels), where the host asks for it (`histogram_words` above 0).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "common/subgroup.glsl"
#include "common/layers.glsl"
#include "common/pyramid.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// What the pass reads is bound as texel buffers (imageLoad gathers the lanes' words at once
// where a storage buffer's load loops over the lanes, on lavapipe), the pyramid too: its words
// are written through `pyramid` and read, a level below the one written, through
// `pyramid_words`, a view of the same buffer.
layout(set = 0, binding = 0, rg32ui) uniform readonly uimageBuffer layer_texels;
layout(std430, set = 0, binding = 1) writeonly buffer Pyramid { uint pyramid[]; };
// Per pixel: smallest depth bits, ~largest depth bits of its conservative range (peel_fragment.glsl).
layout(set = 0, binding = 2, r32ui) uniform readonly uimageBuffer texel_range;
layout(set = 0, binding = 3, r32ui) uniform readonly uimageBuffer histogram;
layout(set = 0, binding = 5, r32ui) uniform readonly uimageBuffer pyramid_words;
// The same, four words at a time: a paired level 0's pixel (its ranges' four words) is one read.
layout(set = 0, binding = 6, rgba32ui) uniform readonly uimageBuffer pyramid_quads;

// The layered image's build counters (STAT_TRUNCATED_PIXELS of primary/raster_common.glsl).
layout(std430, set = 0, binding = 4) buffer Stats { uint stats[]; };

layout(push_constant) uniform PyramidParams {
    uint width;
    uint height;
    uint layers_per_pixel;
    uint level;
    uint level_count;
    uint histogram_words;  // per pixel, 0: no tally
} params;

#define STAT_TRUNCATED_PIXELS 7

uint word(uint i) { return imageLoad(pyramid_words, int(i)).x; }
bool pixel_is_empty(uint p) { return layer_is_empty(LAYER_TEXEL(layer_texels, p * params.layers_per_pixel)); }

// The pipeline for level 0, with the tally of truncated pixels (summed per subgroup, one atomic
// each); the one for the other levels carries neither (but FOLD_LEVEL_ZERO's).
layout(constant_id = 0) const bool LEVEL_ZERO = true;
// The paired layout of a cluster image's pyramid, whose level 0 is in `pyramid` itself.
layout(constant_id = 1) const bool PAIRED = false;
// The pipeline for level 1 of a paired pyramid, which empties and tallies level 0 as it reads it.
layout(constant_id = 2) const bool FOLD_LEVEL_ZERO = false;
// A paired pyramid whose two ranges are the near and far sides of the widest gap (the camera's,
// FLAG_GAP_SPLIT of the peeling): a level above 0 merges its children's eight ranges by the
// same rule (gap_merge), not range by range; level 0 ends as two f16 ranges in the first two
// of its pixel's four words (common/pyramid.glsl).
layout(constant_id = 3) const bool GAP_MERGE = false;

// Whether pixel p has more occupied subintervals than layers (from the build's histogram).
bool pixel_is_truncated(uint p) {
    if (params.histogram_words == 0u) return false;
    uint occupied = 0u;
    for (uint w = 0u; w < params.histogram_words; ++w) occupied += uint(bitCount(imageLoad(histogram, int(p * params.histogram_words + w)).x));
    return occupied > params.layers_per_pixel;
}

// Level 0 of a paired pyramid at pixel p, as its ranges' four words: a pixel without layers
// keeps no non-specular range (as the plain level 0), emptied where the peeling left one.
uvec4 paired_level_zero(uint p) {
    uint at = PAIRED_LEVEL0_WORD(p);
    uvec4 w = imageLoad(pyramid_quads, int(at >> 2));
    if (pixel_is_empty(p) && w.x != ~0u) {
        pyramid[at] = ~0u;
        pyramid[at + 1u] = ~0u;
        w.xy = uvec2(~0u);
    }
    if (GAP_MERGE) {
        // The gap pyramid's walks read level 0 as two f16 ranges in the pixel's first two
        // words (half the read): written over the gather once it is read, by the one
        // invocation that reads this pixel.
        pyramid[at] = nbuffer_encode_f16(gathered_range(w.x, w.y));
        pyramid[at + 1u] = nbuffer_encode_f16(gathered_range(w.z, w.w));
    }
    return w;
}

// Texel i of the level below the one built (at word `base`): its non-specular range, then its
// specular one; of the plain layout, its one range and an empty second.
vec4 child_ranges(uint base, uint i) {
    if (!PAIRED) return vec4(nbuffer_decode_f16(word(base + i)), PYRAMID_INF, -PYRAMID_INF);
    if (FOLD_LEVEL_ZERO) {
        uvec4 w = paired_level_zero(i);
        return vec4(gathered_range(w.x, w.y), gathered_range(w.z, w.w));
    }
    // A texel's two words share a quad (the paired levels start at even words).
    uint at = base + 2u * i;
    uvec4 q = imageLoad(pyramid_quads, int(at >> 2));
    uvec2 pair = (at & 2u) != 0u ? q.zw : q.xy;
    return vec4(nbuffer_decode_f16(pair.x), nbuffer_decode_f16(pair.y));
}

bool range_is_empty(vec2 r) { return !(r.x <= r.y); }

// Two ranges that cover every range of `r`: the near and far sides of the widest gap between
// them, in 1 / depth (what a lens ray's position moves by), or their hull and an empty range
// where they leave no gap.
vec4 gap_merge(vec2 r[8]) {
    vec2 hull = vec2(PYRAMID_INF, -PYRAMID_INF);
    for (uint i = 0u; i < 8u; ++i) hull = vec2(min(hull.x, r[i].x), max(hull.y, r[i].y));
    vec4 merged = vec4(hull, PYRAMID_INF, -PYRAMID_INF);
    float widest = 0.0;
    for (uint i = 0u; i < 8u; ++i) {
        if (range_is_empty(r[i])) continue;
        // A gap can start where range i ends, if no range runs on past that depth.
        float lo = r[i].y, hi = PYRAMID_INF;
        bool covered = false;
        for (uint j = 0u; j < 8u; ++j) {
            if (range_is_empty(r[j])) continue;
            covered = covered || (r[j].x <= lo && r[j].y > lo);
            if (r[j].x > lo) hi = min(hi, r[j].x);
        }
        if (covered || hi == PYRAMID_INF) continue;
        float gap = 1.0 / lo - 1.0 / hi;
        if (gap > widest) {
            widest = gap;
            merged = vec4(hull.x, lo, hi, hull.y);
        }
    }
    return merged;
}

void main() {
    uint truncated = 0u;
    uvec2 pix = gl_GlobalInvocationID.xy;
    uvec2 size = pyramid_level_size(uvec2(params.width, params.height), params.level);
    if (pix.x < size.x && pix.y < size.y) {
        uint p = pix.y * params.width + pix.x;
        if (LEVEL_ZERO && pixel_is_truncated(p)) truncated = 1u;
        if (LEVEL_ZERO && PAIRED) {
            paired_level_zero(p);
        } else if (LEVEL_ZERO) {
            // An untouched range (bits !0, ~!0) reads as (NaN, 0): empty.
            vec2 v = vec2(PYRAMID_INF, -PYRAMID_INF);
            vec2 range = vec2(uintBitsToFloat(imageLoad(texel_range, int(2u * p)).x), uintBitsToFloat(~imageLoad(texel_range, int(2u * p + 1u)).x));
            if (!pixel_is_empty(p) && range.x <= range.y) v = range;
            pyramid[pyramid_level_offset(word, 0u, 0u) + p] = nbuffer_encode_f16(v);
        } else {
            uvec2 below = pyramid_level_size(uvec2(params.width, params.height), params.level - 1u);
            uint base = pyramid_level_offset(word, 0u, params.level - 1u);
            vec4 v = vec4(PYRAMID_INF, -PYRAMID_INF, PYRAMID_INF, -PYRAMID_INF);
            vec2 ranges[8];
            for (uint k = 0u; k < 4u; ++k) {
                uvec2 q = 2u * pix + uvec2(k & 1u, k >> 1);
                vec4 t = v;
                if (q.x < below.x && q.y < below.y) {
                    if (FOLD_LEVEL_ZERO && pixel_is_truncated(q.y * params.width + q.x)) truncated += 1u;
                    t = child_ranges(base, q.y * below.x + q.x);
                }
                ranges[2u * k] = t.xy;
                ranges[2u * k + 1u] = t.zw;
            }
            if (GAP_MERGE) {
                v = gap_merge(ranges);
            } else {
                for (uint k = 0u; k < 4u; ++k) {
                    vec2 a = ranges[2u * k], b = ranges[2u * k + 1u];
                    v = vec4(min(v.x, a.x), max(v.y, a.y), min(v.z, b.x), max(v.w, b.y));
                }
            }
            uint i = pix.y * size.x + pix.x;
            uint at = pyramid_level_offset(word, 0u, params.level);
            if (PAIRED) {
                pyramid[at + 2u * i] = nbuffer_encode_f16(v.xy);
                pyramid[at + 2u * i + 1u] = nbuffer_encode_f16(v.zw);
            } else {
                pyramid[at + i] = nbuffer_encode_f16(v.xy);
            }
        }
    }
    if (LEVEL_ZERO || FOLD_LEVEL_ZERO) ADD_OVER_SUBGROUP(stats[STAT_TRUNCATED_PIXELS], truncated);
}
