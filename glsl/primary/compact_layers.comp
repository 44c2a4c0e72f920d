#version 460
// Bucket peeling, after pass 2 (engine/src/primary/peel.rs): compacts each pixel's layer texels
// so that its occupied ones come first, nearest first, and tallies the layer statistics (texels
// written, covered pixels, pixels with more occupied subintervals than layers). The buckets of
// peel_buckets.comp are occupied in order whenever both passes rasterize the same fragments, so
// the compaction normally moves nothing; it makes the layout of common/layers.glsl hold whatever
// the passes did.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "primary/raster_common.glsl"
#include "common/layers.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 1) readonly buffer Histogram { uint histogram[]; };
layout(std430, set = 0, binding = 2) buffer Layers { uint64_t layers[]; };
layout(std430, set = 0, binding = 3) buffer Stats { uint stats[]; };

shared uint s_stat[3];

void main() {
    uint lid = gl_LocalInvocationID.x;
    if (lid < 3u) s_stat[lid] = 0u;
    barrier();
    // A 2D dispatch (one row of the image per workgroup row), so that any image size fits the
    // workgroup-count limits.
    uvec2 pix = gl_GlobalInvocationID.xy;
    uint p = pix.y * raster.size.x + pix.x;
    if (pix.x < raster.size.x && pix.y < raster.size.y) {
        uint k = raster.caps.w;
        uint base = p * k;
        uint written = 0u;
        for (uint i = 0u; i < k; ++i) {
            uint64_t t = layers[base + i];
            if (layer_is_empty(t)) continue;
            if (written != i) {
                layers[base + written] = t;
                layers[base + i] = LAYER_EMPTY;
            }
            written += 1u;
        }
        uint occupied = 0u;
        for (uint w = 0u; w < raster.peel.y; ++w) occupied += uint(bitCount(histogram[p * raster.peel.y + w]));
        if (written != 0u) atomicAdd(s_stat[0], written);
        if (written != 0u) atomicAdd(s_stat[1], 1u);
        if (occupied > k) atomicAdd(s_stat[2], 1u);
    }
    barrier();
    if (lid == 0u) {
        if (s_stat[0] != 0u) atomicAdd(stats[STAT_LAYERS], s_stat[0]);
        if (s_stat[1] != 0u) atomicAdd(stats[STAT_COVERED_PIXELS], s_stat[1]);
        if (s_stat[2] != 0u) atomicAdd(stats[STAT_TRUNCATED_PIXELS], s_stat[2]);
    }
}
