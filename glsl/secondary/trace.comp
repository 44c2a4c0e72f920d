#version 460
// Pass `secondary/trace`: the second step of a ray batch of cluster `params.cluster` (the
// paper's section 3.4): one invocation per secondary ray that secondary/spawn.comp queued,
// traced against the cluster's layered image. A diffuse hit takes its shading, a specular one
// the environment in the reflected direction, a miss the environment (the one-bounce rule);
// the radiance, weighted, goes to the ray's slot for secondary/gather.comp. Recorded by
// engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

vec3 secondary_radiance(vec3 o, vec3 d) {
    // The ray starts nudged off its surface; t_min keeps it off that surface's own triangles.
    SecondaryHit h = trace_cluster_ray(clusters[params.cluster], o, d, 1e-5);
    if (!h.hit) return env_radiance(d);
    vec2 uv = h.exact ? vec2(h.u, h.v) : plane_barycentrics(h.tri, o, d, h.t, 1.0);
    Surface s = surface_at(h.tri, uv.x, uv.y, d);
    Material m = materials[s.material];
    if (!is_specular(m)) return shade_diffuse(s, m);
    return env_radiance(reflect(d, s.normal));
}

void main() {
    uint q = gl_GlobalInvocationID.x;
    if (q < min(queue_count, params.ray_capacity)) {
        QueuedRay ray = queue[q];
        vec3 col = ray.weight.xyz * secondary_radiance(ray.origin_slot.xyz, ray.dir.xyz);
        ray_results[floatBitsToUint(ray.origin_slot.w)] = vec4(col, 1.0);
    }
    flush_secondary_tallies();
}
