// The per-bin raster of the geometry passes of the bucket peeling (engine/src/primary/peel.rs),
// for the triangles that are not small (raster_setup.comp). Included by peel_histogram.comp and
// peel_buckets.comp after primary/peel_fragment.glsl.
//
// One 16x16 workgroup per bin, one invocation per pixel. The bin's list of setup records is
// staged through shared memory RECORDS_PER_ROUND at a time, each record expanded there into its
// three edge functions, and every invocation tests its pixel centre against each. A triangle that
// covers the screen is thus rasterized by every bin's workgroup in parallel, each over its own
// 256 pixels.

layout(local_size_x = BIN_SIZE, local_size_y = BIN_SIZE, local_size_z = 1) in;

shared ivec2 s_ab[3 * RECORDS_PER_ROUND];
shared int64_t s_c[3 * RECORDS_PER_ROUND];
shared vec4 s_iz_tri[RECORDS_PER_ROUND];   // 1 / depth of the vertices; triangle id as bits
shared uvec4 s_box[RECORDS_PER_ROUND];     // pixel bounds min, max (packed), top-left edge mask
shared vec3 s_slope[RECORDS_PER_ROUND];    // plane_slope (PEEL_RANGES)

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
    if (PEEL_RANGES) {
        // The edge functions' sum is constant: at vertex 0, e1 and e2 vanish.
        int64_t sum = edge_eval(s_ab[3u * slot], s_c[3u * slot], int64_t(t.v[0].x), int64_t(t.v[0].y));
        s_slope[slot] = plane_slope(s_ab[3u * slot], s_ab[3u * slot + 1u], s_ab[3u * slot + 2u], t.iz, float(sum));
    }
    s_box[slot] = uvec4(t.box_min.x | (t.box_min.y << 16), t.box_max.x | (t.box_max.y << 16), top_left, 0u);
}

void main() {
    uvec2 bin2 = gl_WorkGroupID.xy;
    uint bin = bin2.y * raster.size.z + bin2.x;
    uvec2 pix = bin2 * uint(BIN_SIZE) + gl_LocalInvocationID.xy;
    bool inside = pix.x < raster.size.x && pix.y < raster.size.y;
    uint p = pix.y * raster.size.x + pix.x;
    uint lid = gl_LocalInvocationIndex;

    uvec4 b = bins[bin];
    // bin_scan.comp saturates its sums rather than wrap: b.y + b.x may not be summed plainly
    // either (it would wrap below `first` and make `count` huge).
    uint first = min(b.y, raster.caps.y);
    uint end = b.y + b.x;
    uint last = min(end < b.y ? 0xFFFFFFFFu : end, raster.caps.y);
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
        // The inner loop finds the pixel's next covering record, the outer one runs the
        // fragment's operation for it: lanes that run in lock step under a mask (lavapipe) then
        // pay the operation once per covering record of the busiest lane, not once per record.
        for (uint j = 0u; j < n; ++j) {
            bool covered = false;
            int64_t e0, e1, e2;
            for (; j < n; ++j) {
                uvec4 box = s_box[j];
                e0 = edge_eval(s_ab[3u * j], s_c[3u * j], px, py);
                e1 = edge_eval(s_ab[3u * j + 1u], s_c[3u * j + 1u], px, py);
                e2 = edge_eval(s_ab[3u * j + 2u], s_c[3u * j + 2u], px, py);
                covered = pix.x >= (box.x & 0xffffu) && pix.y >= (box.x >> 16) && pix.x <= (box.y & 0xffffu) && pix.y <= (box.y >> 16)
                    && edge_covers(e0, (box.z & 1u) != 0u) && edge_covers(e1, (box.z & 2u) != 0u) && edge_covers(e2, (box.z & 4u) != 0u);
                if (covered) break;
            }
            if (!covered) break;
            vec4 izt = s_iz_tri[j];
            fragment(p, depth_at(e0, e1, e2, izt.xyz), floatBitsToUint(izt.w), range_lo, range_hi, PEEL_RANGES ? s_slope[j] : vec3(0.0));
        }
    }
    flush_tallies();
}
