#version 460
// Pass `secondary/spawn`: the first step of a ray batch of cluster `params.cluster` (the
// paper's Fig. 4: "re-trace the primary rays of the marked pixels, generate their secondary
// rays"). One invocation per marked pixel of the batch's range traces the pixel's lens samples
// of the batch again through the camera's layers (storing 100 hits a pixel would not fit in
// memory), from the primary trace's own footprint bounds, so that it finds the same hits; each
// specular hit whose reflected or refracted ray this cluster owns (or a cluster of the batch's
// group, batch_serves) queues that ray, with its weight and its result slot, for
// secondary/trace.comp. Queuing the rays rather than tracing
// them here keeps every lane of the tracing pass busy: a marked pixel's samples mostly belong
// to other clusters or none. In the Fresnel mode with FRESNEL_PAIRED a refractor's two rays
// belong to its refracted ray's cluster, and the reflected one is listed for the BVH (both
// traced in this batch: the pixel is re-traced once). Recorded by
// engine/src/secondary/trace.rs.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/cluster_trace.glsl"

void main() {
    uint i = params.marked_begin + gl_GlobalInvocationID.x;
    if (i >= min(params.marked_end, marked_pixels[0])) return;
    uint index = marked_pixels[1u + i];
    uvec2 pixel = uvec2(index % scene.image.x, index / scene.image.x);
    uint tiles_x = (scene.image.x + LENS_TILE - 1u) / LENS_TILE;
    uint bounds = ((pixel.y / LENS_TILE) * tiles_x + pixel.x / LENS_TILE) * SECTORS;
    // With up to four sectors, the tile's bounds are read once, not once a sample (a load at a
    // per-lane address is a loop over the lanes on lavapipe).
    vec2 b0 = tile_bound_buf[bounds], b1 = b0, b2 = b0, b3 = b0;
    if (SECTORS > 1u && SECTORS <= 4u) {
        b1 = tile_bound_buf[bounds + 1u];
        b2 = tile_bound_buf[bounds + 2u];
        b3 = tile_bound_buf[bounds + 3u];
    }
    PixelSamples ps = pixel_samples(pixel, params.sample_count);
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        vec2 lens, image_point;
        camera_sample(ps, s, lens, image_point);
        uint k = sector_of(lens, clamp(SECTORS, 1u, 16u));
        vec2 bound = SECTORS <= 4u ? pick_sector(k, b0, b1, b2, b3) : tile_bound_buf[bounds + k];
        PrimaryHit h = trace_lens_ray(lens, image_point, bound);
        SpecularRays r;
        if (!specular_hit(h, r)) continue;
        Material m = material_at(h.surface.material);
        vec3 w = specular_weight(h.surface, m);
        // A refracted ray entering a volume refractor travels in its medium (trace.comp weights
        // it by the transmittance).
        bool volume = m.kind == MATERIAL_REFRACTOR && (m.flags & MATERIAL_FLAG_THIN) == 0u && h.surface.front;
        // A batch of the BVH's (the group of clusters without images) queues every ray it owns;
        // a cluster image's lists a refractor's reflected ray that goes with its refracted one
        // (FRESNEL_PAIRED) for the BVH's trace of the batch instead (`outside_rays`).
        // Paired, one cluster owns the sample's rays: searched once, not once a ray.
        uint owner = FRESNEL_PAIRED ? assign_cluster(h.surface.position, owner_dir(r)) : 0u;
        for (uint k = 0u; k < ray_count(r); ++k) {
            vec3 d = ray_dir(r, k);
            if (!batch_serves(FRESNEL_PAIRED ? owner : assign_cluster(h.surface.position, d))) continue;
            bool to_bvh = ray_to_bvh(r, k) && !batch_of_group();
            QueuedRay ray = QueuedRay(vec4(offset_origin(h.surface, ray_through(r, k)), uintBitsToFloat(ray_slot(i, s, k))), vec4(d, uintBitsToFloat(volume && ray_through(r, k) ? h.surface.material : NO_MEDIUM)), vec4(ray_weight(r, k, w), 0.0));
            uint q;
            RESERVE_OVER_SUBGROUP(queue_count, to_bvh ? 0u : 1u, q);
            if (!to_bvh && q < params.ray_capacity) queue[q] = ray;
            if (FRESNEL_PAIRED) {
                uint b;
                RESERVE_OVER_SUBGROUP(outside_count, to_bvh ? 1u : 0u, b);
                if (to_bvh && b < OUTSIDE_CAPACITY) outside_rays[b] = ray;
            }
        }
    }
    flush_lens_tallies();
    flush_secondary_tallies();
}
