#version 460
// Pass `secondary/classify_extent` (engine/src/secondary/classify.rs), per specular pixel,
// between the two modes of classify_views: what the virtual viewpoint must hold. With q the
// member's offset from its cluster's mean position, the step back along -forward that puts it
// inside the square frustum, max(|q.right|, |q.up|) / tan(fov / 2) - q.forward; the smallest
// q.forward (the near plane); the smallest cos(d, forward) (the cone of directions). All by
// integer atomics on ordered float bits. Each record's cluster becomes its final table index.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint i = point_index();
    if (i >= params.point_count) return;
    SpecularPixel r = points[i];
    if ((r.state & STATE_VALID) == 0u) return;
    uint c = state_cluster(r.state);
    if (c == NO_CLUSTER || c >= MAX_CLUSTERS) return;
    vec3 q = r.position - work.acc[c].mean.xyz;
    vec3 f = work.acc[c].forward.xyz;
    float qf = dot(q, f);
    float lateral = max(abs(dot(q, work.acc[c].right.xyz)), abs(dot(q, work.acc[c].up.xyz)));
    ATOMIC_MAX_FLOAT(work.acc[c].step_bits, lateral / params.tan_half_fov - qf);
    ATOMIC_MIN_FLOAT(work.acc[c].qf_bits, qf);
    ATOMIC_MIN_FLOAT(work.acc[c].cos_bits, dot(r.direction, f) / length(r.direction));
    ATOMIC_MAX_FLOAT(work.acc[c].qf_max_bits, qf);
    vec3 d = normalize(r.direction);
    vec3 a = -q - d * dot(-q, d), b = f - d * dot(f, d);
    atomicAdd(work.acc[c].converge_ab, int64_t(round(dot(a, b) / scene_diagonal() * CONVERGENCE_UNIT)));
    atomicAdd(work.acc[c].converge_bb, int64_t(round(dot(b, b) * CONVERGENCE_UNIT)));
    points[i].state = state_with_cluster(r.state, work.acc[c].remap);
}
