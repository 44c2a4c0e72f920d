#version 460
// Pass `secondary/marked_pixels`: the list of the pixels that the primary trace marked for
// cluster `params.cluster` (a lens ray of theirs meets a specular surface that the cluster
// owns), or for any cluster of the batch's group (batch_marked), for the cluster's ray batches
// (secondary/spawn.comp and gather.comp), which then run
// on those pixels alone. The order of the list varies from run to run; what a pixel adds does
// not depend on its place in it. Recorded by engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) return;
    uint index = pixel.y * scene.image.x + pixel.x;
    if (batch_marked(index)) {
        uint k;
        RESERVE_OVER_SUBGROUP(marked_pixels[0], 1u, k);
        marked_pixels[1u + k] = index;
    }
}
