//! The shaders built into the library: SPIR-V compiled from `glsl/` at build time, plus the GLSL
//! sources, so that `validate-shaders` can recompile and check every module at run time.

use std::path::Path;

use crate::error::{Error, Result};

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

/// The embedded SPIR-V of a compute shader, by its path under `glsl/` (e.g. "reference/trace.comp").
pub fn spirv(path: &str) -> Result<Vec<u32>> {
    let bytes = SPIRV_MODULES
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(_, b)| *b)
        .ok_or_else(|| Error::Shader { file: path.into(), message: "no such shader is built into the library".into() })?;
    ash::util::read_spv(&mut std::io::Cursor::new(bytes))
        .map_err(|e| Error::Shader { file: path.into(), message: format!("embedded SPIR-V is malformed: {e}") })
}

/// The interface of a compute shader built in (`spirv_interface`), as build.rs reflected it
/// from its unoptimised module.
pub fn interface(path: &str) -> Result<crate::vk::spirv_interface::Interface> {
    use crate::vk::spirv_interface::{BindingKind, Interface};
    let (_, sets, local_size, push, constants) = INTERFACES
        .iter()
        .find(|(p, ..)| *p == path)
        .ok_or_else(|| Error::Shader { file: path.into(), message: "no such shader is built into the library".into() })?;
    let kind = |k: &u32| match k {
        1 => Some(BindingKind::Storage),
        2 => Some(BindingKind::Uniform),
        k if k & 0x100 != 0 => Some(BindingKind::TexelBuffer { format: k & 0xff }),
        _ => None,
    };
    Ok(Interface {
        sets: sets.iter().map(|s| s.iter().map(kind).collect()).collect(),
        local_size: *local_size,
        push_constant_bytes: *push,
        spec_constants: constants.iter().map(|&(name, id)| (name.to_string(), id)).collect(),
    })
}

/// Paths under `glsl/` of every compute shader built in.
pub fn compute_shaders() -> impl Iterator<Item = &'static str> {
    SPIRV_MODULES.iter().map(|(p, _)| *p)
}

/// Where GLSL comes from when compiling at run time.
pub enum SourceTree<'a> {
    /// The sources embedded at build time.
    Embedded,
    /// A `glsl/` directory on disk (for editing shaders without rebuilding).
    Dir(&'a Path),
}

impl SourceTree<'_> {
    /// The text of `rel` (a path under `glsl/`), `None` if it is not in the tree.
    pub fn read(&self, rel: &str) -> Option<String> {
        match self {
            SourceTree::Embedded => GLSL_SOURCES.iter().find(|(p, _)| *p == rel).map(|(_, s)| s.to_string()),
            SourceTree::Dir(d) => std::fs::read_to_string(d.join(rel)).ok(),
        }
    }

    /// Compute shaders in the tree, sorted.
    pub fn compute_shaders(&self) -> Vec<String> {
        match self {
            SourceTree::Embedded => compute_shaders().map(String::from).collect(),
            SourceTree::Dir(d) => {
                let mut out = Vec::new();
                walk(d, d, &mut out);
                out.sort();
                out
            }
        }
    }
}

fn walk(dir: &Path, root: &Path, out: &mut Vec<String>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, root, out);
        } else if p.extension().is_some_and(|x| x == "comp") {
            if let Ok(rel) = p.strip_prefix(root) {
                out.push(super::glsl_compiler::normalize(rel));
            }
        }
    }
}

/// Compiles one compute shader of a source tree at run time; errors name the file and line.
pub fn compile(tree: &SourceTree, rel: &str) -> Result<Vec<u32>> {
    let source = tree.read(rel).ok_or_else(|| Error::Shader { file: rel.into(), message: "not found".into() })?;
    super::glsl_compiler::compile_compute(rel, &source, &|k| tree.read(k), true)
        .map_err(|message| Error::Shader { file: rel.into(), message })
}

/// The embedded shader compiled without optimisation, so that it keeps its debug names (the
/// block layouts are the same: the front end decides them).
pub fn compile_with_names(rel: &str) -> Result<Vec<u32>> {
    let tree = SourceTree::Embedded;
    let source = tree.read(rel).ok_or_else(|| Error::Shader { file: rel.into(), message: "not found".into() })?;
    super::glsl_compiler::compile_compute(rel, &source, &|k| tree.read(k), false)
        .map_err(|message| Error::Shader { file: rel.into(), message })
}

/// Outcome of compiling and validating one shader.
#[derive(Debug)]
pub struct ShaderCheck {
    /// The shader, as its path under `glsl/`.
    pub path: String,
    /// Words of its SPIR-V module (0 where it failed).
    pub words: usize,
    /// `None` when it compiled and `spirv-val` accepted it.
    pub error: Option<String>,
}

/// Compiles every compute shader of the tree and runs `spirv-val` (SPIRV-Tools) on each module
/// with the Vulkan 1.2 environment. `spirv_val` is the program to run.
pub fn validate_all(tree: &SourceTree, spirv_val: &str) -> Vec<ShaderCheck> {
    tree.compute_shaders()
        .into_iter()
        .map(|path| {
            let result = compile(tree, &path).map_err(|e| e.to_string()).and_then(|words| {
                run_spirv_val(spirv_val, &path, &words).map(|_| words.len())
            });
            match result {
                Ok(words) => ShaderCheck { path, words, error: None },
                Err(e) => ShaderCheck { path, words: 0, error: Some(e) },
            }
        })
        .collect()
}

fn run_spirv_val(program: &str, path: &str, words: &[u32]) -> std::result::Result<(), String> {
    use std::io::Write;
    // The module goes through standard input: no file to name, to collide with a parallel
    // validation of the same shader, or to leave behind.
    let mut child = std::process::Command::new(program)
        .args(["--target-env", "vulkan1.2", "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run {program}: {e} (Debian: spirv-tools)"))?;
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    // A validator that exits before reading all of it reports why on its own output.
    let written = child.stdin.take().map(|mut stdin| stdin.write_all(&bytes));
    let out = child.wait_with_output().map_err(|e| format!("{program} on {path}: {e}"))?;
    if out.status.success() {
        if let Some(Err(e)) = written {
            return Err(format!("{program} on {path}: {e}"));
        }
        Ok(())
    } else {
        Err(format!("spirv-val: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The module reaches spirv-val through its standard input: a valid one passes, a broken
    /// one fails with the validator's own words, and a missing program is named.
    #[test]
    fn spirv_val_reads_the_module_from_its_input() {
        let words = compile(&SourceTree::Embedded, "resolve/resolve.comp").unwrap();
        assert!(run_spirv_val("spirv-val", "resolve/resolve.comp", &words).is_ok());
        let mut broken = words.clone();
        broken.truncate(words.len() / 2);
        let e = run_spirv_val("spirv-val", "resolve/resolve.comp", &broken).unwrap_err();
        assert!(e.starts_with("spirv-val: ") && e.len() > "spirv-val: ".len(), "{e}");
        let e = run_spirv_val("dofray-no-such-validator", "resolve/resolve.comp", &words).unwrap_err();
        assert!(e.contains("cannot run dofray-no-such-validator"), "{e}");
    }
}
