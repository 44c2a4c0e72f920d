// Secondary rays against one cluster's layered image (the paper's sections 3.3-3.4): shared by
// the passes of the secondary stage (glsl/secondary/: marked_pixels, spawn, trace, gather).
// Includes primary/lens_trace.glsl (the lens rays, their parameters, to which it adds the
// cluster's, and the camera's layers in set 1) and common/marks.glsl (set 2, bindings 0 to 3),
// and declares the rest of set 2:
//   4: the cluster's layer texels, 5: its depth pyramid, 6: its marked pixels,
//   7: a batch of its secondary rays, 8: their results; for paths of several bounces
//   9: the next bounce's rays, 10: the later bounces' sums, 11: a bounce's ray origins;
//   12: the batch's rays that start outside the cluster's frustum, for the BVH.
// Every pass that includes it declares its own workgroup size. Host side:
// engine/src/secondary/trace.rs.
//
// A secondary ray is a general ray, not one from the virtual viewpoint: it is clipped to the
// cluster's frustum, projected to a segment of the cluster image along which 1/depth is affine,
// bounded by narrowing over its depth pyramid, and walked over the pyramid down to the pixels
// whose layers it tests with the same hit test as lens rays.
#ifndef DOFRAY_CLUSTER_TRACE_GLSL
#define DOFRAY_CLUSTER_TRACE_GLSL

// The secondary stage's push constants after the lens rays' (host: `ClusterTraceParams`).
#define LENS_PARAMS_MORE \
    uint cluster;         /* the cluster in turn */ \
    uint cluster_count; \
    uint cluster_layers; \
    uint cluster_levels;  /* levels of its depth pyramid */ \
    uint cluster_size;    /* its layered image is cluster_size x cluster_size */ \
    uint marked_begin;    /* the batch's range of the cluster's marked pixels */ \
    uint marked_end; \
    uint ray_capacity;    /* rays a batch holds at most */ \
    uint cluster_narrowing; /* footprint narrowing iterations of a secondary ray */ \
    uint bounce;          /* specular interactions the traced rays have taken (1: the first) */ \
    uint bounces;         /* RenderSettings::bounces */ \
    uint next_capacity;   /* rays next_rays holds */ \
    uint group_lo;        /* a batch of the BVH's: the clusters it serves, bits 0-31 */ \
    uint group_hi;        /* and 32-63; both 0: it serves `cluster` alone */

#extension GL_EXT_shader_atomic_int64 : require

#include "primary/lens_trace.glsl"
#include "common/queued_ray.glsl"
#include "common/marks.glsl"
#include "common/pyramid.glsl"

layout(set = 2, binding = 4, rg32ui) uniform readonly uimageBuffer cluster_layer_texels;
uint64_t cluster_layer(uint i) { return LAYER_TEXEL(cluster_layer_texels, i); }
// The cluster image's paired depth pyramid (common/pyramid.glsl), read four words at a time:
// level 0's pixel is one read, and so is a texel of a level above with its two ranges.
layout(set = 2, binding = 5, rgba32ui) uniform readonly uimageBuffer cluster_pyramid;

// The secondary rays' counters in `sstats` (common/marks.glsl): [0] rays, [1] hits, [2] misses,
// [3] rays that meet no part of the cluster's frustum (the first bounce's go to the BVH), [4] steps of their walks (pyramid blocks, or pixels of the unit
// walk), [5] rays traced against the BVH (secondary/trace.comp's BVH_RAYS), [6] pixels whose
// layers were tested, [7] layer texels read, [8] exact
// triangle tests, [9] pyramid texels read, [10] later bounces' radiance that was not
// finite (add_deep), [11] the first bounce's rays (counted by primary/trace.comp).

// Counters [0, 10) tallied per invocation, added once (flush_secondary_tallies), as the lens
// rays' (primary/lens_trace.glsl).
uint stally_0 = 0u, stally_1 = 0u, stally_2 = 0u, stally_3 = 0u, stally_4 = 0u, stally_5 = 0u, stally_6 = 0u, stally_7 = 0u, stally_8 = 0u, stally_9 = 0u;

void flush_secondary_tallies() {
    ADD_OVER_SUBGROUP(sstats[0], stally_0);
    ADD_OVER_SUBGROUP(sstats[1], stally_1);
    ADD_OVER_SUBGROUP(sstats[2], stally_2);
    ADD_OVER_SUBGROUP(sstats[3], stally_3);
    ADD_OVER_SUBGROUP(sstats[4], stally_4);
    ADD_OVER_SUBGROUP(sstats[5], stally_5);
    ADD_OVER_SUBGROUP(sstats[6], stally_6);
    ADD_OVER_SUBGROUP(sstats[7], stally_7);
    ADD_OVER_SUBGROUP(sstats[8], stally_8);
    ADD_OVER_SUBGROUP(sstats[9], stally_9);
}

// The pixels marked for the cluster in turn (secondary/marked_pixels.comp): [0] their count,
// then their pixel indices.
layout(std430, set = 2, binding = 6) buffer MarkedPixels { uint marked_pixels[]; };
// A batch of the cluster's secondary rays (secondary/spawn.comp appends them): where each
// starts, its direction, medium and weight, and the slot of its radiance in `ray_results`. In
// the later bounces' passes, the bounce's queue (slots there are output pixels).
layout(std430, set = 2, binding = 7) buffer RayQueue {
    uint queue_count;
    uint _queue_pad0, _queue_pad1, _queue_pad2;
    QueuedRay queue[];
};
// The batch's rays that meet no part of the cluster's frustum, which its image cannot hold
// the hit of (a frustum narrowed to where the rays converge, secondary/classify_views.comp,
// can leave a member's ray outside): secondary/trace.comp lists them here, in the layout of
// `RayQueue`, and traces them against the BVH after the batch's rays (engine/src/secondary/
// frame.rs), so that they find what the reference tracer finds instead of the environment.
// With FRESNEL_PAIRED, secondary/spawn.comp lists the refractors' reflected rays here first (at
// most half the batch's: one of a sample's two slots). It holds OUTSIDE_CAPACITY rays: those,
// and a sixteenth of the batch's for the rays outside the frustum (they are few: a ray past it
// takes the environment, as a later bounce's do).
#define OUTSIDE_CAPACITY max((FRESNEL_PAIRED ? params.ray_capacity >> 1 : 0u) + (params.ray_capacity >> 4), 1u)
layout(std430, set = 2, binding = 12) buffer OutsideRays {
    uint outside_count;
    uint _outside_pad0, _outside_pad1, _outside_pad2;
    QueuedRay outside_rays[];
};

// Per slot of the batch (marked pixel of the range, sample, ray of the sample): the ray's
// weighted radiance, and w = 1 where the slot holds a ray of this cluster (0 otherwise).
// secondary/gather.comp, which only reads them, defines RAY_RESULTS_TEXELS and reads them as a
// texel buffer: one gather a slot, where a storage buffer's load is a loop over the lanes on
// lavapipe (the host binds the same buffer either way; its view follows the shader).
#ifdef RAY_RESULTS_TEXELS
layout(set = 2, binding = 8, rgba32f) uniform readonly imageBuffer ray_result_texels;
#else
layout(std430, set = 2, binding = 8) buffer RayResults { vec4 ray_results[]; };
#endif

// Specular paths of several bounces (engine/src/secondary/bounces.rs; `RenderSettings::bounces`
// above 1): a specular surface that a secondary ray meets before the cap queues the rays it
// sends in `next_rays` (9) for the next bounce's clusters, instead of taking the environment;
// the later bounces add their radiance to `deep_accum` (10), per output pixel three 64-bit
// fixed-point sums (DEEP_SCALE), integer atomics so that the sums do not depend on the order
// the rays run in; `bounce_points` (11) are the bounce's rays' origins and clusters
// (secondary/surface_points.comp). A frame of one bounce binds stand-ins and is built with
// MULTI_BOUNCE false, which folds all of it away.
layout(std430, set = 2, binding = 9) buffer NextRays {
    uint next_count;  // rays queued, those past `params.next_capacity` dropped but counted
    uint _next_pad0, _next_pad1, _next_pad2;
    QueuedRay next_rays[];
};
layout(std430, set = 2, binding = 10) buffer DeepAccum { uint64_t deep_accum[]; };
layout(std430, set = 2, binding = 11) readonly buffer BouncePoints { vec4 bounce_points[]; };
layout(constant_id = 8) const bool MULTI_BOUNCE = false;

// Whether the batch is one of the BVH's group (`params.group` set), not one cluster image's.
bool batch_of_group() { return params.group_lo != 0u || params.group_hi != 0u; }

// Whether the batch serves cluster c: `params.cluster` alone, or for the clusters whose rays are
// traced against the BVH together (BVH_RAYS; engine/src/secondary/frame.rs and bounces.rs)
// every cluster of the group.
bool batch_serves(uint c) {
    if (!batch_of_group()) return c == params.cluster;
    if (c >= 64u) return false;
    return ((c < 32u ? params.group_lo >> c : params.group_hi >> (c - 32u)) & 1u) != 0u;
}

// Whether output pixel `index` is marked for a cluster the batch serves.
bool batch_marked(uint index) {
    if (!batch_of_group()) return marked_for(index, params.cluster);
    uint w = mark_words();
    uint m = marks[w * index] & params.group_lo;
    if (w > 1u) m |= marks[w * index + 1u] & params.group_hi;
    return m != 0u;
}

// Slot of ray k of sample s of the i-th marked pixel of the batch.
uint ray_slot(uint i, uint s, uint k) {
    uint chunk = params.sample_end - params.sample_begin;
    return ((i - params.marked_begin) * chunk + (s - params.sample_begin)) * (FRESNEL_PIPELINE ? 2u : 1u) + k;
}

// Secondary rays walk the cluster image hierarchically over its depth pyramid (the default) or
// pixel by pixel (`SecondarySettings::hierarchical_walk`, for the test that both find the same
// hits).
layout(constant_id = 4) const bool HIERARCHICAL_WALK = true;

#define CLUSTER_SIZE int(params.cluster_size)

// With CLUSTER_POW2 (every cluster image of the frame has a power-of-two side) the level
// offsets of the pyramid are computed, not read from its header.
layout(constant_id = 11) const bool CLUSTER_POW2 = false;

// The word offset of level k >= 1 of the cluster image's pyramid.
uint cluster_level_offset(uint k) {
    if (CLUSTER_POW2) return paired_pow2_level_offset(params.cluster_size, k);
    return imageLoad(cluster_pyramid, int(k >> 2))[k & 3u];
}

// Texel q of level k of the cluster image's pyramid: (min, max) of its non-specular texels'
// depths, then of its specular ones'; (+inf, -inf) where it has none. One read.
vec4 cluster_ranges(uint k, ivec2 q) {
    stally_9 += 1u;
    uint word = 0u, quad;
    if (k == 0u) {
        quad = PAIRED_LEVEL0_WORD(uint(q.y) * params.cluster_size + uint(q.x)) >> 2;
    } else {
        uint w = (params.cluster_size + (1u << k) - 1u) >> k;
        word = cluster_level_offset(k) + 2u * (uint(q.y) * w + uint(q.x));
        quad = word >> 2;
    }
    uvec4 t = imageLoad(cluster_pyramid, int(quad));
    if (k == 0u) return vec4(gathered_range(t.x, t.y), gathered_range(t.z, t.w));
    uvec2 pair = (word & 2u) != 0u ? t.zw : t.xy;
    return vec4(unpackHalf2x16(pair.x), unpackHalf2x16(pair.y));
}

vec2 range_union(vec2 a, vec2 b) { return vec2(min(a.x, b.x), max(a.y, b.y)); }

// A texel of the cluster's paired pyramid as one range: its specular and other texels' together.
vec2 cluster_hull(uint k, ivec2 q) {
    vec4 t = cluster_ranges(k, q);
    return range_union(t.xy, t.zw);
}

// The depth range of every layer over the pixel rectangle [lo, hi], from the texels of the
// level at which it spans two blocks at most (four reads at most).
DEFINE_PYRAMID_RECT(cluster_all_bounds, cluster_hull, CLUSTER_SIZE, CLUSTER_SIZE, params.cluster_levels, 0)


// Whether depth span `span` can meet a layer of block `blk` of level `level`: it meets the
// block's non-specular range or its specular one.
bool block_meets(uint level, ivec2 blk, vec2 span) {
    vec4 r = cluster_ranges(level, blk);
    return (r.x <= span.y && r.y >= span.x) || (r.z <= span.y && r.w >= span.x);
}

// The cluster's view of a world point: (x, y, depth) in its eye frame.
vec3 cluster_view(Cluster c, vec3 p) {
    vec3 q = p - c.eye.xyz;
    return vec3(dot(q, c.right.xyz), dot(q, c.up.xyz), dot(q, c.forward.xyz));
}

// Cluster-image pixel coordinates of a view-space point.
vec2 cluster_pixel(Cluster c, vec3 v) {
    float t = c.forward.w;
    return vec2((v.x / (t * v.z) + 1.0) * 0.5, (1.0 - v.y / (t * v.z)) * 0.5) * float(params.cluster_size);
}

// Clips the ray o + t d, t in [t0, t1], to the half-space a . (o + t d) + b >= 0.
void clip_half_space(float ao, float ad, inout float t0, inout float t1) {
    // ao + t ad >= 0
    if (abs(ad) < 1e-20) {
        if (ao < 0.0) t1 = -1.0;
        return;
    }
    float t = -ao / ad;
    if (ad > 0.0) t0 = max(t0, t); else t1 = min(t1, t);
}

// What a secondary ray met in a cluster's layers: t along the (unit) ray direction.
struct SecondaryHit {
    bool hit;
    uint tri;
    float t;
    float u, v;
    bool exact;
    bool outside;  // the ray meets no part of the cluster's frustum (not a miss: unknown)
};

// Tests the cluster layers of `cell` for the ray's depth span [z_in, z_out] there: nearest
// layer first, exact against the stored triangle, the depth rule (no slack) as a fallback.
// `oz`, `dz`: the ray's depth in the cluster view is oz + t dz. With `texel_ranges`, a texel
// whose own depth range (its extent, common/layers.glsl: the bound the walk skips whole pixels
// by, texel by texel) the widened span misses cannot be met by the exact test there, so its
// triangle is not read. Two loops, as the walk's: the inner one passes over the texels that
// neither test can take, reading each texel alone; the outer one runs the triangle's test,
// so that lanes in lock step pay that test per texel that needs it, not per texel read.
bool cluster_test_pixel(ivec2 cell, float z_in, float z_out, bool texel_ranges, BvhRay br, float oz, float dz, float t_min, float t_fallback, inout SecondaryHit best) {
    uint p = uint(cell.y) * params.cluster_size + uint(cell.x);
    // The depth rule's hits lie past t_fallback along the ray: past this depth, on the side
    // dz goes (a comparison a texel instead of a division).
    float z_fallback = oz + t_fallback * dz;
    float span = z_out - z_in;
    float lo = z_in - params.thickness * span - 1e-4 * z_in;
    float hi = z_out + params.thickness * span + 1e-4 * z_out;
    for (uint k = 0u; k < params.cluster_layers; ++k) {
        uint64_t t;
        float d;
        bool exact = false, rule = false, over = true;
        for (; k < params.cluster_layers; ++k) {
            t = cluster_layer(p * params.cluster_layers + k);
            stally_7 += 1u;
            if (layer_is_empty(t)) break;
            d = layer_depth(t);
            vec2 r = layer_depth_range(t);
            exact = !texel_ranges || (r.x <= hi && r.y >= lo);
            // The depth rule, as a fallback where the stored triangle is not the one under the
            // ray, is not applied to specular surfaces: the cluster's own reflector or water
            // surface is in these layers too (between the virtual viewpoint and what it
            // reflects), and the texels of its neighbouring pixels would catch the ray as it
            // leaves it. Specular surfaces are found by the exact test alone.
            rule = d >= z_in && d <= z_out && abs(dz) > 1e-12 && !layer_is_specular(t) && (dz > 0.0 ? d > z_fallback : d < z_fallback);
            if (exact || rule) {
                over = false;
                break;
            }
            if (d > hi) break;
        }
        if (over) return false;
        uint tri = layer_triangle(t);
        if (exact) {
            stally_8 += 1u;
            float th, u, v;
            if (bvh_triangle(br, tri, t_min, INF, th, u, v)) {
                float zh = oz + th * dz;
                if (zh >= lo && zh <= hi) {
                    best = SecondaryHit(true, tri, th, u, v, true, false);
                    return true;
                }
            }
        }
        if (d > hi) return false;
        if (rule) {
            best = SecondaryHit(true, tri, (d - oz) / dz, -1.0, -1.0, false, false);
            return true;
        }
    }
    return false;
}

DEFINE_HIZ_NEXT_CANDIDATE(cluster_next_candidate, block_meets)

// Traces the secondary ray o + t d (d unit) against cluster c's layered image.
SecondaryHit trace_cluster_ray(Cluster c, vec3 o, vec3 d, float t_min) {
    SecondaryHit best = SecondaryHit(false, 0u, INF, 0.0, 0.0, false, false);
    stally_0 += 1u;
    vec3 vo = cluster_view(c, o);
    vec3 vd = vec3(dot(d, c.right.xyz), dot(d, c.up.xyz), dot(d, c.forward.xyz));
    float tn = c.forward.w;
    vec4 top = cluster_ranges(params.cluster_levels - 1u, ivec2(0));
    vec2 global = range_union(top.xy, top.zw);
    float t0 = t_min, t1 = 1e30;
    clip_half_space(vo.z - c.eye.w, vd.z, t0, t1);
    clip_half_space(tn * vo.z - vo.x, tn * vd.z - vd.x, t0, t1);
    clip_half_space(tn * vo.z + vo.x, tn * vd.z + vd.x, t0, t1);
    clip_half_space(tn * vo.z - vo.y, tn * vd.z - vd.y, t0, t1);
    clip_half_space(tn * vo.z + vo.y, tn * vd.z + vd.y, t0, t1);
    if (!(t0 <= t1)) {
        stally_3 += 1u;
        best.outside = true;
        return best;
    }
    // Past the image's farthest depth, or an empty image: nothing in the frustum to meet.
    if (global.x <= global.y) clip_half_space(global.y * (1.0 + 1e-4) - vo.z, -vd.z, t0, t1);
    if (!(t0 <= t1) || !(global.x <= global.y)) {
        stally_2 += 1u;
        return best;
    }
    // Per-ray footprint narrowing: the depth interval over the pixels the segment crosses
    // (`SecondarySettings::narrowing_iterations`; the hierarchical walk skips what it would cut).
    for (uint it = 0u; it < params.cluster_narrowing; ++it) {
        vec2 a = cluster_pixel(c, vo + t0 * vd), b = cluster_pixel(c, vo + t1 * vd);
        vec2 bd = cluster_all_bounds(ivec2(floor(min(a, b))) - 1, ivec2(floor(max(a, b))) + 1);
        if (!(bd.x <= bd.y)) {
            t1 = -1.0;
            break;
        }
        if (abs(vd.z) > 1e-12) {
            float ta = (bd.x * (1.0 - 1e-4) - vo.z) / vd.z, tb = (bd.y * (1.0 + 1e-4) - vo.z) / vd.z;
            t0 = max(t0, min(ta, tb));
            t1 = min(t1, max(ta, tb));
        }
        if (!(t0 <= t1)) break;
    }
    if (!(t0 <= t1)) {
        stally_2 += 1u;
        return best;
    }
    vec3 v0 = vo + t0 * vd, v1 = vo + t1 * vd;
    vec2 p0 = cluster_pixel(c, v0), p1 = cluster_pixel(c, v1);
    float w0 = 1.0 / v0.z, w1 = 1.0 / v1.z;
    BvhRay br = bvh_ray(o, d);
    // The depth rule is trusted only a little away from the origin (1 mm at unit scale, more
    // for coordinates far from the origin, where float spacing grows).
    float t_fallback = max(t_min, 1e-3 * max(1.0, max(abs(o.x), max(abs(o.y), abs(o.z)))));
    vec2 dp = p1 - p0;
    ivec2 cell = clamp(ivec2(floor(p0)), ivec2(0), ivec2(CLUSTER_SIZE - 1));
    ivec2 stp = ivec2(sign(dp));
    vec2 inv = vec2(abs(dp.x) > 1e-12 ? 1.0 / dp.x : INF, abs(dp.y) > 1e-12 ? 1.0 / dp.y : INF);
    float l_in = 0.0;
    uint steps = 0u, tests = 0u;
    bool hit = false;
    if (HIERARCHICAL_WALK) {
        // The Hi-Z walk of primary/lens_trace.glsl over the cluster image's pyramids.
        HizWalk w = hiz_start(p0, dp, 0.0, 1.0, w0, w1, ivec2(CLUSTER_SIZE), params.cluster_levels);
        while (cluster_next_candidate(w)) {
            tests += 1u;
            if (cluster_test_pixel(w.cell, min(w.z_in, w.z_out), max(w.z_in, w.z_out), true, br, vo.z, vd.z, t_min, t_fallback, best)) {
                hit = true;
                break;
            }
            if (!hiz_past_candidate(w)) break;
        }
        steps = w.steps;
    } else {
        // The unit walk: an Amanatides-Woo DDA over every pixel of the segment.
        vec2 next_boundary = vec2(cell) + vec2(greaterThan(dp, vec2(0.0)));
        vec2 tmax = vec2(abs(dp.x) > 1e-12 ? (next_boundary.x - p0.x) * inv.x : INF, abs(dp.y) > 1e-12 ? (next_boundary.y - p0.y) * inv.y : INF);
        vec2 tdelta = abs(inv);
        uint max_steps = 2u * params.cluster_size + 2u;
        for (; steps < max_steps; ++steps) {
            float l_out = min(min(tmax.x, tmax.y), 1.0);
            float za = 1.0 / mix(w0, w1, l_in), zb = 1.0 / mix(w0, w1, l_out);
            tests += 1u;
            // Without the pyramid's ranges, every texel is tested.
            if (cluster_test_pixel(cell, min(za, zb), max(za, zb), false, br, vo.z, vd.z, t_min, t_fallback, best)) {
                hit = true;
                break;
            }
            if (l_out >= 1.0) break;
            l_in = l_out;
            if (tmax.x < tmax.y) {
                cell.x += stp.x;
                tmax.x += tdelta.x;
            } else {
                cell.y += stp.y;
                tmax.y += tdelta.y;
            }
            if (cell.x < 0 || cell.y < 0 || cell.x >= CLUSTER_SIZE || cell.y >= CLUSTER_SIZE) break;
        }
    }
    stally_4 += steps + 1u;
    stally_6 += tests;
    if (hit) stally_1 += 1u; else stally_2 += 1u;
    return best;
}

// --- Specular paths of several bounces ---------------------------------------------------

float max3(vec3 v) { return max(v.x, max(v.y, v.z)); }

// The distance a miss is weighted over inside a medium: finite, so that a colour channel the
// medium does not absorb (sigma 0) keeps 0 x t = 0, as the reference tracer's T_MAX.
const float MISS_DISTANCE = 3.0e38;

// The batch's rays are traced against the scene's BVH, not the cluster's layered image (the
// clusters with too few rays to pay for an image, `SecondarySettings::image_ray_ratio`;
// engine/src/secondary/frame.rs and bounces.rs): the walk is folded away, or the BVH traversal
// where false. secondary/trace.comp and bounce_trace.comp read it.
layout(constant_id = 13) const bool BVH_RAYS = false;

// The ray o + t d against the BVH, as the reference tracer traces its rays: the exact closest
// hit past the offset origin. Counted as a ray, a hit or a miss and (counter [5]) a BVH ray.
SecondaryHit trace_bvh_ray(vec3 o, vec3 d) {
    stally_0 += 1u;
    stally_5 += 1u;
    RayHit r;
    bool found = bvh_closest_hit(o, d, 0.0, MISS_DISTANCE, r);
    if (found) stally_1 += 1u; else stally_2 += 1u;
    return SecondaryHit(found, r.tri, r.t, r.u, r.v, true, false);
}

// A queued ray o + t d of the batch: against the BVH (BVH_RAYS) or the cluster's image (it
// starts nudged off its surface; t_min keeps it off that surface's own triangles).
SecondaryHit trace_batch_ray(vec3 o, vec3 d) {
    return BVH_RAYS ? trace_bvh_ray(o, d) : trace_cluster_ray(clusters[params.cluster], o, d, 1e-5);
}

// Beer-Lambert transmittance over t of the ray's medium (1 outside every volume).
vec3 medium_transmittance(uint medium, float t) {
    if (medium == NO_MEDIUM) return vec3(1.0);
    vec3 sigma = material_at(medium).absorption.xyz;
    return max3(sigma) > 0.0 ? transmittance(sigma, t) : vec3(1.0);
}

// Past a path's first specular hit, a ray whose weight is below this takes the environment in
// its direction instead of being queued, as the reference tracer's MIN_BRANCH_WEIGHT.
const float MIN_QUEUED_WEIGHT = 1.0 / 1024.0;

void queue_next_ray(vec3 origin, vec3 dir, vec3 weight, uint pixel, uint medium, bool through) {
    uint q = atomicAdd(next_count, 1u);
    if (q < params.next_capacity) {
        uint kind = through || medium != NO_MEDIUM ? CLUSTER_REFRACT : CLUSTER_REFLECT;
        next_rays[q] = QueuedRay(vec4(origin, uintBitsToFloat(pixel)), vec4(dir, uintBitsToFloat(medium)), vec4(weight, uintBitsToFloat(kind)));
    }
}

// A specular hit of a ray of weight `weight` in medium `medium` (for output pixel `pixel`)
// before the bounce cap: the reference tracer's rule for the rays the surface sends (reflected,
// refracted with total internal reflection, thin-walled straight through, two in the Fresnel
// mode: specular_rays), each queued for the next bounce with its weight and medium. Returns the radiance taken
// here: that of a branch too faint to queue.
vec3 continue_path(Surface s, Material m, vec3 d, vec3 weight, uint medium, uint pixel) {
    SpecularRays r = specular_rays(s, m, d);
    vec3 w = specular_weight(s, m);
    uint n = ray_count(r);
    vec3 d0 = r.dir0, d1 = r.dir1, w0 = ray_weight(r, 0u, w), w1 = ray_weight(r, 1u, w);
    bool t0 = r.through0;
    bool volume = m.kind == MATERIAL_REFRACTOR && !r.thin;
    uint inside = s.front ? s.material : NO_MEDIUM;
    uint m0 = t0 && volume ? inside : medium;
    w0 *= weight;
    if (n < 2u) {
        queue_next_ray(offset_origin(s, t0), d0, w0, pixel, m0, t0);
        return vec3(0.0);
    }
    // Ray 1 always continues on the far side. The fainter of the two is dropped to the
    // environment below MIN_QUEUED_WEIGHT.
    w1 *= weight;
    uint m1 = volume ? inside : medium;
    bool keep0 = max3(w0) > max3(w1) || max3(w0) >= MIN_QUEUED_WEIGHT;
    bool keep1 = max3(w1) >= max3(w0) || max3(w1) >= MIN_QUEUED_WEIGHT;
    vec3 c = vec3(0.0);
    if (keep0) queue_next_ray(offset_origin(s, t0), d0, w0, pixel, m0, t0); else c += w0 * env_radiance(d0);
    if (keep1) queue_next_ray(offset_origin(s, true), d1, w1, pixel, m1, true); else c += w1 * env_radiance(d1);
    return c;
}

// Fixed-point scale of `deep_accum`: 2^-24 of radiance per unit.
const float DEEP_SCALE = 16777216.0;

// Adds a later bounce's radiance to its pixel's sums; a value that is not finite is counted
// (secondary counter 10) and dropped.
void add_deep(uint pixel, vec3 c) {
    if (any(isnan(c)) || any(isinf(c))) {
        atomicAdd(sstats[10], 1u);
        return;
    }
    for (uint k = 0u; k < 3u; ++k) {
        uint64_t v = uint64_t(clamp(c[k], 0.0, 1.0e9) * DEEP_SCALE + 0.5);
        if (v != 0ul) atomicAdd(deep_accum[3u * pixel + k], v);
    }
}

#endif
