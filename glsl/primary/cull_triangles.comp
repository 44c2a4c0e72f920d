#version 460
// Raster pass 0b (engine/src/primary/raster.rs): one invocation per triangle of the chunks that
// cull_chunks.comp kept (a workgroup a chunk, dispatched indirectly) keeps those
// that can cover a pixel of the view, so that the setup (raster_setup.comp, the costliest code
// per triangle) runs for them alone, dispatched indirectly: a virtual viewpoint sees a part of
// the scene, and on lavapipe a culled triangle in a dispatch still costs its whole setup. A
// triangle goes when its three vertices lie behind the near plane, or beyond one side plane of
// the image (widened by a pixel: a triangle beyond it covers no pixel centre, snapped or not),
// or, for a virtual viewpoint's cull 3 (raster.cull), when it faces away from every ray of the
// view's cone, or when it lies inside the near and guard-band planes and its snapped bounds hold
// no pixel centre (the setup would find that only after its own work). What it keeps goes to
// one of two lists: the few triangles that cross the near plane or the guard band to the setup
// pipeline that clips, the rest to the one without that code.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#define PRIMARY_SET 1
#include "common/scene.glsl"
#include "primary/raster_common.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 1, binding = 1) buffer Stats { uint stats[]; };
layout(std430, set = 1, binding = 2) writeonly buffer KeptTriangles { uint kept_triangles[]; };
// The chunks of 64 triangles cull_chunks.comp kept: one workgroup each.
layout(std430, set = 1, binding = 3) readonly buffer KeptChunks { uint kept_chunks[]; };

// Cull 3 of a virtual viewpoint: whether the triangle faces away from every ray of the view's
// cone. Its geometric normal is turned to the side its vertex normals point to (`orientation`,
// 1 or -1, computed on the host as shading.glsl's surface_at decides front and back: three
// gathers of vertex normals fewer a triangle); a degenerate triangle is never culled here.
bool faces_away(vec3 a, vec3 b, vec3 c, float orientation) {
    if (!(raster.cull.w < 2.0)) return false;
    vec3 ng = cross(b - a, c - a);
    if (!(dot(ng, ng) > 0.0)) return false;
    ng = normalize(ng) * orientation;
    return dot(ng, raster.cull.xyz) > raster.cull.w;
}

// Whether the snapped triangle covers the centre of pixel q by the raster's own rule: oriented
// as the setup orients it (raster_setup.comp, emit: a degenerate triangle gives no record), then
// raster_common.glsl's edge test over the one-pixel rectangle.
bool covers_centre(ivec2 a, ivec2 b, ivec2 c, ivec2 q) {
    int64_t area = doubled_area(a, b, c);
    if (area == 0l) return false;
    ivec2 v[3] = area < 0l ? ivec2[3](a, c, b) : ivec2[3](a, b, c);
    ivec2 ab[3];
    int64_t k[3];
    return edges_reach_rect(v, uvec2(q), uvec2(q), ab, k);
}

void main() {
    uint tri = kept_chunks[gl_WorkGroupID.x] * 64u + gl_LocalInvocationIndex;
    if (tri >= raster.caps.z) return;
    vec3 p[3], v[3];
    uint outside_all = 31u, beyond_side = 15u, clip_any = 0u, clip_all = 31u;
    // The image's side slopes, a pixel wider.
    float sx = raster.right.w * (1.0 + 2.0 / float(raster.size.x));
    float sy = raster.up.w * (1.0 + 2.0 / float(raster.size.y));
    float orientation = 1.0;
    for (int i = 0; i < 3; ++i) {
        vec4 g = tri_geometry_at(3u * tri + uint(i));
        p[i] = g.xyz;
        if (i == 0) orientation = g.w;
        v[i] = view_vertex(p[i]);
        uint side = 0u;
        if (v[i].x > sx * v[i].z) side |= 1u;
        if (v[i].x < -sx * v[i].z) side |= 2u;
        if (v[i].y > sy * v[i].z) side |= 4u;
        if (v[i].y < -sy * v[i].z) side |= 8u;
        beyond_side &= side;
        // The setup's own planes (near, guard band), computed as it computes them.
        uint planes = outside_planes(v[i]);
        clip_any |= planes;
        clip_all &= planes;
    }
    // A vertex that is not finite is left to the setup, which drops the triangle.
    if (beyond_side != 0u || clip_all != 0u) return;
    if (faces_away(p[0], p[1], p[2], orientation)) {
        atomicAdd(stats[STAT_CONE_CULLED], 1u);
        return;
    }
    if (clip_any == 0u) {
        // Inside every plane, the setup snaps the vertices as they are: a triangle whose snapped
        // bounds hold no pixel centre gives it no record (most of a detailed mesh in a small
        // cluster image), and goes here instead, by the same bits. After cull 3, which so counts
        // what it removes of every triangle in the view.
        bool finite = true;
        for (int i = 0; i < 3; ++i) finite = finite && !any(isnan(v[i])) && !any(isinf(v[i]));
        ivec2 a = snap(v[0]), b = snap(v[1]), c = snap(v[2]);
        ivec2 lo, hi;
        if (finite) {
            if (!centres_within(min(a, min(b, c)), max(a, max(b, c)), lo, hi)) return;
            // Bounds that hold a single pixel centre: the triangle covers it or gives no
            // fragment at all. In a small cluster image most triangles of a detailed mesh are
            // of this kind, and about half miss their centre; tested here, they cost no setup,
            // no bin and no walk of the small raster, and widen no bin's depth range.
            if (all(equal(lo, hi)) && !covers_centre(a, b, c, lo)) return;
        }
    }
    atomicAdd(stats[STAT_TRIANGLES_KEPT], 1u);
    if (clip_any != 0u) {
        // The clip list, from the buffer's end, for the setup pipeline with the clipping code.
        kept_triangles[raster.caps.z - 1u - atomicAdd(stats[STAT_TRIANGLES_CLIPPED], 1u)] = tri;
    } else {
        kept_triangles[atomicAdd(stats[STAT_TRIANGLES_PLAIN], 1u)] = tri;
    }
}
