//! Pass `secondary/cluster_surface` (glsl/secondary/) and the culls of the paper's section 3.3
//! that make a cluster's layered image compact. Cull 1 is the rasterizer's near plane, set at
//! the closest cluster point; cull 3 (triangles facing away from the cluster's whole cone of ray
//! directions) keeps triangles from being set up (`primary::ViewCulls::cone`); cull 2 (fragments
//! nearer than the cluster's own surface, which `cluster_surface` splats into the cluster's view
//! first) drops fragments before the peeling sees them (`primary::ViewCulls::surface`). Culled
//! geometry thus takes no layer and costs no peeling. Place in the frame: per cluster, before
//! building its layers.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::primary::LayerStats;
use crate::secondary::{ClusterInfo, CLUSTER_REFLECT};
use crate::vk::{ComputePipeline, Context};

/// Pass that draws the cluster's own surface points into its view's depth (cull 2).
pub const SURFACE_PASS: &str = "secondary/cluster_surface";
/// Pass that turns the specular records into surface points for cull 2.
pub const POINTS_PASS: &str = "secondary/surface_points";

/// Bytes of one surface point (glsl/secondary/surface_points.comp).
pub const POINT_BYTES: u64 = 16;

/// Workgroups along x of `secondary/surface_points`: rows of them, so that any number of
/// records fits the dispatch limits.
pub const ROW_GROUPS: u32 = 1024;

/// Mirrors `SurfacePointsParams` in glsl/secondary/surface_points.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct SurfacePointsParams {
    /// Specular records to turn into points.
    pub records: u32,
    /// Workgroups along x (`ROW_GROUPS`).
    pub row_groups: u32,
    /// Padding to 16 bytes.
    pub _pad0: u32,
    /// Padding to 16 bytes.
    pub _pad1: u32,
}

/// `secondary/surface_points`' pipeline.
pub(crate) fn points_pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<SurfacePointsParams>(ctx, POINTS_PASS)
}

/// Mirrors `CullParams` in glsl/secondary/cluster_surface.comp.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct CullParams {
    /// The cluster whose surface is drawn (its index in the table).
    pub cluster: u32,
    /// Side of the cluster's square image, pixels.
    pub size: u32,
    /// Surface points to draw.
    pub records: u32,
    /// Padding to 16 bytes.
    pub _pad0: u32,
}

/// What the culls removed from the clusters' layered images, summed over the frame's clusters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CullStats {
    /// The scene's triangles, once per cluster built.
    pub triangles: u64,
    /// Of those, the ones cull 3 kept from being set up.
    pub culled_by_normal_cone: u64,
    /// Fragments rasterized (those cull 2 dropped included).
    pub fragments: u64,
    /// Of those, the ones cull 2 dropped before the peeling.
    pub culled_by_surface: u64,
    /// Layer texels the images kept.
    pub texels: u64,
}

impl CullStats {
    /// Adds one cluster's build over a scene of `triangles` triangles.
    pub fn add(&mut self, s: &LayerStats, triangles: u32) {
        self.triangles += triangles as u64;
        self.culled_by_normal_cone += s.cone_culled as u64;
        self.fragments += s.fragments as u64 + s.surface_culled as u64;
        self.culled_by_surface += s.surface_culled as u64;
        self.texels += s.layer_texels as u64;
    }
}

/// Cull 3 of a cluster: its cone's axis and the threshold above which a triangle's normal
/// faces away from every ray of the cone. Every ray lies within angle theta of the axis (cos
/// theta = `cos_max_angle`), so a normal within 90 - theta of the axis faces away from all of
/// them (1e-3 of slack). Reflection clusters only (rays inside a refracting solid reach back
/// faces), and only cones narrower than a half space.
pub fn cone_cull(c: &ClusterInfo) -> Option<(glam::Vec3, f32)> {
    let cos_theta = c.cos_max_angle.clamp(-1.0, 1.0);
    (c.kinds == CLUSTER_REFLECT && cos_theta > 0.0).then(|| (c.forward, (1.0 - cos_theta * cos_theta).max(0.0).sqrt() + 1e-3))
}

/// `secondary/cluster_surface`'s pipeline.
pub(crate) fn surface_pipeline(ctx: &Context) -> Result<ComputePipeline> {
    ComputePipeline::new::<CullParams>(ctx, SURFACE_PASS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_constants_match_the_shaders() {
        crate::assert_block_layout!("secondary/cluster_surface.comp", "CullParams", CullParams, [cluster, size, records, _pad0]);
        crate::assert_block_layout!("secondary/surface_points.comp", "SurfacePointsParams", SurfacePointsParams, [records, row_groups, _pad0, _pad1]);
    }
}
