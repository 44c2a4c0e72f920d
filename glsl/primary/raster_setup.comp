#version 460
// Raster pass 1 of 4 (engine/src/primary/raster.rs): vertex transform and triangle setup, one
// invocation per triangle that cull_triangles.comp kept (BVH order: the triangle id indexes the
// scene's arrays), dispatched indirectly for as many.
//
// Each triangle goes to view space with linear depth (the distance along the view axis), is
// clipped against the near plane and the four guard-band planes, snapped to fixed point and
// written as one setup record per triangle of its clipped polygon (a triangle crossing only the
// near plane gives at most two; the guard band, a million pixels out, rarely adds more). Then it
// counts itself into each 16x16 bin whose pixel centres it may cover, and widens the bin's depth
// range, which the peeling passes cut into subintervals.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#define PRIMARY_SET 1
#include "common/scene.glsl"
#include "primary/raster_common.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 1, binding = 1) writeonly buffer Records { uvec4 records[]; };
// Per bin: x = pairs, y = first pair (bin_scan.comp), z = cursor (bin_scatter.comp), w unused.
layout(std430, set = 1, binding = 2) buffer Bins { uvec4 bins[]; };
// Per bin: [2 b] = smallest depth bits, [2 b + 1] = ~largest depth bits (both by atomicMin, so
// that one fill of 0xffffffff clears the buffer).
layout(std430, set = 1, binding = 3) buffer BinRange { uint bin_range[]; };
layout(std430, set = 1, binding = 4) buffer Stats { uint stats[]; };
// Indices of the small setup records (extent_is_small), written up to the record capacity.
layout(std430, set = 1, binding = 5) writeonly buffer SmallRecords { uint small_records[]; };
// The triangles cull_triangles.comp kept: STAT_TRIANGLES_PLAIN from the start, the
// STAT_TRIANGLES_CLIPPED that need clipping from the end.
layout(std430, set = 1, binding = 6) readonly buffer KeptTriangles { uint kept_triangles[]; };

#define MAX_POLY 9

// The point where the edge between an inside and an outside vertex meets the plane, always
// computed from the inside vertex, so that two triangles sharing the edge get the same bits.
vec3 clip_edge(int p, vec3 inside, float d_in, vec3 outside, float d_out) {
    precise float t = d_in / (d_in - d_out);
    precise vec3 q = inside + (outside - inside) * t;
    if (p == 0) q.z = raster.eye.w;
    return q;
}

// Counts the triangle into the bins it may cover (unless it is small: raster_small.glsl draws it
// apart) and widens their depth ranges either way, so that the subintervals of a bin are the
// same whichever path draws each of its triangles.
void bin_triangle(RasterTri t, bool small) {
    uvec2 b_lo = t.box_min / uint(BIN_SIZE);
    uvec2 b_hi = t.box_max / uint(BIN_SIZE);
    for (uint by = b_lo.y; by <= b_hi.y; ++by) {
        for (uint bx = b_lo.x; bx <= b_hi.x; ++bx) {
            uvec2 lo = max(uvec2(bx, by) * uint(BIN_SIZE), t.box_min);
            uvec2 hi = min(uvec2(bx, by) * uint(BIN_SIZE) + uint(BIN_SIZE - 1), t.box_max);
            vec2 inv;
            if (!rect_overlaps(t, lo, hi, inv)) continue;
            uint bin = by * raster.size.z + bx;
            if (!small) atomicAdd(bins[bin].x, 1u);
            atomicMin(bin_range[2u * bin], floatBitsToUint(1.0 / inv.y));
            atomicMin(bin_range[2u * bin + 1u], ~floatBitsToUint(1.0 / inv.x));
        }
    }
}

void emit(ivec2 a, ivec2 b, ivec2 c, float iza, float izb, float izc, uint tri) {
    int64_t area = doubled_area(a, b, c);
    if (area == 0l) return;
    if (area < 0l) {
        ivec2 tv = b;
        b = c;
        c = tv;
        float tz = izb;
        izb = izc;
        izc = tz;
    }
    ivec2 mn = min(a, min(b, c));
    ivec2 mx = max(a, max(b, c));
    ivec2 lo, hi;
    if (!centres_within(mn, mx, lo, hi)) return;
    uint index = atomicAdd(stats[STAT_RECORDS_REQUESTED], 1u);
    if (index >= raster.caps.x) return;
    uvec2 ulo = uvec2(lo);
    uvec2 uhi = uvec2(hi);
    uvec4 r0 = uvec4(uvec2(a), uvec2(b));
    uvec4 r1 = uvec4(uvec2(c), floatBitsToUint(iza), floatBitsToUint(izb));
    uvec4 r2 = uvec4(floatBitsToUint(izc), tri, ulo.x | (ulo.y << 16), uhi.x | (uhi.y << 16));
    records[3u * index] = r0;
    records[3u * index + 1u] = r1;
    records[3u * index + 2u] = r2;
    bool small = extent_is_small(mn, mx);
    if (small) {
        uint s = atomicAdd(stats[STAT_SMALL_RECORDS], 1u);
        if (s < raster.caps.x) small_records[s] = index;
    }
    bin_triangle(unpack_record(r0, r1, r2), small);
}

// The pipeline for the triangles that cross the near plane or a guard-band plane (the clip
// list of cull_triangles.comp), with the clipping code; the other one, for the rest (almost
// every triangle), carries none of it: on lavapipe a kernel pays for the code compiled into
// it, taken or not.
layout(constant_id = 0) const bool CLIPPING = false;

void main() {
    uint count = CLIPPING ? stats[STAT_TRIANGLES_CLIPPED] : stats[STAT_TRIANGLES_PLAIN];
    if (gl_GlobalInvocationID.x >= min(count, raster.caps.z)) return;
    // The clip list fills the kept list's buffer from its end (cull_triangles.comp).
    uint tri = kept_triangles[CLIPPING ? raster.caps.z - 1u - gl_GlobalInvocationID.x : gl_GlobalInvocationID.x];
    uint tagged = tri;
    if ((raster.peel.z & FLAG_TAG_SPECULAR) != 0u) {
        uint kind = material_at(triangle_at(tri).w).kind;
        if (kind == MATERIAL_MIRROR || kind == MATERIAL_REFRACTOR) tagged |= SPECULAR_TAG;
    }

    vec3 poly[MAX_POLY];
    for (int i = 0; i < 3; ++i) {
        vec3 v = view_vertex(tri_geometry_at(3u * tri + uint(i)).xyz);
        if (any(isnan(v)) || any(isinf(v))) return;
        poly[i] = v;
    }
    if (!CLIPPING) {
        // Inside every plane (cull_triangles.comp computed the same distances).
        emit(snap(poly[0]), snap(poly[1]), snap(poly[2]), 1.0 / poly[0].z, 1.0 / poly[1].z, 1.0 / poly[2].z, tagged);
        return;
    }

    // Which planes each vertex is outside of.
    uint outside_any = 0u;
    uint outside_all = 31u;
    for (int i = 0; i < 3; ++i) {
        uint mask = outside_planes(poly[i]);
        outside_any |= mask;
        outside_all &= mask;
    }
    if (outside_all != 0u) return;  // wholly behind the near plane or beyond one guard plane

    int n = 3;
    if (outside_any != 0u) {
        atomicAdd(stats[STAT_CLIPPED_TRIANGLES], 1u);
        for (int p = 0; p < 5; ++p) {
            if ((outside_any & (1u << p)) == 0u) continue;
            vec3 next[MAX_POLY];
            int m = 0;
            for (int i = 0; i < n; ++i) {
                vec3 a = poly[i];
                vec3 b = poly[(i + 1) % n];
                float da = plane_distance(p, a);
                float db = plane_distance(p, b);
                if (da >= 0.0) next[m++] = a;
                if ((da >= 0.0) != (db >= 0.0)) {
                    next[m++] = da >= 0.0 ? clip_edge(p, a, da, b, db) : clip_edge(p, b, db, a, da);
                }
            }
            n = m;
            if (n < 3) return;
            for (int i = 0; i < n; ++i) poly[i] = next[i];
        }
    }

    ivec2 s0 = snap(poly[0]);
    float iz0 = 1.0 / poly[0].z;
    ivec2 prev = snap(poly[1]);
    float iz_prev = 1.0 / poly[1].z;
    for (int i = 2; i < n; ++i) {
        ivec2 cur = snap(poly[i]);
        float iz_cur = 1.0 / poly[i].z;
        emit(s0, prev, cur, iz0, iz_prev, iz_cur, tagged);
        prev = cur;
        iz_prev = iz_cur;
    }
}
