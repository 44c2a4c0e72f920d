//! Reading files, treating every name as hostile: the rules under every loader of the crate
//! (the scene's `file`, `gltf_import` and `textures`, and `image_io`'s EXR reader).
//!
//! - A name inside a file (a glTF URI, a scene's `file = "..."`) must resolve, after following
//!   symbolic links, to a path inside the directory of the file that names it
//!   ([`resolve_inside`]): no absolute paths, no `..` out of it, no link out of it.
//! - Only regular files are read ([`read_capped`]): a FIFO would block forever, `/dev/zero` and
//!   `/dev/urandom` never end. The file is opened non-blocking (so that opening a FIFO cannot
//!   block either) and checked on the open handle, so that a swap between check and open does
//!   not get past it.
//! - The read itself stops one byte past the cap, whatever length the OS reports (0 for many
//!   special files, and a file may grow while it is read).
//!
//! It imports nothing from the crate, so that every module that reads a file can use it.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a named file was not read.
#[derive(Debug)]
pub enum ReadError {
    /// The OS refused (missing, unreadable).
    Io(std::io::Error),
    /// Not a regular file: a directory, FIFO, socket or device.
    NotRegular(&'static str),
    /// Longer than the cap (bytes).
    TooLarge(u64),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Io(e) => write!(f, "{e}"),
            ReadError::NotRegular(kind) => write!(f, "not a regular file (a {kind}); only regular files are read"),
            ReadError::TooLarge(cap) => write!(f, "longer than the limit of {cap} bytes"),
        }
    }
}

fn kind_of(ft: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "directory"
    } else if ft.is_fifo() {
        "FIFO"
    } else if ft.is_socket() {
        "socket"
    } else if ft.is_char_device() {
        "character device"
    } else if ft.is_block_device() {
        "block device"
    } else {
        "special file"
    }
}

/// Reads all of the regular file `path`, at most `cap` bytes.
pub fn read_capped(path: &Path, cap: u64) -> Result<Vec<u8>, ReadError> {
    use std::os::unix::fs::OpenOptionsExt;
    // O_NONBLOCK: opening a FIFO with no writer returns at once instead of blocking; it has no
    // effect on reading a regular file. (0o4000 on every Linux architecture Rust supports.)
    const O_NONBLOCK: i32 = 0o4000;
    // Checked before opening too: opening some devices has side effects (a tape rewinds).
    let before = std::fs::metadata(path).map_err(ReadError::Io)?;
    if !before.is_file() {
        return Err(ReadError::NotRegular(kind_of(before.file_type())));
    }
    let file = std::fs::OpenOptions::new().read(true).custom_flags(O_NONBLOCK).open(path).map_err(ReadError::Io)?;
    let meta = file.metadata().map_err(ReadError::Io)?;
    if !meta.is_file() {
        return Err(ReadError::NotRegular(kind_of(meta.file_type())));
    }
    if meta.len() > cap {
        return Err(ReadError::TooLarge(cap));
    }
    // The reported length only sizes the first allocation; the read is bounded by `take`.
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(cap.saturating_add(1)).read_to_end(&mut bytes).map_err(ReadError::Io)?;
    if bytes.len() as u64 > cap {
        return Err(ReadError::TooLarge(cap));
    }
    Ok(bytes)
}

/// Why a name inside a file does not resolve to a file that may be read.
#[derive(Debug)]
pub enum ResolveError {
    /// The name leaves the directory (absolute, `..`, a symbolic link out), or is malformed.
    Refused(String),
    /// The name stays inside, but the file is missing or unreadable.
    Io(PathBuf, std::io::Error),
}

/// Resolves `name` (a relative path, already percent-decoded where it came from a URI) against
/// `dir`, and checks that the result, with every symbolic link followed, lies inside `dir`
/// (itself resolved). Returns the resolved path.
pub fn resolve_inside(dir: &Path, name: &str) -> Result<PathBuf, ResolveError> {
    let refused = |m: String| Err(ResolveError::Refused(m));
    if name.is_empty() {
        return refused("an empty path".into());
    }
    if name.contains('\0') {
        return refused("a path with a NUL byte".into());
    }
    if Path::new(name).is_absolute() {
        return refused("an absolute path; only paths relative to the naming file's directory are read".into());
    }
    let root = std::fs::canonicalize(dir).map_err(|e| ResolveError::Io(dir.to_owned(), e))?;
    let joined = root.join(name);
    let resolved = match std::fs::canonicalize(&joined) {
        Ok(p) => p,
        // A missing file: say so, but only once its name is known to stay inside (so that the
        // answer does not tell whether a file outside exists).
        Err(e) => {
            if escapes_lexically(name) {
                return refused(outside(&root));
            }
            return Err(ResolveError::Io(joined, e));
        }
    };
    if !resolved.starts_with(&root) {
        return refused(outside(&root));
    }
    Ok(resolved)
}

fn outside(root: &Path) -> String {
    format!("it resolves to a file outside {} (the directory of the file that names it)", root.display())
}

/// Whether `..` components take a relative path above its starting point.
fn escapes_lexically(name: &str) -> bool {
    let mut depth = 0i64;
    for c in Path::new(name).components() {
        match c {
            std::path::Component::ParentDir => depth -= 1,
            std::path::Component::Normal(_) => depth += 1,
            _ => {}
        }
        if depth < 0 {
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lexical_escape() {
        assert!(escapes_lexically("../a"));
        assert!(escapes_lexically("a/../../b"));
        assert!(!escapes_lexically("a/../b"));
        assert!(!escapes_lexically("./a"));
    }

    #[test]
    fn reads_are_bounded_by_the_cap() {
        let dir = std::env::temp_dir().join(format!("dofray_files_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("ten.bin");
        std::fs::write(&f, [7u8; 10]).unwrap();
        assert_eq!(read_capped(&f, 10).unwrap().len(), 10);
        assert!(matches!(read_capped(&f, 9), Err(ReadError::TooLarge(9))));
        assert!(matches!(read_capped(&dir, 100), Err(ReadError::NotRegular("directory"))));
        assert!(matches!(read_capped(Path::new("/dev/zero"), 100), Err(ReadError::NotRegular("character device"))));
        assert_eq!(resolve_inside(&dir, "ten.bin").unwrap(), std::fs::canonicalize(&f).unwrap());
        assert!(matches!(resolve_inside(&dir, "../x"), Err(ResolveError::Refused(m)) if m.contains("outside")));
        assert!(matches!(resolve_inside(&dir, "/etc/passwd"), Err(ResolveError::Refused(m)) if m.contains("absolute")));
        assert!(matches!(resolve_inside(&dir, "missing.bin"), Err(ResolveError::Io(..))));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
