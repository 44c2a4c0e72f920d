#version 460
// Primary lens-ray tracing against the camera's layered image: pass `primary/trace`, recorded by
// engine/src/primary/trace.rs. The machinery is in primary/lens_trace.glsl. Diffuse hits are
// shaded; specular hits either take the environment in their specular direction (Lee et al.'s
// own limitation, with the secondary stage off) or are left to the secondary stage's clusters.
//
// The lens samples are those of the reference tracer (same sampler, same seeds, same camera), so
// the difference between the two images is the error of the image-space method alone.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "primary/lens_trace.glsl"

vec3 shade_primary(PrimaryHit h) {
    if (!h.hit) return env_radiance(h.ray.dir);
    Material m = materials[h.surface.material];
    if (!is_specular(m)) return shade_diffuse(h.surface, m);
    if ((params.flags & TRACE_SPECULAR_TO_CLUSTERS) != 0u) return vec3(0.0);
    bool through;
    vec3 d2 = specular_direction(h.surface, m, h.ray.dir, through);
    return specular_weight(h.surface, m) * env_radiance(d2);
}

void main() {
    bound_tile();
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) return;
    uint index = pixel.y * scene.image.x + pixel.x;
    vec4 sum = params.sample_begin == 0u ? vec4(0.0) : accum[index];
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        vec3 c = shade_primary(trace_primary_sample(pixel, s));
        if (any(isnan(c)) || any(isinf(c))) {
            sum.a += 1.0;
        } else {
            sum.rgb += c;
        }
    }
    accum[index] = sum;
}
