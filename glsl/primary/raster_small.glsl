// The raster of small triangles for the geometry passes of the bucket peeling
// (engine/src/primary/peel.rs): one invocation per small setup record (raster_setup.comp), which
// walks the record's own pixel bounds. Included by peel_histogram_small.comp and
// peel_buckets_small.comp after primary/peel_fragment.glsl.
//
// The edge functions are those of raster_common.glsl taken relative to the centre of the bounds'
// first pixel, E(q) = (b - a) x (q - a) with every point shifted by the same integer offset: the
// same integers, and for a snapped extent of at most SMALL_EXTENT they stay under 2^26, so they
// are evaluated in 32 bits and stepped from pixel to pixel by additions. The fragments, and their
// depths, are the bits the per-bin raster would find.

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

bool covers32(int e, bool top_left) {
    return e > 0 || (e == 0 && top_left);
}

// Moves to the next pixel of the bounds, row by row, stepping the edge functions.
void step_pixel(inout uint x, inout uint y, uint width, inout int e0, inout int e1, inout int e2, inout int row[3], ivec2 ab[3]) {
    x += 1u;
    e0 += ab[0].x * SUBPIXEL_ONE;
    e1 += ab[1].x * SUBPIXEL_ONE;
    e2 += ab[2].x * SUBPIXEL_ONE;
    if (x == width) {
        x = 0u;
        y += 1u;
        row[0] += ab[0].y * SUBPIXEL_ONE;
        row[1] += ab[1].y * SUBPIXEL_ONE;
        row[2] += ab[2].y * SUBPIXEL_ONE;
        e0 = row[0];
        e1 = row[1];
        e2 = row[2];
    }
}

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i < min(stats[STAT_SMALL_RECORDS], raster.caps.x)) {
        uint r = imageLoad(small_record_words, int(i)).x;
        RasterTri t = unpack_record(record_texel(3u * r), record_texel(3u * r + 1u), record_texel(3u * r + 2u));
        ivec2 origin = ivec2(t.box_min) * SUBPIXEL_ONE + SUBPIXEL_HALF;
        ivec2 ab[3];
        int row[3];
        bool top_left[3];
        for (int k = 0; k < 3; ++k) {
            ivec2 a = t.v[(k + 1) % 3] - origin;
            ivec2 b = t.v[(k + 2) % 3] - origin;
            ab[k] = ivec2(a.y - b.y, b.x - a.x);
            row[k] = -(ab[k].x * a.x + ab[k].y * a.y);
            top_left[k] = edge_is_top_left(a, b);
        }
        vec3 slope = PEEL_RANGES ? plane_slope(ab[0], ab[1], ab[2], t.iz, float(row[0] + row[1] + row[2])) : vec3(0.0);
        uvec2 size = t.box_max - t.box_min + 1u;
        uint n = size.x * size.y;
        int e0 = row[0], e1 = row[1], e2 = row[2];
        uint x = 0u, y = 0u;
        // Two loops: the inner one steps to the next covered pixel, the outer one runs the
        // fragment's operation there. On a device that runs lanes in lock step under a mask
        // (lavapipe), the operation is then paid once per covered pixel of the busiest lane, not
        // once per pixel of the bounds.
        for (uint k = 0u; k < n; ++k) {
            bool covered = false;
            for (; k < n; ++k) {
                covered = covers32(e0, top_left[0]) && covers32(e1, top_left[1]) && covers32(e2, top_left[2]);
                if (covered) break;
                step_pixel(x, y, size.x, e0, e1, e2, row, ab);
            }
            if (!covered) break;
            uvec2 pix = t.box_min + uvec2(x, y);
            uint bin = (pix.y / uint(BIN_SIZE)) * raster.size.z + pix.x / uint(BIN_SIZE);
            float depth = depth_at(int64_t(e0), int64_t(e1), int64_t(e2), t.iz);
            fragment(pix.y * raster.size.x + pix.x, depth, t.tri, bin_range_word(2u * bin), ~bin_range_word(2u * bin + 1u), slope);
            step_pixel(x, y, size.x, e0, e1, e2, row, ab);
        }
    }
    flush_tallies();
}
