//! The secondary stage (reflections and refractions through clustered virtual viewpoints)
//! against the reference tracer on the same lens samples: flat mirrors and a flat refracting
//! interface (with the paper's rule and with Fresnel glass), the culls against an unculled
//! render, the hard cases of issue 4 (no specular pixel, every pixel specular, self-reflection,
//! total internal reflection, with and without Fresnel glass, a reflector seen only by
//! off-centre lens rays), determinism and independence of how the samples are split. Small images, small cluster images: lavapipe is slow. Validation
//! layer on throughout; the PSNR bounds sit about 1.5 dB under what lavapipe measured.

use dofray_engine::scene::Scene;
use dofray_engine::{FresnelReflections, Glass, RenderSettings, SecondarySettings, Tracer};
use dofray_tests::*;

fn settings(w: u32, h: u32, n: u32) -> RenderSettings {
    // The first bounce's stage: later bounces are tests/layered_bounces.rs's. Every cluster
    // imaged (these tests are of the cluster images; at these sizes the default would trace
    // most clusters' few rays against the BVH): `image_ray_ratio` has its own test below.
    let mut s = RenderSettings { width: w, height: h, lens_samples: n, tracer: Tracer::Layered, bounces: 1, ..RenderSettings::default() };
    s.secondary = SecondarySettings { image_size: 128, image_ray_ratio: 0.0, ..SecondarySettings::default() };
    s.secondary.clusters.target_clusters = 6;
    s
}



/// A floor, coloured objects around under the common sky, and a specular object given by the
/// caller.
fn scene_with(specular: &str, camera: &str) -> Scene {
    parse(&format!(
        r#"{SKY}
{camera}
[[object]]
shape = "plane"
size = [8.0, 8.0]
translate = [0.0, -0.01, 0.0]
material = {{ checker = {{ squares = 16, color_a = [0.9, 0.9, 0.9], color_b = [0.1, 0.1, 0.1] }} }}
[[object]]
shape = "sphere"
radius = 0.25
translate = [-0.7, 0.25, 0.4]
material = {{ base_color = [0.8, 0.2, 0.1] }}
[[object]]
shape = "box"
size = [0.4, 0.4, 0.4]
translate = [0.7, 0.2, 0.5]
material = {{ base_color = [0.1, 0.3, 0.8] }}
{specular}
"#
    ))
}

const CAMERA: &str = "[camera]\nposition = [0.0, 1.2, 2.6]\ntarget = [0.0, 0.3, -0.5]\nyfov_degrees = 45.0\naperture_radius = 0.03";

#[test]
fn a_flat_mirror_matches_the_reference() {
    let mirror = r#"[[object]]
shape = "plane"
size = [2.5, 1.5]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.75, -1.0]
material = { kind = "mirror", base_color = [0.95, 0.95, 0.95] }"#;
    let scene = scene_with(mirror, CAMERA);
    let s = settings(64, 48, 9);
    let (l, r) = layered_and_reference(&scene, &s);
    save("secondary_flat_mirror", &l);
    save("secondary_flat_mirror_reference", &r);
    let sec = l.secondary.as_ref().expect("a mirror makes clusters");
    assert!(!sec.clusters.is_empty() && sec.stats.rays > 0);
    let p = psnr(&l, &r);
    eprintln!("flat mirror: PSNR {p:.2} dB, {} clusters, stats {:?}", sec.clusters.len(), sec.stats);
    // Without the secondary stage the mirror shows only the environment: far worse.
    let mut off = s.clone();
    off.secondary.enabled = false;
    let mut e = engine();
    let l_off = e.render_scene(&scene, &off).unwrap();
    assert_silent(&e);
    let p_off = psnr(&l_off, &r);
    eprintln!("flat mirror without the secondary stage: PSNR {p_off:.2} dB");
    assert!(p > 27.5, "PSNR {p:.2} dB");
    assert!(p > p_off + 5.0, "the secondary stage must matter: {p:.2} vs {p_off:.2} dB");
}

/// A water surface over the floor: the flat refracting interface.
const FLAT_WATER: &str = r#"[[object]]
shape = "plane"
size = [8.0, 8.0]
translate = [0.0, 0.15, 0.0]
material = { kind = "glass", ior = 1.33 }"#;

#[test]
fn a_flat_refracting_interface_matches_the_reference() {
    let scene = scene_with(FLAT_WATER, CAMERA);
    let (l, r) = layered_and_reference(&scene, &settings(64, 48, 9));
    save("secondary_flat_water", &l);
    let p = psnr(&l, &r);
    let sec = l.secondary.as_ref().expect("clusters");
    eprintln!("flat water: PSNR {p:.2} dB, {} clusters", sec.clusters.len());
    assert!(p > 33.0, "PSNR {p:.2} dB");
}

#[test]
fn fresnel_glass_sends_both_rays_through_the_clusters() {
    // The same water seen with the Fresnel mode, each ray to its own cluster's image
    // (`FresnelReflections::Images`): every glass pixel gives two records (reflected and
    // refracted; none is totally reflected from above), each classified by its own direction,
    // and the image with both rays matches the reference, which traces both too.
    let scene = scene_with(FLAT_WATER, CAMERA);
    let refract = settings(64, 48, 9);
    let mut fresnel = refract.clone();
    fresnel.glass = Glass::Fresnel;
    fresnel.secondary.fresnel_reflections = FresnelReflections::Images;
    let (l, r) = layered_and_reference(&scene, &fresnel);
    save("secondary_flat_water_fresnel", &l);
    let mut e = engine();
    let plain = e.render_scene(&scene, &refract).unwrap();
    assert_silent(&e);
    let (sec, sec_plain) = (l.secondary.as_ref().expect("clusters"), plain.secondary.as_ref().expect("clusters"));
    assert_eq!(sec.specular_pixels, 2 * sec_plain.specular_pixels, "two records per glass pixel");
    // Reflected and refracted directions leave through different faces: more clusters.
    assert!(sec.clusters.len() > sec_plain.clusters.len(), "{} vs {} clusters", sec.clusters.len(), sec_plain.clusters.len());
    let p = psnr(&l, &r);
    let p_plain = psnr(&plain, &r);
    eprintln!("flat water, Fresnel: PSNR {p:.2} dB ({} clusters); the refract-only frame against it: {p_plain:.2} dB", sec.clusters.len());
    assert!(p > 33.0, "PSNR {p:.2} dB");
    assert!(p > p_plain + 3.0, "the reflected rays must matter: {p:.2} vs {p_plain:.2} dB");
}

#[test]
fn the_culls_remove_only_what_no_secondary_ray_hits() {
    let scene = load("teapot_mirror.toml");
    let s = settings(64, 48, 4);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let culled = e.render(&scene.camera, &s, None).unwrap();
    let mut none = s.clone();
    none.secondary.cull_surface = false;
    none.secondary.cull_normal_cone = false;
    let unculled = e.render(&scene.camera, &none, None).unwrap();
    assert_silent(&e);
    let c = culled.secondary.as_ref().unwrap().culls;
    eprintln!("culls: {c:?}");
    assert!(c.culled_by_surface > 0 && c.culled_by_normal_cone > 0, "a cull removed nothing");
    assert!(c.culled_by_normal_cone < c.triangles && c.culled_by_surface < c.fragments);
    let u = unculled.secondary.as_ref().unwrap().culls;
    assert_eq!((u.culled_by_surface, u.culled_by_normal_cone), (0, 0), "culls off: {u:?}");
    assert!(c.fragments < u.fragments, "cull 3 kept no fragment from the raster: {} against {}", c.fragments, u.fragments);
    let p = psnr(&culled, &unculled);
    eprintln!("culled against unculled: PSNR {p:.2} dB");
    assert!(p > 40.0, "culling changed the image: PSNR {p:.2} dB against the unculled render");
}

fn load(name: &str) -> Scene {
    dofray_engine::scene::file::load_scene(&repo_root().join("scenes").join(name)).unwrap()
}

#[test]
fn a_frame_without_specular_pixels_runs_no_cluster_work() {
    // A mirror out of view: the scene has specular materials, the frame has no specular pixel.
    let behind = r#"[[object]]
shape = "sphere"
radius = 0.3
translate = [0.0, 0.3, 6.0]
material = { kind = "mirror" }"#;
    let scene = scene_with(behind, CAMERA);
    let mut e = engine();
    let f = e.render_scene(&scene, &settings(48, 36, 4)).unwrap();
    assert_silent(&e);
    assert!(f.secondary.is_none(), "no cluster expected");
    assert!(!f.timings.iter().any(|t| t.name == "secondary/trace" || t.name == "secondary/bvh/trace" || t.name.starts_with("secondary/layers")));
}

#[test]
fn hard_cases_stay_finite_and_close_to_the_reference() {
    let cases: [(&str, String, &str, f64); 4] = [
        // Every pixel specular: the camera looks straight at a large mirror.
        (
            "all_specular",
            r#"[[object]]
shape = "plane"
size = [20.0, 20.0]
rotate_degrees = [90.0, 0.0, 0.0]
translate = [0.0, 0.0, -0.5]
material = { kind = "mirror" }"#
                .to_string(),
            "[camera]\nposition = [0.0, 0.5, 1.5]\ntarget = [0.0, 0.5, -0.5]\nyfov_degrees = 40.0\naperture_radius = 0.02",
            29.0,
        ),
        // Self-reflection: the mirror dragon sees itself.
        (
            "self_reflection",
            r#"[[object]]
file = "assets/stanford_dragon_93k.glb"
scale = 1.2
translate = [0.0, 0.42, 0.0]
material = { kind = "mirror" }"#
                .to_string(),
            CAMERA,
            22.5,
        ),
        // Total internal reflection: a glass block seen from the side reflects inside.
        (
            "glass_block",
            r#"[[object]]
shape = "box"
size = [1.0, 0.5, 0.6]
translate = [0.0, 0.25, 0.0]
material = { kind = "glass", ior = 1.5 }"#
                .to_string(),
            CAMERA,
            25.0,
        ),
        // A small mirror out of focus, right at the image edge: off-centre lens rays reach it
        // where the centre of the lens sees the floor.
        (
            "off_centre",
            r#"[[object]]
shape = "sphere"
radius = 0.08
translate = [0.0, 0.9, 1.9]
material = { kind = "mirror" }"#
                .to_string(),
            "[camera]\nposition = [0.0, 1.2, 2.6]\ntarget = [0.0, 0.3, -0.5]\nyfov_degrees = 45.0\naperture_radius = 0.15\nfocus_distance = 3.0",
            27.5,
        ),
    ];
    // The glass block again with Fresnel glass: inside it, both rays of every hit until total
    // internal reflection leaves one.
    let glass_block = cases[2].1.clone();
    let cases = cases.map(|(n, s, c, b)| (n, s, c, b, Glass::Refract));
    let fresnel = [("glass_block_fresnel", glass_block, CAMERA, 25.0, Glass::Fresnel)];
    for (name, specular, camera, bound, glass) in cases.into_iter().chain(fresnel) {
        let scene = scene_with(&specular, camera);
        let (l, r) = layered_and_reference(&scene, &RenderSettings { glass, ..settings(48, 36, 9) });
        save(&format!("secondary_{name}"), &l);
        save(&format!("secondary_{name}_reference"), &r);
        let p = psnr(&l, &r);
        eprintln!("{name}: PSNR {p:.2} dB, clusters {}", l.secondary.as_ref().map_or(0, |s| s.clusters.len()));
        assert!(p > bound, "{name}: PSNR {p:.2} dB below {bound}");
    }
}

#[test]
fn fresnel_reflections_go_with_their_refracted_rays_to_the_bvh() {
    // The default Fresnel mode (`FresnelReflections::Bvh`): a glass pixel's refracted ray's
    // cluster owns both rays, so the classification sees one record a pixel (as the refract-only
    // frame), every cluster is one of refracted rays, each pixel is re-traced by half as many
    // clusters as with an image for each ray, the reflected rays go to the BVH, and the image
    // matches the reference as closely as the images' does.
    let scene = scene_with(FLAT_WATER, CAMERA);
    let refract = settings(64, 48, 9);
    let paired = RenderSettings { glass: Glass::Fresnel, ..refract.clone() };
    assert_eq!(paired.secondary.fresnel_reflections, FresnelReflections::Bvh, "the default");
    let mut images = paired.clone();
    images.secondary.fresnel_reflections = FresnelReflections::Images;
    let (l, r) = layered_and_reference(&scene, &paired);
    let mut e = engine();
    let plain = e.render_scene(&scene, &refract).unwrap();
    let two = e.render_scene(&scene, &images).unwrap();
    assert_silent(&e);
    let [sec, sec_plain, sec_two] = [&l, &plain, &two].map(|f| f.secondary.as_ref().expect("clusters"));
    assert_eq!(sec.specular_pixels, sec_plain.specular_pixels, "one record per glass pixel");
    assert!(sec.clusters.iter().all(|c| c.kinds == dofray_engine::secondary::CLUSTER_REFRACT), "{:?}", sec.clusters.iter().map(|c| c.kinds).collect::<Vec<_>>());
    assert_eq!(sec.stats.rays, sec_two.stats.rays, "both rays of every sample, either way");
    // Every glass sample's reflected ray went to the BVH, with the rays outside their
    // clusters' frustums (no cluster is small enough for the BVH at image_ray_ratio 0).
    assert_eq!(sec.stats.bvh_rays, sec.stats.rays / 2 + sec.stats.outside_frustum, "{:?}", sec.stats);
    assert_eq!(sec_two.stats.bvh_rays, 0);
    let marked: u32 = sec.stats.marked_pixels.iter().sum();
    let marked_two: u32 = sec_two.stats.marked_pixels.iter().sum();
    assert!(2 * marked <= marked_two + marked_two / 10, "re-traces: {marked} paired, {marked_two} with an image for each ray");
    let (p, p_two) = (psnr(&l, &r), psnr(&two, &r));
    eprintln!("flat water, Fresnel: PSNR {p:.2} dB with the reflections on the BVH, {p_two:.2} dB with their images; marked {marked} vs {marked_two}");
    assert!(p > 33.0 && p > p_two - 0.3, "PSNR {p:.2} dB against {p_two:.2}");
    // A batch of a few rays (many batches, the BVH's list filled by the spawn to its share of
    // each), held to that size: the same bits. Grown from that size into the memory the cluster
    // images' builds free (`grow_ray_batches`, the default): fewer batches, the same bits, and
    // no higher a peak than the small batches' (whose peak is a build's).
    let small = RenderSettings { secondary: SecondarySettings { ray_batch: 96, grow_ray_batches: false, ..paired.secondary.clone() }, ..paired.clone() };
    let grown = RenderSettings { secondary: SecondarySettings { grow_ray_batches: true, ..small.secondary.clone() }, ..paired.clone() };
    let b = e.render_scene(&scene, &small).unwrap();
    let bg = e.render_scene(&scene, &grown).unwrap();
    assert_silent(&e);
    assert!(frame_bits(&b) == frame_bits(&l), "the batch size changed the image: {:.2} dB", psnr(&b, &l));
    assert!(frame_bits(&bg) == frame_bits(&l), "grown batches changed the image: {:.2} dB", psnr(&bg, &l));
    let batches = |f: &dofray_engine::Frame| f.timings.iter().find(|t| t.name == "secondary/spawn").map_or(0, |t| t.count);
    assert!(batches(&bg) < batches(&b), "{} grown batches against {} of 96 rays", batches(&bg), batches(&b));
    assert!(bg.memory.peak_bytes <= b.memory.peak_bytes, "grown batches raised the peak: {} against {}", bg.memory.peak_bytes, b.memory.peak_bytes);
    // Every cluster without an image (the BVH's group, whose batches queue both rays of a
    // sample): every ray traced against the BVH, as close to the reference.
    let group = RenderSettings { secondary: SecondarySettings { image_ray_ratio: 1e6, ..paired.secondary.clone() }, ..paired.clone() };
    let g = e.render_scene(&scene, &group).unwrap();
    assert_silent(&e);
    let sec_g = g.secondary.as_ref().expect("clusters");
    assert_eq!((sec_g.stats.rays, sec_g.stats.bvh_rays), (sec.stats.rays, sec.stats.rays), "{:?}", sec_g.stats);
    let p_g = psnr(&g, &r);
    assert!(p_g > p - 0.3, "PSNR {p_g:.2} dB with every ray on the BVH against {p:.2}");
}

#[test]
fn secondary_frames_are_deterministic() {
    let scene = load("sphere_mirror.toml");
    let s = settings(48, 36, 4);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let a = e.render(&scene.camera, &s, None).unwrap();
    let b = e.render(&scene.camera, &s, None).unwrap();
    assert_silent(&e);
    assert_eq!(frame_bits(&a), frame_bits(&b));
}

#[test]
fn secondary_frames_do_not_depend_on_how_the_samples_are_split() {
    // Every lens sample in one dispatch, or 3072 lens rays a submission (the primary trace in
    // bands of one tile row, six samples at a time; the clusters' traces in smaller batches):
    // the same bits. Besides the
    // bookkeeping of the splits, this would catch, at these settings, a driver cutting long
    // invocations short (lavapipe does, silently, when a shader loops very long: see
    // SecondarySettings::nbuffer_levels), which loses the last samples of heavy pixels.
    let scene = load("teapot_mirror.toml");
    let whole = settings(64, 48, 16);
    let split = RenderSettings { rays_per_submission: 64 * 48, ..whole.clone() };
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let a = e.render(&scene.camera, &whole, None).unwrap();
    let b = e.render(&scene.camera, &split, None).unwrap();
    assert_silent(&e);
    let sa = a.secondary.as_ref().expect("clusters");
    let sb = b.secondary.as_ref().expect("clusters");
    assert!(sa.stats.rays > 0);
    assert_eq!(sa.stats.rays, sb.stats.rays, "secondary rays traced");
    assert!(frame_bits(&a) == frame_bits(&b), "the split changed the image: {:.2} dB", psnr(&a, &b));
}

#[test]
fn the_hierarchical_walk_finds_the_unit_walks_hits_on_the_bundled_scenes() {
    // Walking a cluster image over its depth pyramid skips only blocks whose conservative
    // range the ray's depth span misses: the pixels it tests are those of the unit walk where a
    // hit can be, so both find the same hits; within a pixel it tests only the triangles of the
    // texels whose own range (their extent) the span meets, where the unit walk tests every
    // texel's. Each bundled scene with mirrors or glass, at a small size, both ways.
    let mut e = engine();
    for name in ["teapot_mirror.toml", "water.toml", "dragon_mirror.toml", "sphere_mirror.toml"] {
        let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes").join(name)).unwrap();
        e.set_scene(&scene).unwrap();
        let s = settings(96, 72, 4);
        let mut unit = s.clone();
        unit.secondary.hierarchical_walk = false;
        let h = e.render(&scene.camera, &s, None).unwrap();
        let u = e.render(&scene.camera, &unit, None).unwrap();
        let (hs, us) = (&h.secondary.as_ref().unwrap().stats, &u.secondary.as_ref().unwrap().stats);
        eprintln!(
            "{name}: {} rays, {} hits both ways; pixels tested {} hierarchical, {} unit; texels read {}, triangles tested {} hierarchical; PSNR {:.1} dB",
            hs.rays,
            hs.hits,
            hs.pixel_tests,
            us.pixel_tests,
            hs.texels_read,
            hs.triangle_tests,
            psnr(&h, &u)
        );
        assert!(hs.rays > 0, "{name}: no secondary rays");
        assert_eq!((hs.rays, hs.hits, hs.misses), (us.rays, us.hits, us.misses), "{name}: the walks found different hits");
        assert!(hs.pixel_tests < us.pixel_tests, "{name}: the hierarchical walk tested {} pixels, the unit walk {}", hs.pixel_tests, us.pixel_tests);
        if name == "dragon_mirror.toml" {
            // The dragon's pixels hold many small triangles at close depths: most of the texels
            // read are passed over by their extents (without them 0.9 of them are tested).
            assert!(3 * hs.triangle_tests < hs.texels_read, "{name}: {} triangles tested of {} texels read", hs.triangle_tests, hs.texels_read);
        }
        assert_eq!(frame_bits(&h), frame_bits(&u), "{name}: the two walks' images differ");
    }
    assert_silent(&e);
}

#[test]
fn the_specular_pyramid_changes_no_hit_and_skips_the_gap_below_the_surface() {
    // With the specular texels' ranges in a pyramid of their own, a block is skipped where the
    // ray's depth span misses both of its ranges, not only their hull: conservative still, so
    // the same hits and the same image, and fewer pixels tested where the rays leave a water or
    // mirror surface (the gap between it and the floor is no longer one range).
    let mut e = engine();
    // (scene, at most this fraction of the joined pyramid's pixel tests). The water's eyes stand
    // where its refracted rays converge, so that each runs near its own view ray and crosses
    // little of the gap in the image: the split saves a fifth of its tests there (half, with
    // the eyes at the frustum's step back).
    for (name, fraction) in [("water.toml", 0.85), ("teapot_mirror.toml", 0.9)] {
        let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes").join(name)).unwrap();
        e.set_scene(&scene).unwrap();
        let split = settings(96, 72, 4);
        assert!(split.secondary.split_specular, "the default");
        let mut joined = split.clone();
        joined.secondary.split_specular = false;
        let a = e.render(&scene.camera, &split, None).unwrap();
        let b = e.render(&scene.camera, &joined, None).unwrap();
        let (sa, sb) = (&a.secondary.as_ref().unwrap().stats, &b.secondary.as_ref().unwrap().stats);
        eprintln!("{name}: pixels tested {} split, {} joined; walk steps {} / {}", sa.pixel_tests, sb.pixel_tests, sa.walk_steps, sb.walk_steps);
        assert!(sa.rays > 0, "{name}: no secondary rays");
        assert_eq!((sa.rays, sa.hits, sa.misses), (sb.rays, sb.hits, sb.misses), "{name}: different hits");
        assert!((sa.pixel_tests as f64) < fraction * sb.pixel_tests as f64, "{name}: {} pixels tested split, {} joined", sa.pixel_tests, sb.pixel_tests);
        assert_eq!(frame_bits(&a), frame_bits(&b), "{name}: the images differ");
    }
    assert_silent(&e);
}

#[test]
fn more_than_32_clusters_mark_their_pixels_in_two_words() {
    // Up to 32 clusters, a pixel's marks take one word; past that, two (mark_words in
    // glsl/secondary/cluster_trace.glsl). The frame with more than 32 clusters must still send
    // every secondary ray through exactly one cluster: it stays as close to the reference as the
    // frame of a few clusters.
    let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes/teapot_mirror.toml")).unwrap();
    let mut many = settings(96, 72, 9);
    many.secondary.clusters.target_clusters = 48;
    many.secondary.clusters.max_per_face = 5;
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let f = e.render(&scene.camera, &many, None).unwrap();
    let few = e.render(&scene.camera, &settings(96, 72, 9), None).unwrap();
    let reference = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, bounces: 1, ..many.clone() }, None).unwrap();
    assert_silent(&e);
    let clusters = f.secondary.as_ref().unwrap().clusters.len();
    assert!(clusters > 32, "the frame made {clusters} clusters");
    assert_eq!(f.nonfinite_samples, 0);
    let (p_many, p_few) = (psnr(&f, &reference), psnr(&few, &reference));
    eprintln!("{clusters} clusters: {p_many:.2} dB; {} clusters: {p_few:.2} dB", few.secondary.as_ref().unwrap().clusters.len());
    assert!(p_many > p_few - 1.5, "{clusters} clusters: {p_many:.2} dB against the reference, {p_few:.2} dB with few");
    // Every cluster through the BVH in one group: the group's mask takes two words as well,
    // and its batches trace every ray, those of clusters 32 and up too.
    let all_bvh = RenderSettings { secondary: dofray_engine::SecondarySettings { image_ray_ratio: 1e6, ..many.secondary.clone() }, ..many.clone() };
    let g = e.render(&scene.camera, &all_bvh, None).unwrap();
    assert_silent(&e);
    let (sf, sg) = (&f.secondary.as_ref().unwrap().stats, &g.secondary.as_ref().unwrap().stats);
    let high: u32 = sg.marked_pixels[32..].iter().sum();
    assert!(high > 0, "no pixel marked for a cluster past 31");
    assert_eq!((sg.rays, sg.bvh_rays), (sf.rays, sf.rays), "the group's batches missed rays");
}

#[test]
fn every_polyhedron_sends_each_specular_ray_through_one_cluster() {
    // The lens-ray pipelines are specialized to the frame's polyhedron (POLYHEDRON_PIPELINE in
    // glsl/common/clusters.glsl): with each of the three, the marks and the re-traced rays
    // must pick the owners the classification built the clusters by, so every ray the primary
    // trace's specular hits send is traced once, through a cluster whose frustum holds it.
    use dofray_engine::secondary::Polyhedron;
    let scene = load("teapot_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let base = settings(80, 60, 9);
    let reference = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, ..base.clone() }, None).unwrap();
    for poly in [Polyhedron::Dodecahedron, Polyhedron::Hexahedron, Polyhedron::None] {
        let mut s = base.clone();
        s.secondary.clusters.polyhedron = poly;
        let f = e.render(&scene.camera, &s, None).unwrap();
        assert_silent(&e);
        let sec = f.secondary.as_ref().expect("the teapot makes clusters");
        let st = &sec.stats;
        let p = psnr(&f, &reference);
        eprintln!("{poly:?}: {} clusters, {} rays of {} sent, {} outside their frustum, PSNR {p:.2} dB", sec.clusters.len(), st.rays, st.first_bounce_rays, st.outside_frustum);
        assert!(st.rays > 0 && st.rays == st.first_bounce_rays, "{poly:?}: {} rays traced of {} sent", st.rays, st.first_bounce_rays);
        // Every cluster is imaged here: the BVH traces only the rays outside their frustum.
        assert_eq!(st.bvh_rays, st.outside_frustum, "{poly:?}: rays through the BVH past those outside their frustum");
        assert!(st.outside_frustum * 100 < st.rays, "{poly:?}: {} of {} rays outside their cluster's frustum", st.outside_frustum, st.rays);
        assert!(p > 28.0, "{poly:?}: PSNR {p:.2} dB against the reference");
    }
}

#[test]
fn clusters_with_too_few_rays_for_an_image_are_traced_against_the_bvh() {
    // `SecondarySettings::image_ray_ratio`: a cluster whose marked pixels can send fewer rays
    // than the ratio times its image's pixels gets no image, and its rays go through the BVH as
    // the reference tracer's do. Ratio 0 images every cluster, a huge ratio none, and one in
    // between decides cluster by cluster by that rule. The spawn is the same either way (the
    // same rays), and a ray traced exactly cannot take the frame away from the reference.
    let scene = load("teapot_mirror.toml");
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let s = settings(96, 72, 4);
    let with_ratio = |ratio: f32| {
        let mut t = s.clone();
        t.secondary.image_ray_ratio = ratio;
        t
    };
    let reference = e.render(&scene.camera, &RenderSettings { tracer: Tracer::Reference, ..s.clone() }, None).unwrap();
    let imaged = e.render(&scene.camera, &with_ratio(0.0), None).unwrap();
    let traced = e.render(&scene.camera, &with_ratio(1e6), None).unwrap();
    let (si, st) = (imaged.secondary.as_ref().unwrap(), traced.secondary.as_ref().unwrap());
    let marked = &si.stats.marked_pixels;
    let used: Vec<usize> = (0..si.per_cluster.len()).filter(|&c| marked[c] > 0).collect();
    assert!(used.len() >= 2, "the test needs two clusters with rays: {marked:?}");

    assert_eq!(si.stats.bvh_rays, 0);
    for &c in &used {
        assert!(!si.per_cluster[c].bvh && si.per_cluster[c].triangles > 0, "ratio 0: cluster {c} not imaged: {:?}", si.per_cluster[c]);
    }
    assert!(st.stats.rays > 0);
    assert_eq!((st.stats.rays, st.stats.bvh_rays), (si.stats.rays, si.stats.rays), "every ray, and the same rays, through the BVH");
    assert_eq!((st.stats.walk_steps, st.stats.pyramid_reads, st.stats.texels_read), (0, 0, 0), "a cluster image was walked");
    for &c in &used {
        assert!(st.per_cluster[c].bvh && st.per_cluster[c].triangles == 0 && st.per_cluster[c].build_ms == 0.0, "cluster {c} was imaged: {:?}", st.per_cluster[c]);
    }
    assert!(!traced.timings.iter().any(|t| t.name.starts_with("secondary/layers")), "a huge ratio still built cluster images");
    // The clusters without an image are traced together: their marked pixels are listed once.
    let runs = |f: &dofray_engine::Frame, name: &str| f.timings.iter().find(|t| t.name == name).map(|t| t.count).unwrap_or(0);
    assert_eq!(runs(&traced, "secondary/marked_pixels"), 1, "the BVH's clusters listed their pixels apart");
    assert_eq!(runs(&imaged, "secondary/marked_pixels") as usize, used.len());
    let (pi, pt) = (psnr(&imaged, &reference), psnr(&traced, &reference));
    eprintln!("teapot 96x72: PSNR {pi:.2} dB imaged, {pt:.2} dB through the BVH");
    assert!(pt >= pi - 0.05, "the BVH's exact rays moved the frame away from the reference: {pt:.2} against {pi:.2} dB");

    // Between: the clusters of at most the median's marked pixels go through the BVH.
    let size = s.secondary.image_size as f32;
    let mut counts: Vec<u32> = used.iter().map(|&c| marked[c]).collect();
    counts.sort_unstable();
    let median = counts[(counts.len() - 1) / 2];
    assert!(median < *counts.last().unwrap(), "every cluster has as many marked pixels: {counts:?}");
    let ratio = (median as f32 * s.lens_samples as f32 + 0.5) / (size * size);
    let mixed = e.render(&scene.camera, &with_ratio(ratio), None).unwrap();
    let sm = mixed.secondary.as_ref().unwrap();
    let mut bvh_clusters = 0;
    for &c in &used {
        let below = (marked[c] as f32 * s.lens_samples as f32) < ratio * size * size;
        assert_eq!(sm.per_cluster[c].bvh, below, "cluster {c}: {} marked pixels, ratio {ratio}", marked[c]);
        assert_eq!(sm.per_cluster[c].triangles > 0, !below, "cluster {c}: imaged or not: {:?}", sm.per_cluster[c]);
        bvh_clusters += below as usize;
    }
    assert!(bvh_clusters > 0 && bvh_clusters < used.len());
    assert!(sm.stats.bvh_rays > 0 && sm.stats.bvh_rays < sm.stats.rays, "{:?}", sm.stats);
    assert_eq!(sm.stats.rays, si.stats.rays);
    assert_eq!(runs(&mixed, "secondary/marked_pixels") as usize, used.len() - bvh_clusters + 1);
    assert!(sm.bvh_ms > 0.0 && sm.per_cluster.iter().filter(|w| w.bvh).all(|w| w.trace_ms == 0.0));
    assert_silent(&e);
}

#[test]
fn rays_that_meet_no_part_of_their_clusters_frustum_are_traced_against_the_bvh() {
    // A cluster's frustum narrowed to where its rays converge can leave some member's ray
    // outside it (thin walls bend little, so their rays converge far back). Its image cannot
    // hold that ray's hit: the trace lists it and the BVH traces it, counted once as a ray and
    // as a hit or a miss there, none taking the environment unasked. Every cluster is imaged
    // here, so the BVH's rays are exactly those.
    let scene = load("thin_glass.toml");
    let s = settings(160, 120, 16);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let f = e.render(&scene.camera, &s, None).unwrap();
    assert_silent(&e);
    let st = &f.secondary.as_ref().expect("clusters").stats;
    eprintln!("{} rays, {} hits, {} misses, {} outside their frustum, {} against the BVH", st.rays, st.hits, st.misses, st.outside_frustum, st.bvh_rays);
    assert!(st.outside_frustum > 0, "no ray outside its cluster's frustum: the case is not exercised");
    assert_eq!(st.bvh_rays, st.outside_frustum, "the rays outside their frustum are the BVH's");
    assert_eq!(st.rays, st.hits + st.misses, "every ray a hit or a miss");
}
