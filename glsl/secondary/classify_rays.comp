#version 460
// Pass `secondary/classify_rays` (engine/src/secondary/classify.rs): the first step of a later
// bounce's classification (engine/src/secondary/bounces.rs), in place of
// secondary/specular_pixels.comp: the bounce's queued rays are its records, record i the ray
// i of the queue (its `pixel` field the ray's index, so that the cluster found for the record
// is that of the ray), each with its origin, direction and kind (CLUSTER_REFRACT for a ray
// that passed through a surface or travels inside a volume: it may meet back faces), and their
// polyhedron faces' statistics. One invocation per ray, `params.point_count` of them.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#define CLASSIFY_BOUNCE_RAYS
#include "secondary/classify.glsl"
#include "common/queued_ray.glsl"

layout(std430, set = 1, binding = 0) readonly buffer BounceRays {
    uint ray_count;
    uint _ray_pad0, _ray_pad1, _ray_pad2;
    QueuedRay rays[];
};

void main() {
    uint i = point_index();
    if (i >= params.point_count) return;
    QueuedRay r = rays[i];
    ADD_OVER_SUBGROUP(work.total, 1u);
    write_record(i, r.origin_slot.xyz, i, r.dir.xyz, floatBitsToUint(r.weight.w) & STATE_KIND_MASK, true);
}
