// The bindings and tallies of the two geometry passes of the bucket peeling (engine/src/primary/peel.rs),
// shared by their two raster drivers: raster_bins.glsl (one 16x16 workgroup per bin, for large
// triangles) and raster_small.glsl (one invocation per small triangle). Each pass defines its
// per-fragment operation in peel_fragment.glsl (PEEL_HISTOGRAM or PEEL_BUCKETS); both drivers
// find exactly the fragments of raster_common.glsl's fill rule, so a triangle's fragments are
// the same bits whichever driver draws it.
#ifndef DOFRAY_PEEL_COMMON_GLSL
#define DOFRAY_PEEL_COMMON_GLSL

#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require

#include "common/subgroup.glsl"
#include "primary/raster_common.glsl"
#include "common/layers.glsl"
#include "common/pyramid.glsl"

// What the setup and the binning wrote, read as texel buffers (imageLoad gathers the lanes'
// elements at once where a storage buffer's load loops over the lanes, on lavapipe): the setup
// records (three texels each), the bins' (count, first pair, cursor) and depth ranges (two
// words each), and the bins' lists of records.
layout(set = 0, binding = 1, rgba32ui) uniform readonly uimageBuffer record_texels;
layout(set = 0, binding = 2, rgba32ui) uniform readonly uimageBuffer bin_texels;
layout(set = 0, binding = 3, r32ui) uniform readonly uimageBuffer bin_range_words;
layout(set = 0, binding = 4, r32ui) uniform readonly uimageBuffer pair_words;
uvec4 record_texel(uint i) { return imageLoad(record_texels, int(i)); }
uint bin_range_word(uint i) { return imageLoad(bin_range_words, int(i)).x; }
layout(std430, set = 0, binding = 5) buffer Stats { uint stats[]; };
// Per pixel: [2 p] = smallest depth bits, [2 p + 1] = ~largest depth bits, of all its fragments
// (PEEL_DEBUG only; a 16-byte stand-in otherwise).
layout(std430, set = 0, binding = 6) buffer PixelRange { uint pixel_range[]; };
// Per pixel: peel.y words, bit s set when some fragment's depth falls in subinterval s.
layout(std430, set = 0, binding = 7) buffer Histogram { uint histogram[]; };
// Per pixel: caps.w layer texels, depth bits << 32 | triangle id, ~0 when empty.
layout(std430, set = 0, binding = 8) buffer Layers { uint64_t layers[]; };
// Per pixel: fragments rasterized (PEEL_DEBUG only; a 16-byte stand-in otherwise).
layout(std430, set = 0, binding = 9) buffer FragmentCounts { uint fragment_counts[]; };
// Indices of the small setup records (raster_setup.comp), STAT_SMALL_RECORDS of them.
layout(set = 0, binding = 10, r32ui) uniform readonly uimageBuffer small_record_words;
// Per pixel: the view-axis depth bits of the view's own surface, ~0 where it has none
// (FLAG_CULL_SURFACE only; a stand-in otherwise).
layout(set = 0, binding = 11, r32ui) uniform readonly uimageBuffer surface_depth_words;
// Per pixel (PEEL_RANGES only; a stand-in otherwise): [2 p] = smallest depth bits, [2 p + 1] =
// ~largest depth bits, of a conservative depth range of every fragment kept in the pixel's
// layers: its triangle's depth over the pixel grown by one pixel on each side (pass 2). With
// PEEL_PAIRED, the cluster image's paired pyramid instead, whose level 0 the ranges are.
layout(std430, set = 0, binding = 12) buffer TexelRange { uint texel_range[]; };
// The histogram again, as pass 2 reads it (pass 1 has built it): a texel buffer, read by gather.
layout(set = 0, binding = 13, r32ui) uniform readonly uimageBuffer histogram_words;

// The per-pixel fragment counts and depth ranges that the rasterizer's tests read back
// (`LayerSettings::debug_buffers`): compiled out of the frame's pipelines.
layout(constant_id = 0) const bool PEEL_DEBUG = false;
// Pass 2 gathers each pixel's conservative depth range (`LayerSettings::depth_bounds` is a
// pyramid): the bound of primary/depth_pyramid.comp, which the secondary rays' walk skips by.
layout(constant_id = 1) const bool PEEL_RANGES = false;
// With PEEL_RANGES, the ranges go to level 0 of a cluster image's paired pyramid
// (common/pyramid.glsl), those of specular fragments (SPECULAR_TAG, FLAG_SPLIT_SPECULAR) beside
// the others': a cluster's rays leave its own mirror or water surface, whose texels would
// otherwise widen every block's range from that surface to what lies beyond it.
layout(constant_id = 2) const bool PEEL_PAIRED = false;

// What pass 2 needs of a fragment's triangle beyond the fragment's own depth (its "slope"): x,
// the change of 1 / depth per pixel step along x plus that along y (absolute values); y and z,
// the smallest and largest 1 / depth of its vertices. For the plane whose 1 / depth is
// (e0 iz0 + e1 iz1 + e2 iz2) / S for edge functions e_k = ab_k . p + c_k (p in 1/256 pixel) and
// their constant sum S.
vec3 plane_slope(ivec2 ab0, ivec2 ab1, ivec2 ab2, vec3 iz, float sum) {
    float gx = (float(ab0.x) * iz.x + float(ab1.x) * iz.y + float(ab2.x) * iz.z) * float(SUBPIXEL_ONE) / sum;
    float gy = (float(ab0.y) * iz.x + float(ab1.y) * iz.y + float(ab2.y) * iz.z) * float(SUBPIXEL_ONE) / sum;
    return vec3(abs(gx) + abs(gy), min(iz.x, min(iz.y, iz.z)), max(iz.x, max(iz.y, iz.z)));
}

// Per-invocation tallies, summed per subgroup at the end (flush_tallies).
uint g_fragments = 0u;
uint g_collisions = 0u;
uint g_beyond = 0u;
uint g_surface_culled = 0u;
uint g_texels = 0u;
uint g_covered = 0u;

// The pass's operation on one fragment of pixel p (peel_fragment.glsl); range_lo and range_hi
// are the depth range of the pixel's bin, as float bits; slope, its triangle's (PEEL_RANGES).
void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi, vec3 slope);

// Cull 2 of a virtual viewpoint: a fragment nearer than the view's own surface at its pixel
// (by more than 1e-3 of that depth) cannot be met by the rays that leave that surface away from
// the viewpoint. Both passes drop the same fragments, before the histogram sees them.
bool in_front_of_surface(uint p, float depth) {
    if ((raster.peel.z & FLAG_CULL_SURFACE) == 0u) return false;
    uint s = imageLoad(surface_depth_words, int(p)).x;
    return s != 0xffffffffu && depth < uintBitsToFloat(s) * (1.0 - 1e-3);
}

// Adds the invocation's tallies to the pass's counters, summed over its subgroup first: no
// shared memory and no barrier, which on lavapipe would make the small triangles' kernels run
// their invocations as coroutines.
void flush_tallies() {
#ifdef PEEL_HISTOGRAM
    ADD_OVER_SUBGROUP(stats[STAT_FRAGMENTS], g_fragments);
    ADD_OVER_SUBGROUP(stats[STAT_SURFACE_CULLED], g_surface_culled);
#endif
    ADD_OVER_SUBGROUP(stats[STAT_COLLISIONS], g_collisions);
    ADD_OVER_SUBGROUP(stats[STAT_BEYOND_LAYERS], g_beyond);
    ADD_OVER_SUBGROUP(stats[STAT_LAYERS], g_texels);
    ADD_OVER_SUBGROUP(stats[STAT_COVERED_PIXELS], g_covered);
}

#endif
