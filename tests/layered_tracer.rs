//! The image-space (layered) tracer against the reference tracer on the same lens samples:
//! the pinhole case, the bundled scenes made diffuse, and the hard cases of issue 3 (grazing
//! rays, a huge circle of confusion, focus outside the scene's depth range, sky, geometry across
//! the near plane, one huge triangle). Each must be free of NaN and validation messages, and
//! within its stated error bound. Validation layer on throughout.
//!
//! The bounds are PSNR against the reference at these small test sizes (64x48 to 96x72, 9 lens
//! samples), set about 1.5 dB under what lavapipe measured when they were written; the figures
//! at 320x240 with 100 lens samples are in the README.

use dofray_engine::primary::trace::TraceStats;
use dofray_engine::{Frame, Glass, HitTest, LayeredSettings, PixelFilter, RenderSettings, Tracer};
use dofray_tests::*;



fn layered(w: u32, h: u32, n: u32) -> RenderSettings {
    RenderSettings { width: w, height: h, lens_samples: n, tracer: Tracer::Layered, ..RenderSettings::default() }
}

#[test]
fn with_a_pinhole_the_layered_image_is_the_first_layer_shaded() {
    let mut scene = bundled("teapot_mirror.toml").all_diffuse();
    scene.camera.aperture = dofray_engine::scene::Aperture::Radius(0.0);
    let s = RenderSettings { pixel_filter: PixelFilter::Center, ..layered(96, 72, 1) };
    let (l, r) = layered_and_reference(&scene, &s);
    save("layered_pinhole", &l);
    // Pixel centres, no lens: every ray is the pinhole ray and meets layer 0 exactly.
    // Equal up to rounding (the two tracers scale the ray differently), except where the
    // rasterizer's fixed-point edges and the exact test disagree by a hair at a triangle edge.
    let close = |a: &[f32; 3], b: &[f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-3);
    let same = l.pixels.iter().zip(&r.pixels).filter(|(a, b)| close(a, b)).count();
    eprintln!("pinhole: {same} of {} pixels equal", l.pixels.len());
    assert!(same as f64 > 0.99 * l.pixels.len() as f64, "only {same} of {} pixels equal the reference", l.pixels.len());
    assert!(psnr(&l, &r) > 45.0, "PSNR {}", psnr(&l, &r));
}

#[test]
fn every_light_of_the_scene_shades_the_layered_image() {
    // The lens-ray kernels are built for the scene's number of lights (LIGHT_COUNT, the diffuse
    // sum unrolled to it); the reference reads the count from the scene. Under a pinhole both
    // shade the same points, so with 0 to 4 lights the images agree, and each light adds light.
    use dofray_engine::scene::DirectionalLight;
    use glam::Vec3;
    let lights = [
        DirectionalLight { direction: Vec3::new(0.5, 1.0, 0.35).normalize(), color: Vec3::new(0.6, 0.5, 0.4) },
        DirectionalLight { direction: Vec3::new(-0.7, 0.6, 0.2).normalize(), color: Vec3::new(0.1, 0.3, 0.5) },
        DirectionalLight { direction: Vec3::new(0.0, 0.3, 1.0).normalize(), color: Vec3::new(0.3, 0.0, 0.2) },
        DirectionalLight { direction: Vec3::new(0.2, 1.0, -0.8).normalize(), color: Vec3::new(0.2, 0.2, 0.2) },
    ];
    let mut mean_before = -1.0;
    for n in 0..=lights.len() {
        let mut scene = bundled("teapot_mirror.toml").all_diffuse();
        scene.camera.aperture = dofray_engine::scene::Aperture::Radius(0.0);
        scene.lights = lights[..n].to_vec();
        let s = RenderSettings { pixel_filter: PixelFilter::Center, ..layered(64, 48, 1) };
        let (l, r) = layered_and_reference(&scene, &s);
        let p = psnr(&l, &r);
        let mean = l.pixels.iter().map(|c| (c[0] + c[1] + c[2]) as f64).sum::<f64>() / l.pixels.len() as f64;
        eprintln!("{n} lights: PSNR {p:.2} dB, mean {mean:.4}");
        assert!(p > 45.0, "{n} lights: PSNR {p} against the reference");
        assert!(mean > mean_before + 1e-3, "{n} lights: mean {mean} not above {mean_before} with one light fewer");
        mean_before = mean;
    }
}

#[test]
fn bundled_scenes_made_diffuse_match_the_reference() {
    for (name, bound) in [("teapot_mirror.toml", 30.0), ("water.toml", 28.0), ("sphere_mirror.toml", 32.0)] {
        let scene = bundled(name).all_diffuse();
        let (l, r) = layered_and_reference(&scene, &layered(96, 72, 9));
        save(&format!("layered_{name}"), &l);
        let p = psnr(&l, &r);
        eprintln!("{name}: PSNR {p:.2} dB");
        assert!(p > bound, "{name}: PSNR {p:.2} dB, bound {bound}");
    }
}

#[test]
fn the_exact_hit_test_beats_the_depth_rule() {
    let scene = bundled("teapot_mirror.toml").all_diffuse();
    let base = layered(96, 72, 9);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let r = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, ..base.clone() }, None).unwrap();
    let mut errors = Vec::new();
    for hit_test in [HitTest::Depth, HitTest::Exact] {
        let s = RenderSettings { layered: LayeredSettings { hit_test, ..LayeredSettings::default() }, ..base.clone() };
        errors.push(psnr(&e.render(&scene.camera, &s, None).unwrap(), &r));
    }
    assert_silent(&e);
    eprintln!("depth rule {:.2} dB, exact {:.2} dB", errors[0], errors[1]);
    assert!(errors[1] > errors[0] + 1.0, "exact {:.2} dB vs depth {:.2} dB", errors[1], errors[0]);
}

#[test]
fn capped_nbuffer_levels_keep_the_bounds_and_the_memory_follows() {
    // Fewer N-buffer levels make wide footprints read a grid of smaller squares: the same
    // exact bounds (tighter for long thin ones), so the image moves only where a tighter bound
    // changes a depth-rule decision, and the N-buffer memory shrinks level by level. The global
    // bound each tile starts from comes from the atomics of level 0, capped or not.
    let scene = bundled("thin_posts.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let mut frames = Vec::new();
    for nbuffer_levels in [0, 3, 1] {
        let l = LayeredSettings { nbuffer_levels, depth_bounds: dofray_engine::primary::DepthBounds::NBuffers, ..LayeredSettings::default() };
        let s = RenderSettings { layered: l, ..layered(96, 72, 9) };
        let f = e.render(&scene.camera, &s, None).unwrap();
        assert_eq!(f.nonfinite_samples, 0);
        frames.push(f);
    }
    assert_silent(&e);
    let nbuffer = |f: &dofray_engine::Frame| f.memory.peak_by_name["primary.nbuffer"];
    // 96x72 with the guard band is 112x88: 7 levels in all.
    assert_eq!(nbuffer(&frames[0]), 112 * 88 * 4 * 7 + 8);
    assert_eq!(nbuffer(&frames[1]), 112 * 88 * 4 * 3 + 8);
    assert_eq!(nbuffer(&frames[2]), 112 * 88 * 4 + 8);
    for (levels, f) in [(3, &frames[1]), (1, &frames[2])] {
        let p = psnr(f, &frames[0]);
        eprintln!("{levels} levels against all: {p:.2} dB");
        assert!(p > 55.0, "{levels} levels: {p:.2} dB against all levels");
    }
}

/// A scene of a floor, a wall and a sphere under the common sky, with a camera placed by the
/// caller.
fn hard_scene(camera: &str) -> dofray_engine::scene::Scene {
    parse(&format!(
        r#"{SKY}
{camera}
[[object]]
shape = "plane"
size = [6.0, 6.0]
material = {{ checker = {{ squares = 12, color_a = [0.9, 0.9, 0.9], color_b = [0.1, 0.1, 0.1] }} }}
[[object]]
shape = "sphere"
radius = 0.4
translate = [0.0, 0.4, 0.0]
material = {{ base_color = [0.8, 0.2, 0.1] }}
[[object]]
shape = "box"
size = [0.05, 1.0, 0.05]
translate = [0.35, 0.5, 1.2]
material = {{ base_color = [0.1, 0.6, 0.2] }}
"#
    ))
}

#[test]
fn hard_cases_stay_finite_and_within_bounds() {
    let cases: [(&str, &str, f64); 6] = [
        // Rays grazing the floor, nearly parallel to the image plane's depth axis.
        ("grazing", "[camera]\nposition = [0.0, 0.03, 2.9]\ntarget = [0.0, 0.02, 0.0]\nyfov_degrees = 40.0\naperture_radius = 0.02", 22.0),
        // A circle of confusion wider than a quarter of the image (the thin post in front).
        ("huge_coc", "[camera]\nposition = [0.0, 0.6, 2.2]\ntarget = [0.0, 0.4, 0.0]\nyfov_degrees = 40.0\naperture_radius = 0.25\nfocus_distance = 2.2", 29.0),
        ("focus_nearer_than_everything", "[camera]\nposition = [0.0, 0.6, 2.2]\ntarget = [0.0, 0.4, 0.0]\nyfov_degrees = 40.0\naperture_radius = 0.05\nfocus_distance = 0.05", 18.5),
        ("focus_beyond_everything", "[camera]\nposition = [0.0, 0.6, 2.2]\ntarget = [0.0, 0.4, 0.0]\nyfov_degrees = 40.0\naperture_radius = 0.05\nfocus_distance = 100.0", 30.0),
        // Mostly sky: empty pixels never hit.
        ("sky", "[camera]\nposition = [0.0, 0.6, 2.2]\ntarget = [0.0, 1.1, 0.0]\nyfov_degrees = 40.0\naperture_radius = 0.05", 31.5),
        // Looking down from just above the floor with a wide field of view: the floor's
        // triangles cross the near plane and are clipped.
        ("near_plane", "[camera]\nposition = [0.0, 0.1, 1.0]\ntarget = [0.0, 0.0, 0.6]\nyfov_degrees = 90.0\naperture_radius = 0.01\nfocus_distance = 0.3", 31.5),
    ];
    for (name, camera, bound) in cases {
        let scene = hard_scene(camera);
        let (l, r) = layered_and_reference(&scene, &layered(64, 48, 9));
        save(&format!("hard_{name}"), &l);
        save(&format!("hard_{name}_reference"), &r);
        let p = psnr(&l, &r);
        eprintln!("{name}: PSNR {p:.2} dB");
        assert!(p > bound, "{name}: PSNR {p:.2} dB below its bound {bound}");
    }
}

#[test]
fn a_single_huge_triangle() {
    let scene = parse(
        r#"
[camera]
position = [0.0, 1.0, 0.0]
target = [0.0, 0.0, -3.0]
yfov_degrees = 50.0
aperture_radius = 0.05
focus_distance = 3.0
[environment]
type = "constant"
color = [0.2, 0.3, 0.5]
[[object]]
shape = "plane"
size = [1000.0, 1000.0]
material = { checker = { squares = 100, color_a = [0.9, 0.9, 0.9], color_b = [0.1, 0.1, 0.1] } }
"#,
    );
    let (l, r) = layered_and_reference(&scene, &layered(64, 48, 9));
    let p = psnr(&l, &r);
    eprintln!("huge triangle: PSNR {p:.2} dB");
    assert!(p > 45.0, "PSNR {p:.2} dB");
}

#[test]
fn the_camera_pyramid_walk_finds_the_unit_walks_hits() {
    // Lens rays walking the camera's depth pyramid skip only blocks whose conservative range
    // their depth span misses: they test the pixels of the unit walk where a hit can be, so
    // both find the same hits and make the same image, with fewer triangle tests where the
    // rays cross depth discontinuities (the thin posts before a wide aperture).
    let mut e = engine();
    for name in ["thin_posts.toml", "teapot_mirror.toml", "water.toml"] {
        let scene = bundled(name);
        e.set_scene(&scene).unwrap();
        // One kernel for every tile: by tile classes the short segments walk pixel by pixel.
        let mut s = RenderSettings { pixel_filter: PixelFilter::Center, ..layered(96, 72, 9) };
        s.layered.tile_classes = false;
        assert!(s.layered.hierarchical_walk, "the default");
        let mut unit = s.clone();
        unit.layered.hierarchical_walk = false;
        let h = e.render(&scene.camera, &s, None).unwrap();
        let u = e.render(&scene.camera, &unit, None).unwrap();
        let (hs, us) = (h.trace_stats.unwrap(), u.trace_stats.unwrap());
        eprintln!("{name}: triangle tests {} hierarchical, {} unit; steps {} / {}", hs.triangle_tests, us.triangle_tests, hs.dda_steps, us.dda_steps);
        assert_eq!((hs.exact_hits, hs.depth_hits, hs.misses), (us.exact_hits, us.depth_hits, us.misses), "{name}: different hits");
        assert!(hs.triangle_tests <= us.triangle_tests, "{name}: {} tests hierarchical, {} unit", hs.triangle_tests, us.triangle_tests);
        if name == "thin_posts.toml" {
            assert!(2 * hs.triangle_tests < us.triangle_tests, "thin posts: {} tests hierarchical, {} unit", hs.triangle_tests, us.triangle_tests);
        }
        assert_eq!(frame_bits(&h), frame_bits(&u), "{name}: the two walks' images differ");
    }
    assert_silent(&e);
}

#[test]
fn the_gap_pyramid_skips_pixels_without_changing_a_hit() {
    // With the gap split each texel of the camera's pyramid keeps the near and far sides of
    // the widest depth gap under it, which together hold every depth the single range holds:
    // the walk skips more (a lens ray passing between a thin post and the wall behind it) and
    // tests the same pixels where a hit can be, so the hits and the image are the same. On the
    // thin posts nearly half the single range's texel reads are such pixels.
    let mut e = engine();
    for name in ["thin_posts.toml", "teapot_mirror.toml", "water.toml"] {
        let scene = bundled(name);
        e.set_scene(&scene).unwrap();
        let s = layered(96, 72, 9);
        assert!(s.layered.gap_pyramid, "the default");
        let single = RenderSettings { layered: LayeredSettings { gap_pyramid: false, ..s.layered.clone() }, ..s.clone() };
        let g = e.render(&scene.camera, &s, None).unwrap();
        let o = e.render(&scene.camera, &single, None).unwrap();
        let (gs, os) = (g.trace_stats.unwrap(), o.trace_stats.unwrap());
        eprintln!("{name}: texels read {} with the gap split, {} with one range; steps {} / {}", gs.texels_read, os.texels_read, gs.dda_steps, os.dda_steps);
        assert_eq!((gs.exact_hits, gs.depth_hits, gs.misses), (os.exact_hits, os.depth_hits, os.misses), "{name}: different hits");
        assert!(gs.texels_read <= os.texels_read, "{name}: {} texels read with the gap split, {} with one range", gs.texels_read, os.texels_read);
        if name == "thin_posts.toml" {
            assert!(3 * gs.texels_read < 2 * os.texels_read, "thin posts: {} texels read with the gap split, {} with one range", gs.texels_read, os.texels_read);
        }
        assert_eq!(frame_bits(&g), frame_bits(&o), "{name}: the two pyramids' images differ");
    }
    assert_silent(&e);
}

#[test]
fn tile_classes_leave_every_hit_and_mark_as_they_were() {
    // With the secondary stage on, the primary trace runs the screen tiles whose lens rays
    // cannot meet a mirror or glass with a kernel built without that code: a tile classed
    // wrongly would shade a specular hit as diffuse and mark no cluster for it. So the image,
    // the lens rays' counters and every cluster's marked pixels must be those of the full
    // kernel everywhere, here on mirrors, Fresnel water, glass and a lens opened wide, where
    // the tiles' footprints are large; and most of the teapot's tiles are plain.
    let mut e = engine();
    for (name, glass, radius) in [("teapot_mirror.toml", Glass::Refract, None), ("water.toml", Glass::Fresnel, None), ("glass_spheres.toml", Glass::Refract, None), ("teapot_mirror.toml", Glass::Refract, Some(0.25))] {
        let mut scene = bundled(name);
        if let Some(r) = radius {
            scene.camera.aperture = dofray_engine::scene::Aperture::Radius(r);
        }
        e.set_scene(&scene).unwrap();
        let s = RenderSettings { glass, bounces: 1, ..layered(96, 72, 9) };
        assert!(s.layered.tile_classes, "the default");
        let full = RenderSettings { layered: LayeredSettings { tile_classes: false, ..s.layered.clone() }, ..s.clone() };
        let c = e.render(&scene.camera, &s, None).unwrap();
        let f = e.render(&scene.camera, &full, None).unwrap();
        let (cs, fs) = (c.trace_stats.unwrap(), f.trace_stats.unwrap());
        eprintln!("{name} (lens {radius:?}): {} of {} tiles plain", cs.plain_tiles, cs.classified_tiles);
        assert_eq!(cs.classified_tiles, 12 * 9, "{name}: every tile classified");
        assert_eq!((fs.plain_tiles, fs.classified_tiles), (0, 0), "{name}: the full kernel everywhere");
        assert!(cs.plain_tiles < cs.classified_tiles, "{name}: a tile sees the specular surface");
        if name == "teapot_mirror.toml" && radius.is_none() {
            assert!(2 * cs.plain_tiles > cs.classified_tiles, "teapot: only {} of {} tiles plain", cs.plain_tiles, cs.classified_tiles);
        }
        let hits = |t: &TraceStats| (t.exact_hits, t.depth_hits, t.misses);
        assert_eq!(hits(&cs), hits(&fs), "{name}: the lens rays' hits differ");
        let marked = |fr: &Frame| fr.secondary.as_ref().unwrap().stats.marked_pixels.clone();
        assert_eq!(marked(&c), marked(&f), "{name}: different marks");
        assert_eq!(frame_bits(&c), frame_bits(&f), "{name}: the images differ");
    }
    assert_silent(&e);
}

#[test]
fn tiles_walked_pixel_by_pixel_or_without_a_walk_keep_every_hit() {
    // By tile classes the tiles whose lens rays' segments are short walk them pixel by pixel
    // and those whose rays cannot meet a layer (the sky) take the environment without a walk:
    // both the same hits and the same image as the one kernel's pyramid walk everywhere, with
    // every surface diffuse (no specular code to leave out) and with the secondary stage on,
    // here on the teapot (sky above), the thin posts (long segments before a wide aperture)
    // and the dragon, and with the threshold at 0 (no tile pixel by pixel) and very long; and
    // on the teapot with its mirror but the secondary stage off, whose specular tiles' kernel
    // takes the environment in the mirror's direction (no marking to leave out).
    let mut e = engine();
    for (name, all_diffuse, secondary) in [("teapot_mirror.toml", true, true), ("thin_posts.toml", true, true), ("dragon_mirror.toml", false, true), ("teapot_mirror.toml", false, false)] {
        let scene = bundled(name);
        e.set_scene(&scene).unwrap();
        let mut base = RenderSettings { all_diffuse, bounces: 1, ..layered(96, 72, 9) };
        base.secondary.enabled = secondary;
        let one = RenderSettings { layered: LayeredSettings { tile_classes: false, ..base.layered.clone() }, ..base.clone() };
        let o = e.render(&scene.camera, &one, None).unwrap();
        let os = o.trace_stats.unwrap();
        assert_eq!(os.classified_tiles, 0, "{name}: one kernel");
        for cells in [LayeredSettings::default().unit_walk_cells, 0, 65_536] {
            let s = RenderSettings { layered: LayeredSettings { unit_walk_cells: cells, ..base.layered.clone() }, ..base.clone() };
            let c = e.render(&scene.camera, &s, None).unwrap();
            let cs = c.trace_stats.unwrap();
            eprintln!("{name} ({cells} cells): {} tiles, {} pixel by pixel, {} without a walk", cs.classified_tiles, cs.unit_walk_tiles, cs.miss_tiles);
            assert_eq!(cs.classified_tiles, 12 * 9, "{name}: every tile classified");
            if !all_diffuse {
                assert!(cs.plain_tiles < cs.classified_tiles, "{name}: no tile sees the mirror");
            }
            assert!(cs.miss_tiles > 0 || name == "thin_posts.toml", "{name}: no tile of sky");
            assert!(cs.miss_tiles < cs.classified_tiles, "{name}: every tile sky");
            match cells {
                0 => assert_eq!(cs.unit_walk_tiles, 0, "{name}: a tile pixel by pixel at 0"),
                65_536 => assert_eq!(cs.unit_walk_tiles + cs.miss_tiles, cs.classified_tiles, "{name}: a tile over the pyramid"),
                _ => assert!(cs.unit_walk_tiles > 0, "{name}: no tile pixel by pixel"),
            }
            if name == "thin_posts.toml" && cells != 65_536 {
                assert!(cs.unit_walk_tiles + cs.miss_tiles < cs.classified_tiles, "thin posts: no tile over the pyramid");
            }
            assert_eq!((cs.exact_hits, cs.depth_hits, cs.misses), (os.exact_hits, os.depth_hits, os.misses), "{name} ({cells} cells): different hits");
            assert_eq!(frame_bits(&c), frame_bits(&o), "{name} ({cells} cells): the images differ");
        }
    }
    assert_silent(&e);
}

#[test]
fn a_frame_of_more_tiles_than_a_row_of_workgroups_traces_by_tile_classes() {
    // 2200 x 2200 pixels: 75625 screen tiles, so that the list's later entries lie past the
    // 65535 workgroup ids of one dispatch row; the listed dispatches keep within the limit and
    // make the full kernel's image. The layers thin (one, no guard band, the single-range
    // pyramid) to stay within lavapipe's maxStorageBufferRange.
    let mut e = engine();
    let scene = bundled("teapot_mirror.toml");
    e.set_scene(&scene).unwrap();
    let mut s = RenderSettings { bounces: 1, ..layered(2200, 2200, 1) };
    s.layered.layers = 1;
    s.layered.guard_band = 0.0;
    s.layered.gap_pyramid = false;
    let full = RenderSettings { layered: LayeredSettings { tile_classes: false, ..s.layered.clone() }, ..s.clone() };
    let c = e.render(&scene.camera, &s, None).unwrap();
    let f = e.render(&scene.camera, &full, None).unwrap();
    let cs = c.trace_stats.unwrap();
    assert_eq!(cs.classified_tiles, 275 * 275);
    assert!(cs.plain_tiles > 65535 && cs.plain_tiles < cs.classified_tiles, "{} of {} tiles plain", cs.plain_tiles, cs.classified_tiles);
    assert_eq!(frame_bits(&c), frame_bits(&f), "the images differ");
    assert_silent(&e);
}

#[test]
fn lens_sectors_narrow_the_tiles_bounds_without_changing_a_hit() {
    // Each lens sector's bound of a tile (primary/tile_bounds.comp, two to a texel for the
    // trace) holds every depth its rays can meet, so 1, 4 or 16 sectors make the same image
    // here (not everywhere: before the thin posts a shorter segment crosses its pixels at other
    // depth spans, and a few depth-rule hits become exact ones). 40x24 is 5 x 3 tiles: with one
    // sector the last tile's bound is the first half of a texel, and a tile reading another
    // tile's bound, or another half, loses hits.
    let mut e = engine();
    for name in ["teapot_mirror.toml", "sphere_mirror.toml"] {
        let scene = bundled(name);
        e.set_scene(&scene).unwrap();
        let frames: Vec<_> = [1, 4, 16]
            .into_iter()
            .map(|sectors| {
                let s = RenderSettings { all_diffuse: true, layered: LayeredSettings { sectors, ..LayeredSettings::default() }, ..layered(40, 24, 16) };
                e.render(&scene.camera, &s, None).unwrap()
            })
            .collect();
        let hits = |f: &dofray_engine::Frame| {
            let t = f.trace_stats.unwrap();
            (t.exact_hits, t.depth_hits, t.misses)
        };
        assert!(hits(&frames[0]).0 > 0, "{name}: no hit");
        for (f, sectors) in frames.iter().zip([1, 4, 16]).skip(1) {
            assert_eq!(hits(f), hits(&frames[0]), "{name}: {sectors} sectors against 1");
            assert_eq!(frame_bits(f), frame_bits(&frames[0]), "{name}: the image of {sectors} sectors differs from one's");
        }
    }
    assert_silent(&e);
}

#[test]
fn shading_once_per_texel_is_each_rays_shading_under_a_pinhole_and_close_with_a_lens() {
    // A pinhole at pixel centres: every lens ray is the pinhole ray through its pixel's centre,
    // where primary/shade_texels shades the texel with one point: the same shading, to the
    // f16 it is stored in.
    let mut scene = bundled("teapot_mirror.toml").all_diffuse();
    scene.camera.aperture = dofray_engine::scene::Aperture::Radius(0.0);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let s = RenderSettings { pixel_filter: PixelFilter::Center, ..layered(96, 72, 1) };
    let per_ray = e.render(&scene.camera, &s, None).unwrap();
    let mut once = s.clone();
    once.layered.shade_texels = 1;
    let per_texel = e.render(&scene.camera, &once, None).unwrap();
    assert!(per_texel.timings.iter().any(|t| t.name == "primary/shade_texels"));
    assert!(!per_ray.timings.iter().any(|t| t.name == "primary/shade_texels"));
    let close = |a: &[f32; 3], b: &[f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-3 * y.abs().max(1.0));
    let same = per_texel.pixels.iter().zip(&per_ray.pixels).filter(|(a, b)| close(a, b)).count();
    assert!(same as f64 > 0.99 * per_ray.pixels.len() as f64, "{same} of {} pixels shaded per texel equal the per-ray shading", per_ray.pixels.len());
    // A lens, a box filter: the texel's shading averages its pixel where each ray saw its own
    // point; against the reference it loses a little (engine/PERFORMANCE.md, "Shading once per layer texel").
    let scene = bundled("teapot_mirror.toml").all_diffuse();
    let s = layered(96, 72, 9);
    let r = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, bounces: 1, ..s.clone() }, None).unwrap();
    let per_ray = e.render(&scene.camera, &s, None).unwrap();
    let mut once = s.clone();
    once.layered.shade_texels = 2;
    let per_texel = e.render(&scene.camera, &once, None).unwrap();
    let (a, b) = (psnr(&per_ray, &r), psnr(&per_texel, &r));
    eprintln!("teapot made diffuse: per ray {a:.2} dB, per texel (2 x 2) {b:.2} dB against the reference");
    // 27.3 against 32.1 dB measured at this size (at 320x240 and 100 samples, 38.3 against 40.8).
    assert!(b > 26.0 && b > a - 6.0, "per texel {b:.2} dB, per ray {a:.2} dB");
    assert_silent(&e);
}
