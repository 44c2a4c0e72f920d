#version 460
// Raster pass 3 of 4 (engine/src/primary/raster.rs): each setup record writes its index into the
// list of every bin it may cover (the same exact test as the count in raster_setup.comp, so the
// lists fill exactly the ranges that bin_scan.comp gave them). Pairs beyond the capacity are not
// written; bin_scan.comp has counted them.
#extension GL_GOOGLE_include_directive : require

#include "primary/raster_common.glsl"

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 1) readonly buffer Records { uvec4 records[]; };
layout(std430, set = 0, binding = 2) buffer Bins { uvec4 bins[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Pairs { uint pairs[]; };
layout(std430, set = 0, binding = 4) readonly buffer Stats { uint stats[]; };

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= min(stats[STAT_RECORDS_REQUESTED], raster.caps.x)) return;
    RasterTri t = unpack_record(records[3u * r], records[3u * r + 1u], records[3u * r + 2u]);
    // Small records are drawn over their own bounds, not through the bins (raster_setup.comp).
    if (extent_is_small(min(t.v[0], min(t.v[1], t.v[2])), max(t.v[0], max(t.v[1], t.v[2])))) return;
    uvec2 b_lo = t.box_min / uint(BIN_SIZE);
    uvec2 b_hi = t.box_max / uint(BIN_SIZE);
    for (uint by = b_lo.y; by <= b_hi.y; ++by) {
        for (uint bx = b_lo.x; bx <= b_hi.x; ++bx) {
            uvec2 lo = max(uvec2(bx, by) * uint(BIN_SIZE), t.box_min);
            uvec2 hi = min(uvec2(bx, by) * uint(BIN_SIZE) + uint(BIN_SIZE - 1), t.box_max);
            vec2 inv;
            if (!rect_overlaps(t, lo, hi, inv)) continue;
            uint bin = by * raster.size.z + bx;
            uint slot = atomicAdd(bins[bin].z, 1u);
            // A cursor that started saturated (bin_scan.comp) wraps past 0xFFFFFFFF to small
            // slots of other bins: only slots of the bin's own range, under the capacity, are
            // written. (Such a build has overflowed and is grown or refused by the host.)
            if (slot < raster.caps.y && slot >= bins[bin].y) pairs[slot] = r;
        }
    }
}
