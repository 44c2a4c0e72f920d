#version 460
// Pass `secondary/mark`: one extra pass of the primary rays (the paper's section 3.4) that marks,
// for every output pixel, the clusters its lens rays' specular hits belong to. A pixel near a
// cluster border reaches several. Recorded by engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "secondary/cluster_trace.glsl"

void main() {
    bound_tile();
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) return;
    uint index = pixel.y * scene.image.x + pixel.x;
    uvec2 bits = uvec2(0u);
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        vec3 o, d, w;
        uint owner;
        if (specular_ray(trace_primary_sample(pixel, s), o, d, w, owner)) {
            if (owner < 64u) {
                bits[owner >> 5] |= 1u << (owner & 31u);
            } else {
                atomicAdd(sstats[5], 1u);
            }
        }
    }
    // Count each pixel once per cluster, when its bit is first set (marks persist over the
    // submissions of a frame): the host sizes each cluster's submissions by its marked pixels.
    uvec2 fresh = bits & ~uvec2(marks[2u * index], marks[2u * index + 1u]);
    marks[2u * index] |= bits.x;
    marks[2u * index + 1u] |= bits.y;
    for (uint w = 0u; w < 2u; ++w) {
        while (fresh[w] != 0u) {
            uint b = uint(findLSB(fresh[w]));
            fresh[w] &= fresh[w] - 1u;
            atomicAdd(sstats[STAT_MARKED + 32u * w + b], 1u);
        }
    }
}
