//! The secondary stage's classification on a real device, validation layer on: specular pixels
//! of the camera's layer 0, their polyhedron faces (the GLSL against the host mirror, which is
//! itself checked against brute force, exact face boundaries included), k-means inside each face
//! on separable sets, a cluster of one pixel, empty faces, no specular pixels, every pixel
//! specular, bit-for-bit determinism, the virtual viewpoints' frustums, and the hexahedron and
//! plain k-means options.
//!
//! Every classification here is checked for the invariants of `check`: the membership of every
//! pixel is exactly the rule `assign_cluster` (the host mirror, on the read-back records and
//! table), every member lies inside its cluster's frustum and beyond its near plane, the cone
//! and kinds cover the members, and nothing is NaN.

use dofray_engine::primary::trace::{guard_band, layer_view};
use dofray_engine::primary::{LayerSettings, PrimaryLayers};
use dofray_engine::scene::Scene;
use dofray_engine::secondary::classify::{Classifier, SpecularPixel};
use dofray_engine::secondary::{
    self, assign_cluster, polyhedron_face, ClusterHeader, ClusterInfo, ClusterSettings, GpuCluster, Polyhedron, CLUSTER_REFLECT,
    CLUSTER_REFRACT, NO_CLUSTER,
};
use dofray_engine::vk::PassTiming;
use dofray_engine::{Engine, RenderSettings, Tracer};
use dofray_tests::*;
use glam::{vec3, Vec3};

/// One classification, read back.
struct Run {
    header: ClusterHeader,
    clusters: Vec<ClusterInfo>,
    raw: Vec<GpuCluster>,
    /// The table as the GPU holds it, all of it (for bit-for-bit comparisons).
    table: (ClusterHeader, Vec<GpuCluster>),
    /// The records, sorted by pixel.
    pixels: Vec<SpecularPixel>,
    specular: u32,
    total: u32,
    iterations: u32,
    timings: Vec<PassTiming>,
    /// Device bytes held under `secondary.*` names while the classification was alive.
    memory: Vec<(String, u64)>,
    camera: Vec3,
    /// GPU time of the camera's layered image, for comparison.
    layer_timings: Vec<PassTiming>,
}

fn classify_on(e: &mut Engine, scene: &Scene, w: u32, h: u32, cs: &ClusterSettings) -> Run {
    e.set_scene(scene).unwrap();
    let rs = RenderSettings { width: w, height: h, tracer: Tracer::Layered, ..RenderSettings::default() };
    e.prepare_frame_params(&scene.camera, &rs).unwrap();
    let margin = guard_band(&rs.layered, w, h);
    let view = layer_view(&scene.camera, w, h, margin);
    let ls = LayerSettings { layers: rs.layered.layers, subintervals: rs.layered.subintervals, ..LayerSettings::default() };
    let before = e.memory_report().current_bytes;
    let mut gpu = e.gpu();
    let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
    let mut classifier = Classifier::new(gpu.ctx).unwrap();
    let image = primary.build(&mut gpu, &view, &ls).unwrap();
    let layer_timings = image.timings.clone();
    let c = classifier.classify(&mut gpu, &image, margin, w, h, &ClusterSettings { keep_pixels: true, ..cs.clone() }).unwrap();
    let mut pixels = c.read_pixels(&mut gpu).unwrap();
    pixels.sort_by_key(|p| p.pixel);
    let table = c.read_table(&mut gpu).unwrap();
    let memory: Vec<(String, u64)> =
        gpu.memory.report().current_by_name.into_iter().filter(|(n, _)| n.starts_with("secondary.")).collect();
    let run = Run {
        header: c.header,
        clusters: c.clusters.clone(),
        raw: c.raw.clone(),
        table,
        pixels,
        specular: c.specular_pixels,
        total: c.total_pixels,
        iterations: c.iterations,
        timings: c.timings.clone(),
        memory,
        camera: scene.camera.position,
        layer_timings,
    };
    drop(c);
    drop(image);
    drop(classifier);
    drop(primary);
    assert_eq!(e.memory_report().current_bytes, before, "classification and layers free every buffer");
    assert_silent(e);
    check(&run);
    run
}

fn classify(scene: &Scene, w: u32, h: u32, cs: &ClusterSettings) -> Run {
    let mut e = engine();
    classify_on(&mut e, scene, w, h, cs)
}

fn finite(c: &GpuCluster) -> bool {
    [c.eye, c.forward, c.right, c.up, c.center, c.mean_dir].iter().flatten().all(|x| x.is_finite())
}

/// The invariants of every classification.
fn check(r: &Run) {
    assert_eq!(r.total as usize, r.pixels.len());
    assert_eq!(r.pixels.iter().filter(|p| p.valid()).count() as u32, r.specular);
    assert_eq!(r.header, r.table.0, "the table read back later is the one the classification returned");
    assert_eq!(r.raw, r.table.1);
    assert_eq!(r.header.count as usize, r.clusters.len());
    let poly = Polyhedron::from_code(r.header.polyhedron);
    let mut members = vec![0u32; r.clusters.len()];
    let mut kinds = vec![0u32; r.clusters.len()];
    // The members' sums, in double precision: their mean position and direction sum.
    let mut sums = vec![(glam::DVec3::ZERO, glam::DVec3::ZERO); r.clusters.len()];
    for p in r.pixels.iter().filter(|p| p.valid()) {
        let (pos, d) = (p.position(), p.direction());
        assert!(pos.is_finite() && d.is_finite(), "{p:?}");
        assert_eq!(p.face(), polyhedron_face(d, poly), "the GPU's face of {d:?} differs from the host mirror's");
        let c = p.cluster();
        assert_ne!(c, NO_CLUSTER, "a specular pixel without a cluster: {p:?}");
        assert_eq!(c, assign_cluster(pos, d, &r.header, &r.raw), "membership of {p:?} is not the rule assign_cluster");
        let k = &r.clusters[c as usize];
        if poly != Polyhedron::None {
            assert_eq!(k.face, p.face(), "a member of cluster {c} lies in another face");
        }
        members[c as usize] += 1;
        kinds[c as usize] |= p.kind();
        sums[c as usize].0 += pos.as_dvec3();
        sums[c as usize].1 += d.as_dvec3();
        // Inside the frustum, beyond the near plane, inside the cone of directions.
        let (x, y, z) = k.project(pos);
        assert!(x.abs() <= 1.0 + 1e-4 && y.abs() <= 1.0 + 1e-4, "member {pos:?} of cluster {c} projects to ({x}, {y}): outside {k:?}");
        assert!(z >= k.near * (1.0 - 1e-5), "member {pos:?} of cluster {c} at depth {z} is before the near plane {}", k.near);
        let cos = d.normalize().dot(k.forward);
        assert!(cos >= k.cos_max_angle - 1e-5, "member direction {d:?} outside the cone of cluster {c}: cos {cos} < {}", k.cos_max_angle);
    }
    for (i, k) in r.clusters.iter().enumerate() {
        assert!(finite(&r.raw[i]), "cluster {i} is not finite: {:?}", r.raw[i]);
        assert_eq!(k.members, members[i], "cluster {i} counts {} members, {} pixels chose it", k.members, members[i]);
        assert!(k.members > 0, "empty cluster {i} kept");
        assert_eq!(k.kinds, kinds[i], "kinds of cluster {i}");
        assert!((k.forward.length() - 1.0).abs() < 1e-5 && (k.right.length() - 1.0).abs() < 1e-5 && (k.up.length() - 1.0).abs() < 1e-5);
        assert!(k.forward.dot(k.right).abs() < 1e-5 && k.forward.dot(k.up).abs() < 1e-5 && k.right.dot(k.up).abs() < 1e-5);
        assert!((k.forward.cross(k.up) - k.right).length() < 1e-5, "right = forward x up, as the camera's");
        assert!(k.near > 0.0, "cluster {i}: near plane {}", k.near);
        assert!(k.tan_half_fov > 0.0 && k.cos_max_angle <= 1.0 && k.cos_max_angle >= -1.0);
        // The view axis is the members' mean direction through their mean position, from the
        // GPU's fixed-point sums (reduced over subgroups before their atomics): the host's sums
        // of the same members give the same axis to the fixed point's rounding.
        let (p_sum, d_sum) = sums[i];
        let mean = (p_sum / f64::from(members[i])).as_vec3();
        if d_sum.length() > 1e-3 * f64::from(members[i]) {
            let f = d_sum.normalize().as_vec3();
            assert!((k.forward - f).length() < 1e-4, "cluster {i}: forward {} against the members' mean direction {f}", k.forward);
        }
        let q = mean - k.eye;
        let off_axis = (q - q.dot(k.forward) * k.forward).length();
        assert!(off_axis <= 1e-4 * q.length().max(mean.length()).max(1e-3), "cluster {i}: the members' mean {mean} lies {off_axis} off the axis from {} along {}", k.eye, k.forward);
    }
    if r.specular > 0 {
        assert!(!r.clusters.is_empty());
    }
}

fn pixel_xy(p: &SpecularPixel, w: u32) -> (u32, u32) {
    (p.pixel % w, p.pixel / w)
}

// ---------------------------------------------------------------------------------------------
// Faces on the host: the mirror of polyhedron_face against brute force.

fn dot3(n: [f32; 3], d: Vec3) -> f32 {
    n[0] * d.x + n[1] * d.y + n[2] * d.z
}

/// Argmax of n_i . d, ties to the lowest index, by looking at every face.
fn brute_face(d: Vec3, poly: Polyhedron) -> u32 {
    let dots: Vec<f32> = poly.normals().iter().map(|n| dot3(*n, d)).collect();
    let max = dots.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    dots.iter().position(|&k| k == max).unwrap_or(0) as u32
}

#[test]
fn the_face_of_a_direction_is_the_argmax_with_ties_to_the_lowest_index() {
    let mut dirs: Vec<Vec3> = Vec::new();
    // Every integer direction in [-6, 6]^3: axes, diagonals and many exact ties among them.
    for x in -6..=6 {
        for y in -6..=6 {
            for z in -6..=6 {
                let d = vec3(x as f32, y as f32, z as f32);
                if d != Vec3::ZERO {
                    dirs.push(d);
                    dirs.push(d.normalize());
                }
            }
        }
    }
    // Directions on the boundaries: the midpoints of adjacent faces (edges) and the centres of
    // three faces meeting at a vertex, and their negations.
    for poly in [Polyhedron::Dodecahedron, Polyhedron::Hexahedron] {
        let n: Vec<Vec3> = poly.normals().iter().map(|&a| Vec3::from(a)).collect();
        for i in 0..n.len() {
            for j in 0..n.len() {
                dirs.push(n[i] + n[j]);
                dirs.push((n[i] + n[j]).normalize_or_zero());
                for k in 0..n.len() {
                    dirs.push(n[i] + n[j] + n[k]);
                }
            }
        }
    }
    // And a dense sweep of the sphere.
    for i in 0..20_000 {
        let t = (i as f32 + 0.5) / 20_000.0;
        let z = 1.0 - 2.0 * t;
        let phi = i as f32 * 2.399_963;
        let r = (1.0 - z * z).sqrt();
        dirs.push(vec3(r * phi.cos(), r * phi.sin(), z));
    }
    dirs.retain(|d| d.length() > 1e-3);
    let mut ties = [0usize; 2];
    for (pi, poly) in [Polyhedron::Dodecahedron, Polyhedron::Hexahedron].into_iter().enumerate() {
        for &d in &dirs {
            let f = polyhedron_face(d, poly);
            assert_eq!(f, brute_face(d, poly), "{poly:?} face of {d:?}");
            let dots: Vec<f32> = poly.normals().iter().map(|n| dot3(*n, d)).collect();
            let max = dots[f as usize];
            if dots.iter().filter(|&&k| k == max).count() > 1 {
                ties[pi] += 1;
            }
            // Against double precision wherever the margin is clear of rounding.
            let exact: Vec<f64> = poly.normals().iter().map(|n| n.iter().zip(d.to_array()).map(|(a, b)| *a as f64 * b as f64).sum()).collect();
            let best = exact.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let second = exact.iter().cloned().filter(|&k| k < best - 1e-5 * d.length() as f64).fold(f64::NEG_INFINITY, f64::max);
            let winners: Vec<usize> = (0..exact.len()).filter(|&i| exact[i] > second && exact[i] >= best - 1e-5 * d.length() as f64).collect();
            assert!(winners.contains(&(f as usize)), "{poly:?}: {d:?} -> {f}, double precision says {winners:?}");
        }
    }
    assert!(ties[0] > 100 && ties[1] > 100, "exact ties exercised: {ties:?}");
    // The named ties: axes lie on dodecahedron edges, cube diagonals on cube vertices.
    let dodeca = |d: Vec3| polyhedron_face(d, Polyhedron::Dodecahedron);
    assert_eq!([dodeca(Vec3::Z), dodeca(-Vec3::Z), dodeca(Vec3::X), dodeca(-Vec3::X), dodeca(Vec3::Y), dodeca(-Vec3::Y)], [0, 1, 8, 9, 4, 5]);
    let cube = |d: Vec3| polyhedron_face(d, Polyhedron::Hexahedron);
    assert_eq!([cube(vec3(1.0, 1.0, 0.0)), cube(vec3(0.0, 1.0, 1.0)), cube(vec3(-1.0, -1.0, -1.0)), cube(Vec3::ONE)], [0, 2, 1, 0]);
    assert_eq!(polyhedron_face(Vec3::X, Polyhedron::None), 0);
}

#[test]
fn the_host_rule_takes_the_nearest_centre_of_the_face_else_the_nearest_overall() {
    let cluster = |c: Vec3, face: u32| GpuCluster { center: c.extend(1.0).into(), info: [face, 1, 0, 0], ..Default::default() };
    let header = ClusterHeader { count: 3, polyhedron: secondary::POLY_DODECAHEDRON, scene_scale: 1.0, dir_weight: 1.0 };
    let table = [cluster(vec3(0.0, 0.0, 0.0), 0), cluster(vec3(10.0, 0.0, 0.0), 0), cluster(vec3(1.0, 0.0, 0.0), 8)];
    // Face 0 (+z): nearest of clusters 0 and 1, even though cluster 2 (face 8) is nearer.
    assert_eq!(assign_cluster(vec3(0.9, 0.0, 0.0), Vec3::Z, &header, &table), 0);
    assert_eq!(assign_cluster(vec3(6.0, 0.0, 0.0), Vec3::Z, &header, &table), 1);
    // Face 8 (+x): its only cluster.
    assert_eq!(assign_cluster(vec3(9.0, 0.0, 0.0), Vec3::X, &header, &table), 2);
    // Face 4 (+y) has no cluster: the nearest overall; equidistant: the lowest index.
    assert_eq!(assign_cluster(vec3(9.0, 0.0, 0.0), Vec3::Y, &header, &table), 1);
    assert_eq!(assign_cluster(vec3(0.5, 0.0, 0.0), Vec3::Y, &header, &table), 0);
    assert_eq!(assign_cluster(Vec3::ZERO, Vec3::Y, &ClusterHeader { count: 0, ..header }, &table), NO_CLUSTER);
    // POLY_NONE: the joint metric, direction weighted by dir_weight scene_scale^2.
    let mut a = cluster(Vec3::ZERO, 0);
    a.mean_dir = [0.0, 0.0, 1.0, 0.0];
    let mut b = cluster(vec3(0.2, 0.0, 0.0), 0);
    b.mean_dir = [1.0, 0.0, 0.0, 0.0];
    let none = ClusterHeader { count: 2, polyhedron: secondary::POLY_NONE, scene_scale: 1.0, dir_weight: 1.0 };
    assert_eq!(assign_cluster(vec3(0.15, 0.0, 0.0), Vec3::Z, &none, &[a, b]), 0);
    assert_eq!(assign_cluster(vec3(0.15, 0.0, 0.0), Vec3::Z, &ClusterHeader { dir_weight: 0.0, ..none }, &[a, b]), 1);
}

// ---------------------------------------------------------------------------------------------
// Constructed scenes.

/// The tilt about X that turns a +Y-facing plane so that a ray along -Z reflects into the
/// dodecahedron's face 0 normal (0, A, B): the mirror normal is along (0, A, B + 1).
fn face0_tilt_degrees() -> f32 {
    let n = Vec3::from(secondary::DODECA_NORMALS[0]) + Vec3::Z;
    n.z.atan2(n.y).to_degrees()
}

/// Mirror squares of side `size` at x = each of `xs`, 4 m in front of a camera at the origin
/// looking down -Z, tilted so that they reflect into the middle of one dodecahedron face, in
/// front of a diffuse wall.
fn mirror_squares(xs: &[f32], size: f32, fov: f32, kind: &str) -> Scene {
    let mut text = format!("{SKY}\n[camera]\nposition = [0.0, 0.0, 0.0]\ntarget = [0.0, 0.0, -4.0]\nyfov_degrees = {fov}\n");
    text += "[[object]]\nshape = \"box\"\nsize = [20.0, 20.0, 0.1]\ntranslate = [0.0, 0.0, -8.0]\nmaterial = { base_color = [0.5, 0.5, 0.5] }\n";
    for x in xs {
        text += &format!(
            "[[object]]\nshape = \"plane\"\nsize = [{size}, {size}]\nrotate_degrees = [{}, 0.0, 0.0]\ntranslate = [{x}, 0.0, -4.0]\nmaterial = {{ kind = \"{kind}\" }}\n",
            face0_tilt_degrees()
        );
    }
    parse(&text)
}

fn settings_for(target: u32) -> ClusterSettings {
    ClusterSettings { target_clusters: target, ..ClusterSettings::default() }
}

/// For each cluster, the set of squares (by the x of their centre) its members lie on.
fn squares_of_clusters(r: &Run, xs: &[f32], size: f32) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); r.clusters.len()];
    for p in r.pixels.iter().filter(|p| p.valid()) {
        let x = p.position[0];
        let sq = xs.iter().position(|c| (x - c).abs() <= 0.5 * size + 1e-3).expect("a member off every square");
        let v: &mut Vec<usize> = &mut out[p.cluster() as usize];
        if !v.contains(&sq) {
            v.push(sq);
        }
    }
    out
}

#[test]
fn specular_pixels_are_the_mirror_points_of_layer_0_with_their_reflections() {
    let xs = [0.0];
    let scene = mirror_squares(&xs, 1.0, 30.0, "mirror");
    let (w, h) = (48, 36);
    let r = classify(&scene, w, h, &settings_for(20));
    assert!(r.specular > 200, "{} specular pixels", r.specular);
    assert_eq!(r.specular, r.total);
    let n = (Vec3::from(secondary::DODECA_NORMALS[0]) + Vec3::Z).normalize();
    for p in &r.pixels {
        let pos = p.position();
        // On the mirror's plane, on the pinhole ray through the pixel centre.
        assert!((pos - vec3(0.0, 0.0, -4.0)).dot(n).abs() < 1e-4, "{pos:?} off the mirror plane");
        let (x, y) = pixel_xy(p, w);
        let seen = project(&scene.camera, w, h, pos);
        assert!((seen.0 - (x as f32 + 0.5)).abs() < 1e-2 && (seen.1 - (y as f32 + 0.5)).abs() < 1e-2, "{p:?} projects to {seen:?}");
        // The reflection of the view ray.
        let i = (pos - r.camera).normalize();
        let want = i - 2.0 * i.dot(n) * n;
        assert!((p.direction() - want).length() < 1e-4, "direction {:?}, reflection {want:?}", p.direction());
        assert_eq!(p.kind(), CLUSTER_REFLECT);
        assert_eq!(p.face(), 0);
    }
    // Every pixel of the mirror is there: the records are the mirror's pixels in layer 0.
    let ids: std::collections::HashSet<u32> = r.pixels.iter().map(|p| p.pixel).collect();
    assert_eq!(ids.len(), r.pixels.len(), "a pixel recorded twice");
    // One face, 20 clusters wanted: the face's 3 at most.
    assert_eq!(r.clusters.len(), 3);
    eprintln!("timings: {:?}", r.timings);
}

#[test]
fn a_flat_mirrors_eye_stands_where_its_rays_converge() {
    // A flat mirror's reflected pinhole rays all pass, extended back, through the mirrored
    // camera: the cluster's eye stands on its axis where they pass nearest, so that each
    // member's ray runs along the view ray through the member and projects onto a point of the
    // cluster image (within the axis's miss of the mirrored camera), not onto a segment towards
    // its vanishing point: from the frustum's own step back, a member's 4 m ray spanned 0.78 of
    // NDC's unit (about 200 pixels); here about one pixel.
    let scene = mirror_squares(&[0.0], 1.0, 30.0, "mirror");
    let r = classify(&scene, 48, 36, &settings_for(20));
    assert!(r.specular > 200, "{} specular pixels", r.specular);
    let mut worst = 0.0f32;
    for p in r.pixels.iter().filter(|p| p.valid()) {
        let k = &r.clusters[p.cluster() as usize];
        let (pos, d) = (p.position(), p.direction().normalize());
        let (x0, y0, _) = k.project(pos);
        let (x1, y1, _) = k.project(pos + 4.0 * d);
        worst = worst.max((x1 - x0).abs().max((y1 - y0).abs()));
    }
    // A 512-pixel cluster image's pixel is 1/256 of NDC's unit: at most two pixels.
    assert!(worst < 2.0 / 256.0, "a member's 4 m ray spans {} of NDC's unit in its cluster image", worst);
}

#[test]
fn k_means_separates_two_and_three_mirrors_of_one_face() {
    let size = 0.5;
    for xs in [&[-0.9, 0.9][..], &[-1.1, 0.0, 1.1][..]] {
        let scene = mirror_squares(xs, size, 40.0, "mirror");
        let r = classify(&scene, 96, 72, &settings_for(xs.len() as u32));
        assert!(r.pixels.iter().all(|p| p.face() == 0), "the squares reflect into one face");
        let per = squares_of_clusters(&r, xs, size);
        eprintln!("{} squares: {} pixels, clusters over squares {per:?}, {} iterations", xs.len(), r.specular, r.iterations);
        assert_eq!(r.clusters.len(), xs.len(), "one cluster a square");
        let mut seen: Vec<usize> = per.iter().map(|v| {
            assert_eq!(v.len(), 1, "a cluster spans squares {v:?}");
            v[0]
        }).collect();
        seen.sort();
        assert_eq!(seen, (0..xs.len()).collect::<Vec<_>>());
        assert!(r.iterations <= ClusterSettings::default().iterations, "{} iterations", r.iterations);
    }
    // Unequal sizes: a large square and a small one, two clusters.
    let scene = parse(&{
        let mut t = format!("{SKY}\n[camera]\nposition = [0.0, 0.0, 0.0]\ntarget = [0.0, 0.0, -4.0]\nyfov_degrees = 40.0\n");
        for (x, s) in [(-0.6, 0.9), (1.0, 0.3)] {
            t += &format!(
                "[[object]]\nshape = \"plane\"\nsize = [{s}, {s}]\nrotate_degrees = [{}, 0.0, 0.0]\ntranslate = [{x}, 0.0, -4.0]\nmaterial = {{ kind = \"mirror\" }}\n",
                face0_tilt_degrees()
            );
        }
        t
    });
    let r = classify(&scene, 96, 72, &settings_for(2));
    let mut sides: Vec<(bool, u32)> = r.clusters.iter().enumerate().map(|(i, k)| (k.center.x > 0.2, i as u32)).collect();
    sides.sort();
    assert_eq!(r.clusters.len(), 2);
    for p in r.pixels.iter() {
        let right = p.position[0] > 0.2;
        assert_eq!(sides[right as usize].1, p.cluster(), "a pixel of the {} square in the other cluster", if right { "small" } else { "large" });
    }
}

#[test]
fn a_cluster_of_one_pixel() {
    // 33 x 25 pixels: the centre pixel's ray is the camera's axis. A square mirror facing the
    // camera, half a pixel wide, around that ray: exactly one pixel centre falls on it.
    let (w, h, fov, depth) = (33u32, 25u32, 30.0f32, 4.0f32);
    let pixel = 2.0 * depth * (fov.to_radians() * 0.5).tan() / h as f32;
    let text = format!(
        "{SKY}\n[camera]\nposition = [0.0, 0.0, 0.0]\ntarget = [0.0, 0.0, -4.0]\nyfov_degrees = {fov}\n\
         [[object]]\nshape = \"plane\"\nsize = [{s}, {s}]\nrotate_degrees = [90.0, 0.0, 0.0]\ntranslate = [0.0, 0.0, -{depth}]\nmaterial = {{ kind = \"mirror\" }}\n",
        s = 0.5 * pixel
    );
    let r = classify(&parse(&text), w, h, &ClusterSettings::default());
    assert_eq!(r.specular, 1, "{:?}", r.pixels);
    assert_eq!(pixel_xy(&r.pixels[0], w), (w / 2, h / 2));
    assert_eq!(r.clusters.len(), 1);
    let k = &r.clusters[0];
    assert_eq!(k.members, 1);
    assert!((k.center - r.pixels[0].position()).length() < 1e-5, "{k:?}");
    assert!((k.forward - r.pixels[0].direction().normalize()).length() < 1e-5);
    assert!(k.cos_max_angle > 0.99999);
    // No extent: the eye steps back by the floor distance only; the member is straight ahead.
    let (x, y, z) = k.project(r.pixels[0].position());
    assert!(x.abs() < 1e-3 && y.abs() < 1e-3 && z > 0.0 && z < 1e-2, "({x}, {y}, {z})");
}

#[test]
fn faces_without_pixels_get_no_cluster_and_their_directions_go_to_the_nearest() {
    let xs = [-0.9, 0.9];
    let r = classify(&mirror_squares(&xs, 0.5, 40.0, "mirror"), 96, 72, &settings_for(20));
    // All pixels in face 0: its clusters only, 3 of them.
    assert!(r.clusters.iter().all(|k| k.face == 0));
    assert_eq!(r.clusters.len(), 3);
    // A point with a direction of an empty face belongs to its nearest centre overall.
    for p in [vec3(-0.9, 0.0, -4.0), vec3(0.9, 0.0, -4.0), vec3(0.0, 5.0, 0.0)] {
        let c = assign_cluster(p, Vec3::X, &r.header, &r.raw);
        let nearest = (0..r.clusters.len()).min_by(|&a, &b| {
            (r.clusters[a].center - p).length().partial_cmp(&(r.clusters[b].center - p).length()).unwrap()
        });
        assert_eq!(Some(c as usize), nearest);
    }
}

#[test]
fn no_specular_pixels_give_no_clusters_and_no_cluster_work() {
    // A mirror behind the camera, and one seen by no pixel centre of layer 0 (hidden by a wall).
    let text = format!(
        "{SKY}\n[camera]\nposition = [0.0, 0.0, 0.0]\ntarget = [0.0, 0.0, -4.0]\nyfov_degrees = 40.0\n\
         [[object]]\nshape = \"sphere\"\nradius = 0.5\ntranslate = [0.0, 0.0, 3.0]\nmaterial = {{ kind = \"mirror\" }}\n\
         [[object]]\nshape = \"box\"\nsize = [20.0, 20.0, 0.1]\ntranslate = [0.0, 0.0, -4.0]\n\
         [[object]]\nshape = \"sphere\"\nradius = 0.5\ntranslate = [0.0, 0.0, -6.0]\nmaterial = {{ kind = \"glass\" }}\n"
    );
    let r = classify(&parse(&text), 64, 48, &ClusterSettings::default());
    assert_eq!((r.total, r.specular, r.clusters.len(), r.header.count), (0, 0, 0, 0));
    assert_eq!(r.table.0.count, 0, "the table on the GPU says zero clusters");
    let names: Vec<&str> = r.timings.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["secondary/specular_count"], "only the count ran");
    assert!(!r.memory.iter().any(|(n, _)| n == "secondary.specular_pixels"), "{:?}", r.memory);
    // And a scene with no specular material at all.
    let r = classify(&mirror_squares(&[0.0], 1.0, 30.0, "diffuse"), 32, 24, &ClusterSettings::default());
    assert_eq!((r.total, r.clusters.len()), (0, 0));
}

/// Looking straight down at a mirror floor that fills the view: every pixel is specular. The
/// image is odd-sized so that the middle column's rays have x exactly 0: their reflections lie
/// exactly on the boundary of dodecahedron faces 4 and 6 (both (+-A, B, 0)), a tie that must go
/// to face 4 on the GPU as on the host.
fn mirror_floor() -> Scene {
    parse(&format!(
        "{SKY}\n[camera]\nposition = [0.0, 2.0, 0.0]\ntarget = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nyfov_degrees = 60.0\n\
         [[object]]\nshape = \"plane\"\nsize = [16.0, 16.0]\nmaterial = {{ kind = \"mirror\" }}\n"
    ))
}

#[test]
fn every_pixel_specular_and_directions_exactly_on_face_boundaries() {
    let (w, h) = (41, 31);
    let r = classify(&mirror_floor(), w, h, &ClusterSettings::default());
    assert_eq!(r.specular, w * h, "every pixel is specular");
    let on_edge: Vec<&SpecularPixel> = r.pixels.iter().filter(|p| p.direction[0] == 0.0).collect();
    assert!(on_edge.len() >= h as usize, "{} directions with x exactly 0", on_edge.len());
    let dots = |d: Vec3| -> Vec<f32> { secondary::DODECA_NORMALS.iter().map(|n| dot3(*n, d)).collect() };
    let mut ties = 0;
    for p in &on_edge {
        let k = dots(p.direction());
        if k[4] == k[6] && k[4] >= k.iter().cloned().fold(f32::MIN, f32::max) {
            ties += 1;
            assert_eq!(p.face(), 4, "a tie of faces 4 and 6 went to {} on the GPU", p.face());
        }
    }
    assert!(ties >= 5, "only {ties} exact ties of faces 4 and 6");
    eprintln!("every pixel specular: {} clusters, {ties} exact ties, {} iterations", r.clusters.len(), r.iterations);
    // The hexahedron: the tie-free middle of face 2 (+y); POLY_NONE: T clusters at most.
    let r = classify(&mirror_floor(), w, h, &ClusterSettings { polyhedron: Polyhedron::Hexahedron, ..Default::default() });
    assert!(r.pixels.iter().all(|p| p.face() == 2));
    assert_eq!(r.clusters.len(), 3);
}

#[test]
fn refractors_are_classified_by_their_refracted_direction() {
    // A glass square beside a mirror one: the glass's pixels refract (kind REFRACT), through.
    let text = format!(
        "{SKY}\n[camera]\nposition = [0.0, 0.0, 0.0]\ntarget = [0.0, 0.0, -4.0]\nyfov_degrees = 40.0\n\
         [[object]]\nshape = \"plane\"\nsize = [0.8, 0.8]\nrotate_degrees = [80.0, 0.0, 0.0]\ntranslate = [-0.8, 0.0, -4.0]\nmaterial = {{ kind = \"glass\", ior = 1.5 }}\n\
         [[object]]\nshape = \"plane\"\nsize = [0.8, 0.8]\nrotate_degrees = [80.0, 0.0, 0.0]\ntranslate = [0.8, 0.0, -4.0]\nmaterial = {{ kind = \"mirror\" }}\n"
    );
    let r = classify(&parse(&text), 64, 48, &ClusterSettings::default());
    let glass: Vec<&SpecularPixel> = r.pixels.iter().filter(|p| p.position[0] < 0.0).collect();
    let mirror: Vec<&SpecularPixel> = r.pixels.iter().filter(|p| p.position[0] > 0.0).collect();
    assert!(!glass.is_empty() && !mirror.is_empty());
    assert!(glass.iter().all(|p| p.kind() == CLUSTER_REFRACT && p.direction[2] < 0.0), "refracted rays go on away from the camera");
    assert!(mirror.iter().all(|p| p.kind() == CLUSTER_REFLECT && p.direction[2] > 0.0), "reflected rays come back");
    // Their directions differ: no cluster mixes them, and the kinds say so.
    for k in &r.clusters {
        assert!(k.kinds == CLUSTER_REFLECT || k.kinds == CLUSTER_REFRACT, "{k:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Bundled scenes.

#[test]
fn classification_is_deterministic() {
    let scene = bundled("teapot_mirror.toml");
    let mut e = engine();
    let a = classify_on(&mut e, &scene, 96, 72, &ClusterSettings::default());
    let b = classify_on(&mut e, &scene, 96, 72, &ClusterSettings::default());
    let bits = |t: &(ClusterHeader, Vec<GpuCluster>)| {
        let h = &t.0;
        let mut v = vec![h.count, h.polyhedron, h.scene_scale.to_bits(), h.dir_weight.to_bits()];
        for c in &t.1 {
            for a in [c.eye, c.forward, c.right, c.up, c.center, c.mean_dir] {
                v.extend(a.map(f32::to_bits));
            }
            v.extend(c.info);
        }
        v
    };
    let record_bits = |r: &[SpecularPixel]| -> Vec<u32> {
        r.iter().flat_map(|p| [p.position.map(f32::to_bits), p.direction.map(f32::to_bits)].concat().into_iter().chain([p.pixel, p.state])).collect()
    };
    assert!(a.clusters.len() >= 10, "{} clusters on the teapot", a.clusters.len());
    assert_eq!(bits(&a.table), bits(&b.table), "two runs gave different tables");
    assert_eq!(record_bits(&a.pixels), record_bits(&b.pixels), "two runs gave different records");
    eprintln!(
        "teapot 96x72: {} specular pixels, {} clusters (sizes {:?}), {} iterations",
        a.specular,
        a.clusters.len(),
        a.clusters.iter().map(|k| k.members).collect::<Vec<_>>(),
        a.iterations
    );
}

#[test]
fn without_lloyd_iterations_each_face_seeds_its_cluster_at_its_pixels_mean() {
    // One cluster a face and no Lloyd iteration: a cluster's centre is its face's seed, the mean
    // of the face's pixels (classify_init, from the face's count and fixed-point sums, which
    // write_record reduces over subgroups before its atomics) with one coordinate, the axis of
    // the face's widest extent (from its bounds), moved to the pixels' median along it.
    let scene = bundled("teapot_mirror.toml");
    let cs = ClusterSettings { polyhedron: Polyhedron::Dodecahedron, target_clusters: 12, max_per_face: 1, iterations: 0, ..Default::default() };
    let r = classify(&scene, 80, 60, &cs);
    let mut faces = std::collections::BTreeMap::<u32, (u32, glam::DVec3, Vec3, Vec3)>::new();
    for p in r.pixels.iter().filter(|p| p.valid()) {
        let e = faces.entry(p.face()).or_insert((0, glam::DVec3::ZERO, Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)));
        e.0 += 1;
        e.1 += p.position().as_dvec3();
        e.2 = e.2.min(p.position());
        e.3 = e.3.max(p.position());
    }
    assert!(faces.len() >= 3, "{} faces with pixels", faces.len());
    assert_eq!(r.clusters.len(), faces.len(), "one cluster a face with pixels");
    for k in &r.clusters {
        let (n, sum, lo, hi) = faces[&k.face];
        assert_eq!(k.members, n, "face {}: its cluster holds every pixel of the face", k.face);
        let mean = (sum / f64::from(n)).as_vec3();
        let scale = (hi - lo).max_element().max(1e-3);
        let at_mean = (0..3).filter(|&a| (k.center[a] - mean[a]).abs() <= 1e-4 * scale).count();
        assert!(at_mean >= 2, "face {}: centre {} against the pixels' mean {mean} ({n} pixels)", k.face, k.center);
        for a in 0..3 {
            assert!(k.center[a] >= lo[a] - 1e-4 * scale && k.center[a] <= hi[a] + 1e-4 * scale, "face {}: centre {} outside the pixels' bounds {lo} .. {hi}", k.face, k.center);
        }
    }
}

#[test]
fn hexahedron_and_plain_k_means_options_run() {
    let scene = bundled("teapot_mirror.toml");
    let mut e = engine();
    // The paper's Table 1 (6/6, 6/12, 6/20, 12/12 = one cluster a face, 12/20, 12/31), plain
    // k-means (Fig. 2), and no Lloyd iteration at all.
    let variants = [
        (Polyhedron::Hexahedron, 6, 3, 8),
        (Polyhedron::Hexahedron, 12, 3, 8),
        (Polyhedron::Hexahedron, 20, 3, 8),
        (Polyhedron::Dodecahedron, 12, 1, 8),
        (Polyhedron::Dodecahedron, 20, 3, 0),
        (Polyhedron::Dodecahedron, 31, 3, 8),
        (Polyhedron::None, 20, 3, 8),
    ];
    for (poly, target, max_per_face, iterations) in variants {
        let cs = ClusterSettings { polyhedron: poly, target_clusters: target, max_per_face, iterations, ..Default::default() };
        let r = classify_on(&mut e, &scene, 80, 60, &cs);
        let faces: std::collections::BTreeSet<u32> = r.clusters.iter().map(|k| k.face).collect();
        eprintln!("{poly:?}/{target} (at most {max_per_face} a face): {} clusters over faces {faces:?}, {} iterations", r.clusters.len(), r.iterations);
        assert!(!r.clusters.is_empty());
        assert!(r.iterations <= iterations);
        if max_per_face == 1 {
            assert_eq!(faces.len(), r.clusters.len(), "one cluster a face");
        }
        match poly {
            Polyhedron::None => {
                assert!(r.clusters.len() as u32 <= target && r.clusters.len() >= 10);
                assert!(r.header.scene_scale > 0.0);
            }
            _ => assert!(faces.iter().all(|&f| f < poly.faces()) && r.clusters.len() as u32 <= 3 * poly.faces()),
        }
    }
}

/// The paper's settings at 800x600 on the bundled mirror scenes: the classification's GPU time
/// per pass (run with `--ignored --nocapture`; minutes on lavapipe).
#[test]
#[ignore]
fn timings_at_800x600() {
    let mut e = engine();
    for name in ["teapot_mirror.toml", "dragon_mirror.toml"] {
        let scene = bundled(name);
        for round in 0..2 {
            let t0 = std::time::Instant::now();
            let r = classify_on(&mut e, &scene, 800, 600, &ClusterSettings::default());
            let wall = t0.elapsed().as_secs_f64();
            let total: f64 = r.timings.iter().map(|t| t.ms).sum();
            eprintln!(
                "{name} (run {round}): {} specular pixels, {} clusters, {} iterations; GPU {total:.1} ms; layers + classification wall {wall:.2} s",
                r.specular,
                r.clusters.len(),
                r.iterations
            );
            for t in &r.timings {
                eprintln!("  {:<32} {:>8.2} ms  x{}", t.name, t.ms, t.count);
            }
            let layers: f64 = r.layer_timings.iter().map(|t| t.ms).sum();
            eprintln!("  (the camera's layered image: {layers:.1} ms: {:?})", r.layer_timings.iter().map(|t| format!("{} {:.1}", t.name, t.ms)).collect::<Vec<_>>());
            eprintln!("  memory: {:?}", r.memory);
        }
    }
}
