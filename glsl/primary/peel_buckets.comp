#version 460
// Bucket peeling, geometry pass 2 (engine/src/primary/peel.rs): the per-bin raster
// (raster_bins.glsl) again, each fragment now sent to its bucket. The buckets adapt to the
// occupancy histogram of pass 1: bucket j is the j-th occupied subinterval of the pixel (extended
// down to the previous occupied one), so a fragment's bucket is the number of occupied
// subintervals below its own. Buckets are the layer texels themselves: a 64-bit atomicMin of
// (depth bits << 32 | triangle id) keeps the nearest fragment of the bucket with its identity
// (ties go to the lower id). A fragment that finds its bucket already taken is a collision: one of
// the two is lost. Fragments whose bucket is past the last layer are behind the kept layers.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require

#define PEEL_BUCKETS 1
#include "primary/raster_bins.glsl"

void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi) {
    uint bits = floatBitsToUint(depth);
    uint s = depth_subinterval(bits, range_lo, range_hi, raster.peel.x);
    uint base = p * raster.peel.y;
    uint word = s >> 5;
    uint rank = uint(bitCount(histogram[base + word] & ((1u << (s & 31u)) - 1u)));
    for (uint w = 0u; w < word; ++w) rank += uint(bitCount(histogram[base + w]));
    if (rank >= raster.caps.w) {
        g_beyond += 1u;
        return;
    }
    uint64_t key = (uint64_t(bits) << 32) | uint64_t(tri);
    uint64_t old = atomicMin(layers[p * raster.caps.w + rank], key);
    if (old != ~0ul) g_collisions += 1u;
}
