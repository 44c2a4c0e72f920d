//! Scene files: a small TOML description of what to render, loaded into a [`Scene`].
//!
//! Place in the frame: the first thing that runs. [`load_scene`] reads the file, imports every
//! glTF it names (`gltf_import`), generates the procedural shapes (`shapes`), bakes every
//! object's transform into world space and returns the flat arrays that the GPU upload copies
//! verbatim. Nothing downstream re-validates: every number that leaves this module is finite,
//! every index is in range, and every size is within the limits of [`super::mesh`].
//!
//! # Format
//!
//! Paths are relative to the scene file. Unknown keys are errors (so that a typo does not
//! silently fall back to a default). Colours are linear RGB. Lengths are metres.
//!
//! ```toml
//! ambient = [0.1, 0.1, 0.1]          # diffuse ambient term; default [0.1, 0.1, 0.1]
//!
//! [camera]
//! # Either a look-at camera ...
//! position = [0.0, 1.0, 3.0]
//! target = [0.0, 0.3, 0.0]
//! up = [0.0, 1.0, 0.0]               # default +Y; need not be orthogonal to the view
//! yfov_degrees = 45.0                # vertical field of view, in (0, 180)
//! # ... or a camera node of a glTF object (its world transform, times the object's, and its
//! # yfov, which yfov_degrees overrides). `object` indexes the [[object]] list from 0; without
//! # `name`, the first camera node met in the file's node order is taken.
//! # gltf_camera = { object = 0, name = "Camera" }
//!
//! # Aperture: a lens radius, or an f-number with a focal length (radius = f / 2N).
//! # Neither: a pinhole camera.
//! aperture_radius = 0.02
//! # f_number = 2.8
//! # focal_length_mm = 50.0
//!
//! # Focus: a distance along the view axis, or the output-image pixel whose pinhole ray meets
//! # the surface to focus on (origin top-left; autofocus at render time). Neither: a look-at
//! # camera focuses at its target's distance; a glTF camera with a non-zero aperture must say.
//! focus_distance = 3.2
//! # focus_pixel = [400, 300]
//!
//! [environment]                      # default: the gradient below
//! type = "gradient"                  # "constant" | "gradient" | "latlong"
//! zenith = [0.25, 0.45, 0.85]        # gradient: y = 1
//! horizon = [0.85, 0.9, 0.95]        # gradient: y = 0
//! ground = [0.35, 0.3, 0.25]         # gradient: y < 0
//! # color = [0.5, 0.5, 0.5]          # constant
//! # file = "sky.exr"                 # latlong: OpenEXR, linear, row 0 at the zenith
//! # scale = 1.0                      # latlong: radiance multiplier, default 1
//!
//! [[light]]                          # at most 4 directional lights
//! direction = [0.4, 1.0, 0.3]        # towards the light; normalised on load
//! color = [1.0, 1.0, 1.0]            # radiance; default white
//!
//! [[object]]
//! file = "assets/teapot.glb"         # a glTF/GLB file, or one of the shapes below (defaults in
//!                                    # parentheses; counts at most 4096):
//! # shape = "plane"       size = [w, d] ([1, 1]), subdivisions (1): XZ, centred, facing +Y,
//! #                       uv spanning [0, 1] (u along +x, v along +z)
//! # shape = "sphere"      radius (0.5), segments (48; rings = segments / 2), centred;
//! #                       u = longitude, v = 0 at the +Y pole
//! # shape = "box"         size = [x, y, z] ([1, 1, 1]), centred; each face's uv spans [0, 1]
//! # shape = "heightfield" size = [w, d] ([1, 1]), subdivisions (64), amplitude (0.02: crest
//! #                       height of the largest wave), wavelength (0.5: of the largest wave):
//! #                       a sum-of-sines water surface around y = 0 with analytic normals,
//! #                       facing +Y, uv as for a plane
//! # A key that the object's kind does not use is an error.
//! name = "teapot"                    # optional, for error messages
//! translate = [0.0, 0.0, 0.0]
//! rotate_degrees = [0.0, 30.0, 0.0]  # Euler angles: about X first, then Y, then Z
//!                                    # (R = Rz * Ry * Rx, world axes)
//! scale = 0.1                        # a number or [x, y, z]; no zero components
//! # The object transform is T * R * S (scale first), applied after a glTF's own node
//! # transforms. Normals use the inverse transpose and are renormalised; a mirroring scale
//! # reverses the triangle winding.
//!
//! # Optional: override fields of every material of the object (fields left out keep each
//! # material's own value; procedural shapes start from light grey diffuse).
//! material = { kind = "mirror", base_color = [0.9, 0.9, 0.9] }
//! # kind:       "diffuse" | "unlit" | "mirror" | "glass" (a solid refractor, a volume) |
//! #             "thin_glass" (thin-walled: straight through, tinted by base_color, unbent)
//! # base_color: [r, g, b]; replaces the colour factor (a texture, if any, still multiplies)
//! # emission:   [r, g, b]
//! # ior:        index of refraction, >= 1 (glass; default 1.5)
//! # attenuation_color = [r, g, b], attenuation_distance = d: kind "glass" only: the volume
//! #             absorbs (Beer-Lambert) so that `attenuation_color` is what is left after d
//! #             metres, as KHR_materials_volume (colour in [0, 1], default white; d > 0,
//! #             default infinite: clear)
//! # checker:    { squares = 8, color_a = [..], color_b = [..] }: a procedural checkerboard
//! #             base colour texture, squares x squares over uv [0, 1] (colour factor white
//! #             unless base_color is given); color_a default [0.8, 0.8, 0.8], color_b [0.2, ...]
//! ```
//!
//! Limits: 20 million triangles and 32 million vertices per scene, textures and environment
//! maps up to 8192 x 8192 ([`super::mesh`]). Beyond them loading fails with
//! [`SceneError::TooLarge`] before the memory is allocated.

use std::path::Path;

use glam::{Mat4, Quat, Vec2, Vec3};
use serde::Deserialize;

use super::camera::{Aperture, Camera, Focus};
use super::files::{read_file, resolve_named};
use super::gltf_import::{import_gltf_charged, GltfCamera};
use super::mesh::{
    Budget, MeshData, MAX_APERTURE_RADIUS, MAX_COORDINATE, MAX_IOR, MAX_RADIANCE, MAX_SCALE, MAX_TRIANGLES, MAX_VERTICES,
};
use super::shapes;
use super::textures::{checker, checker_size, load_exr};
use super::{DirectionalLight, Environment, Material, MaterialKind, Scene};

pub use super::error::SceneError;
pub use super::mesh::MAX_LIGHTS;
/// Largest scene description read, bytes (a scene file is a few kilobytes).
const MAX_SCENE_FILE_BYTES: usize = 16 << 20;
/// Largest subdivision count of a plane or heightfield, and segment count of a sphere.
const MAX_SUBDIVISIONS: u32 = 4096;

// --- The file format, as serde reads it -------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneDesc {
    camera: CameraDesc,
    environment: Option<EnvironmentDesc>,
    ambient: Option<[f32; 3]>,
    #[serde(default)]
    light: Vec<LightDesc>,
    #[serde(default)]
    object: Vec<ObjectDesc>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraDesc {
    position: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    yfov_degrees: Option<f32>,
    gltf_camera: Option<GltfCameraDesc>,
    aperture_radius: Option<f32>,
    f_number: Option<f32>,
    focal_length_mm: Option<f32>,
    focus_distance: Option<f32>,
    focus_pixel: Option<[f32; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GltfCameraDesc {
    object: usize,
    name: Option<String>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum EnvironmentKind {
    Constant,
    Gradient,
    Latlong,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvironmentDesc {
    #[serde(rename = "type")]
    kind: EnvironmentKind,
    color: Option<[f32; 3]>,
    zenith: Option<[f32; 3]>,
    horizon: Option<[f32; 3]>,
    ground: Option<[f32; 3]>,
    file: Option<String>,
    scale: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LightDesc {
    direction: [f32; 3],
    color: Option<[f32; 3]>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum ShapeKind {
    Plane,
    Sphere,
    Box,
    Heightfield,
}

#[derive(Debug, Deserialize)]
#[serde(untagged, expecting = "a number or an array [x, y, z]")]
enum ScaleDesc {
    Uniform(f32),
    PerAxis([f32; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectDesc {
    name: Option<String>,
    file: Option<String>,
    shape: Option<ShapeKind>,
    size: Option<Vec<f32>>,
    subdivisions: Option<u32>,
    radius: Option<f32>,
    segments: Option<u32>,
    amplitude: Option<f32>,
    wavelength: Option<f32>,
    translate: Option<[f32; 3]>,
    rotate_degrees: Option<[f32; 3]>,
    scale: Option<ScaleDesc>,
    material: Option<MaterialDesc>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum KindDesc {
    Diffuse,
    Unlit,
    Mirror,
    Glass,
    #[serde(rename = "thin_glass")]
    ThinGlass,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialDesc {
    kind: Option<KindDesc>,
    base_color: Option<[f32; 3]>,
    emission: Option<[f32; 3]>,
    ior: Option<f32>,
    attenuation_color: Option<[f32; 3]>,
    attenuation_distance: Option<f32>,
    checker: Option<CheckerDesc>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckerDesc {
    squares: Option<u32>,
    color_a: Option<[f32; 3]>,
    color_b: Option<[f32; 3]>,
}

// --- Loading ----------------------------------------------------------------------------------

/// Loads a scene file and everything it names, within the default [`Budget`].
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    load_scene_with_budget(path, &Budget::default())
}

/// [`load_scene`] within other limits (for trusted files larger than the defaults allow).
pub fn load_scene_with_budget(path: &Path, budget: &Budget) -> Result<Scene, SceneError> {
    let mut budget = *budget;
    let mut scene_budget = Budget { file_bytes: budget.file_bytes.min(MAX_SCENE_FILE_BYTES), ..budget };
    let bytes = read_file(path, &mut scene_budget)?;
    budget.file_bytes -= bytes.len();
    let text = String::from_utf8(bytes).map_err(|e| SceneError::Io {
        path: path.to_owned(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8: {e}")),
    })?;
    let base_dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    Loader { file: path, base_dir }.load(&text, budget)
}

/// Parses scene text; the paths it names are resolved against `base_dir` and must lie inside it.
pub fn parse_scene(text: &str, base_dir: &Path) -> Result<Scene, SceneError> {
    Loader { file: Path::new("<scene text>"), base_dir }.load(text, Budget::default())
}

struct Loader<'a> {
    /// Names the scene in messages.
    file: &'a Path,
    base_dir: &'a Path,
}

/// Checks that every component is finite and at most `max` in magnitude (and, with
/// `non_negative`, at least 0).
fn check_vec(v: &[f32], non_negative: bool, max: f32) -> bool {
    v.iter().all(|c| c.is_finite() && c.abs() <= max && (!non_negative || *c >= 0.0))
}
impl Loader<'_> {
    fn invalid(&self, message: impl std::fmt::Display) -> SceneError {
        SceneError::Invalid(format!("{}: {message}", self.file.display()))
    }

    fn color(&self, what: &str, c: [f32; 3]) -> Result<Vec3, SceneError> {
        if !check_vec(&c, true, MAX_RADIANCE) {
            return Err(self.invalid(format_args!("{what} must be finite, non-negative and at most {MAX_RADIANCE}, got {c:?}")));
        }
        Ok(Vec3::from(c))
    }

    fn point(&self, what: &str, p: [f32; 3]) -> Result<Vec3, SceneError> {
        if !check_vec(&p, false, MAX_COORDINATE) {
            return Err(self.invalid(format_args!("{what} must be finite and within ±{MAX_COORDINATE}, got {p:?}")));
        }
        Ok(Vec3::from(p))
    }

    fn load(&self, text: &str, mut budget: Budget) -> Result<Scene, SceneError> {
        let desc: SceneDesc = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => {
                    let before = &text[..span.start.min(text.len())];
                    let line = before.matches('\n').count() + 1;
                    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                    (line, column)
                }
                None => (0, 0),
            };
            SceneError::Parse { path: self.file.to_owned(), line, column, message: e.message().trim().to_owned() }
        })?;

        let mut all = MeshData::default();
        // glTF cameras of each object, world space, for `gltf_camera`.
        let mut cameras: Vec<Vec<GltfCamera>> = Vec::with_capacity(desc.object.len());
        for (i, obj) in desc.object.iter().enumerate() {
            // Charges what it makes to `budget` as it goes.
            let (mesh, cams) = self.object(i, obj, &mut budget)?;
            all.append(mesh);
            cameras.push(cams);
        }
        // Belt and braces: the per-object checks keep these, but the GPU layout relies on them.
        debug_assert!(all.triangles.len() <= MAX_TRIANGLES && all.vertices.len() <= MAX_VERTICES);

        let camera = self.camera(&desc.camera, &desc.object, &cameras)?;
        let environment = self.environment(desc.environment.as_ref(), &mut budget)?;
        if desc.light.len() > MAX_LIGHTS {
            return Err(self.invalid(format_args!(
                "{} lights given; at most {MAX_LIGHTS} directional lights are supported",
                desc.light.len()
            )));
        }
        let mut lights = Vec::with_capacity(desc.light.len());
        for (i, l) in desc.light.iter().enumerate() {
            let d = self.point(&format!("light {i}: direction"), l.direction)?;
            let Some(direction) = d.try_normalize() else {
                return Err(self.invalid(format_args!("light {i}: direction must not be zero")));
            };
            let color = self.color(&format!("light {i}: color"), l.color.unwrap_or([1.0; 3]))?;
            lights.push(DirectionalLight { direction, color });
        }
        let ambient = self.color("ambient", desc.ambient.unwrap_or([0.1; 3]))?;

        let scene = Scene {
            vertices: all.vertices,
            triangles: all.triangles,
            materials: all.materials,
            textures: all.textures,
            camera,
            environment,
            lights,
            ambient,
        };
        // What the engine checks of every scene, here too: a value that the checks above let
        // through (a glTF's emissive strength of 1e30, an EXR texel of 6e4 is fine, 3e38 not)
        // is named against its file instead of failing at `set_scene`.
        super::validate::validate_scene(&scene, self.file)?;
        Ok(scene)
    }

    /// One `[[object]]`: its geometry in world space with its material override applied, and
    /// its glTF cameras (world space) if it is a file.
    fn object(
        &self,
        i: usize,
        obj: &ObjectDesc,
        budget: &mut Budget,
    ) -> Result<(MeshData, Vec<GltfCamera>), SceneError> {
        let label = match (&obj.name, &obj.file, obj.shape) {
            (Some(n), _, _) => format!("object {i} ('{n}')"),
            (None, Some(f), _) => format!("object {i} ({f})"),
            (None, None, Some(s)) => format!("object {i} ({s:?})").to_lowercase(),
            (None, None, None) => format!("object {i}"),
        };
        let transform = self.transform(&label, obj)?;
        let (mut mesh, mut cameras) = match (&obj.file, obj.shape) {
            (Some(_), Some(_)) => {
                return Err(self.invalid(format_args!("{label}: give either `file` or `shape`, not both")))
            }
            (None, None) => return Err(self.invalid(format_args!("{label}: needs `file` (a glTF) or `shape`"))),
            (Some(file), None) => {
                self.reject_shape_keys(&label, obj, &[])?;
                let path = resolve_named(self.file, self.base_dir, file)?;
                let imported = import_gltf_charged(&path, budget)?;
                // A file of points and lines alone would render an empty scene without a word.
                if imported.mesh.triangles.is_empty() && imported.cameras.is_empty() {
                    return Err(SceneError::Unsupported {
                        path,
                        message: format!(
                            "{label}: the file has no triangles to render ({} primitives skipped: points, lines or no POSITION)",
                            imported.skipped_primitives
                        ),
                    });
                }
                let mut mesh = imported.mesh;
                // A glTF volume's attenuation distance is in the file's units: scaled with the
                // object (by the cube root of the scale's determinant), so that it looks the same.
                let k = transform.determinant().abs().cbrt();
                if k != 1.0 && k.is_finite() && k > 0.0 {
                    for m in &mut mesh.materials {
                        for c in &mut m.absorption[..3] {
                            *c /= k;
                        }
                    }
                }
                (mesh, imported.cameras)
            }
            (None, Some(shape)) => {
                let mesh = self.shape(&label, shape, obj, budget)?;
                budget.charge(mesh.vertices.len(), mesh.triangles.len());
                (mesh, Vec::new())
            }
        };
        if let Some(m) = &obj.material {
            self.override_materials(&label, m, &mut mesh, budget)?;
        }
        if transform != Mat4::IDENTITY {
            mesh.transform(transform);
            for c in &mut cameras {
                c.world = transform * c.world;
            }
        }
        if let Some(v) = mesh.first_non_finite() {
            return Err(SceneError::NonFinite {
                path: self.file.to_owned(),
                what: format!("{label}: vertex {v} after the object transform"),
            });
        }
        if let Some(v) = mesh.first_beyond(MAX_COORDINATE) {
            return Err(self.invalid(format_args!(
                "{label}: vertex {v} lies at {:?} after the object transform, beyond ±{MAX_COORDINATE} m",
                &mesh.vertices[v].pos_u[..3]
            )));
        }
        Ok((mesh, cameras))
    }

    fn transform(&self, label: &str, obj: &ObjectDesc) -> Result<Mat4, SceneError> {
        let t = self.point(&format!("{label}: translate"), obj.translate.unwrap_or([0.0; 3]))?;
        let r = self.point(&format!("{label}: rotate_degrees"), obj.rotate_degrees.unwrap_or([0.0; 3]))?;
        let s = match obj.scale {
            None => Vec3::ONE,
            Some(ScaleDesc::Uniform(s)) => Vec3::splat(s),
            Some(ScaleDesc::PerAxis(s)) => Vec3::from(s),
        };
        if !s.is_finite() || s.abs().min_element() < 1e-12 || s.abs().max_element() > MAX_SCALE {
            return Err(self.invalid(format_args!("{label}: scale must be finite, non-zero and at most {MAX_SCALE}, got {s}")));
        }
        let rotation = Quat::from_rotation_z(r.z.to_radians())
            * Quat::from_rotation_y(r.y.to_radians())
            * Quat::from_rotation_x(r.x.to_radians());
        Ok(Mat4::from_scale_rotation_translation(s, rotation, t))
    }

    /// Errors for every shape parameter given that the object's kind does not use.
    fn reject_shape_keys(&self, label: &str, obj: &ObjectDesc, allowed: &[&str]) -> Result<(), SceneError> {
        let given = [
            ("size", obj.size.is_some()),
            ("subdivisions", obj.subdivisions.is_some()),
            ("radius", obj.radius.is_some()),
            ("segments", obj.segments.is_some()),
            ("amplitude", obj.amplitude.is_some()),
            ("wavelength", obj.wavelength.is_some()),
        ];
        for (key, present) in given {
            if present && !allowed.contains(&key) {
                let kind = match obj.shape {
                    Some(s) => format!("a {s:?}").to_lowercase(),
                    None => "a glTF file object".into(),
                };
                return Err(self.invalid(format_args!("{label}: `{key}` does not apply to {kind}")));
            }
        }
        Ok(())
    }

    fn positive(&self, label: &str, key: &str, v: f32) -> Result<f32, SceneError> {
        if !(v.is_finite() && v > 0.0) {
            return Err(self.invalid(format_args!("{label}: {key} must be finite and > 0, got {v}")));
        }
        Ok(v)
    }

    fn size<const N: usize>(&self, label: &str, obj: &ObjectDesc, default: [f32; N]) -> Result<[f32; N], SceneError> {
        let Some(size) = &obj.size else { return Ok(default) };
        let Ok(size) = <[f32; N]>::try_from(size.as_slice()) else {
            return Err(self.invalid(format_args!("{label}: size needs {N} numbers, got {}", size.len())));
        };
        for s in size {
            self.positive(label, "every size component", s)?;
        }
        Ok(size)
    }

    fn count(&self, label: &str, key: &str, v: Option<u32>, default: u32, min: u32) -> Result<u32, SceneError> {
        let v = v.unwrap_or(default);
        if !(min..=MAX_SUBDIVISIONS).contains(&v) {
            return Err(self.invalid(format_args!("{label}: {key} must be in {min}..={MAX_SUBDIVISIONS}, got {v}")));
        }
        Ok(v)
    }

    fn shape(&self, label: &str, shape: ShapeKind, obj: &ObjectDesc, budget: &Budget) -> Result<MeshData, SceneError> {
        let fits = |(v, t): (usize, usize)| -> Result<(), SceneError> {
            if budget.fits(v, t) {
                Ok(())
            } else {
                Err(SceneError::TooLarge {
                    path: self.file.to_owned(),
                    message: format!(
                        "{label}: {v} vertices and {t} triangles more would exceed the scene limits ({MAX_VERTICES} vertices, {MAX_TRIANGLES} triangles)"
                    ),
                })
            }
        };
        Ok(match shape {
            ShapeKind::Plane => {
                self.reject_shape_keys(label, obj, &["size", "subdivisions"])?;
                let size = self.size(label, obj, [1.0, 1.0])?;
                let n = self.count(label, "subdivisions", obj.subdivisions, 1, 1)?;
                fits(shapes::grid_counts(n))?;
                shapes::plane(Vec2::from(size), n)
            }
            ShapeKind::Heightfield => {
                self.reject_shape_keys(label, obj, &["size", "subdivisions", "amplitude", "wavelength"])?;
                let size = self.size(label, obj, [1.0, 1.0])?;
                let n = self.count(label, "subdivisions", obj.subdivisions, 64, 1)?;
                let amplitude = obj.amplitude.unwrap_or(0.02);
                if !(amplitude.is_finite() && amplitude >= 0.0) {
                    return Err(
                        self.invalid(format_args!("{label}: amplitude must be finite and >= 0, got {amplitude}"))
                    );
                }
                let wavelength = self.positive(label, "wavelength", obj.wavelength.unwrap_or(0.5))?;
                fits(shapes::grid_counts(n))?;
                shapes::heightfield(Vec2::from(size), n, shapes::Waves { amplitude, wavelength })
            }
            ShapeKind::Sphere => {
                self.reject_shape_keys(label, obj, &["radius", "segments"])?;
                let radius = self.positive(label, "radius", obj.radius.unwrap_or(0.5))?;
                let segments = self.count(label, "segments", obj.segments, 48, 3)?;
                fits(shapes::sphere_counts(segments))?;
                shapes::sphere(radius, segments)
            }
            ShapeKind::Box => {
                self.reject_shape_keys(label, obj, &["size"])?;
                let size = self.size(label, obj, [1.0, 1.0, 1.0])?;
                fits((24, 12))?;
                shapes::cuboid(Vec3::from(size))
            }
        })
    }

    fn override_materials(
        &self,
        label: &str,
        m: &MaterialDesc,
        mesh: &mut MeshData,
        budget: &mut Budget,
    ) -> Result<(), SceneError> {
        let base_color = m.base_color.map(|c| self.color(&format!("{label}: material base_color"), c)).transpose()?;
        let emission = m.emission.map(|c| self.color(&format!("{label}: material emission"), c)).transpose()?;
        if let Some(ior) = m.ior {
            if !(ior.is_finite() && (1.0..=MAX_IOR).contains(&ior)) {
                return Err(self.invalid(format_args!("{label}: material ior must be in [1, {MAX_IOR}], got {ior}")));
            }
        }
        // A volume's absorption (KHR_materials_volume's terms), for `kind = "glass"` alone.
        let absorption = match (m.attenuation_color, m.attenuation_distance) {
            (None, None) => None,
            (c, d) => {
                if m.kind != Some(KindDesc::Glass) {
                    return Err(self.invalid(format_args!(
                        "{label}: attenuation_color and attenuation_distance need kind = \"glass\" (a volume)"
                    )));
                }
                let c = c.unwrap_or([1.0; 3]);
                if !c.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)) {
                    return Err(self.invalid(format_args!("{label}: material attenuation_color must lie in [0, 1], got {c:?}")));
                }
                let d = d.unwrap_or(f32::INFINITY);
                if d.is_nan() || d <= 0.0 {
                    return Err(self.invalid(format_args!("{label}: material attenuation_distance must be positive, got {d}")));
                }
                Some(Material::absorption_from_attenuation(Vec3::from(c), d))
            }
        };
        let texture = match &m.checker {
            None => None,
            Some(c) => {
                let squares = c.squares.unwrap_or(8);
                if !(1..=1024).contains(&squares) {
                    return Err(
                        self.invalid(format_args!("{label}: checker squares must be in 1..=1024, got {squares}"))
                    );
                }
                let a = self.color(&format!("{label}: checker color_a"), c.color_a.unwrap_or([0.8; 3]))?;
                let b = self.color(&format!("{label}: checker color_b"), c.color_b.unwrap_or([0.2; 3]))?;
                let texels = (checker_size(squares) as usize).pow(2);
                budget
                    .take("texels", texels, &format!("{label}: a checker texture's texels"))
                    .map_err(|message| SceneError::TooLarge { path: self.file.to_owned(), message })?;
                mesh.textures.push(checker(squares, a, b));
                Some(mesh.textures.len() as u32 - 1)
            }
        };
        for mat in &mut mesh.materials {
            if let Some(kind) = m.kind {
                mat.kind = match kind {
                    KindDesc::Diffuse => MaterialKind::Diffuse,
                    KindDesc::Unlit => MaterialKind::Unlit,
                    KindDesc::Mirror => MaterialKind::Mirror,
                    KindDesc::Glass | KindDesc::ThinGlass => MaterialKind::Refractor,
                } as u32;
                // "glass" is a volume, "thin_glass" a thin wall, whatever the file said.
                if kind == KindDesc::ThinGlass {
                    mat.flags |= Material::FLAG_THIN;
                    mat.absorption[..3].fill(0.0);
                } else {
                    mat.flags &= !Material::FLAG_THIN;
                }
            }
            if let Some(a) = absorption {
                mat.absorption[..3].copy_from_slice(&a.to_array());
            }
            if let Some(t) = texture {
                mat.base_color_texture = t;
                mat.base_color = [1.0; 4];
            }
            if let Some(c) = base_color {
                mat.base_color = [c.x, c.y, c.z, 1.0];
            }
            if let Some(e) = emission {
                mat.emission = [e.x, e.y, e.z, 0.0];
            }
            if let Some(ior) = m.ior {
                mat.ior = ior;
            }
        }
        Ok(())
    }

    fn camera(
        &self,
        c: &CameraDesc,
        objects: &[ObjectDesc],
        cameras: &[Vec<GltfCamera>],
    ) -> Result<Camera, SceneError> {
        let yfov_override = match c.yfov_degrees {
            Some(d) if !(d.is_finite() && d > 0.0 && d < 180.0) => {
                return Err(self.invalid(format_args!("camera: yfov_degrees must be in (0, 180), got {d}")));
            }
            d => d.map(f32::to_radians),
        };
        let (mut camera, look_at_distance) = match (&c.gltf_camera, c.position, c.target) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(self.invalid("camera: give either position/target or gltf_camera, not both"));
            }
            (Some(g), None, None) => {
                if c.up.is_some() {
                    return Err(self.invalid("camera: `up` applies to a position/target camera, not to gltf_camera"));
                }
                (self.gltf_camera(g, objects, cameras, yfov_override)?, None)
            }
            (None, Some(position), Some(target)) => {
                let position = self.point("camera: position", position)?;
                let target = self.point("camera: target", target)?;
                let up = self.point("camera: up", c.up.unwrap_or([0.0, 1.0, 0.0]))?;
                let Some(yfov) = yfov_override else {
                    return Err(self.invalid("camera: yfov_degrees is required with position/target"));
                };
                let distance = (target - position).length();
                if !distance.is_finite() || distance <= 1e-6 {
                    return Err(self.invalid("camera: position and target coincide"));
                }
                let forward = (target - position) / distance;
                if forward.cross(up).length() < 1e-6 {
                    return Err(self.invalid("camera: `up` is parallel to the view direction (or zero)"));
                }
                (Camera::look_at(position, target, up, yfov), Some(distance))
            }
            (None, _, _) => {
                return Err(self.invalid("camera: needs position and target (and yfov_degrees), or gltf_camera"));
            }
        };

        camera.aperture = match (c.aperture_radius, c.f_number, c.focal_length_mm) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(self.invalid("camera: give aperture_radius or f_number + focal_length_mm, not both"));
            }
            (Some(r), None, None) => {
                if !(r.is_finite() && (0.0..=MAX_APERTURE_RADIUS).contains(&r)) {
                    return Err(self.invalid(format_args!("camera: aperture_radius must be in [0, {MAX_APERTURE_RADIUS}] m, got {r}")));
                }
                Aperture::Radius(r)
            }
            (None, Some(n), Some(f)) => {
                if !(n.is_finite() && n > 0.0) {
                    return Err(self.invalid(format_args!("camera: f_number must be finite and > 0, got {n}")));
                }
                if !(f.is_finite() && f > 0.0) {
                    return Err(self.invalid(format_args!("camera: focal_length_mm must be finite and > 0, got {f}")));
                }
                let a = Aperture::FNumber { f_number: n, focal_length: f / 1000.0 };
                if !(a.radius() <= MAX_APERTURE_RADIUS) {
                    return Err(self.invalid(format_args!(
                        "camera: f_number {n} and focal_length_mm {f} make a lens radius of {} m, over {MAX_APERTURE_RADIUS} m",
                        a.radius()
                    )));
                }
                a
            }
            (None, Some(_), None) | (None, None, Some(_)) => {
                return Err(self.invalid("camera: f_number and focal_length_mm go together"));
            }
            (None, None, None) => Aperture::Radius(0.0),
        };

        camera.focus = match (c.focus_distance, c.focus_pixel) {
            (Some(_), Some(_)) => return Err(self.invalid("camera: give focus_distance or focus_pixel, not both")),
            (Some(d), None) => {
                if !(d.is_finite() && d > 0.0 && d <= MAX_COORDINATE) {
                    return Err(self.invalid(format_args!("camera: focus_distance must be in (0, {MAX_COORDINATE}] m, got {d}")));
                }
                Focus::Distance(d)
            }
            (None, Some([x, y])) => {
                if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
                    return Err(
                        self.invalid(format_args!("camera: focus_pixel must be finite and >= 0, got [{x}, {y}]"))
                    );
                }
                Focus::Pixel { x, y }
            }
            (None, None) => match look_at_distance {
                Some(d) => Focus::Distance(d),
                None if camera.aperture.radius() == 0.0 => Focus::Distance(1.0),
                None => {
                    return Err(
                        self.invalid("camera: a gltf_camera with a lens aperture needs focus_distance or focus_pixel")
                    )
                }
            },
        };
        Ok(camera)
    }

    fn gltf_camera(
        &self,
        g: &GltfCameraDesc,
        objects: &[ObjectDesc],
        cameras: &[Vec<GltfCamera>],
        yfov_override: Option<f32>,
    ) -> Result<Camera, SceneError> {
        let Some(obj) = objects.get(g.object) else {
            return Err(self.invalid(format_args!(
                "camera: gltf_camera object {} does not exist ({} objects)",
                g.object,
                objects.len()
            )));
        };
        let Some(file) = &obj.file else {
            return Err(
                self.invalid(format_args!("camera: gltf_camera object {} is a shape, not a glTF file", g.object))
            );
        };
        let list = &cameras[g.object];
        let found = match &g.name {
            Some(name) => list.iter().find(|c| c.name.as_deref() == Some(name.as_str())),
            None => list.first(),
        };
        let Some(cam) = found else {
            let names: Vec<&str> = list.iter().map(|c| c.name.as_deref().unwrap_or("<unnamed>")).collect();
            return Err(self.invalid(format_args!(
                "camera: {file} has no camera node{} (camera nodes: {})",
                g.name.as_ref().map(|n| format!(" named '{n}'")).unwrap_or_default(),
                if names.is_empty() { "none".into() } else { names.join(", ") }
            )));
        };
        let path = self.base_dir.join(file);
        let yfov = match (yfov_override, cam.yfov) {
            (Some(y), _) => y,
            (None, Some(y)) if y.is_finite() && y > 0.0 && y < std::f32::consts::PI => y,
            (None, Some(y)) => {
                return Err(self.invalid(format_args!("camera: the glTF camera's yfov {y} rad is not in (0, pi)")));
            }
            (None, None) => {
                return Err(SceneError::Unsupported {
                    path,
                    message: "the camera is orthographic; only perspective (thin-lens) cameras are supported".into(),
                })
            }
        };
        if !cam.world.is_finite() {
            return Err(SceneError::NonFinite { path, what: format!("camera node {} transform", cam.node) });
        }
        let (position, forward, up) = cam.frame();
        if forward == Vec3::ZERO || up == Vec3::ZERO {
            return Err(self.invalid(format_args!(
                "camera: the transform of camera node {} in {file} is degenerate (zero scale)",
                cam.node
            )));
        }
        Ok(Camera { position, forward, up, yfov, aperture: Aperture::Radius(0.0), focus: Focus::Distance(1.0) })
    }

    fn environment(&self, e: Option<&EnvironmentDesc>, budget: &mut Budget) -> Result<Environment, SceneError> {
        let Some(e) = e else {
            return Ok(Environment::Gradient {
                zenith: Vec3::new(0.25, 0.45, 0.85),
                horizon: Vec3::new(0.85, 0.9, 0.95),
                ground: Vec3::new(0.35, 0.3, 0.25),
            });
        };
        let given = [
            ("color", e.color.is_some()),
            ("zenith", e.zenith.is_some()),
            ("horizon", e.horizon.is_some()),
            ("ground", e.ground.is_some()),
            ("file", e.file.is_some()),
            ("scale", e.scale.is_some()),
        ];
        let (allowed, required): (&[&str], &[&str]) = match e.kind {
            EnvironmentKind::Constant => (&["color"], &["color"]),
            EnvironmentKind::Gradient => (&["zenith", "horizon", "ground"], &["zenith", "horizon", "ground"]),
            EnvironmentKind::Latlong => (&["file", "scale"], &["file"]),
        };
        let kind = format!("{:?}", e.kind).to_lowercase();
        for (key, present) in given {
            if present && !allowed.contains(&key) {
                return Err(self.invalid(format_args!("environment: `{key}` does not apply to type \"{kind}\"")));
            }
        }
        for (key, present) in given {
            if !present && required.contains(&key) {
                return Err(self.invalid(format_args!("environment: type \"{kind}\" needs `{key}`")));
            }
        }
        Ok(match e.kind {
            EnvironmentKind::Constant => Environment::Constant(self.color("environment color", e.color.unwrap())?),
            EnvironmentKind::Gradient => Environment::Gradient {
                zenith: self.color("environment zenith", e.zenith.unwrap())?,
                horizon: self.color("environment horizon", e.horizon.unwrap())?,
                ground: self.color("environment ground", e.ground.unwrap())?,
            },
            EnvironmentKind::Latlong => {
                let scale = e.scale.unwrap_or(1.0);
                if !(scale.is_finite() && (0.0..=MAX_RADIANCE).contains(&scale)) {
                    return Err(self.invalid(format_args!("environment: scale must be in [0, {MAX_RADIANCE}], got {scale}")));
                }
                let (width, height, texels) = load_exr(&resolve_named(self.file, self.base_dir, e.file.as_ref().unwrap())?, budget)?;
                Environment::LatLong { width, height, texels, scale }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use crate::scene::test_util::{temp_dir, Doc};
    use crate::scene::{Material, Texture};
    use glam::Vec4;
    use serde_json::json;

    fn scenes_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes")
    }

    /// What every loaded scene guarantees to the GPU upload.
    fn check_invariants(s: &Scene) {
        let n = s.vertices.len() as u32;
        for t in &s.triangles {
            assert!(t.v.iter().all(|&i| i < n));
            assert!((t.material as usize) < s.materials.len());
        }
        for v in &s.vertices {
            assert!(v.pos_u.iter().chain(&v.normal_v).all(|c| c.is_finite()));
            let len = Vec4::from(v.normal_v).truncate().length();
            assert!((len - 1.0).abs() < 1e-3, "normal length {len}");
        }
        for m in &s.materials {
            let t = m.base_color_texture;
            assert!(t == Material::NO_TEXTURE || (t as usize) < s.textures.len());
        }
        for t in &s.textures {
            assert_eq!(t.texels.len(), (t.width * t.height) as usize);
        }
        assert!(s.lights.len() <= MAX_LIGHTS);
        assert!((s.camera.forward.length() - 1.0).abs() < 1e-5);
        assert!(s.camera.forward.dot(s.camera.up).abs() < 1e-5);
    }

    fn count_tris(s: &Scene, kind: MaterialKind) -> usize {
        s.triangles.iter().filter(|t| s.materials[t.material as usize].kind() == kind).count()
    }

    /// A scene text with the given camera and the rest of the file.
    fn with_camera(camera: &str, rest: &str) -> String {
        format!("[camera]\n{camera}\n{rest}")
    }

    const LOOK: &str = "position = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = 45";

    fn parse(text: &str) -> Result<Scene, SceneError> {
        parse_scene(text, &scenes_dir())
    }

    fn invalid(text: &str) -> String {
        match parse(text) {
            Err(SceneError::Invalid(m)) => m,
            Err(e) => panic!("expected Invalid, got {e:?}"),
            Ok(_) => panic!("expected Invalid, got a scene"),
        }
    }

    #[test]
    fn bundled_glass_scenes() {
        let load = |name: &str| {
            let s = load_scene(&scenes_dir().join(name)).unwrap();
            check_invariants(&s);
            s
        };
        let volume = |m: &Material| m.kind() == MaterialKind::Refractor && !m.is_thin();
        // The glass dragon's own volume: attenuationColor [1, 0.85, 0.45] after 0.5 file units,
        // scaled 0.8 with the object: sigma = -ln(c) / 0.4.
        let s = load("glass_dragon.toml");
        let dragon = s.materials.iter().find(|m| volume(m) && m.absorption[2] > 0.0).expect("the amber dragon");
        assert_eq!(dragon.absorption[0], 0.0);
        assert!((dragon.absorption[2] - -(0.45f32.ln()) / 0.4).abs() < 1e-4, "{:?}", dragon.absorption);
        let s = load("glass_spheres.toml");
        assert!(s.materials.iter().any(Material::is_thin) && s.materials.iter().filter(|m| volume(m)).count() == 2);
        assert!(load("thin_glass.toml").materials.iter().filter(|m| m.is_thin()).count() == 2);
        assert!(load("mirror_corridor.toml").materials.iter().filter(|m| m.kind() == MaterialKind::Mirror).count() == 2);
        // Khronos's samples: volumes and thin walls; thin walls with MASK cut-outs.
        let s = load("attenuation_test.toml");
        assert!(s.materials.iter().any(Material::is_thin) && s.materials.iter().any(volume));
        let s = load("transmission_test.toml");
        assert!(s.materials.iter().filter(|m| m.kind() == MaterialKind::Refractor).all(Material::is_thin));
        assert!(s.materials.iter().any(|m| m.is_thin() && m.flags & Material::FLAG_ALPHA_MASK != 0));
    }

    #[test]
    fn bundled_teapot_scene() {
        let s = load_scene(&scenes_dir().join("teapot_mirror.toml")).unwrap();
        check_invariants(&s);
        assert_eq!(count_tris(&s, MaterialKind::Mirror), 6320, "the teapot, and only it, is a mirror");
        assert!(count_tris(&s, MaterialKind::Diffuse) > 0);
        assert_eq!(s.lights.len(), 1);
        assert!(matches!(s.environment, Environment::Gradient { .. }));
        assert!(s.camera.aperture.radius() > 0.0);
        assert_eq!(s.textures.len(), 1, "the checkerboard");
        // The teapot sits on the floor, about 0.9 m wide.
        let mirror: Vec<Vec3> = s
            .triangles
            .iter()
            .filter(|t| s.materials[t.material as usize].kind() == MaterialKind::Mirror)
            .flat_map(|t| t.v.map(|i| Vec4::from(s.vertices[i as usize].pos_u).truncate()))
            .collect();
        let lo = mirror.iter().fold(Vec3::INFINITY, |a, &b| a.min(b));
        let hi = mirror.iter().fold(Vec3::NEG_INFINITY, |a, &b| a.max(b));
        assert!(lo.y.abs() < 1e-3 && (0.75..1.0).contains(&(hi - lo).max_element()), "{lo} .. {hi}");
        // The focus is the target's distance.
        assert!(matches!(s.camera.focus, Focus::Distance(d) if (d - Vec3::new(0.0, 0.43, 2.1).length()).abs() < 1e-4));
    }

    #[test]
    fn bundled_water_scene() {
        let s = load_scene(&scenes_dir().join("water.toml")).unwrap();
        check_invariants(&s);
        assert_eq!(count_tris(&s, MaterialKind::Refractor), 2 * 160 * 160, "the water, and only it, refracts");
        let water = s.materials.iter().find(|m| m.kind() == MaterialKind::Refractor).unwrap();
        assert_eq!(water.ior, 1.33);
        // Objects both below the water surface (0.55 m) and above it.
        let ys: Vec<f32> = s.vertices.iter().map(|v| v.pos_u[1]).collect();
        assert!(ys.iter().any(|&y| y < 0.3) && ys.iter().any(|&y| y > 1.2));
    }

    #[test]
    fn bundled_dragon_scene() {
        let s = load_scene(&scenes_dir().join("dragon_mirror.toml")).unwrap();
        check_invariants(&s);
        assert_eq!(count_tris(&s, MaterialKind::Mirror), 93600);
        assert_eq!(s.camera.aperture, Aperture::FNumber { f_number: 1.4, focal_length: 0.05 });
    }

    #[test]
    fn bundled_sphere_scene_has_one_mirror_and_only_unlit_else() {
        let s = load_scene(&scenes_dir().join("sphere_mirror.toml")).unwrap();
        check_invariants(&s);
        assert!(matches!(s.environment, Environment::Constant(_)));
        let mirrors = s.materials.iter().filter(|m| m.kind() == MaterialKind::Mirror).count();
        assert_eq!(mirrors, 1);
        assert_eq!(count_tris(&s, MaterialKind::Mirror) + count_tris(&s, MaterialKind::Unlit), s.triangles.len());
        // Everything else matches the teapot scene.
        let t = load_scene(&scenes_dir().join("teapot_mirror.toml")).unwrap();
        assert_eq!(s.camera, t.camera);
    }

    #[test]
    fn f_number_gives_the_lens_radius() {
        let s = parse(&with_camera(&format!("{LOOK}\nf_number = 2.0\nfocal_length_mm = 50"), "")).unwrap();
        assert!((s.camera.aperture.radius() - 0.0125).abs() < 1e-7);
        let s = parse(&with_camera(&format!("{LOOK}\naperture_radius = 0.03"), "")).unwrap();
        assert_eq!(s.camera.aperture.radius(), 0.03);
        let s = parse(&with_camera(LOOK, "")).unwrap();
        assert_eq!(s.camera.aperture.radius(), 0.0, "pinhole by default");
        assert!(invalid(&with_camera(&format!("{LOOK}\nf_number = 2.0"), "")).contains("go together"));
        assert!(invalid(&with_camera(&format!("{LOOK}\nf_number = 0\nfocal_length_mm = 50"), "")).contains("f_number"));
        assert!(invalid(&with_camera(&format!("{LOOK}\naperture_radius = -1"), "")).contains("aperture_radius"));
    }

    #[test]
    fn camera_focus_and_defaults() {
        let s = parse(&with_camera(LOOK, "")).unwrap();
        assert_eq!(s.camera.focus, Focus::Distance(10f32.sqrt()));
        assert_eq!(s.ambient, Vec3::splat(0.1));
        assert!(matches!(s.environment, Environment::Gradient { .. }));
        assert!(s.triangles.is_empty());
        let s = parse(&with_camera(&format!("{LOOK}\nfocus_pixel = [400, 300.5]"), "")).unwrap();
        assert_eq!(s.camera.focus, Focus::Pixel { x: 400.0, y: 300.5 });
        let s = parse(&with_camera(&format!("{LOOK}\nfocus_distance = 2.5"), "")).unwrap();
        assert_eq!(s.camera.focus, Focus::Distance(2.5));
        assert!((s.camera.yfov - 45f32.to_radians()).abs() < 1e-7);
        assert!(invalid(&with_camera(&format!("{LOOK}\nfocus_distance = 2\nfocus_pixel = [1, 1]"), ""))
            .contains("not both"));
        assert!(invalid(&with_camera(&format!("{LOOK}\nfocus_distance = 0"), "")).contains("focus_distance"));
        assert!(invalid(&with_camera(&format!("{LOOK}\nfocus_pixel = [-1, 0]"), "")).contains("focus_pixel"));
        assert!(invalid(&with_camera(&format!("{LOOK}\nup = [0, -1, -3]"), "")).contains("parallel"));
        assert!(invalid(&with_camera("position = [1, 1, 1]\ntarget = [1, 1, 1]\nyfov_degrees = 40", ""))
            .contains("coincide"));
        assert!(invalid(&with_camera("position = [0, 1, 1]\ntarget = [0, 0, 0]", "")).contains("yfov_degrees"));
        assert!(invalid(&with_camera("yfov_degrees = 40", "")).contains("needs position"));
    }

    #[test]
    fn negative_or_flat_fov_is_invalid() {
        for fov in ["-10", "0", "180", "200", "nan", "inf"] {
            let text = with_camera(&format!("position = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = {fov}"), "");
            assert!(invalid(&text).contains("yfov_degrees"), "{fov}");
        }
    }

    #[test]
    fn more_than_four_lights_is_invalid() {
        let light = "[[light]]\ndirection = [0, 1, 0]\n";
        assert_eq!(parse(&with_camera(LOOK, &light.repeat(4))).unwrap().lights.len(), 4);
        assert!(invalid(&with_camera(LOOK, &light.repeat(5))).contains("5 lights"));
        // Directions are normalised; zero is refused.
        let s = parse(&with_camera(LOOK, "[[light]]\ndirection = [0, 3, 4]\ncolor = [2, 2, 2]")).unwrap();
        assert!((s.lights[0].direction - Vec3::new(0.0, 0.6, 0.8)).length() < 1e-6);
        assert_eq!(s.lights[0].color, Vec3::splat(2.0));
        assert!(invalid(&with_camera(LOOK, "[[light]]\ndirection = [0, 0, 0]")).contains("zero"));
        assert!(invalid(&with_camera(LOOK, "[[light]]\ndirection = [0, 1, 0]\ncolor = [-1, 0, 0]")).contains("color"));
    }

    #[test]
    fn unknown_key_is_a_parse_error_with_its_line() {
        let text = with_camera(LOOK, "\n[[object]]\nshape = \"sphere\"\nradius = 1\nraduis = 2\n");
        match parse(&text) {
            Err(SceneError::Parse { line, message, .. }) => {
                assert_eq!(line, 9, "{message}");
                assert!(message.contains("raduis"), "{message}");
            }
            other => panic!("expected Parse, got {other:?}"),
        }
        // Also: a typo at the top level, in the camera, a wrong type, a bad enum value, bad TOML.
        for text in [
            format!("ambiant = [0, 0, 0]\n{}", with_camera(LOOK, "")),
            with_camera(&format!("{LOOK}\nfov = 3"), ""),
            with_camera("position = [0, 1]\ntarget = [0, 0, 0]\nyfov_degrees = 45", ""),
            with_camera(LOOK, "[[object]]\nshape = \"cone\""),
            with_camera(LOOK, "[environment]\ntype = \"constant\"\ncolour = [1, 1, 1]"),
            with_camera(LOOK, "[[object]]\nshape = \"sphere\"\nmaterial = { kind = \"metal\" }"),
            "[camera\n".to_string(),
            String::new(),
        ] {
            assert!(matches!(parse(&text), Err(SceneError::Parse { .. })), "{text}");
        }
    }

    #[test]
    fn missing_files_are_io_errors() {
        let e = load_scene(&scenes_dir().join("no_such_scene.toml")).unwrap_err();
        assert!(matches!(e, SceneError::Io { .. }), "{e}");
        assert!(e.to_string().contains("no_such_scene.toml"), "{e}");
        let e = parse(&with_camera(LOOK, "[[object]]\nfile = \"assets/missing.glb\"")).unwrap_err();
        assert!(matches!(e, SceneError::Io { .. }), "{e}");
        let e = parse(&with_camera(LOOK, "[environment]\ntype = \"latlong\"\nfile = \"missing.exr\"")).unwrap_err();
        assert!(matches!(e, SceneError::Io { .. }), "{e}");
    }

    fn vertex_pos(s: &Scene, i: usize) -> Vec3 {
        Vec4::from(s.vertices[i].pos_u).truncate()
    }

    fn vertex_normal(s: &Scene, i: usize) -> Vec3 {
        Vec4::from(s.vertices[i].normal_v).truncate()
    }

    #[test]
    fn object_transforms_move_vertices_and_normals() {
        // A 2 x 2 plane: vertex 0 at (-1, 0, -1), normal +Y.
        let plane = |extra: &str| {
            parse(&with_camera(LOOK, &format!("[[object]]\nshape = \"plane\"\nsize = [2, 2]\n{extra}"))).unwrap()
        };
        let s = plane("translate = [1, 2, 3]");
        assert_eq!(vertex_pos(&s, 0), Vec3::new(0.0, 2.0, 2.0));
        // Rotation about X by 90 degrees: +Y -> +Z, (-1, 0, -1) -> (-1, 1, 0).
        let s = plane("rotate_degrees = [90, 0, 0]");
        assert!((vertex_normal(&s, 0) - Vec3::Z).length() < 1e-6);
        assert!((vertex_pos(&s, 0) - Vec3::new(-1.0, 1.0, 0.0)).length() < 1e-6);
        // X first, then Y: +Y -> +Z -> +X.
        let s = plane("rotate_degrees = [90, 90, 0]");
        assert!((vertex_normal(&s, 0) - Vec3::X).length() < 1e-6, "{}", vertex_normal(&s, 0));
        // Then Z: +X -> +Y.
        let s = plane("rotate_degrees = [90, 90, 90]");
        assert!((vertex_normal(&s, 0) - Vec3::Y).length() < 1e-6, "{}", vertex_normal(&s, 0));
        // Scale first, then rotate, then translate.
        let s = plane("scale = [3, 1, 1]\nrotate_degrees = [0, 90, 0]\ntranslate = [0, 5, 0]");
        // (-1, 0, -1) -> (-3, 0, -1) -> rotated about Y by 90: (x, z) -> (z, -x) = (-1, 0, 3) -> (-1, 5, 3).
        assert!((vertex_pos(&s, 0) - Vec3::new(-1.0, 5.0, 3.0)).length() < 1e-5, "{}", vertex_pos(&s, 0));
        // Non-uniform scale of a sphere: normals by the inverse transpose stay perpendicular to
        // the ellipsoid x^2/4 + y^2 + z^2 = r^2, whose gradient is (x/4, y, z).
        let s =
            parse(&with_camera(LOOK, "[[object]]\nshape = \"sphere\"\nradius = 1\nsegments = 16\nscale = [2, 1, 1]"))
                .unwrap();
        for i in 0..s.vertices.len() {
            let p = vertex_pos(&s, i);
            let expect = Vec3::new(p.x / 4.0, p.y, p.z).normalize();
            assert!((vertex_normal(&s, i) - expect).length() < 1e-4, "{p}: {}", vertex_normal(&s, i));
        }
        // A glTF object: its own node transform, then the object's.
        let dir = temp_dir("object_transform");
        let mut doc = Doc::quad();
        doc.json["nodes"][0]["translation"] = json!([0.0, 1.0, 0.0]);
        doc.write_gltf(&dir, "quad.gltf");
        let s = parse_scene(
            &with_camera(LOOK, "[[object]]\nfile = \"quad.gltf\"\nscale = 2\ntranslate = [10, 0, 0]"),
            &dir,
        )
        .unwrap();
        // Quad vertex 2 = (1, 0, 1) -> node: (1, 1, 1) -> scale: (2, 2, 2) -> (12, 2, 2).
        assert_eq!(vertex_pos(&s, 2), Vec3::new(12.0, 2.0, 2.0));
        let _ = std::fs::remove_dir_all(&dir);
        // A zero scale would flatten normals into nothing.
        assert!(invalid(&with_camera(LOOK, "[[object]]\nshape = \"box\"\nscale = [1, 0, 1]")).contains("scale"));
    }

    #[test]
    fn glass_kinds_and_attenuation_keys() {
        let s = parse(&with_camera(
            LOOK,
            "[[object]]\nshape = \"box\"\nmaterial = { kind = \"glass\", attenuation_color = [0.5, 1, 0.25], attenuation_distance = 2 }\n\
             [[object]]\nshape = \"box\"\nmaterial = { kind = \"thin_glass\", base_color = [0.9, 0.8, 0.7] }\n\
             [[object]]\nshape = \"box\"\nscale = 2\nmaterial = { kind = \"glass\" }",
        ))
        .unwrap();
        let m = &s.materials;
        assert_eq!((m[0].kind(), m[0].is_thin()), (MaterialKind::Refractor, false));
        let want = [0.5f32.ln() / -2.0, 0.0, 0.25f32.ln() / -2.0];
        for k in 0..3 {
            assert!((m[0].absorption[k] - want[k]).abs() < 1e-6);
        }
        assert!(m[1].is_thin() && m[1].kind() == MaterialKind::Refractor);
        assert!(!m[2].is_thin() && m[2].absorption[..3] == [0.0; 3]);
        for (bad, says) in [
            ("{ kind = \"mirror\", attenuation_distance = 1 }", "need kind = \"glass\""),
            ("{ attenuation_color = [0.5, 0.5, 0.5] }", "need kind = \"glass\""),
            ("{ kind = \"thin_glass\", attenuation_distance = 1 }", "need kind = \"glass\""),
            ("{ kind = \"glass\", attenuation_distance = 0 }", "attenuation_distance must be positive"),
            ("{ kind = \"glass\", attenuation_distance = -1 }", "attenuation_distance must be positive"),
            ("{ kind = \"glass\", attenuation_distance = nan }", "attenuation_distance must be positive"),
            ("{ kind = \"glass\", attenuation_color = [1.5, 0, 0] }", "attenuation_color must lie in [0, 1]"),
            ("{ kind = \"glass\", attenuation_color = [nan, 0, 0] }", "attenuation_color must lie in [0, 1]"),
        ] {
            let e = invalid(&with_camera(LOOK, &format!("[[object]]\nshape = \"box\"\nmaterial = {bad}")));
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn materials_override_and_checker() {
        let s = parse(&with_camera(
            LOOK,
            "[[object]]\nshape = \"plane\"\nmaterial = { checker = { squares = 4, color_a = [1, 0, 0], color_b = [0, 0, 1] } }\n\
             [[object]]\nshape = \"sphere\"\nmaterial = { kind = \"glass\", ior = 1.33 }\n\
             [[object]]\nshape = \"box\"\nmaterial = { kind = \"unlit\", base_color = [0.1, 0.2, 0.3], emission = [1, 1, 0] }\n\
             [[object]]\nfile = \"assets/teapot_classic_obj.glb\"\nmaterial = { kind = \"mirror\" }",
        ))
        .unwrap();
        check_invariants(&s);
        let m = &s.materials;
        assert_eq!(m.len(), 4);
        assert_eq!(m[0].kind(), MaterialKind::Diffuse);
        assert_eq!(m[0].base_color, [1.0; 4], "the texture carries the colour");
        let t: &Texture = &s.textures[m[0].base_color_texture as usize];
        assert_eq!(t.texels[0], [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(t.texels[(t.width / 4) as usize], [0.0, 0.0, 1.0, 1.0]);
        assert_eq!((m[1].kind(), m[1].ior), (MaterialKind::Refractor, 1.33));
        assert_eq!(m[2].kind(), MaterialKind::Unlit);
        assert_eq!(m[2].base_color, [0.1, 0.2, 0.3, 1.0]);
        assert_eq!(m[2].emission, [1.0, 1.0, 0.0, 0.0]);
        // The teapot keeps its own colour, with the kind replaced.
        assert_eq!(m[3].kind(), MaterialKind::Mirror);
        assert_eq!(m[3].base_color, [0.8, 0.298_039_23, 0.2, 1.0]);
        assert!(invalid(&with_camera(LOOK, "[[object]]\nshape = \"box\"\nmaterial = { ior = 0.5 }")).contains("ior"));
        assert!(invalid(&with_camera(LOOK, "[[object]]\nshape = \"box\"\nmaterial = { base_color = [1, -1, 0] }"))
            .contains("base_color"));
        assert!(invalid(&with_camera(LOOK, "[[object]]\nshape = \"box\"\nmaterial = { checker = { squares = 0 } }"))
            .contains("squares"));
    }

    #[test]
    fn shape_parameters_are_checked() {
        let obj = |body: &str| with_camera(LOOK, &format!("[[object]]\n{body}"));
        assert!(invalid(&obj("shape = \"sphere\"\nradius = -1")).contains("radius"));
        assert!(invalid(&obj("shape = \"sphere\"\nsegments = 2")).contains("segments"));
        assert!(invalid(&obj("shape = \"plane\"\nradius = 1")).contains("does not apply"));
        assert!(invalid(&obj("shape = \"plane\"\nsize = [1, 2, 3]")).contains("2 numbers"));
        assert!(invalid(&obj("shape = \"box\"\nsize = [1, 0, 3]")).contains("size"));
        assert!(invalid(&obj("shape = \"heightfield\"\nwavelength = 0")).contains("wavelength"));
        assert!(invalid(&obj("file = \"assets/teapot_classic_obj.glb\"\nradius = 1")).contains("does not apply"));
        assert!(invalid(&obj("file = \"x.glb\"\nshape = \"box\"")).contains("not both"));
        assert!(invalid(&obj("name = \"nothing\"")).contains("'nothing'"));
        assert!(invalid(&obj("shape = \"box\"\ntranslate = [0, inf, 0]")).contains("translate"));
        // Over the triangle budget: refused before generating 33 million triangles.
        let e = parse(&obj("shape = \"heightfield\"\nsubdivisions = 4096")).unwrap_err();
        assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
        // Counts of the generated shapes.
        let s = parse(&obj(
            "shape = \"heightfield\"\nsize = [2, 2]\nsubdivisions = 10\namplitude = 0.05\nwavelength = 0.3",
        ))
        .unwrap();
        assert_eq!(s.triangles.len(), 200);
        check_invariants(&s);
    }

    #[test]
    fn environments() {
        let env = |body: &str| parse(&with_camera(LOOK, &format!("[environment]\n{body}")));
        assert_eq!(
            env("type = \"constant\"\ncolor = [1, 2, 3]").unwrap().environment,
            Environment::Constant(Vec3::new(1.0, 2.0, 3.0))
        );
        let g = env("type = \"gradient\"\nzenith = [0, 0, 1]\nhorizon = [1, 1, 1]\nground = [0.1, 0.1, 0.1]").unwrap();
        assert!(matches!(g.environment, Environment::Gradient { zenith, .. } if zenith == Vec3::Z));
        assert!(
            matches!(env("type = \"constant\"\nzenith = [0, 0, 1]"), Err(SceneError::Invalid(m)) if m.contains("zenith"))
        );
        assert!(
            matches!(env("type = \"gradient\"\nzenith = [0, 0, 1]"), Err(SceneError::Invalid(m)) if m.contains("horizon"))
        );
        assert!(matches!(env("type = \"constant\"\ncolor = [0, -1, 0]"), Err(SceneError::Invalid(_))));
        // A latitude-longitude map, read from EXR next to the scene.
        let dir = temp_dir("latlong");
        exr::prelude::write_rgba_file(dir.join("sky.exr"), 8, 4, |x, y| (x as f32, y as f32, 0.5f32, 1.0f32)).unwrap();
        let text = with_camera(LOOK, "[environment]\ntype = \"latlong\"\nfile = \"sky.exr\"\nscale = 2");
        let s = parse_scene(&text, &dir).unwrap();
        match s.environment {
            Environment::LatLong { width, height, texels, scale } => {
                assert_eq!((width, height, scale), (8, 4, 2.0));
                assert_eq!(texels[8 + 3], [3.0, 1.0, 0.5, 1.0]);
            }
            e => panic!("{e:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn gltf_camera_is_taken_from_the_file() {
        let dir = temp_dir("gltf_camera");
        let mut doc = Doc::quad();
        doc.json["cameras"] = json!([
            { "type": "perspective", "perspective": { "yfov": 0.7, "znear": 0.1 } },
            { "type": "orthographic", "orthographic": { "xmag": 1.0, "ymag": 1.0, "znear": 0.1, "zfar": 10.0 } }
        ]);
        doc.json["nodes"] = json!([
            { "mesh": 0 },
            { "camera": 0, "name": "main", "translation": [0.0, 1.0, 4.0] },
            { "camera": 1, "name": "ortho" }
        ]);
        doc.json["scenes"] = json!([{ "nodes": [0, 1, 2] }]);
        doc.write_gltf(&dir, "cam.gltf");
        let scene = |camera: &str| {
            parse_scene(&format!("[camera]\n{camera}\n[[object]]\nfile = \"cam.gltf\"\ntranslate = [1, 0, 0]"), &dir)
        };
        let s = scene("gltf_camera = { object = 0 }").unwrap();
        assert_eq!(s.camera.position, Vec3::new(1.0, 1.0, 4.0), "node transform, then the object's");
        assert_eq!(s.camera.forward, Vec3::NEG_Z);
        assert_eq!(s.camera.up, Vec3::Y);
        assert_eq!(s.camera.yfov, 0.7);
        let s = scene("gltf_camera = { object = 0, name = \"main\" }\nyfov_degrees = 30\nf_number = 4\nfocal_length_mm = 40\nfocus_distance = 3").unwrap();
        assert!((s.camera.yfov - 30f32.to_radians()).abs() < 1e-7);
        assert_eq!(s.camera.focus, Focus::Distance(3.0));
        assert!(matches!(scene("gltf_camera = { object = 0, name = \"ortho\" }"), Err(SceneError::Unsupported { .. })));
        let m = match scene("gltf_camera = { object = 0, name = \"nope\" }") {
            Err(SceneError::Invalid(m)) => m,
            other => panic!("{other:?}"),
        };
        assert!(m.contains("main, ortho"), "{m}");
        assert!(
            matches!(scene("gltf_camera = { object = 3 }"), Err(SceneError::Invalid(m)) if m.contains("does not exist"))
        );
        // A lens aperture needs a focus when there is no target.
        assert!(
            matches!(scene("gltf_camera = { object = 0 }\naperture_radius = 0.1"), Err(SceneError::Invalid(m)) if m.contains("focus"))
        );
        assert!(
            matches!(scene("gltf_camera = { object = 0 }\nposition = [0, 0, 0]"), Err(SceneError::Invalid(m)) if m.contains("not both"))
        );
        let shape = parse(&with_camera("gltf_camera = { object = 0 }", "[[object]]\nshape = \"box\""));
        assert!(matches!(shape, Err(SceneError::Invalid(m)) if m.contains("shape")));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn gltf_errors_name_the_file() {
        let dir = temp_dir("gltf_errors");
        std::fs::write(dir.join("bad.glb"), b"glTF\x02\0\0\0\xff\xff\0\0").unwrap();
        let e = parse_scene(&with_camera(LOOK, "[[object]]\nfile = \"bad.glb\""), &dir).unwrap_err();
        assert!(matches!(e, SceneError::Gltf { .. }), "{e}");
        assert!(e.to_string().contains("bad.glb"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
