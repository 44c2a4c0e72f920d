//! Compiles every compute shader under `glsl/` to SPIR-V with glslang (shaderc) and embeds the
//! modules and the GLSL sources in the library. A compile error stops the build with the file and
//! line that glslang reports.

#[path = "src/vk/glsl_compiler.rs"]
mod glsl_compiler;
#[path = "src/vk/spirv_interface.rs"]
#[allow(dead_code)]
mod spirv_interface;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn collect(dir: &Path, root: &Path, out: &mut BTreeMap<String, PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).expect("read glsl dir").map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            collect(&p, root, out);
        } else if matches!(p.extension().and_then(|e| e.to_str()), Some("comp" | "glsl")) {
            let rel = glsl_compiler::normalize(p.strip_prefix(root).unwrap());
            out.insert(rel, p);
        }
    }
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let root = manifest.join("../glsl");
    println!("cargo:rerun-if-changed={}", root.display());
    println!("cargo:rerun-if-changed=src/vk/glsl_compiler.rs");
    println!("cargo:rerun-if-changed=src/vk/spirv_interface.rs");
    let mut files = BTreeMap::new();
    collect(&root, &root, &mut files);
    for p in files.values() {
        println!("cargo:rerun-if-changed={}", p.display());
    }
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    let read = |key: &str| files.get(key).and_then(|p| std::fs::read_to_string(p).ok());

    let mut code = String::new();
    code.push_str("/// (path under glsl/, GLSL text) of every shader and header.\n");
    code.push_str("pub static GLSL_SOURCES: &[(&str, &str)] = &[\n");
    for (rel, p) in &files {
        writeln!(code, "    ({rel:?}, include_str!({:?})),", p.display().to_string()).unwrap();
    }
    code.push_str("];\n\n/// (path under glsl/, SPIR-V bytes) of every compute shader.\n");
    code.push_str("pub static SPIRV_MODULES: &[(&str, &[u8])] = &[\n");
    let mut errors = Vec::new();
    let mut interfaces = String::new();
    for (rel, p) in files.iter().filter(|(r, _)| r.ends_with(".comp")) {
        let source = std::fs::read_to_string(p).unwrap();
        match glsl_compiler::compile_compute(rel, &source, &read, true) {
            Ok(words) => {
                let spv = out_dir.join(rel.replace('/', "__") + ".spv");
                let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
                std::fs::write(&spv, bytes).unwrap();
                writeln!(code, "    ({rel:?}, include_bytes!({:?})),", spv.display().to_string()).unwrap();
            }
            Err(e) => errors.push(format!("glsl/{rel}:\n{e}")),
        }
        // The interface from the unoptimised module, where no declared binding is stripped:
        // every pass that shares a header declares the same sets.
        match glsl_compiler::compile_compute(rel, &source, &read, false).and_then(|w| spirv_interface::reflect(&w)) {
            Ok(i) => {
                let kind = |k: &Option<spirv_interface::BindingKind>| match k {
                    None => 0u32,
                    Some(spirv_interface::BindingKind::Storage) => 1,
                    Some(spirv_interface::BindingKind::Uniform) => 2,
                    Some(spirv_interface::BindingKind::TexelBuffer { format }) => 0x100 | format,
                };
                let sets: Vec<String> = i.sets.iter().map(|s| format!("&{:?}", s.iter().map(kind).collect::<Vec<u32>>())).collect();
                let constants: Vec<String> = i.spec_constants.iter().map(|(name, id)| format!("({name:?}, {id})")).collect();
                writeln!(interfaces, "    ({rel:?}, &[{}], {:?}, {}, &[{}]),", sets.join(", "), i.local_size, i.push_constant_bytes, constants.join(", ")).unwrap();
            }
            Err(e) => errors.push(format!("glsl/{rel}: interface: {e}")),
        }
    }
    code.push_str("];\n");
    code.push_str("\n/// One compute shader's interface: path under glsl/, binding kinds per set (0 none,\n/// 1 storage, 2 uniform, 0x100 + SPIR-V image format a texel buffer), local size,\n/// push-constant bytes, (name, constant_id) of each specialization constant.\n");
    code.push_str("pub type InterfaceRow = (&'static str, &'static [&'static [u32]], [u32; 3], u32, &'static [(&'static str, u32)]);\n");
    code.push_str("\n/// The interface of every compute shader, reflected from its SPIR-V.\n");
    code.push_str("pub static INTERFACES: &[InterfaceRow] = &[\n");
    code.push_str(&interfaces);
    code.push_str("];\n");
    if !errors.is_empty() {
        panic!("shader compilation failed:\n{}", errors.join("\n"));
    }
    std::fs::write(out_dir.join("shaders.rs"), code).unwrap();
}
