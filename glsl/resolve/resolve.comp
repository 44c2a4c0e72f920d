#version 460
// Resolve: the accumulated lens samples of each pixel to its linear RGB value (the mean), and the
// count of non-finite samples carried in alpha for the host to report. In place: each invocation
// reads and rewrites its own pixel, so the frame needs no second image buffer. Recorded by
// engine/src/resolve.rs for both tracers.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 0) buffer Accum { vec4 accum[]; };

layout(push_constant) uniform ResolveParams {
    uint pixel_count;
    uint sample_count;
    uint _pad0;
    uint _pad1;
} params;

void main() {
    // A 2D grid of 64-wide groups (Recorder::dispatch_linear): a 4K frame's pixels need more
    // groups than maxComputeWorkGroupCount[0] (65535 on lavapipe) allows in one row.
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x + gl_GlobalInvocationID.x;
    if (i >= params.pixel_count) return;
    vec4 a = accum[i];
    float n = float(max(params.sample_count, 1u));
    accum[i] = vec4(a.rgb / n, a.a);
}
