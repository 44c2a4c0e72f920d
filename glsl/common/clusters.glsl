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

uint polyhedron_faces(uint poly) {
    return poly == POLY_DODECAHEDRON ? 12u : (poly == POLY_HEXAHEDRON ? 6u : 1u);
}

// The face a direction leaves through: argmax of n_i . d, ties to the lowest index.
uint polyhedron_face(vec3 d, uint poly) {
    if (poly == POLY_NONE) return 0u;
    uint n = polyhedron_faces(poly);
    uint best = 0u;
    float best_dot = -3.0;
    for (uint i = 0u; i < n; ++i) {
        float k = dot(poly == POLY_DODECAHEDRON ? DODECA_NORMALS[i] : HEXA_NORMALS[i], d);
        if (k > best_dot) {
            best_dot = k;
            best = i;
        }
    }
    return best;
}

#endif
