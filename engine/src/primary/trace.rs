//! Pass `primary/trace` (glsl/primary/trace.comp, machinery in glsl/primary/lens_trace.glsl): the lens rays of every pixel traced against
//! the camera's layered image, by screen tile and lens sector, with footprints narrowed by the
//! N-buffers. Place in the frame: after the layers and their N-buffers, before `resolve`; split
//! into submissions of lens samples and bands of tile rows (`limits`, engine/src/submissions.rs).

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::settings::{HitTest, LayeredSettings};
use crate::submissions::Limits;
use crate::vk::{ComputePipeline, Context};

/// The pass's name: its GLSL file (`glsl/primary/trace.comp`) and its timing row.
pub const PASS: &str = "primary/trace";

/// Counters the pass keeps (`TraceStats` in the shader).
pub const STAT_WORDS: usize = 8;

/// Guard band of the camera's layered image for an output of `width` x `height`: lens rays near
/// the border look past the frame by up to their circle of confusion, and must find the
/// geometry there in the layers rather than a hole.
pub fn guard_band(s: &LayeredSettings, width: u32, height: u32) -> u32 {
    (s.guard_band * width.max(height) as f32).ceil() as u32
}

/// The view of the guard-banded layered image: the camera's pinhole view widened so that output
/// pixel (x, y) is layer pixel (x + margin, y + margin).
pub fn layer_view(camera: &crate::scene::Camera, width: u32, height: u32, margin: u32) -> super::RasterView {
    let mut v = super::RasterView::from_camera(camera, width, height);
    let (lw, lh) = (width + 2 * margin, height + 2 * margin);
    v.tan_half_fovy *= lh as f32 / height as f32;
    v.aspect = lw as f32 / lh as f32;
    v.width = lw;
    v.height = lh;
    v
}

/// Mirrors `LayeredTraceParams` (push constants) in glsl/primary/lens_trace.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct LayeredTraceParams {
    /// First lens sample of this submission (`sample_begin` in the shader).
    pub sample_begin: u32,
    /// One past its last lens sample.
    pub sample_end: u32,
    /// Lens samples of the whole frame, which the sampler's strata divide.
    pub sample_count: u32,
    /// Layers per pixel of the camera's layered image.
    pub layers_per_pixel: u32,
    /// N-buffer levels stored (or pyramid levels, with `CAMERA_PYRAMID`).
    pub levels: u32,
    /// N-buffer encoding: 1 for f16 pairs, 0 for f32 pairs (glsl/common/layers.glsl).
    pub half_precision: u32,
    /// Footprint narrowing iterations.
    pub iterations: u32,
    /// Most DDA cells one ray walks.
    pub max_steps: u32,
    /// Depth rule slack, relative to the ray's depth span in a pixel.
    pub thickness: f32,
    /// Width of the layered image: the output plus the guard band on both sides.
    pub layer_width: u32,
    /// Height of the layered image, the guard band included.
    pub layer_height: u32,
    /// Guard band, pixels on each side.
    pub margin: u32,
}

impl LayeredTraceParams {
    /// `layer_size` is the guard-banded layered image's, `margin` its band.
    pub fn new(s: &LayeredSettings, samples: (u32, u32, u32), levels: u32, layer_size: (u32, u32), margin: u32) -> Self {
        LayeredTraceParams {
            sample_begin: samples.0,
            sample_end: samples.1,
            sample_count: samples.2,
            layers_per_pixel: s.layers,
            levels,
            half_precision: s.nbuffer_half as u32,
            iterations: s.narrowing_iterations,
            // A ray crosses at most width + height cells of the image.
            max_steps: layer_size.0 + layer_size.1 + 2,
            thickness: s.thickness,
            layer_width: layer_size.0,
            layer_height: layer_size.1,
            margin,
            ..Default::default()
        }
    }
}

/// What the trace pass counted over a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct TraceStats {
    /// DDA cells walked over all rays.
    pub dda_steps: u64,
    /// Rays whose hit came from an exact triangle test.
    pub exact_hits: u64,
    /// Rays whose hit came from the depth rule.
    pub depth_hits: u64,
    /// Rays that left the layered image without a hit (the environment).
    pub misses: u64,
    /// Rays stopped at `max_steps`.
    pub step_capped: u64,
    /// Layer texels the rays read.
    pub texels_read: u64,
    /// Exact ray/triangle tests against the texels' triangles.
    pub triangle_tests: u64,
    /// N-buffer texels read (by the tiles' footprint bounds).
    pub bound_reads: u64,
    /// Screen tiles the trace ran with a kernel without specular code, by tile classes
    /// (`LayeredSettings::tile_classes`), of `classified_tiles`.
    pub plain_tiles: u64,
    /// Of those classified, the tiles whose lens rays walked pixel by pixel
    /// (`LayeredSettings::unit_walk_cells`).
    pub unit_walk_tiles: u64,
    /// Of those classified, the tiles none of whose lens rays can meet a layer, traced
    /// without the walk.
    pub miss_tiles: u64,
    /// Screen tiles classified: the frame's, or 0 when the trace did not run by tile classes.
    pub classified_tiles: u64,
}

impl TraceStats {
    /// Decodes the pass's `STAT_WORDS` counters as read back.
    pub fn from_words(w: &[u32]) -> Self {
        TraceStats {
            dda_steps: w[0] as u64,
            exact_hits: w[1] as u64,
            depth_hits: w[2] as u64,
            misses: w[3] as u64,
            step_capped: w[4] as u64,
            texels_read: w[5] as u64,
            triangle_tests: w[6] as u64,
            bound_reads: w[7] as u64,
            plain_tiles: 0,
            unit_walk_tiles: 0,
            miss_tiles: 0,
            classified_tiles: 0,
        }
    }
}

/// What a lens-ray pipeline (`primary/trace`, `secondary/trace`) is specialized for: the
/// specialization constants 0 to 21 of glsl/common/shading.glsl, glsl/primary/lens_trace.glsl,
/// glsl/primary/trace.comp, glsl/primary/tile_classes.comp, glsl/secondary/cluster_trace.glsl
/// and glsl/common/clusters.glsl. Each frame uses the variant of its settings and scene, whose
/// kernel carries no code for the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LensVariant {
    /// The second ray of Fresnel glass (`FRESNEL_PIPELINE`); false folds it away.
    pub fresnel: bool,
    /// The scene's environment kind (`ENV_PIPELINE`: ENV_CONSTANT, ENV_GRADIENT, ENV_LATLONG).
    pub environment: u32,
    /// Which hit test the kernel is built for (`HIT_TEST`).
    pub hit_test: HitTest,
    /// The primary trace marks the clusters its specular hits reach and leaves those hits to
    /// them (`MARKING`; the secondary stage is on).
    pub marking: bool,
    /// Secondary rays walk the cluster images over their depth pyramids (`HIERARCHICAL_WALK`),
    /// else pixel by pixel.
    pub hierarchical: bool,
    /// Lens sectors sharing a footprint bound (`SECTORS`).
    pub sectors: u32,
    /// The camera's layers keep a depth pyramid, not N-buffers (`CAMERA_PYRAMID`).
    pub camera_pyramid: bool,
    /// Lens rays walk the camera's pyramid hierarchically (`CAMERA_HIERARCHICAL`).
    pub camera_hierarchical: bool,
    /// The camera's pyramid keeps the near and far sides of each texel's widest depth gap
    /// (`CAMERA_GAP`, `LayeredSettings::gap_pyramid`).
    pub camera_gap: bool,
    /// Secondary rays' specular hits queue the next bounce's rays (`MULTI_BOUNCE`:
    /// `RenderSettings::bounces` above 1); false folds the code away.
    pub multi_bounce: bool,
    /// The scene has thin-walled refractors (`THIN_PIPELINE`); false folds their rule away.
    pub thin: bool,
    /// Diffuse hits read their layer texel's shading (`SHADE_TEXELS`; the primary trace with
    /// `LayeredSettings::shade_texels`).
    pub shade_texels: bool,
    /// Every cluster image of the frame has a power-of-two side (`CLUSTER_POW2`), so that the
    /// secondary walks compute their pyramids' level offsets instead of reading them.
    pub cluster_pow2: bool,
    /// The `POLY_*` code of the polyhedron the frame's clusters are binned by
    /// (`POLYHEDRON_PIPELINE`), so that `assign_cluster` carries the code of that one alone.
    pub polyhedron: u32,
    /// `secondary/trace` traces its rays against the scene's BVH instead of the cluster's
    /// layered image (`BVH_RAYS`: a cluster with too few rays to pay for its image,
    /// `SecondarySettings::image_ray_ratio`); false in every other pass.
    pub bvh_rays: bool,
    /// The bound materials include mirrors or refractors (`SPECULAR_PIPELINE`): false for a
    /// scene without them or with every surface made diffuse, which folds the specular code
    /// away.
    pub specular: bool,
    /// Some material has a base-colour texture (`TEXTURE_PIPELINE`).
    pub textured: bool,
    /// The scene's lights (`LIGHT_COUNT`), whose terms the diffuse shading unrolls.
    pub lights: u32,
    /// `primary/trace` traces the tiles of a list, workgroup by workgroup (`TILE_LIST`;
    /// engine/src/primary/tile_classes.rs), instead of the tiles under its workgroups' ids.
    pub tile_list: bool,
    /// In the Fresnel mode, a refractor's reflected ray goes with its refracted one's batch,
    /// against the BVH (`FRESNEL_PAIRED`; `FresnelReflections::Bvh`).
    pub fresnel_paired: bool,
    /// The kernel of the screen tiles whose lens rays cannot meet a layer
    /// (`CAMERA_MISSES`; `primary/tile_classes`): built without the walk.
    pub camera_misses: bool,
    /// The longest segment, in pixels crossed, that `primary/tile_classes` gives to the
    /// pixel-by-pixel walk (`UNIT_WALK_CELLS`; `LayeredSettings::unit_walk_cells`, 0 where the
    /// lens rays walk pixel by pixel anyway).
    pub unit_walk_cells: u32,
}

impl LensVariant {
    /// The variant a frame of `settings` over `scene` runs, with marking as given.
    pub fn new(settings: &crate::settings::RenderSettings, scene: &crate::gpu_scene::GpuScene, marking: bool) -> Self {
        let mut v = LensVariant {
            fresnel: settings.glass == crate::settings::Glass::Fresnel,
            environment: scene.base_params.env_info[0],
            hit_test: settings.layered.hit_test,
            marking,
            hierarchical: settings.secondary.hierarchical_walk,
            sectors: settings.layered.sectors,
            camera_pyramid: settings.layered.depth_bounds == crate::primary::DepthBounds::Pyramid,
            camera_hierarchical: settings.layered.hierarchical_walk,
            camera_gap: settings.layered.gap_split(),
            multi_bounce: settings.bounces > 1,
            thin: scene.thin_walls && !settings.all_diffuse,
            shade_texels: settings.layered.shade_texels > 0,
            cluster_pow2: settings.secondary.image_size.is_power_of_two() && settings.secondary.later_image_size.is_power_of_two(),
            polyhedron: settings.secondary.clusters.polyhedron.code(),
            bvh_rays: false,
            specular: scene.materials_diffuse.is_some() && !settings.all_diffuse,
            textured: scene.textured,
            lights: scene.base_params.counts[0],
            tile_list: false,
            fresnel_paired: settings.fresnel_paired(),
            camera_misses: false,
            unit_walk_cells: 0,
        };
        // Only where the lens rays walk the pyramid (trace_lens_ray's own test) is there a
        // pixel walk to choose instead.
        if v.camera_pyramid && v.camera_hierarchical && v.hit_test != HitTest::Neighbours {
            v.unit_walk_cells = settings.layered.unit_walk_cells;
        }
        v
    }

    /// The variant for the screen tiles whose lens rays cannot meet a mirror or a refractor
    /// (`primary/tile_classes`): without the code of specular hits and of the marking, which
    /// such tiles never run. The same hits as `self` there.
    pub fn plain(&self) -> Self {
        LensVariant { marking: false, specular: false, ..*self }
    }

    /// The values of constant_id 0 to 21.
    pub fn constants(&self) -> [u32; 22] {
        let hit = match self.hit_test {
            HitTest::Depth => 0,
            HitTest::Exact => 1,
            HitTest::Neighbours => 2,
        };
        [self.fresnel as u32, self.environment, hit, self.marking as u32, self.hierarchical as u32, self.sectors, self.camera_pyramid as u32, self.camera_hierarchical as u32, self.multi_bounce as u32, self.thin as u32, self.shade_texels as u32, self.cluster_pow2 as u32, self.polyhedron, self.bvh_rays as u32, self.specular as u32, self.textured as u32, self.lights, self.camera_gap as u32, self.tile_list as u32, self.fresnel_paired as u32, self.camera_misses as u32, self.unit_walk_cells]
    }
}

/// Bindings of set 2 of the primary trace: the marks (glsl/common/marks.glsl).
pub const MARKS_SET_BINDINGS: usize = 4;

/// `primary/trace` for `variant`; dispatched band by band (`Grid::From`), so that each
/// band's workgroups keep the ids, and so the screen tiles, of the whole frame's.
pub(crate) fn pipeline(ctx: &Context, variant: LensVariant) -> Result<ComputePipeline> {
    ComputePipeline::new_with_dispatch_base::<LayeredTraceParams>(ctx, PASS, &variant.constants())
}

/// Lens samples one submission of the trace gives a pixel, at most. A lens ray walks about two
/// cells and reads about one layer texel on the bundled scenes (`dofray render`'s report), a
/// few loop iterations; 32 samples leave 64 iterations a sample to the slowest lane of a SIMD
/// group within `submissions::LOOP_ITERATIONS_PER_DISPATCH`.
pub const SAMPLES_PER_SUBMISSION: u32 = 32;

/// The bounds of the trace's submissions: at most `max_rays` rays, `SAMPLES_PER_SUBMISSION`
/// samples a pixel, bands of whole 8x8 tiles (each workgroup reads its tile's bounds from
/// `primary/tile_bounds` once per dispatch).
pub fn limits(max_rays: u64) -> Limits {
    Limits { rays: max_rays, samples_per_pixel: SAMPLES_PER_SUBMISSION, row_align: LENS_TILE }
}

/// Side of the screen tiles that share a footprint bound (`LENS_TILE` in glsl/primary/lens_trace.glsl): the
/// workgroup is LENS_TILE x LENS_TILE.
pub const LENS_TILE: u32 = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_workgroup_is_one_tile() {
        let interface = crate::vk::shaders::interface("primary/trace.comp").unwrap();
        assert_eq!(interface.local_size, [LENS_TILE, LENS_TILE, 1]);
    }

    #[test]
    fn push_constants_match_the_shader() {
        crate::assert_block_layout!(
            "primary/trace.comp",
            "LayeredTraceParams",
            LayeredTraceParams,
            [sample_begin, sample_end, sample_count, layers_per_pixel, levels, half_precision, iterations, max_steps, thickness, layer_width, layer_height, margin]
        );
    }
}
