//! Geometry in the making: the common currency of the scene loaders.
//!
//! Place in the frame: upstream of everything. The procedural shapes (`shapes`) and the glTF
//! importer (`gltf_import`) each produce a [`MeshData`] in its own local indexing; the scene file
//! (`file`) transforms it to world space, applies material overrides and appends it to the
//! [`Scene`](super::Scene) arrays, offsetting indices. The limits below are enforced *before*
//! anything is allocated, so that a hostile or absurd input is refused with an error instead of
//! exhausting memory.

use glam::{Mat3, Mat4, Vec3, Vec4};

use super::{Material, Texture, Triangle, Vertex};

/// Most directional lights a scene may have (the shaders' light array).
pub const MAX_LIGHTS: usize = 4;
/// Most triangles a whole scene may hold (the GPU buffers and the BVH build scale with it).
pub const MAX_TRIANGLES: usize = 20_000_000;
/// Most vertices a whole scene may hold (32 bytes each: 1 GiB at the cap).
pub const MAX_VERTICES: usize = 32_000_000;
/// Largest width or height of a texture or environment map, texels.
pub const MAX_TEXTURE_SIZE: u32 = 8192;
/// Most texels over all textures of a scene (16 bytes each as linear RGBA f32: 2 GiB at the cap).
pub const MAX_TOTAL_TEXELS: usize = 2 * 8192 * 8192;

/// Largest absolute value of a world-space coordinate, metres (a translate, a camera position,
/// a focus distance, a vertex after its transforms): scenes are metres to kilometres across,
/// and beyond this the f32 arithmetic of the tracers loses every digit a pixel needs.
pub const MAX_COORDINATE: f32 = 1e6;
/// Largest lens radius, metres.
pub const MAX_APERTURE_RADIUS: f32 = 1e3;
/// Largest colour component (albedo, emission, light, ambient, environment, its scale): well
/// past any real radiance, far enough from f32::MAX that sums over lens samples stay finite.
pub const MAX_RADIANCE: f32 = 1e6;
/// Largest index of refraction (diamond is 2.4).
pub const MAX_IOR: f32 = 100.0;
/// Largest component of an object's scale.
pub const MAX_SCALE: f32 = 1e6;

/// Most bytes read from files and `data:` URIs for one scene (scene file, glTF files, their
/// buffers and images, the environment map), in all.
pub const MAX_FILE_BYTES: usize = 2 << 30;
/// Most glTF nodes visited for one scene, over all its files and scenes.
pub const MAX_NODES: usize = 1_000_000;
/// Most glTF primitives looked at, over every instance of every mesh: skipped ones (points,
/// lines, no POSITION) count too, since looking at them is work.
pub const MAX_PRIMITIVES: usize = 1_000_000;
/// Most mesh instances (nodes with a mesh) of one scene.
pub const MAX_INSTANCES: usize = 1_000_000;
/// Most accessor elements read for one scene, every attribute and index accessor counted.
pub const MAX_ACCESSOR_ELEMENTS: usize = 256_000_000;
/// Most elements an accessor without a buffer view (all zeros, sparse values aside) may declare:
/// such an accessor costs nothing in the file, so it could otherwise make a file of a few
/// hundred bytes declare millions of vertices.
pub const MAX_ZERO_FILLED: usize = 1 << 20;

/// How much of the scene-wide limits is still free; loaders check their counts against it
/// before the work or allocation they cause, and charge what they use. Every field is a limit
/// a caller may raise: start from `Budget::default()` and pass it to
/// [`load_scene_with_budget`](super::file::load_scene_with_budget) or
/// [`import_gltf`](super::gltf_import::import_gltf); the error that refuses a count names the
/// field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budget {
    /// Triangles still allowed (`MAX_TRIANGLES` to start).
    pub triangles: usize,
    /// Vertices still allowed (`MAX_VERTICES`).
    pub vertices: usize,
    /// Texels still allowed over all textures (`MAX_TOTAL_TEXELS`).
    pub texels: usize,
    /// Bytes still allowed to be read from files and `data:` URIs (`MAX_FILE_BYTES`).
    pub file_bytes: usize,
    /// glTF nodes still allowed to be visited (`MAX_NODES`).
    pub nodes: usize,
    /// glTF primitives still allowed to be looked at (`MAX_PRIMITIVES`).
    pub primitives: usize,
    /// Mesh instances still allowed (`MAX_INSTANCES`).
    pub instances: usize,
    /// Accessor elements still allowed to be read (`MAX_ACCESSOR_ELEMENTS`).
    pub accessor_elements: usize,
    /// Most elements one accessor without a buffer view may declare (`MAX_ZERO_FILLED`); a
    /// per-accessor cap, not charged.
    pub zero_filled: usize,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            triangles: MAX_TRIANGLES,
            vertices: MAX_VERTICES,
            texels: MAX_TOTAL_TEXELS,
            file_bytes: MAX_FILE_BYTES,
            nodes: MAX_NODES,
            primitives: MAX_PRIMITIVES,
            instances: MAX_INSTANCES,
            accessor_elements: MAX_ACCESSOR_ELEMENTS,
            zero_filled: MAX_ZERO_FILLED,
        }
    }
}

/// A count over what is left of one of the [`Budget`]'s limits: names the limit and how to
/// raise it.
pub fn over_budget(what: &str, count: usize, left: usize, field: &str) -> String {
    format!(
        "{what}: {count} more would exceed the limit (Budget::{field}, {left} left of it); \
         raise Budget::{field} through scene::file::load_scene_with_budget if the file is trusted"
    )
}

impl Budget {
    /// Whether `vertices` and `triangles` more still fit.
    pub fn fits(&self, vertices: usize, triangles: usize) -> bool {
        vertices <= self.vertices && triangles <= self.triangles
    }

    /// Charges `vertices` and `triangles` against their limits (saturating at 0).
    pub fn charge(&mut self, vertices: usize, triangles: usize) {
        self.vertices = self.vertices.saturating_sub(vertices);
        self.triangles = self.triangles.saturating_sub(triangles);
    }

    /// Takes `n` from the limit `field` names, or says why it cannot.
    pub fn take(&mut self, field: &'static str, n: usize, what: &str) -> Result<(), String> {
        let left = match field {
            "file_bytes" => &mut self.file_bytes,
            "nodes" => &mut self.nodes,
            "primitives" => &mut self.primitives,
            "instances" => &mut self.instances,
            "accessor_elements" => &mut self.accessor_elements,
            "texels" => &mut self.texels,
            _ => unreachable!("no budget field {field}"),
        };
        if n > *left {
            return Err(over_budget(what, n, *left, field));
        }
        *left -= n;
        Ok(())
    }
}

/// Vertices, triangles, materials and textures with indices local to this value: triangle
/// vertex indices into `vertices`, triangle material indices into `materials`, material texture
/// indices into `textures`.
#[derive(Clone, Debug, Default)]
pub struct MeshData {
    /// Vertices in the loader's space (local or world, as its caller says).
    pub vertices: Vec<Vertex>,
    /// Triangles indexing `vertices` and `materials`.
    pub triangles: Vec<Triangle>,
    /// Materials indexing `textures`.
    pub materials: Vec<Material>,
    /// Base colour textures.
    pub textures: Vec<Texture>,
}

impl MeshData {
    /// Applies an affine transform: positions by `m`, normals by the inverse transpose of its
    /// linear part (renormalised), so that normals stay perpendicular to surfaces under
    /// non-uniform scale. A transform that mirrors (negative determinant) also reverses the
    /// winding of every triangle, as glTF prescribes, so that the counter-clockwise side still
    /// faces along the normals.
    ///
    /// The caller checks that `m` is finite and invertible; positions that overflow to infinity
    /// are caught by [`MeshData::first_non_finite`].
    pub fn transform(&mut self, m: Mat4) {
        let normal_matrix = Mat3::from_mat4(m).inverse().transpose();
        for v in &mut self.vertices {
            let p = m.transform_point3(Vec4::from(v.pos_u).truncate());
            let n = normal_matrix * Vec4::from(v.normal_v).truncate();
            let n = n.try_normalize().unwrap_or(Vec3::Y);
            v.pos_u = [p.x, p.y, p.z, v.pos_u[3]];
            v.normal_v = [n.x, n.y, n.z, v.normal_v[3]];
        }
        if m.determinant() < 0.0 {
            for t in &mut self.triangles {
                t.v.swap(1, 2);
            }
        }
    }

    /// Appends `other`, offsetting its vertex, material and texture indices.
    pub fn append(&mut self, mut other: MeshData) {
        let v0 = self.vertices.len() as u32;
        let m0 = self.materials.len() as u32;
        let t0 = self.textures.len() as u32;
        for t in &mut other.triangles {
            t.v = t.v.map(|i| i + v0);
            t.material += m0;
        }
        for m in &mut other.materials {
            if m.base_color_texture != Material::NO_TEXTURE {
                m.base_color_texture += t0;
            }
        }
        self.vertices.append(&mut other.vertices);
        self.triangles.append(&mut other.triangles);
        self.materials.append(&mut other.materials);
        self.textures.append(&mut other.textures);
    }

    /// Index of the first vertex with a NaN or infinite component (position, normal or uv).
    pub fn first_non_finite(&self) -> Option<usize> {
        self.vertices.iter().position(|v| v.pos_u.iter().chain(&v.normal_v).any(|c| !c.is_finite()))
    }

    /// Index of the first vertex with a position component beyond ±`max`.
    pub fn first_beyond(&self, max: f32) -> Option<usize> {
        self.vertices.iter().position(|v| v.pos_u[..3].iter().any(|c| c.abs() > max))
    }
}

/// Area-weighted smooth vertex normals: each triangle adds its unnormalised cross product (twice
/// its area along its normal) to its three vertices. A vertex that no non-degenerate triangle
/// touches gets +Y, so that the result is always unit length.
///
/// Indices must already be validated against `positions.len()`.
pub fn smooth_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut sum = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            sum[i as usize] += n;
        }
    }
    sum.into_iter().map(|n| n.try_normalize().unwrap_or(Vec3::Y)).collect()
}

/// Builds a vertex from its parts.
pub fn vertex(p: Vec3, n: Vec3, uv: [f32; 2]) -> Vertex {
    Vertex { pos_u: [p.x, p.y, p.z, uv[0]], normal_v: [n.x, n.y, n.z, uv[1]] }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_triangle() -> MeshData {
        MeshData {
            vertices: vec![
                vertex(Vec3::new(0.0, 0.0, 0.0), Vec3::Y, [0.0, 0.0]),
                vertex(Vec3::new(1.0, 0.0, 0.0), Vec3::Y, [1.0, 0.0]),
                vertex(Vec3::new(0.0, 0.0, -1.0), Vec3::Y, [0.0, 1.0]),
            ],
            triangles: vec![Triangle { v: [0, 1, 2], material: 0 }],
            materials: vec![Material::diffuse(Vec3::ONE)],
            textures: vec![],
        }
    }

    #[test]
    fn transform_moves_positions_and_normals() {
        let mut m = one_triangle();
        let t = Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0)) * Mat4::from_rotation_z(std::f32::consts::FRAC_PI_2);
        m.transform(t);
        let p1 = Vec4::from(m.vertices[1].pos_u).truncate();
        assert!((p1 - Vec3::new(1.0, 3.0, 3.0)).length() < 1e-5, "{p1}");
        let n = Vec4::from(m.vertices[0].normal_v).truncate();
        // +Y rotated by 90 degrees about Z is -X.
        assert!((n - Vec3::NEG_X).length() < 1e-5, "{n}");
        // uv survives.
        assert_eq!(m.vertices[1].pos_u[3], 1.0);
        assert_eq!(m.vertices[2].normal_v[3], 1.0);
    }

    #[test]
    fn non_uniform_scale_uses_inverse_transpose() {
        // A 45-degree slope x + y = 1 with normal (1,1)/sqrt2; stretching x by 2 gives the slope
        // x/2 + y = 1 whose normal is (1/2, 1) normalised, not (2, 1).
        let mut m = MeshData {
            vertices: vec![vertex(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0).normalize(), [0.0; 2])],
            ..Default::default()
        };
        m.transform(Mat4::from_scale(Vec3::new(2.0, 1.0, 1.0)));
        let n = Vec4::from(m.vertices[0].normal_v).truncate();
        assert!((n - Vec3::new(0.5, 1.0, 0.0).normalize()).length() < 1e-5, "{n}");
    }

    #[test]
    fn mirroring_flips_winding() {
        let mut m = one_triangle();
        m.transform(Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        assert_eq!(m.triangles[0].v, [0, 2, 1]);
        // The geometric normal of the flipped triangle agrees with the transformed normal.
        let [a, b, c] = m.triangles[0].v.map(|i| Vec4::from(m.vertices[i as usize].pos_u).truncate());
        let g = (b - a).cross(c - a).normalize();
        let n = Vec4::from(m.vertices[0].normal_v).truncate();
        assert!(g.dot(n) > 0.99, "{g} vs {n}");
    }

    #[test]
    fn append_offsets_indices() {
        let mut a = one_triangle();
        let mut b = one_triangle();
        b.textures.push(Texture { width: 1, height: 1, texels: vec![[1.0; 4]] });
        b.materials[0].base_color_texture = 0;
        a.textures.push(Texture { width: 1, height: 1, texels: vec![[0.5; 4]] });
        a.append(b);
        assert_eq!(a.triangles[1].v, [3, 4, 5]);
        assert_eq!(a.triangles[1].material, 1);
        assert_eq!(a.materials[1].base_color_texture, 1);
        assert_eq!(a.materials[0].base_color_texture, Material::NO_TEXTURE);
    }

    #[test]
    fn smooth_normals_are_area_weighted() {
        // Two triangles sharing vertex 0: a big one in the XZ plane (normal +Y) and a small one
        // in the XY plane (normal +Z). The shared normal leans towards +Y.
        let p = [
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -2.0),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.0, 0.1, 0.0),
        ];
        let n = smooth_normals(&p, &[[0, 1, 2], [0, 3, 4]]);
        assert!(n[0].y > 0.99 && n[0].z > 0.0, "{}", n[0]);
        assert!((n[1] - Vec3::Y).length() < 1e-6);
        assert!((n[4] - Vec3::Z).length() < 1e-6);
    }
}
