//! The scene as the engine sees it: flat, world-space triangle soup with per-triangle materials,
//! a thin-lens camera, an environment and directional lights.
//!
//! Place in the frame: everything upstream of the GPU. `file` parses the scene description (TOML),
//! `gltf_import` turns glTF/GLB files into these arrays, `shapes` generates the procedural
//! primitives, `textures` decodes and generates textures, `mesh` holds the loaders' common
//! geometry type and the size limits, and the GPU upload (`crate::gpu_scene`)
//! copies them into storage buffers whose layouts are mirrored in `glsl/common/scene.glsl`.
//! Every array here is exactly what the shaders read: nothing a scene does not use is stored.

pub mod camera;
pub mod error;
pub mod file;
pub mod files;
pub mod gltf_import;
pub mod mesh;
pub mod shapes;
pub mod textures;
pub mod validate;
#[cfg(test)]
mod test_util;

pub use camera::{Aperture, Camera, Focus};
pub use error::SceneError;
pub use file::{load_scene, parse_scene};

use bytemuck::{Pod, Zeroable};
use glam::{Vec3, Vec4};

/// One vertex, world space. Mirrors `Vertex` in `glsl/common/scene.glsl` (std430, 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    /// xyz: world position; w: texture coordinate u.
    pub pos_u: [f32; 4],
    /// xyz: unit world normal; w: texture coordinate v.
    pub normal_v: [f32; 4],
}

/// One triangle: three indices into `Scene::vertices` and the index of its material.
/// Mirrors `uvec4` in the triangle buffer of `glsl/common/scene.glsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Triangle {
    /// Indices into `Scene::vertices` of its three corners.
    pub v: [u32; 3],
    /// Index into `Scene::materials`.
    pub material: u32,
}

/// How a surface scatters, after the shading model of engine/ARCHITECTURE.md.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum MaterialKind {
    /// Albedo x (ambient + sum of n.l over lights), plus emission.
    Diffuse = 0,
    /// Albedo alone (KHR_materials_unlit), plus emission.
    Unlit = 1,
    /// Perfect mirror: base colour x radiance of the reflected ray.
    Mirror = 2,
    /// Perfect refractor (KHR_materials_transmission + KHR_materials_ior): radiance of the
    /// refracted ray; total internal reflection reflects.
    Refractor = 3,
}

/// A material as the shaders read it. Mirrors `Material` in `glsl/common/scene.glsl`
/// (std430, 64 bytes).
///
/// Beyond `kind`, `flags` (`Material::FLAG_*`) refine a refractor into thin-walled glass and mark
/// alpha cut-outs and alpha blending; `absorption` holds a volume's Beer-Lambert coefficient and
/// the alpha cutoff. The reference tracer reads them all (engine/ARCHITECTURE.md); the layered
/// tracer ignores `flags` and `absorption` (a thin-walled refractor refracts there as a solid
/// one, cut-outs and blended surfaces are opaque).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Material {
    /// Linear RGBA base colour factor.
    pub base_color: [f32; 4],
    /// Linear RGB emission (factor x strength); w unused.
    pub emission: [f32; 4],
    /// `MaterialKind` as u32.
    pub kind: u32,
    /// Index into `Scene::textures`, or `u32::MAX` for none.
    pub base_color_texture: u32,
    /// Index of refraction (refractors only; 1.5 by default as in glTF).
    pub ior: f32,
    /// `Material::FLAG_*` bits; 0 for an opaque surface (or a solid refractor).
    pub flags: u32,
    /// xyz: absorption coefficient sigma_a per metre inside a volume refractor (Beer-Lambert:
    /// transmittance exp(-sigma_a d) over a path of length d), from KHR_materials_volume's
    /// attenuation colour and distance, -ln(colour) / distance; 0 for clear glass. w: the alpha
    /// cutoff of `FLAG_ALPHA_MASK` (glTF's `alphaCutoff`, 0.5 by default).
    pub absorption: [f32; 4],
}

impl Material {
    /// `base_color_texture` of a material without a texture.
    pub const NO_TEXTURE: u32 = u32::MAX;

    /// `flags`: a refractor that is thin-walled (glTF transmission without KHR_materials_volume,
    /// or with zero thickness): light passes straight through, tinted by the base colour
    /// (x texture), without bending, and nothing is absorbed.
    pub const FLAG_THIN: u32 = 1;
    /// `flags`: glTF `alphaMode` MASK: where alpha (base colour factor x texture alpha) is below
    /// the cutoff (`absorption[3]`), the surface is not there (a cut-out).
    pub const FLAG_ALPHA_MASK: u32 = 2;
    /// `flags`: glTF `alphaMode` BLEND, approximated as thin transmission by alpha: the surface's
    /// own radiance weighted by alpha plus the radiance straight through it by 1 - alpha.
    pub const FLAG_ALPHA_BLEND: u32 = 4;
    /// glTF's default `alphaCutoff`.
    pub const DEFAULT_ALPHA_CUTOFF: f32 = 0.5;

    /// An untextured diffuse material of linear RGB albedo `rgb`.
    pub fn diffuse(rgb: Vec3) -> Self {
        Material {
            base_color: [rgb.x, rgb.y, rgb.z, 1.0],
            emission: [0.0; 4],
            kind: MaterialKind::Diffuse as u32,
            base_color_texture: Self::NO_TEXTURE,
            ior: 1.5,
            flags: 0,
            absorption: [0.0, 0.0, 0.0, Self::DEFAULT_ALPHA_CUTOFF],
        }
    }

    /// Whether this is a thin-walled refractor (`FLAG_THIN`).
    pub fn is_thin(&self) -> bool {
        self.kind() == MaterialKind::Refractor && self.flags & Self::FLAG_THIN != 0
    }

    /// The absorption coefficient (1/m) of a volume whose transmittance after `distance`
    /// metres is `color` (KHR_materials_volume's attenuationColor and attenuationDistance):
    /// -ln(color) / distance, 0 for an infinite distance. A colour component of 0 absorbs
    /// everything; it is held at 1e-6 (sigma 13.8 / distance) so that the coefficient stays
    /// finite. The caller checks that `distance` is positive (or infinite) and `color` in [0, 1].
    pub fn absorption_from_attenuation(color: Vec3, distance: f32) -> Vec3 {
        if distance.is_infinite() {
            return Vec3::ZERO;
        }
        let c = color.clamp(Vec3::splat(1e-6), Vec3::ONE);
        Vec3::new(-c.x.ln(), -c.y.ln(), -c.z.ln()) / distance
    }

    /// The `kind` field as a `MaterialKind` (unknown values read as diffuse).
    pub fn kind(&self) -> MaterialKind {
        match self.kind {
            1 => MaterialKind::Unlit,
            2 => MaterialKind::Mirror,
            3 => MaterialKind::Refractor,
            _ => MaterialKind::Diffuse,
        }
    }

    /// Mirror or refractor: a surface whose colour comes from a secondary ray.
    pub fn is_specular(&self) -> bool {
        matches!(self.kind(), MaterialKind::Mirror | MaterialKind::Refractor)
    }
}

/// A texture decoded to linear RGBA f32 (sRGB base colour textures are linearised on load), so
/// that the shader's bilinear lookup needs no conversion.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    /// Width, texels.
    pub width: u32,
    /// Height, texels.
    pub height: u32,
    /// width x height texels, row-major, first row at v = 0.
    pub texels: Vec<[f32; 4]>,
}

/// Light arriving from far away, where a ray leaves the scene.
#[derive(Clone, Debug, PartialEq)]
pub enum Environment {
    /// The same radiance from every direction.
    Constant(Vec3),
    /// Linear blend from `horizon` (direction.y = 0) to `zenith` (y = 1); below the horizon,
    /// `ground`.
    Gradient {
        /// Radiance straight up, linear RGB.
        zenith: Vec3,
        /// Radiance at the horizon, linear RGB.
        horizon: Vec3,
        /// Radiance of every direction below the horizon, linear RGB.
        ground: Vec3,
    },
    /// Latitude-longitude map, linear RGB: u = 0.5 + atan2(d.x, -d.z) / 2pi, v = acos(d.y) / pi.
    LatLong {
        /// Width of the map, texels.
        width: u32,
        /// Height of the map, texels.
        height: u32,
        /// Linear RGBA texels, row-major, first row at the zenith.
        texels: Vec<[f32; 4]>,
        /// Factor on every texel.
        scale: f32,
    },
}

/// A light at infinity: radiance `color` arriving along `-direction` (`direction` points from
/// the surface towards the light and is unit length).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionalLight {
    /// Unit direction from a surface towards the light.
    pub direction: Vec3,
    /// Radiance, linear RGB.
    pub color: Vec3,
}

/// A loaded scene: all geometry flattened to world space.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Every vertex, world space.
    pub vertices: Vec<Vertex>,
    /// Every triangle, indexing `vertices` and `materials`.
    pub triangles: Vec<Triangle>,
    /// Materials, indexed by `Triangle::material`.
    pub materials: Vec<Material>,
    /// Base colour textures, indexed by `Material::base_color_texture`.
    pub textures: Vec<Texture>,
    /// The camera the scene file gives (the renderer may be given another).
    pub camera: Camera,
    /// What a ray that leaves the scene sees.
    pub environment: Environment,
    /// Directional lights of the diffuse shading (at most `mesh::MAX_LIGHTS`).
    pub lights: Vec<DirectionalLight>,
    /// Ambient term of the diffuse shading (engine/ARCHITECTURE.md), linear RGB.
    pub ambient: Vec3,
}

impl Scene {
    /// World positions of triangle `t`'s three vertices.
    pub fn triangle_positions(&self, t: usize) -> [Vec3; 3] {
        let tri = self.triangles[t];
        tri.v.map(|i| Vec4::from(self.vertices[i as usize].pos_u).truncate())
    }

    /// World-space bounds of all vertices; `None` for an empty scene.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.vertices.iter().map(|v| Vec4::from(v.pos_u).truncate());
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
    }

    /// Whether any material is a mirror or a refractor (the secondary stage has work).
    pub fn has_specular(&self) -> bool {
        self.materials.iter().any(Material::is_specular)
    }

    /// The same scene with every mirror and refractor made diffuse (its base colour kept):
    /// `--all-diffuse`.
    pub fn all_diffuse(mut self) -> Self {
        for m in &mut self.materials {
            if m.is_specular() {
                m.kind = MaterialKind::Diffuse as u32;
            }
        }
        self
    }
}
