#version 460
// Pass `primary/shade_texels` (engine/src/primary/texel_shading.rs; `LayeredSettings::
// shade_texels` = n above 0): the shading of every diffuse texel of the camera's layers, once,
// for the primary trace's diffuse hits to read (Lee et al.'s layered image keeps shaded
// texels). Per texel, the mean over n x n points of its pixel of the shading of its triangle at
// the pinhole ray's point (`texel_point`: the ray through that point of the pixel, met exactly,
// or on the triangle's plane, clamped into it, where the ray misses it by the edge): what the lens rays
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
        Material m = material_at(triangle_at(tri).w);
        if (is_specular(m)) continue;
        vec3 sum = vec3(0.0);
        for (uint j = 0u; j < n; ++j) {
            for (uint i = 0u; i < n; ++i) {
                vec3 dir = pinhole_dir(corner + (vec2(i, j) + 0.5) / float(n));
                float th, u, v;
                texel_point(tri, o, dir, layer_depth(t), th, u, v);
                sum += shade_diffuse(surface_at(tri, u, v, normalize(dir)), m);
            }
        }
        vec3 c = sum / float(n * n);
        texel_shade[p * params.layers_per_pixel + k] = uvec2(packHalf2x16(c.rg), packHalf2x16(vec2(c.b, 0.0)));
    }
}
