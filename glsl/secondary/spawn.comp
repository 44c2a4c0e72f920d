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

// Ray k of a specular hit as the batch's passes take it: origin and result slot, direction and
// medium, weight.
QueuedRay spawned_ray(PrimaryHit h, SpecularRays r, uint k, vec3 w, bool volume, uint slot) {
    bool through = ray_through(r, k);
    return QueuedRay(vec4(offset_origin(h.surface, through), uintBitsToFloat(slot)), vec4(ray_dir(r, k), uintBitsToFloat(volume && through ? h.surface.material : NO_MEDIUM)), vec4(ray_weight(r, k, w), 0.0));
}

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
        if (FRESNEL_PAIRED) {
            // One cluster owns the sample's rays, searched once. The ray it queues is a pair's
            // refracted one (or the one ray); a pair's reflected ray goes with it: listed for the
            // BVH's trace of the batch (`outside_rays`), or queued after it in a batch of the BVH's
            // group (the clusters without images), which traces its queue against the BVH. Written
            // out for the two rays, not as a loop over them, so that each list is reserved once.
            if (!batch_serves(assign_cluster(h.surface.position, owner_dir(r)))) continue;
            bool pair = ray_count(r) > 1u, group = batch_of_group();
            uint ka = pair ? 1u : 0u;
            QueuedRay a = spawned_ray(h, r, ka, w, volume, ray_slot(i, s, ka));
            QueuedRay b = spawned_ray(h, r, 0u, w, volume, ray_slot(i, s, 0u));
            uint q, o;
            RESERVE_OVER_SUBGROUP(queue_count, pair && group ? 2u : 1u, q);
            if (q < params.ray_capacity) queue[q] = a;
            if (pair && group && q + 1u < params.ray_capacity) queue[q + 1u] = b;
            RESERVE_OVER_SUBGROUP(outside_count, pair && !group ? 1u : 0u, o);
            if (pair && !group && o < OUTSIDE_CAPACITY) outside_rays[o] = b;
            continue;
        }
        // Each ray to the cluster of its own direction: the batch queues those it serves (a
        // batch of the BVH's group, every ray of the group's clusters).
        for (uint k = 0u; k < ray_count(r); ++k) {
            vec3 d = ray_dir(r, k);
            if (!batch_serves(assign_cluster(h.surface.position, d))) continue;
            uint q;
            RESERVE_OVER_SUBGROUP(queue_count, 1u, q);
            if (q < params.ray_capacity) queue[q] = spawned_ray(h, r, k, w, volume, ray_slot(i, s, k));
        }
    }
    flush_lens_tallies();
    flush_secondary_tallies();
}
