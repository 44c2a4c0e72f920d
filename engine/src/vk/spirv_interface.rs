//! A compute shader's interface, read from its SPIR-V: the descriptor bindings of each set with
//! their kinds, the workgroup size, the size of the push-constant block and the names and ids of
//! its specialization constants. The shader is the one
//! place its interface is written: `build.rs` reflects every pass from its unoptimised module
//! (where no declared binding has been stripped) and embeds the result beside the optimised
//! SPIR-V, and `ComputePipeline` builds its layouts from it.
//!
//! Depends on `std` only, because build.rs includes this file by path.

use std::collections::HashMap;

/// The kind of a descriptor binding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    /// A storage buffer (`buffer` block).
    Storage,
    /// A uniform buffer (`uniform` block).
    Uniform,
    /// A storage texel buffer (`imageBuffer` with a declared format): read with `imageLoad`,
    /// which devices that run lanes in lock step can gather in one instruction where a storage
    /// buffer's load of a different element per lane takes a loop over the lanes. `format` is
    /// the SPIR-V image format (`TEXEL_FORMAT_*`).
    TexelBuffer {
        /// The SPIR-V image format the shader declares.
        format: u32,
    },
}

/// SPIR-V image formats a texel buffer may declare (`ImageFormat` in the SPIR-V spec).
pub const TEXEL_FORMAT_RGBA32F: u32 = 1;
/// `r32f`.
pub const TEXEL_FORMAT_R32F: u32 = 3;
/// `rg32f`.
pub const TEXEL_FORMAT_RG32F: u32 = 6;
/// `rgba32ui`.
pub const TEXEL_FORMAT_RGBA32UI: u32 = 30;
/// `r32ui`.
pub const TEXEL_FORMAT_R32UI: u32 = 33;
/// `rg32ui`.
pub const TEXEL_FORMAT_RG32UI: u32 = 35;

/// Bytes of one texel of a format above; `None` for any other.
pub fn texel_format_bytes(format: u32) -> Option<u32> {
    match format {
        TEXEL_FORMAT_R32F | TEXEL_FORMAT_R32UI => Some(4),
        TEXEL_FORMAT_RG32F | TEXEL_FORMAT_RG32UI => Some(8),
        TEXEL_FORMAT_RGBA32F | TEXEL_FORMAT_RGBA32UI => Some(16),
        _ => None,
    }
}

/// What a compute shader declares.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Interface {
    /// Per descriptor set (index = set number, every set up to the highest declared), the kind
    /// of each binding (index = binding number); `None` where the shader declares none.
    pub sets: Vec<Vec<Option<BindingKind>>>,
    /// `local_size_x/y/z`.
    pub local_size: [u32; 3],
    /// Bytes of the push-constant block, 0 without one.
    pub push_constant_bytes: u32,
    /// Its specialization constants: (name, `constant_id`), in the order of their ids.
    pub spec_constants: Vec<(String, u32)>,
}

const OP_NAME: u32 = 5;
const OP_EXECUTION_MODE: u32 = 16;
const OP_TYPE_BOOL: u32 = 20;
const OP_TYPE_INT: u32 = 21;
const OP_TYPE_FLOAT: u32 = 22;
const OP_TYPE_VECTOR: u32 = 23;
const OP_TYPE_MATRIX: u32 = 24;
const OP_TYPE_IMAGE: u32 = 25;
const OP_TYPE_SAMPLER: u32 = 26;
const OP_TYPE_SAMPLED_IMAGE: u32 = 27;
const OP_TYPE_ARRAY: u32 = 28;
const OP_TYPE_STRUCT: u32 = 30;
const OP_TYPE_POINTER: u32 = 32;
const OP_CONSTANT: u32 = 43;
const OP_VARIABLE: u32 = 59;
const OP_DECORATE: u32 = 71;
const OP_MEMBER_DECORATE: u32 = 72;
const OP_EXECUTION_MODE_ID: u32 = 331;

const MODE_LOCAL_SIZE: u32 = 17;
const MODE_LOCAL_SIZE_ID: u32 = 38;

const DIM_BUFFER: u32 = 5;
const IMAGE_STORAGE: u32 = 2;

const DECORATION_SPEC_ID: u32 = 1;
const DECORATION_BUFFER_BLOCK: u32 = 3;
const DECORATION_ARRAY_STRIDE: u32 = 6;
const DECORATION_MATRIX_STRIDE: u32 = 7;
const DECORATION_BINDING: u32 = 33;
const DECORATION_DESCRIPTOR_SET: u32 = 34;
const DECORATION_OFFSET: u32 = 35;

const STORAGE_UNIFORM_CONSTANT: u32 = 0;
const STORAGE_UNIFORM: u32 = 2;
const STORAGE_PUSH_CONSTANT: u32 = 9;
const STORAGE_STORAGE_BUFFER: u32 = 12;

enum Type {
    Scalar(u32),
    Vector(u32, u32),
    /// Columns (each `MatrixStride` apart).
    Matrix(u32),
    Array(u32, u32),
    Struct(Vec<u32>),
    /// The pointee.
    Pointer(u32),
    /// Dim, Sampled (1 with a sampler, 2 storage), image format.
    Image(u32, u32, u32),
}

/// Reads the interface of a compute module; an error names what the module lacks.
pub fn reflect(spirv: &[u32]) -> Result<Interface, String> {
    if spirv.len() < 5 || spirv[0] != 0x0723_0203 {
        return Err("not a SPIR-V module".into());
    }
    let mut types: HashMap<u32, Type> = HashMap::new();
    let mut constants: HashMap<u32, u32> = HashMap::new();
    let mut sets: HashMap<u32, u32> = HashMap::new();
    let mut bindings: HashMap<u32, u32> = HashMap::new();
    let mut buffer_blocks: Vec<u32> = Vec::new();
    let mut strides: HashMap<u32, u32> = HashMap::new();
    let mut offsets: HashMap<(u32, u32), u32> = HashMap::new();
    let mut variables: Vec<(u32, u32, u32)> = Vec::new();
    let mut local_size = None;
    let mut names: HashMap<u32, String> = HashMap::new();
    let mut spec_ids: Vec<(u32, u32)> = Vec::new();
    let mut i = 5;
    while i < spirv.len() {
        let count = (spirv[i] >> 16) as usize;
        let op = spirv[i] & 0xffff;
        if count == 0 || i + count > spirv.len() {
            return Err(format!("malformed instruction at word {i}"));
        }
        let w = &spirv[i..i + count];
        match op {
            OP_NAME if count >= 3 => {
                // A nul-terminated UTF-8 string packed four bytes a word, little end first.
                let bytes: Vec<u8> = w[2..].iter().flat_map(|x| x.to_le_bytes()).take_while(|&b| b != 0).collect();
                names.insert(w[1], String::from_utf8_lossy(&bytes).into_owned());
            }
            OP_EXECUTION_MODE if count >= 6 && w[2] == MODE_LOCAL_SIZE => local_size = Some([w[3], w[4], w[5]]),
            OP_EXECUTION_MODE_ID if count >= 3 && w[2] == MODE_LOCAL_SIZE_ID => {
                return Err("the workgroup size is a specialization constant (LocalSizeId): not supported".into())
            }
            OP_TYPE_BOOL if count >= 2 => {
                types.insert(w[1], Type::Scalar(4));
            }
            OP_TYPE_INT | OP_TYPE_FLOAT if count >= 3 => {
                types.insert(w[1], Type::Scalar(w[2] / 8));
            }
            OP_TYPE_VECTOR if count >= 4 => {
                types.insert(w[1], Type::Vector(w[2], w[3]));
            }
            OP_TYPE_MATRIX if count >= 4 => {
                types.insert(w[1], Type::Matrix(w[3]));
            }
            OP_TYPE_ARRAY if count >= 4 => {
                types.insert(w[1], Type::Array(w[2], w[3]));
            }
            OP_TYPE_IMAGE if count >= 9 => {
                types.insert(w[1], Type::Image(w[3], w[7], w[8]));
            }
            // Samplers and sampled images: refused as images of no supported kind.
            OP_TYPE_SAMPLER | OP_TYPE_SAMPLED_IMAGE if count >= 2 => {
                types.insert(w[1], Type::Image(0, 0, 0));
            }
            OP_TYPE_STRUCT if count >= 2 => {
                types.insert(w[1], Type::Struct(w[2..].to_vec()));
            }
            OP_TYPE_POINTER if count >= 4 => {
                types.insert(w[1], Type::Pointer(w[3]));
            }
            OP_CONSTANT if count >= 4 => {
                constants.insert(w[2], w[3]);
            }
            OP_VARIABLE if count >= 4 => variables.push((w[2], w[1], w[3])),
            OP_DECORATE if count >= 3 => match w[2] {
                DECORATION_DESCRIPTOR_SET if count >= 4 => {
                    sets.insert(w[1], w[3]);
                }
                DECORATION_BINDING if count >= 4 => {
                    bindings.insert(w[1], w[3]);
                }
                DECORATION_BUFFER_BLOCK => buffer_blocks.push(w[1]),
                DECORATION_SPEC_ID if count >= 4 => spec_ids.push((w[1], w[3])),
                DECORATION_ARRAY_STRIDE | DECORATION_MATRIX_STRIDE if count >= 4 => {
                    strides.insert(w[1], w[3]);
                }
                _ => {}
            },
            OP_MEMBER_DECORATE if count >= 5 && w[3] == DECORATION_OFFSET => {
                offsets.insert((w[1], w[2]), w[4]);
            }
            _ => {}
        }
        i += count;
    }
    let local_size = local_size.ok_or("the module has no LocalSize execution mode")?;

    let size_of = |id: u32| -> Result<u32, String> { type_size(id, &types, &constants, &strides, &offsets, 0) };
    let mut out_sets: Vec<Vec<Option<BindingKind>>> = Vec::new();
    let mut push_constant_bytes = 0;
    for &(var, pointer, storage) in &variables {
        let pointee = match types.get(&pointer) {
            Some(Type::Pointer(t)) => *t,
            _ => continue,
        };
        let kind = match storage {
            STORAGE_STORAGE_BUFFER => BindingKind::Storage,
            STORAGE_UNIFORM if buffer_blocks.contains(&pointee) => BindingKind::Storage,
            STORAGE_UNIFORM => BindingKind::Uniform,
            STORAGE_UNIFORM_CONSTANT => match types.get(&pointee) {
                Some(&Type::Image(DIM_BUFFER, IMAGE_STORAGE, format)) if texel_format_bytes(format).is_some() => BindingKind::TexelBuffer { format },
                Some(Type::Image(..)) => {
                    return Err(format!("image variable %{var}: only storage texel buffers of 32-bit r, rg or rgba formats are supported"))
                }
                _ => continue,
            },
            STORAGE_PUSH_CONSTANT => {
                push_constant_bytes = size_of(pointee)?;
                continue;
            }
            _ => continue,
        };
        let (Some(&set), Some(&binding)) = (sets.get(&var), bindings.get(&var)) else {
            return Err(format!("buffer variable %{var} has no set or binding"));
        };
        let (set, binding) = (set as usize, binding as usize);
        if set >= 8 || binding >= 64 {
            return Err(format!("set {set} binding {binding}: beyond what the engine lays out (sets < 8, bindings < 64)"));
        }
        if out_sets.len() <= set {
            out_sets.resize(set + 1, Vec::new());
        }
        if out_sets[set].len() <= binding {
            out_sets[set].resize(binding + 1, None);
        }
        if out_sets[set][binding].is_some_and(|k| k != kind) {
            return Err(format!("set {set} binding {binding} is declared twice with different kinds"));
        }
        out_sets[set][binding] = Some(kind);
    }
    let mut spec_constants: Vec<(String, u32)> =
        spec_ids.iter().map(|&(target, id)| (names.get(&target).cloned().unwrap_or_default(), id)).collect();
    spec_constants.sort_by_key(|&(_, id)| id);
    Ok(Interface { sets: out_sets, local_size, push_constant_bytes, spec_constants })
}

fn type_size(
    id: u32,
    types: &HashMap<u32, Type>,
    constants: &HashMap<u32, u32>,
    strides: &HashMap<u32, u32>,
    offsets: &HashMap<(u32, u32), u32>,
    depth: u32,
) -> Result<u32, String> {
    if depth > 16 {
        return Err("type nesting too deep".into());
    }
    let rec = |t: u32| type_size(t, types, constants, strides, offsets, depth + 1);
    match types.get(&id) {
        Some(Type::Scalar(bytes)) => Ok(*bytes),
        Some(Type::Vector(t, n)) => Ok(rec(*t)? * n),
        Some(Type::Matrix(cols)) => Ok(strides.get(&id).copied().unwrap_or(16) * cols),
        Some(Type::Array(t, len)) => {
            let n = *constants.get(len).ok_or("array length is not a constant")?;
            Ok(strides.get(&id).copied().map_or_else(|| rec(*t), Ok)? * n)
        }
        Some(Type::Struct(members)) => {
            let mut end = 0;
            for (m, &t) in members.iter().enumerate() {
                let off = offsets.get(&(id, m as u32)).copied().unwrap_or(0);
                end = end.max(off + rec(t)?);
            }
            Ok(end)
        }
        Some(Type::Pointer(_)) => Ok(8),
        Some(Type::Image(..)) => Err(format!("type %{id} is an image: it has no size in a block")),
        None => Err(format!("type %{id} is not known")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use BindingKind::{Storage, TexelBuffer, Uniform};

    #[test]
    fn the_interfaces_of_built_in_passes() {
        let resolve = crate::vk::shaders::interface("resolve/resolve.comp").unwrap();
        assert_eq!(resolve, Interface { sets: vec![vec![Some(Storage)]], local_size: [64, 1, 1], push_constant_bytes: 16, spec_constants: vec![] });
        // The scene's set (seven texel buffers, the parameters' uniform, the lens table), then
        // the setup's own.
        let setup = crate::vk::shaders::interface("primary/raster_setup.comp").unwrap();
        let texels = |format| Some(TexelBuffer { format });
        assert_eq!(setup.sets[0], [vec![texels(TEXEL_FORMAT_RGBA32UI); 6], vec![texels(TEXEL_FORMAT_RG32UI), Some(Uniform), texels(TEXEL_FORMAT_RGBA32F)]].concat());
        assert_eq!(setup.sets[1], [vec![Some(Uniform)], vec![Some(Storage); 6]].concat());
        assert_eq!((setup.local_size, setup.push_constant_bytes), ([64, 1, 1], 0));
        // Passes that share a header share its sets: the four geometry passes of the peeling.
        let sets: Vec<_> = ["peel_histogram", "peel_histogram_small", "peel_buckets", "peel_buckets_small"]
            .iter()
            .map(|p| crate::vk::shaders::interface(&format!("primary/{p}.comp")).unwrap().sets)
            .collect();
        assert!(sets.windows(2).all(|w| w[0] == w[1]));
    }

    #[test]
    fn specialization_constants_are_read_with_their_names_and_ids() {
        let i = reflect_glsl("layout(constant_id = 7) const bool SEVEN = true;\nlayout(constant_id = 2) const uint TWO = 3u;\nuint f() { return SEVEN ? TWO : 0u; }").unwrap();
        assert_eq!(i.spec_constants, [("TWO".to_string(), 2), ("SEVEN".to_string(), 7)]);
        // A built-in pass: the classification's, whose pipelines the host builds by these names.
        let specular = crate::vk::shaders::interface("secondary/specular_pixels.comp").unwrap();
        for (name, id) in [("COUNT_ONLY", 20), ("POLYHEDRON_PIPELINE", 12), ("FRESNEL_PIPELINE", 0)] {
            assert!(specular.spec_constants.contains(&(name.to_string(), id)), "{name} {id}: {:?}", specular.spec_constants);
        }
    }

    fn reflect_glsl(body: &str) -> Result<Interface, String> {
        let source = format!("#version 460\nlayout(local_size_x = 1) in;\n{body}\nvoid main() {{}}\n");
        let words = crate::vk::glsl_compiler::compile_compute("test.comp", &source, &|_| None, false)?;
        reflect(&words)
    }

    #[test]
    fn texel_buffers_are_read_with_their_format_and_other_images_refused() {
        let ok = reflect_glsl(
            "layout(set = 0, binding = 1, rg32ui) uniform readonly uimageBuffer a;\n\
             layout(set = 0, binding = 2, r32f) uniform readonly imageBuffer b;\n\
             void use_them() { imageLoad(a, 0); imageLoad(b, 0); }",
        )
        .unwrap();
        assert_eq!(ok.sets[0], [None, Some(TexelBuffer { format: TEXEL_FORMAT_RG32UI }), Some(TexelBuffer { format: TEXEL_FORMAT_R32F })]);
        for refused in [
            "layout(set = 0, binding = 0, rgba16f) uniform readonly imageBuffer a;",
            "layout(set = 0, binding = 0) uniform sampler2D a;",
            "layout(set = 0, binding = 0, r32ui) uniform readonly uimage2D a;",
        ] {
            let e = reflect_glsl(refused).unwrap_err();
            assert!(e.contains("storage texel buffers"), "{refused}: {e}");
        }
    }

    #[test]
    fn a_module_without_a_workgroup_size_or_of_garbage_is_an_error() {
        assert!(reflect(&[1, 2, 3]).is_err());
        assert!(reflect(&[0x0723_0203, 0x0001_0500, 0, 10, 0]).unwrap_err().contains("LocalSize"));
        // An instruction whose word count runs past the end.
        assert!(reflect(&[0x0723_0203, 0x0001_0500, 0, 10, 0, 0x0009_0010]).unwrap_err().contains("malformed"));
    }
}
