#version 460
// Bucket peeling, geometry pass 2: each fragment into its bucket (primary/peel_fragment.glsl), over the
// triangles drawn by bins (primary/raster_bins.glsl). Recorded by engine/src/primary/peel.rs;
// peel_buckets_small.comp does the same for the small triangles.
#extension GL_GOOGLE_include_directive : require

#define PEEL_BUCKETS 1
#include "primary/peel_common.glsl"
#include "primary/peel_fragment.glsl"
#include "primary/raster_bins.glsl"
