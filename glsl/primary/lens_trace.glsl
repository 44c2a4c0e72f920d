// Lens rays against the camera's layered image (Lee et al. 2010; the paper's section 3.1): the
// parameters, bindings and functions shared by the primary trace (glsl/primary/trace.comp) and
// the secondary stage's per-cluster pass that re-traces primary rays
// (glsl/secondary/trace.comp). Host mirror of the parameters: engine/src/primary/trace.rs.
//
// Per 8x8 screen tile and lens sector, the rays share one footprint bound narrowed with the
// depth bounds (`tile_sector_bound`, computed once a frame by primary/tile_bounds.comp); each
// lens ray then walks its footprint and tests the layers of every pixel it meets there
// (`test_pixel`).
#ifndef DOFRAY_LENS_TRACE_GLSL
#define DOFRAY_LENS_TRACE_GLSL

// The screen tiles that share a footprint bound: LENS_TILE pixels square, the primary trace's
// 8x8 workgroup.
#define LENS_TILE 8u

#include "common/subgroup.glsl"
#include "common/scene.glsl"
#include "common/sampling.glsl"
#include "common/camera.glsl"
#include "common/shading.glsl"
#include "common/bvh.glsl"
#include "common/layers.glsl"
#include "common/pyramid.glsl"

layout(std430, set = 1, binding = 0) buffer Accum { vec4 accum[]; };
// The camera's layer texels (common/layers.glsl).
layout(set = 1, binding = 1, rg32ui) uniform readonly uimageBuffer layer_texels;
uint64_t camera_layer(uint i) { return LAYER_TEXEL(layer_texels, i); }
// The depth bounds, N-buffer levels or a pyramid (common/layers.glsl, common/pyramid.glsl),
// word by word, as a texel buffer too.
layout(set = 1, binding = 2, r32ui) uniform readonly uimageBuffer level_words;
uint level_word(uint i) { return imageLoad(level_words, int(i)).x; }
// The same two words at a time, for a gap pyramid's texels (CAMERA_GAP): the passes that walk
// or narrow over the camera's pyramid (primary/trace.comp, primary/tile_bounds.comp) define
// CAMERA_PAIRS_BINDING and bind the bounds there again; the secondary stage's, which never
// read the camera's pyramid, read words.
#ifdef CAMERA_PAIRS_BINDING
layout(set = 1, binding = CAMERA_PAIRS_BINDING, rg32ui) uniform readonly uimageBuffer level_pairs;
uvec2 level_pair(uint i) { return imageLoad(level_pairs, int(i)).xy; }
#else
uvec2 level_pair(uint i) { return uvec2(level_word(2u * i), level_word(2u * i + 1u)); }
#endif
// [0] DDA steps, [1] exact hits, [2] depth-rule hits, [3] misses, [4] rays cut by the step cap,
// [5] layer texels read, [6] exact triangle tests, [7] N-buffer texels read.
layout(std430, set = 1, binding = 3) buffer TraceStats { uint stats[]; };

// The counters above, tallied per invocation and added to `stats` once (flush_lens_tallies),
// summed over the subgroup first (ADD_OVER_SUBGROUP, common/subgroup.glsl).
uint tally_0 = 0u, tally_1 = 0u, tally_2 = 0u, tally_3 = 0u, tally_4 = 0u, tally_5 = 0u, tally_6 = 0u, tally_7 = 0u;

void flush_lens_tallies() {
    ADD_OVER_SUBGROUP(stats[0], tally_0);
    ADD_OVER_SUBGROUP(stats[1], tally_1);
    ADD_OVER_SUBGROUP(stats[2], tally_2);
    ADD_OVER_SUBGROUP(stats[3], tally_3);
    ADD_OVER_SUBGROUP(stats[4], tally_4);
    ADD_OVER_SUBGROUP(stats[5], tally_5);
    ADD_OVER_SUBGROUP(stats[6], tally_6);
    ADD_OVER_SUBGROUP(stats[7], tally_7);
}

#define HIT_DEPTH 0u
#define HIT_EXACT 1u
#define HIT_EXACT_NEIGHBOURS 2u
// The hit test a pipeline is built for (`HitTest` on the host): one pipeline per test, so that
// none carries the code of the others.
layout(constant_id = 2) const uint HIT_TEST = HIT_EXACT;
// Angular sectors of the lens disk that share a footprint bound: 1, 4 or 16
// (`LayeredSettings::sectors`).
layout(constant_id = 5) const uint SECTORS = 4u;
// The camera's layers keep a depth pyramid (`DepthBounds::Pyramid`, common/pyramid.glsl) in
// `levels`, else N-buffers (common/layers.glsl).
layout(constant_id = 6) const bool CAMERA_PYRAMID = true;
// With a pyramid, lens rays walk it hierarchically (`LayeredSettings::hierarchical_walk`), as
// secondary rays walk the cluster images (secondary/cluster_trace.glsl); else, and with the
// neighbour test (whose hits a cell's own range does not bound), pixel by pixel.
layout(constant_id = 7) const bool CAMERA_HIERARCHICAL = true;
// The camera's pyramid is paired with the gap split (`LayeredSettings::gap_pyramid`;
// common/pyramid.glsl): each texel holds the near and far sides of its widest depth gap, and a
// ray's span that falls into the gap skips the block.
layout(constant_id = 17) const bool CAMERA_GAP = false;
// Diffuse hits take the shading primary/shade_texels.comp gave their layer texel instead of
// their own (`LayeredSettings::shade_texels`; the primary trace only): trace_lens_ray then
// leaves their `surface` unset.
layout(constant_id = 10) const bool SHADE_TEXELS = false;
// The kernel of the screen tiles none of whose lens rays can meet a layer (no sector of the
// tile has a depth bound: `TILE_MISSES`, primary/tile_classes.comp): built without the walk,
// every ray takes the environment.
layout(constant_id = 20) const bool CAMERA_MISSES = false;

layout(push_constant) uniform LayeredTraceParams {
    uint sample_begin;
    uint sample_end;
    uint sample_count;
    uint layers_per_pixel;
    uint levels;          // N-buffer levels stored
    uint half_precision;  // N-buffer encoding (common/layers.glsl)
    uint iterations;      // footprint narrowing iterations
    uint max_steps;       // DDA cells per ray at most
    float thickness;      // depth rule: relative slack beyond the ray's depth span in a pixel
    uint layer_width;     // the layered image: the output plus a guard band on every side
    uint layer_height;
    uint margin;          // guard band, pixels
    // A pass that adds its own fields after these (the secondary stage's,
    // secondary/cluster_trace.glsl) defines LENS_PARAMS_MORE before including this file.
#ifdef LENS_PARAMS_MORE
    LENS_PARAMS_MORE
#endif
} params;

#define LAYER_SIZE ivec2(params.layer_width, params.layer_height)

#define INF uintBitsToFloat(0x7f800000u)

vec2 level_texel(uint level, uint p) {
    uint pixels = params.layer_width * params.layer_height;
    if (params.half_precision != 0u) return nbuffer_decode_f16(level_word(level * pixels + p));
    uint i = 2u * (level * pixels + p);
    return vec2(uintBitsToFloat(level_word(i)), uintBitsToFloat(level_word(i + 1u)));
}

// The tiles' footprint bounds are shared by their rays: read finely (up to 8 x 8 texels).
DEFINE_PYRAMID_BOUNDS(camera_pyramid_bounds, level_word, 0u, params.layer_width, params.layer_height, params.levels, 2, tally_7 += 1u, false)

// Texel q of level k of the camera's gap pyramid: its near range, then its far one (+inf,
// -inf where empty), two f16 ranges in two words (at level 0 the first two of the pixel's
// four).
vec4 camera_gap_ranges(uint k, ivec2 q) {
    tally_7 += 1u;
    uint word;
    if (k == 0u) {
        word = PAIRED_LEVEL0_WORD(uint(q.y) * params.layer_width + uint(q.x));
    } else {
        uint w = (params.layer_width + (1u << k) - 1u) >> k;
        word = pyramid_level_offset(level_word, 0u, k) + 2u * (uint(q.y) * w + uint(q.x));
    }
    uvec2 pair = level_pair(word >> 1);
    return vec4(unpackHalf2x16(pair.x), unpackHalf2x16(pair.y));
}

vec2 camera_gap_hull(uint k, ivec2 q) {
    vec4 r = camera_gap_ranges(k, q);
    return vec2(min(r.x, r.z), max(r.y, r.w));
}

// The range of a gap pyramid over the pixel rectangle [lo, hi], finely as a tile's bound is
// read (as camera_pyramid_bounds): the hull of both sides of each texel.
DEFINE_PYRAMID_RECT(camera_gap_bounds, camera_gap_hull, params.layer_width, params.layer_height, params.levels, 2)

// Min and max layer depth over the pixel rectangle [lo, hi] (inclusive), from the N-buffers:
// squares of the largest stored level that fits, anchored so that they cover the rectangle;
// or the range of the depth pyramid's blocks that cover it.
vec2 depth_bounds(ivec2 lo, ivec2 hi) {
    if (CAMERA_PYRAMID && CAMERA_GAP) return camera_gap_bounds(lo, hi);
    if (CAMERA_PYRAMID) return camera_pyramid_bounds(lo, hi);
    ivec2 size = LAYER_SIZE;
    lo = clamp(lo, ivec2(0), size - 1);
    hi = clamp(hi, ivec2(0), size - 1);
    ivec2 extent = hi - lo + 1;
    int n = min(findMSB(uint(max(extent.x, extent.y))), int(params.levels) - 1);
    int s = 1 << n;
    vec2 b = vec2(INF, -INF);
    // With n capped by the stored levels a big rectangle needs a grid of squares; at most
    // (extent / s + 1)^2 reads, bounded because s >= extent / 2 unless levels are few.
    for (int y = lo.y; ; y += s) {
        int yy = min(y, hi.y - s + 1);
        for (int x = lo.x; ; x += s) {
            int xx = min(x, hi.x - s + 1);
            vec2 t = level_texel(uint(n), uint(max(yy, lo.y) * size.x + max(xx, lo.x)));
            tally_7 += 1u;
            b = vec2(min(b.x, t.x), max(b.y, t.y));
            if (x + s > hi.x) break;
        }
        if (y + s > hi.y) break;
    }
    return b;
}

// Angular sector k of S on the unit lens disk, starting at -45 degrees (the concentric map's
// wedge boundary): its bounding box.
vec4 sector_box(uint k, uint count) {
    if (count <= 1u) return vec4(-1.0, -1.0, 1.0, 1.0);
    float a0 = -0.25 * PI + 2.0 * PI * float(k) / float(count);
    float a1 = -0.25 * PI + 2.0 * PI * float(k + 1u) / float(count);
    vec2 p0 = vec2(cos(a0), sin(a0)), p1 = vec2(cos(a1), sin(a1));
    vec2 lo = min(vec2(0.0), min(p0, p1)), hi = max(vec2(0.0), max(p0, p1));
    // Axis directions inside the angular range extend the box to the unit circle.
    for (int q = -1; q <= 4; ++q) {
        float a = 0.5 * PI * float(q);
        if (a > a0 && a < a1) {
            vec2 e = vec2(cos(a), sin(a));
            lo = min(lo, e);
            hi = max(hi, e);
        }
    }
    return vec4(lo, hi);
}

uint sector_of(vec2 lens, uint count) {
    if (count <= 1u) return 0u;
    if (count == 4u) {
        // The quadrants of the concentric map's wedges, by comparisons: sector k spans the
        // angles [-45 + 90 k, 45 + 90 k) degrees.
        if (lens.x > 0.0 && lens.y >= -lens.x && lens.y < lens.x) return 0u;
        if (lens.y > 0.0 && lens.x <= lens.y && lens.x > -lens.y) return 1u;
        if (lens.x < 0.0 && lens.y <= -lens.x && lens.y > lens.x) return 2u;
        return (lens.x == 0.0 && lens.y == 0.0) ? 0u : 3u;
    }
    float a = atan(lens.y, lens.x) + 0.25 * PI;  // (-3pi/4, 5pi/4]
    a = mod(a, 2.0 * PI);
    return min(uint(a / (2.0 * PI) * float(count)), count - 1u);
}

// Interval product [a] * [b].
vec2 imul(vec2 a, vec2 b) {
    vec4 p = vec4(a.x * b.x, a.x * b.y, a.y * b.x, a.y * b.y);
    return vec2(min(min(p.x, p.y), min(p.z, p.w)), max(max(p.x, p.y), max(p.z, p.w)));
}

// Pixel-space scale of lens offsets: a lens point L shifts the image of depth z by
// k * L * (1/z - 1/focus) pixels (the same in the output and the guard-banded layer image).
vec2 lens_scale() {
    float t = scene.cam_right.w;
    float aspect = scene.cam_up.w;
    return vec2(float(scene.image.x) / (2.0 * t * aspect), -float(scene.image.y) / (2.0 * t));
}

// Narrowed depth interval of the rays of this tile whose lens point lies in `box` (unit disk
// units), starting from the layers' global range.
vec2 narrow(vec2 tile_lo, vec2 tile_hi, vec4 box, vec2 global) {
    float r = scene.cam_position.w;
    float inv_f = 1.0 / scene.cam_forward.w;
    vec2 k = lens_scale();
    vec2 z = global;
    for (uint i = 0u; i < params.iterations; ++i) {
        if (!(z.x <= z.y)) break;
        vec2 delta = vec2(1.0 / z.y - inv_f, 1.0 / z.x - inv_f);
        vec2 ox = imul(k.x * r * vec2(box.x, box.z), delta);
        vec2 oy = imul(k.y * r * vec2(box.y, box.w), delta);
        ivec2 lo = ivec2(floor(tile_lo + vec2(ox.x, oy.x)));
        ivec2 hi = ivec2(floor(tile_hi + vec2(ox.y, oy.y)));
        ivec2 size = LAYER_SIZE;
        if (hi.x < 0 || hi.y < 0 || lo.x >= size.x || lo.y >= size.y) return vec2(INF, -INF);
        vec2 b = depth_bounds(lo, hi);
        z = vec2(max(z.x, b.x), min(z.y, b.y));
    }
    return z;
}

struct LayerHit {
    float z;
    uint tri;
    float u, v;
    bool exact;
    uint texel;  // index of the layer texel that gave it
};

// Exact test of the ray against the triangles stored in pixel p's layers: the nearest hit whose
// depth lies in [lo, hi], the span of depths over which the ray is inside the cell under test.
bool exact_candidates(uint p, float lo, float hi, BvhRay br, float focus, inout LayerHit best) {
    bool found = false;
    for (uint k = 0u; k < params.layers_per_pixel; ++k) {
        uint64_t t = camera_layer(p * params.layers_per_pixel + k);
        tally_5 += 1u;
        if (layer_is_empty(t)) break;
        uint tri = layer_triangle(t);
        tally_6 += 1u;
        float th, u, v;
        if (bvh_triangle(br, tri, 0.0, INF, th, u, v)) {
            float zh = th * focus;
            if (zh >= lo && zh <= hi && zh < best.z) {
                best = LayerHit(zh, tri, u, v, true, p * params.layers_per_pixel + k);
                found = true;
            }
        }
    }
    return found;
}

// Tests the layers of cell `cell` against the ray's depth span [z_in, z_out] there. Layers are
// taken nearest first and the first that the ray meets wins, so a surface hides what lies
// behind it even where the exact test misses its stored triangle.
bool test_pixel(ivec2 cell, float z_in, float z_out, BvhRay br, float focus, inout LayerHit best) {
    uint p = uint(cell.y) * params.layer_width + uint(cell.x);
    float span = z_out - z_in;
    float lo = z_in - params.thickness * span - 1e-4 * z_in;
    float hi = z_out + params.thickness * span + 1e-4 * z_out;
    LayerHit c = LayerHit(INF, 0u, 0.0, 0.0, false, 0u);
    for (uint k = 0u; k < params.layers_per_pixel; ++k) {
        uint64_t t = camera_layer(p * params.layers_per_pixel + k);
        tally_5 += 1u;
        if (layer_is_empty(t)) break;
        uint tri = layer_triangle(t);
        if (HIT_TEST != HIT_DEPTH) {
            tally_6 += 1u;
            float th, u, v;
            if (bvh_triangle(br, tri, 0.0, INF, th, u, v)) {
                float zh = th * focus;
                if (zh >= lo && zh <= hi) {
                    c = LayerHit(zh, tri, u, v, true, p * params.layers_per_pixel + k);
                    break;
                }
            }
        }
        float d = layer_depth(t);
        if (d > hi) break;
        // The depth rule; with the exact test, only as a fallback (the texel's triangle is not
        // where the ray is: a neighbour the layer did not keep) and without slack.
        if (HIT_TEST == HIT_DEPTH ? d >= lo : (d >= z_in && d <= z_out)) {
            c = LayerHit(d, tri, -1.0, -1.0, false, p * params.layers_per_pixel + k);
            break;
        }
    }
    if (HIT_TEST == HIT_EXACT_NEIGHBOURS) {
        // A ray crossing the cell off its centre may meet, in front of what the cell's texels
        // show, a triangle that only a neighbouring texel kept (a silhouette, a small
        // triangle): those are tested exactly, and only a nearer hit replaces the cell's.
        const ivec2 offsets[4] = ivec2[4](ivec2(1, 0), ivec2(-1, 0), ivec2(0, 1), ivec2(0, -1));
        for (int i = 0; i < 4; ++i) {
            ivec2 q = cell + offsets[i];
            if (q.x < 0 || q.y < 0 || q.x >= LAYER_SIZE.x || q.y >= LAYER_SIZE.y) continue;
            exact_candidates(uint(q.y) * params.layer_width + uint(q.x), lo, min(hi, c.z), br, focus, c);
        }
    }
    if (c.z < INF) {
        best = c;
        return true;
    }
    return false;
}

// Barycentrics of the ray's point at depth z on triangle tri's plane, clamped into it.
vec2 plane_barycentrics(uint tri, vec3 o, vec3 d, float z, float focus) {
    return clamped_barycentrics(tri, o + d * (z / focus));
}

// What a lens ray met in the layers.
struct PrimaryHit {
    Ray ray;
    bool hit;
    Surface surface;  // unset for a diffuse hit with SHADE_TEXELS
    uint material;
    uint texel;       // the layer texel of the hit
};

// The ray's depth span between depths za and zb (where its segment enters and leaves a cell or
// block: 1 / depth is affine along it), widened as test_pixel and cluster_test_pixel widen it:
// every depth at which a pixel's test there can meet a layer, by the exact test or the depth
// rule.
vec2 widened_depth_span(float za, float zb) {
    float lo = min(za, zb), hi = max(za, zb), span = hi - lo;
    return vec2(lo - params.thickness * span - 1e-4 * lo, hi + params.thickness * span + 1e-4 * hi);
}

// A Hi-Z walk (as screen-space ray tracers walk a depth pyramid, Uludag 2014, here over every
// layer at once) of the segment p0 + l dp, l in [l_in, l_end], over a size.x x size.y layered
// image with a depth pyramid: a block whose conservative range the ray's depth span over the
// block misses holds nothing the ray can meet there, by the exact test or the depth rule, so
// the walk skips to the block's exit and climbs a level; otherwise it descends, down to the
// pixels whose layers it tests. Same hits as the unit walk, in the same order. The camera's
// walk (walk_camera_pyramid) and the cluster images' (secondary/cluster_trace.glsl) share it:
// each defines its walk to the next candidate pixel with DEFINE_HIZ_NEXT_CANDIDATE over its
// own pyramid, and loops "next candidate, test it, hiz_past_candidate", so that lock-step
// lanes pay the layer test per candidate pixel, not per step of the walk.
struct HizWalk {
    vec2 p0, dp, inv;
    ivec2 stp, size;
    ivec2 cell, blk;   // the pixel the walk is at, and its block at `level`
    float l_in, l_out, l_end;
    // 1 / depth at l = 0 and l = 1, and the depths at l_in and l_out: each step divides once,
    // for l_out, and takes l_in's depth from the step before (the same bits: the same
    // expression of the same value).
    float w0, w1, z_in, z_out;
    vec2 te;           // where the segment leaves the block, along each axis
    uint level, top, steps, max_steps;
};

HizWalk hiz_start(vec2 p0, vec2 dp, float l_begin, float l_end, float w0, float w1, ivec2 size, uint levels) {
    HizWalk w;
    w.w0 = w0;
    w.w1 = w1;
    w.z_in = 1.0 / mix(w0, w1, l_begin);
    w.z_out = w.z_in;
    w.p0 = p0;
    w.dp = dp;
    w.inv = vec2(abs(dp.x) > 1e-12 ? 1.0 / dp.x : INF, abs(dp.y) > 1e-12 ? 1.0 / dp.y : INF);
    w.stp = ivec2(sign(dp));
    w.size = size;
    w.cell = clamp(ivec2(floor(p0 + dp * l_begin)), ivec2(0), size - 1);
    w.blk = w.cell;
    w.l_in = l_begin;
    w.l_out = l_end;
    w.l_end = l_end;
    w.te = vec2(INF);
    w.level = 0u;
    w.top = levels - 1u;
    w.steps = 0u;
    w.max_steps = 8u * uint(max(size.x, size.y)) + 8u;
    return w;
}

// The first pixel past block `blk` of level `level` of the walk: across the axis the segment
// leaves it by (the nearer exit `te`), on the other axis the pixel under the exit point, kept
// inside the block's rows or columns against rounding; false when that leaves the image.
bool hiz_past_block(inout HizWalk w, uint level) {
    int lo_x = w.blk.x << int(level), lo_y = w.blk.y << int(level);
    int hi_x = ((w.blk.x + 1) << int(level)) - 1, hi_y = ((w.blk.y + 1) << int(level)) - 1;
    vec2 q = w.p0 + w.dp * w.l_out;
    if (w.te.x < w.te.y) {
        w.cell = ivec2(w.stp.x > 0 ? hi_x + 1 : lo_x - 1, clamp(int(floor(q.y)), lo_y, hi_y));
    } else {
        w.cell = ivec2(clamp(int(floor(q.x)), lo_x, hi_x), w.stp.y > 0 ? hi_y + 1 : lo_y - 1);
    }
    return w.cell.x >= 0 && w.cell.y >= 0 && w.cell.x < w.size.x && w.cell.y < w.size.y;
}

// After a candidate pixel whose test found nothing: on past it, to the next pixel at level 0;
// false when the walk is over. Level 0, not 1: the pixel after a failed candidate is most often
// a candidate too (a secondary ray stays within the range of the mirror or water surface it
// left for a few pixels), and testing it there saves a step up and a step down; where it is
// not, the walk climbs from there as after any block it skips.
bool hiz_past_candidate(inout HizWalk w) {
    w.steps += 1u;
    if (w.l_out >= w.l_end) return false;
    w.l_in = w.l_out;
    w.z_in = w.z_out;
    if (!hiz_past_block(w, 0u)) return false;
    w.level = 0u;
    return true;
}

// Defines bool NAME(inout HizWalk w): walks on to the next pixel whose layers the ray can meet
// (w.cell, the ray inside it over [w.l_in, w.l_out], at depths w.z_in to w.z_out); false when
// there is none. BLOCK_MEETS(level, blk, span) says whether depth span `span`
// (widened_depth_span) meets a layer of block `blk` of `level`.
// Past a block it skips, the walk climbs a level only once it has left that block's parent:
// inside it, the parent is most often the block it has just come down from, which met the ray
// there, and reading it again would mostly cost a step back down. Either way the walk skips only
// blocks the ray cannot meet, so the candidates and their order do not change.
#define DEFINE_HIZ_NEXT_CANDIDATE(NAME, BLOCK_MEETS) \
bool NAME(inout HizWalk w) { \
    for (; w.steps < w.max_steps; ++w.steps) { \
        w.blk = w.cell >> int(w.level); \
        vec2 exit_edge = vec2(mix(w.blk << int(w.level), (w.blk + 1) << int(w.level), greaterThan(w.dp, vec2(0.0)))); \
        w.te = vec2(abs(w.dp.x) > 1e-12 ? (exit_edge.x - w.p0.x) * w.inv.x : INF, abs(w.dp.y) > 1e-12 ? (exit_edge.y - w.p0.y) * w.inv.y : INF); \
        w.l_out = max(w.l_in, min(min(w.te.x, w.te.y), w.l_end)); \
        w.z_out = 1.0 / mix(w.w0, w.w1, w.l_out); \
        if (BLOCK_MEETS(w.level, w.blk, widened_depth_span(w.z_in, w.z_out))) { \
            if (w.level == 0u) return true; \
            w.level -= 1u; \
            continue; \
        } \
        if (w.l_out >= w.l_end) return false; \
        w.l_in = w.l_out; \
        w.z_in = w.z_out; \
        ivec2 parent = w.blk >> 1; \
        if (!hiz_past_block(w, w.level)) return false; \
        if (any(notEqual(w.cell >> int(w.level + 1u), parent))) w.level = min(w.level + 1u, w.top); \
    } \
    return false; \
}

bool camera_block_meets(uint level, ivec2 blk, vec2 span) {
    if (CAMERA_GAP) {
        vec4 r = camera_gap_ranges(level, blk);
        return (r.x <= span.y && r.y >= span.x) || (r.z <= span.y && r.w >= span.x);
    }
    vec2 b = camera_pyramid_bounds_texel(level, blk);
    return b.x <= span.y && b.y >= span.x;
}

DEFINE_HIZ_NEXT_CANDIDATE(camera_next_candidate, camera_block_meets)

// The lens ray's Hi-Z walk over the camera's depth pyramid (1 / depth going from w_near at
// l = 0 to w_far at l = 1), over [l0, l1] of its segment.
bool walk_camera_pyramid(vec2 p0, vec2 dp, float l0, float l1, float w_near, float w_far, BvhRay br, float focus, inout LayerHit best) {
    HizWalk w = hiz_start(p0, dp, l0, l1, w_near, w_far, LAYER_SIZE, params.levels);
    bool hit = false;
    while (camera_next_candidate(w)) {
        if (test_pixel(w.cell, w.z_in, w.z_out, br, focus, best)) {
            hit = true;
            break;
        }
        if (!hiz_past_candidate(w)) break;
    }
    tally_0 += w.steps + 1u;
    if (w.steps >= w.max_steps) tally_4 += 1u;
    return hit;
}

// Traces one lens ray through the layers between view depths z_range.x and z_range.y.
PrimaryHit trace_lens_ray(vec2 lens, vec2 image_point, vec2 z_range) {
    PrimaryHit result;
    result.hit = false;
    Ray ray = thin_lens_ray(lens, image_point);
    result.ray = ray;
    if (CAMERA_MISSES) {
        tally_3 += 1u;
        return result;
    }
    float focus = scene.cam_forward.w;
    // Unnormalised direction whose view-axis component is the focus distance: t * focus = depth.
    vec3 d_world = ray.dir * (focus / dot(ray.dir, scene.cam_forward.xyz));
    if (!(z_range.x <= z_range.y) || !(z_range.x > 0.0)) {
        tally_3 += 1u;
        return result;
    }
    vec2 lens_px = lens_scale() * scene.cam_position.w * lens;
    float inv_f = 1.0 / focus;
    float w_near = 1.0 / z_range.x, w_far = 1.0 / z_range.y;
    // Layer-image coordinates: the output image sits inside a guard band of `margin` pixels.
    vec2 layer_point = image_point + float(params.margin);
    vec2 p0 = layer_point + lens_px * (w_near - inv_f);
    vec2 p1 = layer_point + lens_px * (w_far - inv_f);
    // Clip the segment to the image: lambda in [l0, l1].
    vec2 size = vec2(LAYER_SIZE);
    vec2 dp = p1 - p0;
    float l0 = 0.0, l1 = 1.0;
    for (int a = 0; a < 2; ++a) {
        if (abs(dp[a]) < 1e-12) {
            if (p0[a] < 0.0 || p0[a] >= size[a]) l1 = -1.0;
        } else {
            float ta = (0.0 - p0[a]) / dp[a], tb = (size[a] - p0[a]) / dp[a];
            l0 = max(l0, min(ta, tb));
            l1 = min(l1, max(ta, tb));
        }
    }
    BvhRay br = bvh_ray(ray.origin, d_world);
    LayerHit best = LayerHit(INF, 0u, 0.0, 0.0, false, 0u);
    bool hit = false;
    if (l0 <= l1 && CAMERA_PYRAMID && CAMERA_HIERARCHICAL && HIT_TEST != HIT_EXACT_NEIGHBOURS) {
        hit = walk_camera_pyramid(p0, dp, l0, l1, w_near, w_far, br, focus, best);
    } else if (l0 <= l1) {
        // Amanatides-Woo over pixel cells from lambda l0 to l1.
        vec2 start = p0 + dp * l0;
        ivec2 cell = clamp(ivec2(floor(start)), ivec2(0), ivec2(size) - 1);
        ivec2 stp = ivec2(sign(dp));
        vec2 inv = vec2(abs(dp.x) > 1e-12 ? 1.0 / dp.x : INF, abs(dp.y) > 1e-12 ? 1.0 / dp.y : INF);
        vec2 next_boundary = vec2(cell) + vec2(greaterThan(dp, vec2(0.0)));
        vec2 tmax = vec2(abs(dp.x) > 1e-12 ? (next_boundary.x - p0.x) * inv.x : INF, abs(dp.y) > 1e-12 ? (next_boundary.y - p0.y) * inv.y : INF);
        vec2 tdelta = abs(inv);
        float l_in = l0;
        uint steps = 0u;
        for (; steps < params.max_steps; ++steps) {
            float l_out = min(min(tmax.x, tmax.y), l1);
            float w_in = mix(w_near, w_far, l_in), w_out = mix(w_near, w_far, l_out);
            if (test_pixel(cell, 1.0 / w_in, 1.0 / w_out, br, focus, best)) {
                hit = true;
                break;
            }
            if (l_out >= l1) break;
            l_in = l_out;
            if (tmax.x < tmax.y) {
                cell.x += stp.x;
                tmax.x += tdelta.x;
            } else {
                cell.y += stp.y;
                tmax.y += tdelta.y;
            }
            if (cell.x < 0 || cell.y < 0 || cell.x >= LAYER_SIZE.x || cell.y >= LAYER_SIZE.y) break;
        }
        tally_0 += steps + 1u;
        if (steps == params.max_steps) tally_4 += 1u;
    }
    if (!hit) {
        tally_3 += 1u;
        return result;
    }
    if (best.exact) tally_1 += 1u; else tally_2 += 1u;
    result.hit = true;
    result.texel = best.texel;
    if (SHADE_TEXELS) {
        result.material = triangle_at(best.tri).w;
        if (!is_specular(material_at(result.material))) return result;
    }
    vec2 uv = best.exact ? vec2(best.u, best.v) : plane_barycentrics(best.tri, ray.origin, d_world, best.z, focus);
    result.surface = surface_at(best.tri, uv.x, uv.y, ray.dir);
    result.material = result.surface.material;
    return result;
}

// Sector k's bound of up to four held in registers (b0 alone with one sector), by selects: a
// load at a per-lane address, shared or storage, is a loop over the lanes on lavapipe.
vec2 pick_sector(uint k, vec2 b0, vec2 b1, vec2 b2, vec2 b3) {
    if (SECTORS <= 1u) return b0;
    return k == 0u ? b0 : (k == 1u ? b1 : (k == 2u ? b2 : b3));
}

// The depth bound of the lens rays of screen tile `tile` (LENS_TILE pixels square) whose lens
// point lies in sector k: the layers' global range narrowed over the tile's footprint
// (primary/tile_bounds.comp computes it once a frame for every tile and sector).
vec2 tile_sector_bound(uvec2 tile, uint k) {
    uint sectors = clamp(SECTORS, 1u, 16u);
    uint g = nbuffer_global_index(params.levels, uint(LAYER_SIZE.x * LAYER_SIZE.y), params.half_precision != 0u);
    vec2 global = CAMERA_PYRAMID ? (CAMERA_GAP ? camera_gap_hull(params.levels - 1u, ivec2(0)) : camera_pyramid_bounds_texel(params.levels - 1u, ivec2(0))) : nbuffer_global_decode(level_word(g), level_word(g + 1u));
    uvec2 lo = tile * LENS_TILE;
    vec2 tile_lo = vec2(lo) + float(params.margin);
    vec2 tile_hi = min(vec2(lo + LENS_TILE), vec2(scene.image.xy)) + float(params.margin);
    return narrow(tile_lo, tile_hi, sector_box(k, sectors), global);
}

// The specular rays of a lens ray's hit, when it met a specular surface. Each ray belongs to
// the cluster of its own direction (assign_cluster with the hit point), so the two rays of a
// Fresnel glass hit may belong to different clusters.
bool specular_hit(PrimaryHit h, out SpecularRays r) {
    r.count = 0u;
    if (!h.hit) return false;
    Material m = material_at(h.material);
    if (!is_specular(m)) return false;
    r = specular_rays(h.surface, m, h.ray.dir);
    return true;
}

#endif
