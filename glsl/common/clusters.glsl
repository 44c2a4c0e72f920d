// Clusters of specular pixels (the paper's section 3.2) as every secondary-stage pass reads them.
// Host mirror: engine/src/secondary/mod.rs (`GpuCluster`, `ClusterHeader`), with a layout test.
//
// A specular surface point p whose specular ray leaves along d belongs to exactly one cluster,
// by `assign_cluster`: the classification builds the clusters with this rule, and the passes
// that trace lens rays use it again to decide which cluster owns a hit, so that every specular
// hit is accumulated once.
#ifndef DOFRAY_CLUSTERS_GLSL
#define DOFRAY_CLUSTERS_GLSL

#define POLY_DODECAHEDRON 0u
#define POLY_HEXAHEDRON 1u
#define POLY_NONE 2u          // plain k-means over position and direction, no binning

#define CLUSTER_REFLECT 1u
#define CLUSTER_REFRACT 2u
#define MAX_CLUSTERS 64u
#define NO_CLUSTER 0xffffffffu

struct Cluster {
    vec4 eye;      // xyz: the virtual viewpoint; w: near plane depth along forward (cull 1)
    vec4 forward;  // xyz: view direction, the mean specular direction; w: tan(fov / 2)
    vec4 right;    // xyz; w: cos of the largest angle between a member's direction and forward (cull 3)
    vec4 up;       // xyz; w: unused
    vec4 center;   // xyz: the k-means centre (world); w: member pixel count
    vec4 mean_dir; // xyz: the k-means centre's direction (POLY_NONE); w: unused
    uvec4 info;    // x: polyhedron face; y: CLUSTER_* bits of its members; z, w: unused
};

struct ClusterHeader {
    uint count;         // clusters in use
    uint polyhedron;    // POLY_*
    float scene_scale;  // POLY_NONE: positions are divided by this before mixing with directions
    float dir_weight;   // POLY_NONE: weight of |d - d_c|^2 against |p - c|^2 / scale^2
};

// The 12 face normals of the regular dodecahedron: the icosahedron's vertices, cyclic
// permutations of (0, +-1, +-phi) / sqrt(1 + phi^2).
const float DODECA_A = 0.5257311121;
const float DODECA_B = 0.8506508084;
const vec3 DODECA_NORMALS[12] = vec3[12](
    vec3(0.0, DODECA_A, DODECA_B), vec3(0.0, DODECA_A, -DODECA_B), vec3(0.0, -DODECA_A, DODECA_B), vec3(0.0, -DODECA_A, -DODECA_B),
    vec3(DODECA_A, DODECA_B, 0.0), vec3(DODECA_A, -DODECA_B, 0.0), vec3(-DODECA_A, DODECA_B, 0.0), vec3(-DODECA_A, -DODECA_B, 0.0),
    vec3(DODECA_B, 0.0, DODECA_A), vec3(-DODECA_B, 0.0, DODECA_A), vec3(DODECA_B, 0.0, -DODECA_A), vec3(-DODECA_B, 0.0, -DODECA_A));

const vec3 HEXA_NORMALS[6] = vec3[6](vec3(1.0, 0.0, 0.0), vec3(-1.0, 0.0, 0.0), vec3(0.0, 1.0, 0.0), vec3(0.0, -1.0, 0.0), vec3(0.0, 0.0, 1.0), vec3(0.0, 0.0, -1.0));

// The polyhedron a pipeline is built for (`LensVariant::polyhedron` on the host; a frame bins
// its clusters by one): the lens-ray passes are specialized to it, so that `assign_cluster`
// carries the code of that one alone and its face loop unrolls over constant normals (on
// lavapipe a kernel pays for every branch compiled into it). POLY_ANY, the default, reads it
// from the cluster table.
#define POLY_ANY 3u
layout(constant_id = 12) const uint POLYHEDRON_PIPELINE = POLY_ANY;

uint polyhedron_faces(uint poly) {
    return poly == POLY_DODECAHEDRON ? 12u : (poly == POLY_HEXAHEDRON ? 6u : 1u);
}

// The face a direction leaves through: argmax of n_i . d, ties to the lowest index, with the
// bits of the dot products spelt out left to right without fused multiply-adds, so that every
// pass, and the host mirror `secondary::polyhedron_face`, breaks the same ties. Not by twelve
// dot products, which every lens ray with a specular hit pays for twice in the Fresnel mode:
// the dodecahedron's normals come in three groups of four, (0, +-A, +-B), (+-A, +-B, 0) and
// (+-B, 0, +-A), whose dot products are +-(u + v) and +-(u - v) for the group's two products
// u and v, to the bit (a zero product adds nothing, and rounding is symmetric in sign); so each
// group's largest is the larger magnitude of two sums, and the cube's is the largest magnitude
// of a component. A NaN component gives face 0, as a loop over the faces does.
uint dodecahedron_face(vec3 d) {
    precise float s0 = DODECA_A * d.y + DODECA_B * d.z;
    precise float t0 = DODECA_A * d.y - DODECA_B * d.z;
    precise float s1 = DODECA_A * d.x + DODECA_B * d.y;
    precise float t1 = DODECA_A * d.x - DODECA_B * d.y;
    precise float s2 = DODECA_B * d.x + DODECA_A * d.z;
    precise float t2 = DODECA_B * d.x - DODECA_A * d.z;
    float m0 = max(abs(s0), abs(t0)), m1 = max(abs(s1), abs(t1)), m2 = max(abs(s2), abs(t2));
    // Faces 0 to 3 are s0, t0, -t0, -s0; 4 to 7 likewise; 8 to 11 are s2, -t2, t2, -s2.
    uint f0 = s0 == m0 ? 0u : (t0 == m0 ? 1u : (-t0 == m0 ? 2u : 3u));
    uint f1 = s1 == m1 ? 4u : (t1 == m1 ? 5u : (-t1 == m1 ? 6u : 7u));
    uint f2 = s2 == m2 ? 8u : (-t2 == m2 ? 9u : (t2 == m2 ? 10u : 11u));
    uint f = (m0 >= m1 && m0 >= m2) ? f0 : (m1 >= m2 ? f1 : f2);
    return isnan(d.x + d.y + d.z) ? 0u : f;
}

// Faces 0 to 5 are +x, -x, +y, -y, +z, -z.
uint hexahedron_face(vec3 d) {
    vec3 m = abs(d);
    uint fx = d.x == m.x ? 0u : 1u, fy = d.y == m.y ? 2u : 3u, fz = d.z == m.z ? 4u : 5u;
    uint f = (m.x >= m.y && m.x >= m.z) ? fx : (m.y >= m.z ? fy : fz);
    return isnan(d.x + d.y + d.z) ? 0u : f;
}

uint polyhedron_face(vec3 d, uint poly) {
    if (poly == POLY_NONE) return 0u;
    return poly == POLY_DODECAHEDRON ? dodecahedron_face(d) : hexahedron_face(d);
}

vec3 polyhedron_normal(uint face, uint poly) {
    if (poly == POLY_DODECAHEDRON) return DODECA_NORMALS[min(face, 11u)];
    if (poly == POLY_HEXAHEDRON) return HEXA_NORMALS[min(face, 5u)];
    return vec3(0.0, 0.0, -1.0);
}

// |a - b|^2, spelt out and `precise`: the classification and the tracing passes must order
// cluster centres identically, bit for bit (host mirror: `secondary::distance2`).
float cluster_distance2(vec3 a, vec3 b) {
    precise float x = a.x - b.x;
    precise float y = a.y - b.y;
    precise float z = a.z - b.z;
    precise float r = x * x + y * y + z * z;
    return r;
}

// The cluster table, for passes that define CLUSTERS_SET and CLUSTERS_BINDING before including
// this file (CLUSTERS_WRITABLE: without `readonly`, for the classification itself).
#ifdef CLUSTERS_SET
#ifndef CLUSTERS_BINDING
#error "define CLUSTERS_BINDING with CLUSTERS_SET"
#endif
#ifdef CLUSTERS_WRITABLE
layout(std430, set = CLUSTERS_SET, binding = CLUSTERS_BINDING) buffer ClusterTable {
#else
layout(std430, set = CLUSTERS_SET, binding = CLUSTERS_BINDING) readonly buffer ClusterTable {
#endif
    ClusterHeader cluster_header;
    // Clusters come ordered by polyhedron face: those of face f are [face_first[f],
    // face_first[f + 1]) (written by classify_plan and again by classify_views as it drops
    // the empty ones), so that a lookup scans its face's clusters alone.
    uint face_first[16];
    Cluster clusters[];
};

// The cluster that owns a specular surface point p whose specular ray leaves along d (as
// `specular_direction` returns it): the nearest centre among the clusters of d's polyhedron
// face; if that face has none, the nearest centre overall; NO_CLUSTER if there are no clusters.
// POLY_NONE: the nearest in the joint metric |p - c|^2 + dir_weight scene_scale^2 |d - d_c|^2
// (the paper's plain k-means over position and direction, scaled by scene_scale^2 so that only
// products are needed). Ties go to the lowest index. Host mirror: `secondary::assign_cluster`.
uint assign_cluster(vec3 p, vec3 d) {
    uint n = min(cluster_header.count, MAX_CLUSTERS);
    if (n == 0u) return NO_CLUSTER;
    uint poly = POLYHEDRON_PIPELINE == POLY_ANY ? cluster_header.polyhedron : POLYHEDRON_PIPELINE;
    uint best = NO_CLUSTER;
    float best_d = 0.0;
    if (poly == POLY_NONE) {
        precise float k = cluster_header.dir_weight * cluster_header.scene_scale * cluster_header.scene_scale;
        for (uint i = 0u; i < n; ++i) {
            precise float m = cluster_distance2(p, clusters[i].center.xyz) + k * cluster_distance2(d, clusters[i].mean_dir.xyz);
            if (best == NO_CLUSTER || m < best_d) {
                best = i;
                best_d = m;
            }
        }
        return best;
    }
    uint face = polyhedron_face(d, poly);
    uint last = min(face_first[face + 1u], n);
    for (uint i = min(face_first[face], n); i < last; ++i) {
        float m = cluster_distance2(p, clusters[i].center.xyz);
        if (best == NO_CLUSTER || m < best_d) {
            best = i;
            best_d = m;
        }
    }
    if (best != NO_CLUSTER) return best;
    for (uint i = 0u; i < n; ++i) {
        float m = cluster_distance2(p, clusters[i].center.xyz);
        if (best == NO_CLUSTER || m < best_d) {
            best = i;
            best_d = m;
        }
    }
    return best;
}

#endif

#endif
