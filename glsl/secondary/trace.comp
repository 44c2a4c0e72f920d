#version 460
// Pass `secondary/trace`: for cluster `params.cluster` in turn, the marked pixels' lens rays are
// traced again through the camera's layers (storing 100 hits a pixel would not fit in memory);
// each specular hit that this cluster owns sends its reflected or refracted ray against the
// cluster's layered image, and the result, weighted, is added to the pixel. Diffuse secondary
// hits take their shading, specular ones the environment in the reflected direction, misses the
// environment (DESIGN.md's one-bounce rule). Recorded by engine/src/secondary/trace.rs.
//
// Every (pixel, sample) is added by exactly one cluster, in cluster order, by the invocation
// that owns the pixel: the image is deterministic.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "secondary/cluster_trace.glsl"

vec3 secondary_radiance(vec3 o, vec3 d) {
    // The ray starts nudged off its surface; t_min keeps it off that surface's own triangles.
    SecondaryHit h = trace_cluster_ray(clusters[params.cluster], o, d, 1e-5);
    if (!h.hit) return env_radiance(d);
    vec2 uv = h.exact ? vec2(h.u, h.v) : plane_barycentrics(h.tri, o, d, h.t, 1.0);
    Surface s = surface_at(h.tri, uv.x, uv.y, d);
    Material m = materials[s.material];
    if (!is_specular(m)) return shade_diffuse(s, m);
    return env_radiance(reflect(d, s.normal));
}

void main() {
    if (!tile_has_mark(params.cluster)) return;
    bound_tile();
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) {
        flush_lens_tallies();
        return;
    }
    uint index = pixel.y * scene.image.x + pixel.x;
    uint c = params.cluster;
    if ((marks[2u * index + (c >> 5)] & (1u << (c & 31u))) == 0u) {
        flush_lens_tallies();
        return;
    }
    vec4 sum = accum[index];
    PixelSamples ps = pixel_samples(pixel, params.sample_count);
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        PrimaryHit h = trace_primary_sample(ps, s);
        SpecularRays r;
        if (!specular_hit(h, r)) continue;
        vec3 col = vec3(0.0);
        for (uint i = 0u; i < ray_count(r); ++i) {
            vec3 d = ray_dir(r, i);
            if (assign_cluster(h.surface.position, d) != c) continue;
            col += ray_weight(r, i, specular_weight(h.surface, materials[h.surface.material])) * secondary_radiance(offset_origin(h.surface, ray_through(r, i)), d);
        }
        if (any(isnan(col)) || any(isinf(col))) {
            sum.a += 1.0;
        } else {
            sum.rgb += col;
        }
    }
    accum[index] = sum;
    flush_lens_tallies();
    flush_secondary_tallies();
}
