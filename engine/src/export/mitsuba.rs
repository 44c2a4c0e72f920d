//! Mitsuba 3 export: `scene.xml` (format version 3.0.0) with one binary little-endian PLY per
//! material, EXR bitmaps for textures and the environment.
//!
//! Place in the frame: outside it. This is the independent check of the reference tracer named
//! in engine/ARCHITECTURE.md: `tools/mitsuba_compare.py` renders the export and compares it with our EXR
//! (both linear RGB).
//!
//! What matches our shading exactly (up to Monte Carlo noise), and what cannot:
//! - Camera: pinhole (`perspective`) or `thinlens` with the same radius, the same focal plane
//!   (view-axis depth, explicit `focus_distance`; autofocus is resolved here with the host BVH
//!   as `Engine::depth_at_pixel` does), vertical `fov`, a `lookat` from position/forward/up
//!   (checked by rendering: +right appears on the right, +up at the top), box pixel filter,
//!   concentric-disk lens sampling as ours.
//! - Unlit materials (and every diffuse one when `MitsubaOptions::unlit`): an `area` emitter of
//!   radiance albedo + emission (a `bitmap` texture where the material has one, the base colour
//!   factor and emission baked into the EXR) on a black `diffuse`. Exact. Mitsuba's area
//!   emitters are one-sided where ours are two-sided: every emitting mesh is written with a
//!   flipped copy just behind it (`write_mesh`), so that it emits on both sides for any viewer.
//! - Mirrors: `twosided` `conductor` with `material="none"` and `specular_reflectance` = base
//!   colour (x texture). Exact for one bounce. Past the last of `--bounces` interactions a
//!   specular surface takes the environment in our rule (engine/ARCHITECTURE.md, "Specular
//!   paths") where Mitsuba returns black: `max_depth` = bounces + 1, and enough bounces that
//!   few paths reach the cap.
//! - Refractors: `dielectric` with `int_ior` = ior, `ext_ior` = 1, and for a volume that absorbs
//!   an interior `homogeneous` medium of `sigma_t` = its absorption coefficient and albedo 0
//!   (the integrator is then `volpath`). Mitsuba weights reflection and refraction by Fresnel
//!   at every interface: our Fresnel mode with as many bounces as max_depth - 1 (up to the
//!   branches it leaves untraced, engine/ARCHITECTURE.md). Thin-walled refractors:
//!   `thindielectric` with `specular_transmittance` = base colour (x texture); its reflectance,
//!   2R / (1 + R), is our Fresnel mode's for thin walls. With `--glass refract` (the paper's
//!   rule, no reflection at glass) the two differ.
//! - Alpha cut-outs (MASK) and blending (BLEND): the BSDF in a `mask` of opacity = alpha (MASK:
//!   1 at or above the cutoff, else 0), and an emitter's radiance multiplied by it (Mitsuba's
//!   area emitters ignore the mask): alpha x surface + (1 - alpha) x straight through, as ours.
//! - Lit diffuse: `twosided` `diffuse` with the albedo as reflectance, and a `directional`
//!   emitter of irradiance pi x colour per light (so that an unshadowed surface gets
//!   albedo x colour x n.l, as ours). Not exact, and far from it in practice (relMSE ~0.15 on
//!   a test scene): Mitsuba also lights diffuse surfaces with the environment, casts shadows
//!   and interreflects, and has no ambient term (ours adds albedo x ambient; left out). Use
//!   unlit materials or `unlit` for quantitative checks.
//! - Environment: `constant`; the gradient and lat-long map as an `envmap` EXR rotated by 180
//!   degrees about +Y so that Mitsuba's (u, v) equals ours. Mitsuba interpolates the map
//!   bilinearly where ours takes the nearest texel: small maps are written with each texel
//!   replicated k x k, which confines the difference to thin bands at texel edges. The
//!   gradient is tabulated per row (1024 x 512).
//! - Base colour alpha is ignored unless the material is MASK or BLEND (as in our shading).
//!
//! `tools/mitsuba_check.sh` renders an export with Mitsuba 3 (`llvm_ad_rgb`) and bounds its
//! difference from the reference tracer; the README gives the figures.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use glam::{Vec3, Vec4};

use crate::bvh::Bvh;
use crate::error::Error;
use crate::scene::{Environment, Focus, Material, MaterialKind, Scene};

/// What to put in the exported scene's sensor and integrator.
#[derive(Clone, Debug, PartialEq)]
pub struct MitsubaOptions {
    /// Width of the sensor's film, pixels.
    pub width: u32,
    /// Height of the sensor's film, pixels.
    pub height: u32,
    /// Samples per pixel (`independent` sampler).
    pub spp: u32,
    /// Export every diffuse material as unlit (an emitter of its albedo plus emission) and leave
    /// the lights out: the comparison mode in which Mitsuba and our shading agree exactly.
    pub unlit: bool,
    /// The path integrator's `max_depth` (1: emitters seen directly; 2: one mirror bounce;
    /// `RenderSettings::bounces` + 1 to match the reference tracer).
    pub max_depth: u32,
}

impl Default for MitsubaOptions {
    fn default() -> Self {
        MitsubaOptions { width: 320, height: 240, spp: 1024, unlit: false, max_depth: 2 }
    }
}

/// Height of the tabulated gradient environment (width = 2 x height).
const GRADIENT_ENV_HEIGHT: u32 = 512;

/// A lat-long map narrower than this is exported with its texels replicated (see below), up to
/// `LATLONG_MAX_TEXELS` texels.
const LATLONG_MIN_WIDTH: usize = 2048;
const LATLONG_MAX_TEXELS: usize = 1 << 24;

fn export_err(msg: impl Into<String>) -> Error {
    Error::Export(msg.into())
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Export(format!("{}: {e}", path.display()))
}

/// "x, y, z" as Mitsuba parses it (shortest round-trip decimal of each f32).
fn v3(v: Vec3) -> String {
    format!("{}, {}, {}", v.x, v.y, v.z)
}

/// A colour or a bitmap file, for a BSDF or emitter parameter.
enum Value {
    Rgb(Vec3),
    Bitmap(String),
}

impl Value {
    fn xml(&self, name: &str) -> String {
        match self {
            Value::Rgb(c) => format!("<rgb name=\"{name}\" value=\"{}\"/>", v3(*c)),
            // `raw`: the EXR is linear already; no colour transform or spectral upsampling.
            Value::Bitmap(f) => format!(
                "<texture type=\"bitmap\" name=\"{name}\">\
                 <string name=\"filename\" value=\"{f}\"/>\
                 <string name=\"filter_type\" value=\"bilinear\"/>\
                 <string name=\"wrap_mode\" value=\"repeat\"/>\
                 <boolean name=\"raw\" value=\"true\"/></texture>"
            ),
        }
    }
}

/// Writes `scene.xml`, `mesh_<material>.ply` and the EXR files into `dir` (created if missing).
pub fn export_mitsuba(scene: &Scene, opts: &MitsubaOptions, dir: &Path) -> Result<(), Error> {
    if opts.width == 0 || opts.height == 0 || opts.spp == 0 || opts.max_depth == 0 {
        return Err(export_err(format!(
            "width, height, spp and max_depth must be positive (got {}x{}, {} spp, max_depth {})",
            opts.width, opts.height, opts.spp, opts.max_depth
        )));
    }
    let cam = &scene.camera;
    let radius = cam.aperture.radius();
    if ![cam.position, cam.forward, cam.up].iter().all(|v| v.is_finite()) || !radius.is_finite() || radius < 0.0 {
        return Err(export_err("camera has a non-finite position or direction, or a negative or non-finite aperture"));
    }
    if !(cam.yfov > 0.0 && cam.yfov < std::f32::consts::PI) {
        return Err(export_err(format!("field of view {} degrees must lie in (0, 180)", cam.yfov.to_degrees())));
    }
    if let Some(t) = scene.triangles.iter().find(|t| t.material as usize >= scene.materials.len()) {
        return Err(export_err(format!("a triangle uses material {}, of {}", t.material, scene.materials.len())));
    }
    if let Some(t) = scene.triangles.iter().find(|t| t.v.iter().any(|&i| i as usize >= scene.vertices.len())) {
        return Err(export_err(format!("a triangle uses vertex index {:?}, of {}", t.v, scene.vertices.len())));
    }
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;

    let focus = focus_distance(scene, opts)?;
    let mut xml = String::new();
    let w = &mut xml;
    // Formatting into a String cannot fail; the results of write! are ignored below.
    let _ = writeln!(w, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(w, "<!-- Written by dofray (engine/src/export/mitsuba.rs). Unlit mode: {}. -->", opts.unlit);
    let _ = writeln!(w, "<scene version=\"3.0.0\">");
    // Absorbing volumes need the volumetric path tracer; everything else the plain one.
    let media = scene.materials.iter().any(|m| interior_medium(m).is_some());
    let integrator = if media { "volpath" } else { "path" };
    let _ = writeln!(w, "    <integrator type=\"{integrator}\"><integer name=\"max_depth\" value=\"{}\"/></integrator>", opts.max_depth);

    // Sensor. Mitsuba's lookat maps its local +Z to forward and keeps `up` up, with image +x to
    // the right: the same picture as ours (checked by rendering, see the module doc).
    let (near, far) = clip_range(scene);
    let sensor = if radius > 0.0 { "thinlens" } else { "perspective" };
    let _ = writeln!(w, "    <sensor type=\"{sensor}\">");
    if radius > 0.0 {
        let _ = writeln!(w, "        <float name=\"aperture_radius\" value=\"{radius}\"/>");
        let _ = writeln!(w, "        <float name=\"focus_distance\" value=\"{focus}\"/>");
    } else {
        let _ = writeln!(w, "        <!-- pinhole; focus distance {focus} -->");
    }
    let _ = writeln!(w, "        <float name=\"fov\" value=\"{}\"/>", cam.yfov.to_degrees());
    let _ = writeln!(w, "        <string name=\"fov_axis\" value=\"y\"/>");
    let _ = writeln!(w, "        <float name=\"near_clip\" value=\"{near}\"/>");
    let _ = writeln!(w, "        <float name=\"far_clip\" value=\"{far}\"/>");
    let _ = writeln!(
        w,
        "        <transform name=\"to_world\"><lookat origin=\"{}\" target=\"{}\" up=\"{}\"/></transform>",
        v3(cam.position),
        v3(cam.position + cam.forward),
        v3(cam.up)
    );
    let _ = writeln!(w, "        <sampler type=\"independent\"><integer name=\"sample_count\" value=\"{}\"/></sampler>", opts.spp);
    let _ = writeln!(w, "        <film type=\"hdrfilm\">");
    let _ = writeln!(w, "            <integer name=\"width\" value=\"{}\"/>", opts.width);
    let _ = writeln!(w, "            <integer name=\"height\" value=\"{}\"/>", opts.height);
    let _ = writeln!(w, "            <string name=\"pixel_format\" value=\"rgb\"/>");
    let _ = writeln!(w, "            <string name=\"component_format\" value=\"float32\"/>");
    let _ = writeln!(w, "            <rfilter type=\"box\"/>");
    let _ = writeln!(w, "        </film>");
    let _ = writeln!(w, "    </sensor>");

    // Distance of the back copies of emitting meshes (see `write_mesh`): far above the
    // intersection error of f32 rays at the scene's scale, far below a pixel.
    let back_offset = scene.bounds().map_or(1e-5, |(lo, hi)| 2e-5 * (hi - lo).length().max(1e-3));

    // Triangles by material.
    let mut by_material: Vec<Vec<usize>> = vec![Vec::new(); scene.materials.len()];
    for (i, t) in scene.triangles.iter().enumerate() {
        by_material[t.material as usize].push(i);
    }
    for (m, tris) in by_material.iter().enumerate() {
        if tris.is_empty() {
            continue;
        }
        let mat = &scene.materials[m];
        let plan = material_plan(scene, mat, m, opts, dir)?;
        let file = format!("mesh_{m}.ply");
        let back_copy = (plan.emitter.is_some() && plan.two_sided_emitter).then_some(back_offset);
        write_mesh(scene, tris, back_copy, &dir.join(&file))?;
        let _ = writeln!(w, "    <!-- material {m}: {} -->", plan.note);
        let _ = writeln!(w, "    <shape type=\"ply\" id=\"mesh_{m}\">");
        let _ = writeln!(w, "        <string name=\"filename\" value=\"{file}\"/>");
        let _ = writeln!(w, "        {}", plan.bsdf);
        if let Some(medium) = interior_medium(mat) {
            let _ = writeln!(w, "        {medium}");
        }
        if let Some(r) = &plan.emitter {
            let _ = writeln!(w, "        <emitter type=\"area\">{}</emitter>", r.xml("radiance"));
        }
        let _ = writeln!(w, "    </shape>");
    }

    // Environment. Rotating by 180 degrees about +Y turns Mitsuba's u = atan2(x, -z) / 2pi into
    // ours, 0.5 + atan2(x, -z) / 2pi; v = acos(y) / pi and the row order already agree.
    let envmap = |w: &mut String, scale: f32| {
        let _ = writeln!(
            w,
            "    <emitter type=\"envmap\"><string name=\"filename\" value=\"env.exr\"/><float name=\"scale\" value=\"{scale}\"/>\
             <transform name=\"to_world\"><rotate y=\"1\" angle=\"180\"/></transform></emitter>"
        );
    };
    match &scene.environment {
        Environment::Constant(c) => {
            if !c.is_finite() {
                return Err(export_err("non-finite environment colour"));
            }
            let _ = writeln!(w, "    <emitter type=\"constant\"><rgb name=\"radiance\" value=\"{}\"/></emitter>", v3(*c));
        }
        Environment::Gradient { zenith, horizon, ground } => {
            let h = GRADIENT_ENV_HEIGHT as usize;
            let mut px = Vec::with_capacity(2 * h * h);
            for y in 0..h {
                let dy = (std::f32::consts::PI * (y as f32 + 0.5) / h as f32).cos();
                // As env_radiance in glsl/common/shading.glsl.
                let c = if dy >= 0.0 { horizon.lerp(*zenith, dy.clamp(0.0, 1.0)) } else { *ground };
                px.resize(px.len() + 2 * h, c);
            }
            write_exr(&dir.join("env.exr"), 2 * h, h, |x, y| px[y * 2 * h + x])?;
            envmap(w, 1.0);
        }
        Environment::LatLong { width, height, texels, scale } => {
            let (ew, eh) = (*width as usize, *height as usize);
            if ew == 0 || eh == 0 || texels.len() != ew * eh {
                return Err(export_err(format!("environment map of {ew}x{eh} has {} texels", texels.len())));
            }
            // Ours takes the nearest texel, Mitsuba's envmap always interpolates bilinearly:
            // replicating each texel k x k confines the blur to 1/k of a texel at its edges.
            let k = (LATLONG_MIN_WIDTH / ew).clamp(1, 16);
            let k = (1..=k).rev().find(|k| ew * eh * k * k <= LATLONG_MAX_TEXELS).unwrap_or(1);
            write_exr(&dir.join("env.exr"), ew * k, eh * k, |x, y| Vec4::from(texels[(y / k) * ew + x / k]).truncate())?;
            envmap(w, *scale);
        }
    }

    if opts.unlit {
        let _ = writeln!(w, "    <!-- unlit mode: lights and ambient left out (every diffuse surface emits its albedo) -->");
    } else {
        for l in &scene.lights {
            let d = -l.direction.normalize_or_zero();
            if d == Vec3::ZERO || !l.color.is_finite() {
                continue;
            }
            // Mitsuba's diffuse gives albedo / pi x irradiance x cos; ours albedo x colour x n.l.
            let _ = writeln!(
                w,
                "    <emitter type=\"directional\"><vector name=\"direction\" value=\"{}\"/><rgb name=\"irradiance\" value=\"{}\"/></emitter>",
                v3(d),
                v3(l.color * std::f32::consts::PI)
            );
        }
        let _ = writeln!(w, "    <!-- ambient {} left out: Mitsuba has no ambient term -->", v3(scene.ambient));
    }
    let _ = writeln!(w, "</scene>");
    let path = dir.join("scene.xml");
    std::fs::write(&path, xml).map_err(|e| io_err(&path, e))
}

/// The focal plane's view-axis depth; autofocus resolved as `Engine::depth_at_pixel` does it
/// (pinhole ray through image point (x, y) of a width x height image, closest hit).
fn focus_distance(scene: &Scene, opts: &MitsubaOptions) -> Result<f32, Error> {
    let cam = &scene.camera;
    let f = match cam.focus {
        Focus::Distance(d) => d,
        Focus::Pixel { x, y } => {
            let (wd, ht) = (opts.width as f32, opts.height as f32);
            if !(x >= 0.0 && y >= 0.0 && x <= wd && y <= ht) {
                return Err(export_err(format!("autofocus pixel ({x}, {y}) lies outside the {wd}x{ht} image")));
            }
            let t = (cam.yfov * 0.5).tan();
            let ndc_x = 2.0 * x / wd - 1.0;
            let ndc_y = 1.0 - 2.0 * y / ht;
            let dir = (cam.forward + ndc_x * t * (wd / ht) * cam.right() + ndc_y * t * cam.up).normalize();
            let tris: Vec<[Vec3; 3]> = (0..scene.triangles.len()).map(|i| scene.triangle_positions(i)).collect();
            let bvh = Bvh::build(&tris);
            let geom = bvh.ordered_geometry(&tris);
            let hit = bvh
                .intersect(&geom, cam.position, dir, 0.0, f32::INFINITY)
                .ok_or_else(|| export_err(format!("autofocus pixel ({x}, {y}) sees no surface")))?;
            hit.t * dir.dot(cam.forward)
        }
    };
    if !(f.is_finite() && f > 0.0) {
        return Err(export_err(format!("focus distance {f} must be positive and finite")));
    }
    Ok(f)
}

/// Mitsuba's near and far clip: a near plane well inside any sensible scene, and a far plane
/// beyond all geometry (its default, 1e4, would cut large scenes).
fn clip_range(scene: &Scene) -> (f32, f32) {
    let far = scene.bounds().map_or(1e4, |(lo, hi)| {
        let reach = (scene.camera.position - (lo + hi) * 0.5).length() + (hi - lo).length();
        if reach.is_finite() {
            (4.0 * reach).max(1e4)
        } else {
            1e30
        }
    });
    (1e-4, far)
}

struct MaterialPlan {
    /// One `<bsdf>` element.
    bsdf: String,
    /// Area emitter radiance, if the surface emits.
    emitter: Option<Value>,
    /// Make the emitter two-sided with a flipped back copy of the mesh (see `write_mesh`).
    /// Not for refractors: a copy inside glass would be refracted through.
    two_sided_emitter: bool,
    note: String,
}

/// The interior medium of a volume refractor that absorbs: homogeneous, absorbing only.
fn interior_medium(mat: &Material) -> Option<String> {
    let sigma = Vec4::from(mat.absorption).truncate();
    // Mitsuba reads an RGB sigma_t as a reflectance (each component in [0, 1]): the colour is
    // normalised to its largest component and `scale` carries that.
    let k = sigma.max_element();
    (mat.kind() == MaterialKind::Refractor && !mat.is_thin() && k > 0.0 && k.is_finite()).then(|| {
        format!(
            "<medium type=\"homogeneous\" name=\"interior\"><rgb name=\"albedo\" value=\"0, 0, 0\"/><rgb name=\"sigma_t\" value=\"{}\"/><float name=\"scale\" value=\"{k}\"/></medium>",
            v3(sigma / k)
        )
    })
}

fn material_plan(scene: &Scene, mat: &Material, m: usize, opts: &MitsubaOptions, dir: &Path) -> Result<MaterialPlan, Error> {
    let base = Vec4::from(mat.base_color).truncate();
    let emission = Vec4::from(mat.emission).truncate();
    if !base.is_finite() || !emission.is_finite() || !mat.ior.is_finite() {
        return Err(export_err(format!("material {m} has a non-finite colour, emission or ior")));
    }
    let texture = if mat.base_color_texture == Material::NO_TEXTURE {
        None
    } else {
        Some(scene.textures.get(mat.base_color_texture as usize).ok_or_else(|| {
            export_err(format!("material {m} uses texture {}, of {}", mat.base_color_texture, scene.textures.len()))
        })?)
    };
    // Opacity of alpha MASK and BLEND (1 for an opaque material), of a texel's alpha.
    let masked = mat.flags & (Material::FLAG_ALPHA_MASK | Material::FLAG_ALPHA_BLEND) != 0;
    let cutoff = mat.absorption[3];
    if masked && !cutoff.is_finite() {
        return Err(export_err(format!("material {m} has a non-finite alpha cutoff")));
    }
    let opacity_of = |texel_alpha: f32| -> f32 {
        let a = mat.base_color[3] * texel_alpha;
        if mat.flags & Material::FLAG_ALPHA_MASK != 0 {
            if a < cutoff { 0.0 } else { 1.0 }
        } else if mat.flags & Material::FLAG_ALPHA_BLEND != 0 {
            a.clamp(0.0, 1.0)
        } else {
            1.0
        }
    };
    // Colour = (texture x scale + offset) [x opacity], baked into an EXR where there is a
    // texture (Mitsuba has no texture arithmetic in XML); role "opacity" writes the opacity.
    let colour_with = |role: &str, scale: Vec3, offset: Vec3, with_opacity: bool| -> Result<Value, Error> {
        match texture {
            None => Ok(Value::Rgb(if role == "opacity" {
                Vec3::splat(opacity_of(1.0))
            } else {
                (scale + offset) * if with_opacity { opacity_of(1.0) } else { 1.0 }
            })),
            Some(t) => {
                let (tw, th) = (t.width as usize, t.height as usize);
                if tw == 0 || th == 0 || t.texels.len() != tw * th {
                    return Err(export_err(format!("texture of material {m}: {tw}x{th} with {} texels", t.texels.len())));
                }
                let file = format!("tex_{m}_{role}.exr");
                write_exr(&dir.join(&file), tw, th, |x, y| {
                    let texel = Vec4::from(t.texels[y * tw + x]);
                    if role == "opacity" {
                        return Vec3::splat(opacity_of(texel.w));
                    }
                    let c = texel.truncate() * scale + offset;
                    if with_opacity { c * opacity_of(texel.w) } else { c }
                })?;
                Ok(Value::Bitmap(file))
            }
        }
    };
    let colour = |role: &str, scale: Vec3, offset: Vec3| colour_with(role, scale, offset, false);
    // Emitted radiance: weighted by the opacity (Mitsuba's mask does not hide an emitter).
    let radiance = |role: &str, scale: Vec3, offset: Vec3| colour_with(role, scale, offset, masked);
    let emits = emission != Vec3::ZERO;
    let mut kind = mat.kind();
    if opts.unlit && kind == MaterialKind::Diffuse {
        kind = MaterialKind::Unlit;
    }
    let black = "<bsdf type=\"diffuse\"><rgb name=\"reflectance\" value=\"0, 0, 0\"/></bsdf>".to_string();
    let plan = match kind {
        MaterialKind::Unlit => MaterialPlan {
            bsdf: black,
            emitter: Some(radiance("radiance", base, emission)?),
            two_sided_emitter: true,
            note: "unlit: area emitter of albedo + emission on a black diffuse".into(),
        },
        MaterialKind::Diffuse => MaterialPlan {
            bsdf: format!("<bsdf type=\"twosided\"><bsdf type=\"diffuse\">{}</bsdf></bsdf>", colour("albedo", base, Vec3::ZERO)?.xml("reflectance")),
            emitter: if emits { Some(radiance("emission", Vec3::ZERO, emission)?) } else { None },
            two_sided_emitter: true,
            note: "lit diffuse (approximate: shadows, interreflection, no ambient)".into(),
        },
        MaterialKind::Mirror => MaterialPlan {
            bsdf: format!(
                "<bsdf type=\"twosided\"><bsdf type=\"conductor\"><string name=\"material\" value=\"none\"/>{}</bsdf></bsdf>",
                colour("albedo", base, Vec3::ZERO)?.xml("specular_reflectance")
            ),
            emitter: emits.then_some(Value::Rgb(emission)),
            two_sided_emitter: true,
            note: "mirror".into(),
        },
        MaterialKind::Refractor if mat.is_thin() => MaterialPlan {
            bsdf: format!(
                "<bsdf type=\"thindielectric\"><float name=\"int_ior\" value=\"{}\"/><float name=\"ext_ior\" value=\"1\"/>{}</bsdf>",
                mat.ior,
                colour("transmittance", base, Vec3::ZERO)?.xml("specular_transmittance")
            ),
            emitter: emits.then_some(Value::Rgb(emission)),
            two_sided_emitter: false,
            note: format!("thin-walled refractor, ior {} (our Fresnel mode)", mat.ior),
        },
        MaterialKind::Refractor => MaterialPlan {
            bsdf: format!(
                "<bsdf type=\"dielectric\"><float name=\"int_ior\" value=\"{}\"/><float name=\"ext_ior\" value=\"1\"/></bsdf>",
                mat.ior
            ),
            emitter: emits.then_some(Value::Rgb(emission)),
            two_sided_emitter: false,
            note: match interior_medium(mat) {
                Some(_) => format!("volume refractor, ior {}, absorbing interior medium (our Fresnel mode)", mat.ior),
                None => format!("refractor, ior {} (our Fresnel mode)", mat.ior),
            },
        },
    };
    if !masked {
        return Ok(plan);
    }
    let opacity = colour("opacity", Vec3::ONE, Vec3::ZERO)?;
    Ok(MaterialPlan {
        bsdf: format!("<bsdf type=\"mask\">{}{}</bsdf>", opacity.xml("opacity"), plan.bsdf),
        note: format!("{}; alpha {} as a mask", plan.note, if mat.flags & Material::FLAG_ALPHA_MASK != 0 { "cut-out" } else { "blend" }),
        ..plan
    })
}

/// Writes the triangles `tris` of the scene as a binary little-endian PLY with positions,
/// normals and texture coordinates.
///
/// With `back_copy_offset = Some(eps)`, every triangle is written a second time, flipped
/// (winding reversed, normals negated) and moved `eps` behind the surface along its vertex
/// normals. Mitsuba's area emitters emit only on the side the shading normal points to; ours
/// are two-sided. A ray arriving from either side meets a copy that faces it first, so the
/// pair emits on both sides, from any viewpoint (the camera's, a mirror's); in a closed mesh the
/// copies stay hidden inside.
fn write_mesh(scene: &Scene, tris: &[usize], back_copy_offset: Option<f32>, path: &Path) -> Result<(), Error> {
    let mut index: HashMap<(u32, bool), u32> = HashMap::new();
    let mut verts: Vec<[f32; 8]> = Vec::new();
    let copies: &[bool] = if back_copy_offset.is_some() { &[false, true] } else { &[false] };
    let eps = back_copy_offset.unwrap_or(0.0);
    let mut faces: Vec<[u32; 3]> = Vec::with_capacity(tris.len() * copies.len());
    for &flip in copies {
        for &t in tris {
            let tri = scene.triangles[t];
            let vs = tri.v.map(|i| scene.vertices[i as usize]);
            let p = vs.map(|v| Vec4::from(v.pos_u).truncate());
            if !p.iter().all(|p| p.is_finite()) {
                return Err(export_err(format!("triangle {t} has a non-finite vertex")));
            }
            let ng = (p[1] - p[0]).cross(p[2] - p[0]);
            let ng = if ng.length_squared() > 0.0 { ng.normalize() } else { Vec3::Z };
            let mut face = [0u32; 3];
            for k in 0..3 {
                let v = vs[k];
                face[k] = *index.entry((tri.v[k], flip)).or_insert_with(|| {
                    let n = Vec4::from(v.normal_v).truncate();
                    // A degenerate vertex normal: ours falls back to the geometric normal per hit.
                    let n = if n.length_squared() > 1e-20 && n.is_finite() { n.normalize() } else { ng };
                    let (p, n) = if flip { (p[k] - n * eps, -n) } else { (p[k], n) };
                    verts.push([p.x, p.y, p.z, n.x, n.y, n.z, v.pos_u[3], v.normal_v[3]]);
                    (verts.len() - 1) as u32
                });
            }
            if flip {
                face.swap(1, 2);
            }
            faces.push(face);
        }
    }
    let mut out = Vec::with_capacity(256 + verts.len() * 32 + faces.len() * 13);
    let _ = write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment dofray export\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         property float u\nproperty float v\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        verts.len(),
        faces.len()
    );
    for v in &verts {
        for c in v {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in &faces {
        out.push(3u8);
        for i in f {
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    std::fs::write(path, out).map_err(|e| io_err(path, e))
}

/// Writes a linear RGB EXR, row 0 first (top), which Mitsuba samples at v = 0 as we do.
fn write_exr(path: &Path, width: usize, height: usize, px: impl Fn(usize, usize) -> Vec3 + Sync) -> Result<(), Error> {
    exr::prelude::write_rgb_file(path, width, height, |x, y| {
        let c = px(x, y);
        (c.x, c.y, c.z)
    })
    .map_err(|e| io_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Aperture, Camera, DirectionalLight, Texture, Triangle, Vertex};

    fn vertex(p: Vec3, n: Vec3, uv: [f32; 2]) -> Vertex {
        Vertex { pos_u: [p.x, p.y, p.z, uv[0]], normal_v: [n.x, n.y, n.z, uv[1]] }
    }

    /// A floor quad (textured, unlit), a mirror triangle, a glass triangle and a lit diffuse
    /// triangle with emission; one light; gradient environment.
    pub(crate) fn test_scene() -> Scene {
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        let mut quad = |c: [Vec3; 4], n: Vec3, material: u32| {
            let b = vertices.len() as u32;
            for (p, uv) in c.iter().zip([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]) {
                vertices.push(vertex(*p, n, uv));
            }
            triangles.push(Triangle { v: [b, b + 1, b + 2], material });
            triangles.push(Triangle { v: [b, b + 2, b + 3], material });
        };
        let floor = [Vec3::new(-2.0, 0.0, -2.0), Vec3::new(2.0, 0.0, -2.0), Vec3::new(2.0, 0.0, 2.0), Vec3::new(-2.0, 0.0, 2.0)];
        quad(floor, Vec3::Y, 0);
        let wall = |x: f32| [Vec3::new(x, 0.0, -1.0), Vec3::new(x + 0.8, 0.0, -1.0), Vec3::new(x + 0.8, 1.0, -1.0), Vec3::new(x, 1.0, -1.0)];
        quad(wall(-1.5), Vec3::Z, 1);
        quad(wall(-0.4), Vec3::Z, 2);
        quad(wall(0.7), Vec3::Z, 3);
        let checker = Texture {
            width: 2,
            height: 2,
            texels: vec![[1.0, 1.0, 1.0, 1.0], [0.1, 0.1, 0.1, 1.0], [0.1, 0.1, 0.1, 1.0], [1.0, 1.0, 1.0, 1.0]],
        };
        let mut unlit = Material::diffuse(Vec3::new(0.9, 0.8, 0.7));
        unlit.kind = MaterialKind::Unlit as u32;
        unlit.base_color_texture = 0;
        let mut mirror = Material::diffuse(Vec3::new(0.9, 0.9, 0.95));
        mirror.kind = MaterialKind::Mirror as u32;
        let mut glass = Material::diffuse(Vec3::ONE);
        glass.kind = MaterialKind::Refractor as u32;
        glass.ior = 1.45;
        let mut lit = Material::diffuse(Vec3::new(0.2, 0.5, 0.8));
        lit.emission = [0.5, 0.25, 0.0, 0.0];
        let mut camera = Camera::look_at(Vec3::new(0.3, 1.2, 3.0), Vec3::new(0.0, 0.3, 0.0), Vec3::Y, 45f32.to_radians());
        camera.aperture = Aperture::Radius(0.05);
        Scene {
            vertices,
            triangles,
            materials: vec![unlit, mirror, glass, lit, Material::diffuse(Vec3::ONE)],
            textures: vec![checker],
            camera,
            environment: Environment::Gradient { zenith: Vec3::new(0.2, 0.3, 0.8), horizon: Vec3::ONE, ground: Vec3::splat(0.3) },
            lights: vec![DirectionalLight { direction: Vec3::new(0.3, 1.0, 0.2).normalize(), color: Vec3::splat(2.0) }],
            ambient: Vec3::splat(0.1),
        }
    }

    /// Tag balance of the XML we write (no CDATA, no '<' in attribute values).
    fn check_well_formed(xml: &str) {
        let mut stack: Vec<String> = Vec::new();
        let mut rest = xml;
        while let Some(i) = rest.find('<') {
            let j = rest[i..].find('>').expect("unclosed tag") + i;
            let tag = &rest[i + 1..j];
            rest = &rest[j + 1..];
            if tag.starts_with('?') || tag.starts_with('!') {
                continue;
            }
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(stack.pop().as_deref(), Some(name.trim()), "mismatched </{name}>");
            } else if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().unwrap().to_string());
            }
        }
        assert!(stack.is_empty(), "unclosed: {stack:?}");
    }

    /// (vertices, faces) from a PLY header, checking the body size.
    fn check_ply(path: &Path) -> (usize, usize) {
        let bytes = std::fs::read(path).unwrap();
        let end = bytes.windows(11).position(|w| w == b"end_header\n").expect("no end_header") + 11;
        let header = std::str::from_utf8(&bytes[..end]).unwrap();
        assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
        let count = |e: &str| -> usize {
            header.lines().find_map(|l| l.strip_prefix(&format!("element {e} "))).unwrap().parse().unwrap()
        };
        let (nv, nf) = (count("vertex"), count("face"));
        assert_eq!(header.matches("property float").count(), 8);
        assert!(header.contains("property list uchar int vertex_indices"));
        assert_eq!(bytes.len() - end, nv * 32 + nf * 13, "PLY body size");
        // Every face: count 3, indices in range.
        let body = &bytes[end + nv * 32..];
        for f in body.chunks(13) {
            assert_eq!(f[0], 3);
            for k in 0..3 {
                let i = i32::from_le_bytes(f[1 + 4 * k..5 + 4 * k].try_into().unwrap());
                assert!(i >= 0 && (i as usize) < nv);
            }
        }
        (nv, nf)
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("dofray-export-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn glass_volumes_thin_walls_and_cut_outs_map_to_mitsuba() {
        let mut scene = test_scene();
        // Material 2 (glass) absorbs; material 1 (mirror) becomes thin glass; material 0
        // (unlit, textured) a cut-out at 0.5; material 3 (lit) blends at alpha 0.25.
        scene.materials[2].absorption = [2.0, 1.0, 0.5, 0.5];
        scene.materials[1].kind = MaterialKind::Refractor as u32;
        scene.materials[1].flags = Material::FLAG_THIN;
        scene.materials[0].flags = Material::FLAG_ALPHA_MASK;
        scene.materials[3].flags = Material::FLAG_ALPHA_BLEND;
        scene.materials[3].base_color[3] = 0.25;
        let dir = temp_dir("glass");
        let opts = MitsubaOptions { width: 32, height: 24, spp: 4, unlit: false, max_depth: 17 };
        export_mitsuba(&scene, &opts, &dir).unwrap();
        let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
        check_well_formed(&xml);
        for needle in [
            "<integrator type=\"volpath\"><integer name=\"max_depth\" value=\"17\"/>",
            // sigma_t normalised to its largest component, which `scale` carries.
            "<medium type=\"homogeneous\" name=\"interior\"><rgb name=\"albedo\" value=\"0, 0, 0\"/><rgb name=\"sigma_t\" value=\"1, 0.5, 0.25\"/><float name=\"scale\" value=\"2\"/></medium>",
            "<bsdf type=\"thindielectric\"><float name=\"int_ior\" value=\"1.5\"/><float name=\"ext_ior\" value=\"1\"/><rgb name=\"specular_transmittance\" value=\"0.9, 0.9, 0.95\"/>",
            "<bsdf type=\"mask\"><texture type=\"bitmap\" name=\"opacity\"><string name=\"filename\" value=\"tex_0_opacity.exr\"/>",
            "<bsdf type=\"mask\"><rgb name=\"opacity\" value=\"0.25, 0.25, 0.25\"/><bsdf type=\"twosided\">",
        ] {
            assert!(xml.contains(needle), "missing {needle} in\n{xml}");
        }
        assert_eq!(xml.matches("<medium").count(), 1, "a thin wall has no medium");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn exports_expected_elements_and_meshes() {
        let scene = test_scene();
        let dir = temp_dir("lit");
        let opts = MitsubaOptions { width: 64, height: 48, spp: 16, unlit: false, max_depth: 3 };
        export_mitsuba(&scene, &opts, &dir).unwrap();
        let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
        check_well_formed(&xml);
        for needle in [
            "<scene version=\"3.0.0\">",
            "<integrator type=\"path\"><integer name=\"max_depth\" value=\"3\"/>",
            "<sensor type=\"thinlens\">",
            "<float name=\"aperture_radius\" value=\"0.05\"/>",
            "<string name=\"fov_axis\" value=\"y\"/>",
            "<float name=\"fov\" value=\"45",
            "<lookat origin=\"0.3, 1.2, 3\"",
            "<rfilter type=\"box\"/>",
            "<film type=\"hdrfilm\">",
            "<integer name=\"width\" value=\"64\"/>",
            "<integer name=\"height\" value=\"48\"/>",
            "<sampler type=\"independent\"><integer name=\"sample_count\" value=\"16\"/>",
            "<emitter type=\"area\"><texture type=\"bitmap\" name=\"radiance\"><string name=\"filename\" value=\"tex_0_radiance.exr\"/>",
            "<bsdf type=\"conductor\"><string name=\"material\" value=\"none\"/><rgb name=\"specular_reflectance\" value=\"0.9, 0.9, 0.95\"/>",
            "<bsdf type=\"dielectric\"><float name=\"int_ior\" value=\"1.45\"/>",
            "<bsdf type=\"twosided\"><bsdf type=\"diffuse\"><rgb name=\"reflectance\" value=\"0.2, 0.5, 0.8\"/>",
            "<emitter type=\"area\"><rgb name=\"radiance\" value=\"0.5, 0.25, 0\"/>",
            "<emitter type=\"envmap\"><string name=\"filename\" value=\"env.exr\"/>",
            "<emitter type=\"directional\">",
        ] {
            assert!(xml.contains(needle), "missing {needle} in\n{xml}");
        }
        // The focus distance of look_at: |target - position|.
        let f = (Vec3::new(0.3, 1.2, 3.0) - Vec3::new(0.0, 0.3, 0.0)).length();
        assert!(xml.contains(&format!("<float name=\"focus_distance\" value=\"{f}\"/>")));
        // Material 4 is unused: no mesh.
        assert!(!dir.join("mesh_4.ply").exists() && !xml.contains("mesh_4"));
        // Emitters (0: unlit, 3: lit with emission) carry a flipped back copy.
        for (m, size) in [(0, (8, 4)), (1, (4, 2)), (2, (4, 2)), (3, (8, 4))] {
            assert_eq!(check_ply(&dir.join(format!("mesh_{m}.ply"))), size, "mesh {m}");
        }
        assert!(dir.join("tex_0_radiance.exr").exists() && dir.join("env.exr").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unlit_mode_makes_diffuse_emit_and_drops_lights() {
        let mut scene = test_scene();
        scene.environment = Environment::Constant(Vec3::new(0.1, 0.2, 0.3));
        scene.camera.aperture = Aperture::Radius(0.0);
        let dir = temp_dir("unlit");
        let opts = MitsubaOptions { width: 32, height: 32, spp: 4, unlit: true, max_depth: 2 };
        export_mitsuba(&scene, &opts, &dir).unwrap();
        let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
        check_well_formed(&xml);
        assert!(xml.contains("<sensor type=\"perspective\">"));
        assert!(!xml.contains("directional"));
        assert!(xml.contains("<emitter type=\"constant\"><rgb name=\"radiance\" value=\"0.1, 0.2, 0.3\"/>"));
        // The lit diffuse material now emits albedo + emission.
        assert!(xml.contains("<emitter type=\"area\"><rgb name=\"radiance\" value=\"0.7, 0.75, 0.8\"/>"), "{xml}");
        // The floor (y = 0, normals +Y) and its back copy: normals -Y, just below, winding
        // reversed.
        let bytes = std::fs::read(dir.join("mesh_0.ply")).unwrap();
        let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let vert = |i: usize| -> Vec<f32> {
            (0..8).map(|c| f32::from_le_bytes(bytes[end + 32 * i + 4 * c..end + 32 * i + 4 * c + 4].try_into().unwrap())).collect()
        };
        let face = |i: usize| -> [i32; 3] {
            let f = &bytes[end + 8 * 32 + 13 * i + 1..];
            [0, 1, 2].map(|k| i32::from_le_bytes(f[4 * k..4 * k + 4].try_into().unwrap()))
        };
        for i in 0..4 {
            let (a, b) = (vert(i), vert(i + 4));
            assert_eq!((a[1], a[4]), (0.0, 1.0));
            assert!(b[1] < 0.0 && b[1] > -1e-3 && b[4] == -1.0, "{b:?}");
            assert_eq!((a[0], a[2], a[6], a[7]), (b[0], b[2], b[6], b[7]));
        }
        assert_eq!(face(0), [0, 1, 2]);
        assert_eq!(face(2), [4, 6, 5]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn autofocus_and_bad_input() {
        let mut scene = test_scene();
        // The centre pixel of the camera looking down at the floor from straight above.
        scene.camera = Camera::look_at(Vec3::new(0.1, 5.0, 0.1), Vec3::new(0.1, 0.0, 0.1), Vec3::Z, 0.5);
        scene.camera.aperture = Aperture::Radius(0.1);
        scene.camera.focus = Focus::Pixel { x: 16.0, y: 16.0 };
        let opts = MitsubaOptions { width: 32, height: 32, spp: 1, unlit: true, max_depth: 2 };
        let dir = temp_dir("af");
        export_mitsuba(&scene, &opts, &dir).unwrap();
        let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
        let f: f32 = xml.split("focus_distance\" value=\"").nth(1).unwrap().split('"').next().unwrap().parse().unwrap();
        assert!((f - 5.0).abs() < 1e-4, "focus {f}"); // the floor, 5 below
        scene.camera.focus = Focus::Pixel { x: 100.0, y: 0.0 };
        assert!(matches!(export_mitsuba(&scene, &opts, &dir), Err(Error::Export(_))));
        scene.camera.focus = Focus::Distance(1.0);
        scene.triangles[0].material = 99;
        assert!(matches!(export_mitsuba(&scene, &opts, &dir), Err(Error::Export(_))));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
