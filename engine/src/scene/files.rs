//! Reading the files a scene names, treating every name as hostile.
//!
//! Place in the frame: under every scene loader (`file`, `gltf_import`, `textures`). A scene
//! file, a glTF file or a URI inside one names a file; what may be read is decided by
//! `crate::files` ([`resolve_inside`], [`read_capped`]), whose rules this module applies with
//! the scene's budget and errors.

use std::path::{Path, PathBuf};

pub use crate::files::{read_capped, resolve_inside, ReadError, ResolveError};

use super::error::SceneError;
use super::mesh::{over_budget, Budget};

/// Reads a file the caller named (a name found inside a file goes through [`resolve_inside`]
/// first) within the budget's `file_bytes`, and charges it.
pub fn read_file(path: &Path, budget: &mut Budget) -> Result<Vec<u8>, SceneError> {
    let bytes = read_capped(path, budget.file_bytes as u64).map_err(|e| match e {
        ReadError::Io(source) => SceneError::Io { path: path.to_owned(), source },
        ReadError::TooLarge(_) => SceneError::TooLarge {
            path: path.to_owned(),
            message: over_budget("bytes of the file", budget.file_bytes + 1, budget.file_bytes, "file_bytes"),
        },
        e @ ReadError::NotRegular(_) => {
            SceneError::Forbidden { path: path.to_owned(), uri: path.display().to_string(), message: e.to_string() }
        }
    })?;
    budget.file_bytes -= bytes.len();
    Ok(bytes)
}

/// Resolves a name found inside `naming_file` (a scene's `file = ...`) against `dir`, as
/// [`resolve_inside`], with the errors a loader returns.
pub fn resolve_named(naming_file: &Path, dir: &Path, name: &str) -> Result<PathBuf, SceneError> {
    resolve_inside(dir, name).map_err(|e| match e {
        ResolveError::Refused(message) => {
            SceneError::Forbidden { path: naming_file.to_owned(), uri: name.to_owned(), message }
        }
        ResolveError::Io(path, source) => SceneError::Io { path, source },
    })
}

