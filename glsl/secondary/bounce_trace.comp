#version 460
// Pass `secondary/bounce_trace`: the rays of a later bounce (the second specular interaction
// of their path or beyond; engine/src/secondary/bounces.rs) that secondary/bounce_select.comp
// listed for cluster `params.cluster` (or for the clusters of the batch's group, against the
// BVH: BVH_RAYS), traced against the cluster's layered image as secondary/trace.comp traces
// the first bounce's: one invocation per listed ray of the range
// [marked_begin, marked_end). A diffuse hit takes its shading, a miss the environment, a
// specular hit queues the rays it sends for the next bounce, or at the cap (`params.bounce` =
// `params.bounces`) takes the environment in its reflected direction; inside a volume the
// segment's transmittance weights it. The radiance, weighted, is added to the ray's output
// pixel in `deep_accum`.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

vec3 bounce_radiance(QueuedRay ray, uint pixel) {
    vec3 o = ray.origin_slot.xyz, d = ray.dir.xyz;
    uint medium = floatBitsToUint(ray.dir.w);
    SecondaryHit h = trace_batch_ray(o, d);
    vec3 w = ray.weight.xyz * medium_transmittance(medium, h.hit ? h.t : MISS_DISTANCE);
    if (!h.hit) return w * env_radiance(d);
    vec2 uv = h.exact ? vec2(h.u, h.v) : plane_barycentrics(h.tri, o, d, h.t, 1.0);
    Surface s = surface_at(h.tri, uv.x, uv.y, d);
    Material m = material_at(s.material);
    if (!is_specular(m)) return w * shade_diffuse(s, m);
    if (params.bounce >= params.bounces) return w * env_radiance(reflect(d, s.normal));
    return continue_path(s, m, d, w, medium, pixel);
}

void main() {
    uint j = params.marked_begin + gl_GlobalInvocationID.x;
    if (j < min(params.marked_end, marked_pixels[0])) {
        QueuedRay ray = queue[marked_pixels[1u + j]];
        uint pixel = floatBitsToUint(ray.origin_slot.w);
        add_deep(pixel, bounce_radiance(ray, pixel));
    }
    flush_secondary_tallies();
}
