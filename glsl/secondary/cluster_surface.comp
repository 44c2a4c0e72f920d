#version 460
// Pass `secondary/cluster_surface`: the depth of cluster `params.cluster`'s own surface in its
// virtual view, per pixel of its layered image, for cull 2 before the image is peeled (the paper's section 3.3: fragments
// closer to the viewpoint than the cluster's surface at that pixel cannot be hit by its
// secondary rays, which leave that surface going away from the viewpoint). The members (the
// classification's specular pixels) are splatted with an atomic min of their depth bits; pixels
// no member lands on keep +inf and cull nothing. Recorded by engine/src/secondary/culls.rs.
#extension GL_GOOGLE_include_directive : require

#define CLUSTERS_SET 0
#define CLUSTERS_BINDING 0
#include "common/clusters.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

// The specular pixels' surface points and clusters (secondary/surface_points.comp): xyz the
// point, w the cluster's index as bits.
layout(std430, set = 0, binding = 1) readonly buffer SurfacePoints { vec4 points[]; };
layout(std430, set = 0, binding = 2) buffer SurfaceDepth { uint surface_depth[]; };

layout(push_constant) uniform CullParams {
    uint cluster;
    uint size;        // the cluster image is size x size
    uint records;     // specular pixel records
    uint _pad0;
} params;

void main() {
    // A 2D grid of 64-wide groups (Recorder::dispatch_linear): a frame's specular records can
    // need more groups than maxComputeWorkGroupCount[0] allows in one row.
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x + gl_GlobalInvocationID.x;
    if (i >= params.records) return;
    vec4 r = points[i];
    if (floatBitsToUint(r.w) != params.cluster) return;
    Cluster c = clusters[params.cluster];
    vec3 q = r.xyz - c.eye.xyz;
    float z = dot(q, c.forward.xyz);
    if (!(z > 0.0)) return;
    float t = c.forward.w;
    vec2 uv = vec2((dot(q, c.right.xyz) / (t * z) + 1.0) * 0.5, (1.0 - dot(q, c.up.xyz) / (t * z)) * 0.5) * float(params.size);
    ivec2 px = ivec2(floor(uv));
    if (px.x < 0 || px.y < 0 || px.x >= int(params.size) || px.y >= int(params.size)) return;
    atomicMin(surface_depth[uint(px.y) * params.size + uint(px.x)], floatBitsToUint(z));
}
