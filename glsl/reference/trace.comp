#version 460
// Reference tracer (ground truth): every lens sample of every pixel traced against the scene's
// BVH with exact intersections, through the same camera, sampler and shading as the image-space
// tracer, with specular paths of up to `bounces` interactions (engine/ARCHITECTURE.md). Recorded by engine/src/reference/mod.rs; one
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
    uint row_end;       // one past its last row: the workgroups' rows past it belong to the next band
    uint bounces;       // specular interactions a path may take (RenderSettings::bounces), >= 1
} params;

const float T_MAX = 3.0e38;

// The branches of a Fresnel-mode path tree that wait to be followed (depth first).
#define MAX_BRANCHES 8
// Past the camera ray's first specular hit, a branch whose weight (its largest component) is
// below this is not traced: it takes the environment in its direction, as at the bounce cap;
// so does a branch that finds the stack full.
const float MIN_BRANCH_WEIGHT = 1.0 / 1024.0;
// Alpha cut-outs and blended surfaces one branch may pass straight through (not bounces);
// beyond them it takes the environment in its direction.
#define MAX_PASSES 32u

// One path of the tree: where it goes, what it carries, in which medium it travels.
struct Branch {
    vec3 origin;
    vec3 dir;
    vec3 weight;  // the product of every interaction's weight and transmittance so far
    vec3 sigma;   // absorption coefficient of the medium it travels in (0: outside)
    uint depth;   // specular interactions so far
    uint passes;  // alpha pass-throughs so far
};

float max3(vec3 v) { return max(v.x, max(v.y, v.z)); }

// Radiance along a camera ray: a specular path of up to `params.bounces` interactions
// (engine/ARCHITECTURE.md, "Specular paths"). A diffuse hit takes its shading, a miss the
// environment, and a specular hit once the budget is spent the environment in its reflected
// direction: with one bounce this is the one-bounce rule, bit for bit. Refraction into a volume
// refractor (a front face) puts the path in its medium, out of it (a back face) back outside;
// a segment in a medium is weighted by its Beer-Lambert transmittance. In the Fresnel mode a
// surface may send two rays: the branch of the larger weight is followed, the other waits on a
// stack of MAX_BRANCHES (the first hit's two rays are always both traced, as before).
vec3 radiance(Ray ray) {
    Branch stack[MAX_BRANCHES];
    uint top = 0u;
    vec3 c = vec3(0.0);
    Branch b = Branch(ray.origin, ray.dir, vec3(1.0), vec3(0.0), 0u, 0u);
    bool fresnel = (scene.counts.w & FLAG_FRESNEL) != 0u;
    for (;;) {
        for (;;) {
            RayHit hit;
            bool found = bvh_closest_hit(b.origin, b.dir, 0.0, T_MAX, hit);
            if (max3(b.sigma) > 0.0) {
                b.weight *= transmittance(b.sigma, found ? hit.t * length(b.dir) : T_MAX);
            }
            if (!found) {
                c += b.weight * env_radiance(b.dir);
                break;
            }
            Surface s = surface_at(hit.tri, hit.u, hit.v, b.dir);
            Material m = material_at(s.material);
            if ((m.flags & (MATERIAL_FLAG_ALPHA_MASK | MATERIAL_FLAG_ALPHA_BLEND)) != 0u) {
                float a = material_alpha(m, s.uv);
                bool mask = (m.flags & MATERIAL_FLAG_ALPHA_MASK) != 0u;
                bool pass = mask ? a < m.absorption.w : a <= 0.0;
                if (!pass && !mask && a < 1.0) {
                    // Blend: the part straight through waits as a branch.
                    Branch t = b;
                    t.origin = offset_origin(s, true);
                    t.weight = b.weight * (1.0 - a);
                    t.passes = b.passes + 1u;
                    if (top < MAX_BRANCHES && t.passes <= MAX_PASSES) {
                        stack[top++] = t;
                    } else {
                        c += t.weight * env_radiance(t.dir);
                    }
                    b.weight *= a;
                }
                if (pass) {
                    if (b.passes >= MAX_PASSES) {
                        c += b.weight * env_radiance(b.dir);
                        break;
                    }
                    b.origin = offset_origin(s, true);
                    b.passes += 1u;
                    continue;
                }
            }
            if (!is_specular(m)) {
                c += b.weight * shade_diffuse(s, m);
                break;
            }
            if (b.depth >= params.bounces) {
                // The bounce budget is spent: the environment in the reflected direction.
                c += b.weight * env_radiance(reflect(b.dir, s.normal));
                break;
            }
            // The one or two rays this surface sends, and their weights.
            uint n;
            vec3 d0, d1 = b.dir, w0, w1 = vec3(0.0);
            bool t0;
            if (m.kind == MATERIAL_REFRACTOR && (m.flags & MATERIAL_FLAG_THIN) != 0u) {
                // Thin-walled: straight through, tinted; in the Fresnel mode the sheet's
                // reflectance (fresnel_thin) reflects.
                vec3 tint = albedo(m, s.uv);
                if (fresnel) {
                    float f = fresnel_thin(-dot(normalize(b.dir), s.normal), m.ior);
                    n = 2u;
                    d0 = reflect(b.dir, s.normal);
                    t0 = false;
                    w0 = vec3(f);
                    w1 = tint * (1.0 - f);
                } else {
                    n = 1u;
                    d0 = b.dir;
                    t0 = true;
                    w0 = tint;
                }
            } else {
                SpecularRays r = specular_rays(s, m, b.dir);
                vec3 w = specular_weight(s, m);
                n = r.count;
                d0 = r.dir0;
                d1 = r.dir1;
                t0 = r.through0;
                w0 = ray_weight(r, 0u, w);
                w1 = ray_weight(r, 1u, w);
            }
            bool volume = m.kind == MATERIAL_REFRACTOR && (m.flags & MATERIAL_FLAG_THIN) == 0u;
            vec3 inside = s.front ? m.absorption.xyz : vec3(0.0);
            Branch c0 = Branch(offset_origin(s, t0), d0, b.weight * w0, t0 && volume ? inside : b.sigma, b.depth + 1u, b.passes);
            if (n < 2u) {
                b = c0;
                continue;
            }
            // Ray 1 always continues on the far side.
            Branch c1 = Branch(offset_origin(s, true), d1, b.weight * w1, volume ? inside : b.sigma, b.depth + 1u, b.passes);
            bool first = b.depth == 0u;
            bool follow1 = max3(c1.weight) >= max3(c0.weight);
            Branch other = follow1 ? c0 : c1;
            b = follow1 ? c1 : c0;
            if (top < MAX_BRANCHES && (first || max3(other.weight) >= MIN_BRANCH_WEIGHT)) {
                stack[top++] = other;
            } else {
                c += other.weight * env_radiance(other.dir);
            }
        }
        if (top == 0u) break;
        b = stack[--top];
    }
    return c;
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy + uvec2(0u, params.row_begin);
    if (pixel.x >= scene.image.x || pixel.y >= params.row_end) return;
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
