//! `Gpu`: the device handle every stage records and allocates through.
//!
//! Place in the frame: between the Vulkan layer (`vk`) and the stages (`primary`, `secondary`,
//! the engine's own steps). It borrows the engine's context, memory, command recording and the
//! scene on the device for the length of one step; the stages take it instead of the engine, so
//! that they know nothing of the engine above them.

use crate::gpu_scene::GpuScene;
use crate::vk::commands::Commands;
use crate::vk::{Context, Memory};

/// Borrowed access to the engine's device objects (`Engine::gpu`).
pub struct Gpu<'a> {
    pub ctx: &'a Context,
    pub memory: &'a mut Memory,
    pub commands: &'a Commands,
    pub scene: Option<&'a GpuScene>,
}

impl<'a> Gpu<'a> {
    pub fn new(ctx: &'a Context, memory: &'a mut Memory, commands: &'a Commands, scene: Option<&'a GpuScene>) -> Self {
        Gpu { ctx, memory, commands, scene }
    }
}
