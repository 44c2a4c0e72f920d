#version 460
// Pass `secondary/classify_histogram` (engine/src/secondary/classify.rs): per specular pixel,
// one count into its face's histogram along the axis classify_plan chose. classify_init places
// the initial centres at the histogram's quantiles, so that they start apart and in proportion
// to where the pixels are, whatever the order of the records.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

#include "secondary/classify.glsl"

void main() {
    uint i = point_index();
    if (i >= params.point_count) return;
    SpecularPixel r = points[i];
    if ((r.state & STATE_VALID) == 0u) return;
    uint f = state_face(r.state);
    uint axis = work.faces[f].axis;
    float lo = work.faces[f].lo, hi = work.faces[f].hi;
    float x = axis < 3u ? r.position[axis] : r.direction[axis - 3u];
    uint bin = 0u;
    if (hi > lo) bin = uint(clamp(floor((x - lo) / (hi - lo) * float(HIST_BINS)), 0.0, float(HIST_BINS - 1u)));
    atomicAdd(work.faces[f].hist[bin], 1u);
}
