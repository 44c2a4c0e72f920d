#version 460
// Primary lens-ray tracing against the camera's layered image: pass `primary/trace`, recorded by
// engine/src/primary/trace.rs. The machinery is in primary/lens_trace.glsl. Diffuse hits are
// shaded; specular hits either take the environment in their specular direction (Lee et al.'s
// own limitation, with the secondary stage off) or are left to the secondary stage's clusters.
// With the secondary stage on, this pass also marks, per output pixel, the clusters that own
// its lens rays' specular hits (the paper's "another pass only for all primary rays", folded
// into this one, which finds the same hits). Set 2, the marks (common/marks.glsl), is bound to
// stand-in buffers when the stage is off; they are never read then.
//
// The lens samples are those of the reference tracer (same sampler, same seeds, same camera), so
// the difference between the two images is the error of the image-space method alone.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

// One invocation per pixel, 8x8 workgroups: the screen tiles whose rays share a depth bound
// (LENS_TILE, primary/lens_trace.glsl).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// Set 1 binding 6: the camera's depth bounds again, two words a texel (lens_trace.glsl).
#define CAMERA_PAIRS_BINDING 6
#include "primary/lens_trace.glsl"
#include "common/marks.glsl"

// With the secondary stage on, specular hits are left to its clusters (this pass adds nothing
// for them) and the clusters they reach are marked; off, the pipeline is built without that
// code.
layout(constant_id = 3) const bool MARKING = false;

// Per camera layer texel, its shading (primary/shade_texels.comp), rgb as f16 in .x and the low
// half of .y: read with SHADE_TEXELS, a stand-in otherwise.
layout(std430, set = 1, binding = 4) readonly buffer TexelShade { uvec2 texel_shade[]; };

// With TILE_LIST, the dispatch traces listed tiles: workgroup (x, y) (from the dispatch's base)
// traces tile tile_list[y * TILE_LIST_ROW + x], row-major over the frame's tiles
// (engine/src/primary/tile_classes.rs lists the tiles of each kernel and keeps each dispatch
// within a row of the list, so that no id passes maxComputeWorkGroupCount; a stand-in
// otherwise); without, workgroup (x, y) is tile (x, y).
layout(constant_id = 18) const bool TILE_LIST = false;
layout(std430, set = 1, binding = 7) readonly buffer TileList { uint tile_list[]; };
#define TILE_LIST_ROW 32768u

uvec2 workgroup_tile() {
    if (!TILE_LIST) return gl_WorkGroupID.xy;
    uint tiles_x = (scene.image.x + LENS_TILE - 1u) / LENS_TILE;
    uint t = tile_list[gl_WorkGroupID.y * TILE_LIST_ROW + gl_WorkGroupID.x];
    return uvec2(t % tiles_x, t / tiles_x);
}

// The tiles' bounds per lens sector (primary/tile_bounds.comp), two to a texel: tile t's
// bound for sector k is half (t * SECTORS + k) of the texels.
layout(set = 1, binding = 5, rgba32f) uniform readonly imageBuffer tile_bound_texels;

vec2 stored_tile_bound(uint i) {
    vec4 t = imageLoad(tile_bound_texels, int(i >> 1));
    return (i & 1u) != 0u ? t.zw : t.xy;
}

// With up to four sectors, the invocation's tile bounds are read once, into registers (a load
// at a per-lane address is a gather, and every lens ray needs one).
vec2 sector_bound_0, sector_bound_1, sector_bound_2, sector_bound_3;
uint tile_bound_base;

void load_tile_bounds() {
    uint tiles_x = (scene.image.x + LENS_TILE - 1u) / LENS_TILE;
    uvec2 tile = workgroup_tile();
    tile_bound_base = (tile.y * tiles_x + tile.x) * SECTORS;
    if (SECTORS == 1u) {
        sector_bound_0 = stored_tile_bound(tile_bound_base);
    } else if (SECTORS <= 4u) {
        vec4 a = imageLoad(tile_bound_texels, int(tile_bound_base >> 1)), b = imageLoad(tile_bound_texels, int(tile_bound_base >> 1) + 1);
        sector_bound_0 = a.xy;
        sector_bound_1 = a.zw;
        sector_bound_2 = b.xy;
        sector_bound_3 = b.zw;
    }
}

vec2 sector_bound(uint k) {
    if (SECTORS <= 4u) return pick_sector(k, sector_bound_0, sector_bound_1, sector_bound_2, sector_bound_3);
    return stored_tile_bound(tile_bound_base + k);
}

// Lens sample s of a pixel (`pixel_samples`), traced through the camera's layers.
PrimaryHit trace_primary_sample(PixelSamples ps, uint s) {
    vec2 lens, image_point;
    camera_sample(ps, s, lens, image_point);
    return trace_lens_ray(lens, image_point, sector_bound(sector_of(lens, clamp(SECTORS, 1u, 16u))));
}

vec3 shade_primary(PrimaryHit h) {
    if (!h.hit) return env_radiance(h.ray.dir);
    Material m = material_at(h.material);
    if (SHADE_TEXELS && !is_specular(m)) {
        uvec2 t = texel_shade[h.texel];
        return vec3(unpackHalf2x16(t.x), unpackHalf2x16(t.y).x);
    }
    if (!is_specular(m)) return shade_diffuse(h.surface, m);
    if (MARKING) return vec3(0.0);
    SpecularRays r = specular_rays(h.surface, m, h.ray.dir);
    vec3 w = specular_weight(h.surface, m);
    vec3 c = vec3(0.0);
    for (uint i = 0u; i < ray_count(r); ++i) c += ray_weight(r, i, w) * env_radiance(ray_dir(r, i));
    return c;
}


void main() {
    load_tile_bounds();
    uvec2 pixel = workgroup_tile() * LENS_TILE + gl_LocalInvocationID.xy;
    if (pixel.x >= scene.image.x || pixel.y >= scene.image.y) {
        flush_lens_tallies();
        return;
    }
    uint index = pixel.y * scene.image.x + pixel.x;
    vec4 sum = params.sample_begin == 0u ? vec4(0.0) : accum[index];
    uvec2 bits = uvec2(0u);
    uint specular_rays_sent = 0u;
    PixelSamples ps = pixel_samples(pixel, params.sample_count);
    for (uint s = params.sample_begin; s < params.sample_end; ++s) {
        PrimaryHit h = trace_primary_sample(ps, s);
        SpecularRays r;
        if (MARKING && specular_hit(h, r)) {
            mark_owner(bits, assign_cluster(h.surface.position, owner_dir(r)));
            // FRESNEL_PIPELINE first: the test then folds away in pipelines without Fresnel glass;
            // with FRESNEL_PAIRED the refracted ray's cluster, just marked, owns both.
            if (FRESNEL_PIPELINE && !FRESNEL_PAIRED && r.count > 1u) mark_owner(bits, assign_cluster(h.surface.position, r.dir1));
            specular_rays_sent += ray_count(r);
        }
        vec3 c = shade_primary(h);
        if (any(isnan(c)) || any(isinf(c))) {
            sum.a += 1.0;
        } else {
            sum.rgb += c;
        }
    }
    accum[index] = sum;
    if (MARKING) {
        mark_clusters(index, bits);
        // What the secondary stage will trace: the host sizes the next bounce's queue by it.
        if (specular_rays_sent != 0u) atomicAdd(sstats[STAT_FIRST_BOUNCE_RAYS], specular_rays_sent);
    }
    flush_lens_tallies();
}
