// The compute rasterizer's shared definitions: its parameters (host mirror `RasterParams` in
// engine/src/primary/raster.rs), the setup record, the fixed-point rule, the per-bin depth range and
// the subinterval of a depth. Included by every pass of glsl/primary/ that touches the raster.
//
// Fixed point: screen positions are snapped to 1/256 pixel (SUBPIXEL_BITS = 8), origin at the
// top-left image corner, y down; pixel (x, y) has its centre at (256 x + 128, 256 y + 128). Edge
// functions are evaluated in 64-bit integers, so that they are exact: for an edge shared by two
// triangles, one triangle's edge function is exactly the negative of the other's at every pixel
// centre, and the top-left rule (below) gives a centre lying exactly on the edge to exactly one of
// them. Guard-band clipping (raster_setup.comp) keeps every snapped coordinate within +-2^29, so
// edge-vector components fit in 31 bits and the edge functions' products in 62 bits.
//
// Define PRIMARY_SET before including to place the pass's own buffers in another set (the
// setup pass reads the scene in set 0 and its own buffers in set 1).
#ifndef DOFRAY_PRIMARY_RASTER_COMMON_GLSL
#define DOFRAY_PRIMARY_RASTER_COMMON_GLSL

#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_KHR_shader_subgroup_ballot : require

#include "common/layers.glsl"

#ifndef PRIMARY_SET
#define PRIMARY_SET 0
#endif

#define SUBPIXEL_BITS 8
#define SUBPIXEL_ONE 256
#define SUBPIXEL_HALF 128
// Snapped coordinates are clamped to this magnitude (the guard band lies just inside it).
#define FIXED_LIMIT 536870912
#define BIN_SIZE 16

// Counters in the `stats` buffer (host mirror: `LayerStats` in engine/src/primary/mod.rs).
#define STAT_RECORDS_REQUESTED 0   // setup records the clipped triangles asked for
#define STAT_PAIRS_REQUESTED 1     // (record, bin) pairs asked for
#define STAT_FRAGMENTS 2           // fragments rasterized by the histogram pass
#define STAT_COLLISIONS 3          // fragments lost to a bucket shared with a nearer one
#define STAT_BEYOND_LAYERS 4       // fragments behind the last kept layer
#define STAT_LAYERS 5              // layer texels written (sum over pixels of their layer count)
#define STAT_COVERED_PIXELS 6      // pixels with at least one layer
#define STAT_TRUNCATED_PIXELS 7    // pixels with more occupied subintervals than layers
#define STAT_CLIPPED_TRIANGLES 8   // triangles that crossed the near plane or the guard band
#define STAT_SMALL_RECORDS 9       // setup records rasterized over their own bounds (raster_small.glsl)
#define STAT_CONE_CULLED 10        // triangles facing away from every ray of the view's cone (raster_setup.comp)
#define STAT_SURFACE_CULLED 11     // fragments in front of the view's own surface (peel_fragment.glsl)
#define STAT_TRIANGLES_KEPT 12     // triangles cull_triangles.comp passes on to the setup
#define STAT_TRIANGLES_CLIPPED 13  // of those, the ones that cross the near plane or the guard band
#define STAT_TRIANGLES_PLAIN 14    // and the others
#define STAT_CHUNKS_KEPT 15        // chunks of 64 triangles cull_chunks.comp kept
#define STAT_LISTED_BINS 16        // bins with pairs, listed by bin_scan.comp for raster_bins.glsl
#define STAT_COUNT 17

// raster.peel.z: drop fragments nearer than the view's own surface at their pixel (a virtual
// viewpoint's cull 2, peel_fragment.glsl).
#define FLAG_CULL_SURFACE 1u
// raster.peel.z: tag the setup records of specular triangles (SPECULAR_TAG of
// common/layers.glsl on their triangle id), and with them the layer texels they leave (a
// cluster image's, PEEL_PAIRED).
#define FLAG_TAG_SPECULAR 2u
// raster.peel.z, with FLAG_TAG_SPECULAR: the peeling's pass 2 gathers the specular texels'
// depth ranges apart, the second range of a paired pyramid.
#define FLAG_SPLIT_SPECULAR 4u
// raster.peel.z, with PEEL_PAIRED and without FLAG_TAG_SPECULAR (the camera's layers): the two
// ranges of a pixel are its near and far layers' apart, split at the widest gap between its
// kept depth subintervals, so that a lens ray passing between a near surface and what lies far
// behind it skips the pixel (common/pyramid.glsl's gap split).
#define FLAG_GAP_SPLIT 8u

struct RasterData {
    vec4 eye;       // xyz: viewpoint; w: near plane (view-axis depth)
    vec4 right;     // xyz: unit right; w: tan of the half field of view along x
    vec4 up;        // xyz: unit up; w: tan of the half field of view along y
    vec4 forward;   // xyz: unit view direction (depth axis); w: unused
    vec4 guard;     // x, y: guard-band slopes |x| <= x z, |y| <= y z; z, w: half width, half height
    uvec4 size;     // width, height, bins along x, bins along y
    uvec4 caps;     // setup-record capacity, pair capacity, scene triangles, layers per pixel
    uvec4 peel;     // subintervals per pixel, histogram words per pixel, FLAG_*, unused
    // A virtual viewpoint's cull 3 (raster_setup.comp): a triangle whose normal n, turned to
    // the side its vertex normals point to, has dot(n, cull.xyz) > cull.w faces away from every
    // ray of the view's cone; cull.w >= 2 culls nothing.
    vec4 cull;
};

layout(std140, set = PRIMARY_SET, binding = 0) uniform RasterParams { RasterData data; } raster_params;

// Read through subgroupBroadcastFirst, as `scene` is and for the same reason (common/scene.glsl).
RasterData raster = RasterData(
    subgroupBroadcastFirst(raster_params.data.eye),
    subgroupBroadcastFirst(raster_params.data.right),
    subgroupBroadcastFirst(raster_params.data.up),
    subgroupBroadcastFirst(raster_params.data.forward),
    subgroupBroadcastFirst(raster_params.data.guard),
    subgroupBroadcastFirst(raster_params.data.size),
    subgroupBroadcastFirst(raster_params.data.caps),
    subgroupBroadcastFirst(raster_params.data.peel),
    subgroupBroadcastFirst(raster_params.data.cull));

// A setup record: one screen-space triangle after clipping, 48 bytes as 3 uvec4:
//   [0] x0 y0 x1 y1 (fixed point, as int bits)
//   [1] x2 y2 iz0 iz1 (iz: 1 / view depth of the vertex, as float bits)
//   [2] iz2, triangle id, pixel bounds min (x | y << 16), pixel bounds max (x | y << 16)
// Vertices are ordered so that the signed area is positive. The pixel bounds are inclusive and
// already clamped to the image: the pixels whose centres may be covered.

// The edge a -> b as E(p) = A px + B py + C (exactly (b - a) x (p - a) in y-down screen space).
// Positive inside a positively oriented triangle.
void edge_setup(ivec2 a, ivec2 b, out ivec2 ab, out int64_t c) {
    ab = ivec2(a.y - b.y, b.x - a.x);
    c = -(int64_t(ab.x) * int64_t(a.x) + int64_t(ab.y) * int64_t(a.y));
}

// Top-left rule for a positively oriented triangle in y-down coordinates: an edge owns the pixel
// centres lying exactly on it if it is a left edge (going up) or a top edge (horizontal, going
// right). An edge and its reverse never both qualify, so a shared edge's centres go to exactly
// one of its two triangles.
bool edge_is_top_left(ivec2 a, ivec2 b) {
    int dy = b.y - a.y;
    int dx = b.x - a.x;
    return dy < 0 || (dy == 0 && dx > 0);
}

int64_t edge_eval(ivec2 ab, int64_t c, int64_t px, int64_t py) {
    return c + int64_t(ab.x) * px + int64_t(ab.y) * py;
}

bool edge_covers(int64_t e, bool top_left) {
    return e > 0l || (e == 0l && top_left);
}

// 1 / depth at a point with edge values e0 e1 e2 (edge i is opposite vertex i): the screen-space
// barycentric interpolation of 1 / z, which is exact for a planar triangle under perspective.
// Affine in the point, so valid outside the triangle too (the plane's extension).
float inv_depth_at(int64_t e0, int64_t e1, int64_t e2, vec3 iz) {
    precise float num = float(e0) * iz.x + float(e1) * iz.y + float(e2) * iz.z;
    precise float den = float(e0 + e1 + e2);
    return num / den;
}

// The depth at a covered pixel centre (all e >= 0, sum > 0): a convex combination of the
// vertices' 1 / z, so it lies within their depth range.
float depth_at(int64_t e0, int64_t e1, int64_t e2, vec3 iz) {
    precise float num = float(e0) * iz.x + float(e1) * iz.y + float(e2) * iz.z;
    precise float den = float(e0 + e1 + e2);
    return den / num;
}

// Subinterval (0 .. n-1) of a depth inside its bin's depth range [lo, hi], all as float bits: the
// range is cut into n equal runs of float bit patterns, which is uniform in log2 of depth to
// within a factor of 2 (a positive float's bits grow with its exponent, then its mantissa).
// Exactly floor(d n / span) in integers, so that the two peeling passes compute the same
// subinterval for the same depth; found from a float quotient corrected by one step each way
// (its error is far below one, since the quotient is below n <= 2048) rather than by a 64-bit
// division, which CPU devices run lane by lane.
uint depth_subinterval(uint bits, uint lo, uint hi, uint n) {
    if (hi <= lo) return 0u;
    uint d = clamp(bits, lo, hi) - lo;
    uint64_t span = uint64_t(hi - lo) + 1ul;
    uint64_t num = uint64_t(d) * uint64_t(n);
    uint q = uint(float(d) * (float(n) / float(span)));
    if (uint64_t(q) * span > num) q -= 1u;
    else if ((uint64_t(q) + 1ul) * span <= num) q += 1u;
    return q;
}

// Small triangles (snapped extent at most SMALL_EXTENT in x and y) are rasterized over their own
// pixel bounds by one invocation each (raster_small.glsl) instead of by every invocation of each
// bin they touch: a bin's workgroup tests all its 256 pixels against each of its records. Their
// edge functions, relative to a point of the bounds, fit in 32 bits.
#define SMALL_EXTENT (64 * SUBPIXEL_ONE)

bool extent_is_small(ivec2 mn, ivec2 mx) {
    return all(lessThanEqual(mx - mn, ivec2(SMALL_EXTENT)));
}

// Signed distance to clip plane `p` (inside when >= 0): 0 near, 1-4 the guard band.
float plane_distance(int p, vec3 v) {
    precise float d;
    if (p == 0) d = v.z - raster.eye.w;
    else if (p == 1) d = raster.guard.x * v.z + v.x;
    else if (p == 2) d = raster.guard.x * v.z - v.x;
    else if (p == 3) d = raster.guard.y * v.z + v.y;
    else d = raster.guard.y * v.z - v.y;
    return d;
}

// A vertex in view space (x right, y up, z the linear depth), as every pass that tests it
// against the planes computes it, bit for bit.
vec3 view_vertex(vec3 p) {
    precise vec3 d = p - raster.eye.xyz;
    precise vec3 v;
    v.x = d.x * raster.right.x + d.y * raster.right.y + d.z * raster.right.z;
    v.y = d.x * raster.up.x + d.y * raster.up.y + d.z * raster.up.z;
    v.z = d.x * raster.forward.x + d.y * raster.forward.y + d.z * raster.forward.z;
    return v;
}

// A view-space vertex inside the near and guard-band planes, snapped to fixed point: as the
// setup snaps it, bit for bit.
ivec2 snap(vec3 v) {
    precise float sx = (v.x / (v.z * raster.right.w)) * raster.guard.z + raster.guard.z;
    precise float sy = raster.guard.w - (v.y / (v.z * raster.up.w)) * raster.guard.w;
    vec2 f = floor(vec2(sx, sy) * float(SUBPIXEL_ONE) + 0.5);
    f = clamp(f, vec2(-float(FIXED_LIMIT)), vec2(float(FIXED_LIMIT)));
    return ivec2(f);
}

// The pixels [lo, hi] of the image whose centres (256 p + 128) lie inside the snapped bounds
// [mn, mx]; false when there is none, so that the triangle covers no pixel.
bool centres_within(ivec2 mn, ivec2 mx, out ivec2 lo, out ivec2 hi) {
    lo = max((mn + (SUBPIXEL_HALF - 1)) >> SUBPIXEL_BITS, ivec2(0));
    hi = min((mx - SUBPIXEL_HALF) >> SUBPIXEL_BITS, ivec2(raster.size.xy) - 1);
    return all(lessThanEqual(lo, hi));
}

// Planes 0 to 4 that v lies outside of, as bits.
uint outside_planes(vec3 v) {
    uint mask = 0u;
    for (int p = 0; p < 5; ++p) {
        if (plane_distance(p, v) < 0.0) mask |= 1u << p;
    }
    return mask;
}

// A setup record unpacked (raster_setup.comp writes it, bin_scatter.comp reads it back).
struct RasterTri {
    ivec2 v[3];
    vec3 iz;
    uint tri;
    uvec2 box_min;  // inclusive pixel bounds, clamped to the image
    uvec2 box_max;
};

RasterTri unpack_record(uvec4 r0, uvec4 r1, uvec4 r2) {
    RasterTri t;
    t.v[0] = ivec2(r0.xy);
    t.v[1] = ivec2(r0.zw);
    t.v[2] = ivec2(r1.xy);
    t.iz = vec3(uintBitsToFloat(r1.z), uintBitsToFloat(r1.w), uintBitsToFloat(r2.x));
    t.tri = r2.y;
    t.box_min = uvec2(r2.z & 0xffffu, r2.z >> 16);
    t.box_max = uvec2(r2.w & 0xffffu, r2.w >> 16);
    return t;
}

int64_t pixel_centre(uint p) {
    return int64_t(p) * int64_t(SUBPIXEL_ONE) + int64_t(SUBPIXEL_HALF);
}

// Twice the signed area of the snapped triangle (a, b, c): positive when it is positively
// oriented, 0 when degenerate (the setup gives it no record).
int64_t doubled_area(ivec2 a, ivec2 b, ivec2 c) {
    ivec2 ab;
    int64_t k;
    edge_setup(a, b, ab, k);
    return edge_eval(ab, k, int64_t(c.x), int64_t(c.y));
}

// Whether each edge of the positively oriented triangle v reaches a pixel centre of the
// rectangle [lo, hi] (inclusive pixel indices), by the fill rule at the rectangle's corner
// where the edge function is largest; with the edges' functions. For one pixel (lo == hi),
// exactly whether the triangle covers its centre.
bool edges_reach_rect(ivec2 v[3], uvec2 lo, uvec2 hi, out ivec2 ab[3], out int64_t c[3]) {
    for (int i = 0; i < 3; ++i) {
        ivec2 a = v[(i + 1) % 3];
        ivec2 b = v[(i + 2) % 3];
        edge_setup(a, b, ab[i], c[i]);
        int64_t px = pixel_centre(ab[i].x > 0 ? hi.x : lo.x);
        int64_t py = pixel_centre(ab[i].y > 0 ? hi.y : lo.y);
        if (!edge_covers(edge_eval(ab[i], c[i], px, py), edge_is_top_left(a, b))) return false;
    }
    return true;
}

// Whether the triangle may cover a pixel centre of the rectangle [lo, hi] (inclusive pixel
// indices): exact, since each edge function is affine and its largest value over the rectangle's
// centres is at one of its corners. Also returns the range of 1 / depth of the triangle's plane
// over the rectangle (at its corners, clamped to the vertices' range): a bound on the depth of
// every fragment the triangle has there.
bool rect_overlaps(RasterTri t, uvec2 lo, uvec2 hi, out vec2 inv_range) {
    ivec2 ab[3];
    int64_t c[3];
    inv_range = vec2(0.0);
    if (!edges_reach_rect(t.v, lo, hi, ab, c)) return false;
    float lo_iz = min(t.iz.x, min(t.iz.y, t.iz.z));
    float hi_iz = max(t.iz.x, max(t.iz.y, t.iz.z));
    float inv_lo = 3.0e38;
    float inv_hi = -3.0e38;
    for (int k = 0; k < 4; ++k) {
        int64_t px = pixel_centre((k & 1) != 0 ? hi.x : lo.x);
        int64_t py = pixel_centre((k & 2) != 0 ? hi.y : lo.y);
        float inv = inv_depth_at(edge_eval(ab[0], c[0], px, py), edge_eval(ab[1], c[1], px, py), edge_eval(ab[2], c[2], px, py), t.iz);
        inv_lo = min(inv_lo, inv);
        inv_hi = max(inv_hi, inv);
    }
    inv_lo = max(inv_lo, lo_iz);
    inv_hi = min(inv_hi, hi_iz);
    inv_range = inv_lo <= inv_hi ? vec2(inv_lo, inv_hi) : vec2(lo_iz, hi_iz);
    return true;
}

#endif
