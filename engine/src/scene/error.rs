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
        /// The file concerned.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },

    /// The scene file is not valid TOML, or does not match the format (unknown key, wrong type).
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse {
        /// The file concerned.
        path: PathBuf,
        /// Line of the error, from 1 (0 where unknown).
        line: usize,
        /// Column of the error, from 1 (0 where unknown).
        column: usize,
        /// What is wrong.
        message: String,
    },

    /// A glTF file is malformed (container, JSON, validation, structure).
    #[error("{}: invalid glTF: {message}", path.display())]
    Gltf {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// An index (vertex index, sparse element index) points past the end of what it indexes.
    #[error("{}: {what} {index} is out of range (there are {count})", path.display())]
    InvalidIndex {
        /// The file concerned.
        path: PathBuf,
        /// What in the file is concerned.
        what: String,
        /// The index found.
        index: u64,
        /// How many there are.
        count: u64,
    },

    /// A position, normal, texture coordinate, transform, factor or texel is NaN or infinite.
    #[error("{}: {what} is not finite (NaN or infinity)", path.display())]
    NonFinite {
        /// The file concerned.
        path: PathBuf,
        /// What in the file is concerned.
        what: String,
    },

    /// A file or URI that may not be read: outside the directory of the file that names it
    /// (absolute, `..`, a symbolic link out), or not a regular file (a FIFO, a device, a
    /// directory).
    #[error("{}: '{uri}' is not read: {message}", path.display())]
    Forbidden {
        /// The file concerned.
        path: PathBuf,
        /// The name as the file gives it.
        uri: String,
        /// What is wrong.
        message: String,
    },

    /// A glTF buffer is absent, unreadable or shorter than it declares.
    #[error("{}: buffer {buffer}: {message}", path.display())]
    MissingBuffer {
        /// The file concerned.
        path: PathBuf,
        /// Index of the buffer in the glTF file.
        buffer: usize,
        /// What is wrong.
        message: String,
    },

    /// A size over the limits, or data that does not fit the buffer it claims to be in.
    #[error("{}: too large: {message}", path.display())]
    TooLarge {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// Valid input that this engine does not handle (an extension, a scheme, a projection).
    #[error("{}: unsupported: {message}", path.display())]
    Unsupported {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// An image (glTF texture, environment map) could not be decoded.
    #[error("{}: {what}: {message}", path.display())]
    Image {
        /// The file concerned.
        path: PathBuf,
        /// What in the file is concerned.
        what: String,
        /// What is wrong.
        message: String,
    },

    /// A setting of the scene file is out of range or inconsistent (the message names the file
    /// and the setting).
    #[error("{0}")]
    Invalid(String),
}
