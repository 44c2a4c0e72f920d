#version 460
// Pass `secondary/classify_init` (engine/src/secondary/classify.rs), one invocation per face:
// the initial k-means centres. Centre j of k is the face's mean position (and, for POLY_NONE,
// mean direction) with the histogram axis coordinate moved to the (j + 1/2) / k quantile of the
// face's pixels along it: deterministic, and spread where the pixels are.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 16, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint f = gl_LocalInvocationIndex;
    if (f >= polyhedron_faces(params.polyhedron)) return;
    uint n = work.faces[f].count;
    uint k = work.faces[f].clusters;
    if (k == 0u || n == 0u) return;
    vec3 pos, dir;
    for (uint a = 0u; a < 3u; ++a) {
        pos[a] = from_fixed_mean(work.faces[f].sum[a], n, a);
        dir[a] = from_fixed_mean(work.faces[f].sum[a + 3u], n, a + 3u);
    }
    uint axis = work.faces[f].axis;
    float lo = work.faces[f].lo, hi = work.faces[f].hi;
    for (uint j = 0u; j < k; ++j) {
        // Rank of the quantile, in pixels.
        float rank = float(2u * j + 1u) * float(n) / float(2u * k);
        uint cum = 0u;
        uint b = 0u;
        for (; b < HIST_BINS - 1u; ++b) {
            uint h = work.faces[f].hist[b];
            if (float(cum + h) > rank) break;
            cum += h;
        }
        float h = float(max(work.faces[f].hist[b], 1u));
        float frac = clamp((rank - float(cum)) / h, 0.0, 1.0);
        float x = lo + (float(b) + frac) * ((hi - lo) / float(HIST_BINS));
        vec3 p = pos, d = dir;
        if (axis < 3u) p[axis] = x; else d[axis - 3u] = x;
        uint c = work.faces[f].first + j;
        clusters[c].eye = vec4(0.0);
        clusters[c].forward = vec4(0.0);
        clusters[c].right = vec4(0.0);
        clusters[c].up = vec4(0.0);
        clusters[c].center = vec4(p, 0.0);
        clusters[c].mean_dir = vec4(d, 0.0);
        clusters[c].info = uvec4(f, 0u, 0u, 0u);
    }
}
