//! Why a scene could not be loaded: the one error type of every loader in `scene` (the scene
//! file, the glTF importer, the texture decoders, the file reader, the validation).
//!
//! Place in the frame: below every loader, which all return it; it lives apart from them so
//! that none of them imports from another loader for its error type.

use std::path::PathBuf;

use thiserror::Error;

/// Why a scene (or one of the files it names) could not be loaded. Every variant names the file
/// concerned, and says what in it is wrong.
#[derive(Debug, Error)]
pub enum SceneError {
    /// A file could not be read (missing, unreadable, not UTF-8 for a scene file).
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The scene file is not valid TOML, or does not match the format (unknown key, wrong type).
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse { path: PathBuf, line: usize, column: usize, message: String },

    /// A glTF file is malformed (container, JSON, validation, structure).
    #[error("{}: invalid glTF: {message}", path.display())]
    Gltf { path: PathBuf, message: String },

    /// An index (vertex index, sparse element index) points past the end of what it indexes.
    #[error("{}: {what} {index} is out of range (there are {count})", path.display())]
    InvalidIndex { path: PathBuf, what: String, index: u64, count: u64 },

    /// A position, normal, texture coordinate, transform, factor or texel is NaN or infinite.
    #[error("{}: {what} is not finite (NaN or infinity)", path.display())]
    NonFinite { path: PathBuf, what: String },

    /// A file or URI that may not be read: outside the directory of the file that names it
    /// (absolute, `..`, a symbolic link out), or not a regular file (a FIFO, a device, a
    /// directory).
    #[error("{}: '{uri}' is not read: {message}", path.display())]
    Forbidden { path: PathBuf, uri: String, message: String },

    /// A glTF buffer is absent, unreadable or shorter than it declares.
    #[error("{}: buffer {buffer}: {message}", path.display())]
    MissingBuffer { path: PathBuf, buffer: usize, message: String },

    /// A size over the limits, or data that does not fit the buffer it claims to be in.
    #[error("{}: too large: {message}", path.display())]
    TooLarge { path: PathBuf, message: String },

    /// Valid input that this engine does not handle (an extension, a scheme, a projection).
    #[error("{}: unsupported: {message}", path.display())]
    Unsupported { path: PathBuf, message: String },

    /// An image (glTF texture, environment map) could not be decoded.
    #[error("{}: {what}: {message}", path.display())]
    Image { path: PathBuf, what: String, message: String },

    /// A setting of the scene file is out of range or inconsistent (the message names the file
    /// and the setting).
    #[error("{0}")]
    Invalid(String),
}
