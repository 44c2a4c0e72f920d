//! Passes `secondary/cluster_surface` and `secondary/cull_layers` (glsl/secondary/): the culls
//! of the paper's section 3.3 that make a cluster's layered image compact. Cull 1 is the
//! rasterizer's near plane, set at the closest cluster point; cull 2 (fragments closer than the
//! cluster's own surface) and cull 3 (triangles facing away from the cluster's whole cone of ray
//! directions) run here as a post-process of the peeled layers, which are then compacted and get
//! new N-buffers. Place in the frame: per cluster, between building its layers and tracing it.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::vk::{Binding, ComputePipeline, Context, PipelineDesc};

pub const SURFACE_PASS: &str = "secondary/cluster_surface";
pub const CULL_PASS: &str = "secondary/cull_layers";

pub const CULL_SURFACE: u32 = 1;
pub const CULL_NORMAL_CONE: u32 = 2;

/// Mirrors `CullParams` in glsl/secondary/cluster_surface.comp and cull_layers.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct CullParams {
    pub cluster: u32,
    pub size: u32,
    pub layers: u32,
    pub records: u32,
    pub flags: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Texels of the clusters' layered images before the culls and what each removed, summed
/// over the frame's clusters (`CullStats` in the shader).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CullStats {
    pub texels_before: u64,
    pub removed_by_surface: u64,
    pub removed_by_normal_cone: u64,
    pub texels_after: u64,
}

impl CullStats {
    pub fn add_words(&mut self, w: &[u32]) {
        self.texels_before += w[0] as u64;
        self.removed_by_surface += w[1] as u64;
        self.removed_by_normal_cone += w[2] as u64;
        self.texels_after += w[3] as u64;
    }
}

pub fn surface_pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new(
        ctx,
        &PipelineDesc {
            name: SURFACE_PASS,
            sets: &[&[Binding::Storage; 3]],
            push_constant_bytes: std::mem::size_of::<CullParams>() as u32,
            local_size: [64, 1, 1],
        },
    )
}

pub fn cull_pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new(
        ctx,
        &PipelineDesc {
            name: CULL_PASS,
            sets: &[crate::gpu_scene::SCENE_BINDINGS, &[Binding::Storage; 4]],
            push_constant_bytes: std::mem::size_of::<CullParams>() as u32,
            local_size: [8, 8, 1],
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_constants_match_the_shaders() {
        for shader in ["secondary/cluster_surface.comp", "secondary/cull_layers.comp"] {
            crate::assert_block_layout!(shader, "CullParams", CullParams, [cluster, size, layers, records, flags, _pad0, _pad1, _pad2]);
        }
    }
}
