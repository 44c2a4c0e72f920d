//! The reference tracer's specular paths against cases whose answer is known in closed form: a
//! glass slab shifts the image of a line behind it by the analytic offset, a thin-walled sheet
//! does not, Beer-Lambert absorption through a slab, the count of reflections between two facing
//! mirrors at N bounces, hard cases (a ray trapped between mirrors up to the cap, chains of
//! total internal reflection, grazing entry) finite and bounded, glTF alpha cut-outs and
//! blending, and no sample lost to lavapipe's loop budget. The layered tracer's later bounces
//! against the same closed forms (the slab, the thin sheet, Beer-Lambert). Validation layer on
//! throughout.

use dofray_engine::{Glass, RenderSettings};
use dofray_tests::*;

/// A pinhole camera at the origin looking down -Z through a wide, short image, a white unlit
/// wall at z = -2 with a black vertical line at x = LINE_X, and `slab` (TOML objects) between.
fn line_scene(slab: &str) -> String {
    format!(
        r#"
[camera]
position = [0.0, 0.0, 0.0]
target = [0.0, 0.0, -1.0]
yfov_degrees = 10.0
aperture_radius = 0.0
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
name = "wall"
shape = "plane"
size = [20.0, 20.0]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.0, -2.0]
material = {{ kind = "unlit", base_color = [1.0, 1.0, 1.0] }}
[[object]]
name = "line"
shape = "box"
size = [0.06, 20.0, 0.002]
translate = [{LINE_X}, 0.0, -1.999]
material = {{ kind = "unlit", base_color = [0.0, 0.0, 0.0] }}
{slab}
"#
    )
}

const LINE_X: f32 = 1.0;
/// Depth of the line's front face (the line is a box 2 mm deep on the wall).
const LINE_Z: f32 = 1.998;
/// The slab: faces at z = -0.7 and z = -1.3, ior 1.5.
const SLAB_THICKNESS: f32 = 0.6;
const IOR: f32 = 1.5;

fn slab(material: &str) -> String {
    format!("[[object]]\nname = \"slab\"\nshape = \"box\"\nsize = [20.0, 20.0, {SLAB_THICKNESS}]\ntranslate = [0.0, 0.0, -1.0]\nmaterial = {material}\n")
}

const W: u32 = 600;
const H: u32 = 31;

/// Where the line's image lies on the middle row: the centroid of darkness (1 - red) near the
/// expected column, in pixels from the left edge.
fn line_column(f: &dofray_engine::Frame, near: f32) -> f32 {
    let row = (H / 2) as f32 + 0.5;
    let (x, _, _) = centroid(f, (near - 25.0, row - 0.1, near + 25.0, row + 0.1), |p| 1.0 - p[0]).expect("the line is visible");
    x
}

/// The column where a ray's tangent is `tan`: the inverse of `column_tan`.
fn tan_column(cam: &dofray_engine::scene::Camera, tan: f32) -> f32 {
    (tan / ((cam.yfov * 0.5).tan() * (W as f32 / H as f32)) + 1.0) * 0.5 * W as f32
}

/// tan(theta) of the camera ray that reaches the wall at x = LINE_X through the slab: the ray
/// crosses LINE_Z - d in air and d in glass at the refracted angle (Snell), so that
/// (LINE_Z - d) tan(theta) + d tan(theta_t) = LINE_X. Solved by bisection.
fn tan_through_slab(d: f32, ior: f32) -> f32 {
    let reach = |tan: f64| {
        let theta = tan.atan();
        let theta_t = (theta.sin() / ior as f64).asin();
        (LINE_Z - d) as f64 * tan + d as f64 * theta_t.tan()
    };
    let (mut lo, mut hi) = (0.0f64, 2.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if reach(mid) < LINE_X as f64 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)) as f32
}

/// A pinhole camera, box-filtered over 64 samples a pixel: the line's edges are antialiased, so
/// that its centroid has sub-pixel precision.
fn pinhole(w: u32, h: u32) -> RenderSettings {
    RenderSettings { pixel_filter: dofray_engine::PixelFilter::Box, ..settings(w, h, 64) }
}

#[test]
fn a_glass_slab_shifts_a_line_by_the_analytic_offset_and_a_thin_sheet_does_not() {
    let mut e = engine();
    // No slab: the line where the pinhole puts it.
    let bare = parse(&line_scene(""));
    let cam = bare.camera;
    let direct = tan_column(&cam, LINE_X / LINE_Z);
    let f = e.render_scene(&bare, &pinhole(W, H)).unwrap();
    let x = line_column(&f, direct);
    assert!((x - direct).abs() < 0.25, "no slab: line at column {x}, pinhole says {direct}");

    // A solid slab: displaced outward by the analytic offset (about 11 pixels here).
    let glass = parse(&line_scene(&slab(&format!("{{ kind = \"glass\", ior = {IOR} }}"))));
    let shifted = tan_column(&cam, tan_through_slab(SLAB_THICKNESS, IOR));
    assert!(shifted - direct > 8.0, "the shift must be large for the test to mean anything: {}", shifted - direct);
    let f = e.render_scene(&glass, &pinhole(W, H)).unwrap();
    save("glass_slab_line", &f);
    let x = line_column(&f, shifted);
    println!("glass slab: line at column {x:.3}, Snell {shifted:.3}, unshifted {direct:.3}");
    assert!((x - shifted).abs() < 0.25, "glass slab: line at column {x}, Snell says {shifted} (unshifted {direct})");
    // With one bounce the refracted ray meets the slab's far face and takes the environment
    // (black) there: the one-bounce rule, which cannot see through a slab.
    let f1 = e.render_scene(&glass, &RenderSettings { bounces: 1, ..pinhole(W, H) }).unwrap();
    assert!(pixel(&f1, 10, H / 2)[0] < 1e-6, "one bounce: {:?}", pixel(&f1, 10, H / 2));

    // A thin-walled sheet of the same size: straight through, tinted, unshifted.
    let tint = [0.5f32, 0.8, 0.9];
    let thin = parse(&line_scene(&slab(&format!("{{ kind = \"thin_glass\", ior = {IOR}, base_color = {tint:?} }}"))));
    let f = e.render_scene(&thin, &pinhole(W, H)).unwrap();
    save("thin_sheet_line", &f);
    // The wall seen through both faces of the box (two thin walls) is tint^2.
    let wall = tint[1] * tint[1];
    let x = {
        let row = (H / 2) as f32 + 0.5;
        centroid(&f, (direct - 25.0, row - 0.1, direct + 25.0, row + 0.1), |p| 1.0 - p[1] / wall).unwrap().0
    };
    println!("thin sheet: line at column {x:.3}, unshifted {direct:.3}");
    assert!((x - direct).abs() < 0.25, "thin sheet: line at column {x}, unshifted {direct}");
    let p = pixel(&f, 10, H / 2);
    for k in 0..3 {
        let want = tint[k] * tint[k];
        assert!((p[k] - want).abs() < 1e-5, "thin walls: {p:?}, tint^2 {want}");
    }
    assert_silent(&e);
}

#[test]
fn absorption_through_a_slab_follows_beer_lambert() {
    // attenuation_color c after attenuation_distance D: sigma = -ln(c) / D, and through the
    // slab's thickness d the wall's white becomes c^(d / D) (normal incidence at the centre
    // pixel; the refract rule has no Fresnel loss).
    let c = [0.5f32, 0.25, 0.8];
    let dist = 0.4f32;
    let scene = parse(&line_scene(&slab(&format!(
        "{{ kind = \"glass\", ior = {IOR}, attenuation_color = {c:?}, attenuation_distance = {dist} }}"
    ))));
    let (w, h) = (31, 31);
    let f = render(&scene, &pinhole(w, h));
    let p = pixel(&f, w / 2, h / 2);
    for k in 0..3 {
        let sigma = -c[k].ln() / dist;
        let want = (-sigma * SLAB_THICKNESS).exp();
        println!("Beer-Lambert channel {k}: {:.6}, exp(-sigma d) = {want:.6}", p[k]);
        // Rays leave each surface 2e-4 x max(1, |p|) off it: the path inside is that much
        // shorter than d, a relative error of sigma x 2.6e-4 at most (0.1 % here).
        assert!((p[k] - want).abs() < 2e-3 * want, "channel {k}: {} after {SLAB_THICKNESS} m, exp(-sigma d) = {want}", p[k]);
    }
    // Twice the thickness: the square.
    let thick = parse(&line_scene(&format!(
        "[[object]]\nshape = \"box\"\nsize = [20.0, 20.0, {}]\ntranslate = [0.0, 0.0, -1.0]\nmaterial = {{ kind = \"glass\", attenuation_color = {c:?}, attenuation_distance = {dist} }}\n",
        2.0 * SLAB_THICKNESS
    )));
    let f2 = render(&thick, &pinhole(w, h));
    let q = pixel(&f2, w / 2, h / 2);
    for k in 0..3 {
        assert!((q[k] - p[k] * p[k]).abs() < 3e-3 * p[k] * p[k], "channel {k}: {} through 2d, {} squared", q[k], p[k]);
    }
}

#[test]
fn facing_mirrors_show_one_more_pair_of_reflections_a_bounce() {
    let scene = parse(FACING_MIRRORS);
    let (w, h) = (800u32, 15u32);
    let cam = scene.camera;
    let half_tan = (cam.yfov * 0.5).tan() * (w as f32 / h as f32);
    // The images of the sphere after k reflections: alternately across x = -1 (x -> -2 - x) and
    // x = +1 (x -> 2 - x), starting with either; all at the sphere's depth, 10 m.
    let images = |n: u32| -> Vec<f32> {
        let mut xs = vec![0.5f32];
        for first_left in [true, false] {
            let mut x = 0.5f32;
            for k in 0..n {
                x = if (k % 2 == 0) == first_left { -2.0 - x } else { 2.0 - x };
                xs.push(x);
            }
        }
        xs
    };
    let mut e = engine();
    for n in [1u32, 2, 3, 6] {
        let f = e.render_scene(&scene, &RenderSettings { bounces: n, ..settings(w, h, 1) }).unwrap();
        save(&format!("mirrors_{n}"), &f);
        // Images inside the frame with a sphere's width to spare.
        let expected: Vec<f32> = images(n).into_iter().filter(|x| (x / 10.0).abs() < half_tan - 0.05).collect();
        // Runs of red pixels along the middle row.
        let row = h / 2;
        let red: Vec<bool> = (0..w).map(|x| {
            let p = pixel(&f, x, row);
            p[0] > 0.5 && p[1] < 0.05
        }).collect();
        let mut runs = Vec::new();
        let mut start = None;
        for (x, &r) in red.iter().chain([&false]).enumerate() {
            match (r, start) {
                (true, None) => start = Some(x),
                (false, Some(s)) => {
                    runs.push(0.5 * (s + x) as f32);
                    start = None;
                }
                _ => {}
            }
        }
        assert_eq!(runs.len(), expected.len(), "{n} bounces: {} red runs at {runs:?}, expected images at x = {expected:?}", runs.len());
        // Each where the mirrored sphere projects.
        let mut at: Vec<f32> = expected.iter().map(|x| (x / 10.0 / half_tan + 1.0) * 0.5 * w as f32).collect();
        at.sort_by(f32::total_cmp);
        for (got, want) in runs.iter().zip(&at) {
            assert!((got - want).abs() < 1.0, "{n} bounces: image at column {got}, expected {want}");
        }
    }
    assert_silent(&e);
}

#[test]
fn trapped_rays_total_internal_reflection_and_grazing_entry_stay_finite_and_bounded() {
    let mut e = engine();
    // Inside a closed mirror box every path bounces until the cap: after N reflections of
    // albedo a it takes the environment (constant L) in its reflected direction, L a^N.
    let boxed = parse(MIRROR_BOX);
    for (bounces, glass) in [(dofray_engine::settings::MAX_BOUNCES, Glass::Refract), (7, Glass::Fresnel)] {
        let f = e.render_scene(&boxed, &RenderSettings { bounces, glass, ..settings(32, 24, 4) }).unwrap();
        assert_eq!(f.nonfinite_samples, 0);
        let want = 0.5 * 0.9f32.powi(bounces as i32);
        for p in &f.pixels {
            assert!((p[0] - want).abs() < 1e-4 * want.max(1e-3), "{bounces} bounces in a mirror box: {p:?}, L a^N = {want}");
        }
    }
    // Diamond-like glass (total internal reflection chains), a glass box, and a slab seen at
    // grazing incidence along its top face, with a thin-walled pane and a lens: no radiance
    // above the brightest emitter or the sky (every interaction's weights sum to at most 1).
    let hard = parse(
        r#"
[camera]
position = [0.0, 0.0005, 3.0]
target = [0.0, 0.0, 0.0]
yfov_degrees = 50.0
aperture_radius = 0.02
[environment]
type = "gradient"
zenith = [1.0, 1.0, 1.0]
horizon = [0.6, 0.7, 0.8]
ground = [0.2, 0.2, 0.2]
[[object]]
name = "slab, top face at y = 0"
shape = "box"
size = [3.0, 0.5, 3.0]
translate = [0.0, -0.25, 0.0]
material = { kind = "glass", ior = 1.5, attenuation_color = [0.9, 0.8, 0.7], attenuation_distance = 1.0 }
[[object]]
name = "diamond"
shape = "sphere"
radius = 0.3
segments = 32
translate = [-0.5, 0.4, 0.0]
material = { kind = "glass", ior = 2.42 }
[[object]]
name = "glass cube"
shape = "box"
size = [0.4, 0.4, 0.4]
translate = [0.5, 0.3, 0.2]
rotate_degrees = [30.0, 40.0, 10.0]
material = { kind = "glass", ior = 1.7 }
[[object]]
name = "pane"
shape = "plane"
size = [0.5, 0.5]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.5, 1.0]
material = { kind = "thin_glass", base_color = [0.9, 0.9, 1.0] }
[[object]]
name = "checker floor"
shape = "plane"
size = [20.0, 20.0]
translate = [0.0, -1.0, 0.0]
material = { kind = "unlit", checker = { squares = 20 } }
"#,
    );
    for glass in [Glass::Refract, Glass::Fresnel] {
        let f = e.render_scene(&hard, &RenderSettings { bounces: dofray_engine::settings::MAX_BOUNCES, glass, ..settings(64, 48, 4) }).unwrap();
        save(&format!("hard_glass_{}", glass.name()), &f);
        assert_eq!(f.nonfinite_samples, 0, "{glass:?}");
        let max = f.pixels.iter().flatten().fold(0.0f32, |m, &v| m.max(v));
        let min = f.pixels.iter().flatten().fold(f32::MAX, |m, &v| m.min(v));
        assert!(max <= 1.0 + 1e-4 && min >= 0.0, "{glass:?}: radiance in [{min}, {max}]");
        // The layered tracer through the same chains, eight bounces deep: as bounded.
        let s = RenderSettings { tracer: dofray_engine::Tracer::Layered, bounces: 8, glass, ..settings(64, 48, 4) };
        let l = e.render_scene(&hard, &s).unwrap();
        assert_eq!(l.nonfinite_samples, 0, "layered, {glass:?}");
        assert!(l.secondary.as_ref().unwrap().later_bounces.len() >= 4, "layered, {glass:?}: {:?}", l.secondary.as_ref().unwrap().later_bounces);
        let max = l.pixels.iter().flatten().fold(0.0f32, |m, &v| m.max(v));
        let min = l.pixels.iter().flatten().fold(f32::MAX, |m, &v| m.min(v));
        assert!(max <= 1.0 + 1e-4 && min >= 0.0, "layered, {glass:?}: radiance in [{min}, {max}]");
    }
    assert_silent(&e);
}

#[test]
fn every_sample_of_a_deep_fresnel_path_tree_is_counted() {
    // lavapipe breaks out of every loop of an invocation past 65535 iterations in all: a
    // dispatch of too many deep samples loses its last ones (submissions::LOOP_ITERATIONS_PER_DISPATCH).
    // With a pinhole and pixel centres every sample is the same ray: the mean of 32 is the one.
    let text = std::fs::read_to_string(repo_root().join("scenes/glass_spheres.toml")).unwrap().replace("aperture_radius = 0.03", "aperture_radius = 0.0");
    let scene = parse(&text);
    let mut e = engine();
    let s = RenderSettings { glass: Glass::Fresnel, ..settings(80, 60, 1) };
    let one = e.render_scene(&scene, &s).unwrap();
    let many = e.render_scene(&scene, &RenderSettings { lens_samples: 32, ..s.clone() }).unwrap();
    let worst = one.pixels.iter().zip(&many.pixels).map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0f32, f32::max)).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "32 samples of one ray differ from it by {worst}");
    assert_silent(&e);
}

/// A glTF file of three unlit quads side by side in the plane z = 0 (facing +Z, x in [-1.5, 1.5],
/// y in [-0.5, 0.5]), their materials given, written into a fresh directory with a scene that
/// looks at them from z = 3 against a green unlit wall at z = -1. Returns the scene.
fn quads_before_a_wall(materials: serde_json::Value) -> dofray_engine::scene::Scene {
    let mut pos: Vec<f32> = Vec::new();
    let mut idx: Vec<u32> = Vec::new();
    for q in 0..3u32 {
        let x0 = -1.5 + q as f32;
        for (x, y) in [(x0, -0.5f32), (x0 + 1.0, -0.5), (x0 + 1.0, 0.5), (x0, 0.5)] {
            pos.extend([x, y, 0.0]);
        }
        idx.extend([0u32, 1, 2, 0, 2, 3].map(|i| 4 * q + i));
    }
    let mut bin: Vec<u8> = pos.iter().flat_map(|f| f.to_le_bytes()).collect();
    let pos_len = bin.len();
    bin.extend(idx.iter().flat_map(|i| i.to_le_bytes()));
    let prim = |q: usize| serde_json::json!({ "attributes": { "POSITION": 0 }, "indices": q + 1, "material": q });
    let json = serde_json::json!({
        "asset": { "version": "2.0" },
        "extensionsUsed": ["KHR_materials_unlit"],
        "buffers": [{ "byteLength": bin.len(), "uri": format!("data:application/octet-stream;base64,{}", base64::encode(&bin)) }],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": pos_len },
            { "buffer": 0, "byteOffset": pos_len, "byteLength": idx.len() * 4 }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": 12, "type": "VEC3", "min": [-1.5, -0.5, 0.0], "max": [1.5, 0.5, 0.0] },
            { "bufferView": 1, "byteOffset": 0, "componentType": 5125, "count": 6, "type": "SCALAR" },
            { "bufferView": 1, "byteOffset": 24, "componentType": 5125, "count": 6, "type": "SCALAR" },
            { "bufferView": 1, "byteOffset": 48, "componentType": 5125, "count": 6, "type": "SCALAR" }
        ],
        "materials": materials,
        "meshes": [{ "primitives": [prim(0), prim(1), prim(2)] }],
        "nodes": [{ "mesh": 0 }],
        "scenes": [{ "nodes": [0] }],
        "scene": 0
    });
    let dir = std::env::temp_dir().join(format!("dofray_alpha_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("quads.gltf"), json.to_string()).unwrap();
    let text = r#"
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
yfov_degrees = 30.0
aperture_radius = 0.0
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
file = "quads.gltf"
[[object]]
shape = "plane"
size = [10.0, 10.0]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.0, -1.0]
material = { kind = "unlit", base_color = [0.0, 1.0, 0.0] }
"#;
    let scene = dofray_engine::scene::file::parse_scene(text, &dir).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    scene
}

#[test]
fn alpha_masks_cut_out_and_blending_is_thin_transmission_by_alpha() {
    let unlit = serde_json::json!({ "KHR_materials_unlit": {} });
    let red = |a: f32| serde_json::json!([1.0, 0.0, 0.0, a]);
    let scene = quads_before_a_wall(serde_json::json!([
        // Left: MASK, alpha 0.4 under the cutoff 0.5: cut out, the wall shows.
        { "alphaMode": "MASK", "pbrMetallicRoughness": { "baseColorFactor": red(0.4) }, "extensions": unlit },
        // Middle: MASK, alpha 0.6 over a cutoff of 0.55: opaque red.
        { "alphaMode": "MASK", "alphaCutoff": 0.55, "pbrMetallicRoughness": { "baseColorFactor": red(0.6) }, "extensions": unlit },
        // Right: BLEND at alpha 0.25: 0.25 red + 0.75 wall.
        { "alphaMode": "BLEND", "pbrMetallicRoughness": { "baseColorFactor": red(0.25) }, "extensions": unlit }
    ]));
    let (w, h) = (90u32, 30u32);
    let mut e = engine();
    let f = e.render_scene(&scene, &settings(w, h, 1)).unwrap();
    save("alpha_modes", &f);
    let cam = scene.camera;
    for (x, want) in [(-1.0f32, [0.0, 1.0, 0.0]), (0.0, [1.0, 0.0, 0.0]), (1.0, [0.25, 0.75, 0.0])] {
        let (px, py) = project(&cam, w, h, glam::vec3(x, 0.0, 0.0));
        let p = pixel(&f, px as u32, py as u32);
        for k in 0..3 {
            assert!((p[k] - want[k]).abs() < 1e-5, "quad at x = {x}: {p:?}, expected {want:?}");
        }
    }
    // The layered tracer draws them opaque (its documented approximation): the left quad red.
    let l = e.render_scene(&scene, &RenderSettings { tracer: dofray_engine::Tracer::Layered, ..settings(w, h, 1) }).unwrap();
    let (px, py) = project(&cam, w, h, glam::vec3(-1.0, 0.0, 0.0));
    assert!(pixel(&l, px as u32, py as u32)[0] > 0.99);
    assert_silent(&e);
}

/// The layered tracer at `bounces`, over `pinhole`'s samples cut to 16 (the slab scenes send
/// every lens ray through two or three bounces).
fn layered_pinhole(w: u32, h: u32, bounces: u32) -> RenderSettings {
    RenderSettings { tracer: dofray_engine::Tracer::Layered, bounces, lens_samples: 16, ..pinhole(w, h) }
}

#[test]
fn the_layered_tracer_shifts_a_line_through_a_slab_and_not_through_a_thin_sheet() {
    // Into the slab at the camera's hit, out of it at the first bounce's: two bounces, the
    // second traced over the later bounces' cluster images. Their texels make the line's
    // image less sharp than the reference's: within half a pixel of Snell's column, about
    // 11 pixels from the unshifted one.
    let mut e = engine();
    let glass = parse(&line_scene(&slab(&format!("{{ kind = \"glass\", ior = {IOR} }}"))));
    let cam = glass.camera;
    let direct = tan_column(&cam, LINE_X / LINE_Z);
    let shifted = tan_column(&cam, tan_through_slab(SLAB_THICKNESS, IOR));
    let f = e.render_scene(&glass, &layered_pinhole(W, H, 2)).unwrap();
    save("layered_glass_slab_line", &f);
    assert_eq!(f.nonfinite_samples, 0);
    let x = line_column(&f, shifted);
    println!("layered, glass slab: line at column {x:.3}, Snell {shifted:.3}, unshifted {direct:.3}");
    assert!((x - shifted).abs() < 0.5, "layered, glass slab: line at column {x}, Snell says {shifted} (unshifted {direct})");
    // A thin-walled sheet: straight through both walls (two bounces), tinted twice, unshifted.
    let tint = [0.5f32, 0.8, 0.9];
    let thin = parse(&line_scene(&slab(&format!("{{ kind = \"thin_glass\", ior = {IOR}, base_color = {tint:?} }}"))));
    let f = e.render_scene(&thin, &layered_pinhole(W, H, 2)).unwrap();
    save("layered_thin_sheet_line", &f);
    let wall = tint[1] * tint[1];
    let row = (H / 2) as f32 + 0.5;
    let x = centroid(&f, (direct - 25.0, row - 0.1, direct + 25.0, row + 0.1), |p| 1.0 - p[1] / wall).unwrap().0;
    println!("layered, thin sheet: line at column {x:.3}, unshifted {direct:.3}");
    assert!((x - direct).abs() < 0.5, "layered, thin sheet: line at column {x}, unshifted {direct}");
    let p = pixel(&f, 10, H / 2);
    for k in 0..3 {
        let want = tint[k] * tint[k];
        assert!((p[k] - want).abs() < 1e-4, "layered, thin walls: {p:?}, tint^2 {want}");
    }
    assert_silent(&e);
}

#[test]
fn the_layered_tracer_absorbs_through_a_slab_by_beer_lambert() {
    let c = [0.5f32, 0.25, 0.8];
    let dist = 0.4f32;
    let scene = parse(&line_scene(&slab(&format!(
        "{{ kind = \"glass\", ior = {IOR}, attenuation_color = {c:?}, attenuation_distance = {dist} }}"
    ))));
    let (w, h) = (31, 31);
    let f = render(&scene, &layered_pinhole(w, h, 2));
    let p = pixel(&f, w / 2, h / 2);
    for k in 0..3 {
        let want = (c[k].ln() / dist * SLAB_THICKNESS).exp();
        println!("layered, Beer-Lambert channel {k}: {:.6}, exp(-sigma d) = {want:.6}", p[k]);
        // The segment inside ends where the cluster image's exact hit puts the far face.
        assert!((p[k] - want).abs() < 2e-3 * want, "layered, channel {k}: {} after {SLAB_THICKNESS} m, exp(-sigma d) = {want}", p[k]);
    }
}
