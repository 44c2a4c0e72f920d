#version 460
// Raster pass 2 of 4 (engine/src/primary/raster.rs): an exclusive prefix sum of the bins' pair
// counts, so that each bin's list of setup records is contiguous in `pairs`. One workgroup walks
// the bins 256 at a time (about 1900 bins at 800x600: eight rounds). Also records the total number
// of pairs asked for, which the host compares with the pair capacity (0xFFFFFFFF: 2^32 or more),
// and lists the bins that hold pairs, in order, in the bins' fourth words (bins[k].w: the k-th
// such bin; STAT_LISTED_BINS of them): the per-bin raster (raster_bins.glsl) runs a workgroup
// for each of those alone, where a bin without pairs would cost its 256 invocations for nothing.
#extension GL_GOOGLE_include_directive : require

#include "primary/raster_common.glsl"

layout(local_size_x = 256, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 1) buffer Bins { uvec4 bins[]; };
layout(std430, set = 0, binding = 2) buffer Stats { uint stats[]; };

shared uint s_sum[256];
shared uint s_listed[256];

// The sums saturate at 0xFFFFFFFF instead of wrapping: records x bins covered can pass 2^32
// (many large triangles over a big image), and a wrapped `first` would send raster_bins.glsl
// reading past the pairs buffer. A saturated total is the overflow flag: it is over any pair
// capacity, so the host grows the buffer or fails with an error, and every bin's range is
// clamped to the capacity where it is read.
uint sat_add(uint a, uint b) {
    uint s = a + b;
    return s < a ? 0xFFFFFFFFu : s;
}

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint bin_count = raster.size.z * raster.size.w;
    uint running = 0u;
    uint listed = 0u;
    for (uint base = 0u; base < bin_count; base += 256u) {
        uint i = base + lid;
        uint c = i < bin_count ? bins[i].x : 0u;
        s_sum[lid] = c;
        s_listed[lid] = c != 0u ? 1u : 0u;
        barrier();
        for (uint offset = 1u; offset < 256u; offset <<= 1) {
            uint v = lid >= offset ? s_sum[lid - offset] : 0u;
            uint l = lid >= offset ? s_listed[lid - offset] : 0u;
            barrier();
            s_sum[lid] = sat_add(s_sum[lid], v);
            s_listed[lid] += l;
            barrier();
        }
        // The bin's place in the list: the bins with pairs before it.
        if (c != 0u) bins[listed + (lid > 0u ? s_listed[lid - 1u] : 0u)].w = i;
        listed += s_listed[255];
        // Exclusive sum within the round: the inclusive sum of the lane before (saturated only
        // where the true sum is 2^32 - 1 or more; subtracting `c` from a saturated sum would not be).
        uint exclusive = lid > 0u ? s_sum[lid - 1u] : 0u;
        uint first = sat_add(running, exclusive);
        if (i < bin_count) {
            bins[i].y = first;
            bins[i].z = first;
        }
        running = sat_add(running, s_sum[255]);
        barrier();
    }
    if (lid == 0u) {
        stats[STAT_PAIRS_REQUESTED] = running;
        stats[STAT_LISTED_BINS] = listed;
    }
}
