//! Helpers shared by the integration tests: an engine with the validation layer on (any message
//! fails the test), scenes written as TOML text, and small image measurements.

pub mod hostile;

use std::path::{Path, PathBuf};

use dofray_engine::image_io::{self, Image};
use dofray_engine::scene::{self, Scene};
use dofray_engine::{Engine, EngineDesc, Frame, PixelFilter, RenderSettings};

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// An engine on the default device with validation on. Set DOFRAY_TEST_DEVICE to pick another.
pub fn engine() -> Engine {
    let device = std::env::var("DOFRAY_TEST_DEVICE").ok().map(|d| d.parse().unwrap()).unwrap_or_default();
    Engine::new(&EngineDesc { validation: true, device, memory_budget: None }).expect("create engine with validation")
}

/// Fails the test if the validation layer said anything.
pub fn assert_silent(engine: &Engine) {
    let m = engine.validation_messages();
    assert!(m.is_empty(), "validation layer reported {} message(s):\n{}", m.len(), m.join("\n"));
}

/// The lighting of the constructed test scenes: an ambient term, a gradient sky and one
/// directional light (TOML, top-level keys first, so that it can begin a scene's text).
pub const SKY: &str = r#"
ambient = [0.3, 0.3, 0.3]
[environment]
type = "gradient"
zenith = [0.2, 0.4, 0.9]
horizon = [0.9, 0.9, 0.9]
ground = [0.3, 0.25, 0.2]
[[light]]
direction = [0.3, 1.0, 0.5]
color = [0.7, 0.7, 0.7]
"#;

/// A bundled scene, by its file name in scenes/.
pub fn bundled(name: &str) -> Scene {
    scene::file::load_scene(&repo_root().join("scenes").join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

pub fn parse(toml: &str) -> Scene {
    scene::file::parse_scene(toml, &repo_root().join("scenes")).unwrap_or_else(|e| panic!("test scene does not parse: {e}\n{toml}"))
}

pub fn settings(width: u32, height: u32, lens_samples: u32) -> RenderSettings {
    RenderSettings { width, height, lens_samples, pixel_filter: PixelFilter::Center, ..RenderSettings::default() }
}

/// Renders with validation on and checks that the layer stayed silent and no sample was NaN.
pub fn render(scene: &Scene, s: &RenderSettings) -> Frame {
    let mut e = engine();
    let f = e.render_scene(scene, s).expect("render");
    assert_silent(&e);
    assert_eq!(f.nonfinite_samples, 0, "non-finite radiance in {} samples", f.nonfinite_samples);
    f
}

/// Writes an image where a person can look at it when a test fails.
pub fn save(name: &str, frame: &Frame) {
    let dir = repo_root().join("target/test-output");
    let _ = std::fs::create_dir_all(&dir);
    let _ = image_io::write_png(&dir.join(format!("{name}.png")), &Image::from(frame));
}

pub fn pixel(f: &Frame, x: u32, y: u32) -> [f32; 3] {
    f.pixels[(y * f.width + x) as usize]
}

/// Weighted centroid (in pixel-centre coordinates, x + 0.5) of pixels with weight `w(p)`,
/// restricted to a window.
pub fn centroid(f: &Frame, window: (f32, f32, f32, f32), w: impl Fn([f32; 3]) -> f32) -> Option<(f32, f32, f32)> {
    let (x0, y0, x1, y1) = window;
    let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    for y in 0..f.height {
        for x in 0..f.width {
            let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
            if cx < x0 || cx > x1 || cy < y0 || cy > y1 {
                continue;
            }
            let wt = w(pixel(f, x, y)).max(0.0) as f64;
            sw += wt;
            sx += wt * cx as f64;
            sy += wt * cy as f64;
        }
    }
    (sw > 0.0).then(|| ((sx / sw) as f32, (sy / sw) as f32, sw as f32))
}

/// Image point (pixels, origin top-left) of world point `p` through a pinhole camera.
pub fn project(cam: &dofray_engine::scene::Camera, width: u32, height: u32, p: glam::Vec3) -> (f32, f32) {
    let d = p - cam.position;
    let z = d.dot(cam.forward);
    let t = (cam.yfov * 0.5).tan();
    let aspect = width as f32 / height as f32;
    let ndc_x = d.dot(cam.right()) / z / (t * aspect);
    let ndc_y = d.dot(cam.up) / z / t;
    ((ndc_x + 1.0) * 0.5 * width as f32, (1.0 - ndc_y) * 0.5 * height as f32)
}

/// Renders `scene` with the layered tracer and with the reference tracer, both at one bounce
/// (the settings' other fields as given) (the layered tracer's model, so that their difference is the
/// image-space method's error alone) on one engine, validation on; returns (layered, reference). Fails on any
/// validation message, on NaN radiance, and on a lens ray that ran into the DDA step cap.
pub fn layered_and_reference(scene: &Scene, s: &RenderSettings) -> (Frame, Frame) {
    use dofray_engine::Tracer;
    let mut e = engine();
    e.set_scene(scene).unwrap();
    let r = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, bounces: 1, ..s.clone() }, None).unwrap();
    let l = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Layered, bounces: 1, ..s.clone() }, None).unwrap();
    assert_silent(&e);
    assert_eq!(l.nonfinite_samples, 0, "NaN or infinite radiance in the layered image");
    let st = l.trace_stats.expect("layered frames report trace statistics");
    assert_eq!(st.step_capped, 0, "a ray ran into the DDA step cap");
    (l, r)
}

/// The frame's pixels as bits, for bit-for-bit comparisons.
pub fn frame_bits(f: &Frame) -> Vec<u32> {
    f.pixels.iter().flat_map(|p| p.map(f32::to_bits)).collect()
}

/// PSNR of `a` against `b` (dofray_engine::metrics, peak 1 in linear units).
pub fn psnr(a: &Frame, b: &Frame) -> f64 {
    dofray_engine::metrics::psnr(&Image::from(a), &Image::from(b)).unwrap()
}

/// Two parallel mirrors at x = -1 and x = +1 facing each other along a corridor down -Z, a red
/// unlit sphere in it at (0.5, 0, -10), the camera at the origin looking down the corridor.
pub const FACING_MIRRORS: &str = r#"
[camera]
position = [0.0, 0.0, 0.0]
target = [0.0, 0.0, -1.0]
yfov_degrees = 6.0
aperture_radius = 0.0
[environment]
type = "constant"
color = [0.1, 0.1, 0.1]
[[object]]
name = "left mirror"
shape = "plane"
size = [10.0, 60.0]
rotate_degrees = [0.0, 0.0, -90.0]
translate = [-1.0, 0.0, -20.0]
material = { kind = "mirror", base_color = [1.0, 1.0, 1.0] }
[[object]]
name = "right mirror"
shape = "plane"
size = [10.0, 60.0]
rotate_degrees = [0.0, 0.0, 90.0]
translate = [1.0, 0.0, -20.0]
material = { kind = "mirror", base_color = [1.0, 1.0, 1.0] }
[[object]]
name = "red sphere"
shape = "sphere"
radius = 0.3
segments = 48
translate = [0.5, 0.0, -10.0]
material = { kind = "unlit", base_color = [1.0, 0.0, 0.0] }
"#;

/// A closed mirror box (albedo 0.9) around a camera with a lens, under a constant environment of
/// 0.5: every path bounces until the cap, L a^N after N reflections.
pub const MIRROR_BOX: &str = r#"
[camera]
position = [0.0, 0.0, 0.0]
target = [0.3, 0.2, -1.0]
yfov_degrees = 60.0
aperture_radius = 0.05
focus_distance = 1.0
[environment]
type = "constant"
color = [0.5, 0.5, 0.5]
[[object]]
shape = "box"
size = [2.0, 1.5, 3.0]
material = { kind = "mirror", base_color = [0.9, 0.9, 0.9] }
"#;
