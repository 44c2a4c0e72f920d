#version 460
// Bucket peeling, geometry pass 1: the occupancy histogram (primary/peel_fragment.glsl), over the
// small triangles, each drawn over its own bounds (primary/raster_small.glsl). Recorded by
// engine/src/primary/peel.rs after peel_histogram.comp.
#extension GL_GOOGLE_include_directive : require

#define PEEL_HISTOGRAM 1
#include "primary/peel_common.glsl"
#include "primary/peel_fragment.glsl"
#include "primary/raster_small.glsl"
