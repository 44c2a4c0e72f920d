#version 460
// Pass `secondary/classify_update` (engine/src/secondary/classify.rs), one invocation per
// cluster: the update step of Lloyd's k-means. A cluster's centre (and, for POLY_NONE, its
// direction) becomes the mean of its members, from integer sums, so the result does not depend
// on the order of the atomics; an empty cluster keeps its previous centre. The sums are then
// cleared for the next assignment, and convergence is noted when the last one changed nothing.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint c = gl_LocalInvocationIndex;
    if (c < work.planned) {
        uint n = work.acc[c].count;
        if (n > 0u) {
            vec3 p, d;
            for (uint a = 0u; a < 3u; ++a) {
                p[a] = from_fixed_mean(work.acc[c].sum[a], n, a);
                d[a] = from_fixed_mean(work.acc[c].sum[a + 3u], n, a + 3u);
            }
            clusters[c].center = vec4(p, 0.0);
            clusters[c].mean_dir = vec4(d, 0.0);
        }
        work.acc[c].count = 0u;
        for (uint a = 0u; a < FEATURES; ++a) work.acc[c].sum[a] = 0ul;
    }
    if (c == 0u) {
        if (work.converged == 0u) {
            work.iterations += 1u;
            if (work.changes == 0u) work.converged = 1u;
        }
        work.changes = 0u;
    }
}
