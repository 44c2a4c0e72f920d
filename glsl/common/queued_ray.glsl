// A secondary ray waiting in a queue (secondary/cluster_trace.glsl's batches and the later
// bounces' queues, engine/src/secondary/bounces.rs), and the words it carries in the fourth
// components. Host mirrors: `secondary::trace::QUEUED_RAY_BYTES`, `secondary::bounces`.
#ifndef DOFRAY_QUEUED_RAY_GLSL
#define DOFRAY_QUEUED_RAY_GLSL

struct QueuedRay {
    vec4 origin_slot;  // xyz: origin; w (bits): its result slot (a batch) or output pixel (a bounce queue)
    vec4 dir;          // xyz: unit direction; w (bits): the medium it travels in (NO_MEDIUM outside)
    vec4 weight;       // xyz: the product of the path's weights so far; w (bits): CLUSTER_REFLECT or CLUSTER_REFRACT
};

// The medium of a ray outside every volume; inside one it is the index of the volume
// refractor's material, whose `absorption` gives its Beer-Lambert coefficient.
#define NO_MEDIUM 0xffffffffu

#endif
