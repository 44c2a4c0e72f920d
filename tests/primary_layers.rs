//! The primary stage's building blocks on a real device, validation layer on: the compute
//! rasterizer against a CPU rasterization with the same fixed-point rule (coverage exactly, depth
//! to the bit where the device divides as IEEE does), shared edges and fans covered once, near-plane
//! and guard-band clipping, one huge triangle, bucket peeling of stacked planes and its collision
//! count, and the N-buffers against brute force.

use dofray_engine::primary::nbuffer::{self, NBufferPrecision};
use dofray_engine::primary::peel::{self, EMPTY_TEXEL};
use dofray_engine::primary::{LayerSettings, LayerStats, LayerTexels, PrimaryLayers, RasterParams, RasterView};
use dofray_engine::scene::{Camera, Environment, Material, Scene, Triangle, Vertex};
use dofray_engine::Engine;
use dofray_tests::*;
use glam::{vec3, Vec3};

// ---------------------------------------------------------------------------------------------
// Scenes and a small deterministic random source.

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // splitmix64
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn f32(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
}

fn scene_of(tris: &[[Vec3; 3]]) -> Scene {
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for t in tris {
        let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
        let base = vertices.len() as u32;
        for p in t {
            vertices.push(Vertex { pos_u: [p.x, p.y, p.z, 0.0], normal_v: [n.x, n.y, n.z, 0.0] });
        }
        triangles.push(Triangle { v: [base, base + 1, base + 2], material: 0 });
    }
    Scene {
        vertices,
        triangles,
        materials: vec![Material::diffuse(Vec3::ONE)],
        textures: Vec::new(),
        camera: Camera::look_at(Vec3::ZERO, -Vec3::Z, Vec3::Y, 50f32.to_radians()),
        environment: Environment::Constant(Vec3::ZERO),
        lights: Vec::new(),
        ambient: Vec3::splat(0.2),
    }
}

const W: u32 = 128;
const H: u32 = 96;

/// Looking down -Z from the origin: view space is world space with z negated, exactly.
fn front_view(near: f32) -> RasterView {
    let mut v = RasterView::from_camera(&Camera::look_at(Vec3::ZERO, -Vec3::Z, Vec3::Y, 50f32.to_radians()), W, H);
    v.near = near;
    v
}

/// The world point at view depth `z` that front_view projects to image point (sx, sy) in pixels.
fn unproject(view: &RasterView, sx: f64, sy: f64, z: f64) -> Vec3 {
    let p = view.params();
    let (tx, ty, hw, hh) = (p.right[3] as f64, p.up[3] as f64, p.guard[2] as f64, p.guard[3] as f64);
    let x = (sx - hw) / hw * tx * z;
    let y = (hh - sy) / hh * ty * z;
    vec3(x as f32, y as f32, -z as f32)
}

/// A quad at depth z covering image rectangle [x0, x1] x [y0, y1] (pixels), as two triangles.
fn quad(view: &RasterView, x0: f64, y0: f64, x1: f64, y1: f64, z: f64) -> [[Vec3; 3]; 2] {
    let a = unproject(view, x0, y0, z);
    let b = unproject(view, x1, y0, z);
    let c = unproject(view, x1, y1, z);
    let d = unproject(view, x0, y1, z);
    [[a, b, c], [a, c, d]]
}

// ---------------------------------------------------------------------------------------------
// Running the passes.

struct Output {
    layers: LayerTexels,
    counts: Option<Vec<u32>>,
    range: Option<Vec<Option<[f32; 2]>>>,
    stats: LayerStats,
    /// The scene's triangles in BVH order: triangle id i is geometry[i].
    geometry: Vec<[Vec3; 3]>,
    /// Scene index of each BVH-order triangle.
    order: Vec<u32>,
    memory: Vec<(String, u64)>,
}

fn build_with(engine: &mut Engine, scene: &Scene, view: &RasterView, settings: &LayerSettings) -> Output {
    engine.set_scene(scene).unwrap();
    let mut gpu = engine.gpu();
    let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
    let image = primary.build(&mut gpu, view, settings).unwrap();
    let out = Output {
        layers: image.read_layers(&mut gpu).unwrap(),
        counts: settings.debug_buffers.then(|| image.read_fragment_counts(&mut gpu).unwrap()),
        range: settings.debug_buffers.then(|| image.read_pixel_range(&mut gpu).unwrap()),
        stats: image.stats,
        geometry: gpu.scene.unwrap().geometry.clone(),
        order: gpu.scene.unwrap().bvh.order.clone(),
        memory: image.memory(),
    };
    drop(image);
    drop(primary);
    assert_consistent(&out);
    out
}

/// What holds for every build: each fragment of pass 2 is either behind the kept layers, the
/// survivor of its bucket (a layer texel), or lost in a collision; the layers of a pixel come
/// nearest first, occupied ones before empty ones; pass 1 saw as many fragments as were counted.
fn assert_consistent(out: &Output) {
    let s = out.stats;
    if !s.overflowed() {
        assert_eq!(s.fragments, s.beyond_layers + s.layer_texels + s.collisions, "{s:?}");
    }
    if let Some(c) = &out.counts {
        assert_eq!(c.iter().map(|&n| n as u64).sum::<u64>(), s.fragments as u64);
    }
    let l = &out.layers;
    let mut texels = 0;
    for y in 0..l.height {
        for x in 0..l.width {
            let n = l.count(x, y);
            texels += n;
            for k in 0..l.layers {
                assert_eq!(l.texel(x, y, k) == EMPTY_TEXEL, k >= n, "pixel ({x}, {y}): empty layers must come last");
            }
            for k in 1..n {
                assert!(l.depth(x, y, k - 1).unwrap() < l.depth(x, y, k).unwrap(), "pixel ({x}, {y}): layers out of order");
            }
        }
    }
    assert_eq!(texels, s.layer_texels);
}

fn build(scene: &Scene, view: &RasterView, settings: &LayerSettings) -> Output {
    let mut e = engine();
    let out = build_with(&mut e, scene, view, settings);
    assert_silent(&e);
    out
}

fn counting() -> LayerSettings {
    LayerSettings { debug_buffers: true, ..LayerSettings::default() }
}

// ---------------------------------------------------------------------------------------------
// The CPU rasterizer: the same transform, clipping, snapping, fill rule and interpolation as
// glsl/primary/raster_setup.comp and raster_bins.glsl, in the same f32 operations and order.

#[derive(Clone, Copy, Debug, PartialEq)]
struct Frag {
    depth: f32,
    tri: u32,
}

fn to_view(p: &RasterParams, q: Vec3) -> [f32; 3] {
    let d = [q.x - p.eye[0], q.y - p.eye[1], q.z - p.eye[2]];
    let dot = |b: [f32; 4]| d[0] * b[0] + d[1] * b[1] + d[2] * b[2];
    [dot(p.right), dot(p.up), dot(p.forward)]
}

fn plane_distance(p: &RasterParams, plane: usize, v: [f32; 3]) -> f32 {
    match plane {
        0 => v[2] - p.eye[3],
        1 => p.guard[0] * v[2] + v[0],
        2 => p.guard[0] * v[2] - v[0],
        3 => p.guard[1] * v[2] + v[1],
        _ => p.guard[1] * v[2] - v[1],
    }
}

fn clip_edge(p: &RasterParams, plane: usize, inside: [f32; 3], d_in: f32, outside: [f32; 3], d_out: f32) -> [f32; 3] {
    let t = d_in / (d_in - d_out);
    let mut q = [0.0; 3];
    for k in 0..3 {
        q[k] = inside[k] + (outside[k] - inside[k]) * t;
    }
    if plane == 0 {
        q[2] = p.eye[3];
    }
    q
}

fn snap(p: &RasterParams, v: [f32; 3]) -> [i32; 2] {
    let sx = (v[0] / (v[2] * p.right[3])) * p.guard[2] + p.guard[2];
    let sy = p.guard[3] - (v[1] / (v[2] * p.up[3])) * p.guard[3];
    let lim = (1u32 << 29) as f32;
    [sx, sy].map(|s| (s * 256.0 + 0.5).floor().clamp(-lim, lim) as i32)
}

fn edge(a: [i32; 2], b: [i32; 2]) -> (i64, i64, i64, bool) {
    let (ea, eb) = ((a[1] - b[1]) as i64, (b[0] - a[0]) as i64);
    let c = -(ea * a[0] as i64 + eb * a[1] as i64);
    let (dy, dx) = (b[1] - a[1], b[0] - a[0]);
    (ea, eb, c, dy < 0 || (dy == 0 && dx > 0))
}

fn cpu_raster(view: &RasterView, geometry: &[[Vec3; 3]]) -> Vec<Vec<Frag>> {
    let p = view.params();
    let (w, h) = (view.width as i64, view.height as i64);
    let mut out = vec![Vec::new(); (w * h) as usize];
    for (tri, g) in geometry.iter().enumerate() {
        let mut poly: Vec<[f32; 3]> = g.iter().map(|&q| to_view(&p, q)).collect();
        if poly.iter().flatten().any(|c| !c.is_finite()) {
            continue;
        }
        let masks: Vec<u32> = poly.iter().map(|&v| (0..5).filter(|&k| plane_distance(&p, k, v) < 0.0).fold(0, |m, k| m | 1 << k)).collect();
        let any = masks.iter().fold(0, |a, m| a | m);
        if masks.iter().fold(31, |a, m| a & m) != 0 {
            continue;
        }
        for plane in 0..5 {
            if any & (1 << plane) == 0 {
                continue;
            }
            let mut next = Vec::new();
            for i in 0..poly.len() {
                let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                let (da, db) = (plane_distance(&p, plane, a), plane_distance(&p, plane, b));
                if da >= 0.0 {
                    next.push(a);
                }
                if (da >= 0.0) != (db >= 0.0) {
                    next.push(if da >= 0.0 { clip_edge(&p, plane, a, da, b, db) } else { clip_edge(&p, plane, b, db, a, da) });
                }
            }
            poly = next;
            if poly.len() < 3 {
                break;
            }
        }
        if poly.len() < 3 {
            continue;
        }
        let snapped: Vec<([i32; 2], f32)> = poly.iter().map(|&v| (snap(&p, v), 1.0 / v[2])).collect();
        for i in 2..snapped.len() {
            let (mut v, mut iz) = ([snapped[0].0, snapped[i - 1].0, snapped[i].0], [snapped[0].1, snapped[i - 1].1, snapped[i].1]);
            let (a, b, c, _) = edge(v[0], v[1]);
            let area = c + a * v[2][0] as i64 + b * v[2][1] as i64;
            if area == 0 {
                continue;
            }
            if area < 0 {
                v.swap(1, 2);
                iz.swap(1, 2);
            }
            let edges: Vec<(i64, i64, i64, bool)> = (0..3).map(|i| edge(v[(i + 1) % 3], v[(i + 2) % 3])).collect();
            let lo = [0, 1].map(|k| (((v.iter().map(|q| q[k]).min().unwrap() + 127) >> 8) as i64).max(0));
            let hi = [0, 1].map(|k| ((v.iter().map(|q| q[k]).max().unwrap() - 128) >> 8) as i64);
            let hi = [hi[0].min(w - 1), hi[1].min(h - 1)];
            for py in lo[1]..=hi[1] {
                for px in lo[0]..=hi[0] {
                    let (cx, cy) = (px * 256 + 128, py * 256 + 128);
                    let e: Vec<i64> = edges.iter().map(|&(a, b, c, _)| c + a * cx + b * cy).collect();
                    if !(0..3).all(|i| e[i] > 0 || (e[i] == 0 && edges[i].3)) {
                        continue;
                    }
                    let num = e[0] as f32 * iz[0] + e[1] as f32 * iz[1] + e[2] as f32 * iz[2];
                    let den = (e[0] + e[1] + e[2]) as f32;
                    out[(py * w + px) as usize].push(Frag { depth: den / num, tri: tri as u32 });
                }
            }
        }
    }
    out
}

fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

/// Largest depth difference in ULPs this device may show against the CPU: divisions are within
/// 2.5 ULP in Vulkan, exact on lavapipe (override with DOFRAY_TEST_DEPTH_ULPS).
fn depth_ulps_allowed() -> u32 {
    std::env::var("DOFRAY_TEST_DEPTH_ULPS").ok().and_then(|s| s.parse().ok()).unwrap_or(0)
}

/// Compares the device's coverage, nearest layer and depth range with the CPU rasterization.
/// Returns the largest depth difference seen, in ULPs.
fn assert_matches_cpu(out: &Output, view: &RasterView, name: &str) -> u32 {
    let cpu = cpu_raster(view, &out.geometry);
    let counts = out.counts.as_ref().expect("fragment counts enabled");
    let allowed = depth_ulps_allowed();
    let mut worst = 0;
    for y in 0..view.height {
        for x in 0..view.width {
            let i = (y * view.width + x) as usize;
            let frags = &cpu[i];
            assert_eq!(
                counts[i],
                frags.len() as u32,
                "{name}: pixel ({x}, {y}) has {} fragments on the device, {} on the CPU",
                counts[i],
                frags.len()
            );
            let nearest = frags.iter().min_by_key(|f| ((f.depth.to_bits() as u64) << 32) | f.tri as u64);
            match nearest {
                None => {
                    assert_eq!(out.layers.texel(x, y, 0), EMPTY_TEXEL, "{name}: pixel ({x}, {y}) should be empty");
                    assert!(out.range.as_ref().expect("debug buffers enabled")[i].is_none());
                }
                Some(f) => {
                    let d = out.layers.depth(x, y, 0).unwrap_or_else(|| panic!("{name}: pixel ({x}, {y}) empty on the device"));
                    assert!(d.is_finite() && d > 0.0, "{name}: depth {d} at ({x}, {y})");
                    let u = ulps(d, f.depth);
                    worst = worst.max(u);
                    assert!(u <= allowed, "{name}: depth at ({x}, {y}) is {d} on the device, {} on the CPU ({u} ULP)", f.depth);
                    if u == 0 {
                        assert_eq!(out.layers.triangle(x, y, 0), Some(f.tri), "{name}: triangle at ({x}, {y})");
                    }
                    let far = frags.iter().map(|f| f.depth).fold(0.0f32, f32::max);
                    let r = out.range.as_ref().expect("debug buffers enabled")[i].expect("range of a covered pixel");
                    assert!(
                        ulps(r[0], f.depth) <= allowed && ulps(r[1], far) <= allowed,
                        "{name}: range {r:?} at ({x}, {y}), CPU [{}, {far}]",
                        f.depth
                    );
                }
            }
        }
    }
    worst
}

// ---------------------------------------------------------------------------------------------
// Rasterizer.

#[test]
fn raster_coverage_and_depth_match_the_cpu_rasterization() {
    let view = front_view(0.1);
    let mut rng = Rng(7);
    let mut tris = Vec::new();
    for _ in 0..150 {
        // Random triangles over (and a little beyond) the image, each vertex at its own depth,
        // some thin, some large.
        let c = (rng.range(-10.0, W as f32 + 10.0) as f64, rng.range(-10.0, H as f32 + 10.0) as f64);
        let size = if rng.f32() < 0.2 { 80.0 } else { 16.0 };
        let t: [Vec3; 3] = std::array::from_fn(|_| {
            let z = rng.range(1.0, 20.0) as f64;
            unproject(&view, c.0 + (rng.f32() as f64 - 0.5) * size, c.1 + (rng.f32() as f64 - 0.5) * size, z)
        });
        tris.push(t);
    }
    // A sliver and one edge-on to the view (zero area after snapping): no pixels, no trouble.
    tris.push([unproject(&view, 10.0, 10.0, 3.0), unproject(&view, 90.0, 11.0, 3.0), unproject(&view, 50.0, 10.6, 3.0)]);
    tris.push([vec3(0.0, 0.0, -2.0), vec3(0.0, 1.0, -2.0), vec3(0.0, 0.5, -4.0)]);
    let out = build(&scene_of(&tris), &view, &counting());
    let worst = assert_matches_cpu(&out, &view, "random triangles");
    println!("largest depth difference: {worst} ULP; stats {:?}", out.stats);
    assert!(out.stats.fragments > 10000, "{:?}", out.stats);
    assert!(!out.stats.overflowed());
    // Every layer texel is one of the pixel's fragments, and the pixel keeps as many layers as
    // it has fragments in distinct subintervals: at least one, at most min(K, fragments).
    let cpu = cpu_raster(&view, &out.geometry);
    for y in 0..H {
        for x in 0..W {
            let frags = &cpu[(y * W + x) as usize];
            let n = out.layers.count(x, y);
            assert!(n <= frags.len().min(4) as u32 && (n > 0) != frags.is_empty());
            for k in 0..n {
                let t = out.layers.texel(x, y, k);
                assert!(frags.iter().any(|f| peel::texel(f.depth, f.tri) == t), "layer {k} of ({x}, {y}) is no fragment of the pixel");
            }
        }
    }
    assert_matches_exact_geometry(&out, &view, 8000);
}

/// Triangles smaller than a pixel, each inside one pixel's square, so that its snapped bounds
/// hold at most that pixel's centre: the ones that miss it are dropped before the setup
/// (cull_triangles.comp), the others drawn as before. The records are exactly the triangles that
/// cover their centre, and the fragments those of the CPU rasterization.
#[test]
fn sub_pixel_triangles_that_miss_their_one_centre_get_no_record() {
    let view = front_view(0.1);
    let mut rng = Rng(11);
    let mut tris = Vec::new();
    for i in 0..600u32 {
        let cell = (i * 37) % (W * H);
        let (cx, cy) = ((cell % W) as f64, (cell / W) as f64);
        let z = rng.range(1.0, 20.0) as f64;
        let t: [Vec3; 3] = std::array::from_fn(|_| unproject(&view, cx + rng.range(0.05, 0.95) as f64, cy + rng.range(0.05, 0.95) as f64, z));
        tris.push(t);
    }
    let out = build(&scene_of(&tris), &view, &counting());
    assert_matches_cpu(&out, &view, "sub-pixel triangles");
    let cpu = cpu_raster(&view, &out.geometry);
    let covering: std::collections::BTreeSet<u32> = cpu.iter().flatten().map(|f| f.tri).collect();
    // Some miss their centre and some cover it, or the test shows nothing.
    assert!(covering.len() > 100 && covering.len() < 500, "{} of 600 cover their centre", covering.len());
    assert_eq!(out.stats.records as usize, covering.len(), "{:?}", out.stats);
    assert_eq!(out.stats.fragments as usize, covering.len(), "each covers its one centre");
}

#[test]
fn shared_edges_and_fans_cover_each_pixel_exactly_once() {
    let view = front_view(0.1);
    let mut rng = Rng(11);
    let mut tris = Vec::new();
    // A jittered grid mesh over pixels [8, 72] x [8, 88]: every vertex shared by up to six
    // triangles; a third of the vertices sit exactly on pixel centres, so many centres lie on
    // edges and vertices.
    let (nx, ny) = (8, 10);
    let grid: Vec<Vec<(f64, f64)>> = (0..=ny)
        .map(|j| {
            (0..=nx)
                .map(|i| {
                    let (x, y) = (8.0 + 8.0 * i as f64, 8.0 + 8.0 * j as f64);
                    let inner = i > 0 && i < nx && j > 0 && j < ny;
                    match (inner, rng.next() % 3) {
                        (false, _) | (true, 0) => (x + 0.5, y + 0.5),
                        _ => (x + rng.range(-1.9, 1.9) as f64, y + rng.range(-1.9, 1.9) as f64),
                    }
                })
                .collect()
        })
        .collect();
    for j in 0..ny {
        for i in 0..nx {
            let p = |i: usize, j: usize| unproject(&view, grid[j][i].0, grid[j][i].1, 4.0);
            // Alternate the diagonal so that both directions occur.
            if (i + j) % 2 == 0 {
                tris.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
                tris.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
            } else {
                tris.push([p(i, j), p(i + 1, j), p(i, j + 1)]);
                tris.push([p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)]);
            }
        }
    }
    // A fan of 12 triangles around a vertex on a pixel centre, the rim on pixel centres too,
    // including horizontal and vertical spokes (top and left edges).
    let centre = (100.5, 48.5);
    let rim: Vec<(f64, f64)> =
        [(12, 0), (10, 6), (6, 10), (0, 12), (-6, 10), (-10, 6), (-12, 0), (-10, -6), (-6, -10), (0, -12), (6, -10), (10, -6)]
            .iter()
            .map(|&(dx, dy)| (centre.0 + dx as f64, centre.1 + dy as f64))
            .collect();
    for k in 0..rim.len() {
        let (a, b) = (rim[k], rim[(k + 1) % rim.len()]);
        tris.push([unproject(&view, centre.0, centre.1, 5.0), unproject(&view, a.0, a.1, 5.0), unproject(&view, b.0, b.1, 5.0)]);
    }
    let out = build(&scene_of(&tris), &view, &counting());
    assert_matches_cpu(&out, &view, "grid and fan");
    let counts = out.counts.as_ref().unwrap();
    assert!(counts.iter().all(|&c| c <= 1), "a pixel was covered twice");
    // Every pixel strictly inside the grid's outline and the fan's centre are covered.
    for y in 9..88 {
        for x in 9..72 {
            assert_eq!(counts[(y * W + x) as usize], 1, "grid pixel ({x}, {y}) not covered once");
        }
    }
    assert_eq!(counts[(48 * W + 100) as usize], 1, "the fan's centre pixel is not covered once");
    assert_eq!(out.stats.collisions, 0);
}

#[test]
fn triangles_crossing_the_near_plane_are_clipped() {
    let near = 0.5;
    let view = front_view(near);
    // A floor-like triangle from behind the camera to far ahead, and a wall triangle leaning
    // through the near plane; both cover a good part of the image.
    let tris = vec![
        [vec3(-3.0, -1.0, 2.0), vec3(3.0, -1.0, 2.0), vec3(0.0, -1.0, -30.0)],
        [vec3(-2.0, 2.0, -0.1), vec3(1.5, -1.5, -0.2), vec3(1.0, 1.0, -6.0)],
    ];
    let out = build(&scene_of(&tris), &view, &counting());
    assert_matches_cpu(&out, &view, "near plane");
    assert!(out.stats.clipped_triangles >= 2, "{:?}", out.stats);
    assert_matches_exact_geometry(&out, &view, 3000);
}

/// Coverage and depth against exact (f64) geometry: a pixel is covered where its centre lies
/// inside a triangle's visible part (clipped to the near plane, projected) and holds the nearest
/// such surface; pixels within 1/100 pixel of an outline are not judged.
fn assert_matches_exact_geometry(out: &Output, view: &RasterView, min_checked: u32) {
    let counts = out.counts.as_ref().unwrap();
    let mut checked = 0;
    for y in 0..view.height {
        for x in 0..view.width {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let covers: Vec<(bool, f64, f64, f64)> = out.geometry.iter().filter_map(|g| exact_cover(view, g, px, py)).collect();
            if covers.iter().any(|c| c.1 < 0.01) {
                continue;
            }
            let nearest =
                covers.iter().filter(|c| c.0).map(|c| (c.2, c.3)).fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a });
            let i = (y * view.width + x) as usize;
            if nearest.0.is_finite() {
                let got = out.layers.depth(x, y, 0).unwrap_or_else(|| panic!("({x}, {y}) should be covered"));
                // Snapping moves vertices by up to 1/512 pixel: allow the depth change of a
                // 1/256-pixel shift, plus rounding.
                let (z, slope) = nearest;
                let tol = slope / 256.0 + 1e-5 * z;
                assert!(got >= view.near && (got as f64 - z).abs() <= tol, "({x}, {y}): depth {got}, exact {z} (tolerance {tol})");
            } else {
                assert_eq!(counts[i], 0, "({x}, {y}) is covered but lies outside every visible triangle");
            }
            checked += 1;
        }
    }
    assert!(checked >= min_checked, "only {checked} pixels judged");
}

/// Triangle `g` clipped to the near plane and projected, in f64: (whether pixel point (px, py)
/// is inside, its distance in pixels to the outline, the view depth of the triangle's plane
/// along the point's ray, and that depth's change per pixel of image motion). `None` when
/// nothing of it lies beyond the near plane.
fn exact_cover(view: &RasterView, g: &[Vec3; 3], px: f64, py: f64) -> Option<(bool, f64, f64, f64)> {
    let (f, r, u) = view.basis();
    let v: Vec<[f64; 3]> = g
        .iter()
        .map(|&p| {
            let d = [p.x as f64 - view.eye.x as f64, p.y as f64 - view.eye.y as f64, p.z as f64 - view.eye.z as f64];
            let dot = |b: Vec3| d[0] * b.x as f64 + d[1] * b.y as f64 + d[2] * b.z as f64;
            [dot(r), dot(u), dot(f)]
        })
        .collect();
    let near = view.near as f64;
    let mut poly: Vec<[f64; 3]> = Vec::new();
    for i in 0..3 {
        let (a, b) = (v[i], v[(i + 1) % 3]);
        if a[2] >= near {
            poly.push(a);
        }
        if (a[2] >= near) != (b[2] >= near) {
            let t = (near - a[2]) / (b[2] - a[2]);
            poly.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, near]);
        }
    }
    if poly.len() < 3 {
        return None;
    }
    let (tx, ty) = ((view.tan_half_fovy * view.aspect) as f64, view.tan_half_fovy as f64);
    let (hw, hh) = (view.width as f64 * 0.5, view.height as f64 * 0.5);
    let s: Vec<[f64; 2]> = poly.iter().map(|q| [(q[0] / (q[2] * tx) + 1.0) * hw, (1.0 - q[1] / (q[2] * ty)) * hh]).collect();
    let area: f64 = (0..s.len()).map(|i| s[i][0] * s[(i + 1) % s.len()][1] - s[(i + 1) % s.len()][0] * s[i][1]).sum();
    if area.abs() < 1e-9 {
        return None;
    }
    let mut inside = true;
    let mut margin = f64::INFINITY;
    for i in 0..s.len() {
        let (a, b) = (s[i], s[(i + 1) % s.len()]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        if len < 1e-12 {
            continue;
        }
        let dist = (ex * (py - a[1]) - ey * (px - a[0])) / len * area.signum();
        inside &= dist > 0.0;
        margin = margin.min(dist.abs());
    }
    // Depth of the plane along the ray through the point (view space, forward component 1).
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let (e1, e2) = (sub(v[1], v[0]), sub(v[2], v[0]));
    let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let depth_at = |qx: f64, qy: f64| dot(n, v[0]) / dot(n, [(qx / hw - 1.0) * tx, (1.0 - qy / hh) * ty, 1.0]);
    let depth = depth_at(px, py);
    let slope = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
        .iter()
        .map(|&(dx, dy)| (depth_at(px + dx / 64.0, py + dy / 64.0) - depth).abs() * 64.0)
        .fold(0.0, f64::max);
    Some((inside, margin, depth, slope))
}

#[test]
fn one_huge_triangle_covers_the_screen_once() {
    // Front-facing at depth 5, its vertices nine hundred kilometres out (the scene limit is a thousand): far beyond the guard band.
    let view = front_view(0.1);
    let big = vec![[vec3(-9e5, -9e5, -5.0), vec3(9e5, -9e5, -5.0), vec3(0.0, 9e5, -5.0)]];
    let out = build(&scene_of(&big), &view, &counting());
    assert_matches_cpu(&out, &view, "huge front triangle");
    assert!(out.counts.as_ref().unwrap().iter().all(|&c| c == 1));
    for y in 0..H {
        for x in 0..W {
            let d = out.layers.depth(x, y, 0).unwrap();
            assert!((d - 5.0).abs() < 5e-6, "({x}, {y}): {d}");
        }
    }
    assert_eq!(out.stats.clipped_triangles, 1);
    assert!(out.stats.pairs >= W.div_ceil(16) * H.div_ceil(16), "every bin has the triangle");

    // A ground plane as one triangle from behind the camera to the horizon, seen from 1.5 m up:
    // every pixel below the horizon once, at the depth of the plane.
    let cam = Camera::look_at(vec3(0.0, 1.5, 0.0), vec3(0.0, 1.0, -10.0), Vec3::Y, 50f32.to_radians());
    let mut view = RasterView::from_camera(&cam, W, H);
    view.near = 0.05;
    let ground = vec![[vec3(-1e5, 0.0, 1e5), vec3(1e5, 0.0, 1e5), vec3(0.0, 0.0, -1e5)]];
    let out = build(&scene_of(&ground), &view, &counting());
    assert_matches_cpu(&out, &view, "ground triangle");
    let (forward, right, up) = view.basis();
    let (mut below, mut above) = (0, 0);
    for y in 0..H {
        for x in 0..W {
            let ndc = (2.0 * (x as f32 + 0.5) / W as f32 - 1.0, 1.0 - 2.0 * (y as f32 + 0.5) / H as f32);
            let d = forward + ndc.0 * view.tan_half_fovy * view.aspect * right + ndc.1 * view.tan_half_fovy * up;
            let count = out.counts.as_ref().unwrap()[(y * W + x) as usize];
            assert!(count <= 1);
            if d.y < -0.02 {
                // Depth along the view axis of the hit: d has unit forward component.
                let z = 1.5 / -d.y;
                let got = out.layers.depth(x, y, 0).unwrap_or_else(|| panic!("({x}, {y}) below the horizon is empty"));
                assert!(((got - z) / z).abs() < 1e-3, "({x}, {y}): {got}, plane at {z}");
                below += 1;
            } else if d.y > 0.0005 {
                assert_eq!(count, 0, "({x}, {y}) above the horizon is covered");
                above += 1;
            }
        }
    }
    assert!(below > 1000 && above > 1000, "{below} below, {above} above");
}

// ---------------------------------------------------------------------------------------------
// Bucket peeling.

/// Six screen-covering planes at depths 2 to 7, in a shuffled order.
fn stacked_planes(view: &RasterView, depths: &[f64]) -> Vec<[Vec3; 3]> {
    depths.iter().flat_map(|&z| quad(view, -20.0, -20.0, W as f64 + 20.0, H as f64 + 20.0, z)).collect()
}

#[test]
fn stacked_planes_come_out_as_layers_in_depth_order() {
    let view = front_view(0.1);
    let depths = [5.0, 2.0, 7.0, 3.0, 6.0, 4.0];
    let scene = scene_of(&stacked_planes(&view, &depths));
    let mut e = engine();
    for layers in [4u32, 8] {
        let out = build_with(&mut e, &scene, &view, &LayerSettings { layers, ..counting() });
        let plane_of = |tri: u32| depths[out.order[tri as usize] as usize / 2];
        let pixels = W * H;
        for y in 0..H {
            for x in 0..W {
                assert_eq!(out.counts.as_ref().unwrap()[(y * W + x) as usize], 6);
                for k in 0..layers {
                    let expected = 2.0 + k as f64;
                    if expected > 7.0 {
                        assert_eq!(out.layers.texel(x, y, k), EMPTY_TEXEL, "layer {k} of ({x}, {y}) should be empty");
                        continue;
                    }
                    let d = out.layers.depth(x, y, k).unwrap_or_else(|| panic!("layer {k} of ({x}, {y}) is empty"));
                    assert!(((d as f64 - expected) / expected).abs() < 1e-6, "layer {k} of ({x}, {y}): {d}");
                    assert_eq!(plane_of(out.layers.triangle(x, y, k).unwrap()), expected, "layer {k} of ({x}, {y}) holds the wrong plane");
                }
                let r = out.range.as_ref().expect("debug buffers enabled")[(y * W + x) as usize].unwrap();
                assert!((r[0] - 2.0).abs() < 1e-5 && (r[1] - 7.0).abs() < 1e-5, "range {r:?}");
            }
        }
        let kept = 6.min(layers);
        let s = out.stats;
        assert_eq!(s.collisions, 0, "{s:?}");
        assert_eq!(s.fragments, 6 * pixels);
        assert_eq!(s.layer_texels, kept * pixels);
        assert_eq!(s.covered_pixels, pixels);
        assert_eq!(s.beyond_layers, (6 - kept) * pixels);
        assert_eq!(s.truncated_pixels, if layers < 6 { pixels } else { 0 });
    }
    assert_silent(&e);
}

#[test]
fn collisions_are_counted_where_two_fragments_share_a_subinterval() {
    let view = front_view(0.1);
    // Two planes 10 micrometres apart (about 40 float steps at depth 3, against some 100000 per
    // subinterval) and one far behind.
    let depths = [3.00001, 10.0, 3.0];
    let scene = scene_of(&stacked_planes(&view, &depths));
    let out = build(&scene, &view, &LayerSettings::default());
    let pixels = W * H;
    assert_eq!(out.stats.collisions, pixels, "{:?}", out.stats);
    assert_eq!(out.stats.layer_texels, 2 * pixels);
    for y in 0..H {
        for x in 0..W {
            let d0 = out.layers.depth(x, y, 0).unwrap();
            assert!((d0 - 3.0).abs() < 2e-6, "the nearer of the two planes is kept: {d0}");
            assert!((out.layers.depth(x, y, 1).unwrap() - 10.0).abs() < 1e-5);
            assert_eq!(out.layers.count(x, y), 2);
        }
    }
    // With the planes a millimetre apart they fall in different subintervals.
    let scene = scene_of(&stacked_planes(&view, &[3.05, 10.0, 3.0]));
    let out = build(&scene, &view, &LayerSettings::default());
    assert_eq!(out.stats.collisions, 0, "{:?}", out.stats);
    assert_eq!(out.stats.layer_texels, 3 * pixels);
}

#[test]
fn overflowing_buffers_are_counted_and_grown() {
    let view = front_view(0.1);
    let depths = [2.0, 3.0, 4.0, 5.0];
    let scene = scene_of(&stacked_planes(&view, &depths));
    let small = LayerSettings { record_capacity: Some(3), pair_capacity: Some(20), grow_on_overflow: false, ..counting() };
    let out = build(&scene, &view, &small);
    assert!(out.stats.overflowed(), "{:?}", out.stats);
    assert_eq!(out.stats.records, 8);
    assert_eq!(out.stats.attempts, 1);
    assert!(out.counts.as_ref().unwrap().iter().all(|&c| c <= 3));
    let grown = build(&scene, &view, &LayerSettings { grow_on_overflow: true, ..small });
    assert!(!grown.stats.overflowed(), "{:?}", grown.stats);
    assert!(grown.stats.attempts >= 2);
    assert!(grown.counts.as_ref().unwrap().iter().all(|&c| c == 4));
    assert_eq!(grown.stats.layer_texels, 4 * W * H);
}

#[test]
fn rebuilds_are_identical_and_build_buffers_can_be_released() {
    let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes/sphere_mirror.toml")).unwrap();
    let view = RasterView::from_camera(&scene.camera, 96, 64);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let before = e.memory_report().current_bytes;
    {
        let mut gpu = e.gpu();
        let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
        let mut image = primary.build(&mut gpu, &view, &LayerSettings::default()).unwrap();
        let first = image.read_layers(&mut gpu).unwrap().texels;
        let levels = |image: &dofray_engine::primary::LayerImage, gpu: &mut dofray_engine::primary::Gpu| {
            (0..image.levels).map(|l| image.read_nbuffer_level(gpu, l).unwrap()).collect::<Vec<_>>()
        };
        let first_levels = levels(&image, &mut gpu);
        let stats = image.stats;
        primary.render(&mut gpu, &view, &mut image).unwrap();
        assert_eq!(image.read_layers(&mut gpu).unwrap().texels, first, "a second build differs");
        assert_eq!(image.stats, stats);
        let held: u64 = image.memory().iter().map(|(_, b)| b).sum();
        image.release_build_buffers();
        let kept: u64 = image.memory().iter().map(|(_, b)| b).sum();
        assert!(image.memory().iter().all(|(n, _)| !n.ends_with(".histogram") && !n.ends_with(".records")));
        assert!(kept < held);
        assert!(image.read_pixel_range(&mut gpu).is_err(), "the range was released");
        assert_eq!(levels(&image, &mut gpu), first_levels, "the N-buffers are kept");
        primary.render(&mut gpu, &view, &mut image).unwrap();
        assert_eq!(image.read_layers(&mut gpu).unwrap().texels, first, "a build after releasing differs");
        assert_eq!(levels(&image, &mut gpu), first_levels);
        // A view of another size does not fit the image.
        assert!(primary.render(&mut gpu, &RasterView { width: 95, ..view }, &mut image).is_err());
        drop(image);
        drop(primary);
    }
    assert_eq!(e.memory_report().current_bytes, before, "dropping the image frees every buffer");
    assert_silent(&e);
}

#[test]
fn empty_scenes_and_bad_settings() {
    let view = front_view(0.1);
    let mut e = engine();
    let out = build_with(&mut e, &scene_of(&[]), &view, &LayerSettings::default());
    assert!(out.layers.texels.iter().all(|&t| t == EMPTY_TEXEL));
    assert_eq!(out.stats.covered_pixels, 0);
    assert!(out.memory.iter().any(|(n, b)| n == "primary.layers" && *b == (W * H * 4 * 8) as u64), "{:?}", out.memory);
    let before = e.memory_report().current_bytes;
    {
        let mut gpu = e.gpu();
        let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
        for bad in [
            LayerSettings { layers: 0, ..Default::default() },
            LayerSettings { layers: 17, ..Default::default() },
            LayerSettings { subintervals: 100, ..Default::default() },
            LayerSettings { nbuffer_levels: Some(9), ..Default::default() },
            LayerSettings { record_capacity: Some(0), ..Default::default() },
        ] {
            assert!(matches!(primary.build(&mut gpu, &view, &bad), Err(dofray_engine::Error::Settings(_))), "{bad:?}");
        }
        for bad_view in [
            RasterView { near: 0.0, ..view },
            RasterView { width: 0, ..view },
            RasterView { up: -Vec3::Z, ..view },
            RasterView { eye: Vec3::NAN, ..view },
        ] {
            assert!(matches!(primary.build(&mut gpu, &bad_view, &LayerSettings::default()), Err(dofray_engine::Error::Settings(_))));
        }
        drop(primary);
    }
    assert_eq!(e.memory_report().current_bytes, before, "refused builds must free what they took");
    assert_silent(&e);
}

#[test]
fn bundled_scene_layer_zero_is_what_the_bvh_sees() {
    // The nearest layer of a real scene against the host BVH's pinhole ray through each pixel
    // centre: the same triangle (BVH order) and depth, except at the few pixels whose centres lie
    // within snapping distance of an edge.
    let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes/teapot_mirror.toml")).unwrap();
    let (w, h) = (160, 120);
    let view = RasterView::from_camera(&scene.camera, w, h);
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let mut gpu = e.gpu();
    let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
    let image = primary.build(&mut gpu, &view, &LayerSettings::default()).unwrap();
    let layers = image.read_layers(&mut gpu).unwrap();
    let stats = image.stats;
    println!("{stats:?}\n{:#?}", image.timings);
    drop(image);
    drop(primary);
    let gs = gpu.scene.unwrap();
    let (forward, right, up) = view.basis();
    let (mut same, mut depth_off, mut coverage_off, mut seen) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let ndc = (2.0 * (x as f32 + 0.5) / w as f32 - 1.0, 1.0 - 2.0 * (y as f32 + 0.5) / h as f32);
            let d = forward + ndc.0 * view.tan_half_fovy * view.aspect * right + ndc.1 * view.tan_half_fovy * up;
            let hit = gs.bvh.intersect(&gs.geometry, view.eye, d, 0.0, f32::INFINITY);
            match (hit, layers.depth(x, y, 0)) {
                (Some(hit), Some(z)) => {
                    seen += 1;
                    if layers.triangle(x, y, 0) == Some(hit.tri) {
                        same += 1;
                        // d has a unit component along the view axis: t is the view depth.
                        if ((z - hit.t) / hit.t).abs() > 1e-4 {
                            depth_off += 1;
                        }
                    }
                }
                (None, None) => {}
                _ => coverage_off += 1,
            }
        }
    }
    let pixels = w * h;
    println!("same triangle {same} of {seen} covered, depth off {depth_off}, coverage off {coverage_off} of {pixels}");
    assert!(seen > pixels / 2, "the scene covers only {seen} pixels");
    assert!(same as f32 >= 0.995 * seen as f32, "only {same} of {seen} pixels see the BVH's triangle");
    assert!(depth_off as f32 <= 0.001 * same as f32, "{depth_off} depths differ");
    assert!(coverage_off as f32 <= 0.001 * pixels as f32, "{coverage_off} pixels differ in coverage");
    assert!(!stats.overflowed());
    assert_silent(&e);
}

// ---------------------------------------------------------------------------------------------
// N-buffers.

fn brute_force_levels(width: u32, height: u32, level0: &[[f32; 2]], levels: u32) -> Vec<Vec<[f32; 2]>> {
    (0..levels)
        .map(|i| {
            let side = 1u32 << i;
            let mut out = Vec::with_capacity(level0.len());
            for y in 0..height {
                for x in 0..width {
                    let mut v = [f32::INFINITY, f32::NEG_INFINITY];
                    for yy in y..(y + side).min(height) {
                        for xx in x..(x + side).min(width) {
                            let t = level0[(yy * width + xx) as usize];
                            v = [v[0].min(t[0]), v[1].max(t[1])];
                        }
                    }
                    out.push(v);
                }
            }
            out
        })
        .collect()
}

/// The f16 of the N-buffer: the largest half not above `x` (min) or smallest not below (max).
/// Positive inputs only, found by bisection over the ordered positive halves.
fn half_outward(x: f32, up: bool) -> f32 {
    if x.is_infinite() {
        return x;
    }
    // Largest h in [0, 0x7c00] with half(h) <= x.
    let (mut lo, mut hi) = (0u16, 0x7c00u16);
    while lo < hi {
        let mid = lo + (hi - lo).div_ceil(2);
        if nbuffer::half_to_f32(mid) <= x {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    let down = nbuffer::half_to_f32(lo);
    if up && down < x {
        nbuffer::half_to_f32(lo + 1)
    } else {
        down
    }
}

#[test]
fn nbuffer_levels_equal_brute_force_min_max() {
    let e = engine();
    let mut rng = Rng(3);
    for &(width, height, layers) in &[(37u32, 23u32, 4u32), (128, 96, 4), (64, 9, 8)] {
        // Random layers: each pixel keeps 0 to `layers` surfaces, nearest first, a tenth of the
        // pixels empty, depths spread over four decades (some above f16's range).
        let mut texels = Vec::new();
        let mut level0 = Vec::new();
        for _ in 0..width * height {
            let n = if rng.f32() < 0.1 { 0 } else { 1 + (rng.next() % layers as u64) as u32 };
            let mut d: Vec<f32> = (0..n).map(|_| 10f32.powf(rng.range(-1.0, 5.0))).collect();
            d.sort_by(f32::total_cmp);
            for k in 0..layers {
                texels.push(d.get(k as usize).map_or(EMPTY_TEXEL, |&z| peel::texel(z, k)));
            }
            level0.push(if d.is_empty() { [f32::INFINITY, f32::NEG_INFINITY] } else { [d[0], *d.last().unwrap()] });
        }
        for precision in [NBufferPrecision::F32, NBufferPrecision::F16] {
            let settings = LayerSettings { layers, nbuffer_precision: precision, ..Default::default() };
            let mut gpu = e.gpu();
            let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
            let mut image = dofray_engine::primary::LayerImage::new(&mut gpu, "test", width, height, &settings, 0).unwrap();
            image.upload_layers(&mut gpu, &texels).unwrap();
            primary.build_nbuffers(&mut gpu, &mut image).unwrap();
            assert_eq!(image.levels, nbuffer::full_levels(width, height));
            let got: Vec<Vec<[f32; 2]>> = (0..image.levels).map(|l| image.read_nbuffer_level(&mut gpu, l).unwrap()).collect();
            drop(image);
            drop(primary);
            let base: Vec<[f32; 2]> = match precision {
                NBufferPrecision::F32 => level0.clone(),
                NBufferPrecision::F16 => level0.iter().map(|v| [half_outward(v[0], false), half_outward(v[1], true)]).collect(),
            };
            let want = brute_force_levels(width, height, &base, got.len() as u32);
            for (l, (g, w)) in got.iter().zip(&want).enumerate() {
                for (i, (a, b)) in g.iter().zip(w).enumerate() {
                    assert!(a[0] == b[0] && a[1] == b[1], "{width}x{height} {precision:?} level {l} pixel {i}: {a:?}, brute force {b:?}");
                }
            }
            if precision == NBufferPrecision::F16 {
                // Outward: a bound of the exact values.
                let exact = brute_force_levels(width, height, &level0, got.len() as u32);
                for (g, x) in got.iter().zip(&exact) {
                    assert!(g.iter().zip(x).all(|(a, b)| a[0] <= b[0] && a[1] >= b[1]));
                }
            }
            // The host query bounds random windows, exactly when the window is a square of a
            // level's side.
            for _ in 0..200 {
                let (x0, y0) = ((rng.next() % width as u64) as u32, (rng.next() % height as u64) as u32);
                let (x1, y1) = (x0 + (rng.next() % (width - x0) as u64) as u32, y0 + (rng.next() % (height - y0) as u64) as u32);
                let q = nbuffer::query(&got, width, x0, y0, x1, y1);
                let mut exact = [f32::INFINITY, f32::NEG_INFINITY];
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let t = base[(y * width + x) as usize];
                        exact = [exact[0].min(t[0]), exact[1].max(t[1])];
                    }
                }
                assert!(q[0] <= exact[0] && q[1] >= exact[1], "query [{x0}, {x1}] x [{y0}, {y1}]: {q:?} does not bound {exact:?}");
                let (sw, sh) = (x1 - x0 + 1, y1 - y0 + 1);
                if sw == sh && sw.is_power_of_two() {
                    assert_eq!(q, exact);
                }
            }
        }
    }
    assert_silent(&e);
}

/// Not a check: per-pass times, counters and memory of the bundled scenes at 800x600
/// (`cargo test --release --test primary_layers -- --ignored --nocapture`).
#[test]
#[ignore]
fn report_bundled_scenes_at_800x600() {
    let mut e = engine();
    for name in ["teapot_mirror.toml", "dragon_mirror.toml", "sphere_mirror.toml", "water.toml"] {
        let scene = dofray_engine::scene::file::load_scene(&repo_root().join("scenes").join(name)).unwrap();
        e.set_scene(&scene).unwrap();
        let mut gpu = e.gpu();
        let view = RasterView::from_camera(&scene.camera, 800, 600);
        let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
        let started = std::time::Instant::now();
        let image = primary.build(&mut gpu, &view, &LayerSettings::default()).unwrap();
        let wall = started.elapsed().as_secs_f64();
        println!("{name}: {} triangles, {wall:.2} s wall\n  {:?}", gpu.scene.unwrap().triangle_count, image.stats);
        for t in &image.timings {
            println!("  {:<24} {:8.2} ms x{}", t.name, t.ms, t.count);
        }
        let total: u64 = image.memory().iter().map(|(_, b)| b).sum();
        println!("  memory {:.1} MB: {:?}", total as f64 / 1e6, image.memory());
        drop(image);
        for subintervals in [32, 64, 256, 512, 1024] {
            let image = primary.build(&mut gpu, &view, &LayerSettings { subintervals, ..Default::default() }).unwrap();
            let s = image.stats;
            println!(
                "  {subintervals:4} subintervals: collisions {} ({:.2}% of fragments), truncated pixels {}",
                s.collisions,
                100.0 * s.collisions as f64 / s.fragments as f64,
                s.truncated_pixels
            );
            drop(image);
        }
        drop(primary);
    }
    assert_silent(&e);
}

#[test]
fn a_paired_pyramid_bounds_each_kind_of_texel_and_each_level_its_children() {
    // The cluster images' paired pyramid (glsl/common/pyramid.glsl): level 0 the peeling's exact
    // f32 ranges, those of specular texels apart, the levels above two f16 ranges a texel. Each
    // kept layer texel's depth lies in its pixel's range at level 0; each texel above bounds its
    // 2 x 2 children, the f16 rounding outward only; the plain pyramid of the same image (the
    // same ranges, joined, rounded to f16) bounds the paired one's hull, and is empty where it
    // is. Tilted planes at several depths, half of them mirrors, some pixels uncovered.
    let view = front_view(0.1);
    let mut rng = Rng(11);
    let mut tris = Vec::new();
    for i in 0..24 {
        let (x0, y0) = (rng.range(-10.0, W as f32 - 20.0) as f64, rng.range(-10.0, H as f32 - 20.0) as f64);
        let (x1, y1) = (x0 + rng.range(8.0, 60.0) as f64, y0 + rng.range(8.0, 50.0) as f64);
        let (za, zb) = (rng.range(1.0, 40.0) as f64, rng.range(1.0, 40.0) as f64);
        let a = unproject(&view, x0, y0, za);
        let b = unproject(&view, x1, y0, zb);
        let c = unproject(&view, x1, y1, zb);
        let d = unproject(&view, x0, y1, za);
        tris.push(([a, b, c], i % 2));
        tris.push(([a, c, d], i % 2));
    }
    let mut scene = scene_of(&tris.iter().map(|t| t.0).collect::<Vec<_>>());
    for (t, (_, m)) in scene.triangles.iter_mut().zip(&tris) {
        t.material = *m;
    }
    scene.materials.push(Material { kind: dofray_engine::scene::MaterialKind::Mirror as u32, ..Material::diffuse(Vec3::ONE) });
    let mut e = engine();
    e.set_scene(&scene).unwrap();
    let plain = LayerSettings { layers: 8, depth_bounds: dofray_engine::settings::DepthBounds::Pyramid, ..LayerSettings::default() };
    let paired = LayerSettings { paired_pyramid: true, split_specular: true, ..plain.clone() };
    let read = |s: &LayerSettings| {
        let mut gpu = e.gpu();
        let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
        let image = primary.build(&mut gpu, &view, s).unwrap();
        (image.read_layers(&mut gpu).unwrap(), image.read_pyramid(&mut gpu).unwrap(), gpu.scene.unwrap().bvh.order.clone())
    };
    let (layers, p, order) = read(&paired);
    let (plain_layers, q, _) = read(&plain);
    // The same texels, those of the mirrors tagged (the secondary rays' test reads a texel's
    // kind from it).
    let untagged: Vec<u64> = layers.texels.iter().map(|&t| if t == EMPTY_TEXEL { t } else { t & !(peel::SPECULAR_TAG as u64) }).collect();
    assert_eq!(untagged, plain_layers.texels, "the layout of the bounds changes no texel");
    let mut tagged = 0;
    for &t in &layers.texels {
        if let Some(tri) = peel::texel_triangle(t) {
            let mirror = scene.triangles[order[tri as usize] as usize].material == 1;
            assert_eq!(peel::texel_is_specular(t), mirror, "texel {t:#x}: tagged {}, mirror {mirror}", peel::texel_is_specular(t));
            tagged += mirror as u32;
        }
    }
    assert!(tagged > 0, "no mirror texel");
    assert_eq!(p.len(), q.len());
    let empty = |r: [f32; 2]| !(r[0] <= r[1]);
    let (w, h) = (layers.width, layers.height);
    let mut checked = 0;
    for y in 0..h {
        for x in 0..w {
            let r = p[0][(y * w + x) as usize];
            for k in 0..layers.count(x, y) {
                let d = layers.depth(x, y, k).unwrap();
                assert!(r[0] <= d && d <= r[1], "pixel ({x}, {y}) layer {k}: depth {d} outside its range {r:?}");
                checked += 1;
            }
        }
    }
    assert!(checked > (w * h / 2) as usize, "{checked} texels of {w}x{h} pixels: the planes should cover most of the image");
    for (k, (a, b)) in p.iter().zip(&q).enumerate() {
        for (i, (pa, pb)) in a.iter().zip(b).enumerate() {
            assert_eq!(empty(*pa), empty(*pb), "level {k} texel {i}: paired {pa:?}, plain {pb:?}");
            if !empty(*pa) {
                assert!(pb[0] <= pa[0] && pa[1] <= pb[1], "level {k} texel {i}: the plain range {pb:?} does not bound the paired {pa:?}");
            }
        }
    }
    for k in 1..p.len() {
        let (lw, lh) = (w.div_ceil(1 << k), h.div_ceil(1 << k));
        let bw = w.div_ceil(1 << (k - 1));
        let bh = h.div_ceil(1 << (k - 1));
        for y in 0..lh {
            for x in 0..lw {
                let mut hull = [f32::INFINITY, f32::NEG_INFINITY];
                for (cx, cy) in [(2 * x, 2 * y), (2 * x + 1, 2 * y), (2 * x, 2 * y + 1), (2 * x + 1, 2 * y + 1)] {
                    if cx < bw && cy < bh {
                        let c = p[k - 1][(cy * bw + cx) as usize];
                        hull = [hull[0].min(c[0]), hull[1].max(c[1])];
                    }
                }
                let t = p[k][(y * lw + x) as usize];
                if empty(hull) {
                    assert!(empty(t), "level {k} ({x}, {y}): {t:?} over empty children");
                } else {
                    assert_eq!(t, [half_outward(hull[0], false), half_outward(hull[1], true)], "level {k} ({x}, {y}): children {hull:?}");
                }
            }
        }
    }
    assert_silent(&e);
}

#[test]
fn bin_scan_lists_the_bins_that_hold_pairs_and_their_raster_fits_the_dispatch_limits() {
    // The per-bin raster runs one workgroup per listed bin (bin_scan.comp's list in the bins'
    // fourth words), laid out in rows as long as the bin grid's, so that an image with more bins
    // than maxComputeWorkGroupCount[0] still dispatches within it. Bins of every round of 256,
    // some empty, a run of empty ones across a round's end.
    let e = engine();
    let mut gpu = e.gpu();
    let mut primary = PrimaryLayers::new(gpu.ctx).unwrap();
    let counts: Vec<u32> = (0..1000u32).map(|i| if i % 3 == 0 || (250..270).contains(&i) { 0 } else { 1 + i % 5 }).collect();
    let expected: Vec<u32> = (0..1000u32).filter(|&i| counts[i as usize] != 0).collect();
    let (listed, args) = primary.list_bins(&mut gpu, &counts, 40).unwrap();
    assert_eq!(listed, expected, "the bins that hold pairs, in order");
    let n = expected.len() as u32;
    assert_eq!(args, [40, n.div_ceil(40), 1], "rows of 40 workgroups");
    assert!(args[0] * args[1] >= n && (args[1] - 1) * args[0] < n, "one row more than full rows at most");
    // One row where the list fits in it; nothing where no bin holds a pair.
    let (listed, args) = primary.list_bins(&mut gpu, &[0, 4, 0, 2], 40).unwrap();
    assert_eq!((listed, args), (vec![1, 3], [2, 1, 1]));
    let (listed, args) = primary.list_bins(&mut gpu, &[0; 300], 40).unwrap();
    assert_eq!((listed, args), (vec![], [0, 0, 1]));
    drop(primary);
    drop(gpu);
    assert_silent(&e);
}
