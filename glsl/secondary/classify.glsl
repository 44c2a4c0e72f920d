// Shared by the classification passes (engine/src/secondary/classify.rs): the specular pixel
// records, the work buffer of accumulators, the push constants, and the fixed-point and
// ordered-float helpers that keep every reduction deterministic (integer atomics only: sums in
// 64-bit fixed point, minima and maxima on order-preserving float bits).
//
// Set 0 is the scene; set 1: 0 the camera's layer texels, 1 the specular pixel records, 2 the
// work buffer, 3 the cluster table (common/clusters.glsl).
#ifndef DOFRAY_CLASSIFY_GLSL
#define DOFRAY_CLASSIFY_GLSL

#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require

#include "common/scene.glsl"
#include "common/layers.glsl"
#include "common/subgroup.glsl"
#define CLUSTERS_SET 1
#define CLUSTERS_BINDING 3
#define CLUSTERS_WRITABLE
#include "common/clusters.glsl"

// One specular pixel of layer 0. Host mirror: `secondary::SpecularPixel`.
struct SpecularPixel {
    vec3 position;   // world position of the surface point the pinhole ray meets
    uint pixel;      // y * width + x of the output image
    vec3 direction;  // the specular direction, as specular_direction returns it
    uint state;      // bits 0-1 CLUSTER_REFLECT / CLUSTER_REFRACT, bit 2 valid, 4-7 face, 8-31 cluster
};

#define STATE_KIND_MASK 3u
#define STATE_VALID 4u
#define STATE_FACE_SHIFT 4u
#define STATE_CLUSTER_SHIFT 8u
#define STATE_NO_CLUSTER 0xffffffu

uint state_face(uint s) { return (s >> STATE_FACE_SHIFT) & 15u; }
uint state_cluster(uint s) {
    uint c = s >> STATE_CLUSTER_SHIFT;
    return c == STATE_NO_CLUSTER ? NO_CLUSTER : c;
}
uint state_with_cluster(uint s, uint c) {
    return (s & 0xffu) | ((c == NO_CLUSTER ? STATE_NO_CLUSTER : c) << STATE_CLUSTER_SHIFT);
}

#define MAX_FACES 12u
#define HIST_BINS 512u
// Feature coordinates: 0-2 position, 3-5 direction (scaled by sqrt(dir_weight) scene_scale
// in POLY_NONE; the polyhedron modes use position alone).
#define FEATURES 6u

struct FaceStats {
    uint64_t sum[FEATURES];  // fixed point (see to_fixed): position, direction
    uint count;              // valid pixels whose direction lies in this face
    uint clusters;           // clusters planned for the face
    uint first;              // index of its first cluster
    uint axis;               // feature coordinate of the histogram
    float lo;                // histogram range along `axis`, feature units
    float hi;
    uint max_bits[FEATURES]; // float_order of the largest coordinate
    uint min_bits[FEATURES]; // ~float_order of the smallest (so that zero is the empty value)
    uint hist[HIST_BINS];
};

struct ClusterAccum {
    uint64_t sum[FEATURES];  // fixed point, of the current members
    uint count;
    uint kinds;              // OR of the members' CLUSTER_* bits (final assignment)
    uint step_bits;          // float_order of max over members of the frustum step-back
    uint qf_bits;            // ~float_order of min over members of (p - mean) . forward
    uint cos_bits;           // ~float_order of min over members of cos(d, forward)
    uint remap;              // index in the final (compacted) table, NO_CLUSTER if empty
    uint qf_max_bits;        // float_order of max over members of (p - mean) . forward
    uint _acc_pad;
    // Where the members' rays, extended back, pass nearest along mean - k forward: sums over
    // members of a.b and b.b (a, b: mean - p and forward, each less its part along the
    // member's direction), in CONVERGENCE_UNIT fixed point (a.b over the scene's diagonal).
    int64_t converge_ab;
    int64_t converge_bb;
    vec4 mean;               // the members' mean position
    vec4 forward;
    vec4 right;
    vec4 up;
};

#ifndef CLASSIFY_BOUNCE_RAYS
layout(std430, set = 1, binding = 0) readonly buffer CameraLayers { uint64_t layers[]; };
#endif
layout(std430, set = 1, binding = 1) buffer SpecularPixels { SpecularPixel points[]; };
// Zero-filled before every classification: every field's empty value is 0.
layout(std430, set = 1, binding = 2) buffer Work {
    uint total;        // specular pixels of layer 0 (the records written)
    uint valid;        // records with a usable direction
    uint changes;      // assignments changed by the last assign pass
    uint converged;    // set once an assign pass changed nothing: later iterations are skipped
    uint iterations;   // Lloyd iterations that ran before convergence
    uint planned;      // clusters planned (before empty ones are dropped)
    uint _w0;
    uint _w1;
    uint gmax_bits[3]; // bounds of the valid positions
    uint gmin_bits[3];
    FaceStats faces[MAX_FACES];
    ClusterAccum acc[MAX_CLUSTERS];
} work;

// `mode` of specular_pixels: count only (the first submission), or write the records.
#define MODE_COUNT 0u
#define MODE_WRITE 1u
// `mode` of classify_assign: a Lloyd iteration, or the final assignment (always runs).
#define MODE_ITERATE 0u
#define MODE_FINAL 1u

// Host mirror: `secondary::classify::ClassifyParams`.
layout(push_constant) uniform ClassifyParams {
    uint width;             // output image
    uint height;
    uint layer_width;       // the camera's guard-banded layered image
    uint layers_per_pixel;
    uint margin;            // output pixel (x, y) is layer pixel (x + margin, y + margin)
    uint point_count;       // capacity of `points` (the count of the first submission)
    uint polyhedron;        // POLY_*
    uint target_clusters;   // T
    uint max_per_face;      // 1 to 3 clusters a face (the paper)
    uint mode;              // MODE_* of the pass
    uint row_groups;        // workgroups per row of a 1D pass split over x and y
    uint _pad0;
    float tan_half_fov;     // of the virtual viewpoints
    float dir_weight;       // POLY_NONE
    float _pad1;
    float _pad2;
} params;

// Index of this invocation in a 1D pass of 64-wide workgroups dispatched over x and y.
uint point_index() {
    return (gl_WorkGroupID.y * params.row_groups + gl_WorkGroupID.x) * 64u + gl_LocalInvocationIndex;
}

// Order-preserving float bits: a < b <=> float_order(a) < float_order(b) (for non-NaN).
uint float_order(float x) {
    uint b = floatBitsToUint(x);
    return (b & 0x80000000u) != 0u ? ~b : (b | 0x80000000u);
}
float order_float(uint o) {
    return uintBitsToFloat((o & 0x80000000u) != 0u ? (o & 0x7fffffffu) : ~o);
}
// Macros, not functions: an atomic needs the buffer member itself, not a copy.
#define ATOMIC_MAX_FLOAT(field, x) atomicMax(field, float_order(x))
// Minima are kept as ~float_order so that zero is the empty value, as for the maxima.
#define ATOMIC_MIN_FLOAT(field, x) atomicMax(field, ~float_order(x))
float min_float(uint field) { return order_float(~field); }
float max_float(uint field) { return order_float(field); }

// Fixed point relative to the scene's bounds (the BVH root box): its largest half-extent maps
// to 2^30, so that a sum over 2^28 pixels stays inside 63 bits. Directions: 1 maps to 2^30.
const float FIXED_ONE = 1073741824.0;

vec3 scene_center() { return 0.5 * (bvh_node_at(0).bmin + bvh_node_at(0).bmax); }
float scene_half_extent() {
    vec3 e = 0.5 * (bvh_node_at(0).bmax - bvh_node_at(0).bmin);
    float h = max(e.x, max(e.y, e.z));
    return h > 1e-6 ? h : 1.0;
}
#define CONVERGENCE_UNIT 1073741824.0
float scene_diagonal() { return length(bvh_node_at(0).bmax - bvh_node_at(0).bmin); }

// The fixed point's origin and scale (the scene's centre, FIXED_ONE over its half-extent),
// read once by a pass that converts many coordinates: the reads of the BVH's root are not
// folded across the atomics between the conversions.
struct FixedFrame {
    vec3 center;
    float scale;
};

FixedFrame fixed_frame() { return FixedFrame(scene_center(), FIXED_ONE / scene_half_extent()); }

// Feature coordinate a of a record, in fixed point (a < 3: position; else direction).
int64_t to_fixed(FixedFrame f, SpecularPixel r, uint a) {
    if (a < 3u) return int64_t(round((r.position[a] - f.center[a]) * f.scale));
    return int64_t(round(r.direction[a - 3u] * FIXED_ONE));
}

// The mean of `sum` over `count` values of feature coordinate a, back in world units.
float from_fixed_mean(uint64_t sum, uint count, uint a) {
    int64_t m = int64_t(sum) / int64_t(count);
    if (a < 3u) return float(m) * (scene_half_extent() / FIXED_ONE) + scene_center()[a];
    return float(m) * (1.0 / FIXED_ONE);
}

#define ADD_FIXED(field, v) atomicAdd(field, uint64_t(v))

// The sum of a 64-bit value over the subgroup's active lanes, by 32-bit subgroup sums (64-bit
// subgroup arithmetic is an optional device feature): the low word in two 16-bit halves, whose
// sums cannot carry out of 32 bits for subgroups of up to 65536 lanes, the high word modulo
// 2^32, all that a sum modulo 2^64 keeps of it. The same bits as the lanes' values added one by
// one, in any order.
uint64_t subgroup_add_u64(uint64_t x) {
    uint lo = uint(x), hi = uint(x >> 32);
    uint lo_low = subgroupAdd(lo & 0xffffu), lo_high = subgroupAdd(lo >> 16), high = subgroupAdd(hi);
    return (uint64_t(high) << 32) + (uint64_t(lo_high) << 16) + uint64_t(lo_low);
}

// A record's polyhedron face and the bounds of all positions are updated once a subgroup, from
// values reduced over its lanes, and the faces key by key: a subgroup's lanes hold one face or
// a few of the twelve, which every record of the frame adds to, and lanes in lock step would
// take turns at the same counters while a CPU device's cores contend for their cache lines. The
// reductions are integer sums and maxima, so the results are the same bits. (The clusters'
// sums in classify_assign stay one atomic a lane: a later bounce's queue mixes the rays of many
// clusters in one subgroup, where reducing key by key measured slower than the lanes' own
// atomics.)

bool finite3(vec3 x) { return !any(isnan(x)) && !any(isinf(x)); }

// Writes record `slot` (kind CLUSTER_REFLECT or CLUSTER_REFRACT; `valid` false for a record
// without a ray) and, when its point and direction are usable, adds it to its polyhedron
// face's count, sums and bounds, and to the bounds of all positions.
void write_record(uint slot, vec3 position, uint pixel, vec3 d, uint kind, bool valid) {
    valid = valid && finite3(position) && finite3(d) && dot(d, d) > 0.25;
    uint poly = POLYHEDRON_PIPELINE == POLY_ANY ? params.polyhedron : POLYHEDRON_PIPELINE;
    uint face = valid ? polyhedron_face(d, poly) : 0u;
    uint state = kind | (valid ? STATE_VALID : 0u) | (face << STATE_FACE_SHIFT) | (STATE_NO_CLUSTER << STATE_CLUSTER_SHIFT);
    SpecularPixel r = SpecularPixel(position, pixel, d, state);
    points[slot] = r;
    if (!valid) return;

    ADD_OVER_SUBGROUP(work.valid, 1u);
    for (uint a = 0u; a < 3u; ++a) {
        uint hi = subgroupMax(float_order(position[a])), lo = subgroupMax(~float_order(position[a]));
        if (subgroupElect()) {
            atomicMax(work.gmax_bits[a], hi);
            atomicMax(work.gmin_bits[a], lo);
        }
    }
    FixedFrame frame = fixed_frame();
    for (;;) {
        if (face != subgroupBroadcastFirst(face)) continue;
        uint n = subgroupAdd(1u);
        uint64_t sums[FEATURES];
        uint hi[FEATURES], lo[FEATURES];
        for (uint a = 0u; a < FEATURES; ++a) {
            float x = a < 3u ? position[a] : d[a - 3u];
            sums[a] = subgroup_add_u64(uint64_t(to_fixed(frame, r, a)));
            hi[a] = subgroupMax(float_order(x));
            lo[a] = subgroupMax(~float_order(x));
        }
        if (subgroupElect()) {
            atomicAdd(work.faces[face].count, n);
            for (uint a = 0u; a < FEATURES; ++a) {
                atomicAdd(work.faces[face].sum[a], sums[a]);
                atomicMax(work.faces[face].max_bits[a], hi[a]);
                atomicMax(work.faces[face].min_bits[a], lo[a]);
            }
        }
        break;
    }
}

#endif
