//! `RenderSettings::lens_sample_range` (issue 12, progressive refinement in `dofray view`): a
//! frame rendered as consecutive ranges of its lens samples ends at the image of one render of
//! them all: the same bits with the reference tracer, within rounding with the layered one (its
//! secondary stage adds each range's rays after that range's primary trace). Validation on.

use dofray_engine::scene::file::load_scene;
use dofray_engine::{RenderSettings, Tracer};
use dofray_tests::*;

fn ranges_against_one_render(tracer: Tracer, cuts: &[u32]) -> f32 {
    let (last, whole) = ranges_and_one_render(tracer, cuts, 1);
    let mut worst = 0.0f32;
    for (p, q) in last.pixels.iter().zip(&whole.pixels) {
        for c in 0..3 {
            worst = worst.max((p[c] - q[c]).abs() / q[c].abs().max(1e-3));
            if tracer == Tracer::Reference {
                assert_eq!(p[c].to_bits(), q[c].to_bits(), "{p:?} against {q:?}");
            }
        }
    }
    worst
}

/// The last range's frame and the one render's, at `bounces`.
fn ranges_and_one_render(tracer: Tracer, cuts: &[u32], bounces: u32) -> (dofray_engine::Frame, dofray_engine::Frame) {
    let scene = load_scene(&repo_root().join("scenes/teapot_mirror.toml")).unwrap();
    let settings = RenderSettings { width: 96, height: 72, lens_samples: 7, tracer, bounces, ..RenderSettings::default() };
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let whole = e.render(&scene.camera, &settings, None).unwrap();
    let mut last = None;
    for w in cuts.windows(2) {
        let s = RenderSettings { lens_sample_range: Some((w[0], w[1])), ..settings.clone() };
        let f = e.render(&scene.camera, &s, None).unwrap();
        if w[1] < settings.lens_samples {
            // The sums so far, not divided: about (samples so far) times the mean.
            let (a, b): (f64, f64) = (f.pixels.iter().map(|p| p[1] as f64).sum(), whole.pixels.iter().map(|p| p[1] as f64).sum());
            let ratio = a / b / w[1] as f64;
            assert!((0.7..1.3).contains(&ratio), "sums after {} samples: {ratio} of the mean times the count", w[1]);
        }
        last = Some(f);
    }
    assert_silent(&e);
    (last.unwrap(), whole)
}

#[test]
fn reference_ranges_add_up_to_the_same_bits() {
    ranges_against_one_render(Tracer::Reference, &[0, 1, 3, 6, 7]);
}

#[test]
fn layered_ranges_add_up_within_rounding() {
    let worst = ranges_against_one_render(Tracer::Layered, &[0, 2, 5, 7]);
    assert!(worst < 1e-5, "largest relative difference {worst}");
}

#[test]
fn layered_ranges_of_several_bounces_differ_from_one_render_by_the_clustering_alone() {
    // A later bounce clusters the rays of its range of samples: another set of rays, other
    // clusters, other hits within the method's error. Only the few pixels whose paths go on
    // past the teapot's first reflection can differ; the first bounce's are the same within
    // rounding.
    let (last, whole) = ranges_and_one_render(Tracer::Layered, &[0, 2, 5, 7], 3);
    let p = psnr(&last, &whole);
    assert!(p > 40.0, "ranges against one render: {p:.2} dB");
    let later: u32 = whole.secondary.as_ref().unwrap().later_bounces.iter().map(|b| b.rays).sum();
    assert!(later > 0, "no ray went past the first bounce: the test would test nothing");
    let changed = last.pixels.iter().zip(&whole.pixels).filter(|(a, b)| (0..3).any(|c| (a[c] - b[c]).abs() > 1e-5 * b[c].abs().max(1e-3))).count();
    assert!(changed as u32 <= later, "{changed} pixels changed, more than the {later} rays of later bounces reach");
}

#[test]
fn a_range_needs_the_sums_it_continues_and_must_lie_within_the_samples() {
    let scene = load_scene(&repo_root().join("scenes/teapot_mirror.toml")).unwrap();
    let settings = RenderSettings { width: 32, height: 24, lens_samples: 4, ..RenderSettings::default() };
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    for bad in [(2, 2), (3, 5), (4, 4)] {
        let s = RenderSettings { lens_sample_range: Some(bad), ..settings.clone() };
        assert!(e.render(&scene.camera, &s, None).is_err(), "{bad:?}");
    }
    // Nothing carried yet (and a different size after a carried one): refused, not garbage.
    let s = RenderSettings { lens_sample_range: Some((1, 2)), ..settings.clone() };
    assert!(e.render(&scene.camera, &s, None).is_err());
    e.render(&scene.camera, &RenderSettings { lens_sample_range: Some((0, 1)), ..settings.clone() }, None).unwrap();
    let other = RenderSettings { width: 16, lens_sample_range: Some((1, 2)), ..settings.clone() };
    assert!(e.render(&scene.camera, &other, None).is_err());
    assert_silent(&e);
}
