//! Classification of the specular pixels into clusters, and their virtual viewpoints (the
//! paper's sections 3.2 and 3.3), on the GPU. Place in the frame: after the camera's layered
//! image, before any per-cluster work; a frame with no specular pixels stops after the first
//! submission and runs no cluster work at all.
//!
//! Two submissions. The first counts the specular pixels of layer 0 (glsl/secondary/
//! specular_pixels.comp in count mode, timed as `secondary/specular_count`) and reads back one
//! word, so that the records are sized to the count. The second runs everything else without a
//! host round trip:
//!
//! | pass | what |
//! |---|---|
//! | `secondary/specular_count` | (first submission) the same shader, counting only |
//! | `secondary/specular_pixels` | per output pixel: surface point and specular direction of layer 0, face stats |
//! | `secondary/classify_plan` | clusters per face, clamp(round(n T / N), 1, 3); histogram axis |
//! | `secondary/classify_histogram` | per pixel: its face's histogram along that axis |
//! | `secondary/classify_init` | initial centres at the histogram's quantiles |
//! | `secondary/classify_assign` + `classify_update` | Lloyd iterations (skipped once converged) |
//! | `secondary/classify_assign` (final) | membership by `assign_cluster`, the tracing passes' rule |
//! | `secondary/classify_views` (basis) | mean position, view direction and basis; drop empty clusters |
//! | `secondary/classify_extent` | per pixel: frustum step-back, nearest depth, direction cone |
//! | `secondary/classify_views` (eye) | eye, near plane, cone; the compacted table |
//!
//! Every reduction is an integer atomic (64-bit fixed-point sums, min/max of order-preserving
//! float bits), so the table is bit-for-bit the same from run to run whatever the order in which
//! the GPU runs the invocations.
//!
//! Buffers (`crate::vk::Memory`): `secondary.cluster_table` (7 KB, handed to the caller),
//! `secondary.specular_pixels` (32 bytes a record: one a specular pixel, two a glass pixel in the
//! Fresnel mode; kept only with
//! `ClusterSettings::keep_pixels`), `secondary.classify_work` (36 KB of accumulators) and
//! `secondary.classify_readback` (7 KB), both freed before `classify` returns.

use ash::vk;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use super::{
    ClusterHeader, ClusterInfo, ClusterSettings, GpuCluster, CLUSTERS_OFFSET, MAX_CLUSTERS, NO_CLUSTER, POLY_DODECAHEDRON, POLY_HEXAHEDRON, POLY_NONE, TABLE_BYTES,
};
use crate::error::{Error, Result};
use crate::gpu_scene::SceneParams;
use crate::gpu::Gpu;
use crate::primary::LayerImage;
use crate::vk::commands::{merge_timings, Recorder};
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Grid, Context, MemoryLocation, PassTiming};

/// Pass that records layer 0's specular pixels (the second submission: write mode).
pub const SPECULAR_PASS: &str = "secondary/specular_pixels";
/// The same pipeline in count mode (the first submission), timed apart.
pub const COUNT_PASS: &str = "secondary/specular_count";
/// Pass that gives each polyhedron face its number of clusters and the axis of its centres.
pub const PLAN_PASS: &str = "secondary/classify_plan";
/// Pass that counts each face's records along the axis the plan chose.
pub const HISTOGRAM_PASS: &str = "secondary/classify_histogram";
/// Pass that places each face's initial k-means centres at the histogram's quantiles.
pub const INIT_PASS: &str = "secondary/classify_init";
/// Pass that assigns each record to its nearest centre (one Lloyd step).
pub const ASSIGN_PASS: &str = "secondary/classify_assign";
/// Pass that moves each centre to the mean of its members.
pub const UPDATE_PASS: &str = "secondary/classify_update";
/// Pass that computes the clusters' virtual viewpoints (basis, then eye and near plane).
pub const VIEWS_PASS: &str = "secondary/classify_views";
/// Pass that measures each member's extent in its cluster's view (step-back, depth, cone).
pub const EXTENT_PASS: &str = "secondary/classify_extent";
/// Pass that makes a later bounce's queued rays the records to cluster (instead of layer 0's
/// specular pixels).
pub const RAYS_PASS: &str = "secondary/classify_rays";

/// Bytes of the work buffer (`Work` in glsl/secondary/classify.glsl, about 35 KB; the layout
/// test checks that it fits).
pub const WORK_BYTES: u64 = 36 * 1024;
/// Words of the work buffer's header that the host reads back.
const WORK_HEADER_BYTES: u64 = 32;

const MODE_COUNT: u32 = 0;
const MODE_WRITE: u32 = 1;
const MODE_ITERATE: u32 = 0;
const MODE_FINAL: u32 = 1;
const MODE_BASIS: u32 = 0;
const MODE_EYE: u32 = 1;

/// Mirrors `ClassifyParams` (push constants) in glsl/secondary/classify.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ClassifyParams {
    /// Width of the output image, pixels.
    pub width: u32,
    /// Height of the output image, pixels.
    pub height: u32,
    /// Width of the camera's guard-banded layered image, pixels.
    pub layer_width: u32,
    /// Layers per pixel of the camera's layered image.
    pub layers_per_pixel: u32,
    /// Guard band: output pixel (x, y) is layer pixel (x + margin, y + margin).
    pub margin: u32,
    /// Capacity of the record buffer (the count of the first submission).
    pub point_count: u32,
    /// `POLY_*` code of the polyhedron.
    pub polyhedron: u32,
    /// Clusters asked for in all (T).
    pub target_clusters: u32,
    /// Most clusters one face may take (1 to 3, the paper).
    pub max_per_face: u32,
    /// `MODE_*` of the pass.
    pub mode: u32,
    /// Workgroups per row of a one-dimensional pass split over x and y.
    pub row_groups: u32,
    /// Padding before the floats.
    pub _pad0: u32,
    /// tan(field of view / 2) of the virtual viewpoints.
    pub tan_half_fov: f32,
    /// `POLY_NONE`: weight of the direction term against the position term.
    pub dir_weight: f32,
    /// Padding to 64 bytes.
    pub _pad1: f32,
    /// Padding to 64 bytes.
    pub _pad2: f32,
}

impl ClassifyParams {
    /// The clustering's parameters of `settings` (polyhedron, clusters, views), one row of
    /// workgroups; the records' source and count are the caller's.
    fn clustering(settings: &ClusterSettings) -> Self {
        ClassifyParams {
            polyhedron: settings.polyhedron.code(),
            target_clusters: settings.target_clusters,
            max_per_face: settings.max_per_face,
            row_groups: 1,
            tan_half_fov: (settings.fov_degrees.to_radians() * 0.5).tan(),
            dir_weight: settings.dir_weight,
            ..Default::default()
        }
    }
}

/// One specular pixel of layer 0 as the classification records it. Mirrors `SpecularPixel`
/// (std430, 32 bytes) in glsl/secondary/classify.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SpecularPixel {
    /// World position of the pixel's layer-0 surface.
    pub position: [f32; 3],
    /// y * width + x of the output image.
    pub pixel: u32,
    /// The specular direction, as `specular_direction` returns it.
    pub direction: [f32; 3],
    /// Bits 0-1: CLUSTER_REFLECT / CLUSTER_REFRACT; bit 2: valid; 4-7: face; 8-31: cluster.
    pub state: u32,
}

impl SpecularPixel {
    /// `position` as a vector.
    pub fn position(&self) -> Vec3 {
        Vec3::from(self.position)
    }
    /// `direction` as a vector.
    pub fn direction(&self) -> Vec3 {
        Vec3::from(self.direction)
    }
    /// CLUSTER_REFLECT or CLUSTER_REFRACT.
    pub fn kind(&self) -> u32 {
        self.state & 3
    }
    /// Whether the pixel has a usable specular direction (and so takes part in clustering).
    pub fn valid(&self) -> bool {
        self.state & 4 != 0
    }
    /// Polyhedron face of the direction, as the GPU found it.
    pub fn face(&self) -> u32 {
        (self.state >> 4) & 15
    }
    /// Index of its cluster in the final table, `NO_CLUSTER` for none.
    pub fn cluster(&self) -> u32 {
        let c = self.state >> 8;
        if c == 0xff_ffff {
            NO_CLUSTER
        } else {
            c
        }
    }
}

/// The outcome of `Classifier::classify`.
pub struct Classification {
    /// The table's header as read back.
    pub header: ClusterHeader,
    /// The table's clusters, read back (`header.count` of them).
    pub clusters: Vec<ClusterInfo>,
    /// The same, as the GPU stores them (for `super::assign_cluster`).
    pub raw: Vec<GpuCluster>,
    /// `ClusterHeader` then `MAX_CLUSTERS` `Cluster`s (glsl/common/clusters.glsl): bind it as
    /// the `ClusterTable` of `assign_cluster`. Zero clusters when there were no specular pixels.
    pub table: Buffer,
    /// The specular pixel records, in no particular order (`ClusterSettings::keep_pixels`).
    pub pixels: Option<Buffer>,
    /// Specular pixel records of layer 0 with a usable direction (those clustered): one a
    /// specular pixel, two a glass pixel in the Fresnel mode (its reflected and refracted rays).
    pub specular_pixels: u32,
    /// Specular pixel records of layer 0 in all.
    pub total_pixels: u32,
    /// Lloyd iterations that ran (assignments, the one that changed nothing included).
    pub iterations: u32,
    /// GPU time per pass of the classification.
    pub timings: Vec<PassTiming>,
}

impl Classification {
    /// The specular pixel records (needs `ClusterSettings::keep_pixels`).
    pub fn read_pixels(&self, gpu: &mut Gpu) -> Result<Vec<SpecularPixel>> {
        let Some(b) = &self.pixels else {
            if self.total_pixels == 0 {
                return Ok(Vec::new());
            }
            return Err(Error::Usage("the specular pixels were not kept: set ClusterSettings::keep_pixels".into()));
        };
        let bytes = self.total_pixels as u64 * std::mem::size_of::<SpecularPixel>() as u64;
        Ok(bytemuck::pod_collect_to_vec(&gpu.read(b, 0, bytes, READBACK)?))
    }

    /// The table as the GPU holds it now (header and the clusters in use).
    pub fn read_table(&self, gpu: &mut Gpu) -> Result<(ClusterHeader, Vec<GpuCluster>)> {
        Ok(parse_table(&gpu.read(&self.table, 0, TABLE_BYTES, READBACK)?))
    }
}

fn parse_table(bytes: &[u8]) -> (ClusterHeader, Vec<GpuCluster>) {
    let header: ClusterHeader = bytemuck::pod_read_unaligned(&bytes[..16]);
    let n = header.count.min(MAX_CLUSTERS) as usize;
    let size = std::mem::size_of::<GpuCluster>();
    let at = |i: usize| CLUSTERS_OFFSET as usize + i * size;
    let clusters = (0..n).map(|i| bytemuck::pod_read_unaligned(&bytes[at(i)..at(i + 1)])).collect();
    (header, clusters)
}

/// The name of the classification's readback buffers.
const READBACK: &str = "secondary.classify_readback";

/// The classification's pipelines and the descriptor pool they bind from.
pub struct Classifier {
    /// secondary/specular_pixels and secondary/classify_assign, one pipeline per polyhedron
    /// (`POLYHEDRON_PIPELINE`, indexed by its `POLY_*` code): each carries the face and
    /// membership code of its own polyhedron alone.
    specular: [ComputePipeline; 3],
    /// secondary/specular_pixels built for its count alone (`COUNT_ONLY`).
    count: ComputePipeline,
    plan: ComputePipeline,
    histogram: ComputePipeline,
    init: ComputePipeline,
    assign: [ComputePipeline; 3],
    update: ComputePipeline,
    views: ComputePipeline,
    extent: ComputePipeline,
    rays: ComputePipeline,
    arena: DescriptorArena,
}


impl Classifier {
    /// Compiles the classification's pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        let pipeline = |name| ComputePipeline::new::<ClassifyParams>(ctx, name);
        let per_polyhedron = |name| -> Result<[ComputePipeline; 3]> {
            let p = |code: u32| ComputePipeline::new_with_named_constants::<ClassifyParams>(ctx, name, &[("POLYHEDRON_PIPELINE", code)]);
            Ok([p(POLY_DODECAHEDRON)?, p(POLY_HEXAHEDRON)?, p(POLY_NONE)?])
        };
        Ok(Classifier {
            specular: per_polyhedron(SPECULAR_PASS)?,
            count: ComputePipeline::new_with_named_constants::<ClassifyParams>(ctx, SPECULAR_PASS, &[("COUNT_ONLY", 1)])?,
            plan: pipeline(PLAN_PASS)?,
            histogram: pipeline(HISTOGRAM_PASS)?,
            init: pipeline(INIT_PASS)?,
            assign: per_polyhedron(ASSIGN_PASS)?,
            update: pipeline(UPDATE_PASS)?,
            views: pipeline(VIEWS_PASS)?,
            extent: pipeline(EXTENT_PASS)?,
            rays: pipeline(RAYS_PASS)?,
            arena: DescriptorArena::new(ctx, 4)?,
        })
    }

    /// Classifies the specular pixels of `camera_layers` (the camera's guard-banded layered
    /// image: output pixel (x, y) is layer pixel (x + margin, y + margin)) for an output of
    /// `width` x `height`. The scene's parameters uniform must already hold this frame's camera
    /// and image size (`Engine::render` or `Engine::prepare_frame_params` writes it). Mirrors
    /// and refractors are those of the scene's own materials (not `all_diffuse`).
    pub fn classify(
        &mut self,
        gpu: &mut Gpu,
        camera_layers: &LayerImage,
        margin: u32,
        width: u32,
        height: u32,
        settings: &ClusterSettings,
    ) -> Result<Classification> {
        settings.validate()?;
        let scene = gpu.scene.ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?;
        if camera_layers.width != width + 2 * margin || camera_layers.height != height + 2 * margin {
            return Err(Error::Usage(format!(
                "classification: a {}x{} layered image is not a {width}x{height} output with a guard band of {margin}",
                camera_layers.width, camera_layers.height
            )));
        }
        let params: SceneParams = bytemuck::pod_read_unaligned(scene.params.mapped().expect("params are host-visible"));
        if params.image[0] != width || params.image[1] != height {
            return Err(Error::Usage(format!(
                "classification of a {width}x{height} output, but the scene parameters are for {}x{}: fill them for this frame first",
                params.image[0], params.image[1]
            )));
        }
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let table = gpu.memory.create_buffer("secondary.cluster_table", TABLE_BYTES, storage, MemoryLocation::GpuOnly)?;
        let (parts, pixels) = self.run(gpu, camera_layers, margin, width, height, settings, &table)?;
        Ok(Classification::from_parts(parts, table, pixels.filter(|_| settings.keep_pixels)))
    }

    /// The two submissions; returns with them the specular pixel records (none when there are
    /// no specular pixels). Its other buffers are freed when it returns.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        gpu: &mut Gpu,
        camera_layers: &LayerImage,
        margin: u32,
        width: u32,
        height: u32,
        settings: &ClusterSettings,
        table: &Buffer,
    ) -> Result<(ClassificationParts, Option<Buffer>)> {
        let ctx = gpu.ctx;
        let scene = gpu.scene.expect("checked by classify");
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let work = gpu.memory.create_buffer("secondary.classify_work", WORK_BYTES, storage, MemoryLocation::GpuOnly)?;
        let readback = gpu.memory.create_buffer(READBACK, TABLE_BYTES + WORK_HEADER_BYTES, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;

        let mut p = ClassifyParams {
            width,
            height,
            layer_width: camera_layers.width,
            layers_per_pixel: camera_layers.settings.layers,
            margin,
            mode: MODE_COUNT,
            ..ClassifyParams::clustering(settings)
        };
        let header = ClusterHeader { count: 0, polyhedron: p.polyhedron, scene_scale: 0.0, dir_weight: p.dir_weight };
        let mut timings = Vec::new();
        // The pipelines built for the frame's polyhedron (its POLY_* code, 0 to 2).
        let polyhedron = (p.polyhedron as usize).min(2);

        // Submission 1: count the specular pixels.
        self.arena.reset()?;
        let scene_set = self.arena.bind(&self.count, 0, &scene.buffers(false))?;
        // No records yet: the work buffer stands in for them (count mode does not touch them).
        let count_set = self.arena.bind(&self.count, 1, &[camera_layers.layers_info(), work.info(), work.info(), table.info()])?;
        let mut rec = gpu.commands.begin(ctx)?;
        rec.fill(work.raw, 0);
        rec.fill(table.raw, 0);
        rec.update(table.raw, 0, bytemuck::bytes_of(&header));
        rec.barrier();
        rec.pass(COUNT_PASS, &self.count, &[scene_set, count_set], &p, Grid::Threads([width, height, 1]));
        rec.copy_buffer(work.raw, 0, readback.raw, TABLE_BYTES, WORK_HEADER_BYTES);
        rec.barrier_to_host();
        merge_timings(&mut timings, &gpu.commands.submit_and_wait(rec)?);
        let words: [u32; 8] = bytemuck::pod_read_unaligned(&readback.mapped().expect("host-visible")[TABLE_BYTES as usize..][..32]);
        let total = words[0];
        if total == 0 {
            return Ok((ClassificationParts::empty(header, timings), None));
        }

        // Submission 2: everything else.
        let records = gpu.memory.create_buffer("secondary.specular_pixels", total as u64 * 32, storage, MemoryLocation::GpuOnly)?;
        let set = self.arena.bind(&self.specular[polyhedron], 1, &[camera_layers.layers_info(), records.info(), work.info(), table.info()])?;
        let sets = [scene_set, set];
        p.point_count = total;
        let groups = total.div_ceil(64);
        let max_x = ctx.limits.max_compute_work_group_count[0].min(65535);
        p.row_groups = groups.min(max_x);
        let mut rec = gpu.commands.begin(ctx)?;
        rec.fill(work.raw, 0);
        rec.fill(records.raw, 0);
        rec.barrier();
        rec.pass(SPECULAR_PASS, &self.specular[polyhedron], &sets, &ClassifyParams { mode: MODE_WRITE, ..p }, Grid::Threads([width, height, 1]));
        let parts = self.cluster_records(gpu, rec, &sets, p, settings, table, &readback, &work, timings)?;
        Ok((parts, Some(records)))
    }

    /// Clusters a later bounce's `count` queued rays (`rays`: a queue of `QueuedRay`s after its
    /// 16-byte header, glsl/common/queued_ray.glsl) as the first bounce clusters layer 0's
    /// specular pixels: record i is ray i (its `pixel` the ray's index). The records are kept
    /// (`Classification::pixels`), for the rays' clusters.
    pub fn classify_rays(&mut self, gpu: &mut Gpu, rays: &Buffer, count: u32, settings: &ClusterSettings) -> Result<Classification> {
        settings.validate()?;
        if count == 0 {
            return Err(Error::Usage("classify_rays: no rays to classify".into()));
        }
        let scene = gpu.scene.ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?;
        let ctx = gpu.ctx;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let table = gpu.memory.create_buffer("secondary.cluster_table", TABLE_BYTES, storage, MemoryLocation::GpuOnly)?;
        let work = gpu.memory.create_buffer("secondary.classify_work", WORK_BYTES, storage, MemoryLocation::GpuOnly)?;
        let readback = gpu.memory.create_buffer(READBACK, TABLE_BYTES + WORK_HEADER_BYTES, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
        let records = gpu.memory.create_buffer("secondary.bounce_records", count as u64 * 32, storage, MemoryLocation::GpuOnly)?;
        let mut p = ClassifyParams { point_count: count, ..ClassifyParams::clustering(settings) };
        let header = ClusterHeader { count: 0, polyhedron: p.polyhedron, scene_scale: 0.0, dir_weight: p.dir_weight };
        let groups = count.div_ceil(64);
        p.row_groups = groups.min(ctx.limits.max_compute_work_group_count[0].min(65535));
        self.arena.reset()?;
        let scene_set = self.arena.bind(&self.rays, 0, &scene.buffers(false))?;
        let set = self.arena.bind(&self.rays, 1, &[rays.info(), records.info(), work.info(), table.info()])?;
        let sets = [scene_set, set];
        let mut rec = gpu.commands.begin(ctx)?;
        rec.fill(work.raw, 0);
        rec.fill(records.raw, 0);
        rec.fill(table.raw, 0);
        rec.update(table.raw, 0, bytemuck::bytes_of(&header));
        rec.barrier();
        rec.pass(RAYS_PASS, &self.rays, &sets, &p, Grid::Threads([p.row_groups * 64, groups.div_ceil(p.row_groups), 1]));
        let parts = self.cluster_records(gpu, rec, &sets, p, settings, &table, &readback, &work, Vec::new())?;
        Ok(Classification::from_parts(parts, table, Some(records)))
    }

    /// The classification after its records are written (recorded on `rec`): plan, k-means,
    /// views; submits and reads the table back.
    #[allow(clippy::too_many_arguments)]
    fn cluster_records(
        &self,
        gpu: &mut Gpu,
        mut rec: Recorder,
        sets: &[vk::DescriptorSet; 2],
        p: ClassifyParams,
        settings: &ClusterSettings,
        table: &Buffer,
        readback: &Buffer,
        work: &Buffer,
        mut timings: Vec<PassTiming>,
    ) -> Result<ClassificationParts> {
        let polyhedron = (p.polyhedron as usize).min(2);
        let groups = p.point_count.div_ceil(64);
        let per_point = [p.row_groups * 64, groups.div_ceil(p.row_groups), 1];
        let pass = |rec: &mut Recorder, name: &str, pipeline: &ComputePipeline, params: &ClassifyParams, invocations: [u32; 3]| {
            rec.pass(name, pipeline, sets, params, Grid::Threads(invocations));
        };
        pass(&mut rec, PLAN_PASS, &self.plan, &p, [1, 1, 1]);
        pass(&mut rec, HISTOGRAM_PASS, &self.histogram, &p, per_point);
        pass(&mut rec, INIT_PASS, &self.init, &p, [16, 1, 1]);
        for _ in 0..settings.iterations {
            pass(&mut rec, ASSIGN_PASS, &self.assign[polyhedron], &ClassifyParams { mode: MODE_ITERATE, ..p }, per_point);
            pass(&mut rec, UPDATE_PASS, &self.update, &p, [64, 1, 1]);
        }
        pass(&mut rec, ASSIGN_PASS, &self.assign[polyhedron], &ClassifyParams { mode: MODE_FINAL, ..p }, per_point);
        pass(&mut rec, VIEWS_PASS, &self.views, &ClassifyParams { mode: MODE_BASIS, ..p }, [64, 1, 1]);
        pass(&mut rec, EXTENT_PASS, &self.extent, &p, per_point);
        pass(&mut rec, VIEWS_PASS, &self.views, &ClassifyParams { mode: MODE_EYE, ..p }, [64, 1, 1]);
        rec.copy_buffer(table.raw, 0, readback.raw, 0, TABLE_BYTES);
        rec.copy_buffer(work.raw, 0, readback.raw, TABLE_BYTES, WORK_HEADER_BYTES);
        rec.barrier_to_host();
        merge_timings(&mut timings, &gpu.commands.submit_and_wait(rec)?);

        let bytes = readback.mapped().expect("host-visible");
        let (header, raw) = parse_table(&bytes[..TABLE_BYTES as usize]);
        let words: [u32; 8] = bytemuck::pod_read_unaligned(&bytes[TABLE_BYTES as usize..][..32]);
        Ok(ClassificationParts {
            header,
            clusters: raw.iter().map(ClusterInfo::from).collect(),
            raw,
            specular_pixels: words[1],
            total_pixels: words[0],
            iterations: words[4],
            timings,
        })
    }
}


/// A classification before its table buffer is moved in.
struct ClassificationParts {
    header: ClusterHeader,
    clusters: Vec<ClusterInfo>,
    raw: Vec<GpuCluster>,
    specular_pixels: u32,
    total_pixels: u32,
    iterations: u32,
    timings: Vec<PassTiming>,
}

impl ClassificationParts {
    fn empty(header: ClusterHeader, timings: Vec<PassTiming>) -> Self {
        ClassificationParts { header, clusters: Vec::new(), raw: Vec::new(), specular_pixels: 0, total_pixels: 0, iterations: 0, timings }
    }
}

impl Classification {
    fn from_parts(parts: ClassificationParts, table: Buffer, pixels: Option<Buffer>) -> Self {
        Classification {
            header: parts.header,
            clusters: parts.clusters,
            raw: parts.raw,
            table,
            pixels,
            specular_pixels: parts.specular_pixels,
            total_pixels: parts.total_pixels,
            iterations: parts.iterations,
            timings: parts.timings,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_constants_and_records_match_the_shaders() {
        crate::assert_block_layout!(
            "secondary/classify_assign.comp",
            "ClassifyParams",
            ClassifyParams,
            [
                width, height, layer_width, layers_per_pixel, margin, point_count, polyhedron, target_clusters, max_per_face, mode,
                row_groups, _pad0, tan_half_fov, dir_weight, _pad1, _pad2
            ]
        );
        crate::assert_block_layout!("secondary/classify_assign.comp", "SpecularPixel", SpecularPixel, [position, pixel, direction, state]);
        assert_eq!(std::mem::size_of::<SpecularPixel>(), 32);
    }

    #[test]
    fn the_work_buffer_fits() {
        let words = crate::vk::shaders::compile_with_names("secondary/classify_assign.comp").unwrap();
        let work = crate::vk::reflect::block_offsets(&words, "Work").unwrap();
        let acc = work.iter().find(|(n, _)| n == "acc").expect("Work.acc").1 as u64;
        let accum = crate::vk::reflect::block_offsets(&words, "ClusterAccum").unwrap();
        let up = accum.iter().find(|(n, _)| n == "up").expect("ClusterAccum.up").1 as u64;
        let end = acc + MAX_CLUSTERS as u64 * (up + 16);
        assert!(end <= WORK_BYTES, "Work needs {end} bytes, WORK_BYTES is {WORK_BYTES}");
        assert_eq!(&work[..5].iter().map(|(n, o)| (n.as_str(), *o)).collect::<Vec<_>>(), &[
            ("total", 0),
            ("valid", 4),
            ("changes", 8),
            ("converged", 12),
            ("iterations", 16)
        ]);
    }
}
