//! The engine's error type. Every boundary a user touches (scene loading, settings, device
//! creation, memory budget, shader compilation) returns one of these instead of panicking.

use thiserror::Error;

pub use crate::scene::SceneError;

#[derive(Debug, Error)]
pub enum Error {
    #[error("scene: {0}")]
    Scene(#[from] SceneError),

    /// The user's input is invalid: render settings, a camera, a scene value, a file's
    /// contents. Fix the input and call again.
    #[error("invalid settings: {0}")]
    Settings(String),

    /// The call itself is wrong, whatever the input: a method called in the wrong state (no
    /// scene set, a buffer read after it was released, an engine used after a timeout) or with
    /// arguments that do not fit the object it is called on (a view of another size than its
    /// image, texels of the wrong count). A program that gets this has a bug to fix, not an
    /// input to change.
    #[error("API misuse: {0}")]
    Usage(String),

    #[error("Vulkan loader: {0}")]
    Loader(String),

    #[error("no suitable Vulkan device: {0}")]
    NoDevice(String),

    #[error("Vulkan call {call} failed: {result}")]
    Vulkan { call: &'static str, result: ash::vk::Result },

    #[error("device memory budget exceeded: allocating {name} ({requested} bytes) would bring the total to {would_be} bytes, over the budget of {budget} bytes (the frame does not fit: render it smaller, or raise the budget with --budget-mib / EngineDesc::memory_budget, which defaults to 3/4 of the device's largest memory heap)")]
    Budget { name: String, requested: u64, would_be: u64, budget: u64 },

    #[error("device memory allocation for {name}: {message}")]
    Allocation { name: String, message: String },

    #[error("shader {file}: {message}")]
    Shader { file: String, message: String },

    #[error("validation layer reported {count} message(s); first: {first}")]
    Validation { count: usize, first: String },

    #[error("image input {path}: {message}")]
    Input { path: String, message: String },

    #[error("image output {path}: {message}")]
    Output { path: String, message: String },

    #[error("GPU work did not finish within {seconds} s (passes: {passes}); Engine::set_fence_timeout raises the limit. The engine cannot be used further")]
    Timeout { passes: String, seconds: f64 },

    #[error("device limit: {0}")]
    DeviceLimit(String),

    #[error("export: {0}")]
    Export(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Adds the name of the Vulkan call to a raw `vk::Result`.
pub(crate) trait VkContext<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, ash::vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|result| Error::Vulkan { call, result })
    }
}
