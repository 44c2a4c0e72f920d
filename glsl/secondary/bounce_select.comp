#version 460
// Pass `secondary/bounce_select`: the rays of a later bounce (engine/src/secondary/bounces.rs)
// that the bounce's classification gave to cluster `params.cluster` (or to a cluster of the
// batch's group, batch_serves), listed for
// secondary/bounce_trace.comp so that its lanes all trace rays of the cluster: [0] their
// count, then their indices in the bounce's queue. One invocation per ray of the queue,
// `params.marked_end` of them, from their origins and clusters (`bounce_points`). The list's
// order varies from run to run; what a ray adds does not depend on its place in it.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

void main() {
    // Rows of 64-wide groups (Recorder::dispatch_linear): a queue can need more groups than
    // one row allows.
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x + gl_GlobalInvocationID.x;
    if (i >= params.marked_end) return;
    if (!batch_serves(floatBitsToUint(bounce_points[i].w))) return;
    uint k = atomicAdd(marked_pixels[0], 1u);
    marked_pixels[1u + k] = i;
}
