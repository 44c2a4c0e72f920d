//! The Vulkan layer under every stage: context (instance, device, queue, validation), memory
//! (named, budgeted buffers), pipelines (compute pipelines from embedded SPIR-V, descriptor
//! sets), and commands (recording, barriers, timestamps and labels per named pass).

pub mod commands;
pub mod context;
pub mod glsl_compiler;
pub mod indirect;
pub mod memory;
pub mod pipeline;
pub mod reflect;
pub mod shaders;
pub mod spirv_interface;

pub use commands::{PassTiming, Recorder};
pub use context::{Context, ContextDesc, DeviceInfo, DeviceSelector, ValidationLog};
pub use memory::{Buffer, Memory, MemoryLocation, MemoryReport};
pub use pipeline::{Binding, ComputePipeline, PipelineVariants};
