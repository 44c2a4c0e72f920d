//! Pass `primary/shade_texels` (glsl/primary/shade_texels.comp): shading once per layer texel
//! (`LayeredSettings::shade_texels`, lever 5 of the speed work). Place in the frame: after the
//! camera's layered image is built, before the primary trace, which then reads a diffuse hit's
//! shading from its texel instead of evaluating the surface and its material for every lens
//! ray; the buffer ("primary.texel_shade", 8 bytes a layer texel) goes once the trace is done.

use ash::vk;
use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::gpu::Gpu;
use crate::primary::LayerImage;
use crate::vk::commands::merge_timings;
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Context, Grid, MemoryLocation, PassTiming};

/// The pass's name: its GLSL file and its timing row.
pub const PASS: &str = "primary/shade_texels";

/// Bytes of one texel's shading (rgb as f16, padded).
pub const TEXEL_BYTES: u64 = 8;

/// Mirrors `ShadeTexelsParams` in glsl/primary/shade_texels.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ShadeTexelsParams {
    /// Width of the guard-banded layer image, pixels.
    pub layer_width: u32,
    /// Its height.
    pub layer_height: u32,
    /// Layers a pixel.
    pub layers_per_pixel: u32,
    /// Guard band: output pixel (x, y) is layer pixel (x + margin, y + margin).
    pub margin: u32,
    /// n: the shading is the mean over n x n points of the texel's pixel.
    pub subsamples: u32,
    /// Padding to 32 bytes.
    pub _pad0: u32,
    /// Padding.
    pub _pad1: u32,
    /// Padding.
    pub _pad2: u32,
}

/// The pass's pipeline and the descriptor pool it binds from.
pub struct TexelShading {
    pipeline: ComputePipeline,
    arena: DescriptorArena,
}

impl TexelShading {
    /// Compiles the pass.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(TexelShading { pipeline: ComputePipeline::new::<ShadeTexelsParams>(ctx, PASS)?, arena: DescriptorArena::new(ctx, 2)? })
    }

    /// Shades every diffuse texel of `layers` from `subsamples` x `subsamples` points of its
    /// pixel; the scene's parameters must hold this frame's camera. `scene_buffers`: set 0.
    pub fn shade(
        &mut self,
        gpu: &mut Gpu,
        scene_buffers: &[vk::DescriptorBufferInfo],
        layers: &LayerImage,
        margin: u32,
        subsamples: u32,
        timings: &mut Vec<PassTiming>,
    ) -> Result<Buffer> {
        let texels = layers.width as u64 * layers.height as u64 * layers.settings.layers as u64;
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let shade = gpu.memory.create_buffer("primary.texel_shade", texels * TEXEL_BYTES, usage, MemoryLocation::GpuOnly)?;
        self.arena.reset()?;
        let sets = [self.arena.bind(&self.pipeline, 0, scene_buffers)?, self.arena.bind(&self.pipeline, 1, &[layers.layers_info(), shade.info()])?];
        let p = ShadeTexelsParams { layer_width: layers.width, layer_height: layers.height, layers_per_pixel: layers.settings.layers, margin, subsamples, ..Default::default() };
        let mut rec = gpu.commands.begin(gpu.ctx)?;
        rec.barrier();
        rec.pass(PASS, &self.pipeline, &sets, &p, Grid::Threads([layers.width, layers.height, 1]));
        merge_timings(timings, &gpu.commands.submit_and_wait(rec)?);
        Ok(shade)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_constants_match_the_shader() {
        crate::assert_block_layout!("primary/shade_texels.comp", "ShadeTexelsParams", ShadeTexelsParams, [layer_width, layer_height, layers_per_pixel, margin, subsamples, _pad0, _pad1, _pad2]);
    }
}
