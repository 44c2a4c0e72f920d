// The thin-lens camera (pbrt-v4 / Mitsuba 3 construction): the lens point is
// radius x concentric_disk(u) on the lens plane; the ray goes from there to the point where the
// pinhole ray through the pixel sample meets the focal plane (view-axis depth = focus distance).
// Requires common/scene.glsl and common/sampling.glsl.
#ifndef DOFRAY_CAMERA_GLSL
#define DOFRAY_CAMERA_GLSL

struct Ray {
    vec3 origin;
    vec3 dir;
};

// Pinhole direction (not normalised; its component along forward is 1) through image point
// `ip` in pixels, origin top-left.
vec3 pinhole_dir(vec2 ip) {
    vec2 ndc = vec2(2.0 * ip.x / float(scene.image.x) - 1.0, 1.0 - 2.0 * ip.y / float(scene.image.y));
    float t = scene.cam_right.w;
    return scene.cam_forward.xyz + (ndc.x * t * scene.cam_up.w) * scene.cam_right.xyz + (ndc.y * t) * scene.cam_up.xyz;
}

// The samples of one pixel: a pattern of the lens table (the table's texels from `base` on, one
// per sample: lens point, jitter; engine/src/lens_table.rs), the angle its lens points are
// turned by (cos, sin) and the shift of its jitters on the unit torus, each by a hash of the
// pixel and the seed. Every pattern takes the lens strata in one order, so that lens sample s
// of neighbouring pixels, which lock-step lanes trace together, leaves one part of the lens
// and walks the layers alike; the turn is therefore small, up to about the width of a stratum
// at the lens's rim (a quarter turn over the m strata of a row), and enough, with the
// pattern's own jitters, that no two pixels draw the same points.
struct PixelSamples {
    uvec2 pixel;
    uint base;
    vec2 turn;
    vec2 shift;
};

PixelSamples pixel_samples(uvec2 pixel, uint n) {
    uint pid = pixel.y * scene.image.x + pixel.x;
    uint patterns = max(1u, udiv_small(uint(imageSize(scene_lens_table)), n));
    uint h = hash4(pid, 0xffffffffu, 0u, scene.image.w) >> 8;
    float m = max(1.0, floor(sqrt(float(n)) + 1e-4));
    float angle = (0.5 * PI / m) * to_unit(hash4(pid, 0xffffffffu, 1u, scene.image.w));
    PixelSamples ps;
    ps.pixel = pixel;
    ps.base = (h - udiv_small(h, patterns) * patterns) * n;
    ps.turn = vec2(cos(angle), sin(angle));
    ps.shift = vec2(to_unit(hash4(pid, 0xffffffffu, 2u, scene.image.w)), to_unit(hash4(pid, 0xffffffffu, 3u, scene.image.w)));
    return ps;
}

// Lens sample `s` of a pixel: the lens offset in the unit disk and the image point.
void camera_sample(PixelSamples ps, uint s, out vec2 lens, out vec2 image_point) {
    vec4 t = imageLoad(scene_lens_table, int(ps.base + s));
    lens = vec2(ps.turn.x * t.x - ps.turn.y * t.y, ps.turn.y * t.x + ps.turn.x * t.y);
    vec2 jitter = (scene.counts.w & FLAG_PIXEL_CENTER) != 0u ? vec2(0.5) : fract(t.zw + ps.shift);
    image_point = vec2(ps.pixel) + jitter;
}

Ray thin_lens_ray(vec2 lens, vec2 image_point) {
    vec3 d = pinhole_dir(image_point);
    vec3 focus_point = scene.cam_position.xyz + d * scene.cam_forward.w;
    vec3 lens_point = scene.cam_position.xyz + scene.cam_position.w * (lens.x * scene.cam_right.xyz + lens.y * scene.cam_up.xyz);
    Ray r;
    r.origin = lens_point;
    r.dir = normalize(focus_point - lens_point);
    return r;
}

#endif
