#version 460
// Pass `primary/dispatch_args` (engine/src/vk/indirect.rs): turns a count that a pass left in a
// buffer into the workgroup counts of an indirect dispatch, so that the pass over those items
// runs as many workgroups as there are items, not as many as there could be (on lavapipe every
// invocation of a dispatched workgroup runs the whole kernel, idle or not). One invocation.

layout(local_size_x = 1, local_size_y = 1, local_size_z = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Counts { uint counts[]; };
// VkDispatchIndirectCommand entries (x, y, z) at a 16-byte stride.
layout(std430, set = 0, binding = 1) writeonly buffer Args { uvec4 args[]; };

layout(push_constant) uniform DispatchArgsParams {
    uint count_word;   // the count: counts[count_word]
    uint capacity;     // at most this many items
    uint group_size;   // invocations a workgroup
    uint entry;        // the command goes to args[entry]
    uint row_groups;   // 0: one row of workgroups; else rows of this many, for a pass whose
                       // workgroups may outnumber a dimension's limit (index y * row_groups + x)
} params;

void main() {
    uint n = min(counts[params.count_word], params.capacity);
    uint groups = (n + params.group_size - 1u) / params.group_size;
    if (params.row_groups == 0u) {
        args[params.entry] = uvec4(groups, 1u, 1u, 0u);
    } else {
        args[params.entry] = uvec4(min(groups, params.row_groups), (groups + params.row_groups - 1u) / params.row_groups, 1u, 0u);
    }
}
