#version 460
// Pass `secondary/classify_assign` (engine/src/secondary/classify.rs): the assignment step of
// Lloyd's k-means, by the membership rule that the tracing passes use (`assign_cluster` in
// common/clusters.glsl), and the fixed-point sums of each cluster's members. MODE_ITERATE is
// skipped once an earlier pass changed nothing (the centres are then a fixed point);
// MODE_FINAL, after the last update, always runs and also gathers the members' kinds.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint i = point_index();
    if (i >= params.point_count) return;
    if (params.mode == MODE_ITERATE && work.converged != 0u) return;
    SpecularPixel r = points[i];
    if ((r.state & STATE_VALID) == 0u) return;
    uint c = assign_cluster(r.position, r.direction);
    if (c == NO_CLUSTER) return;
    if (c != state_cluster(r.state)) {
        atomicAdd(work.changes, 1u);
        points[i].state = state_with_cluster(r.state, c);
    }
    atomicAdd(work.acc[c].count, 1u);
    FixedFrame frame = fixed_frame();
    for (uint a = 0u; a < FEATURES; ++a) ADD_FIXED(work.acc[c].sum[a], to_fixed(frame, r, a));
    if (params.mode == MODE_FINAL) atomicOr(work.acc[c].kinds, r.state & STATE_KIND_MASK);
}
