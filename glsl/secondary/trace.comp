#version 460
// Pass `secondary/trace`: the second step of a ray batch of cluster `params.cluster` (the
// paper's section 3.4): one invocation per secondary ray that secondary/spawn.comp queued,
// traced against the cluster's layered image. A diffuse hit takes its shading, a miss the
// environment; a specular hit the environment in the reflected direction (the one-bounce rule),
// or, with paths of several bounces (MULTI_BOUNCE), queues the rays it sends for the next
// bounce (engine/src/secondary/bounces.rs). Inside a volume the radiance is weighted by the
// segment's transmittance. The radiance, weighted, goes to the ray's slot for
// secondary/gather.comp. A ray that meets no part of the cluster's frustum is listed for the
// BVH instead (`outside_rays`, secondary/cluster_trace.glsl), which this pass, built with
// BVH_RAYS, then traces from that list. Recorded by engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

// The output pixel of a batch's result slot (spawn.comp's ray_slot).
uint slot_pixel(uint slot) {
    uint per_pixel = (params.sample_end - params.sample_begin) * (FRESNEL_PIPELINE ? 2u : 1u);
    return marked_pixels[1u + params.marked_begin + slot / per_pixel];
}

vec3 secondary_radiance(QueuedRay ray, out bool outside) {
    vec3 o = ray.origin_slot.xyz, d = ray.dir.xyz;
    uint medium = floatBitsToUint(ray.dir.w);
    SecondaryHit h = trace_batch_ray(o, d);
    outside = !BVH_RAYS && h.outside;
    vec3 w = ray.weight.xyz;
    w *= medium_transmittance(medium, h.hit ? h.t : MISS_DISTANCE);
    if (!h.hit) return w * env_radiance(d);
    vec2 uv = h.exact ? vec2(h.u, h.v) : plane_barycentrics(h.tri, o, d, h.t, 1.0);
    Surface s = surface_at(h.tri, uv.x, uv.y, d);
    Material m = material_at(s.material);
    if (!is_specular(m)) return w * shade_diffuse(s, m);
    if (MULTI_BOUNCE) return continue_path(s, m, d, w, medium, slot_pixel(floatBitsToUint(ray.origin_slot.w)));
    return w * env_radiance(reflect(d, s.normal));
}

void main() {
    uint q = gl_GlobalInvocationID.x;
    if (q < min(queue_count, params.ray_capacity)) {
        QueuedRay ray = queue[q];
        bool outside;
        vec3 radiance = secondary_radiance(ray, outside);
        uint slot = 0u;
        if (outside) RESERVE_OVER_SUBGROUP(outside_count, 1u, slot);
        if (!outside) {
            ray_results[floatBitsToUint(ray.origin_slot.w)] = vec4(radiance, 1.0);
        } else if (slot < OUTSIDE_CAPACITY) {
            // Counted as a ray, a hit or a miss by the pass that traces it against the BVH.
            stally_0 -= 1u;
            outside_rays[slot] = ray;
        } else {
            // The list is full: the environment, the radiance of a miss.
            ray_results[floatBitsToUint(ray.origin_slot.w)] = vec4(radiance, 1.0);
        }
    }
    flush_secondary_tallies();
}
