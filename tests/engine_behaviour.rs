//! The engine as an application sees it: determinism, bad settings, the memory budget,
//! autofocus, and the bundled scenes rendering cleanly. Validation layer on throughout.

use dofray_engine::scene::Focus;
use dofray_engine::{Error, RenderSettings, Tracer};
use dofray_tests::*;

#[test]
fn two_renders_are_bit_identical_however_the_work_is_split() {
    let scene = bundled("teapot_mirror.toml");
    let mut e = engine();
    let s = RenderSettings { width: 96, height: 72, lens_samples: 16, ..RenderSettings::default() };
    let a = e.render_scene(&scene, &s).unwrap();
    let b = e.render(&scene.camera, &s, None).unwrap();
    // Bands of 9 rows (two lens samples' worth of rays a submission) instead of the whole frame.
    let c = e.render(&scene.camera, &RenderSettings { rays_per_submission: 96 * 72 * 2, ..s.clone() }, None).unwrap();
    assert!(c.timings.iter().any(|t| t.name == "reference/trace" && t.count == 8));
    assert_eq!(frame_bits(&a), frame_bits(&b), "same settings, different images");
    assert_eq!(frame_bits(&a), frame_bits(&c), "splitting the samples over submissions changed the image");
    // A different seed draws other samples: the images must differ.
    let d = e.render(&scene.camera, &RenderSettings { seed: 7, ..s }, None).unwrap();
    assert_ne!(frame_bits(&a), frame_bits(&d));
    assert_silent(&e);
}

#[test]
fn bundled_scenes_render_without_nan_or_validation_messages() {
    let mut e = engine();
    for name in ["teapot_mirror.toml", "water.toml", "dragon_mirror.toml", "sphere_mirror.toml"] {
        let scene = bundled(name);
        let f = e.render_scene(&scene, &RenderSettings { width: 64, height: 48, lens_samples: 4, ..RenderSettings::default() }).unwrap();
        save(&format!("bundled_{name}"), &f);
        assert_eq!(f.nonfinite_samples, 0, "{name}");
        let mean: f32 = f.pixels.iter().map(|p| p[0] + p[1] + p[2]).sum::<f32>() / f.pixels.len() as f32;
        assert!(mean > 0.05, "{name}: image is black (mean {mean})");
        let timing = f.timings.iter().find(|t| t.name == "reference/trace").expect("trace pass timed");
        assert!(timing.ms >= 0.0);
        assert!(f.memory.peak_by_name.contains_key("scene.bvh_nodes"));
    }
    assert_silent(&e);
}

#[test]
fn a_call_out_of_order_is_a_usage_error_not_a_settings_error() {
    // Bad input (the settings) and a bad call (no scene yet) are told apart by the variant.
    let mut e = engine();
    let s = RenderSettings { width: 8, height: 8, lens_samples: 1, ..RenderSettings::default() };
    let camera = bundled("teapot_mirror.toml").camera;
    assert!(matches!(e.render(&camera, &s, None), Err(Error::Usage(m)) if m.contains("set_scene")));
    assert!(matches!(e.render(&camera, &RenderSettings { width: 0, ..s }, None), Err(Error::Settings(_))));
    assert_silent(&e);
}

#[test]
fn bad_settings_are_errors_and_the_engine_goes_on() {
    let scene = bundled("sphere_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let ok = RenderSettings { width: 32, height: 24, lens_samples: 1, ..RenderSettings::default() };
    for bad in [
        RenderSettings { width: 0, ..ok.clone() },
        RenderSettings { height: 100_000, ..ok.clone() },
        RenderSettings { lens_samples: 0, ..ok.clone() },
        RenderSettings { rays_per_submission: 0, ..ok.clone() },
        RenderSettings { layered: dofray_engine::LayeredSettings { unit_walk_cells: (1 << 16) + 1, ..Default::default() }, ..ok.clone() },
    ] {
        assert!(matches!(e.render(&scene.camera, &bad, None), Err(Error::Settings(_))), "{bad:?} was accepted");
    }
    let mut cam = scene.camera;
    cam.yfov = 0.0;
    assert!(matches!(e.render(&cam, &ok, None), Err(Error::Settings(_))));
    cam = scene.camera;
    cam.position.x = f32::NAN;
    assert!(matches!(e.render(&cam, &ok, None), Err(Error::Settings(_))));
    cam = scene.camera;
    cam.focus = Focus::Distance(-1.0);
    assert!(matches!(e.render(&cam, &ok, None), Err(Error::Settings(_))));
    assert!(e.render(&scene.camera, &ok, None).is_ok(), "the engine must still render after refused settings");
    let _ = Tracer::Reference;
    assert_silent(&e);
}

#[test]
fn the_memory_budget_is_enforced_with_an_error() {
    let scene = bundled("sphere_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let in_use = e.memory_report().current_bytes;
    // Room for the scene but not for a 256x256 frame's buffers (the accumulation buffer,
    // resolved in place, and the readback: 2 x 1 MiB).
    e.set_memory_budget(Some(in_use + (1 << 20)));
    let s = RenderSettings { width: 256, height: 256, lens_samples: 1, ..RenderSettings::default() };
    match e.render(&scene.camera, &s, None) {
        Err(Error::Budget { budget, would_be, .. }) => assert!(would_be > budget),
        other => panic!("expected a budget error, got {:?}", other.map(|f| f.memory.peak_bytes)),
    }
    assert_eq!(e.memory_report().current_bytes, in_use, "a refused frame must free what it took");
    e.set_memory_budget(None);
    let f = e.render(&scene.camera, &s, None).unwrap();
    assert!(f.memory.peak_bytes >= in_use + 2 * 256 * 256 * 16);
    assert!(f.memory.peak_by_name["reference.accum"] >= 256 * 256 * 16);
    assert!(!f.memory.peak_by_name.contains_key("resolve.image"), "the resolve works in place");
    assert_silent(&e);
}

#[test]
fn a_frame_refused_at_any_step_frees_everything_it_took() {
    // The layered tracer on a mirror scene, with budgets between what the scene holds and the
    // frame's peak: each refusal comes at another step (the camera's layers, the
    // classification, the secondary stage's buffers, a cluster's image or batches, the
    // readback), and each must leave the device memory as it found it.
    let scene = bundled("teapot_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let in_use = e.memory_report().current_bytes;
    let s = RenderSettings { width: 64, height: 48, lens_samples: 2, tracer: Tracer::Layered, ..RenderSettings::default() };
    let peak = e.render(&scene.camera, &s, None).unwrap().memory.peak_bytes;
    assert_eq!(e.memory_report().current_bytes, in_use);
    let steps = 16;
    let mut names = std::collections::BTreeSet::new();
    for k in 0..steps {
        e.set_memory_budget(Some(in_use + (peak - in_use) * k / steps));
        match e.render(&scene.camera, &s, None) {
            Err(Error::Budget { name, .. }) => {
                names.insert(name);
            }
            other => panic!("budget step {k}: expected a budget error, got {:?}", other.map(|f| f.memory.peak_bytes)),
        }
        assert_eq!(e.memory_report().current_bytes, in_use, "budget step {k}: a refused frame must free what it took");
    }
    assert!(names.len() > 3, "the refusals came at too few steps: {names:?}");
    e.set_memory_budget(None);
    assert!(e.render(&scene.camera, &s, None).is_ok());
    assert_silent(&e);
}

#[test]
fn autofocus_focuses_on_the_surface_under_the_pixel() {
    let scene = parse(
        r#"
[camera]
position = [0.0, 0.0, 0.0]
target = [0.0, 0.0, -1.0]
yfov_degrees = 40.0
aperture_radius = 0.05
focus_pixel = [16.0, 12.0]
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
shape = "plane"
size = [10.0, 10.0]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.0, -3.0]
material = { kind = "unlit", base_color = [1.0, 1.0, 1.0] }
"#,
    );
    let mut e = engine();
    let f = e.render_scene(&scene, &settings(32, 24, 1)).unwrap();
    assert!((f.focus_distance - 3.0).abs() < 1e-4, "focused at {}", f.focus_distance);
    let mut cam = scene.camera;
    cam.focus = Focus::Pixel { x: 0.5, y: 0.5 };
    cam.forward = glam::Vec3::Y; // looking at the empty sky
    cam.up = glam::Vec3::Z;
    assert!(matches!(e.render(&cam, &settings(32, 24, 1), None), Err(Error::Settings(_))));
    cam = scene.camera;
    cam.focus = Focus::Pixel { x: 100.0, y: 5.0 };
    assert!(matches!(e.render(&cam, &settings(32, 24, 1), None), Err(Error::Settings(_))));
    assert_silent(&e);
}

/// A texel-buffer binding's view is made by the descriptor arena from the buffer info it is
/// given: an info the device cannot view (no explicit range, an offset off the device's texel
/// alignment) is an error that names the pass and the binding, not a crash or a validation
/// message, and a proper one binds.
#[test]
fn texel_buffer_bindings_refuse_views_the_device_cannot_make() {
    use ash::vk;
    use dofray_engine::vk::pipeline::DescriptorArena;
    use dofray_engine::vk::{ComputePipeline, Memory, MemoryLocation};
    let engine = engine();
    let ctx = engine.context();
    // primary/depth_pyramid: texel buffers at bindings 0, 2, 3, 5 and 6, storage at 1 and 4; six
    // words of push constants.
    let pipeline = ComputePipeline::new::<[u32; 6]>(ctx, "primary/depth_pyramid").unwrap();
    let memory = Memory::new(ctx, None).unwrap();
    let buffer = memory.create_buffer("test.texels", 4096, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryLocation::GpuOnly).unwrap();
    let arena = DescriptorArena::new(ctx, 4).unwrap();
    let good = buffer.info();
    assert!(arena.bind(&pipeline, 0, &[good; 7]).is_ok());
    let whole = vk::DescriptorBufferInfo { range: vk::WHOLE_SIZE, ..good };
    let e = arena.bind(&pipeline, 0, &[whole, good, good, good, good, good, good]).unwrap_err().to_string();
    assert!(e.contains("depth_pyramid") && e.contains("binding 0") && e.contains("explicit range"), "{e}");
    // On a device that cannot view at every byte offset.
    let align = ctx.limits.min_texel_buffer_offset_alignment;
    if align > 1 {
        let skewed = vk::DescriptorBufferInfo { offset: align + 1, range: 256, ..good };
        let e = arena.bind(&pipeline, 0, &[good, good, good, good, good, skewed, good]).unwrap_err().to_string();
        assert!(e.contains("binding 5") && e.contains("aligned"), "{e}");
    }
    arena.reset().unwrap();
    drop(buffer);
    assert_silent(&engine);
}
