//! What a bench run renders: a [`Suite`] is a list of [`Case`]s, and the presets
//! ([`Suite::quick`], [`Suite::full`]) are the suites `dofray bench --quick` and `--full` run.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Error, Result};
use crate::primary::DepthBounds;
use crate::secondary::Polyhedron;
use crate::settings::{FresnelReflections, Glass, HitTest, LayeredSettings, PixelFilter, RenderSettings, SecondarySettings, Tracer};

/// The bundled scenes, in the order the presets run them (file stems under `scenes/`).
pub const BUNDLED_SCENES: &[&str] = &["teapot_mirror", "water", "dragon_mirror", "sphere_mirror"];

/// One render configuration to time (and, unless it is the reference, to measure against the
/// reference tracer at the same scene, size, lens samples, seed, pixel filter and `all_diffuse`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Case {
    /// Short name of the setting, unique within a scene and lens-sample count, e.g. `reference`,
    /// `layered`, `layered sectors=16`, `layered diffuse`.
    pub label: String,
    /// The scene file (TOML).
    pub scene: PathBuf,
    /// Width of the frame, pixels.
    pub width: u32,
    /// Height of the frame, pixels.
    pub height: u32,
    /// Lens samples per pixel.
    pub lens_samples: u32,
    /// The sampler's seed.
    pub seed: u32,
    /// Which tracer renders it.
    pub tracer: Tracer,
    /// Used when `tracer` is [`Tracer::Layered`]; reported only then.
    pub layered: LayeredSettings,
    /// The secondary stage's settings (layered tracer, scenes with mirrors or glass).
    pub secondary: SecondarySettings,
    /// Mirrors and refractors rendered as diffuse: isolates the primary rays.
    pub all_diffuse: bool,
    /// Refractors' rule; the reference follows it too.
    pub glass: Glass,
    /// Where in its pixel each lens sample lies.
    pub pixel_filter: PixelFilter,
    /// Drawn in the per-pass and triangle-count plots (one such case per tracer and scene keeps
    /// those plots readable); every case is in the tables, files and the time-error plot.
    pub headline: bool,
}

impl Case {
    /// A case of `tracer` at the default settings (seed 0, box filter, refracting glass).
    pub fn new(label: &str, scene: &Path, size: (u32, u32), lens_samples: u32, tracer: Tracer) -> Case {
        Case {
            label: label.to_string(),
            scene: scene.to_path_buf(),
            width: size.0,
            height: size.1,
            lens_samples,
            seed: 0,
            tracer,
            layered: LayeredSettings::default(),
            secondary: SecondarySettings::default(),
            all_diffuse: false,
            glass: Glass::Refract,
            pixel_filter: PixelFilter::Box,
            headline: false,
        }
    }

    /// The scene's name: its file stem.
    pub fn scene_name(&self) -> String {
        scene_name(&self.scene)
    }

    /// The render settings of the case.
    pub fn settings(&self) -> RenderSettings {
        RenderSettings {
            width: self.width,
            height: self.height,
            lens_samples: self.lens_samples,
            tracer: self.tracer,
            seed: self.seed,
            pixel_filter: self.pixel_filter,
            all_diffuse: self.all_diffuse,
            glass: self.glass,
            // The layered tracer's model is one specular bounce: its cases, and the reference
            // they are measured against, keep it, so that their difference is the image-space
            // method's error alone.
            bounces: 1,
            layered: self.layered.clone(),
            secondary: self.secondary.clone(),
            ..RenderSettings::default()
        }
    }

    /// The settings of the reference render this case is measured against.
    pub fn reference_settings(&self) -> RenderSettings {
        RenderSettings { tracer: Tracer::Reference, layered: LayeredSettings::default(), secondary: SecondarySettings::default(), ..self.settings() }
    }
}

pub(crate) fn scene_name(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}

/// A named list of cases.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Suite {
    /// The suite's name (`quick`, `full`, or the caller's).
    pub name: String,
    /// Its cases, in the order they run.
    pub cases: Vec<Case>,
}

/// The label of a layered variant: `layered` plus each setting that differs from the defaults, as
/// `field=value` with the field's serialised name (so that it follows `LayeredSettings` as it grows).
fn layered_label(l: &LayeredSettings, all_diffuse: bool) -> String {
    let mut s = String::from("layered");
    let value = |x: &LayeredSettings| serde_json::to_value(x).expect("LayeredSettings serialises");
    if let (serde_json::Value::Object(mine), serde_json::Value::Object(default)) = (value(l), value(&LayeredSettings::default())) {
        for (k, v) in &mine {
            if default.get(k) != Some(v) {
                let short = match k.as_str() {
                    "narrowing_iterations" => "narrowing",
                    "hit_test" => "hit",
                    other => other,
                };
                let text = match v {
                    serde_json::Value::String(t) => t.clone(),
                    // f32 settings serialise through f64: print them as the f32 they are.
                    serde_json::Value::Number(x) if x.is_f64() => format!("{}", x.as_f64().unwrap_or(0.0) as f32),
                    other => other.to_string(),
                };
                s += &format!(" {short}={text}");
            }
        }
    }
    if all_diffuse {
        s += " diffuse";
    }
    s
}

fn reference_case(scene: &Path, size: (u32, u32), spp: u32, all_diffuse: bool) -> Case {
    let label = if all_diffuse { "reference diffuse" } else { "reference" };
    Case { all_diffuse, ..Case::new(label, scene, size, spp, Tracer::Reference) }
}

fn layered_case(scene: &Path, size: (u32, u32), spp: u32, layered: LayeredSettings, all_diffuse: bool) -> Case {
    let label = layered_label(&layered, all_diffuse);
    Case { layered, all_diffuse, ..Case::new(&label, scene, size, spp, Tracer::Layered) }
}

impl Suite {
    /// `--quick`: 160x120, 16 lens samples; per scene the reference and the whole layered frame
    /// (cluster images of 128x128, 8 clusters; also with every cluster imaged, the paper's
    /// method throughout), and with every surface diffuse (primary rays
    /// alone) both tracers and the layered tracer with 1 and 16 lens sectors, no footprint
    /// narrowing, 2 and 8 layers and the depth hit test. A few minutes on lavapipe with 2 cores.
    pub fn quick(scenes: &[PathBuf]) -> Suite {
        let size = (160, 120);
        let spp = 16;
        let d = LayeredSettings::default();
        let mut cases = Vec::new();
        // Cluster images scaled with the small frame (the paper's 512 is for 800x600), fewer
        // clusters: on lavapipe the per-cluster builds would otherwise take the whole budget.
        let mut quick_secondary = SecondarySettings { image_size: 128, ..SecondarySettings::default() };
        quick_secondary.clusters.target_clusters = 8;
        for s in scenes {
            cases.push(Case { headline: true, ..reference_case(s, size, spp, false) });
            cases.push(Case { headline: true, secondary: quick_secondary.clone(), ..layered_case(s, size, spp, d.clone(), false) });
            // The paper's method throughout: every cluster imaged, however few its rays.
            let every_image = SecondarySettings { image_ray_ratio: 0.0, ..quick_secondary.clone() };
            cases.push(Case { label: "layered image-ray-ratio=0".into(), secondary: every_image, ..layered_case(s, size, spp, d.clone(), false) });
            for v in [
                LayeredSettings { sectors: 1, ..d.clone() },
                LayeredSettings { sectors: 16, ..d.clone() },
                LayeredSettings { narrowing_iterations: 0, ..d.clone() },
                LayeredSettings { layers: 2, ..d.clone() },
                LayeredSettings { layers: 8, ..d.clone() },
                LayeredSettings { hit_test: HitTest::Depth, ..d.clone() },
            ] {
                // The primary-stage variants with every surface diffuse: they vary the primary
                // rays alone, and the secondary stage would only add its own cost to each.
                cases.push(layered_case(s, size, spp, v, true));
            }
            cases.push(reference_case(s, size, spp, true));
            cases.push(layered_case(s, size, spp, d.clone(), true));
        }
        Suite { name: "quick".into(), cases }
    }

    /// `--full`: the paper's settings, 800x600 and 100 lens samples, and sweeps one setting at a
    /// time around the defaults: lens samples 16/36/100 (reference and layered each), sectors
    /// 1/4/16, narrowing iterations 0-4, layers 2/4/8, the depth hit test, and both tracers with
    /// every surface diffuse.
    pub fn full(scenes: &[PathBuf]) -> Suite {
        let size = (800, 600);
        let spp = 100;
        let d = LayeredSettings::default();
        let mut cases = Vec::new();
        for s in scenes {
            for n in [16, 36, 100] {
                cases.push(Case { headline: n == spp, ..reference_case(s, size, n, false) });
                cases.push(Case { headline: n == spp, ..layered_case(s, size, n, d.clone(), false) });
            }
            let mut variants = Vec::new();
            variants.extend([1, 16].map(|sectors| LayeredSettings { sectors, ..d.clone() }));
            variants.extend([0, 1, 2, 4].map(|narrowing_iterations| LayeredSettings { narrowing_iterations, ..d.clone() }));
            variants.extend([2, 8].map(|layers| LayeredSettings { layers, ..d.clone() }));
            variants.push(LayeredSettings { hit_test: HitTest::Depth, ..d.clone() });
            for v in variants {
                debug_assert_ne!(v, d);
                cases.push(layered_case(s, size, spp, v, false));
            }
            cases.push(reference_case(s, size, spp, true));
            cases.push(layered_case(s, size, spp, d.clone(), true));
        }
        Suite { name: "full".into(), cases }
    }

    /// `--preset primary`: issue 3's measurements of the primary stage alone (every surface
    /// diffuse) at 320x240 with 100 lens samples: reference and layered on `scenes` (the bundled
    /// ones, the thin-posts discontinuity scene and the triangle-count scaling scenes), each also
    /// with the camera pyramid's single range (`gap_pyramid=false`), and on the first scene
    /// sweeps of lens samples 16/36/100, sectors 1/4/16, narrowing 0-4, layers 2/4/8 and the
    /// three hit tests.
    pub fn primary(scenes: &[PathBuf]) -> Suite {
        let size = (320, 240);
        let spp = 100;
        let d = LayeredSettings::default();
        let mut cases = Vec::new();
        for (i, s) in scenes.iter().enumerate() {
            cases.push(Case { headline: true, ..reference_case(s, size, spp, true) });
            cases.push(Case { headline: true, ..layered_case(s, size, spp, d.clone(), true) });
            // The camera pyramid's single range against its gap split, in the same run: the
            // same image, the time it saves (most where lens rays pass depth discontinuities).
            cases.push(layered_case(s, size, spp, LayeredSettings { gap_pyramid: false, ..d.clone() }, true));
            if i > 0 {
                continue;
            }
            for n in [16, 36] {
                cases.push(reference_case(s, size, n, true));
                cases.push(layered_case(s, size, n, d.clone(), true));
            }
            let mut variants = Vec::new();
            variants.extend([1, 16].map(|sectors| LayeredSettings { sectors, ..d.clone() }));
            variants.extend([0, 1, 2, 4].map(|narrowing_iterations| LayeredSettings { narrowing_iterations, ..d.clone() }));
            variants.extend([2, 8].map(|layers| LayeredSettings { layers, ..d.clone() }));
            variants.extend([HitTest::Depth, HitTest::Neighbours].map(|hit_test| LayeredSettings { hit_test, ..d.clone() }));
            for v in variants {
                debug_assert_ne!(v, d);
                cases.push(layered_case(s, size, spp, v, true));
            }
        }
        Suite { name: "primary".into(), cases }
    }

    /// `--preset secondary`: issue 4's measurements of the whole frame (reflections and
    /// refractions) at `size` with `spp` lens samples (the paper's 800x600 and 100 by default):
    /// reference and layered on `scenes` (and layered with the primary trace's one kernel,
    /// `tile_classes=false`, and with every cluster imaged, the sweeps' base), and on the first
    /// scene the paper's Table 1
    /// (hexahedron/dodecahedron, 6 to 31 clusters), Fig. 6 (virtual-view fov 60 to 120 degrees,
    /// cluster images 256 to 1024 pixels square), the secondary stage off (Lee et al.'s
    /// environment-only reflections) and the culls off; on scenes with glass, both tracers in the
    /// Fresnel mode as well (the layered tracer with the reflections on the BVH, the default, and
    /// in their own cluster images).
    pub fn secondary(scenes: &[PathBuf], size: (u32, u32), spp: u32) -> Suite {
        // The sweeps are of the cluster images: every cluster imaged (`image_ray_ratio` 0), as
        // in the paper, beside the default frame (whose clusters of few rays go through the BVH).
        let d = SecondarySettings { image_ray_ratio: 0.0, ..SecondarySettings::default() };
        let mut cases = Vec::new();
        let layered = |label: &str, s: &Path, secondary: SecondarySettings, headline: bool| Case {
            secondary,
            headline,
            ..Case::new(label, s, size, spp, Tracer::Layered)
        };
        for (i, s) in scenes.iter().enumerate() {
            cases.push(Case { headline: true, ..reference_case(s, size, spp, false) });
            cases.push(layered("layered", s, SecondarySettings::default(), true));
            // The primary trace with its one full kernel against the tile classes, in the same
            // run: the same image, the time the plain kernel saves.
            let one_kernel = LayeredSettings { tile_classes: false, ..LayeredSettings::default() };
            cases.push(Case { layered: one_kernel.clone(), ..layered(&layered_label(&one_kernel, false), s, SecondarySettings::default(), false) });
            cases.push(layered("layered image-ray-ratio=0", s, d.clone(), false));
            // Skipped by the runner on scenes without glass.
            cases.push(Case { glass: Glass::Fresnel, ..Case::new("reference glass=fresnel", s, size, spp, Tracer::Reference) });
            cases.push(Case { glass: Glass::Fresnel, ..layered("layered glass=fresnel", s, d.clone(), false) });
            // The reflections to their own clusters' images (the paper's rule for both rays)
            // against the default, which sends them to the BVH with their refracted rays.
            let images = SecondarySettings { fresnel_reflections: FresnelReflections::Images, ..d.clone() };
            cases.push(Case { glass: Glass::Fresnel, ..layered("layered glass=fresnel reflections=images", s, images, false) });
            if i > 0 {
                continue;
            }
            for (poly, clusters) in [(Polyhedron::Hexahedron, 6), (Polyhedron::Hexahedron, 12), (Polyhedron::Hexahedron, 20), (Polyhedron::Dodecahedron, 12), (Polyhedron::Dodecahedron, 31)] {
                let mut v = d.clone();
                v.clusters.polyhedron = poly;
                v.clusters.target_clusters = clusters;
                let faces = if poly == Polyhedron::Hexahedron { 6 } else { 12 };
                cases.push(layered(&format!("layered poly={faces}/{clusters}"), s, v, false));
            }
            for fov in [60.0, 100.0, 120.0] {
                let mut v = d.clone();
                v.clusters.fov_degrees = fov;
                cases.push(layered(&format!("layered fov={fov}"), s, v, false));
            }
            for image_size in [256, 1024] {
                cases.push(layered(&format!("layered res={image_size}"), s, SecondarySettings { image_size, ..d.clone() }, false));
            }
            cases.push(layered("layered no-culls", s, SecondarySettings { cull_surface: false, cull_normal_cone: false, ..d.clone() }, false));
            cases.push(layered("layered env-only", s, SecondarySettings { enabled: false, ..d.clone() }, false));
        }
        Suite { name: "secondary".into(), cases }
    }

    /// The frame's memory against its time and error: on each scene, the reference and the
    /// layered frame with the camera's depth pyramid (the default), with N-buffers of all the
    /// levels the image needs (0) and capped at 7, 6, 5 and 4, and the guard band at 0.05
    /// instead of 0.08, the secondary stage on. The report's peak bytes and per-buffer peaks
    /// tell what each setting saves.
    pub fn memory(scenes: &[PathBuf], size: (u32, u32), spp: u32) -> Suite {
        let d = LayeredSettings::default();
        let mut cases = Vec::new();
        for s in scenes {
            cases.push(Case { headline: true, ..reference_case(s, size, spp, false) });
            let nbuffers = LayeredSettings { depth_bounds: DepthBounds::NBuffers, ..d.clone() };
            let mut variants = vec![LayeredSettings { nbuffer_levels: 0, ..nbuffers.clone() }];
            variants.extend([7, 6, 5, 4].map(|nbuffer_levels| LayeredSettings { nbuffer_levels, ..nbuffers.clone() }));
            variants.push(LayeredSettings { guard_band: 0.05, ..d.clone() });
            for v in variants {
                let headline = v == d;
                cases.push(Case { headline, ..layered_case(s, size, spp, v, false) });
            }
        }
        Suite { name: "memory".into(), cases }
    }

    /// Keeps the cases whose scene is named in `names` (file stems, or paths of scene files as
    /// given to the suite). An unknown name is an error that lists the suite's scenes.
    pub fn filter_scenes(&mut self, names: &[String]) -> Result<()> {
        if names.is_empty() {
            return Ok(());
        }
        let known: Vec<String> = self.scenes().iter().map(|p| scene_name(p)).collect();
        for n in names {
            let stem = scene_name(Path::new(n));
            if !known.contains(&stem) {
                return Err(Error::Settings(format!("bench: no scene {n:?} in the {} suite (it has {})", self.name, known.join(", "))));
            }
        }
        let wanted: Vec<String> = names.iter().map(|n| scene_name(Path::new(n))).collect();
        self.cases.retain(|c| wanted.contains(&c.scene_name()));
        Ok(())
    }

    /// Sets every case's image size (for a full sweep at a size a slow device can afford).
    pub fn set_size(&mut self, width: u32, height: u32) {
        for c in &mut self.cases {
            c.width = width;
            c.height = height;
        }
    }

    /// The scene files in order of first appearance.
    pub fn scenes(&self) -> Vec<PathBuf> {
        let mut out: Vec<PathBuf> = Vec::new();
        for c in &self.cases {
            if !out.contains(&c.scene) {
                out.push(c.scene.clone());
            }
        }
        out
    }
}

/// The bundled scene directory: `scenes/` under the working directory when it has the default
/// scene, else the one in the source tree this crate was built from.
pub fn default_scene_dir() -> PathBuf {
    let local = PathBuf::from("scenes");
    if local.join("teapot_mirror.toml").exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes")
}

/// The paths of [`BUNDLED_SCENES`] in `dir`.
pub fn bundled_scenes(dir: &Path) -> Vec<PathBuf> {
    BUNDLED_SCENES.iter().map(|s| dir.join(format!("{s}.toml"))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels_unique(s: &Suite) {
        let mut seen = std::collections::HashSet::new();
        for c in &s.cases {
            assert!(seen.insert((c.scene_name(), c.lens_samples, c.label.clone())), "duplicate case {} {}", c.scene_name(), c.label);
            c.settings().validate().unwrap();
        }
    }

    #[test]
    fn presets_are_valid_and_unique() {
        let scenes = bundled_scenes(Path::new("scenes"));
        let q = Suite::quick(&scenes);
        let f = Suite::full(&scenes);
        labels_unique(&q);
        labels_unique(&f);
        assert_eq!(q.scenes().len(), 4);
        assert!(f.cases.iter().all(|c| c.width == 800 && c.height == 600));
        for spp in [16, 36, 100] {
            assert!(f.cases.iter().any(|c| c.lens_samples == spp && c.tracer == Tracer::Reference));
        }
        for sectors in [1, 4, 16] {
            assert!(f.cases.iter().any(|c| c.tracer == Tracer::Layered && c.layered.sectors == sectors));
        }
        for it in 0..=4 {
            assert!(f.cases.iter().any(|c| c.tracer == Tracer::Layered && c.layered.narrowing_iterations == it));
        }
        for layers in [2, 4, 8] {
            assert!(f.cases.iter().any(|c| c.tracer == Tracer::Layered && c.layered.layers == layers));
        }
    }

    #[test]
    fn filter_by_stem_and_unknown_name() {
        let mut q = Suite::quick(&bundled_scenes(Path::new("scenes")));
        q.filter_scenes(&["water".into(), "scenes/dragon_mirror.toml".into()]).unwrap();
        assert_eq!(q.scenes().iter().map(|p| scene_name(p)).collect::<Vec<_>>(), ["water", "dragon_mirror"]);
        let e = q.filter_scenes(&["nope".into()]).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("water"), "{e}");
    }
}
