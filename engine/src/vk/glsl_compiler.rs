//! GLSL to SPIR-V through glslang (the `shaderc` crate). Shared by `build.rs`, which embeds the
//! SPIR-V of every pass at build time, and by the engine at run time (`validate-shaders`): one
//! set of options, so that both produce the same modules.
//!
//! Depends on `shaderc` and `std` only, because build.rs includes this file by path.

use std::path::{Path, PathBuf};

/// Compiles one compute shader. `root` is the `glsl/` directory; `#include "x/y.glsl"` resolves
/// against it (and `#include "y.glsl"` against the including file's directory first). `read`
/// fetches a file's text by its path relative to `root`, so that the run-time compiler can read
/// the sources embedded in the binary instead of the file system.
pub fn compile_compute(
    rel_path: &str,
    source: &str,
    read: &dyn Fn(&str) -> Option<String>,
    optimize: bool,
) -> Result<Vec<u32>, String> {
    let compiler = shaderc::Compiler::new().map_err(|e| format!("cannot create glslang compiler: {e}"))?;
    let mut options = shaderc::CompileOptions::new().map_err(|e| format!("cannot create compile options: {e}"))?;
    options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_2 as u32);
    options.set_target_spirv(shaderc::SpirvVersion::V1_5);
    options.set_source_language(shaderc::SourceLanguage::GLSL);
    // Unoptimised modules keep their debug names: the layout tests read block members by name.
    options.set_optimization_level(if optimize { shaderc::OptimizationLevel::Performance } else { shaderc::OptimizationLevel::Zero });
    options.set_warnings_as_errors();
    options.set_include_callback(|requested, kind, requester, _depth| {
        let requester_dir = Path::new(requester).parent().map(Path::to_path_buf).unwrap_or_default();
        let mut candidates: Vec<PathBuf> = Vec::new();
        if kind == shaderc::IncludeType::Relative {
            candidates.push(requester_dir.join(requested));
        }
        candidates.push(PathBuf::from(requested));
        for c in candidates {
            let key = normalize(&c);
            if let Some(content) = read(&key) {
                return Ok(shaderc::ResolvedInclude { resolved_name: key, content });
            }
        }
        Err(format!("cannot find include \"{requested}\" (from {requester})"))
    });
    let artifact = compiler
        .compile_into_spirv(source, shaderc::ShaderKind::Compute, rel_path, "main", Some(&options))
        .map_err(|e| e.to_string())?;
    if artifact.get_num_warnings() > 0 {
        return Err(artifact.get_warning_messages());
    }
    Ok(artifact.as_binary().to_vec())
}

/// `a/./b/../c.glsl` -> `a/c.glsl`, with forward slashes: the key under which a file is known.
pub fn normalize(p: &Path) -> String {
    let mut parts: Vec<String> = Vec::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                parts.pop();
            }
            std::path::Component::Normal(s) => parts.push(s.to_string_lossy().into_owned()),
            _ => {}
        }
    }
    parts.join("/")
}
