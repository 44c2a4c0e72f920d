//! The layered tracer's specular paths of several bounces (`RenderSettings::bounces`;
//! engine/src/secondary/bounces.rs): each later bounce's rays clustered and traced over cluster
//! images as the first bounce's. Against the reference at the same cap, against closed forms
//! (a closed mirror box, where every path takes the cap), the count of reflections between two
//! facing mirrors, determinism, a frame rendered in parts when a queue is too small, and a cap of
//! one bounce doing no later-bounce work at all. Small frames and cluster images (lavapipe is
//! slow); validation layer on throughout.

use dofray_engine::{Glass, RenderSettings, SecondarySettings, Tracer};
use dofray_tests::*;

fn layered(w: u32, h: u32, n: u32, bounces: u32) -> RenderSettings {
    let mut s = RenderSettings { tracer: Tracer::Layered, bounces, ..settings(w, h, n) };
    // Every first-bounce cluster imaged, as the later bounces' are (at these sizes the default
    // would trace most of their few rays against the BVH).
    s.secondary = SecondarySettings { image_size: 128, image_ray_ratio: 0.0, ..SecondarySettings::default() };
    s
}

#[test]
fn inside_a_closed_mirror_box_every_path_takes_the_cap() {
    // After N reflections of albedo a a path takes the environment (constant L) in its
    // reflected direction: L a^N at every pixel, if no ray of a later bounce is lost between
    // clusters (a lost ray would take L a^k, k < N).
    let boxed = parse(MIRROR_BOX);
    // Seen from inside, the box's walls are back faces, which cull 3 removes (the paper's
    // assumption that what faces away is hidden by what faces the rays holds for objects seen
    // from outside): the culls here are the other two.
    let mut e = engine();
    let rays = 32 * 24 * 4;
    for (bounces, glass) in [(4u32, Glass::Refract), (3, Glass::Fresnel)] {
        let mut s = RenderSettings { glass, ..layered(32, 24, 4, bounces) };
        s.secondary.cull_normal_cone = false;
        let f = e.render_scene(&boxed, &s).unwrap();
        assert_eq!(f.nonfinite_samples, 0);
        let sec = f.secondary.as_ref().expect("a secondary stage");
        assert_eq!(sec.later_bounces.len() as u32, bounces - 1, "{:?}", sec.later_bounces);
        // Nearly every lens ray goes on at every bounce: the cluster images miss a ray only
        // where it runs into an edge of the box within a texel.
        let mut went_on = rays;
        for b in &sec.later_bounces {
            assert!(b.rays <= went_on && b.rays as f64 >= 0.97 * went_on as f64, "bounce {}: {} of {went_on} rays went on", b.bounce, b.rays);
            went_on = b.rays;
        }
        // The pixels: L a^N where every sample took the cap, a sample lost at bounce k adding
        // L a^k instead; none brighter than one reflection.
        let want = 0.5 * 0.9f32.powi(bounces as i32);
        let exact = f.pixels.iter().filter(|p| (p[0] - want).abs() < 1e-4).count();
        assert!(exact as f64 >= 0.9 * f.pixels.len() as f64, "{bounces} bounces in a mirror box: {exact} of {} pixels at L a^N = {want}", f.pixels.len());
        assert!(f.pixels.iter().all(|p| p[0] >= want - 1e-4 && p[0] <= 0.45 + 1e-4), "{bounces} bounces: a pixel outside [L a^N, L a]");
    }
    assert_silent(&e);
}

/// Centres of the runs of red pixels along the middle row (a gap of up to two pixels, where a
/// ray of the image runs along a texel's edge, does not end a run).
fn red_runs(f: &dofray_engine::Frame) -> Vec<f32> {
    let row = f.height / 2;
    let red = |x: u32| {
        let p = pixel(f, x, row);
        p[0] > 0.5 && p[1] < 0.05
    };
    let mut runs = Vec::new();
    let mut x = 0;
    while x < f.width {
        if !red(x) {
            x += 1;
            continue;
        }
        let (start, mut end) = (x, x + 1);
        while end < f.width && (red(end) || (end + 2 < f.width && (red(end + 1) || red(end + 2)))) {
            end += 1;
        }
        runs.push(0.5 * (start + end) as f32);
        x = end;
    }
    runs
}

#[test]
fn facing_mirrors_show_the_reference_count_of_reflections_at_each_cap() {
    let scene = parse(FACING_MIRRORS);
    let mut e = engine();
    for n in [1u32, 2, 3, 5] {
        let s = layered(800, 15, 1, n);
        let l = e.render_scene(&scene, &s).unwrap();
        let r = e.render_scene(&scene, &RenderSettings { tracer: Tracer::Reference, ..s.clone() }).unwrap();
        save(&format!("layered_mirrors_{n}"), &l);
        let (got, want) = (red_runs(&l), red_runs(&r));
        assert!(want.len() >= (2 * n as usize + 1).min(5), "the reference shows {} images at {n} bounces", want.len());
        assert_eq!(got.len(), want.len(), "{n} bounces: red runs at {got:?}, the reference's at {want:?}");
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1.5, "{n} bounces: an image at column {g}, the reference's at {w}");
        }
    }
    assert_silent(&e);
}

#[test]
fn glass_objects_match_the_reference_at_each_cap_and_follow_its_changes() {
    // The closed glass sphere, absorbing cube and thin pane of the Mitsuba check: at N bounces
    // the layered image is close to the reference at N, and closer to it than to the
    // reference at N - 1 (it follows the added bounce, not only the first).
    let scene = bundled("glass_spheres.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let mut base = RenderSettings { pixel_filter: dofray_engine::PixelFilter::Box, ..layered(96, 72, 9, 1) };
    base.secondary.image_size = 256;
    let reference = |e: &mut dofray_engine::Engine, n: u32| e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, bounces: n, ..base.clone() }, None).unwrap();
    let mut before = reference(&mut e, 1);
    for n in [1u32, 2, 3] {
        let r = if n == 1 { before.clone() } else { reference(&mut e, n) };
        let l = e.render(&scene.camera, &RenderSettings { bounces: n, ..base.clone() }, None).unwrap();
        assert_eq!(l.nonfinite_samples, 0);
        save(&format!("layered_glass_spheres_{n}"), &l);
        let (same, prev) = (psnr(&l, &r), psnr(&l, &before));
        assert!(same > 27.0, "{n} bounces: {same:.2} dB against the reference");
        // The second bounce changes the image most (what the glass shows), the third less.
        let margin = [0.0, 0.0, 6.0, 1.0][n as usize];
        if n > 1 {
            assert!(same > prev + margin, "{n} bounces: {same:.2} dB against the reference at {n}, {prev:.2} dB at {}", n - 1);
        }
        before = r;
    }
    assert_silent(&e);
}

#[test]
fn later_bounces_are_deterministic_and_one_bounce_does_none_of_their_work() {
    let scene = bundled("glass_spheres.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    for glass in [Glass::Refract, Glass::Fresnel] {
        let s = RenderSettings { glass, ..layered(64, 48, 4, 3) };
        let a = e.render(&scene.camera, &s, None).unwrap();
        let b = e.render(&scene.camera, &s, None).unwrap();
        assert!(!a.secondary.as_ref().unwrap().later_bounces.is_empty());
        assert_eq!(frame_bits(&a), frame_bits(&b), "{glass:?}: two renders of three bounces differ");
        let one = e.render(&scene.camera, &RenderSettings { bounces: 1, ..s.clone() }, None).unwrap();
        assert!(one.secondary.as_ref().unwrap().later_bounces.is_empty());
        assert!(!one.timings.iter().any(|t| t.name.contains("bounce")), "one bounce ran {:?}", one.timings.iter().map(|t| &t.name).collect::<Vec<_>>());
        assert!(!one.memory.peak_by_name.keys().any(|k| k.starts_with("secondary.bounce")), "one bounce allocated {:?}", one.memory.peak_by_name.keys().collect::<Vec<_>>());
    }
    assert_silent(&e);
}

#[test]
fn a_scene_whose_first_bounce_meets_no_mirror_is_the_one_bounce_image() {
    // A convex mirror sees no specular surface: the later bounces find no ray, and the image is
    // the one-bounce image bit for bit.
    let scene = bundled("sphere_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let s = layered(64, 48, 4, 8);
    let deep = e.render(&scene.camera, &s, None).unwrap();
    let one = e.render(&scene.camera, &RenderSettings { bounces: 1, ..s.clone() }, None).unwrap();
    assert!(deep.secondary.as_ref().unwrap().later_bounces.is_empty());
    assert_eq!(frame_bits(&deep), frame_bits(&one));
    assert_silent(&e);
}

#[test]
fn a_queue_too_small_renders_the_frame_in_parts() {
    let scene = bundled("glass_spheres.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let s = layered(64, 48, 8, 3);
    let whole = e.render(&scene.camera, &s, None).unwrap();
    assert_eq!(whole.parts, 1);
    let most = whole.secondary.as_ref().unwrap().later_bounces.iter().map(|b| b.rays).max().unwrap();
    assert!(most > 2048, "{most} rays: the small queue below would hold them");
    let mut small = s.clone();
    small.secondary.bounce_rays = 1024;
    let parts = e.render(&scene.camera, &small, None).unwrap();
    assert!(parts.parts > 1, "{most} rays in a queue of 1024, one part");
    assert_eq!(parts.nonfinite_samples, 0);
    // The parts cluster other sets of rays: the same image within the method's error.
    let p = psnr(&parts, &whole);
    assert!(p > 35.0, "in {} parts: {p:.2} dB against one", parts.parts);
    assert_silent(&e);
}

#[test]
fn an_absorbing_volume_weights_every_bounce_by_its_transmittance() {
    // The glass dragon absorbs green and blue, not red (attenuation colour 1 there: sigma 0,
    // where a miss inside must weigh 0 x its distance, not NaN); the layered image follows the
    // reference's Beer-Lambert weights bounce by bounce.
    let scene = bundled("glass_dragon.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    for n in [1u32, 3] {
        let s = RenderSettings { pixel_filter: dofray_engine::PixelFilter::Box, ..layered(64, 48, 4, n) };
        let l = e.render(&scene.camera, &s, None).unwrap();
        let r = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, ..s.clone() }, None).unwrap();
        assert_eq!(l.nonfinite_samples, 0, "{n} bounces");
        let p = psnr(&l, &r);
        eprintln!("glass dragon, {n} bounces: {p:.2} dB against the reference");
        assert!(p > 20.0, "{n} bounces: {p:.2} dB against the reference");
    }
    assert_silent(&e);
}

#[test]
fn a_queue_too_small_for_one_lens_sample_is_a_settings_error() {
    let scene = bundled("glass_spheres.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let mut s = layered(96, 72, 2, 2);
    s.secondary.bounce_rays = 1024;
    match e.render(&scene.camera, &s, None) {
        Err(dofray_engine::Error::Settings(m)) => assert!(m.contains("bounce_rays"), "{m}"),
        other => panic!("expected a settings error, got {:?}", other.map(|f| f.parts)),
    }
    // The engine goes on.
    s.secondary.bounce_rays = 1 << 20;
    assert_eq!(e.render(&scene.camera, &s, None).unwrap().parts, 1);
    assert_silent(&e);
}

#[test]
fn rays_through_the_bvh_send_the_next_bounce_theirs_at_every_bounce() {
    // A cluster below `SecondarySettings::image_ray_ratio`, at any bounce, traces its rays
    // against the BVH (secondary/trace.comp and bounce_trace.comp's BVH_RAYS) in its bounce's
    // group; a glass hit there must still queue the rays of the next bounce. Every cluster of
    // every bounce through the BVH against every one imaged, at three bounces: the same
    // bounces run, no image is built, every ray goes through the BVH, and the frame is at
    // least as close to the reference.
    let scene = bundled("glass_spheres.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let imaged = RenderSettings { pixel_filter: dofray_engine::PixelFilter::Box, ..layered(64, 48, 4, 3) };
    let mut traced = imaged.clone();
    traced.secondary.image_ray_ratio = 1e6;
    let r = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, ..imaged.clone() }, None).unwrap();
    let a = e.render(&scene.camera, &imaged, None).unwrap();
    let b = e.render(&scene.camera, &traced, None).unwrap();
    assert_silent(&e);
    let (sa, sb) = (a.secondary.as_ref().unwrap(), b.secondary.as_ref().unwrap());
    let later = |l: &[dofray_engine::secondary::bounces::BounceReport]| l.iter().map(|b| (b.rays, b.clusters, b.bvh_clusters)).collect::<Vec<_>>();
    let (la, lb) = (later(&sa.later_bounces), later(&sb.later_bounces));
    eprintln!("{} rays, {} through the BVH; later bounces' (rays, imaged clusters, BVH clusters): {la:?} imaged, {lb:?} through the BVH", sb.stats.rays, sb.stats.bvh_rays);
    assert_eq!(sa.stats.bvh_rays, 0);
    assert!(la.iter().all(|&(_, _, bvh)| bvh == 0), "{la:?}");
    assert!(sb.stats.rays > sb.stats.first_bounce_rays && sb.stats.bvh_rays == sb.stats.rays, "{:?}", sb.stats);
    assert!(sb.per_cluster.iter().all(|w| w.triangles == 0), "a first-bounce cluster was imaged");
    assert!(!b.timings.iter().any(|t| t.name.starts_with("secondary/layers")), "a cluster image was built");
    // The counts differ (the exact bounces meet glass where an image's approximation may
    // not), but each bounce's glass hits send their rays on, and every bounce is one group.
    assert_eq!(la.len(), lb.len(), "{la:?} against {lb:?}");
    assert!(lb.iter().all(|&(rays, imaged, bvh)| rays > 0 && imaged == 0 && bvh > 0), "{lb:?}");
    assert_eq!(b.nonfinite_samples, 0);
    let (pa, pb) = (psnr(&a, &r), psnr(&b, &r));
    eprintln!("glass spheres, 3 bounces: {pa:.2} dB imaged, {pb:.2} dB through the BVH");
    assert!(pb >= pa - 0.05, "{pb:.2} against {pa:.2} dB");
}
