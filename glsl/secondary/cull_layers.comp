#version 460
// Pass `secondary/cull_layers`: culls 2 and 3 of the paper's section 3.3 on cluster
// `params.cluster`'s layered image, as a post-process of the peeled layers (cull 1, the near
// plane at the closest cluster point, is the rasterizer's near plane). Cull 2 drops texels closer
// to the viewpoint than the cluster's own surface at that pixel (secondary/cluster_surface.comp);
// cull 3 drops texels whose triangle faces away from every ray direction of the cluster's cone
// (a back-face cull over a cone; reflection clusters only, since rays inside a refracting solid
// reach back faces). The kept texels are compacted nearest first; `stats` counts what each cull
// removed. Recorded by engine/src/secondary/culls.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "common/scene.glsl"
#include "common/layers.glsl"
#define CLUSTERS_SET 1
#define CLUSTERS_BINDING 0
#include "common/clusters.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, set = 1, binding = 1) buffer ClusterLayers { uint64_t cluster_layers[]; };
layout(std430, set = 1, binding = 2) readonly buffer SurfaceDepth { uint surface_depth[]; };
// [0] texels before, [1] removed by cull 2, [2] removed by cull 3, [3] texels after.
layout(std430, set = 1, binding = 3) buffer CullStats { uint cull_stats[]; };

layout(push_constant) uniform CullParams {
    uint cluster;
    uint size;
    uint layers;
    uint records;
    uint flags;
    uint _pad0;
    uint _pad1;
    uint _pad2;
} params;

#define CULL_SURFACE 1u
#define CULL_NORMAL_CONE 2u

// The triangle's geometric normal, turned to the side its vertex normals point to (as
// shading.glsl's surface_at decides front and back).
vec3 oriented_normal(uint tri) {
    uvec4 t = triangles[tri];
    vec3 a = tri_geometry[3u * tri].xyz, b = tri_geometry[3u * tri + 1u].xyz, c = tri_geometry[3u * tri + 2u].xyz;
    vec3 ng = cross(b - a, c - a);
    if (!(dot(ng, ng) > 0.0)) return vec3(0.0);
    ng = normalize(ng);
    vec3 n = vertices[t.x].normal_v.xyz + vertices[t.y].normal_v.xyz + vertices[t.z].normal_v.xyz;
    return dot(ng, n) < 0.0 ? -ng : ng;
}

void main() {
    uvec2 px = gl_GlobalInvocationID.xy;
    if (px.x >= params.size || px.y >= params.size) return;
    Cluster c = clusters[params.cluster];
    uint p = px.y * params.size + px.x;
    uint base = p * params.layers;
    uint sd = surface_depth[p];
    float surface = sd == 0xffffffffu ? -1.0 : uintBitsToFloat(sd);
    bool cone = (params.flags & CULL_NORMAL_CONE) != 0u && c.info.y == CLUSTER_REFLECT;
    // Every ray of the cluster lies within angle theta of forward (cos theta = right.w); a
    // triangle whose normal is within 90 - theta of forward faces away from all of them.
    float cos_theta = clamp(c.right.w, -1.0, 1.0);
    float sin_theta = sqrt(max(0.0, 1.0 - cos_theta * cos_theta));
    uint kept = 0u, before = 0u, by_surface = 0u, by_cone = 0u;
    for (uint k = 0u; k < params.layers; ++k) {
        uint64_t t = cluster_layers[base + k];
        if (layer_is_empty(t)) break;
        before++;
        float d = layer_depth(t);
        if ((params.flags & CULL_SURFACE) != 0u && surface > 0.0 && d < surface * (1.0 - 1e-3)) {
            by_surface++;
            continue;
        }
        if (cone && cos_theta > 0.0 && dot(oriented_normal(layer_triangle(t)), c.forward.xyz) > sin_theta + 1e-3) {
            by_cone++;
            continue;
        }
        cluster_layers[base + kept] = t;
        kept++;
    }
    for (uint k = kept; k < before; ++k) cluster_layers[base + k] = LAYER_EMPTY;
    if (before > 0u) {
        atomicAdd(cull_stats[0], before);
        atomicAdd(cull_stats[1], by_surface);
        atomicAdd(cull_stats[2], by_cone);
        atomicAdd(cull_stats[3], kept);
    }
}
