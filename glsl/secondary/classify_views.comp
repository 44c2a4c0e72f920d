#version 460
// Pass `secondary/classify_views` (engine/src/secondary/classify.rs): the virtual viewpoint of
// each cluster (the paper's section 3.3), in two modes around classify_extent.
//
// MODE_BASIS (64 invocations, one per cluster): from the final members' fixed-point sums, the
// mean position and the view direction (the normalised mean specular direction) with a
// deterministic right/up basis (right = forward x up, as the camera's); and the index of each
// non-empty cluster in the final table (empty ones are dropped; as no member chose them,
// dropping them changes no member's nearest centre).
//
// MODE_EYE (one invocation): from the members' extents, the step back along -forward that puts
// every member inside the square frustum of the given field of view, the eye, the near plane at
// the nearest member, the cone of member directions; written, compacted, into the table.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

#define MODE_BASIS 0u
#define MODE_EYE 1u

void basis() {
    uint c = gl_LocalInvocationIndex;
    if (c < work.planned && work.acc[c].count > 0u) {
        uint n = work.acc[c].count;
        vec3 p;
        for (uint a = 0u; a < 3u; ++a) p[a] = from_fixed_mean(work.acc[c].sum[a], n, a);
        vec3 s = vec3(float(int64_t(work.acc[c].sum[3])), float(int64_t(work.acc[c].sum[4])), float(int64_t(work.acc[c].sum[5])));
        // Opposite directions in one cluster (POLY_NONE only) may cancel: fall back to the
        // face's normal.
        vec3 f = dot(s, s) > 0.0 ? normalize(s) : polyhedron_normal(clusters[c].info.x, cluster_header.polyhedron);
        vec3 hint = abs(f.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
        vec3 r = normalize(cross(f, hint));
        vec3 u = cross(r, f);
        work.acc[c].mean = vec4(p, 0.0);
        work.acc[c].forward = vec4(f, 0.0);
        work.acc[c].right = vec4(r, 0.0);
        work.acc[c].up = vec4(u, 0.0);
        work.acc[c].step_bits = 0u;
        work.acc[c].qf_bits = 0u;
        work.acc[c].cos_bits = 0u;
    }
    if (c == 0u) {
        uint next = 0u;
        for (uint k = 0u; k < work.planned; ++k) {
            work.acc[k].remap = work.acc[k].count > 0u ? next : NO_CLUSTER;
            if (work.acc[k].count > 0u) ++next;
        }
    }
}

void eye() {
    if (gl_LocalInvocationIndex != 0u) return;
    // A floor on the step back and the near plane: a cluster of one pixel has no extent.
    float diagonal = scene_diagonal();
    float eps = max(1e-5 * diagonal, 1e-7);
    uint next = 0u;
    // In index order, each cluster written at its index or below: never over one not yet read.
    for (uint c = 0u; c < work.planned; ++c) {
        uint n = work.acc[c].count;
        if (n == 0u) continue;
        Cluster old = clusters[c];
        vec3 mean = work.acc[c].mean.xyz, f = work.acc[c].forward.xyz;
        float qf = min_float(work.acc[c].qf_bits);
        float s = max(max(max_float(work.acc[c].step_bits), eps - qf), eps);
        float tan_half = params.tan_half_fov;
        // Further back where the members' rays converge: there, a ray runs along the view ray
        // through its own member, and walks few pixels of the image. The frustum narrows to
        // hold the members as it did at s.
        float bb = float(work.acc[c].converge_bb);
        if (bb > 1e-6 * CONVERGENCE_UNIT * float(n)) {
            float k = float(work.acc[c].converge_ab) * diagonal / bb;
            k = min(k, s + 4.0 * diagonal);
            if (k > s) {
                float qmax = max_float(work.acc[c].qf_max_bits);
                tan_half *= (s + qmax) / (k + qmax);
                s = k;
            }
        }
        // A hair further back, so that rounding in eye = mean - s f cannot put a member outside.
        s = s * (1.0 + 1e-4) + eps;
        Cluster k;
        // The near plane at the nearest member, rounded down by 1e-4 of its depth so that the
        // member itself is never clipped.
        k.eye = vec4(mean - s * f, max((s + qf) * (1.0 - 1e-4), 0.5 * eps));
        k.forward = vec4(f, tan_half);
        k.right = vec4(work.acc[c].right.xyz, clamp(min_float(work.acc[c].cos_bits), -1.0, 1.0));
        k.up = vec4(work.acc[c].up.xyz, 0.0);
        k.center = vec4(old.center.xyz, float(n));
        k.mean_dir = vec4(old.mean_dir.xyz, 0.0);
        k.info = uvec4(old.info.x, work.acc[c].kinds, 0u, 0u);
        clusters[next] = k;
        ++next;
    }
    cluster_header.count = next;
    // The clusters kept are still in face order: face f's begin after those of the faces
    // before it.
    for (uint f = 0u; f < 16u; ++f) {
        uint before = 0u;
        for (uint i = 0u; i < next; ++i) {
            if (clusters[i].info.x < f) ++before;
        }
        face_first[f] = before;
    }
}

void main() {
    if (params.mode == MODE_BASIS) basis(); else eye();
}
