#version 460
// Pass `secondary/bounce_resolve`: after a frame's last bounce (engine/src/secondary/
// bounces.rs), each output pixel adds what its later bounces summed in `deep_accum` (64-bit
// fixed point) to its accumulation, before the resolve divides by the sample count: one add a
// pixel, so the image is the same bits from run to run.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

void main() {
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x + gl_GlobalInvocationID.x;
    if (i >= scene.image.x * scene.image.y) return;
    vec3 c = vec3(float(deep_accum[3u * i]), float(deep_accum[3u * i + 1u]), float(deep_accum[3u * i + 2u])) / DEEP_SCALE;
    if (c != vec3(0.0)) accum[i].rgb += c;
}
