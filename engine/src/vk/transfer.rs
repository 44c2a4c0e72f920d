//! Host <-> device copies: the one way host bytes reach a device-local buffer (through a staging
//! buffer) and device bytes come back (through a readback buffer).
//!
//! Place in the frame: at its edges. The scene upload (`Engine::set_scene`), the readback of
//! statistics and of inspected buffers (layers, N-buffers, the cluster table) all go through
//! here; the frame's own readback of its image is recorded with its last passes instead (one
//! submission fewer). The staging and readback buffers are named by the caller, so that the
//! memory report says whose they were, and they are freed before the call returns. Each copy is
//! a pass named `transfer/write NAME` or `transfer/read NAME` (the destination's or source's
//! buffer), so that a copy past the fence timeout says which it was (`Error::Timeout`).

use ash::vk;

use crate::error::{Error, Result};
use crate::vk::commands::Commands;
use crate::vk::{Buffer, Context, Memory, MemoryLocation};

/// Copies `bytes` to `dst` at byte `offset` through a staging buffer named `staging_name`, and
/// waits for the copy.
pub fn write(ctx: &Context, memory: &Memory, commands: &Commands, dst: &Buffer, offset: u64, bytes: &[u8], staging_name: &str) -> Result<()> {
    if offset.checked_add(bytes.len() as u64).is_none_or(|end| end > dst.size) {
        return Err(Error::Usage(format!("{} bytes at {offset} do not fit {} ({} bytes)", bytes.len(), dst.name, dst.size)));
    }
    if bytes.is_empty() {
        return Ok(());
    }
    let mut staging = memory.create_buffer(staging_name, bytes.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC, MemoryLocation::CpuToGpu)?;
    staging.mapped_mut().expect("staging is host-visible")[..bytes.len()].copy_from_slice(bytes);
    let mut rec = commands.begin(ctx)?;
    rec.barrier();
    rec.begin_pass(&format!("transfer/write {}", dst.name));
    rec.copy_buffer(staging.raw, 0, dst.raw, offset, bytes.len() as u64);
    rec.end_pass();
    rec.barrier();
    commands.submit_and_wait(rec)?;
    Ok(())
}

/// A new device-local storage buffer named `name` holding `bytes` (its staging buffer is
/// `<name>.staging`).
pub fn upload(ctx: &Context, memory: &Memory, commands: &Commands, name: &str, bytes: &[u8]) -> Result<Buffer> {
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
    let buffer = memory.create_buffer(name, bytes.len() as u64, usage, MemoryLocation::GpuOnly)?;
    write(ctx, memory, commands, &buffer, 0, bytes, &format!("{name}.staging"))?;
    Ok(buffer)
}

/// Copies `bytes` from `src` at byte `offset` to the host through a readback buffer named
/// `readback_name`, after the work submitted before.
pub fn read(ctx: &Context, memory: &Memory, commands: &Commands, src: &Buffer, offset: u64, bytes: u64, readback_name: &str) -> Result<Vec<u8>> {
    if offset.checked_add(bytes).is_none_or(|end| end > src.size) {
        return Err(Error::Usage(format!("{bytes} bytes at {offset} lie outside {} ({} bytes)", src.name, src.size)));
    }
    let readback = memory.create_buffer(readback_name, bytes, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
    read_into(ctx, commands, src, offset, &readback, bytes)?;
    Ok(readback.mapped().expect("readback is host-visible")[..bytes as usize].to_vec())
}

/// Copies `bytes` from `src` at byte `offset` into the start of `readback` (host-visible), after
/// the work submitted before, and waits: for a readback buffer its owner keeps.
pub fn read_into(ctx: &Context, commands: &Commands, src: &Buffer, offset: u64, readback: &Buffer, bytes: u64) -> Result<()> {
    let mut rec = commands.begin(ctx)?;
    rec.barrier();
    rec.begin_pass(&format!("transfer/read {}", src.name));
    rec.copy_buffer(src.raw, offset, readback.raw, 0, bytes);
    rec.end_pass();
    rec.barrier_to_host();
    commands.submit_and_wait(rec)?;
    Ok(())
}
