#version 460
// Pass `primary/shade_texels` (engine/src/primary/texel_shading.rs; `LayeredSettings::
// shade_texels` = n above 0): the shading of every diffuse texel of the camera's layers, once,
// for the primary trace's diffuse hits to read (Lee et al.'s layered image keeps shaded
// texels). Per texel, the mean over n x n points of its pixel of the shading of its triangle at
// the pinhole ray's point (the ray through that point of the pixel, met exactly, or on the
// triangle's plane, clamped into it, where the ray misses it by the edge): what the lens rays
// that meet the texel would see to the resolution of a pixel, box-filtered as the output is.
// The diffuse model does not depend on the view, so every lens ray may share it. Specular
// texels are left alone (their lens rays go to the clusters). One invocation per pixel of the
// guard-banded layer image.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#include "common/scene.glsl"
#include "common/layers.glsl"
#include "common/sampling.glsl"
#include "common/camera.glsl"
#include "common/shading.glsl"
#include "common/bvh.glsl"

layout(std430, set = 1, binding = 0) readonly buffer CameraLayers { uint64_t layers[]; };
// rgb as f16: r, g in .x, b in the low half of .y.
layout(std430, set = 1, binding = 1) writeonly buffer TexelShade { uvec2 texel_shade[]; };

// Host mirror: `primary::texel_shading::ShadeTexelsParams`.
layout(push_constant) uniform ShadeTexelsParams {
    uint layer_width;
    uint layer_height;
    uint layers_per_pixel;
    uint margin;       // output pixel (x, y) is layer pixel (x + margin, y + margin)
    uint subsamples;   // n: n x n points a pixel
    uint _pad0, _pad1, _pad2;
} params;

// Barycentrics (of vertices 1 and 2) of the point where the ray o + t dir meets triangle tri:
// exact where it meets it, else its plane's point clamped into the triangle.
vec2 pinhole_barycentrics(uint tri, vec3 o, vec3 dir) {
    float th, u, v;
    if (bvh_triangle(bvh_ray(o, dir), tri, 0.0, BVH_FLT_MAX, th, u, v)) return vec2(u, v);
    vec3 a = tri_geometry[3u * tri].xyz, b = tri_geometry[3u * tri + 1u].xyz, c = tri_geometry[3u * tri + 2u].xyz;
    vec3 e1 = b - a, e2 = c - a;
    vec3 n = cross(e1, e2);
    float den = dot(n, dir);
    vec3 q = (den != 0.0 ? o + dir * (dot(n, a - o) / den) : a) - a;
    float d11 = dot(e1, e1), d12 = dot(e1, e2), d22 = dot(e2, e2);
    float det = d11 * d22 - d12 * d12;
    if (!(abs(det) > 0.0)) return vec2(1.0 / 3.0);
    u = clamp((d22 * dot(q, e1) - d12 * dot(q, e2)) / det, 0.0, 1.0);
    v = clamp((d11 * dot(q, e2) - d12 * dot(q, e1)) / det, 0.0, 1.0 - u);
    return vec2(u, v);
}

void main() {
    uvec2 lp = gl_GlobalInvocationID.xy;
    if (lp.x >= params.layer_width || lp.y >= params.layer_height) return;
    uint p = lp.y * params.layer_width + lp.x;
    vec3 o = scene.cam_position.xyz;
    uint n = max(params.subsamples, 1u);
    vec2 corner = vec2(lp) - float(params.margin);
    for (uint k = 0u; k < params.layers_per_pixel; ++k) {
        uint64_t t = layers[p * params.layers_per_pixel + k];
        if (layer_is_empty(t)) break;
        uint tri = layer_triangle(t);
        if (tri >= scene.counts.y) continue;
        Material m = materials[triangles[tri].w];
        if (is_specular(m)) continue;
        vec3 sum = vec3(0.0);
        for (uint j = 0u; j < n; ++j) {
            for (uint i = 0u; i < n; ++i) {
                vec3 dir = pinhole_dir(corner + (vec2(i, j) + 0.5) / float(n));
                vec2 uv = pinhole_barycentrics(tri, o, dir);
                sum += shade_diffuse(surface_at(tri, uv.x, uv.y, normalize(dir)), m);
            }
        }
        vec3 c = sum / float(n * n);
        texel_shade[p * params.layers_per_pixel + k] = uvec2(packHalf2x16(c.rg), packHalf2x16(vec2(c.b, 0.0)));
    }
}
