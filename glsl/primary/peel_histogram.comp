#version 460
// Bucket peeling, geometry pass 1 (engine/src/primary/peel.rs): the per-bin raster
// (raster_bins.glsl) with, for each fragment, the pixel's depth range by atomic min and max of
// the depth's bits (a positive float's bits order like the float), and the occupancy bit of the
// fragment's depth subinterval by atomic OR. The subintervals cut the bin's depth range (from
// raster_setup.comp), which is known before this pass: that is what lets the histogram be built in
// the same pass as the range.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require

#define PEEL_HISTOGRAM 1
#include "primary/raster_bins.glsl"

void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi) {
    uint bits = floatBitsToUint(depth);
    atomicMin(pixel_range[2u * p], bits);
    atomicMin(pixel_range[2u * p + 1u], ~bits);
    uint s = depth_subinterval(bits, range_lo, range_hi, raster.peel.x);
    atomicOr(histogram[p * raster.peel.y + (s >> 5)], 1u << (s & 31u));
    if ((raster.peel.z & FLAG_FRAGMENT_COUNTS) != 0u) atomicAdd(fragment_counts[p], 1u);
    g_fragments += 1u;
}
