#version 460
// Pass `secondary/classify_plan` (engine/src/secondary/classify.rs), one invocation: how many
// k-means clusters each polyhedron face gets, and the axis of its initial centres. With N valid
// specular pixels and a target of T clusters in all, a face with n pixels gets
// clamp(round(n T / N), 1, max_per_face) clusters (none if empty, never more than n), so that
// clusters come out of similar sizes (the paper: 1 to 3 a face). POLY_NONE: one "face", T
// clusters. Writes the table's header (count = clusters planned) and, per face, the feature
// coordinate of largest extent, along which classify_histogram bins the face's pixels.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 1, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint poly = params.polyhedron;
    uint faces = polyhedron_faces(poly);
    uint n_all = work.valid;
    vec3 lo = vec3(min_float(work.gmin_bits[0]), min_float(work.gmin_bits[1]), min_float(work.gmin_bits[2]));
    vec3 hi = vec3(max_float(work.gmax_bits[0]), max_float(work.gmax_bits[1]), max_float(work.gmax_bits[2]));
    // POLY_NONE's position scale: the diagonal of the specular pixels' bounds (a floor many
    // times larger than the mirror would otherwise drown the directions).
    float floor_scale = max(1e-3 * scene_diagonal(), 1e-6);
    float scale = n_all > 0u ? length(hi - lo) : 0.0;
    if (!(scale >= floor_scale)) scale = floor_scale;
    float dir_scale = sqrt(max(params.dir_weight, 0.0)) * scale;
    uint first = 0u;
    for (uint f = 0u; f < faces; ++f) {
        uint n = work.faces[f].count;
        uint k = 0u;
        if (n > 0u) {
            if (poly == POLY_NONE) {
                k = params.target_clusters;
            } else {
                uint64_t num = 2ul * uint64_t(n) * uint64_t(params.target_clusters) + uint64_t(n_all);
                k = uint(num / (2ul * uint64_t(n_all)));
                k = clamp(k, 1u, max(params.max_per_face, 1u));
            }
            k = min(min(k, n), MAX_CLUSTERS - first);
        }
        work.faces[f].clusters = k;
        work.faces[f].first = first;
        face_first[f] = first;
        first += k;
        uint axes = poly == POLY_NONE ? FEATURES : 3u;
        uint axis = 0u;
        float best = -1.0;
        for (uint a = 0u; a < axes; ++a) {
            float e = (max_float(work.faces[f].max_bits[a]) - min_float(work.faces[f].min_bits[a])) * (a < 3u ? 1.0 : dir_scale);
            if (e > best) {
                best = e;
                axis = a;
            }
        }
        work.faces[f].axis = axis;
        work.faces[f].lo = min_float(work.faces[f].min_bits[axis]);
        work.faces[f].hi = max_float(work.faces[f].max_bits[axis]);
    }
    work.planned = first;
    for (uint f = faces; f < 16u; ++f) face_first[f] = first;
    cluster_header.count = first;
    cluster_header.polyhedron = poly;
    cluster_header.scene_scale = scale;
    cluster_header.dir_weight = params.dir_weight;
}
