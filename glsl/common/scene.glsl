// The scene as the shaders read it: descriptor set 0, shared by every pass that touches geometry.
// Host mirrors: engine/src/scene/mod.rs (Vertex, Triangle, Material), engine/src/bvh.rs (BvhNode),
// engine/src/gpu_scene.rs (SceneParams). Layout tests in engine/src/gpu_scene.rs.
#ifndef DOFRAY_SCENE_GLSL
#define DOFRAY_SCENE_GLSL

#extension GL_KHR_shader_subgroup_ballot : require

#define MATERIAL_DIFFUSE 0u
#define MATERIAL_UNLIT 1u
#define MATERIAL_MIRROR 2u
#define MATERIAL_REFRACTOR 3u
#define NO_TEXTURE 0xffffffffu

// Bits of Material.flags. Host mirror: Material::FLAG_* in engine/src/scene/mod.rs. Read by the
// reference tracer alone (the layered tracer treats a thin refractor as a solid one and every
// surface as opaque).
#define MATERIAL_FLAG_THIN 1u         // refractor: thin-walled, straight through, tinted
#define MATERIAL_FLAG_ALPHA_MASK 2u   // alpha below absorption.w: a cut-out
#define MATERIAL_FLAG_ALPHA_BLEND 4u  // alpha x surface + (1 - alpha) x straight through

#define ENV_CONSTANT 0u
#define ENV_GRADIENT 1u
#define ENV_LATLONG 2u

#define MAX_LIGHTS 4

// Bits of scene.counts.w. Host mirror: engine/src/gpu_scene.rs.
#define FLAG_PIXEL_CENTER 1u
#define FLAG_FRESNEL 2u
// With FLAG_FRESNEL: a refractor's reflected ray goes with its refracted one, against the BVH
// (FRESNEL_PAIRED in common/shading.glsl).
#define FLAG_FRESNEL_PAIRED 4u

struct Vertex {
    vec4 pos_u;     // world position, texture u
    vec4 normal_v;  // unit world normal, texture v
};

struct Material {
    vec4 base_color;
    vec4 emission;
    uint kind;
    uint base_color_texture;
    float ior;
    uint flags;       // MATERIAL_FLAG_*
    vec4 absorption;  // xyz: sigma_a (1/m) inside a volume refractor; w: alpha cutoff
};

// count == 0: interior node, children at first and first + 1.
// count > 0: leaf over triangles [first, first + count) of the BVH-ordered triangle arrays.
struct BvhNode {
    vec3 bmin;
    uint first;
    vec3 bmax;
    uint count;
};

struct TextureInfo {
    uint offset;  // first texel in `texels`
    uint width;
    uint height;
    uint _pad;
};

// The scene's arrays are read as texel buffers (rgba32ui or rg32ui, floats as their bits):
// imageLoad gathers the lanes' elements at once, where a storage buffer's load of a different
// element per lane is a loop over the lanes on lavapipe. The accessors below give them the
// types of the structs above.
// Two texels a vertex: pos_u, normal_v.
layout(set = 0, binding = 0, rgba32ui) uniform readonly uimageBuffer scene_vertices;
// xyz: vertex indices, w: material index. BVH order.
layout(set = 0, binding = 1, rgba32ui) uniform readonly uimageBuffer scene_triangles;
// Four texels a material: base_color, emission, (kind, base_color_texture, ior, flags),
// absorption.
layout(set = 0, binding = 2, rgba32ui) uniform readonly uimageBuffer scene_materials;
// Three entries per triangle (BVH order): positions of its vertices; the first's w is the
// triangle's orientation (gpu_scene.rs `orientation`: 1 or -1), the others' 0. Kept apart from
// `vertices` so that traversal reads 48 contiguous bytes per candidate triangle.
layout(set = 0, binding = 3, rgba32ui) uniform readonly uimageBuffer scene_tri_geometry;
// Two texels a node: (bmin, first), (bmax, count).
layout(set = 0, binding = 4, rgba32ui) uniform readonly uimageBuffer scene_bvh_nodes;
layout(set = 0, binding = 5, rgba32ui) uniform readonly uimageBuffer scene_texture_info;
// Every texture's texels, then the environment map's: linear RGBA as four f16 (x: RG, y: BA),
// half the memory of f32 at 2^-11 relative precision; values beyond 65504 are clamped to it.
layout(set = 0, binding = 6, rg32ui) uniform readonly uimageBuffer scene_texels;

// The lens sample table (engine/src/lens_table.rs): patterns of the frame's lens samples, one
// texel a sample (lens point on the unit disk, pixel jitter), read through camera_sample
// (common/camera.glsl).
layout(set = 0, binding = 8, rgba32f) uniform readonly imageBuffer scene_lens_table;

vec4 load_vec4(uvec4 bits) { return uintBitsToFloat(bits); }

Vertex vertex_at(uint i) {
    return Vertex(load_vec4(imageLoad(scene_vertices, int(2u * i))), load_vec4(imageLoad(scene_vertices, int(2u * i + 1u))));
}

uvec4 triangle_at(uint i) { return imageLoad(scene_triangles, int(i)); }

Material material_at(uint i) {
    uvec4 q = imageLoad(scene_materials, int(4u * i + 2u));
    return Material(load_vec4(imageLoad(scene_materials, int(4u * i))), load_vec4(imageLoad(scene_materials, int(4u * i + 1u))), q.x, q.y,
                    uintBitsToFloat(q.z), q.w, load_vec4(imageLoad(scene_materials, int(4u * i + 3u))));
}

// Entry i of the triangles' geometry (3 tri + corner).
vec4 tri_geometry_at(uint i) { return load_vec4(imageLoad(scene_tri_geometry, int(i))); }

BvhNode bvh_node_at(uint i) {
    uvec4 a = imageLoad(scene_bvh_nodes, int(2u * i)), b = imageLoad(scene_bvh_nodes, int(2u * i + 1u));
    return BvhNode(uintBitsToFloat(a.xyz), a.w, uintBitsToFloat(b.xyz), b.w);
}

TextureInfo texture_info_at(uint i) {
    uvec4 t = imageLoad(scene_texture_info, int(i));
    return TextureInfo(t.x, t.y, t.z, t.w);
}

vec4 texel(uint i) {
    uvec2 t = imageLoad(scene_texels, int(i)).xy;
    return vec4(unpackHalf2x16(t.x), unpackHalf2x16(t.y));
}

struct SceneData {
    vec4 cam_position;   // xyz, w = lens radius
    vec4 cam_forward;    // xyz, w = focus distance (view-axis depth of the focal plane)
    vec4 cam_right;      // xyz, w = tan(yfov / 2)
    vec4 cam_up;         // xyz, w = aspect (width / height)
    vec4 env_a;          // constant colour, or gradient zenith; w = latlong scale
    vec4 env_b;          // gradient horizon
    vec4 env_c;          // gradient ground
    uvec4 env_info;      // x = ENV_*, y = latlong texel offset, z = width, w = height
    vec4 ambient;        // xyz
    vec4 light_dir[MAX_LIGHTS];    // xyz towards the light
    vec4 light_color[MAX_LIGHTS];  // xyz
    uvec4 counts;        // x = lights, y = triangles, z = BVH nodes, w = flags
    uvec4 image;         // x = width, y = height, z = total lens samples, w = seed
};

layout(std140, set = 0, binding = 7) uniform SceneParams { SceneData data; } scene_params;

// The shaders read `scene`: the fields that can feed a branch, each through
// subgroupBroadcastFirst (the same value: it is the same in every lane), and the lights
// straight from the block (scene_light_dir, scene_light_color: arrays, which feed no branch
// and which a copy would keep in per-lane memory). Why: lavapipe (Mesa 22) folds uniform-buffer
// values that feed a shader's branches into a variant of the shader, and where that pays it
// compiles the variant again at every pipeline bind, even with the values of the last bind: a
// big kernel's milliseconds of compiling at every dispatch, more than most of a frame's
// dispatches take to run. A value out of a subgroup operation is not one it folds, so the
// pipeline compiled once is the one that runs; on other devices the broadcast costs nothing.
// (Storage buffers would do the same, at the price of a per-lane load of every field there.)
struct SceneValues {
    vec4 cam_position, cam_forward, cam_right, cam_up;
    vec4 env_a, env_b, env_c;
    uvec4 env_info;
    vec4 ambient;
    uvec4 counts, image;
};

SceneValues scene = SceneValues(
    subgroupBroadcastFirst(scene_params.data.cam_position),
    subgroupBroadcastFirst(scene_params.data.cam_forward),
    subgroupBroadcastFirst(scene_params.data.cam_right),
    subgroupBroadcastFirst(scene_params.data.cam_up),
    subgroupBroadcastFirst(scene_params.data.env_a),
    subgroupBroadcastFirst(scene_params.data.env_b),
    subgroupBroadcastFirst(scene_params.data.env_c),
    subgroupBroadcastFirst(scene_params.data.env_info),
    subgroupBroadcastFirst(scene_params.data.ambient),
    subgroupBroadcastFirst(scene_params.data.counts),
    subgroupBroadcastFirst(scene_params.data.image));

#define scene_light_dir(i) scene_params.data.light_dir[i]
#define scene_light_color(i) scene_params.data.light_color[i]

#endif
