// BVH traversal: closest hit and any hit against the scene's triangles.
// Host mirror: engine/src/bvh.rs (the builder, and `Bvh::intersect`, the same traversal and the
// same ray/triangle test, checked against brute force there). Used by the reference tracer and
// wherever a pass needs an exact intersection.
//
// Reads `bvh_node_at`, `tri_geometry_at(3 * i + k)` (BVH order) and `scene.counts` (y = triangles,
// z = BVH nodes) from scene.glsl.
//
// Invariants of the builder (engine/src/bvh.rs), which bound everything here:
// - no leaf is deeper than BVH_STACK_SIZE (root at depth 0), and at a node of depth d the stack
//   holds at most d entries, so the stack cannot overflow. A push beyond it is still clamped
//   (the far child is dropped, never written out of bounds) against hostile node arrays;
// - a leaf holds at most BVH_MAX_LEAF triangles; counts are clamped to it and to the triangle
//   count, child indices are checked against the node count, and the loop runs at most
//   4 * nodes + 64 iterations (a well-formed tree visits each node at most once), so no input
//   can hang the GPU or read out of bounds.
// - the empty BVH is one node with inverted bounds, which the slab test below always misses.
#ifndef DOFRAY_BVH_GLSL
#define DOFRAY_BVH_GLSL

#include "common/scene.glsl"

#define BVH_STACK_SIZE 64
#define BVH_MAX_LEAF 8u
#define BVH_NO_HIT 0xffffffffu
#define BVH_FLT_MAX 3.402823466e+38
// 1 + 2 gamma(3) (pbrt-v4): widening exit distances keeps the box test conservative under
// rounding, so a triangle lying on a box face is not culled by its box.
#define BVH_BOX_FAR_SCALE 1.0000003576

struct RayHit {
    float t;    // hit point = origin + t * dir (dir not normalised)
    uint tri;   // BVH-order triangle index, BVH_NO_HIT on a miss
    float u;    // barycentric weight of vertex 1
    float v;    // barycentric weight of vertex 2
};

// Per-ray constants.
struct BvhRay {
    vec3 org;
    vec3 inv;     // 1 / dir; 1 where dir is exactly 0 (those axes are tested apart)
    bvec3 neg;    // dir < 0: the slab's near plane is bmax
    bvec3 par;    // dir == 0
    bool any_par;
    uint kx, ky, kz;  // watertight test: axis permutation (kz = dominant axis)
    vec3 shear;       // (dir[kx] / dir[kz], dir[ky] / dir[kz], 1 / dir[kz])
};

BvhRay bvh_ray(vec3 org, vec3 dir) {
    BvhRay r;
    r.org = org;
    r.par = equal(dir, vec3(0.0));
    r.any_par = any(r.par);
    r.inv = 1.0 / mix(dir, vec3(1.0), r.par);
    r.neg = lessThan(dir, vec3(0.0));
    vec3 a = abs(dir);
    // Largest component, lowest index on ties (as the host).
    r.kz = (a.x >= a.y && a.x >= a.z) ? 0u : ((a.y >= a.z) ? 1u : 2u);
    r.kx = (r.kz + 1u) % 3u;
    r.ky = (r.kx + 1u) % 3u;
    if (dir[r.kz] < 0.0) {
        // Keep the winding of the sheared triangle when looking down -kz.
        uint s = r.kx;
        r.kx = r.ky;
        r.ky = s;
    }
    r.shear = vec3(dir[r.kx] / dir[r.kz], dir[r.ky] / dir[r.kz], 1.0 / dir[r.kz]);
    return r;
}

// Slab test: the ray's entry distance into the box, clamped to [tmin, tmax]; false on a miss.
// The near plane is selected by the direction's sign (not min/max of the two distances), so an
// inverted box always misses. Axes where dir is exactly 0 test "origin within the slab, faces
// included" instead of computing 0 * inf = NaN at a face. NaN-free for finite origins and
// bounds.
bool bvh_box(BvhRay r, vec3 bmin, vec3 bmax, float tmin, float tmax, out float t_entry) {
    vec3 t0 = (bmin - r.org) * r.inv;
    vec3 t1 = (bmax - r.org) * r.inv;
    vec3 tn = mix(t0, t1, r.neg);
    vec3 tf = mix(t1, t0, r.neg);
    if (r.any_par) {
        bvec3 inside = bvec3(uvec3(greaterThanEqual(r.org, bmin)) & uvec3(lessThanEqual(r.org, bmax)));
        vec3 pn = mix(vec3(BVH_FLT_MAX), vec3(-BVH_FLT_MAX), inside);
        tn = mix(tn, pn, r.par);
        tf = mix(tf, -pn, r.par);
    }
    float t_near = max(max(tn.x, tn.y), max(tn.z, tmin));
    float t_far = min(min(tf.x, tf.y), tf.z) * BVH_BOX_FAR_SCALE;
    t_far = min(t_far, tmax);
    t_entry = t_near;
    return t_near <= t_far;
}

// Watertight ray/triangle test (Woop, Benthin, Wald 2013, without the double-precision
// fallback), identical to `ray_triangle` in engine/src/bvh.rs. Two triangles sharing an edge
// compute edge functions that are exact negatives of each other, so a ray through the edge hits
// at least one; `precise` forbids fused multiply-adds, which would break that symmetry.
// On a hit with tmin < t < tmax, writes t and the barycentrics of vertices 1 and 2.
bool bvh_triangle(BvhRay r, uint tri, float tmin, float tmax, out float t, out float bu, out float bv) {
    vec3 a = tri_geometry_at(3u * tri + 0u).xyz - r.org;
    vec3 b = tri_geometry_at(3u * tri + 1u).xyz - r.org;
    vec3 c = tri_geometry_at(3u * tri + 2u).xyz - r.org;
    precise float ax = a[r.kx] - r.shear.x * a[r.kz];
    precise float ay = a[r.ky] - r.shear.y * a[r.kz];
    precise float bx = b[r.kx] - r.shear.x * b[r.kz];
    precise float by = b[r.ky] - r.shear.y * b[r.kz];
    precise float cx = c[r.kx] - r.shear.x * c[r.kz];
    precise float cy = c[r.ky] - r.shear.y * c[r.kz];
    precise float eu = cx * by - cy * bx;
    precise float ev = ax * cy - ay * cx;
    precise float ew = bx * ay - by * ax;
    t = 0.0;
    bu = 0.0;
    bv = 0.0;
    if ((eu < 0.0 || ev < 0.0 || ew < 0.0) && (eu > 0.0 || ev > 0.0 || ew > 0.0)) {
        return false;
    }
    precise float det = eu + ev + ew;
    // Zero: ray in the triangle's plane or a degenerate triangle; NaN: non-finite input.
    if (!(det != 0.0)) {
        return false;
    }
    precise float az = r.shear.z * a[r.kz];
    precise float bz = r.shear.z * b[r.kz];
    precise float cz = r.shear.z * c[r.kz];
    precise float t_scaled = eu * az + ev * bz + ew * cz;
    float inv_det = 1.0 / det;
    t = t_scaled * inv_det;
    bu = ev * inv_det;
    bv = ew * inv_det;
    return t > tmin && t < tmax;
}

// Traversal shared by the closest-hit and any-hit queries (any_hit: stop at the first hit).
bool bvh_traverse(vec3 origin, vec3 dir, float tmin, float tmax, bool any_hit, out RayHit hit) {
    hit = RayHit(tmax, BVH_NO_HIT, 0.0, 0.0);
    uint tri_count = scene.counts.y;
    uint node_count = scene.counts.z;
    if (tri_count == 0u || node_count == 0u) {
        return false;
    }
    BvhRay r = bvh_ray(origin, dir);
    float t_entry;
    if (!bvh_box(r, bvh_node_at(0).bmin, bvh_node_at(0).bmax, tmin, hit.t, t_entry)) {
        return false;
    }
    uint stack[BVH_STACK_SIZE];
    uint sp = 0u;
    uint node = 0u;
    uint budget = 4u * min(node_count, 0x3fffffffu) + 64u;
    uint it = 0u;
    // Two loops (the "while-while" traversal): the inner one goes down the inner nodes to the
    // next leaf, popping the stack where both children miss; the outer one tests the leaf's
    // triangles. In one loop, lanes in lock step (a CPU device, a GPU's SIMD group) pay a leaf's
    // triangle tests on every inner node and an inner node's two boxes on every leaf. The same
    // nodes in the same order, so the same hits.
    for (;;) {
        BvhNode n;
        bool leaf = false;
        for (; it < budget; ++it) {
            n = bvh_node_at(node);
            if (n.count > 0u) {
                leaf = true;
                break;
            }
            bool descend = false;
            if (n.first < node_count - 1u) {
                uint c0 = n.first;
                BvhNode n0 = bvh_node_at(c0);
                BvhNode n1 = bvh_node_at(c0 + 1u);
                float t0, t1;
                bool h0 = bvh_box(r, n0.bmin, n0.bmax, tmin, hit.t, t0);
                bool h1 = bvh_box(r, n1.bmin, n1.bmax, tmin, hit.t, t1);
                if (h0 && h1) {
                    bool first_near = t0 <= t1;
                    // Cannot overflow for a tree from the builder (see the top of this file);
                    // the clamp drops the far child rather than write out of bounds.
                    if (sp < uint(BVH_STACK_SIZE)) {
                        stack[sp] = first_near ? c0 + 1u : c0;
                        ++sp;
                    }
                    node = first_near ? c0 : c0 + 1u;
                    descend = true;
                } else if (h0 || h1) {
                    node = h0 ? c0 : c0 + 1u;
                    descend = true;
                }
            }
            if (!descend) {
                if (sp == 0u) break;
                --sp;
                node = stack[sp];
            }
        }
        if (!leaf) break;
        ++it;
        uint first = n.first;
        uint end = min(first + min(n.count, BVH_MAX_LEAF), tri_count);
        for (uint i = first; i < end; ++i) {
            float t, u, v;
            if (bvh_triangle(r, i, tmin, hit.t, t, u, v)) {
                hit = RayHit(t, i, u, v);
                if (any_hit) {
                    return true;
                }
            }
        }
        if (sp == 0u) break;
        --sp;
        node = stack[sp];
    }
    return hit.tri != BVH_NO_HIT;
}

// Closest hit with tmin < t < tmax. On a miss, hit.tri == BVH_NO_HIT and hit.t == tmax.
bool bvh_closest_hit(vec3 origin, vec3 dir, float tmin, float tmax, out RayHit hit) {
    return bvh_traverse(origin, dir, tmin, tmax, false, hit);
}

// Whether anything lies at tmin < t < tmax (visibility); stops at the first hit found.
bool bvh_any_hit(vec3 origin, vec3 dir, float tmin, float tmax) {
    RayHit hit;
    return bvh_traverse(origin, dir, tmin, tmax, true, hit);
}

// Barycentrics (of vertices 1 and 2) of point p on triangle tri's plane, clamped into it.
vec2 clamped_barycentrics(uint tri, vec3 p) {
    vec3 a = tri_geometry_at(3u * tri).xyz, b = tri_geometry_at(3u * tri + 1u).xyz, c = tri_geometry_at(3u * tri + 2u).xyz;
    vec3 e1 = b - a, e2 = c - a, q = p - a;
    float d11 = dot(e1, e1), d12 = dot(e1, e2), d22 = dot(e2, e2);
    float det = d11 * d22 - d12 * d12;
    if (!(abs(det) > 0.0)) return vec2(1.0 / 3.0);
    float u = (d22 * dot(q, e1) - d12 * dot(q, e2)) / det;
    float v = (d11 * dot(q, e2) - d12 * dot(q, e1)) / det;
    u = clamp(u, 0.0, 1.0);
    v = clamp(v, 0.0, 1.0 - u);
    return vec2(u, v);
}

// Where the pinhole ray o + t dir (view-axis component 1: t is the view depth) meets triangle
// tri of a camera layer texel of depth `texel_depth`: true where the exact test meets it; else,
// a hair off the triangle (the rasterizer's and the exact test's edges differ), the point of its
// plane, or the texel's depth where the ray runs along the plane, clamped into it. th: the ray
// parameter of the point; (u, v): its barycentrics.
bool texel_point(uint tri, vec3 o, vec3 dir, float texel_depth, out float th, out float u, out float v) {
    if (bvh_triangle(bvh_ray(o, dir), tri, 0.0, BVH_FLT_MAX, th, u, v)) return true;
    vec3 a = tri_geometry_at(3u * tri).xyz, b = tri_geometry_at(3u * tri + 1u).xyz, c = tri_geometry_at(3u * tri + 2u).xyz;
    vec3 n = cross(b - a, c - a);
    float den = dot(n, dir);
    th = den != 0.0 ? dot(n, a - o) / den : 0.0;
    if (!(th > 0.0 && th < BVH_FLT_MAX)) th = texel_depth;
    vec2 bc = clamped_barycentrics(tri, o + dir * th);
    u = bc.x;
    v = bc.y;
    return false;
}

#endif
