//! The Vulkan layer under every stage: context (instance, device, queue, validation), memory
//! (named, budgeted buffers), pipelines (compute pipelines from embedded SPIR-V, descriptor
//! sets), commands (recording, barriers, timestamps and labels per named pass) and transfers
//! (host <-> device copies). Every object here is freed by its owner's `Drop`, and keeps a
//! `Context` handle so that the device outlives it.

pub mod commands;
pub mod context;
pub mod glsl_compiler;
pub mod indirect;
pub mod memory;
pub mod pipeline;
pub mod reflect;
pub mod shaders;
pub mod spirv_interface;
pub mod transfer;

pub use commands::{Grid, PassTiming, Recorder};
pub use context::{Context, ContextDesc, ContextInner, DeviceInfo, DeviceSelector, ValidationLog};
pub use memory::{Buffer, Memory, MemoryLocation, MemoryReport};
pub use pipeline::{Binding, ComputePipeline, PipelineVariants};
