// Raster pass 4 of 4, the per-bin raster, shared by the two geometry passes of the bucket peeling
// (engine/src/primary/peel.rs). Included by peel_histogram.comp (PEEL_HISTOGRAM) and
// peel_buckets.comp (PEEL_BUCKETS), each of which defines `fragment()`, the operation on one
// covered pixel.
//
// One 16x16 workgroup per bin, one invocation per pixel. The bin's list of setup records is
// staged through shared memory RECORDS_PER_ROUND at a time, each record expanded there into its
// three edge functions, and every invocation tests its pixel centre against each. A triangle that
// covers the screen is thus rasterized by every bin's workgroup in parallel, each over its own
// 256 pixels.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require

#include "primary/raster_common.glsl"

layout(local_size_x = BIN_SIZE, local_size_y = BIN_SIZE, local_size_z = 1) in;

layout(std430, set = 0, binding = 1) readonly buffer Records { uvec4 records[]; };
layout(std430, set = 0, binding = 2) readonly buffer Bins { uvec4 bins[]; };
layout(std430, set = 0, binding = 3) readonly buffer BinRange { uint bin_range[]; };
layout(std430, set = 0, binding = 4) readonly buffer Pairs { uint pairs[]; };
layout(std430, set = 0, binding = 5) buffer Stats { uint stats[]; };
// Per pixel: [2 p] = smallest depth bits, [2 p + 1] = ~largest depth bits, of all its fragments.
layout(std430, set = 0, binding = 6) buffer PixelRange { uint pixel_range[]; };
// Per pixel: peel.y words, bit s set when some fragment's depth falls in subinterval s.
layout(std430, set = 0, binding = 7) buffer Histogram { uint histogram[]; };
// Per pixel: caps.w layer texels, depth bits << 32 | triangle id, ~0 when empty.
layout(std430, set = 0, binding = 8) buffer Layers { uint64_t layers[]; };
// Per pixel: fragments rasterized (FLAG_FRAGMENT_COUNTS only; a 16-byte stand-in otherwise).
layout(std430, set = 0, binding = 9) buffer FragmentCounts { uint fragment_counts[]; };

shared ivec2 s_ab[3 * RECORDS_PER_ROUND];
shared int64_t s_c[3 * RECORDS_PER_ROUND];
shared vec4 s_iz_tri[RECORDS_PER_ROUND];   // 1 / depth of the vertices; triangle id as bits
shared uvec4 s_box[RECORDS_PER_ROUND];     // pixel bounds min, max (packed), top-left edge mask
shared uint s_stat[3];

// Per-invocation tallies, summed per workgroup at the end (one global atomic per bin).
uint g_fragments = 0u;
uint g_collisions = 0u;
uint g_beyond = 0u;

void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi);

void stage_record(uint slot, uint r) {
    RasterTri t = unpack_record(records[3u * r], records[3u * r + 1u], records[3u * r + 2u]);
    uint top_left = 0u;
    for (int i = 0; i < 3; ++i) {
        ivec2 a = t.v[(i + 1) % 3];
        ivec2 b = t.v[(i + 2) % 3];
        edge_setup(a, b, s_ab[3u * slot + uint(i)], s_c[3u * slot + uint(i)]);
        if (edge_is_top_left(a, b)) top_left |= 1u << i;
    }
    s_iz_tri[slot] = vec4(t.iz, uintBitsToFloat(t.tri));
    s_box[slot] = uvec4(t.box_min.x | (t.box_min.y << 16), t.box_max.x | (t.box_max.y << 16), top_left, 0u);
}

void main() {
    uvec2 bin2 = gl_WorkGroupID.xy;
    uint bin = bin2.y * raster.size.z + bin2.x;
    uvec2 pix = bin2 * uint(BIN_SIZE) + gl_LocalInvocationID.xy;
    bool inside = pix.x < raster.size.x && pix.y < raster.size.y;
    uint p = pix.y * raster.size.x + pix.x;
    uint lid = gl_LocalInvocationIndex;
    if (lid < 3u) s_stat[lid] = 0u;

    uvec4 b = bins[bin];
    uint first = min(b.y, raster.caps.y);
    uint last = min(b.y + b.x, raster.caps.y);
    uint count = last - first;
    uint range_lo = bin_range[2u * bin];
    uint range_hi = ~bin_range[2u * bin + 1u];
    int64_t px = pixel_centre(pix.x);
    int64_t py = pixel_centre(pix.y);

    for (uint base = 0u; base < count; base += uint(RECORDS_PER_ROUND)) {
        barrier();
        if (lid < uint(RECORDS_PER_ROUND) && base + lid < count) stage_record(lid, pairs[first + base + lid]);
        barrier();
        uint n = min(uint(RECORDS_PER_ROUND), count - base);
        if (!inside) continue;
        for (uint j = 0u; j < n; ++j) {
            uvec4 box = s_box[j];
            if (pix.x < (box.x & 0xffffu) || pix.y < (box.x >> 16) || pix.x > (box.y & 0xffffu) || pix.y > (box.y >> 16)) continue;
            int64_t e0 = edge_eval(s_ab[3u * j], s_c[3u * j], px, py);
            if (!edge_covers(e0, (box.z & 1u) != 0u)) continue;
            int64_t e1 = edge_eval(s_ab[3u * j + 1u], s_c[3u * j + 1u], px, py);
            if (!edge_covers(e1, (box.z & 2u) != 0u)) continue;
            int64_t e2 = edge_eval(s_ab[3u * j + 2u], s_c[3u * j + 2u], px, py);
            if (!edge_covers(e2, (box.z & 4u) != 0u)) continue;
            vec4 izt = s_iz_tri[j];
            fragment(p, depth_at(e0, e1, e2, izt.xyz), floatBitsToUint(izt.w), range_lo, range_hi);
        }
    }

    barrier();
    if (g_fragments != 0u) atomicAdd(s_stat[0], g_fragments);
    if (g_collisions != 0u) atomicAdd(s_stat[1], g_collisions);
    if (g_beyond != 0u) atomicAdd(s_stat[2], g_beyond);
    barrier();
    if (lid == 0u) {
#ifdef PEEL_HISTOGRAM
        if (s_stat[0] != 0u) atomicAdd(stats[STAT_FRAGMENTS], s_stat[0]);
#endif
        if (s_stat[1] != 0u) atomicAdd(stats[STAT_COLLISIONS], s_stat[1]);
        if (s_stat[2] != 0u) atomicAdd(stats[STAT_BEYOND_LAYERS], s_stat[2]);
    }
}
