//! `Gpu`: the device handle every stage records and allocates through.
//!
//! Place in the frame: between the Vulkan layer (`vk`) and the stages (`primary`, `secondary`,
//! the engine's own steps). It borrows the engine's context, memory, command recording and the
//! scene on the device for the length of one step; the stages take it instead of the engine, so
//! that they know nothing of the engine above them.

use crate::error::Result;
use crate::gpu_scene::GpuScene;
use crate::vk::commands::Commands;
use crate::vk::{transfer, Buffer, Context, Memory};

/// Borrowed access to the engine's device objects (`Engine::gpu`).
pub struct Gpu<'a> {
    /// The device context.
    pub ctx: &'a Context,
    /// Where buffers are allocated (named, counted, budgeted).
    pub memory: &'a Memory,
    /// The command buffer passes are recorded into and submitted from.
    pub commands: &'a Commands,
    /// The scene on the device, once one is set.
    pub scene: Option<&'a GpuScene>,
}

impl<'a> Gpu<'a> {
    /// Borrows the engine's objects for one step.
    pub fn new(ctx: &'a Context, memory: &'a Memory, commands: &'a Commands, scene: Option<&'a GpuScene>) -> Self {
        Gpu { ctx, memory, commands, scene }
    }

    /// `bytes` bytes of `src` from byte `offset`, read back through a buffer named
    /// `readback_name` (`vk::transfer::read`).
    pub fn read(&self, src: &Buffer, offset: u64, bytes: u64, readback_name: &str) -> Result<Vec<u8>> {
        transfer::read(self.ctx, self.memory, self.commands, src, offset, bytes, readback_name)
    }

    /// Copies `bytes` bytes of `src` from byte `offset` into `readback` (`vk::transfer::read_into`).
    pub fn read_into(&self, src: &Buffer, offset: u64, readback: &Buffer, bytes: u64) -> Result<()> {
        transfer::read_into(self.ctx, self.commands, src, offset, readback, bytes)
    }

    /// Copies `bytes` into `dst` at byte `offset` through a buffer named `staging_name`
    /// (`vk::transfer::write`).
    pub fn write(&self, dst: &Buffer, offset: u64, bytes: &[u8], staging_name: &str) -> Result<()> {
        transfer::write(self.ctx, self.memory, self.commands, dst, offset, bytes, staging_name)
    }
}
