#version 460
// Raster pass 0a (engine/src/primary/raster.rs): one invocation per chunk of 64 consecutive
// triangles of the BVH order (neighbours in space, so their box is tight): a chunk whose box
// lies wholly behind the near plane, beyond a guard-band plane or beyond an image side (widened
// by a pixel) holds no triangle that can cover a pixel of the view, and goes before any of its
// triangles is read. The chunks kept are listed for cull_triangles.comp, dispatched indirectly
// for as many: a virtual viewpoint sees a part of the scene.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#define PRIMARY_SET 0
#include "primary/raster_common.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 1) buffer Stats { uint stats[]; };
// Per chunk: its box's min and max (GpuScene::chunk_bounds).
layout(std430, set = 0, binding = 2) readonly buffer ChunkBounds { vec4 chunk_bounds[]; };
layout(std430, set = 0, binding = 3) writeonly buffer KeptChunks { uint kept_chunks[]; };

layout(push_constant) uniform CullChunksParams {
    uint chunks;
    uint _pad0, _pad1, _pad2;
} params;

void main() {
    uint chunk = gl_GlobalInvocationID.x;
    if (chunk >= params.chunks) return;
    vec3 lo = chunk_bounds[2u * chunk].xyz, hi = chunk_bounds[2u * chunk + 1u].xyz;
    float sx = raster.right.w * (1.0 + 2.0 / float(raster.size.x));
    float sy = raster.up.w * (1.0 + 2.0 / float(raster.size.y));
    uint outside_all = 511u;
    for (uint k = 0u; k < 8u; ++k) {
        vec3 v = view_vertex(vec3((k & 1u) != 0u ? hi.x : lo.x, (k & 2u) != 0u ? hi.y : lo.y, (k & 4u) != 0u ? hi.z : lo.z));
        uint mask = outside_planes(v);
        if (v.x > sx * v.z) mask |= 32u;
        if (v.x < -sx * v.z) mask |= 64u;
        if (v.y > sy * v.z) mask |= 128u;
        if (v.y < -sy * v.z) mask |= 256u;
        outside_all &= mask;
    }
    // A box with a non-finite corner compares false everywhere: kept.
    if (outside_all != 0u) return;
    kept_chunks[atomicAdd(stats[STAT_CHUNKS_KEPT], 1u)] = chunk;
}
