//! The checks a [`Scene`] must pass before it reaches the GPU, whoever built it.
//!
//! Place in the frame: `Engine::set_scene` runs [`validate_scene`] on every scene, so that one
//! built through the API (not by the loaders, which never produce anything this refuses) cannot
//! make the shaders index past a buffer (robust buffer access is off) or the host panic while
//! building the BVH. [`validate_camera`] is what `Engine::render` checks of its camera.

use std::path::PathBuf;

use glam::Vec3;

use super::camera::Camera;
use super::error::SceneError;
use super::mesh::MAX_LIGHTS;
use super::mesh::{
    MAX_APERTURE_RADIUS, MAX_COORDINATE, MAX_IOR, MAX_RADIANCE, MAX_TEXTURE_SIZE, MAX_TOTAL_TEXELS, MAX_TRIANGLES,
    MAX_VERTICES,
};
use super::{Environment, Material, Scene};

thread_local! {
    /// What the errors of the check under way name the scene by.
    static ORIGIN: std::cell::RefCell<PathBuf> = std::cell::RefCell::new(PathBuf::new());
}

fn origin() -> PathBuf {
    ORIGIN.with(|o| o.borrow().clone())
}

fn invalid(message: String) -> SceneError {
    SceneError::Invalid(format!("{}: {message}", origin().display()))
}

fn index_error(what: String, index: u64, count: u64) -> SceneError {
    SceneError::InvalidIndex { path: origin(), what, index, count }
}

fn colour_ok(c: &[f32]) -> bool {
    c.iter().all(|v| v.is_finite() && (0.0..=MAX_RADIANCE).contains(v))
}

fn check_colour(what: &str, c: &[f32]) -> Result<(), SceneError> {
    if c.iter().any(|v| !v.is_finite()) {
        return Err(SceneError::NonFinite { path: origin(), what: what.to_owned() });
    }
    if !colour_ok(c) {
        return Err(invalid(format!("{what} {c:?} must lie in [0, {MAX_RADIANCE}]")));
    }
    Ok(())
}

/// Every index in range, every number finite and within the engine's bounds, every size within
/// the limits of [`super::mesh`]. `origin` names the scene in errors (its file, or what built it).
pub fn validate_scene(scene: &Scene, origin: &std::path::Path) -> Result<(), SceneError> {
    ORIGIN.with(|o| *o.borrow_mut() = origin.to_owned());
    check(scene)
}

fn check(scene: &Scene) -> Result<(), SceneError> {
    let (nv, nt, nm, nx) = (scene.vertices.len(), scene.triangles.len(), scene.materials.len(), scene.textures.len());
    if nv > MAX_VERTICES || nt > MAX_TRIANGLES {
        return Err(SceneError::TooLarge {
            path: origin(),
            message: format!("{nv} vertices and {nt} triangles; the limits are {MAX_VERTICES} and {MAX_TRIANGLES}"),
        });
    }
    for (i, v) in scene.vertices.iter().enumerate() {
        if v.pos_u.iter().chain(&v.normal_v).any(|c| !c.is_finite()) {
            return Err(SceneError::NonFinite { path: origin(), what: format!("vertex {i}") });
        }
        if v.pos_u[..3].iter().any(|c| c.abs() > MAX_COORDINATE) {
            return Err(invalid(format!("vertex {i} at {:?} lies beyond ±{MAX_COORDINATE} m", &v.pos_u[..3])));
        }
    }
    for (i, t) in scene.triangles.iter().enumerate() {
        if let Some(&bad) = t.v.iter().find(|&&v| v as usize >= nv) {
            return Err(index_error(format!("triangle {i}: vertex index"), bad.into(), nv as u64));
        }
        if t.material as usize >= nm {
            return Err(index_error(format!("triangle {i}: material index"), t.material.into(), nm as u64));
        }
    }
    for (i, m) in scene.materials.iter().enumerate() {
        if m.kind > 3 {
            return Err(invalid(format!("material {i} has kind {}; the kinds are 0 to 3 (MaterialKind)", m.kind)));
        }
        if m.base_color_texture != Material::NO_TEXTURE && m.base_color_texture as usize >= nx {
            return Err(index_error(format!("material {i}: texture index"), m.base_color_texture.into(), nx as u64));
        }
        check_colour(&format!("material {i} base colour"), &m.base_color)?;
        check_colour(&format!("material {i} emission"), &m.emission)?;
        // Only a refractor's index of refraction is read.
        let refractor = m.kind == super::MaterialKind::Refractor as u32;
        if !m.ior.is_finite() || (refractor && !(1.0..=MAX_IOR).contains(&m.ior)) {
            return Err(invalid(format!("material {i} has index of refraction {}; it must lie in [1, {MAX_IOR}]", m.ior)));
        }
    }
    let mut total = 0usize;
    for (i, t) in scene.textures.iter().enumerate() {
        check_texels(&format!("texture {i}"), t.width, t.height, &t.texels)?;
        total += t.texels.len();
    }
    if total > MAX_TOTAL_TEXELS {
        return Err(SceneError::TooLarge { path: origin(), message: format!("{total} texels; the limit is {MAX_TOTAL_TEXELS}") });
    }
    if scene.lights.len() > MAX_LIGHTS {
        return Err(invalid(format!("{} lights; at most {MAX_LIGHTS} are supported", scene.lights.len())));
    }
    for (i, l) in scene.lights.iter().enumerate() {
        if !l.direction.is_finite() || (l.direction.length() - 1.0).abs() > 1e-3 {
            return Err(invalid(format!("light {i} direction {} must be finite and unit length", l.direction)));
        }
        check_colour(&format!("light {i} colour"), &l.color.to_array())?;
    }
    check_colour("ambient", &scene.ambient.to_array())?;
    match &scene.environment {
        Environment::Constant(c) => check_colour("environment colour", &c.to_array())?,
        Environment::Gradient { zenith, horizon, ground } => {
            for (what, c) in [("zenith", zenith), ("horizon", horizon), ("ground", ground)] {
                check_colour(&format!("environment {what}"), &c.to_array())?;
            }
        }
        Environment::LatLong { width, height, texels, scale } => {
            check_texels("environment map", *width, *height, texels)?;
            check_colour("environment scale", &[*scale])?;
        }
    }
    validate_camera(&scene.camera).map_err(invalid)
}

fn check_texels(what: &str, width: u32, height: u32, texels: &[[f32; 4]]) -> Result<(), SceneError> {
    if width == 0 || height == 0 || width > MAX_TEXTURE_SIZE || height > MAX_TEXTURE_SIZE {
        return Err(invalid(format!("{what} is {width} x {height}; sides must lie in 1..={MAX_TEXTURE_SIZE}")));
    }
    if texels.len() != width as usize * height as usize {
        return Err(invalid(format!("{what} is {width} x {height} but holds {} texels", texels.len())));
    }
    if let Some(i) = texels.iter().position(|t| !colour_ok(t)) {
        return Err(invalid(format!("{what} texel {i} {:?} must be finite and lie in [0, {MAX_RADIANCE}]", texels[i])));
    }
    Ok(())
}

/// A camera the tracers can use: finite, within [`MAX_COORDINATE`], a unit-able view direction
/// not parallel to `up`, a field of view in (0, 180) degrees, a lens radius in
/// [0, [`MAX_APERTURE_RADIUS`]] and, for a fixed focus, a distance in (0, [`MAX_COORDINATE`]].
pub fn validate_camera(camera: &Camera) -> Result<(), String> {
    let radius = camera.aperture.radius();
    let finite = [camera.position, camera.forward, camera.up].iter().all(|v| v.is_finite());
    if !finite || !camera.yfov.is_finite() || !radius.is_finite() {
        return Err("the camera has a non-finite position, direction, fov or aperture".into());
    }
    if camera.position.abs().max_element() > MAX_COORDINATE {
        return Err(format!("camera position {} lies beyond ±{MAX_COORDINATE} m", camera.position));
    }
    if !(camera.yfov > 0.0 && camera.yfov < std::f32::consts::PI) {
        return Err(format!("field of view {} degrees must lie in (0, 180)", camera.yfov.to_degrees()));
    }
    if !(0.0..=MAX_APERTURE_RADIUS).contains(&radius) {
        return Err(format!("aperture radius {radius} m must lie in [0, {MAX_APERTURE_RADIUS}]"));
    }
    let forward = camera.forward.normalize_or_zero();
    if forward == Vec3::ZERO || !forward.cross(camera.up).normalize_or_zero().is_normalized() {
        return Err("the camera's view direction is zero or parallel to its up vector".into());
    }
    if let super::Focus::Distance(d) = camera.focus {
        if !(d.is_finite() && d > 0.0 && d <= MAX_COORDINATE) {
            return Err(format!("focus distance {d} m must lie in (0, {MAX_COORDINATE}]"));
        }
    }
    if let super::Focus::Pixel { x, y } = camera.focus {
        if !(x.is_finite() && y.is_finite()) {
            return Err(format!("autofocus pixel ({x}, {y}) must be finite"));
        }
    }
    Ok(())
}
