#version 460
// Pass `primary/specular_blocks` (engine/src/primary/tile_classes.rs), after the camera's
// layered image, before primary/tile_classes: per block of SPECULAR_BLOCK x SPECULAR_BLOCK
// pixels of the layered image (guard band included), whether any of its layer texels holds a
// mirror or a refractor. One invocation per block.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "primary/lens_trace.glsl"
#include "primary/tile_classes.glsl"

layout(std430, set = 1, binding = 4) writeonly buffer SpecularBlocks { uint specular_blocks[]; };

void main() {
    uvec2 blocks = specular_block_grid();
    uint b = gl_GlobalInvocationID.x;
    if (b >= blocks.x * blocks.y) return;
    uvec2 first = uvec2(b % blocks.x, b / blocks.x) * SPECULAR_BLOCK;
    uvec2 last = min(first + SPECULAR_BLOCK, uvec2(LAYER_SIZE));
    uint found = 0u;
    for (uint y = first.y; y < last.y; ++y) {
        for (uint x = first.x; x < last.x; ++x) {
            uint p = y * params.layer_width + x;
            for (uint k = 0u; k < params.layers_per_pixel; ++k) {
                uint64_t t = camera_layer(p * params.layers_per_pixel + k);
                if (layer_is_empty(t)) break;
                uint kind = material_at(triangle_at(layer_triangle(t)).w).kind;
                if (kind == MATERIAL_MIRROR || kind == MATERIAL_REFRACTOR) found = 1u;
            }
        }
    }
    specular_blocks[b] = found;
}
