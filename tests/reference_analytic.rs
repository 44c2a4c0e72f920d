//! The reference tracer against cases whose answer is known in closed form: a pinhole image of a
//! plane and a sphere, the thin-lens circle of confusion, the law of reflection, Snell's law,
//! total internal reflection and the Fresnel equations. Validation layer on throughout.

use dofray_engine::scene::Camera;
use dofray_engine::Glass;
use dofray_tests::*;
use glam::{vec3, Vec3};

/// Pinhole ray of the pixel centre (x, y), as the engine builds it.
fn pinhole_ray(cam: &Camera, w: u32, h: u32, x: u32, y: u32) -> Vec3 {
    let t = (cam.yfov * 0.5).tan();
    let aspect = w as f32 / h as f32;
    let ndc_x = 2.0 * (x as f32 + 0.5) / w as f32 - 1.0;
    let ndc_y = 1.0 - 2.0 * (y as f32 + 0.5) / h as f32;
    (cam.forward + ndc_x * t * aspect * cam.right() + ndc_y * t * cam.up).normalize()
}

fn ray_sphere(o: Vec3, d: Vec3, c: Vec3, r: f32) -> Option<f32> {
    let oc = o - c;
    let b = oc.dot(d);
    let disc = b * b - (oc.length_squared() - r * r);
    (disc >= 0.0).then(|| -b - disc.sqrt()).filter(|t| *t > 0.0)
}

const PLANE_AND_SPHERE: &str = r#"
ambient = [0.2, 0.2, 0.2]
[camera]
position = [0.0, 1.2, 4.0]
target = [0.0, 0.5, 0.0]
yfov_degrees = 40.0
aperture_radius = 0.0
[environment]
type = "constant"
color = [0.1, 0.2, 0.4]
[[light]]
direction = [0.3, 1.0, 0.2]
color = [0.8, 0.8, 0.8]
[[object]]
shape = "plane"
size = [8.0, 8.0]
material = { kind = "diffuse", base_color = [0.9, 0.6, 0.3] }
[[object]]
shape = "sphere"
radius = 0.5
segments = 96
translate = [0.0, 0.5, 0.0]
material = { kind = "diffuse", base_color = [0.3, 0.8, 0.5] }
"#;

#[test]
fn pinhole_plane_and_sphere_match_a_cpu_image() {
    let scene = parse(PLANE_AND_SPHERE);
    let (w, h) = (128, 96);
    let f = render(&scene, &settings(w, h, 1));
    save("pinhole_plane_sphere", &f);
    let cam = scene.camera;
    let light = vec3(0.3, 1.0, 0.2).normalize();
    let (c, r) = (vec3(0.0, 0.5, 0.0), 0.5f32);
    let shade = |albedo: Vec3, n: Vec3| albedo * (0.2 + 0.8 * n.dot(light).max(0.0));
    let (mut checked, mut silhouette) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let d = pinhole_ray(&cam, w, h, x, y);
            let o = cam.position;
            // Distance of the ray from the sphere's centre: pixels whose ray grazes the
            // silhouette are decided by the tessellation, not by the analytic sphere.
            let miss_distance = ((o - c) - (o - c).dot(d) * d).length();
            if (miss_distance - r).abs() < 0.01 {
                silhouette += 1;
                continue;
            }
            let t_plane = -o.y / d.y;
            let in_plane = d.y < 0.0 && {
                let p = o + t_plane * d;
                p.x.abs() <= 4.0 && p.z.abs() <= 4.0
            };
            let expected = if let Some(t) = ray_sphere(o, d, c, r) {
                shade(vec3(0.3, 0.8, 0.5), (o + t * d - c) / r)
            } else if in_plane {
                shade(vec3(0.9, 0.6, 0.3), Vec3::Y)
            } else {
                vec3(0.1, 0.2, 0.4)
            };
            let got = Vec3::from(pixel(&f, x, y));
            assert!(
                (got - expected).abs().max_element() < 4e-3,
                "pixel ({x}, {y}): reference {got:?}, analytic {expected:?}"
            );
            checked += 1;
        }
    }
    assert!(checked > 11_000 && silhouette < 400, "checked {checked}, silhouette {silhouette}");
}

/// Radius of a blurred point's disk, from the second moment of its energy about its centroid:
/// a uniform disk of radius R has E[r^2] = R^2 / 2, and the box filter over the pixel adds
/// 1/12 px^2 on each axis.
fn blur_radius(f: &dofray_engine::Frame) -> f32 {
    let (cx, cy, _) = centroid(f, (0.0, 0.0, f.width as f32, f.height as f32), |p| p[0]).expect("the point is visible");
    let (mut sw, mut sr2) = (0.0f64, 0.0f64);
    for y in 0..f.height {
        for x in 0..f.width {
            let wgt = pixel(f, x, y)[0] as f64;
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            sw += wgt;
            sr2 += wgt * (dx * dx + dy * dy) as f64;
        }
    }
    (2.0 * (sr2 / sw - 1.0 / 6.0)).max(0.0).sqrt() as f32
}

fn point_scene(depth: f32, radius: f32, focus: f32, aperture: f32) -> String {
    format!(
        r#"
[camera]
position = [0.0, 0.0, 0.0]
target = [0.0, 0.0, -1.0]
yfov_degrees = 40.0
aperture_radius = {aperture}
focus_distance = {focus}
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
shape = "sphere"
radius = {radius}
segments = 16
translate = [0.0, 0.0, {z}]
material = {{ kind = "unlit", base_color = [1.0, 1.0, 1.0] }}
"#,
        z = -depth
    )
}

#[test]
fn circle_of_confusion_follows_the_thin_lens_formula() {
    let (w, h) = (128u32, 96u32);
    let (focus, aperture) = (4.0f32, 0.3f32);
    let yfov = 40f32.to_radians();
    let px_per_metre_at_focus = h as f32 / (2.0 * focus * (yfov * 0.5).tan());
    // The point: a sphere whose image in focus is a disk of half a pixel's radius at every
    // depth. The measured radius rests on the rays that hit it, about samples x pi x 0.5^2 in
    // all (the energy the blur spreads): some 1600 here, for about 1% of noise on the radius
    // (a sphere of a tenth of a pixel and 1024 samples gave about 30 hits, and 5% of noise).
    let image_radius = 0.5f32;
    let px_per_metre_at_1m = h as f32 / (2.0 * (yfov * 0.5).tan());
    let mut engine = engine();
    for depth in [2.5f32, 4.0, 12.0] {
        let scene = parse(&point_scene(depth, image_radius * depth / px_per_metre_at_1m, focus, aperture));
        // Box-filtered pixels: a point in focus must still land in some pixel.
        let s = dofray_engine::RenderSettings { pixel_filter: dofray_engine::PixelFilter::Box, ..settings(w, h, 2048) };
        let f = engine.render_scene(&scene, &s).unwrap();
        save(&format!("coc_{depth}"), &f);
        // The circle of confusion convolved with the sphere's own disk: their squared radii add.
        let coc = aperture * (depth - focus).abs() / depth * px_per_metre_at_focus;
        let expected = (coc * coc + image_radius * image_radius).sqrt();
        let measured = blur_radius(&f);
        if depth == focus {
            assert!(measured < 1.0, "in focus: blur radius {measured} px");
        } else {
            assert!(
                (measured - expected).abs() < 0.04 * expected,
                "depth {depth}: blur radius {measured} px, thin lens says {expected} px"
            );
        }
    }
    assert_silent(&engine);
}

const RED: fn([f32; 3]) -> f32 = |p| if p[0] > 0.3 && p[1] < 0.1 { p[0] } else { 0.0 };

#[test]
fn a_mirror_shows_the_reflection_where_the_law_of_reflection_puts_it() {
    let scene = parse(
        r#"
[camera]
position = [0.0, 0.0, 5.0]
target = [0.0, 0.0, 0.0]
yfov_degrees = 40.0
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
shape = "plane"
size = [10.0, 10.0]
rotate_degrees = [90.0, 0.0, 0.0]
material = { kind = "mirror", base_color = [1.0, 1.0, 1.0] }
[[object]]
shape = "sphere"
radius = 0.1
segments = 32
translate = [0.6, 0.3, 2.0]
material = { kind = "unlit", base_color = [1.0, 0.0, 0.0] }
"#,
    );
    let (w, h) = (128, 96);
    let f = render(&scene, &settings(w, h, 1));
    save("mirror", &f);
    let cam = scene.camera;
    let direct = project(&cam, w, h, vec3(0.6, 0.3, 2.0));
    // Mirror z = 0: the reflected image is that of the point mirrored to z = -2.
    let mirrored = project(&cam, w, h, vec3(0.6, 0.3, -2.0));
    assert!((direct.0 - mirrored.0).abs() > 5.0, "the two images must be apart for the test to mean anything");
    for (name, at) in [("direct", direct), ("reflected", mirrored)] {
        let win = (at.0 - 3.5, at.1 - 3.5, at.0 + 3.5, at.1 + 3.5);
        let (x, y, _) = centroid(&f, win, RED).unwrap_or_else(|| panic!("no {name} image near {at:?}"));
        assert!((x - at.0).abs() < 0.35 && (y - at.1).abs() < 0.35, "{name} image at ({x}, {y}), expected {at:?}");
    }
}

/// Where on the surface y = 0 a ray from `eye` must refract (index `n`) to reach `target`
/// below it: bisection on the surface point's x (all in the plane z = 0).
fn snell_surface_point(eye: Vec3, target: Vec3, n: f32) -> f32 {
    let reach = |xs: f32| {
        let sin1 = (xs - eye.x) / (eye - vec3(xs, 0.0, 0.0)).length();
        let sin2 = sin1 / n;
        xs + (-target.y) * sin2 / (1.0 - sin2 * sin2).sqrt()
    };
    let (mut lo, mut hi) = (eye.x, target.x);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if reach(mid) < target.x {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn refraction_obeys_snell_at_a_flat_interface() {
    let scene = parse(
        r#"
[camera]
position = [0.0, 1.0, 0.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
yfov_degrees = 60.0
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
shape = "plane"
size = [20.0, 20.0]
material = { kind = "glass", ior = 1.33 }
[[object]]
shape = "sphere"
radius = 0.06
segments = 32
translate = [1.2, -3.0, 0.0]
material = { kind = "unlit", base_color = [1.0, 0.0, 0.0] }
"#,
    );
    let (w, h) = (128, 96);
    let f = render(&scene, &settings(w, h, 1));
    save("snell", &f);
    let cam = scene.camera;
    let target = vec3(1.2, -3.0, 0.0);
    let xs = snell_surface_point(cam.position, target, 1.33);
    let refracted = project(&cam, w, h, vec3(xs, 0.0, 0.0));
    let straight = project(&cam, w, h, target);
    assert!((refracted.0 - straight.0).abs() > 3.0, "refraction must move the image for the test to mean anything");
    let win = (refracted.0 - 4.0, refracted.1 - 4.0, refracted.0 + 4.0, refracted.1 + 4.0);
    let (x, y, _) = centroid(&f, win, RED).expect("the refracted image of the sphere");
    assert!((x - refracted.0).abs() < 0.5 && (y - refracted.1).abs() < 0.5, "image at ({x}, {y}), Snell says {refracted:?}");
}

#[test]
fn total_internal_reflection_reflects() {
    // Under water, looking up at the surface: steeper than the critical angle (48.8 degrees for
    // n = 1.33) the ray leaves into the blue sky; shallower, it reflects down to the green floor.
    let under = |angle_from_vertical: f32| {
        let a = angle_from_vertical.to_radians();
        format!(
            r#"
[camera]
position = [0.0, -0.5, 0.0]
target = [{tx}, {ty}, 0.0]
up = [0.0, 0.0, -1.0]
yfov_degrees = 5.0
[environment]
type = "constant"
color = [0.0, 0.0, 1.0]
[[object]]
shape = "plane"
size = [200.0, 200.0]
material = {{ kind = "glass", ior = 1.33 }}
[[object]]
shape = "plane"
size = [200.0, 200.0]
translate = [0.0, -2.0, 0.0]
material = {{ kind = "unlit", base_color = [0.0, 1.0, 0.0] }}
"#,
            tx = a.sin(),
            ty = -0.5 + a.cos()
        )
    };
    let mut engine = engine();
    for (angle, expect_green) in [(20.0f32, false), (45.0, false), (53.0, true), (70.0, true)] {
        let scene = parse(&under(angle));
        let f = engine.render_scene(&scene, &settings(16, 12, 1)).unwrap();
        let p = pixel(&f, 8, 6);
        if expect_green {
            assert!(p[1] > 0.99 && p[2] < 0.01, "{angle} degrees: expected the floor by TIR, got {p:?}");
        } else {
            assert!(p[2] > 0.99 && p[1] < 0.01, "{angle} degrees: expected the sky through the surface, got {p:?}");
        }
    }
    assert_silent(&engine);
}

/// Fresnel reflectance of unpolarized light from the angles of incidence and refraction (the
/// sine and tangent forms of the Fresnel equations, not the engine's cosine form), for a ray
/// going from index n1 into index n2; 1 beyond the critical angle.
fn fresnel_from_angles(cos_i: f64, n1: f64, n2: f64) -> f64 {
    let ti = cos_i.clamp(-1.0, 1.0).acos();
    let sin_t = n1 / n2 * ti.sin();
    if sin_t >= 1.0 {
        return 1.0;
    }
    let tt = sin_t.asin();
    let rs = ((ti - tt).sin() / (ti + tt).sin()).powi(2);
    let rp = ((ti - tt).tan() / (ti + tt).tan()).powi(2);
    0.5 * (rs + rp)
}

#[test]
fn fresnel_glass_splits_light_by_the_fresnel_equations() {
    // A glass interface (n = 1.5) between a blue sky (the environment) and an unlit green floor:
    // in the Fresnel mode every pixel that sees the interface is F blue + (1 - F) green, with F
    // at the pixel's angle of incidence. From above, looking down at 30 to 80 degrees from the
    // vertical; from below, where the reflected ray goes down to the floor and beyond the
    // critical angle (41.8 degrees) all of it does.
    let view = |y: f32, target_y: f32| {
        format!(
            r#"
[camera]
position = [0.0, {y}, 0.0]
target = [0.0, {target_y}, -1.0]
yfov_degrees = 50.0
[environment]
type = "constant"
color = [0.0, 0.0, 1.0]
[[object]]
shape = "plane"
size = [400.0, 400.0]
material = {{ kind = "glass", ior = 1.5 }}
[[object]]
shape = "plane"
size = [400.0, 400.0]
translate = [0.0, -3.0, 0.0]
material = {{ kind = "unlit", base_color = [0.0, 1.0, 0.0] }}
"#
        )
    };
    let (w, h) = (32, 24);
    let mut e = engine();
    let mut fresnel = settings(w, h, 1);
    fresnel.glass = Glass::Fresnel;
    // (camera height, n1, n2, sky weight is F or 1 - F)
    for (y, target_y, n1, n2, sky_is_reflected) in [(1.0f32, 0.0f32, 1.0, 1.5, true), (-1.0, 1.5, 1.5, 1.0, false)] {
        let scene = parse(&view(y, target_y));
        let f = e.render_scene(&scene, &fresnel).unwrap();
        assert_silent(&e);
        save(if y > 0.0 { "fresnel_above" } else { "fresnel_below" }, &f);
        let (mut f_min, mut f_max, mut checked) = (1.0f64, 0.0f64, 0);
        for py in 0..h {
            for px in 0..w {
                let d = pinhole_ray(&scene.camera, w, h, px, py);
                // Only rays that meet the interface well inside the plane.
                let t = -y / d.y;
                if !(t > 0.0 && t < 50.0) {
                    continue;
                }
                let refl = fresnel_from_angles(d.y.abs() as f64, n1, n2);
                let (sky, floor) = if sky_is_reflected { (refl, 1.0 - refl) } else { (1.0 - refl, refl) };
                let p = pixel(&f, px, py);
                assert!(
                    (p[2] as f64 - sky).abs() < 2e-3 && (p[1] as f64 - floor).abs() < 2e-3 && p[0].abs() < 1e-6,
                    "camera at y = {y}, pixel ({px}, {py}), incidence {:.1} degrees: got {p:?}, Fresnel says sky {sky:.4} floor {floor:.4}",
                    (d.y.abs() as f64).acos().to_degrees()
                );
                f_min = f_min.min(refl);
                f_max = f_max.max(refl);
                checked += 1;
            }
        }
        eprintln!("camera at y = {y}: {checked} pixels, F from {f_min:.4} to {f_max:.4}");
        assert!(checked > (w * h / 3) as usize, "too few pixels see the interface: {checked}");
        // The test means something only where F varies over the image.
        assert!(f_max - f_min > 0.05, "F from {f_min} to {f_max}");
        // The paper's rule on the same view: no reflected light at all above the interface.
        if sky_is_reflected {
            let plain = e.render_scene(&scene, &settings(w, h, 1)).unwrap();
            assert_silent(&e);
            let p = pixel(&plain, w / 2, h - 1);
            assert!(p[2] < 1e-6 && (p[1] - 1.0).abs() < 1e-6, "refract mode: got {p:?}");
        }
    }
}
