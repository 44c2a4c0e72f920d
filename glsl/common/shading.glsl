// The shading model of engine/ARCHITECTURE.md, shared by the reference and the image-space tracers: diffuse
// (ambient + n.l, no shadows), unlit, emission; mirror and refractor directions; the environment.
// Requires common/scene.glsl and common/sampling.glsl.
#ifndef DOFRAY_SHADING_GLSL
#define DOFRAY_SHADING_GLSL

// The environment kind a pipeline is built for: the lens-ray passes are specialized to the
// scene's kind, so that they carry the code of that kind alone (on lavapipe a kernel pays for
// every branch compiled into it, taken or not). ENV_ANY, the default, reads the kind from the
// scene.
#define ENV_ANY 3u
layout(constant_id = 1) const uint ENV_PIPELINE = ENV_ANY;

// What the materials and lights bound to a pipeline need, likewise (`LensVariant` on the host):
// built for a scene without mirrors or refractors (or with every surface made diffuse), a
// kernel carries no specular code; without base-colour textures, no texture lookup; for n
// lights, the n terms of the diffuse sum unrolled. The defaults read everything from the scene.
layout(constant_id = 14) const bool SPECULAR_PIPELINE = true;
layout(constant_id = 15) const bool TEXTURE_PIPELINE = true;
#define LIGHTS_ANY 0xffffffffu
layout(constant_id = 16) const uint LIGHT_COUNT = LIGHTS_ANY;

vec3 env_radiance(vec3 d) {
    uint kind = ENV_PIPELINE == ENV_ANY ? scene.env_info.x : ENV_PIPELINE;
    if (kind == ENV_GRADIENT) {
        if (d.y >= 0.0) return mix(scene.env_b.xyz, scene.env_a.xyz, clamp(d.y, 0.0, 1.0));
        return scene.env_c.xyz;
    }
    if (kind == ENV_LATLONG) {
        uint w = scene.env_info.z, h = scene.env_info.w;
        float u = 0.5 + atan(d.x, -d.z) / (2.0 * PI);
        float v = acos(clamp(d.y, -1.0, 1.0)) / PI;
        uint x = min(uint(u * float(w)), w - 1u);
        uint y = min(uint(v * float(h)), h - 1u);
        return texel(scene.env_info.y + y * w + x).xyz * scene.env_a.w;
    }
    return scene.env_a.xyz;
}

// i mod size for either sign of i, without integer division (which CPU devices run lane by
// lane): a float quotient, then one correction step each way for its rounding.
ivec2 wrap_texel(ivec2 i, ivec2 size) {
    ivec2 r = i - ivec2(floor(vec2(i) / vec2(size))) * size;
    r = mix(r, r + size, lessThan(r, ivec2(0)));
    return mix(r, r - size, greaterThanEqual(r, size));
}

// Bilinear lookup with repeat wrapping; texel centres at (i + 0.5) / size.
vec4 sample_texture(uint tex, vec2 uv) {
    TextureInfo ti = texture_info_at(tex);
    vec2 p = uv * vec2(ti.width, ti.height) - 0.5;
    vec2 f = fract(p);
    ivec2 i0 = ivec2(floor(p));
    ivec2 size = ivec2(ti.width, ti.height);
    ivec2 a = wrap_texel(i0, size);
    ivec2 b = wrap_texel(i0 + 1, size);
    vec4 t00 = texel(ti.offset + uint(a.y * size.x + a.x));
    vec4 t10 = texel(ti.offset + uint(a.y * size.x + b.x));
    vec4 t01 = texel(ti.offset + uint(b.y * size.x + a.x));
    vec4 t11 = texel(ti.offset + uint(b.y * size.x + b.x));
    return mix(mix(t00, t10, f.x), mix(t01, t11, f.x), f.y);
}

struct Surface {
    vec3 position;
    vec3 normal;      // shading normal, turned to face the incoming ray
    vec3 geo_normal;  // geometric normal, turned to face the incoming ray
    bool front;       // the ray arrived on the side the mesh's normals point to
    vec2 uv;
    uint material;
};

// The surface point of triangle `tri` at barycentrics (u, v), seen along `dir`.
Surface surface_at(uint tri, float u, float v, vec3 dir) {
    uvec4 t = triangle_at(tri);
    Vertex a = vertex_at(t.x), b = vertex_at(t.y), c = vertex_at(t.z);
    float w = 1.0 - u - v;
    Surface s;
    s.position = w * a.pos_u.xyz + u * b.pos_u.xyz + v * c.pos_u.xyz;
    vec3 n = w * a.normal_v.xyz + u * b.normal_v.xyz + v * c.normal_v.xyz;
    vec3 ng = cross(b.pos_u.xyz - a.pos_u.xyz, c.pos_u.xyz - a.pos_u.xyz);
    ng = dot(ng, ng) > 0.0 ? normalize(ng) : (dot(n, n) > 0.0 ? normalize(n) : -dir);
    n = dot(n, n) > 1e-20 ? normalize(n) : ng;
    // Orient the geometric normal like the shading normals (the mesh's outside), then decide
    // the side from it: winding alone is not reliable in real assets.
    if (dot(ng, n) < 0.0) ng = -ng;
    s.front = dot(ng, dir) < 0.0;
    if (!s.front) { ng = -ng; n = -n; }
    // A shading normal facing away from the viewer (interpolation across a silhouette) would
    // shade black or send rays into the surface: fall back to the geometric normal.
    if (dot(n, dir) >= 0.0) n = ng;
    s.normal = n;
    s.geo_normal = ng;
    s.uv = vec2(w * a.pos_u.w + u * b.pos_u.w + v * c.pos_u.w, w * a.normal_v.w + u * b.normal_v.w + v * c.normal_v.w);
    s.material = t.w;
    return s;
}

vec3 albedo(Material m, vec2 uv) {
    vec3 c = m.base_color.rgb;
    if (TEXTURE_PIPELINE && m.base_color_texture != NO_TEXTURE) c *= sample_texture(m.base_color_texture, uv).rgb;
    return c;
}

// Diffuse and unlit shading of a surface point (engine/ARCHITECTURE.md): no shadows.
vec3 shade_diffuse(Surface s, Material m) {
    vec3 a = albedo(m, s.uv);
    if (m.kind == MATERIAL_UNLIT) return a + m.emission.rgb;
    vec3 light = scene.ambient.xyz;
    uint lights = min(LIGHT_COUNT == LIGHTS_ANY ? scene.counts.x : LIGHT_COUNT, uint(MAX_LIGHTS));
    for (uint i = 0u; i < lights; ++i) {
        light += scene_light_color(i).xyz * max(0.0, dot(s.normal, scene_light_dir(i).xyz));
    }
    return a * light + m.emission.rgb;
}

bool is_specular(Material m) {
    return SPECULAR_PIPELINE && (m.kind == MATERIAL_MIRROR || m.kind == MATERIAL_REFRACTOR);
}

// Whether this pipeline can see thin-walled refractors: the lens-ray loops are built with it
// false for scenes without them, as FRESNEL_PIPELINE (below).
layout(constant_id = 9) const bool THIN_PIPELINE = true;

// The weight a mirror puts on the radiance of its reflected ray, and a thin-walled refractor
// on what passes through it (its tint).
vec3 specular_weight(Surface s, Material m) {
    bool thin = THIN_PIPELINE && m.kind == MATERIAL_REFRACTOR && (m.flags & MATERIAL_FLAG_THIN) != 0u;
    return m.kind == MATERIAL_MIRROR || thin ? albedo(m, s.uv) : vec3(1.0);
}

// Fresnel reflectance of unpolarized light at a dielectric interface, for the cosine of the
// angle of incidence and eta = n_incident / n_transmitted: the mean of the s and p reflectances
// (1 under total internal reflection).
float fresnel_dielectric(float cos_i, float eta) {
    cos_i = clamp(cos_i, 0.0, 1.0);
    float sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if (sin2_t >= 1.0) return 1.0;
    float cos_t = sqrt(1.0 - sin2_t);
    float rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5 * (rs * rs + rp * rp);
}

// Reflectance of a thin-walled sheet (both faces and every internal reflection between them,
// without absorption): R' = 2R / (1 + R) for the single-interface Fresnel reflectance R at the
// sheet's ior, as Mitsuba's `thindielectric`; the rest, 1 - R', is transmitted straight through.
float fresnel_thin(float cos_i, float ior) {
    float r = fresnel_dielectric(cos_i, 1.0 / ior);
    return r < 1.0 ? 2.0 * r / (1.0 + r) : 1.0;
}

// Whether this pipeline can see Fresnel glass at all. The pipelines of the lens-ray loops
// (primary/trace, secondary/trace) are built with it false for frames without the Fresnel mode,
// so that the driver folds the second ray away: on a device that runs both sides of a branch
// (lavapipe), code that is never run still costs its time. Other passes keep the default and
// read the flag.
layout(constant_id = 0) const bool FRESNEL_PIPELINE = true;
// In the Fresnel mode, a refractor's reflected ray goes with its refracted one
// (`FresnelReflections::Bvh`, FLAG_FRESNEL_PAIRED): the refracted ray's cluster owns both
// (`owner_dir`), and its batches trace the reflected one against the BVH (secondary/spawn). The
// lens-ray pipelines are built with it; other passes read the flag.
layout(constant_id = 19) const bool FRESNEL_PAIRED = false;

// The rays a specular surface sends, one or two: a mirror reflects; a refractor refracts (the
// paper's rule), or reflects under total internal reflection; with FLAG_FRESNEL a refractor
// sends both, ray 0 reflected with weight F (the Fresnel reflectance) and ray 1 refracted with
// weight 1 - F. A thin-walled refractor (MATERIAL_FLAG_THIN) passes the ray straight through,
// tinted, and in the Fresnel mode reflects by the sheet's reflectance (the reference tracer's
// rule, which it writes out itself). Weights are derived on use (ray_weight), not stored: the struct is live across
// the lens-ray loops.
struct SpecularRays {
    uint count;
    vec3 dir0, dir1;
    bool through0;  // ray 0 continues on the far side (refracted); ray 1 always does
    float fresnel;  // F, when count is 2
    bool thin;      // a thin-walled sheet: its reflection is not tinted
};

// The rays to loop over: 1 in a pipeline without Fresnel glass, where it is then a constant.
uint ray_count(SpecularRays r) { return FRESNEL_PIPELINE ? r.count : 1u; }

// Ray i's fields. Callers loop over the rays with one call site for what they do with a ray:
// on lavapipe a second inlined copy of a tracing function costs more than the loop.
vec3 ray_dir(SpecularRays r, uint i) { return i == 0u ? r.dir0 : r.dir1; }
bool ray_through(SpecularRays r, uint i) { return i == 0u ? r.through0 : true; }
// The direction whose cluster owns ray 0: its own, or with FRESNEL_PAIRED the refracted ray's,
// which owns both rays of a refractor.
vec3 owner_dir(SpecularRays r) { return FRESNEL_PAIRED && r.count > 1u ? r.dir1 : r.dir0; }
// `w`: specular_weight of the surface.
vec3 ray_weight(SpecularRays r, uint i, vec3 w) {
    if (r.count < 2u) return w;
    if (i == 0u && r.thin) return vec3(r.fresnel);
    return w * (i == 0u ? r.fresnel : 1.0 - r.fresnel);
}

SpecularRays specular_rays(Surface s, Material m, vec3 dir) {
    SpecularRays r;
    r.count = 1u;
    r.dir0 = reflect(dir, s.normal);
    r.dir1 = r.dir0;
    r.through0 = false;
    r.fresnel = 1.0;
    r.thin = false;
    if (m.kind != MATERIAL_REFRACTOR) return r;
    bool fresnel = FRESNEL_PIPELINE && (scene.counts.w & FLAG_FRESNEL) != 0u;
    if (THIN_PIPELINE && (m.flags & MATERIAL_FLAG_THIN) != 0u) {
        // Thin-walled: straight through (tinted by specular_weight); in the Fresnel mode the
        // sheet's reflectance (fresnel_thin) reflects, untinted.
        r.thin = true;
        r.dir1 = dir;
        if (!fresnel) {
            r.dir0 = dir;
            r.through0 = true;
            return r;
        }
        r.count = 2u;
        r.fresnel = fresnel_thin(-dot(dir, s.normal), m.ior);
        return r;
    }
    float eta = s.front ? 1.0 / m.ior : m.ior;
    vec3 t = refract(dir, s.normal, eta);
    if (dot(t, t) == 0.0) return r;  // total internal reflection
    t = normalize(t);
    if (!fresnel) {
        r.dir0 = t;
        r.through0 = true;
        return r;
    }
    r.count = 2u;
    r.dir1 = t;
    r.fresnel = fresnel_dielectric(-dot(dir, s.normal), eta);
    return r;
}

// --- Beyond one bounce (the reference tracer's specular paths; engine/ARCHITECTURE.md) --------
// Unused by the layered tracer's kernels, so compiled out of them.

// Alpha of a surface point: base colour factor alpha x texture alpha (glTF's alphaMode).
float material_alpha(Material m, vec2 uv) {
    float a = m.base_color.a;
    if (TEXTURE_PIPELINE && m.base_color_texture != NO_TEXTURE) a *= sample_texture(m.base_color_texture, uv).a;
    return a;
}

// Beer-Lambert transmittance over `t` metres of a medium of absorption coefficient `sigma`.
vec3 transmittance(vec3 sigma, float t) {
    return exp(-sigma * t);
}


// Start of a ray leaving surface `s`: nudged off the surface, to the side the ray goes, by a
// distance relative to the coordinates' magnitude (float spacing grows with it).
vec3 offset_origin(Surface s, bool through) {
    vec3 p = s.position;
    float scale = max(1.0, max(abs(p.x), max(abs(p.y), abs(p.z))));
    return p + (through ? -1.0 : 1.0) * s.geo_normal * (2e-4 * scale);
}

#endif
