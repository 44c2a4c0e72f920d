#version 460
// dofray view's present pass, where the surface allows storage use of its images: the linear
// image (the accumulation's mean) tone-mapped as image_io::tonemap_srgb8 does (sRGB curve,
// exposure 1, rounded to 8 bits), the readout's mask over it (1: darkened box, 2: text), written
// into the swapchain image. Compiled at start-up by tools/src/view/present_compute.rs.

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// No format qualifier: the swapchain's B8G8R8A8 has none in GLSL
// (shaderStorageImageWriteWithoutFormat).
layout(set = 0, binding = 0) uniform writeonly image2D target;
layout(std430, set = 0, binding = 1) readonly buffer Linear { float linear[]; };
layout(std430, set = 0, binding = 2) readonly buffer Mask { uint mask[]; };

layout(push_constant) uniform PresentParams {
    uint width;
    uint height;
} params;

float srgb(float v) {
    v = (isnan(v) || isinf(v)) ? 0.0 : clamp(v, 0.0, 1.0);
    return v <= 0.0031308 ? 12.92 * v : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= params.width || p.y >= params.height) return;
    uint i = p.y * params.width + p.x;
    vec3 c = vec3(linear[3u * i], linear[3u * i + 1u], linear[3u * i + 2u]);
    // The bytes the PNG gets: floor(s * 255 + 0.5).
    vec3 bytes = floor(vec3(srgb(c.r), srgb(c.g), srgb(c.b)) * 255.0 + 0.5);
    uint m = (mask[i >> 2u] >> (8u * (i & 3u))) & 0xffu;
    if (m == 1u) bytes = floor(bytes / 4.0);
    if (m == 2u) bytes = vec3(255.0);
    imageStore(target, ivec2(p), vec4(bytes / 255.0, 1.0));
}
