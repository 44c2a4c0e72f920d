//! The engine's error type. Every boundary a user touches (scene loading, settings, device
//! creation, memory budget, shader compilation) returns one of these instead of panicking.

use thiserror::Error;

pub use crate::scene::SceneError;

/// Everything that can go wrong in the engine, by whose fault: the input ([`Error::Settings`],
/// [`Error::Scene`], [`Error::Input`]), the call ([`Error::Usage`]), or the device and its
/// environment (the rest).
#[derive(Debug, Error)]
pub enum Error {
    /// A scene could not be loaded or is invalid (`SceneError` says which file and why).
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

    /// The Vulkan loader (libvulkan) could not be loaded, or an instance could not be created.
    #[error("Vulkan loader: {0}")]
    Loader(String),

    /// No device meets the engine's needs (Vulkan 1.2, a compute queue, the features it uses),
    /// or none matches the `DeviceSelector`.
    #[error("no suitable Vulkan device: {0}")]
    NoDevice(String),

    /// A Vulkan call returned an error code.
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan {
        /// The Vulkan function, as `vkCreateBuffer`.
        call: &'static str,
        /// The code it returned.
        result: ash::vk::Result,
    },

    /// An allocation would take the device memory in use over the budget
    /// (`EngineDesc::memory_budget`); nothing was allocated.
    #[error("device memory budget exceeded: allocating {name} ({requested} bytes) would bring the total to {would_be} bytes, over the budget of {budget} bytes (the frame does not fit: render it smaller, or raise the budget with --budget-mib / EngineDesc::memory_budget, which defaults to 3/4 of the device's largest memory heap)")]
    Budget {
        /// The buffer's name (`<stage>.<buffer>`).
        name: String,
        /// Bytes the allocation asked for.
        requested: u64,
        /// Bytes in use had it been made.
        would_be: u64,
        /// The budget, bytes.
        budget: u64,
    },

    /// The allocator refused a buffer within the budget (out of device memory, no fitting heap).
    #[error("device memory allocation for {name}: {message}")]
    Allocation {
        /// The buffer's name.
        name: String,
        /// The allocator's error.
        message: String,
    },

    /// A shader failed to compile or to validate, or its interface does not match the host's
    /// (push-constant size, bindings given).
    #[error("shader {file}: {message}")]
    Shader {
        /// The shader, as its path under `glsl/`.
        file: String,
        /// What is wrong.
        message: String,
    },

    /// The Khronos validation layer reported warnings or errors (engines created with
    /// validation on).
    #[error("validation layer reported {count} message(s); first: {first}")]
    Validation {
        /// Messages recorded.
        count: usize,
        /// The first of them.
        first: String,
    },

    /// An image file could not be read or decoded.
    #[error("image input {path}: {message}")]
    Input {
        /// The file.
        path: String,
        /// Why it was refused.
        message: String,
    },

    /// An image file could not be written.
    #[error("image output {path}: {message}")]
    Output {
        /// The file.
        path: String,
        /// Why it failed.
        message: String,
    },

    /// A submission ran past the fence timeout (`Engine::set_fence_timeout`); the device may still
    /// be running it, so the engine leaks what it might use and refuses further work.
    #[error("GPU work did not finish within {seconds} s (passes: {passes}); Engine::set_fence_timeout raises the limit. The engine cannot be used further")]
    Timeout {
        /// The passes of the submission, in order.
        passes: String,
        /// The timeout that passed, seconds.
        seconds: f64,
    },

    /// The frame needs more than a limit of the device allows (workgroup counts, buffer sizes).
    #[error("device limit: {0}")]
    DeviceLimit(String),

    /// A scene could not be exported (`export::mitsuba`).
    #[error("export: {0}")]
    Export(String),
}

/// The engine's result type: [`Error`](enum@Error) by default.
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
