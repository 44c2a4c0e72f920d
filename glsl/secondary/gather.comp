#version 460
// Pass `secondary/gather`: the last step of a ray batch of cluster `params.cluster`: each
// marked pixel of the batch adds its samples' secondary radiance (secondary/trace.comp's
// slots) to its accumulation, sample by sample in order, as the samples' own pixel would have:
// every (pixel, sample) is added by exactly one cluster, in cluster order, so the image is
// the same bits however the work is split. A sample's rays of this cluster are summed first
// (both rays of Fresnel glass when the cluster owns both); a sum that is not finite is counted,
// not added. Recorded by engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#define RAY_RESULTS_TEXELS
#include "secondary/cluster_trace.glsl"

void main() {
    uint i = params.marked_begin + gl_GlobalInvocationID.x;
    if (i >= min(params.marked_end, marked_pixels[0])) return;
    uint index = marked_pixels[1u + i];
    vec4 sum = accum[index];
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        vec3 col = vec3(0.0);
        bool owned = false;
        for (uint k = 0u; k < (FRESNEL_PIPELINE ? 2u : 1u); ++k) {
            vec4 v = imageLoad(ray_result_texels, int(ray_slot(i, s, k)));
            if (v.w != 0.0) {
                col += v.xyz;
                owned = true;
            }
        }
        if (!owned) continue;
        if (any(isnan(col)) || any(isinf(col))) {
            sum.a += 1.0;
        } else {
            sum.rgb += col;
        }
    }
    accum[index] = sum;
}
