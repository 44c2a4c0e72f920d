// The marks: which clusters the lens rays of each output pixel send their specular rays to,
// written by the primary trace (glsl/primary/trace.comp) and read by the secondary stage, which
// re-traces each cluster's marked pixels (glsl/secondary/cluster_trace.glsl). The one place the
// primary trace meets the secondary stage. Set 2:
//   0: the cluster table (common/clusters.glsl), 1: the marks, 2: the secondary stage's
//   counters, 3: the primary trace's footprint bounds per tile and lens sector.
// Host side: engine/src/secondary/frame.rs (`SecondaryFrame::marks_set`).
#ifndef DOFRAY_MARKS_GLSL
#define DOFRAY_MARKS_GLSL

#define CLUSTERS_SET 2
#define CLUSTERS_BINDING 0
#include "common/clusters.glsl"

// Per output pixel, mark_words() words: bit c set when a lens ray of the pixel meets cluster c.
layout(std430, set = 2, binding = 1) buffer ClusterMarks { uint marks[]; };
// [0, 16): the secondary rays' counters (secondary/cluster_trace.glsl); [16 + c]: pixels
// marked for cluster c.
layout(std430, set = 2, binding = 2) buffer SecondaryStats { uint sstats[]; };
#define STAT_MARKED 16u
// [11]: the secondary rays the primary trace's specular hits send (one or two a hit).
#define STAT_FIRST_BOUNCE_RAYS 11u
// The lens rays' footprint bounds of each 8x8 tile of the output and lens sector, entry
// (tile row-major) * sectors + sector (primary/tile_bounds.comp): what the re-traced lens rays
// of secondary/spawn.comp start from, as the primary trace's did, so that they find its hits
// exactly. The primary trace reads them through its own binding (a texel buffer).
layout(std430, set = 2, binding = 3) buffer TileBounds { vec2 tile_bound_buf[]; };

// Words of marks per pixel: one for up to 32 clusters (the frames the paper's 20 to 30 make),
// two for up to 64 (engine/src/secondary/frame.rs sizes the buffer the same way).
uint mark_words() {
    return min(cluster_header.count, MAX_CLUSTERS) > 32u ? 2u : 1u;
}

// Whether pixel `index` is marked for cluster c.
bool marked_for(uint index, uint c) {
    return (marks[mark_words() * index + (c >> 5)] & (1u << (c & 31u))) != 0u;
}

// Sets cluster `owner`'s bit in `bits` (NO_CLUSTER, a frame without clusters, marks nothing).
void mark_owner(inout uvec2 bits, uint owner) {
    if (owner < MAX_CLUSTERS) bits[owner >> 5] |= 1u << (owner & 31u);
}

// Adds the clusters in `bits` to pixel `index`'s marks, counting each pixel once per cluster
// when its bit is first set (marks persist over the submissions of a frame): the host sizes each
// cluster's batches by its marked pixels.
void mark_clusters(uint index, uvec2 bits) {
    uint words = mark_words();
    uvec2 fresh = bits & ~uvec2(marks[words * index], words > 1u ? marks[words * index + 1u] : 0u);
    marks[words * index] |= bits.x;
    if (words > 1u) marks[words * index + 1u] |= bits.y;
    for (uint w = 0u; w < 2u; ++w) {
        while (fresh[w] != 0u) {
            uint b = uint(findLSB(fresh[w]));
            fresh[w] &= fresh[w] - 1u;
            atomicAdd(sstats[STAT_MARKED + 32u * w + b], 1u);
        }
    }
}

#endif
