// The per-fragment operation of each geometry pass of the bucket peeling (engine/src/primary/peel.rs),
// for the pass that defines PEEL_HISTOGRAM or PEEL_BUCKETS. Requires primary/peel_common.glsl.
//
// PEEL_HISTOGRAM, pass 1: the occupancy bit of the fragment's depth subinterval by atomic OR.
// The subintervals cut the bin's depth range (from raster_setup.comp), which is known before this
// pass: that is what lets the histogram be built in one pass.
//
// PEEL_BUCKETS, pass 2: each fragment sent to its bucket. The buckets adapt to the occupancy
// histogram of pass 1: bucket j is the j-th occupied subinterval of the pixel (extended down to
// the previous occupied one), so a fragment's bucket is the number of occupied subintervals below
// its own. Buckets are the layer texels themselves: a 64-bit atomicMin of (depth bits << 32 |
// triangle id) keeps the nearest fragment of the bucket with its identity (ties go to the lower
// id). A fragment that finds its bucket already taken is a collision: one of the two is lost.
// Fragments whose bucket is past the last layer are behind the kept layers. Every occupied
// subinterval receives a fragment in this pass (the two passes see the same fragments), so the
// occupied buckets are the first ones: the layers come out nearest first, occupied first, as
// common/layers.glsl lays them out. The pass also counts the texels it fills first (the layer
// texels) and the pixels whose first layer it fills (the covered pixels).
#ifndef DOFRAY_PEEL_FRAGMENT_GLSL
#define DOFRAY_PEEL_FRAGMENT_GLSL

#ifdef PEEL_HISTOGRAM
void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi, vec3 slope) {
    tri &= ~SPECULAR_TAG;
    if (in_front_of_surface(p, depth)) {
        g_surface_culled += 1u;
        return;
    }
    uint bits = floatBitsToUint(depth);
    uint s = depth_subinterval(bits, range_lo, range_hi, raster.peel.x);
    atomicOr(histogram[p * raster.peel.y + (s >> 5)], 1u << (s & 31u));
    if (PEEL_DEBUG) {
        atomicMin(pixel_range[2u * p], bits);
        atomicMin(pixel_range[2u * p + 1u], ~bits);
        atomicAdd(fragment_counts[p], 1u);
    }
    g_fragments += 1u;
}
#endif

#ifdef PEEL_BUCKETS
// The gap split of the pixel whose histogram starts at word `base` (FLAG_GAP_SPLIT): the rank
// of the last layer on the near side of the widest gap between consecutive kept occupied
// subintervals (the subintervals order as the depths do, so a gap of many subintervals is a
// wide one); every layer is on the near side where the pixel keeps fewer than two. The two
// sides' ranges together cover every kept fragment's, whatever the split: it only decides
// what the walk can skip.
uint gap_split_rank(uint base) {
    uint split = 0xffffffffu, widest = 0u, previous = 0u, rank = 0u;
    for (uint w = 0u; w < raster.peel.y && rank < raster.caps.w; ++w) {
        uint bits = imageLoad(histogram_words, int(base + w)).x;
        while (bits != 0u && rank < raster.caps.w) {
            uint s = 32u * w + uint(findLSB(bits));
            bits &= bits - 1u;
            if (rank > 0u && s - previous > widest) {
                widest = s - previous;
                split = rank - 1u;
            }
            previous = s;
            rank += 1u;
        }
    }
    return split;
}

void fragment(uint p, float depth, uint tri, uint range_lo, uint range_hi, vec3 slope) {
    // The texel keeps the tag (FLAG_TAG_SPECULAR; common/layers.glsl).
    bool specular = (tri & SPECULAR_TAG) != 0u;
    if (in_front_of_surface(p, depth)) return;
    uint bits = floatBitsToUint(depth);
    uint s = depth_subinterval(bits, range_lo, range_hi, raster.peel.x);
    uint base = p * raster.peel.y;
    uint word = s >> 5;
    uint rank = uint(bitCount(imageLoad(histogram_words, int(base + word)).x & ((1u << (s & 31u)) - 1u)));
    for (uint w = 0u; w < word; ++w) rank += uint(bitCount(imageLoad(histogram_words, int(base + w)).x));
    if (rank >= raster.caps.w) {
        g_beyond += 1u;
        return;
    }
    // 1 / depth is affine across the screen: over the pixel grown by one pixel on each side
    // (1.5 pixels from its centre) it moves by at most 1.5 slope.x, and on the triangle it
    // stays within its vertices'. Rounded outward by 1e-5 of the depth.
    float z_lo = depth, z_hi = depth;
    if (PEEL_RANGES) {
        float iz = 1.0 / depth;
        float iz_lo = max(iz - 1.5 * slope.x, slope.y);
        float iz_hi = min(iz + 1.5 * slope.x, slope.z);
        z_lo = min(depth, 1.0 / iz_hi) * (1.0 - 1e-5);
        z_hi = max(depth, 1.0 / iz_lo) * (1.0 + 1e-5);
        // The texel carries that range as its extent (common/layers.glsl).
        tri |= layer_extent_field(max(depth - z_lo, z_hi - depth) / depth) << EXTENT_SHIFT;
    }
    uint64_t key = (uint64_t(bits) << 32) | uint64_t(tri);
    uint64_t old = atomicMin(layers[p * raster.caps.w + rank], key);
    if (old != ~0ul) {
        g_collisions += 1u;
    } else {
        g_texels += 1u;
        if (rank == 0u) g_covered += 1u;
    }
    if (PEEL_RANGES) {
        // In a paired pyramid a specular texel's range is its pixel's second one, which the
        // secondary rays' test reads for it (the tag says its kind); the first holds the
        // others', and the specular ones' too unless they go apart (FLAG_SPLIT_SPECULAR).
        bool apart = specular && (raster.peel.z & FLAG_SPLIT_SPECULAR) != 0u;
        uint slot = PEEL_PAIRED ? PAIRED_LEVEL0_WORD(p) : 2u * p;
        if (PEEL_PAIRED && (raster.peel.z & FLAG_GAP_SPLIT) != 0u) {
            // The gap split: the fragment's range goes to the far one past the widest gap.
            if (rank > gap_split_rank(base)) slot += 2u;
            atomicMin(texel_range[slot], floatBitsToUint(z_lo));
            atomicMin(texel_range[slot + 1u], ~floatBitsToUint(z_hi));
            return;
        }
        if (!apart) {
            atomicMin(texel_range[slot], floatBitsToUint(z_lo));
            atomicMin(texel_range[slot + 1u], ~floatBitsToUint(z_hi));
        }
        if (PEEL_PAIRED && specular) {
            atomicMin(texel_range[slot + 2u], floatBitsToUint(z_lo));
            atomicMin(texel_range[slot + 3u], ~floatBitsToUint(z_hi));
        }
    }
}
#endif

#endif
