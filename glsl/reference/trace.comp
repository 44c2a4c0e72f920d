#version 460
// Reference tracer (ground truth): every lens sample of every pixel traced against the scene's
// BVH with exact intersections, through the same camera, sampler and shading as the image-space
// tracer, with the one-bounce rule of engine/ARCHITECTURE.md. Recorded by engine/src/reference/mod.rs; one
// dispatch covers samples [sample_begin, sample_end) of every pixel, adding them to `accum` in
// sample order so that a render is bit-for-bit repeatable however it is split.
#extension GL_GOOGLE_include_directive : require

#include "common/scene.glsl"
#include "common/sampling.glsl"
#include "common/camera.glsl"
#include "common/shading.glsl"
#include "common/bvh.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// rgb: sum of sample radiance; a: count of samples whose radiance was not finite (set to 0).
layout(std430, set = 1, binding = 0) buffer Accum { vec4 accum[]; };

layout(push_constant) uniform TraceParams {
    uint sample_begin;
    uint sample_end;
    uint sample_count;  // total lens samples per pixel
    uint row_begin;     // first image row of this dispatch (a band of rows when rays are costly)
} params;

const float T_MAX = 3.0e38;

// Radiance of a specular ray leaving a surface: the one-bounce rule (engine/ARCHITECTURE.md).
vec3 secondary_radiance(vec3 o, vec3 d) {
    RayHit hit;
    if (!bvh_closest_hit(o, d, 0.0, T_MAX, hit)) return env_radiance(d);
    Surface s = surface_at(hit.tri, hit.u, hit.v, d);
    Material m = materials[s.material];
    if (!is_specular(m)) return shade_diffuse(s, m);
    // The bounce budget is spent: a second specular surface shows the environment in its
    // reflected direction.
    return env_radiance(reflect(d, s.normal));
}

// Radiance along a camera ray with at most one specular bounce (two rays at glass in the
// Fresnel mode, one reflected and one refracted).
vec3 radiance(Ray ray) {
    RayHit hit;
    if (!bvh_closest_hit(ray.origin, ray.dir, 0.0, T_MAX, hit)) return env_radiance(ray.dir);
    Surface s = surface_at(hit.tri, hit.u, hit.v, ray.dir);
    Material m = materials[s.material];
    if (!is_specular(m)) return shade_diffuse(s, m);
    SpecularRays r = specular_rays(s, m, ray.dir);
    vec3 w = specular_weight(s, m);
    vec3 c = vec3(0.0);
    for (uint i = 0u; i < r.count; ++i) {
        c += ray_weight(r, i, w) * secondary_radiance(offset_origin(s, ray_through(r, i)), ray_dir(r, i));
    }
    return c;
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy + uvec2(0u, params.row_begin);
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) return;
    uint index = pixel.y * scene.image.x + pixel.x;
    vec4 sum = params.sample_begin == 0u ? vec4(0.0) : accum[index];
    PixelSamples ps = pixel_samples(pixel, params.sample_count);
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        vec2 lens, image_point;
        camera_sample(ps, s, lens, image_point);
        vec3 c = radiance(thin_lens_ray(lens, image_point));
        if (any(isnan(c)) || any(isinf(c))) {
            sum.a += 1.0;
        } else {
            sum.rgb += c;
        }
    }
    accum[index] = sum;
}
