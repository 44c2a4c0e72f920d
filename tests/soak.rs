//! Soak (issue 10): the bundled scenes rendered back to back in one engine, a few hundred small
//! frames with changing settings (both tracers, sizes, glass modes, the memory budget, and
//! frames refused by a budget too small), checking after every frame that device memory is back
//! to where it started, that the validation layer stayed silent, and that each frame is bit for
//! bit the frame that configuration gives rendered alone, on a fresh engine.
//! DOFRAY_SOAK_FRAMES sets the number of frames (200 by default, which fits CI).

use dofray_engine::scene::{self, Scene};
use dofray_engine::{Engine, Error, Glass, RenderSettings, Tracer};
use dofray_tests::*;

const SCENES: [&str; 4] = ["teapot_mirror.toml", "water.toml", "dragon_mirror.toml", "sphere_mirror.toml"];

/// Configuration `i` of the cycle: scene, tracer, glass, size.
fn config(i: usize) -> (usize, RenderSettings) {
    let scene = i % SCENES.len();
    let tracer = if (i / 4) % 2 == 0 { Tracer::Reference } else { Tracer::Layered };
    let glass = if (i / 8) % 2 == 0 { Glass::Refract } else { Glass::Fresnel };
    let (width, height) = [(24, 16), (32, 24)][scene % 2];
    let mut s = RenderSettings { width, height, lens_samples: 2, tracer, glass, seed: i as u32 % 3, ..RenderSettings::default() };
    // The secondary stage small enough for a soak on lavapipe.
    s.secondary.clusters.target_clusters = 3;
    s.secondary.image_size = 32;
    (scene, s)
}

const CONFIGS: usize = 16;

fn fresh_frame(scene: &Scene, s: &RenderSettings) -> Vec<u32> {
    let mut e = engine();
    let f = e.render_scene(scene, s).expect("render alone");
    assert_silent(&e);
    frame_bits(&f)
}

#[test]
fn bundled_scenes_back_to_back_keep_memory_images_and_validation_clean() {
    let frames: usize = std::env::var("DOFRAY_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(200);
    let scenes: Vec<Scene> =
        SCENES.iter().map(|n| scene::file::load_scene(&repo_root().join("scenes").join(n)).unwrap()).collect();
    // Each configuration rendered alone, on its own engine: what every soak frame must equal.
    let alone: Vec<Vec<u32>> = (0..CONFIGS)
        .map(|c| {
            let (k, s) = config(c);
            fresh_frame(&scenes[k], &s)
        })
        .collect();
    let mut e: Engine = engine();
    let mut current_scene = usize::MAX;
    // A fixed permutation walk: consecutive frames differ in scene, tracer, size or glass.
    for frame in 0..frames {
        let c = (frame * 5 + frame / CONFIGS) % CONFIGS;
        let (k, s) = config(c);
        if k != current_scene {
            e.set_scene(&scenes[k]).unwrap();
            current_scene = k;
        }
        // The budget changes too: default, a generous explicit one, and (every 10th frame) one
        // too small for the frame, which must fail cleanly and free what it had allocated.
        let start = e.memory_report().current_bytes;
        match frame % 10 {
            3 => e.set_memory_budget(Some(start + (256 << 20))),
            9 => {
                e.set_memory_budget(Some(start + 4096));
                let err = e.render(&scenes[k].camera, &s, None).unwrap_err();
                assert!(matches!(err, Error::Budget { .. }), "frame {frame}: {err}");
                assert_eq!(e.memory_report().current_bytes, start, "frame {frame}: the refused frame left memory behind");
                e.set_memory_budget(None);
            }
            _ => e.set_memory_budget(None),
        }
        let f = e.render(&scenes[k].camera, &s, None).unwrap_or_else(|err| panic!("frame {frame} (config {c}): {err}"));
        assert_eq!(e.memory_report().current_bytes, start, "frame {frame} (config {c}): device memory not back to its starting level");
        assert_eq!(f.nonfinite_samples, 0, "frame {frame}");
        assert!(frame_bits(&f) == alone[c], "frame {frame} (config {c}: {} {:?} {:?} {}x{}) differs from the same frame rendered alone", SCENES[k], s.tracer, s.glass, s.width, s.height);
        let m = e.validation_messages();
        assert!(m.is_empty(), "frame {frame}: validation: {}", m.join("\n"));
    }
}
