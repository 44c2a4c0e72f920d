//! The scene on the device: descriptor set 0 of every pass that touches geometry.
//!
//! Place in the frame: built once per scene (`Engine::set_scene`), before any pass runs. The
//! triangles are reordered into BVH order here, so that a triangle id means the same thing to
//! the reference tracer, the rasterizer and the layer texels. Layouts mirror
//! `glsl/common/scene.glsl`; the tests at the bottom check them against the compiled SPIR-V.

use ash::vk;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use crate::bvh::Bvh;
use crate::error::{Error, Result};
use crate::lens_table::LensTable;
use crate::scene::{Environment, Material, MaterialKind, Scene};
use crate::vk::{Buffer, Memory, MemoryLocation};

pub const MAX_LIGHTS: usize = 4;
/// Bits of `SceneParams::counts[3]`, as `FLAG_*` in `glsl/common/scene.glsl`.
pub const FLAG_PIXEL_CENTER: u32 = 1;
pub const FLAG_FRESNEL: u32 = 2;
/// With `FLAG_FRESNEL`: a refractor's reflected ray goes with its refracted one, against the
/// BVH (`FresnelReflections::Bvh`).
pub const FLAG_FRESNEL_PAIRED: u32 = 4;

/// Mirrors `SceneParams` (std140) in `glsl/common/scene.glsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct SceneParams {
    pub cam_position: [f32; 4],
    pub cam_forward: [f32; 4],
    pub cam_right: [f32; 4],
    pub cam_up: [f32; 4],
    pub env_a: [f32; 4],
    pub env_b: [f32; 4],
    pub env_c: [f32; 4],
    pub env_info: [u32; 4],
    pub ambient: [f32; 4],
    pub light_dir: [[f32; 4]; MAX_LIGHTS],
    pub light_color: [[f32; 4]; MAX_LIGHTS],
    pub counts: [u32; 4],
    pub image: [u32; 4],
}

/// Mirrors `TextureInfo` in `glsl/common/scene.glsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct TextureInfo {
    pub offset: u32,
    pub width: u32,
    pub height: u32,
    pub _pad: u32,
}

const ENV_CONSTANT: u32 = 0;
const ENV_GRADIENT: u32 = 1;
const ENV_LATLONG: u32 = 2;

/// Texels as the shaders read them (`texel` in glsl/common/scene.glsl): RGBA as four f16 in two
/// words (R in the low half of the first, B of the second), rounded to nearest; NaN becomes 0
/// and magnitudes beyond f16's 65504 are clamped to it, so a hostile or very bright map stays
/// finite.
pub fn pack_texels(texels: &[[f32; 4]]) -> Vec<[u32; 2]> {
    let h = |x: f32| {
        let x = if x.is_nan() { 0.0 } else { x.clamp(-65504.0, 65504.0) };
        half::f16::from_f32(x).to_bits() as u32
    };
    texels.iter().map(|t| [h(t[0]) | h(t[1]) << 16, h(t[2]) | h(t[3]) << 16]).collect()
}

/// The scene's buffers on the device, plus what the host keeps for autofocus and the
/// parameters uniform.
pub struct GpuScene {
    pub vertices: Buffer,
    pub triangles: Buffer,
    pub materials: Buffer,
    /// The materials with mirrors and refractors made diffuse (`all_diffuse`); only for scenes
    /// that have specular materials.
    pub materials_diffuse: Option<Buffer>,
    pub tri_geometry: Buffer,
    /// Per run of `CHUNK_TRIANGLES` consecutive triangles of the BVH order (neighbours in
    /// space), their bounding box (min, max as two vec4): what the rasterizer's first cull
    /// tests a whole run by (glsl/primary/cull_chunks.comp).
    pub chunk_bounds: Buffer,
    pub bvh_nodes: Buffer,
    pub texture_info: Buffer,
    pub texels: Buffer,
    pub params: Buffer,
    /// The lens sample table of the frame's sample count and seed (`lens_table`), binding 8;
    /// written again by `Engine::prepare_frame_params` when either changes.
    pub lens_table: LensTable,
    /// Host copies, BVH order: autofocus casts its ray against these.
    pub bvh: Bvh,
    pub geometry: Vec<[Vec3; 3]>,
    pub triangle_count: u32,
    /// Template of the parameters; camera and image fields are filled per render.
    pub base_params: SceneParams,
    /// Some refractor is thin-walled (`THIN_PIPELINE` of the lens-ray kernels).
    pub thin_walls: bool,
    /// Some material has a base-colour texture (`TEXTURE_PIPELINE` of the lens-ray kernels).
    pub textured: bool,
    pub env_texel_offset: u32,
}

impl GpuScene {
    pub fn buffers(&self, all_diffuse: bool) -> [vk::DescriptorBufferInfo; 9] {
        let materials = match (&self.materials_diffuse, all_diffuse) {
            (Some(d), true) => d,
            _ => &self.materials,
        };
        [
            self.vertices.info(),
            self.triangles.info(),
            materials.info(),
            self.tri_geometry.info(),
            self.bvh_nodes.info(),
            self.texture_info.info(),
            self.texels.info(),
            self.params.info(),
            self.lens_table.buffer.info(),
        ]
    }
}

/// Triangles a chunk of `GpuScene::chunk_bounds` holds: one workgroup of the cull.
pub const CHUNK_TRIANGLES: usize = 64;

/// The bounding box of each run of `CHUNK_TRIANGLES` triangles of `geometry` (BVH order), as
/// (min, max) vec4 pairs; a chunk with a non-finite vertex gets an infinite box (never culled,
/// the setup drops the triangle).
fn chunk_bounds(geometry: &[[Vec3; 3]]) -> Vec<[f32; 4]> {
    let mut out = Vec::with_capacity(geometry.len().div_ceil(CHUNK_TRIANGLES) * 2);
    for chunk in geometry.chunks(CHUNK_TRIANGLES) {
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for p in chunk.iter().flatten() {
            if !p.is_finite() {
                lo = Vec3::splat(f32::NEG_INFINITY);
                hi = Vec3::splat(f32::INFINITY);
                break;
            }
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        out.push(lo.extend(0.0).into());
        out.push(hi.extend(0.0).into());
    }
    if out.is_empty() {
        out.push([0.0; 4]);
        out.push([0.0; 4]);
    }
    out
}

/// Which side of a triangle its vertex normals point to: 1 where their sum lies on the side of
/// its geometric normal (b - a) x (c - a) or in its plane, -1 where it lies on the other side, as
/// surface_at in glsl/common/shading.glsl turns the normal. In f64, so that the sign is the
/// true one; cull 3 (glsl/primary/cull_triangles.comp) reads it from the first vertex's w
/// instead of gathering the three normals.
fn orientation(p: &[Vec3; 3], normals: [[f32; 4]; 3]) -> f32 {
    let d = |v: Vec3| glam::DVec3::new(v.x as f64, v.y as f64, v.z as f64);
    let ng = (d(p[1]) - d(p[0])).cross(d(p[2]) - d(p[0]));
    let n: glam::DVec3 = normals.iter().map(|n| glam::DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64)).sum();
    if ng.dot(n) < 0.0 { -1.0 } else { 1.0 }
}

/// Builds the BVH and the device arrays; `upload` copies host bytes into a new named
/// device-local buffer.
pub fn build(scene: &Scene, memory: &Memory, upload: &mut dyn FnMut(&str, &[u8]) -> Result<Buffer>) -> Result<GpuScene> {
    if scene.lights.len() > MAX_LIGHTS {
        return Err(Error::Settings(format!("{} directional lights; the engine supports {MAX_LIGHTS}", scene.lights.len())));
    }
    let tris: Vec<[Vec3; 3]> = (0..scene.triangles.len()).map(|t| scene.triangle_positions(t)).collect();
    let bvh = Bvh::build(&tris);
    let geometry = bvh.ordered_geometry(&tris);
    let triangles: Vec<_> = bvh.order.iter().map(|&i| scene.triangles[i as usize]).collect();
    let tri_geometry: Vec<[f32; 4]> = geometry
        .iter()
        .zip(&triangles)
        .flat_map(|(g, t)| {
            let w = orientation(g, t.v.map(|v| scene.vertices[v as usize].normal_v));
            [[g[0].x, g[0].y, g[0].z, w], [g[1].x, g[1].y, g[1].z, 0.0], [g[2].x, g[2].y, g[2].z, 0.0]]
        })
        .collect();

    let mut infos = Vec::new();
    let mut texels: Vec<[f32; 4]> = Vec::new();  // packed to f16 on upload (`pack_texels`)
    for t in &scene.textures {
        infos.push(TextureInfo { offset: texels.len() as u32, width: t.width, height: t.height, _pad: 0 });
        texels.extend_from_slice(&t.texels);
    }
    let env_texel_offset = texels.len() as u32;
    let mut p = SceneParams::default();
    match &scene.environment {
        Environment::Constant(c) => {
            p.env_info[0] = ENV_CONSTANT;
            p.env_a = c.extend(1.0).into();
        }
        Environment::Gradient { zenith, horizon, ground } => {
            p.env_info[0] = ENV_GRADIENT;
            p.env_a = zenith.extend(1.0).into();
            p.env_b = horizon.extend(1.0).into();
            p.env_c = ground.extend(1.0).into();
        }
        Environment::LatLong { width, height, texels: env, scale } => {
            p.env_info = [ENV_LATLONG, env_texel_offset, *width, *height];
            p.env_a = [1.0, 1.0, 1.0, *scale];
            texels.extend_from_slice(env);
        }
    }
    p.ambient = scene.ambient.extend(0.0).into();
    for (i, l) in scene.lights.iter().enumerate() {
        p.light_dir[i] = l.direction.normalize_or_zero().extend(0.0).into();
        p.light_color[i] = l.color.extend(0.0).into();
    }
    p.counts = [scene.lights.len() as u32, triangles.len() as u32, bvh.nodes.len() as u32, 0];

    let vertices = upload("scene.vertices", bytemuck::cast_slice(&scene.vertices))?;
    let triangles_buf = upload("scene.triangles", bytemuck::cast_slice(&triangles))?;
    let materials = upload("scene.materials", bytemuck::cast_slice(&scene.materials))?;
    let materials_diffuse = if scene.has_specular() {
        let diffuse: Vec<Material> = scene
            .materials
            .iter()
            .map(|m| if m.is_specular() { Material { kind: MaterialKind::Diffuse as u32, ..*m } } else { *m })
            .collect();
        Some(upload("scene.materials_diffuse", bytemuck::cast_slice(&diffuse))?)
    } else {
        None
    };
    let tri_geometry = upload("scene.tri_geometry", bytemuck::cast_slice(&tri_geometry))?;
    let chunk_bounds = upload("scene.chunk_bounds", bytemuck::cast_slice(&chunk_bounds(&geometry)))?;
    let bvh_nodes = upload("scene.bvh_nodes", bytemuck::cast_slice(&bvh.nodes))?;
    let texture_info = upload("scene.texture_info", bytemuck::cast_slice(&infos))?;
    let texels_buf = upload("scene.texels", bytemuck::cast_slice(&pack_texels(&texels)))?;
    let defaults = crate::settings::RenderSettings::default();
    let lens_table = LensTable::new(defaults.lens_samples, defaults.seed, upload)?;
    let params = memory.create_buffer("scene.params",
        std::mem::size_of::<SceneParams>() as u64,
        vk::BufferUsageFlags::UNIFORM_BUFFER,
        MemoryLocation::CpuToGpu,
    )?;
    let thin_walls = scene.materials.iter().any(|m| m.kind() == MaterialKind::Refractor && m.is_thin());
    let textured = scene.materials.iter().any(|m| m.base_color_texture != Material::NO_TEXTURE);
    Ok(GpuScene {
        thin_walls,
        textured,
        vertices,
        triangles: triangles_buf,
        materials,
        materials_diffuse,
        tri_geometry,
        chunk_bounds,
        bvh_nodes,
        texture_info,
        texels: texels_buf,
        params,
        lens_table,
        triangle_count: triangles.len() as u32,
        bvh,
        geometry,
        base_params: p,
        env_texel_offset,
    })
}

/// Checks a `#[repr(C)]` host mirror against the offsets glslang gave its block in a shader.
#[cfg(test)]
#[macro_export]
macro_rules! assert_block_layout {
    ($shader:expr, $block:expr, $ty:ty, [$($field:ident),* $(,)?]) => {{
        let words = $crate::vk::shaders::compile_with_names($shader).unwrap();
        let got = $crate::vk::reflect::block_offsets(&words, $block)
            .unwrap_or_else(|| panic!("block {} not found in {}", $block, $shader));
        let want: Vec<(String, u32)> = vec![$((stringify!($field).to_string(), std::mem::offset_of!($ty, $field) as u32)),*];
        assert_eq!(got, want, "layout of {} in {} differs from the host mirror", $block, $shader);
    }};
}

#[cfg(test)]
mod tests {
    #[test]
    fn texels_pack_to_halves_clamped_and_finite() {
        let p = super::pack_texels(&[[1.0, 0.5, -2.0, 0.0], [1e6, f32::NAN, f32::INFINITY, 0.1]]);
        assert_eq!(p[0], [0x3c00 | 0x3800 << 16, 0xc000]);
        assert_eq!(p[1][0], 0x7bff, "1e6 clamps to 65504 and NaN becomes 0");
        assert_eq!(p[1][1] & 0xffff, 0x7bff, "+inf clamps to 65504");
        let back = half::f16::from_bits((p[1][1] >> 16) as u16).to_f32();
        assert!((back - 0.1).abs() < 1e-4, "{back}");
    }

    use super::*;

    #[test]
    fn scene_params_match_the_shader() {
        assert_eq!(std::mem::size_of::<SceneParams>(), 304);
        crate::assert_block_layout!(
            "reference/trace.comp",
            "SceneData",
            SceneParams,
            [cam_position, cam_forward, cam_right, cam_up, env_a, env_b, env_c, env_info, ambient, light_dir, light_color, counts, image]
        );
    }

    /// The scene's arrays reach the shaders as texel buffers of 32-bit words (glsl/common/
    /// scene.glsl): its accessors (`vertex_at`, `material_at`, `texture_info_at`,
    /// `bvh_node_at`) take each field from the word at its offset here, so a host struct whose
    /// fields move must fail this before the images do.
    #[test]
    fn scene_structs_match_the_shader() {
        use crate::scene::{Material, Vertex};
        use std::mem::{offset_of, size_of};
        assert_eq!((size_of::<Vertex>(), offset_of!(Vertex, pos_u), offset_of!(Vertex, normal_v)), (32, 0, 16));
        assert_eq!(size_of::<Material>(), 64);
        assert_eq!(
            [
                offset_of!(Material, base_color),
                offset_of!(Material, emission),
                offset_of!(Material, kind),
                offset_of!(Material, base_color_texture),
                offset_of!(Material, ior),
                offset_of!(Material, flags),
                offset_of!(Material, absorption)
            ],
            [0, 16, 32, 36, 40, 44, 48]
        );
        assert_eq!(size_of::<TextureInfo>(), 16);
        assert_eq!([offset_of!(TextureInfo, offset), offset_of!(TextureInfo, width), offset_of!(TextureInfo, height)], [0, 4, 8]);
        use crate::bvh::BvhNode;
        assert_eq!(size_of::<BvhNode>(), 32);
        assert_eq!([offset_of!(BvhNode, bmin), offset_of!(BvhNode, first), offset_of!(BvhNode, bmax), offset_of!(BvhNode, count)], [0, 12, 16, 28]);
        // And the shaders read those arrays through texel buffers of the width the layout needs.
        let reference = crate::vk::shaders::interface("reference/trace.comp").unwrap();
        use crate::vk::spirv_interface::{BindingKind::TexelBuffer, TEXEL_FORMAT_RG32UI, TEXEL_FORMAT_RGBA32UI};
        let quad = Some(TexelBuffer { format: TEXEL_FORMAT_RGBA32UI });
        assert_eq!(reference.sets[0][..7], [quad, quad, quad, quad, quad, quad, Some(TexelBuffer { format: TEXEL_FORMAT_RG32UI })]);
        // The lens table (`lens_table::texels`: four f32 a sample) after the parameters.
        assert_eq!(reference.sets[0][8], Some(TexelBuffer { format: crate::vk::spirv_interface::TEXEL_FORMAT_RGBA32F }));
    }

    #[test]
    fn push_constants_match_the_shaders() {
        crate::assert_block_layout!(
            "reference/trace.comp",
            "TraceParams",
            crate::reference::TraceParams,
            [sample_begin, sample_end, sample_count, row_begin, row_end, bounces]
        );
        let words = crate::vk::shaders::compile_with_names("resolve/resolve.comp").unwrap();
        let got = crate::vk::reflect::block_offsets(&words, "ResolveParams").unwrap();
        assert_eq!(got.iter().map(|(_, o)| *o).collect::<Vec<_>>(), vec![0, 4, 8, 12]);
        assert_eq!(std::mem::size_of::<crate::resolve::ResolveParams>(), 16);
    }
}
