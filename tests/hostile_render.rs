//! Hostile settings and scenes given to the engine (issue 10): dispatches within the device's
//! limits at 4K, a `Scene` built through the API with bad indices or absurd values, an absurd
//! camera, the memory budget's default and overflow, the fence timeout. Validation on.

use dofray_engine::scene::{Aperture, Material, Triangle};
use dofray_engine::{Error, RenderSettings, Tracer};
use dofray_tests::*;

/// The fence-timeout test runs alone: with a timed-out submission's device leaked (the engine
/// never destroys what a submission may still use), lavapipe (Mesa 22.3) was seen to crash a
/// driver thread when another test's device ran in the same process meanwhile, one run in
/// three under load, not when the test ran by itself. The others share the lock.
static DEVICES: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    DEVICES.read().unwrap_or_else(|e| e.into_inner())
}

/// A mirror floor under a camera looking down at it: every pixel of the frame is a mirror
/// pixel (a specular record), whose reflection shows a lit sphere and the sky.
const MIRROR_FLOOR: &str = r#"
[camera]
position = [0, 1, 0.2]
target = [0, 0, 0]
yfov_degrees = 60
aperture_radius = 0.01
[[object]]
shape = "plane"
size = [40, 40]
material = { kind = "mirror", base_color = [0.9, 0.9, 0.9] }
[[object]]
shape = "sphere"
radius = 0.2
translate = [0, 1.5, 0]
[[light]]
direction = [0.3, 1, 0.2]
"#;

#[test]
fn a_4k_frame_of_mirror_stays_within_the_dispatch_limits_in_both_tracers() {
    let _devices = shared();
    let scene = parse(MIRROR_FLOOR);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let mut s = RenderSettings { width: 3840, height: 2160, lens_samples: 1, ..RenderSettings::default() };
    // The secondary stage small (2 clusters of 64x64): the dispatches under test are the
    // frame-sized ones, the resolve and the pass over the specular records.
    s.secondary.clusters.target_clusters = 2;
    s.secondary.image_size = 64;
    // The camera's occupancy histogram at 128 subintervals (16 bytes a pixel) is over
    // lavapipe's maxStorageBufferRange at 4K: 32 of them, and no guard band, fit.
    // The same for the layers themselves (8 bytes a texel): one layer; and for the camera's
    // gap pyramid, whose level 0 is 16 bytes a pixel: the single-range pyramid.
    s.layered.gap_pyramid = false;
    s.layered.subintervals = 32;
    s.layered.guard_band = 0.0;
    s.layered.layers = 1;
    s.layered.nbuffer_levels = 2;
    let layered_primary = RenderSettings { tracer: Tracer::Layered, secondary: dofray_engine::SecondarySettings { enabled: false, ..s.secondary.clone() }, ..s.clone() };
    for (what, settings) in [("reference", RenderSettings { tracer: Tracer::Reference, ..s.clone() }), ("layered, primary rays", layered_primary)] {
        let f = e.render(&scene.camera, &settings, None).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(f.nonfinite_samples, 0);
        // The resolve reached the last pixel (8.3M pixels: 129600 groups of 64, past the
        // 65535 of one row): it is the floor's reflection of the sky, not the zeros of an
        // unresolved accumulation.
        let last = pixel(&f, 3839, 2159);
        assert!(last.iter().all(|c| *c > 0.0), "{what}: last pixel {last:?}");
    }
    // With the secondary stage, every pixel is a specular record (32 bytes each): on a device
    // whose maxStorageBufferRange holds them it renders, within the dispatch limits; on
    // lavapipe (128 MiB) the records' buffer is refused, cleanly, before anything is recorded.
    match e.render(&scene.camera, &RenderSettings { tracer: Tracer::Layered, ..s.clone() }, None) {
        Ok(f) => {
            assert_eq!(f.nonfinite_samples, 0);
            let sec = f.secondary.as_ref().expect("the mirror is seen");
            assert!(sec.specular_pixels as u64 >= 3840 * 2160, "{} specular records", sec.specular_pixels);
        }
        Err(err) => assert!(matches!(&err, Error::Allocation { message, .. } if message.contains("maxStorageBufferRange")), "{err}"),
    }
    assert_silent(&e);
}

#[test]
fn a_scene_built_through_the_api_is_checked_at_set_scene() {
    let _devices = shared();
    let good = parse(MIRROR_FLOOR);
    let mut e = engine();
    e.set_scene(&good).unwrap();
    type Break = fn(&mut dofray_engine::scene::Scene);
    let cases: [(&str, Break); 9] = [
        ("material index", |s| s.triangles[0].material = 99),
        ("vertex index", |s| s.triangles[0] = Triangle { v: [0, 1, 1 << 30], material: 0 }),
        ("texture index", |s| s.materials[0].base_color_texture = 7),
        ("not finite", |s| s.vertices[0].pos_u[0] = f32::NAN),
        ("beyond", |s| s.vertices[0].pos_u[1] = 3e38),
        ("base colour", |s| s.materials[0].base_color = [3e38, 0.0, 0.0, 1.0]),
        ("kind", |s| s.materials[0].kind = 17),
        ("holds", |s| s.textures.push(dofray_engine::scene::Texture { width: 4, height: 4, texels: vec![[0.0; 4]; 3] })),
        ("aperture", |s| s.camera.aperture = Aperture::Radius(3e38)),
    ];
    for (what, break_it) in cases {
        let mut bad = good.clone();
        break_it(&mut bad);
        let err = e.set_scene(&bad).expect_err(what);
        assert!(matches!(err, Error::Scene(_)), "{what}: {err}");
        assert!(err.to_string().contains(what), "{what}: {err}");
    }
    // Refused scenes leave the engine as it was: the good scene still renders.
    let f = e.render(&good.camera, &settings(32, 24, 1), None).unwrap();
    assert_eq!(f.nonfinite_samples, 0);
    // Materials keep their texture sentinel valid.
    assert_eq!(good.materials[0].base_color_texture, Material::NO_TEXTURE);
    assert_silent(&e);
}

#[test]
fn an_absurd_camera_is_a_settings_error() {
    let _devices = shared();
    let scene = parse(MIRROR_FLOOR);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let s = settings(32, 24, 1);
    let mut cam = scene.camera;
    cam.aperture = Aperture::Radius(3e38);
    let err = e.render(&cam, &s, None).unwrap_err();
    assert!(matches!(&err, Error::Settings(m) if m.contains("aperture")), "{err}");
    let mut cam = scene.camera;
    cam.position.x = 1e30;
    assert!(matches!(e.render(&cam, &s, None), Err(Error::Settings(_))));
    assert!(e.render(&scene.camera, &s, None).is_ok());
    assert_silent(&e);
}

#[test]
fn the_memory_budget_defaults_to_the_device_heap_and_names_the_flag() {
    let _devices = shared();
    let scene = parse(MIRROR_FLOOR);
    let mut e = engine();
    let budget = e.memory_report().budget_bytes.expect("a budget always applies");
    assert!(budget > 64 << 20, "default budget {budget}");
    e.set_scene(&scene).unwrap();
    e.set_memory_budget(Some(e.memory_report().current_bytes + 4096));
    let err = e.render(&scene.camera, &settings(64, 48, 1), None).unwrap_err();
    assert!(matches!(err, Error::Budget { .. }), "{err}");
    assert!(err.to_string().contains("--budget-mib"), "{err}");
    e.set_memory_budget(None);
    assert_eq!(e.memory_report().budget_bytes, Some(budget));
    assert!(e.render(&scene.camera, &settings(64, 48, 1), None).is_ok());
    assert!(dofray_engine::vk::memory::mib_to_bytes(u64::MAX >> 10).is_err(), "MiB to bytes must not wrap");
    assert_eq!(dofray_engine::vk::memory::mib_to_bytes(3).unwrap(), 3 << 20);
    assert_silent(&e);
}

#[test]
fn a_submission_past_the_fence_timeout_is_an_error_naming_its_pass() {
    let _alone = DEVICES.write().unwrap_or_else(|e| e.into_inner());
    // A frame that cannot finish in a millisecond on lavapipe.
    let scene = parse(MIRROR_FLOOR);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    // The lens table for the frame's 64 samples is written (a copy, waited for under the same
    // timeout) before the timeout falls, so that what times out is the frame's own pass.
    e.prepare_frame_params(&scene.camera, &settings(128, 128, 64)).unwrap();
    e.set_fence_timeout(std::time::Duration::from_micros(1));
    let err = e.render(&scene.camera, &settings(128, 128, 64), None).unwrap_err();
    assert!(matches!(&err, Error::Timeout { passes, .. } if passes.contains("reference/trace")), "{err}");
    assert!(err.to_string().contains("set_fence_timeout"), "{err}");
    // The engine refuses further work rather than reuse a command buffer still running.
    assert!(matches!(e.render(&scene.camera, &settings(8, 8, 1), None), Err(Error::Usage(_))));
    // The abandoned submission still runs on lavapipe's threads (the engine leaks what it used):
    // the test lets it finish before the others, which create and destroy devices of their own,
    // run on.
    unsafe { e.context().device.device_wait_idle().unwrap() };
    drop(e);
}

#[test]
fn a_copy_past_the_fence_timeout_names_its_buffer() {
    let _alone = DEVICES.write().unwrap_or_else(|e| e.into_inner());
    // A host-to-device copy (the scene's upload, a frame's lens table) is waited for under the
    // fence timeout like any pass, and named as one. 64 MiB cannot be copied in a microsecond
    // (a 128 KiB lens table sometimes can, on lavapipe's threads).
    let mut e = engine();
    e.set_fence_timeout(std::time::Duration::from_micros(1));
    let gpu = e.gpu();
    let bytes = vec![0u8; 64 << 20];
    let Err(err) = dofray_engine::vk::transfer::upload(gpu.ctx, gpu.memory, gpu.commands, "test.big_copy", &bytes) else {
        panic!("64 MiB copied within 1 us");
    };
    assert!(matches!(&err, Error::Timeout { passes, .. } if passes.contains("transfer/write test.big_copy")), "{err}");
    unsafe { e.context().device.device_wait_idle().unwrap() };
    drop(e);
}

#[test]
fn the_pair_count_saturates_past_2_pow_32_instead_of_wrapping() {
    let _devices = shared();
    // bin_scan.comp over bins of 3 x 2^30 pairs and more: the prefix sums pass 2^32. Before,
    // they wrapped (the third bin's first pair at 2^31, the total 2^31 + 5), and raster_bins
    // then read from a wrapped range; now they saturate at u32::MAX, the overflow flag the host
    // refuses. (Billions of real pairs, many instances of a quad over a big image, take minutes
    // on lavapipe; the scan alone takes the same arithmetic.)
    let e = engine();
    let mut gpu = e.gpu();
    let mut primary = dofray_engine::primary::PrimaryLayers::new(gpu.ctx).unwrap();
    let big = 3 << 30;
    let mut counts = vec![1u32, big, big, 5, 2];
    counts.extend(std::iter::repeat_n(7, 600)); // more than one round of 256 bins
    let (firsts, total) = primary.scan_bin_counts(&mut gpu, &counts).unwrap();
    assert_eq!(&firsts[..4], &[0, 1, 1 + big, u32::MAX]);
    assert!(firsts[4..].iter().all(|&f| f == u32::MAX), "every bin after the overflow is saturated");
    assert_eq!(total, u32::MAX, "the total saturates: the overflow flag");
    // Below 2^32 the scan is exact.
    let (firsts, total) = primary.scan_bin_counts(&mut gpu, &[3, 0, 5, 1 << 31]).unwrap();
    assert_eq!((firsts, total), (vec![0, 3, 3, 8], 8 + (1 << 31)));
    drop(primary);
    drop(gpu);
    assert_silent(&e);
}

#[test]
fn costly_rays_get_smaller_submissions_and_the_same_image() {
    let _devices = shared();
    // 20000 instances of one quad, stacked: every reference ray tests all 40000 triangles, so a
    // frame of 2^20 rays would be one submission of 4 * 10^10 tests. Submissions are sized by
    // the BVH's expected cost per ray instead: bands of rows, each pixel's samples in order.
    let dir = dofray_tests::hostile::scratch_dir("stack");
    let mut j = dofray_tests::hostile::quad_json();
    let bin = dofray_tests::hostile::quad_bin();
    j["buffers"][0]["uri"] = serde_json::json!(format!("data:application/octet-stream;base64,{}", base64::encode(&bin)));
    let n = 20000;
    j["nodes"] = serde_json::json!(vec![serde_json::json!({ "mesh": 0 }); n]);
    j["scenes"] = serde_json::json!([{ "nodes": (0..n).collect::<Vec<_>>() }]);
    std::fs::write(dir.join("stack.gltf"), j.to_string()).unwrap();
    let text = "[camera]\nposition = [0.5, 0.6, 0.5]\ntarget = [0.5, 0, 0.5]\nup = [0, 0, -1]\nyfov_degrees = 60\n\
                [[object]]\nfile = \"stack.gltf\"\n";
    let scene = dofray_engine::scene::file::parse_scene(text, &dir).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    // One bounce: the split's arithmetic below counts 3 rays a sample.
    let s = RenderSettings { width: 64, height: 48, lens_samples: 2, bounces: 1, ..RenderSettings::default() };
    let a = e.render(&scene.camera, &s, None).unwrap();
    let count = |f: &dofray_engine::Frame| f.timings.iter().find(|t| t.name == "reference/trace").map_or(0, |t| t.count);
    // 2^28 / (3 x 40000) = 2236 rays: 34 rows of 64, two bands a sample, two samples.
    assert_eq!(count(&a), 4, "{:?}", a.timings);
    // One row a submission gives the same bits.
    let b = e.render(&scene.camera, &RenderSettings { rays_per_submission: 64, ..s.clone() }, None).unwrap();
    assert_eq!(count(&b), 2 * 48);
    assert_eq!(frame_bits(&a), frame_bits(&b));
    assert_eq!(a.nonfinite_samples, 0);
    assert_silent(&e);
}
