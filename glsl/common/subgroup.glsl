// Counters and append lists shared by a pass's invocations, updated once a subgroup: an atomic
// costs a lane-by-lane loop on devices that run lanes in lock step, and on a CPU device each
// lane's atomic contends with the other cores' for the counter's cache line. Both macros act on
// the lanes that reach them (the subgroup operations' active lanes), so they may sit in a
// branch or after an early return.
#ifndef DOFRAY_SUBGROUP_GLSL
#define DOFRAY_SUBGROUP_GLSL

#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_ballot : require

// Adds `value` summed over the active lanes to `counter`, by one lane.
#define ADD_OVER_SUBGROUP(counter, value) { uint sum_ = subgroupAdd(value); if (subgroupElect() && sum_ != 0u) atomicAdd(counter, sum_); }

// Reserves `n` consecutive entries of the list whose length is `counter` for each active lane
// (n may differ between lanes), with one atomic: `slot` is the lane's first, the lanes' runs
// in lane order after the value the counter held. The counter grows by the active lanes' sum,
// as it would with one atomicAdd a lane.
#define RESERVE_OVER_SUBGROUP(counter, n, slot) { \
    uint n_ = (n); \
    uint total_ = subgroupAdd(n_); \
    uint base_ = 0u; \
    if (subgroupElect()) base_ = atomicAdd(counter, total_); \
    slot = subgroupBroadcastFirst(base_) + subgroupExclusiveAdd(n_); \
}

#endif
