#version 460
// Pass `secondary/specular_pixels` (engine/src/secondary/classify.rs): the specular pixels of the
// camera's layer 0, the first step of the classification (the paper's section 3.2). Per output
// pixel, the layer-0 texel at (x + margin, y + margin); if its triangle is a mirror or a
// refractor, the pinhole ray through the pixel centre is intersected exactly with that triangle
// (the ray/plane point if it misses by a hair), and a record per specular ray keeps the surface
// point and the ray's direction (reflected; refracted, or reflected under total internal
// reflection; for glass in the Fresnel mode two records, reflected and refracted, but one with
// FLAG_FRESNEL_PAIRED, whose refracted ray's cluster owns both rays: the refracted, or the
// reflected under total internal reflection).
//
// MODE_COUNT only counts them, so that the records can be sized to the count (its pipeline is
// built with COUNT_ONLY, which leaves the records' code out of it); MODE_WRITE writes
// the records (in any order: everything downstream is order-independent) and gathers, per
// polyhedron face, the pixel count, the fixed-point sums and the bounds of the features.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#include "secondary/classify.glsl"
#include "common/sampling.glsl"
#include "common/camera.glsl"
#include "common/shading.glsl"
#include "common/bvh.glsl"
#include "common/subgroup.glsl"

// The pipeline of MODE_COUNT (pass `secondary/specular_count`).
layout(constant_id = 20) const bool COUNT_ONLY = false;

void main() {
    uvec2 px = gl_GlobalInvocationID.xy;
    if (px.x >= params.width || px.y >= params.height) return;
    uint lp = (px.y + params.margin) * params.layer_width + (px.x + params.margin);
    uint64_t texel = layers[lp * params.layers_per_pixel];
    if (layer_is_empty(texel)) return;
    uint tri = layer_triangle(texel);
    if (tri >= scene.counts.y) return;
    Material m = material_at(triangle_at(tri).w);
    if (!is_specular(m)) return;
    // One record per specular ray: two for glass in the Fresnel mode (reflected and refracted,
    // unless totally reflected), decided from the same point as the records themselves.
    bool fresnel_glass = m.kind == MATERIAL_REFRACTOR && (scene.counts.w & FLAG_FRESNEL) != 0u;
    bool paired = (scene.counts.w & FLAG_FRESNEL_PAIRED) != 0u;
    uint records = fresnel_glass && !paired ? 2u : 1u;
    if (COUNT_ONLY || params.mode == MODE_COUNT) {
        ADD_OVER_SUBGROUP(work.total, records);
        return;
    }

    vec3 o = scene.cam_position.xyz;
    // View-axis component 1: the ray parameter is the view depth, as the layer texel's.
    vec3 dir = pinhole_dir(vec2(px) + 0.5);
    float th, u, v;
    bool exact = texel_point(tri, o, dir, layer_depth(texel), th, u, v);
    vec3 ndir = normalize(dir);
    Surface s = surface_at(tri, u, v, ndir);
    if (!exact) s.position = o + dir * th;
    SpecularRays rays = specular_rays(s, m, ndir);
    // A totally reflected glass pixel has one ray but was counted for two: the spare record
    // is written invalid, so that every counted slot holds a record.
    uint slot;
    RESERVE_OVER_SUBGROUP(work.total, records, slot);
    for (uint i = 0u; i < records; ++i) {
        if (slot + i >= params.point_count) return;
        // Paired, the one record is of the ray that owns the pair (the last).
        uint k = fresnel_glass && paired ? rays.count - 1u : i;
        write_record(slot + i, s.position, px.y * params.width + px.x, ray_dir(rays, k), ray_through(rays, k) ? CLUSTER_REFRACT : CLUSTER_REFLECT, k < rays.count);
    }
}
