//! Procedural primitives of the scene format: plane, sphere, box, heightfield.
//!
//! Place in the frame: upstream of everything; `file` builds these for `shape = "..."` objects
//! and then transforms them like any imported mesh. Each shape is generated in its own object
//! space, with unit normals from the analytic surface (not from the tessellation), uvs in
//! [0, 1] and counter-clockwise winding seen from the side the normals point to. Every function
//! returns one diffuse placeholder material (index 0), which the object's material replaces.
//!
//! Sizes are validated by the caller (`file`); the triangle counts here are what the caller
//! checks against the scene budget before generating (`*_counts`).

use glam::{Vec2, Vec3};

use super::mesh::{vertex, MeshData};
use super::{Material, Triangle, Vertex};

/// The default material of a procedural shape: light grey diffuse.
pub fn default_material() -> Material {
    Material::diffuse(Vec3::splat(0.8))
}

/// (vertices, triangles) of an `n` x `n` grid.
pub fn grid_counts(n: u32) -> (usize, usize) {
    let n = n as usize;
    ((n + 1) * (n + 1), 2 * n * n)
}

/// (segments around, rings from pole to pole) of a UV sphere asked for `segments`.
fn sphere_dims(segments: u32) -> (u32, u32) {
    let segments = segments.max(3);
    (segments, (segments / 2).max(2))
}

/// (vertices, triangles) of a UV sphere with `segments` around and `segments / 2` rings (an
/// upper bound on the triangles: the pole rows skip their degenerate halves).
pub fn sphere_counts(segments: u32) -> (usize, usize) {
    let (s, r) = sphere_dims(segments);
    let (s, r) = (s as usize, r as usize);
    ((s + 1) * (r + 1), 2 * s * r)
}

/// A grid over x in [-w/2, w/2], z in [-d/2, d/2] with height and normal given by `surface`,
/// u along +x and v along +z, both spanning [0, 1].
fn grid(size: Vec2, n: u32, surface: impl Fn(f32, f32) -> (f32, Vec3)) -> MeshData {
    let (nv, nt) = grid_counts(n);
    let mut vertices = Vec::with_capacity(nv);
    for j in 0..=n {
        let v = j as f32 / n as f32;
        for i in 0..=n {
            let u = i as f32 / n as f32;
            let (x, z) = ((u - 0.5) * size.x, (v - 0.5) * size.y);
            let (y, normal) = surface(x, z);
            vertices.push(vertex(Vec3::new(x, y, z), normal, [u, v]));
        }
    }
    let mut triangles = Vec::with_capacity(nt);
    let row = n + 1;
    for j in 0..n {
        for i in 0..n {
            let a = j * row + i; // (x0, z0)
            let b = a + 1; // (x1, z0)
            let c = a + row; // (x0, z1)
            let d = c + 1; // (x1, z1)
                           // Counter-clockwise seen from +Y: +z is towards the viewer looking down, so
                           // a -> c -> b turns counter-clockwise.
            triangles.push(Triangle { v: [a, c, b], material: 0 });
            triangles.push(Triangle { v: [b, c, d], material: 0 });
        }
    }
    MeshData { vertices, triangles, materials: vec![default_material()], textures: vec![] }
}

/// A flat rectangle in the XZ plane facing +Y, `size` = (width along x, depth along z),
/// centred on the origin, split into `subdivisions` x `subdivisions` cells.
pub fn plane(size: Vec2, subdivisions: u32) -> MeshData {
    grid(size, subdivisions.max(1), |_, _| (0.0, Vec3::Y))
}

/// The sum-of-sines water surface of a heightfield: a few travelling-wave shapes (frozen in
/// time) with different directions, wavelengths and phases, so that the surface shows no
/// obvious repetition inside one view. `amplitude` is the crest height of the largest wave,
/// `wavelength` its length; the others are fixed fractions of both.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waves {
    /// Crest height of the largest wave, metres.
    pub amplitude: f32,
    /// Length of the largest wave, metres.
    pub wavelength: f32,
}

impl Waves {
    /// (direction angle radians, wavelength fraction, amplitude fraction, phase radians).
    /// Irrational-ish wavelength ratios avoid a common period; the shorter waves are also less
    /// steep (amplitude falling faster than wavelength), as on real water, so that the surface
    /// stays smooth enough for its tessellation.
    const COMPONENTS: [(f32, f32, f32, f32); 4] =
        [(0.35, 1.0, 1.0, 0.0), (1.9, 0.62, 0.45, 1.3), (-1.1, 0.41, 0.25, 2.7), (2.6, 0.27, 0.12, 0.6)];

    /// Height and unit normal at (x, z). The normal is the analytic one of the height function
    /// h: (-dh/dx, 1, -dh/dz) normalised.
    pub fn eval(&self, x: f32, z: f32) -> (f32, Vec3) {
        let (mut h, mut dhdx, mut dhdz) = (0.0f32, 0.0f32, 0.0f32);
        for (angle, wl, amp, phase) in Self::COMPONENTS {
            let (dz, dx) = angle.sin_cos();
            let k = std::f32::consts::TAU / (self.wavelength * wl);
            let a = self.amplitude * amp;
            let arg = k * (dx * x + dz * z) + phase;
            let (s, c) = arg.sin_cos();
            h += a * s;
            dhdx += a * k * dx * c;
            dhdz += a * k * dz * c;
        }
        (h, Vec3::new(-dhdx, 1.0, -dhdz).normalize())
    }
}

/// A wavy XZ grid (see [`Waves`]) centred on y = 0, facing +Y.
pub fn heightfield(size: Vec2, subdivisions: u32, waves: Waves) -> MeshData {
    grid(size, subdivisions.max(1), |x, z| waves.eval(x, z))
}

/// A UV sphere centred on the origin: `segments` around the Y axis, `segments / 2` rings from
/// pole to pole. u = longitude / 2pi, v = 0 at the north (+Y) pole to 1 at the south pole.
pub fn sphere(radius: f32, segments: u32) -> MeshData {
    let (segments, rings) = sphere_dims(segments);
    let (nv, nt) = sphere_counts(segments);
    let mut vertices = Vec::with_capacity(nv);
    for r in 0..=rings {
        let v = r as f32 / rings as f32;
        let theta = v * std::f32::consts::PI;
        for s in 0..=segments {
            let u = s as f32 / segments as f32;
            let phi = u * std::f32::consts::TAU;
            // Longitude measured from +Z towards +X, so that u increases counter-clockwise
            // seen from above, matching the latitude-longitude environment convention.
            let n = Vec3::new(theta.sin() * phi.sin(), theta.cos(), theta.sin() * phi.cos());
            vertices.push(vertex(n * radius, n, [u, v]));
        }
    }
    let mut triangles = Vec::with_capacity(nt);
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let a = r * row + s; // upper ring, longitude s
            let b = a + 1; // upper ring, s + 1
            let c = a + row; // lower ring, s
            let d = c + 1; // lower ring, s + 1
                           // Seen from outside, going s -> s+1 runs to the right along +phi, and the lower
                           // ring is below: a -> c -> d -> b is counter-clockwise. The pole rows produce
                           // one degenerate triangle each, which is harmless and skipped.
            if r != 0 {
                triangles.push(Triangle { v: [a, c, b], material: 0 });
            }
            if r != rings - 1 {
                triangles.push(Triangle { v: [b, c, d], material: 0 });
            }
        }
    }
    MeshData { vertices, triangles, materials: vec![default_material()], textures: vec![] }
}

/// An axis-aligned box centred on the origin with the given full extents: 6 faces of 2
/// triangles, flat normals, each face's uvs spanning [0, 1].
pub fn cuboid(size: Vec3) -> MeshData {
    let h = size * 0.5;
    // (normal, u axis, v axis): u x v = normal keeps the winding counter-clockwise.
    let faces = [
        (Vec3::X, Vec3::NEG_Z, Vec3::Y),
        (Vec3::NEG_X, Vec3::Z, Vec3::Y),
        (Vec3::Y, Vec3::X, Vec3::NEG_Z),
        (Vec3::NEG_Y, Vec3::X, Vec3::Z),
        (Vec3::Z, Vec3::X, Vec3::Y),
        (Vec3::NEG_Z, Vec3::NEG_X, Vec3::Y),
    ];
    let mut vertices: Vec<Vertex> = Vec::with_capacity(24);
    let mut triangles = Vec::with_capacity(12);
    for (n, du, dv) in faces {
        let base = vertices.len() as u32;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = (n + du * su + dv * sv) * h;
            // v = 0 at the top edge (texture rows start at v = 0).
            vertices.push(vertex(p, n, [(su + 1.0) * 0.5, (1.0 - sv) * 0.5]));
        }
        triangles.push(Triangle { v: [base, base + 1, base + 2], material: 0 });
        triangles.push(Triangle { v: [base, base + 2, base + 3], material: 0 });
    }
    MeshData { vertices, triangles, materials: vec![default_material()], textures: vec![] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec4;

    fn pos(m: &MeshData, i: u32) -> Vec3 {
        Vec4::from(m.vertices[i as usize].pos_u).truncate()
    }
    fn nrm(m: &MeshData, i: u32) -> Vec3 {
        Vec4::from(m.vertices[i as usize].normal_v).truncate()
    }

    /// Every non-degenerate triangle's geometric normal agrees with its vertex normals.
    fn assert_winding_matches_normals(m: &MeshData, min_dot: f32) {
        for t in &m.triangles {
            let [a, b, c] = t.v.map(|i| pos(m, i));
            let Some(g) = (b - a).cross(c - a).try_normalize() else { continue };
            for i in t.v {
                assert!(g.dot(nrm(m, i)) > min_dot, "triangle {:?}: {g} vs {}", t.v, nrm(m, i));
            }
        }
    }

    #[test]
    fn plane_faces_up_with_unit_uvs() {
        let m = plane(Vec2::new(4.0, 2.0), 3);
        assert_eq!((m.vertices.len(), m.triangles.len()), grid_counts(3));
        assert_winding_matches_normals(&m, 0.999);
        let (lo, hi) = m.vertices.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, h), v| {
            let p = Vec4::from(v.pos_u).truncate();
            (l.min(p), h.max(p))
        });
        assert_eq!((lo, hi), (Vec3::new(-2.0, 0.0, -1.0), Vec3::new(2.0, 0.0, 1.0)));
        let uvs: Vec<_> = m.vertices.iter().map(|v| (v.pos_u[3], v.normal_v[3])).collect();
        assert_eq!(uvs[0], (0.0, 0.0));
        assert_eq!(*uvs.last().unwrap(), (1.0, 1.0));
    }

    #[test]
    fn sphere_is_round_and_outward() {
        let m = sphere(2.0, 24);
        assert_eq!((m.vertices.len(), m.triangles.len() + 2 * 24), sphere_counts(24));
        for v in &m.vertices {
            let p = Vec4::from(v.pos_u).truncate();
            let n = Vec4::from(v.normal_v).truncate();
            assert!((p.length() - 2.0).abs() < 1e-5);
            assert!((p / 2.0 - n).length() < 1e-5);
        }
        assert_winding_matches_normals(&m, 0.9);
    }

    #[test]
    fn box_has_flat_outward_faces() {
        let m = cuboid(Vec3::new(1.0, 2.0, 3.0));
        assert_eq!((m.vertices.len(), m.triangles.len()), (24, 12));
        assert_winding_matches_normals(&m, 0.9999);
        for v in &m.vertices {
            let p = Vec4::from(v.pos_u).truncate();
            assert_eq!(p.abs(), Vec3::new(0.5, 1.0, 1.5));
        }
    }

    #[test]
    fn heightfield_normals_match_finite_differences() {
        let w = Waves { amplitude: 0.02, wavelength: 0.7 };
        let e = 1e-3;
        for &(x, z) in &[(0.0, 0.0), (0.3, -0.8), (-1.7, 2.2), (5.0, 1.0)] {
            let (_, n) = w.eval(x, z);
            let dx = (w.eval(x + e, z).0 - w.eval(x - e, z).0) / (2.0 * e);
            let dz = (w.eval(x, z + e).0 - w.eval(x, z - e).0) / (2.0 * e);
            let fd = Vec3::new(-dx, 1.0, -dz).normalize();
            assert!((n - fd).length() < 2e-3, "at ({x}, {z}): {n} vs {fd}");
        }
        let m = heightfield(Vec2::new(2.0, 2.0), 128, w);
        assert_winding_matches_normals(&m, 0.98);
        let max_h = m.vertices.iter().map(|v| v.pos_u[1].abs()).fold(0.0, f32::max);
        assert!(max_h > 0.02 && max_h <= 0.02 * 1.9, "{max_h}");
    }
}
