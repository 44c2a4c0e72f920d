#version 460
// Pass `secondary/surface_points` (engine/src/secondary/culls.rs): once the specular pixels are
// clustered, what cull 2 still needs of each record, its surface point and its cluster, in 16
// bytes instead of the classification's 32, so that the records' buffer goes before the
// cluster images come. Workgroups are laid out in rows of at most ROW_GROUPS, so that any
// number of records fits the device's dispatch limits.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

// Mirrors `SpecularPixel` of glsl/secondary/classify.glsl (the classification writes them).
struct SpecularPixelRecord {
    vec3 position;
    uint pixel;
    vec3 direction;
    uint state;  // bit 2 valid, bits 8-31 cluster
};

layout(std430, set = 0, binding = 0) readonly buffer SpecularPixels { SpecularPixelRecord records[]; };
// xyz: the surface point; w: its cluster's index as bits, ~0 for a record not clustered.
layout(std430, set = 0, binding = 1) writeonly buffer SurfacePoints { vec4 points[]; };

layout(push_constant) uniform SurfacePointsParams {
    uint records;
    uint row_groups;  // workgroups along x
    uint _pad0;
    uint _pad1;
} params;

void main() {
    uint i = (gl_WorkGroupID.y * params.row_groups + gl_WorkGroupID.x) * 64u + gl_LocalInvocationIndex;
    if (i >= params.records) return;
    SpecularPixelRecord r = records[i];
    uint cluster = (r.state & 4u) != 0u ? (r.state >> 8) : 0xffffffffu;
    points[i] = vec4(r.position, uintBitsToFloat(cluster));
}
