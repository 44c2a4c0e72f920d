// The per-bin raster of the geometry passes of the bucket peeling (engine/src/primary/peel.rs),
// for the triangles that are not small (raster_setup.comp). Included by peel_histogram.comp and
// peel_buckets.comp after primary/peel_fragment.glsl.
//
// One 16x16 workgroup per bin that holds pairs (the list of bin_scan.comp, dispatched
// indirectly for as many), one invocation per pixel. Each invocation reads the bin's list of
// setup records itself (texel buffers: one gather per lane group), sets up a record's three edge
// functions and tests its pixel centre against them; a shared-memory stage would cost more on
// lavapipe, where every shared-memory load is a loop over the lanes and a barrier makes the
// workgroup's invocations run as coroutines. A triangle that covers the screen is thus
// rasterized by every bin's workgroup in parallel, each over its own 256 pixels.

layout(local_size_x = BIN_SIZE, local_size_y = BIN_SIZE, local_size_z = 1) in;

void main() {
    // The k-th listed bin: dispatch_args lays the list out in rows of the bin grid's width.
    uint k = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
    if (k >= stats[STAT_LISTED_BINS]) {
        flush_tallies();
        return;
    }
    uint bin = imageLoad(bin_texels, int(k)).w;
    uvec2 bin2 = uvec2(bin % raster.size.z, bin / raster.size.z);
    uvec2 pix = bin2 * uint(BIN_SIZE) + gl_LocalInvocationID.xy;
    if (pix.x >= raster.size.x || pix.y >= raster.size.y) {
        flush_tallies();
        return;
    }
    uint p = pix.y * raster.size.x + pix.x;

    uvec4 b = imageLoad(bin_texels, int(bin));
    // bin_scan.comp saturates its sums rather than wrap: b.y + b.x may not be summed plainly
    // either (it would wrap below `first` and make `count` huge).
    uint first = min(b.y, raster.caps.y);
    uint end = b.y + b.x;
    uint last = min(end < b.y ? 0xFFFFFFFFu : end, raster.caps.y);
    uint range_lo = bin_range_word(2u * bin);
    uint range_hi = ~bin_range_word(2u * bin + 1u);
    int64_t px = pixel_centre(pix.x);
    int64_t py = pixel_centre(pix.y);

    // The inner loop finds the pixel's next covering record, the outer one runs the fragment's
    // operation for it: lanes that run in lock step under a mask (lavapipe) then pay the
    // operation once per covering record of the busiest lane, not once per record.
    for (uint j = first; j < last; ++j) {
        bool covered = false;
        int64_t e[3];
        ivec2 ab[3];
        RasterTri t;
        for (; j < last; ++j) {
            uint r = imageLoad(pair_words, int(j)).x;
            t = unpack_record(record_texel(3u * r), record_texel(3u * r + 1u), record_texel(3u * r + 2u));
            if (any(lessThan(pix, t.box_min)) || any(greaterThan(pix, t.box_max))) continue;
            covered = true;
            for (int i = 0; i < 3; ++i) {
                ivec2 a = t.v[(i + 1) % 3], c = t.v[(i + 2) % 3];
                int64_t k;
                edge_setup(a, c, ab[i], k);
                e[i] = edge_eval(ab[i], k, px, py);
                covered = covered && edge_covers(e[i], edge_is_top_left(a, c));
            }
            if (covered) break;
        }
        if (!covered) break;
        vec3 slope = vec3(0.0);
        if (PEEL_RANGES) {
            // The edge functions' sum is constant: at vertex 0, e1 and e2 vanish.
            slope = plane_slope(ab[0], ab[1], ab[2], t.iz, float(e[0] + e[1] + e[2]));
        }
        fragment(p, depth_at(e[0], e[1], e[2], t.iz), t.tri, range_lo, range_hi, slope);
    }
    flush_tallies();
}
