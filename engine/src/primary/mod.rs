//! The primary stage's layered image: a compute rasterizer, adaptive bucket depth peeling and
//! N-buffers (engine/ARCHITECTURE.md, "The layered frame"; Lee et al. 2010).
//!
//! Place in the frame: first. `PrimaryLayers::build` rasterizes the scene from a `RasterView`
//! (the camera, or later a cluster's virtual viewpoint) into `LayerImage`: per pixel the first K
//! occupied depth layers (linear view depth and BVH-order triangle id in one 64-bit texel), and
//! the N-buffer levels over them. The passes, in recording order:
//!
//! | pass | module | what |
//! |---|---|---|
//! | `primary/clear` | here | fills: counters, ranges, histogram, layers |
//! | `primary/raster_setup` | `raster` | transform, near/guard-band clip, snap, bin counts and depth ranges |
//! | `primary/bin_scan` | `raster` | prefix sum: each bin's list is contiguous |
//! | `primary/bin_scatter` | `raster` | fill the bins' lists |
//! | `primary/peel_histogram`, `_small` | `peel` | geometry pass 1: the occupancy histogram (by bins; small triangles over their own bounds) |
//! | `primary/peel_buckets`, `_small` | `peel` | geometry pass 2: one 64-bit atomicMin per fragment into its bucket |
//! | `primary/nbuffer` | `nbuffer` | the camera's depth bounds: level 0 from the layers, then one dispatch per level |
//! | `primary/depth_pyramid` | `pyramid` | depth bounds: conservative ranges, then 2x2 reductions (a cluster image's paired: specular and other texels apart) |
//!
//! Then, for the camera's image alone: `primary/tile_bounds` (`tile_bounds`: each screen tile's
//! depth bound per lens sector, once a frame), with the secondary stage on
//! `primary/specular_blocks` and `primary/tile_classes` (`tile_classes`: the tiles whose lens
//! rays cannot meet a mirror or glass), and `primary/trace` (`trace`: the lens rays).
//!
//! Every buffer (`LayerBuffer`) is allocated through `crate::vk::Memory` under a name
//! `<prefix>.<buffer>` and freed when the `LayerImage` drops (or before, by
//! `release_build_buffers` and `release_bounds`). Bounded buffers (setup records, bin pairs)
//! count what did not fit; `build` grows them and runs again when that happens
//! (`LayerSettings::grow_on_overflow`).

pub mod nbuffer;
pub mod peel;
pub mod pyramid;
pub mod raster;
pub mod texel_shading;
pub mod tile_bounds;
pub mod tile_classes;
pub mod trace;

use ash::vk;
use glam::Vec3;

use crate::error::{Error, Result};
use crate::gpu_scene::GpuScene;
use crate::scene::Camera;
pub use crate::settings::DepthBounds;
use crate::settings::{LayeredSettings, MAX_IMAGE_SIDE};
use crate::vk::commands::{merge_timings, Recorder};
use crate::vk::pipeline::DescriptorArena;
use crate::vk::{Buffer, ComputePipeline, Grid, Context, MemoryLocation, PassTiming};

pub use crate::gpu::Gpu;
pub use nbuffer::NBufferPrecision;
pub use raster::RasterParams;

/// Near plane of the camera's layered image: Mitsuba's default `near_clip` (1 cm).
pub const DEFAULT_NEAR: f32 = 0.01;

/// Pass (timing row) of the fills that clear a build's counters, bins, histogram and layers.
pub const CLEAR_PASS: &str = "primary/clear";

/// A pinhole view to rasterize: the camera's, or a virtual viewpoint's. Pixel (x, y) looks along
/// the same direction as the camera's pinhole ray through (x + 0.5, y + 0.5) (glsl/common/camera.glsl).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RasterView {
    /// Centre of projection, world space.
    pub eye: Vec3,
    /// View direction: the depth axis.
    pub forward: Vec3,
    /// Up in the image (made orthogonal to `forward`).
    pub up: Vec3,
    /// tan(vertical field of view / 2).
    pub tan_half_fovy: f32,
    /// Width over height of the image plane (square pixels: width / height).
    pub aspect: f32,
    /// View-axis depth of the near plane; nearer geometry is clipped away.
    pub near: f32,
    /// Width of the image, pixels.
    pub width: u32,
    /// Height of the image, pixels.
    pub height: u32,
}

impl RasterView {
    /// The camera's view at `width` x `height`, with the default near plane.
    pub fn from_camera(camera: &Camera, width: u32, height: u32) -> Self {
        RasterView {
            eye: camera.position,
            forward: camera.forward,
            up: camera.up,
            tan_half_fovy: (camera.yfov * 0.5).tan(),
            aspect: width as f32 / height as f32,
            near: DEFAULT_NEAR,
            width,
            height,
        }
    }

    /// (forward, right, up), orthonormal, built as the engine builds the camera's.
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let forward = self.forward.normalize();
        let right = forward.cross(self.up).normalize();
        (forward, right, right.cross(forward))
    }

    /// Checks that the view can be rasterized (size in range, finite, a basis, positive field of
    /// view and near plane); `Error::Settings` says what is not.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Settings(format!("raster view: {m}")));
        if self.width == 0 || self.height == 0 || self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            return bad(format!("image size {}x{} must be between 1x1 and {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE}", self.width, self.height));
        }
        if !(self.eye.is_finite() && self.forward.is_finite() && self.up.is_finite()) {
            return bad("eye, forward or up is not finite".into());
        }
        if !self.basis().1.is_finite() {
            return bad("up is parallel to the view direction (or zero)".into());
        }
        if !(self.tan_half_fovy.is_finite() && self.tan_half_fovy > 0.0 && self.aspect.is_finite() && self.aspect > 0.0) {
            return bad(format!("field of view (tan {}) and aspect {} must be positive and finite", self.tan_half_fovy, self.aspect));
        }
        if !(self.near.is_finite() && self.near > 0.0) {
            return bad(format!("near plane {} must be positive and finite", self.near));
        }
        Ok(())
    }

    /// The raster's uniform for this view (capacities and peeling fields left zero).
    pub fn params(&self) -> RasterParams {
        let (forward, right, up) = self.basis();
        let (tan_x, tan_y) = (self.tan_half_fovy * self.aspect, self.tan_half_fovy);
        let (hw, hh) = (self.width as f32 * 0.5, self.height as f32 * 0.5);
        let g = raster::GUARD_BAND_PIXELS;
        RasterParams {
            eye: self.eye.extend(self.near).into(),
            right: right.extend(tan_x).into(),
            up: up.extend(tan_y).into(),
            forward: forward.extend(0.0).into(),
            // |x| <= slope z keeps a point within the guard band's half-width of the image centre.
            guard: [g / hw * tan_x, g / hh * tan_y, hw, hh],
            size: [self.width, self.height, self.width.div_ceil(raster::BIN_SIZE), self.height.div_ceil(raster::BIN_SIZE)],
            caps: [0; 4],
            peel: [0; 4],
            cull: [0.0, 0.0, 0.0, 2.0],
        }
    }
}

/// What a virtual viewpoint culls while its layers are built (the paper's culls 2 and 3), so
/// that the culled geometry takes no layer and costs no peeling.
#[derive(Clone, Copy, Debug, Default)]
pub struct ViewCulls {
    /// Cull 3, (axis, threshold): a triangle whose normal n, turned to the side its vertex
    /// normals point to, has n . axis > threshold faces away from every ray of the view's cone
    /// and is not set up.
    pub cone: Option<(Vec3, f32)>,
    /// Cull 2: per pixel of the image, the view-axis depth bits of the view's own surface (!0
    /// where it has none); fragments nearer than it by more than 1e-3 of it are dropped.
    pub surface: Option<vk::DescriptorBufferInfo>,
}

/// How the layered image is built. Defaults are the paper's where it gives them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LayerSettings {
    /// Layers kept per pixel: 4, the paper's primary layers (8 for the virtual viewpoints).
    pub layers: u32,
    /// Depth subintervals of the occupancy histogram, per pixel (a multiple of 32): 128 bits (16
    /// bytes a pixel, 7.7 MB at 800x600) keep two surfaces apart when their depths differ by more
    /// than 1/128 of their bin's depth range in float bits, about 4% of the depth when a bin
    /// spans 1 m to 100 m, and far less in bins of one surface. Liu et al. used 1024.
    pub subintervals: u32,
    /// N-buffer levels; `None` for all that an image needs (floor(log2(max(w, h))) + 1).
    pub nbuffer_levels: Option<u32>,
    /// Storage of each N-buffer texel: f16 pairs rounded outward halve the memory of f32.
    pub nbuffer_precision: NBufferPrecision,
    /// Setup records (triangles after clipping that cover a pixel centre); `None`: 1.25 x the
    /// scene's triangles + 1024, at most 2^19 (24 MB). More are counted, not written.
    pub record_capacity: Option<u32>,
    /// (record, bin) pairs; `None`: 2 per record + 4 per bin. More are counted, not written.
    pub pair_capacity: Option<u32>,
    /// When records or pairs overflowed, grow the buffers to what was asked and run again (up to
    /// twice), so that a frame never silently drops triangles.
    pub grow_on_overflow: bool,
    /// Keep the fragments per pixel and each pixel's depth range of all its fragments in pass 1
    /// (debug buffers of 4 and 8 bytes a pixel), for the rasterizer's tests; the pipelines of
    /// pass 1 without them carry none of that code.
    pub debug_buffers: bool,
    /// Build the N-buffers as the last passes of `render`. Off: `render` leaves them (and their
    /// buffer) out, to be built from given layers with `build_nbuffers`. A pyramid is always
    /// built in `render` (its level 0 comes from the peeling).
    pub nbuffers_in_build: bool,
    /// The depth bounds the tracers read: N-buffers (the camera's image: exact bounds of any
    /// rectangle in four reads) or a min/max pyramid of conservative ranges (the cluster images:
    /// a third of a level's memory, and the levels a hierarchical walk skips by).
    pub depth_bounds: DepthBounds,
    /// With a paired pyramid: the specular texels' ranges apart from the others' (the second
    /// range of each texel, glsl/common/pyramid.glsl), so that a walk skips the gap between a
    /// mirror or water surface and what lies beyond it. The cluster images'
    /// (`SecondarySettings::split_specular`); without, the first range of each texel holds the
    /// specular texels' too, and the second theirs alone (the secondary rays' test of a texel
    /// reads its kind's range).
    #[serde(default)]
    pub split_specular: bool,
    /// With a pyramid: the paired layout of glsl/common/pyramid.glsl (the cluster images'), two
    /// ranges a texel read at once, and level 0 the peeling's exact f32 gather itself, in place
    /// of the per-pixel ranges the plain layout's level 0 is made from.
    #[serde(default)]
    pub paired_pyramid: bool,
    /// With a paired pyramid: its two ranges are each pixel's near and far layers', split at
    /// the widest gap between them, and a block's are the sides of the widest gap among its
    /// children's (the camera's, `LayeredSettings::gap_pyramid`), instead of the non-specular
    /// and specular texels'.
    #[serde(default)]
    pub gap_split: bool,
}

impl Default for LayerSettings {
    fn default() -> Self {
        LayerSettings {
            layers: 4,
            subintervals: 128,
            nbuffer_levels: None,
            nbuffer_precision: NBufferPrecision::F16,
            record_capacity: None,
            pair_capacity: None,
            grow_on_overflow: true,
            debug_buffers: false,
            nbuffers_in_build: true,
            depth_bounds: DepthBounds::NBuffers,
            split_specular: false,
            paired_pyramid: false,
            gap_split: false,
        }
    }
}

const MAX_SUBINTERVALS: u32 = 2048;
const DEFAULT_MAX_RECORDS: u64 = 1 << 19;

impl LayerSettings {
    /// The camera's layered image of a frame of the layered tracer, at the guard-banded size
    /// `width` x `height`.
    pub fn for_camera(s: &LayeredSettings, width: u32, height: u32) -> Self {
        LayerSettings {
            layers: s.layers,
            subintervals: s.subintervals,
            nbuffer_precision: if s.nbuffer_half { NBufferPrecision::F16 } else { NBufferPrecision::F32 },
            nbuffer_levels: nbuffer::capped_levels(s.nbuffer_levels, width, height),
            depth_bounds: s.depth_bounds,
            paired_pyramid: s.gap_split(),
            gap_split: s.gap_split(),
            ..LayerSettings::default()
        }
    }

    /// Checks the settings for an image of `width` x `height`; `Error::Settings` says what is out
    /// of range.
    pub fn validate(&self, width: u32, height: u32) -> Result<()> {
        let bad = |m: String| Err(Error::Settings(format!("layer settings: {m}")));
        if self.layers == 0 || self.layers > peel::MAX_LAYERS {
            return bad(format!("layers {} must be between 1 and {}", self.layers, peel::MAX_LAYERS));
        }
        if self.subintervals < 32 || self.subintervals > MAX_SUBINTERVALS || self.subintervals & 31 != 0 {
            return bad(format!("subintervals {} must be a multiple of 32 between 32 and {MAX_SUBINTERVALS}", self.subintervals));
        }
        let full = nbuffer::full_levels(width, height);
        if let Some(l) = self.nbuffer_levels {
            if l == 0 || l > full {
                return bad(format!("N-buffer levels {l} must be between 1 and {full} for {width}x{height}"));
            }
        }
        if self.record_capacity == Some(0) || self.pair_capacity == Some(0) {
            return bad("record and pair capacities must be positive".into());
        }
        if self.paired_pyramid && self.depth_bounds != DepthBounds::Pyramid {
            return bad("a paired pyramid needs the pyramid depth bounds".into());
        }
        if self.split_specular && !self.paired_pyramid {
            return bad("the specular texels' ranges go apart only in a paired pyramid".into());
        }
        if self.gap_split && (!self.paired_pyramid || self.split_specular) {
            return bad("the gap split needs a paired pyramid without the specular split".into());
        }
        Ok(())
    }

    /// Depth-bound levels of an image of `width` x `height`: the N-buffer levels kept, or the
    /// pyramid's levels down to one texel.
    pub fn levels(&self, width: u32, height: u32) -> u32 {
        match self.depth_bounds {
            DepthBounds::NBuffers => self.nbuffer_levels.unwrap_or_else(|| nbuffer::full_levels(width, height)),
            DepthBounds::Pyramid => pyramid::levels(width, height),
        }
    }

    /// Whether `render` builds the depth bounds.
    fn bounds_in_build(&self) -> bool {
        self.nbuffers_in_build || self.depth_bounds == DepthBounds::Pyramid
    }

    /// Setup records to allocate for `triangles` triangles: `record_capacity`, else its default.
    pub fn record_capacity_for(&self, triangles: u32) -> u32 {
        self.record_capacity.unwrap_or_else(|| (triangles as u64 + triangles as u64 / 4 + 1024).min(DEFAULT_MAX_RECORDS) as u32)
    }

    /// (record, bin) pairs to allocate for `records` records over the bins of a `width` x
    /// `height` image: `pair_capacity`, else its default.
    pub fn pair_capacity_for(&self, records: u32, width: u32, height: u32) -> u32 {
        let bins = bins(width, height) as u64;
        self.pair_capacity.unwrap_or_else(|| (2 * records as u64 + 4 * bins).min(u32::MAX as u64) as u32)
    }

    /// Bytes of each buffer of a layered image at `width` x `height` over `triangles`
    /// triangles, by buffer name (without the prefix), as `LayerImage::new` allocates them.
    pub fn memory_estimate(&self, width: u32, height: u32, triangles: u32) -> Vec<(&'static str, u64)> {
        let records = self.record_capacity_for(triangles);
        let pairs = self.pair_capacity_for(records, width, height);
        LayerBuffer::ALL.iter().map(|&w| buffer_spec(w, self, width, height, triangles, records, pairs)).map(|s| (s.name, s.bytes)).collect()
    }
}

/// Chunks of `gpu_scene::CHUNK_TRIANGLES` triangles of a scene of `triangles`.
fn chunks(triangles: u32) -> u32 {
    triangles.div_ceil(crate::gpu_scene::CHUNK_TRIANGLES as u32)
}

fn bins(width: u32, height: u32) -> u32 {
    width.div_ceil(raster::BIN_SIZE) * height.div_ceil(raster::BIN_SIZE)
}

/// Counters of one build (`STAT_*` in glsl/primary/raster_common.glsl).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LayerStats {
    /// Setup records the clipped triangles asked for (written up to `record_capacity`).
    pub records: u32,
    /// (record, bin) pairs asked for (written up to `pair_capacity`).
    pub pairs: u32,
    /// Fragments rasterized (by each geometry pass).
    pub fragments: u32,
    /// Fragments lost to a bucket that a nearer fragment of the same subinterval kept.
    pub collisions: u32,
    /// Fragments behind the last kept layer of their pixel.
    pub beyond_layers: u32,
    /// Layer texels written (the sum over pixels of their layer counts).
    pub layer_texels: u32,
    /// Pixels with at least one layer.
    pub covered_pixels: u32,
    /// Pixels with more occupied subintervals than layers (of an image with a paired pyramid,
    /// a cluster's, only with `LayerSettings::debug_buffers`; 0 otherwise).
    pub truncated_pixels: u32,
    /// Triangles clipped by the near plane or the guard band.
    pub clipped_triangles: u32,
    /// Setup records drawn over their own bounds rather than through the bins (small ones).
    pub small_records: u32,
    /// Triangles that cull 3 (`ViewCulls::cone`) kept from being set up.
    pub cone_culled: u32,
    /// Fragments that cull 2 (`ViewCulls::surface`) dropped before peeling.
    pub surface_culled: u32,
    /// Setup records the build had room for.
    pub record_capacity: u32,
    /// (record, bin) pairs the build had room for.
    pub pair_capacity: u32,
    /// Builds run (more than 1 when the record or pair buffers had to grow).
    pub attempts: u32,
}

impl LayerStats {
    fn from_words(w: &[u32]) -> Self {
        LayerStats {
            records: w[0],
            pairs: w[1],
            fragments: w[2],
            collisions: w[3],
            beyond_layers: w[4],
            layer_texels: w[5],
            covered_pixels: w[6],
            truncated_pixels: w[7],
            clipped_triangles: w[8],
            small_records: w[9],
            cone_culled: w[10],
            surface_culled: w[11],
            ..Default::default()
        }
    }

    /// Whether some triangle or (triangle, bin) pair did not fit and was dropped.
    pub fn overflowed(&self) -> bool {
        self.records > self.record_capacity || self.pairs > self.pair_capacity
    }
}

const STAT_WORDS: u64 = 17;

/// The buffers of a layered image, by name: `LayerImage` holds one slot of each, in this order
/// (the order they are allocated in).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LayerBuffer {
    Params,
    Records,
    Bins,
    BinRange,
    Pairs,
    Stats,
    StatsReadback,
    PixelRange,
    Histogram,
    Layers,
    FragmentCounts,
    Bounds,
    SmallRecords,
    TexelRange,
    DispatchArgs,
    KeptTriangles,
    KeptChunks,
}

use LayerBuffer as B;

/// One slot per `LayerBuffer`; `None` before it is made and once it is released.
#[derive(Default)]
struct LayerBuffers([Option<Buffer>; 17]);

impl std::ops::Index<LayerBuffer> for LayerBuffers {
    type Output = Option<Buffer>;
    fn index(&self, which: LayerBuffer) -> &Option<Buffer> {
        &self.0[which as usize]
    }
}

impl std::ops::IndexMut<LayerBuffer> for LayerBuffers {
    fn index_mut(&mut self, which: LayerBuffer) -> &mut Option<Buffer> {
        &mut self.0[which as usize]
    }
}

impl LayerBuffer {
    const ALL: [LayerBuffer; 17] = [B::Params, B::Records, B::Bins, B::BinRange, B::Pairs, B::Stats, B::StatsReadback, B::PixelRange, B::Histogram, B::Layers, B::FragmentCounts, B::Bounds, B::SmallRecords, B::TexelRange, B::DispatchArgs, B::KeptTriangles, B::KeptChunks];
}

// Entries of the dispatch_args buffer: the passes over the small records, over all setup records, and
// over the triangles the cull kept.
const ARGS_SMALL: u32 = 0;
const ARGS_RECORDS: u32 = 1;
const ARGS_SETUP: u32 = 2;
const ARGS_SETUP_CLIPPING: u32 = 3;
const ARGS_CHUNKS: u32 = 4;
const ARGS_BINS: u32 = 5;
// STAT_* words of glsl/primary/raster_common.glsl that those passes count.
const STAT_RECORDS_REQUESTED: u32 = 0;
const STAT_PAIRS_REQUESTED: u32 = 1;
const STAT_SMALL_RECORDS: u32 = 9;
const STAT_TRIANGLES_CLIPPED: u32 = 13;
const STAT_TRIANGLES_PLAIN: u32 = 14;
const STAT_CHUNKS_KEPT: u32 = 15;
const STAT_LISTED_BINS: u32 = 16;

/// What a test run of `primary/bin_scan` left: the bins' four words each, the counters, the
/// per-bin raster's workgroup counts.
struct BinScan {
    bins: Vec<u32>,
    stats: Vec<u32>,
    args: [u32; 3],
}

struct BufferSpec {
    name: &'static str,
    bytes: u64,
    usage: vk::BufferUsageFlags,
    location: MemoryLocation,
}

/// How buffer `which` of a layered image is made at the given settings and capacities.
fn buffer_spec(which: LayerBuffer, s: &LayerSettings, width: u32, height: u32, triangles: u32, records: u32, pairs: u32) -> BufferSpec {
    let pixels = width as u64 * height as u64;
    let bins = bins(width, height) as u64;
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
    let gpu = |name, bytes| BufferSpec { name, bytes, usage: storage, location: MemoryLocation::GpuOnly };
    match which {
        B::Params => BufferSpec {
            name: "params",
            bytes: std::mem::size_of::<RasterParams>() as u64,
            usage: vk::BufferUsageFlags::UNIFORM_BUFFER,
            location: MemoryLocation::CpuToGpu,
        },
        B::Records => gpu("records", records as u64 * raster::RECORD_BYTES),
        B::Bins => gpu("bins", bins * raster::BIN_BYTES),
        B::BinRange => gpu("bin_range", bins * raster::BIN_RANGE_BYTES),
        B::Pairs => gpu("pairs", pairs as u64 * 4),
        B::Stats => gpu("stats", STAT_WORDS * 4),
        B::StatsReadback => BufferSpec {
            name: "stats_readback",
            bytes: STAT_WORDS * 4,
            usage: vk::BufferUsageFlags::TRANSFER_DST,
            location: MemoryLocation::GpuToCpu,
        },
        B::PixelRange => gpu("pixel_range", if s.debug_buffers { pixels * 8 } else { 16 }),
        B::Histogram => gpu("histogram", pixels * 4 * peel::histogram_words(s.subintervals) as u64),
        B::Layers => gpu("layers", pixels * s.layers as u64 * peel::TEXEL_BYTES),
        B::FragmentCounts => gpu("fragment_counts", if s.debug_buffers { pixels * 4 } else { 16 }),
        B::Bounds => match s.depth_bounds {
            DepthBounds::NBuffers => gpu("nbuffer", nbuffer::global_offset(s.levels(width, height), pixels, s.nbuffer_precision) + nbuffer::GLOBAL_BYTES),
            DepthBounds::Pyramid if s.paired_pyramid => gpu("pyramid", pyramid::paired_bytes(width, height)),
            DepthBounds::Pyramid => gpu("pyramid", pyramid::bytes(width, height)),
        },
        B::SmallRecords => gpu("small_records", records as u64 * 4),
        // A paired pyramid gathers its ranges into its own level 0.
        B::TexelRange => gpu("texel_range", match (s.depth_bounds, s.paired_pyramid) {
            (DepthBounds::Pyramid, false) => pixels * 8,
            (DepthBounds::Pyramid, true) | (DepthBounds::NBuffers, _) => 16,
        }),
        B::DispatchArgs => BufferSpec {
            name: "dispatch_args",
            bytes: 6 * crate::vk::indirect::ENTRY_BYTES,
            usage: storage | vk::BufferUsageFlags::INDIRECT_BUFFER,
            location: MemoryLocation::GpuOnly,
        },
        B::KeptTriangles => gpu("kept_triangles", triangles.max(1) as u64 * 4),
        B::KeptChunks => gpu("kept_chunks", chunks(triangles).max(1) as u64 * 4),
    }
}

/// The layers of every pixel, read back: `layers` texels per pixel, nearest first.
#[derive(Clone, Debug)]
pub struct LayerTexels {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Layers per pixel.
    pub layers: u32,
    /// Texels (depth bits << 32 | triangle), `layers` per pixel, row-major, nearest first.
    pub texels: Vec<u64>,
}

impl LayerTexels {
    /// The raw texel of layer `k` at pixel (x, y) (`peel::EMPTY_TEXEL` where there is none).
    pub fn texel(&self, x: u32, y: u32, k: u32) -> u64 {
        self.texels[((y * self.width + x) * self.layers + k) as usize]
    }
    /// Depth of layer `k` at pixel (x, y); `None` where there is no surface.
    pub fn depth(&self, x: u32, y: u32, k: u32) -> Option<f32> {
        peel::texel_depth(self.texel(x, y, k))
    }
    /// Triangle id (BVH order) of layer `k` at pixel (x, y).
    pub fn triangle(&self, x: u32, y: u32, k: u32) -> Option<u32> {
        peel::texel_triangle(self.texel(x, y, k))
    }
    /// Occupied layers of pixel (x, y).
    pub fn count(&self, x: u32, y: u32) -> u32 {
        (0..self.layers).filter(|&k| self.texel(x, y, k) != peel::EMPTY_TEXEL).count() as u32
    }
}

/// A layered image on the device and what its last build reported.
pub struct LayerImage {
    /// Buffer-name prefix of its buffers (`primary`, `secondary.cluster`).
    pub prefix: String,
    /// Width, pixels (the camera's: the guard band included).
    pub width: u32,
    /// Height, pixels (the camera's: the guard band included).
    pub height: u32,
    /// What it is built with.
    pub settings: LayerSettings,
    /// Depth-bound levels it keeps (`LayerSettings::levels`).
    pub levels: u32,
    /// Triangles of the scene it was last built over.
    pub triangle_count: u32,
    /// Setup records its buffers have room for (grown on overflow).
    pub record_capacity: u32,
    /// (record, bin) pairs its buffers have room for (grown on overflow).
    pub pair_capacity: u32,
    /// What its last build counted.
    pub stats: LayerStats,
    /// GPU time per pass of the last build (all attempts).
    pub timings: Vec<PassTiming>,
    /// By name (`LayerBuffer`); `None` once released (`release_build_buffers`).
    buffers: LayerBuffers,
}

/// The buffers that only a build needs (`LayerImage::release_build_buffers`).
const BUILD_BUFFERS: [LayerBuffer; 12] =
    [B::Records, B::Bins, B::BinRange, B::Pairs, B::PixelRange, B::Histogram, B::FragmentCounts, B::SmallRecords, B::TexelRange, B::DispatchArgs, B::KeptTriangles, B::KeptChunks];

impl LayerImage {
    /// Allocates the buffers of a `width` x `height` layered image for a scene of
    /// `triangle_count` triangles, each named `<prefix>.<buffer>`.
    pub fn new(gpu: &mut Gpu, prefix: &str, width: u32, height: u32, settings: &LayerSettings, triangle_count: u32) -> Result<Self> {
        let mut image = Self::held(gpu, prefix, width, height, settings, triangle_count)?;
        image.allocate_missing(gpu)?;
        Ok(image)
    }

    /// `new` without the buffers that only a build needs (as after `release_build_buffers`):
    /// they come with the first build, so that an image made ahead of its builds (a later
    /// bounce's cluster image) does not hold them before it.
    pub fn held(gpu: &mut Gpu, prefix: &str, width: u32, height: u32, settings: &LayerSettings, triangle_count: u32) -> Result<Self> {
        let mut image = Self::unallocated(prefix, width, height, settings, triangle_count)?;
        image.allocate_held(gpu)?;
        Ok(image)
    }

    /// The image's settings checked and its capacities set, with no buffer yet: they come
    /// with `allocate_held` or the first build.
    pub fn unallocated(prefix: &str, width: u32, height: u32, settings: &LayerSettings, triangle_count: u32) -> Result<Self> {
        settings.validate(width, height)?;
        let record_capacity = settings.record_capacity_for(triangle_count);
        let pair_capacity = settings.pair_capacity_for(record_capacity, width, height);
        let image = LayerImage {
            prefix: prefix.to_string(),
            width,
            height,
            settings: settings.clone(),
            levels: settings.levels(width, height),
            triangle_count,
            record_capacity,
            pair_capacity,
            stats: LayerStats::default(),
            timings: Vec::new(),
            buffers: LayerBuffers::default(),
        };
        Ok(image)
    }

    /// Creates every buffer a built image holds that is not there (after `release_all`, all of
    /// them), without the build-only ones.
    pub fn allocate_held(&mut self, gpu: &mut Gpu) -> Result<()> {
        for which in LayerBuffer::ALL {
            if self.buffers[which].is_none() && !BUILD_BUFFERS.contains(&which) && (which != B::Bounds || self.settings.bounds_in_build()) {
                self.allocate(gpu, which)?;
            }
        }
        Ok(())
    }

    /// Creates every buffer that is not there (all of them at first; the build-only ones after
    /// `release_build_buffers`).
    fn allocate_missing(&mut self, gpu: &mut Gpu) -> Result<()> {
        for which in LayerBuffer::ALL {
            if self.buffers[which].is_none() && (which != B::Bounds || self.settings.bounds_in_build()) {
                self.allocate(gpu, which)?;
            }
        }
        Ok(())
    }

    /// Creates buffer `which` at the size the settings and the current capacities give it.
    fn allocate(&mut self, gpu: &mut Gpu, which: LayerBuffer) -> Result<()> {
        let spec = buffer_spec(which, &self.settings, self.width, self.height, self.triangle_count, self.record_capacity, self.pair_capacity);
        let name = format!("{}.{}", self.prefix, spec.name);
        self.buffers[which] = Some(gpu.memory.create_buffer(&name, spec.bytes, spec.usage, spec.location)?);
        Ok(())
    }

    /// Frees the buffers that only a build needs (setup records, bins and their lists, the
    /// per-pixel depth range and histogram, the fragment counts), keeping the layers and the
    /// N-buffers (`LayerSettings::memory_estimate` gives the share of each). The next `render`
    /// allocates them again.
    pub fn release_build_buffers(&mut self) {
        for which in BUILD_BUFFERS {
            self.buffers[which] = None;
        }
    }

    /// Frees the depth bounds (N-buffers or pyramid), once no pass reads them: they come back
    /// with the next `render` (or `build_nbuffers`).
    pub fn release_bounds(&mut self) {
        self.buffers[B::Bounds] = None;
    }

    /// Frees every buffer (the image is then unusable until `allocate_held` or its next build;
    /// or it is to be replaced by another).
    pub fn release_all(&mut self) {
        self.buffers = LayerBuffers::default();
    }

    /// Allocates the N-buffers if they are not there.
    pub(crate) fn allocate_nbuffers(&mut self, gpu: &mut Gpu) -> Result<()> {
        if self.buffers[B::Bounds].is_none() {
            self.allocate(gpu, B::Bounds)?;
        }
        Ok(())
    }

    fn buffer(&self, which: LayerBuffer) -> Result<&Buffer> {
        self.buffers[which]
            .as_ref()
            .ok_or_else(|| Error::Usage(format!("{}: buffer {which:?} was released with the build buffers", self.prefix)))
    }

    fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// (name, bytes) of each buffer.
    pub fn memory(&self) -> Vec<(String, u64)> {
        self.buffers.0.iter().flatten().map(|b| (b.name.clone(), b.size)).collect()
    }

    /// Replaces the record and pair buffers with larger ones.
    /// Their contents are rebuilt, so the old ones go first: the two never add up.
    fn grow(&mut self, gpu: &mut Gpu, records: u32, pairs: u32) -> Result<()> {
        self.record_capacity = records;
        self.pair_capacity = pairs;
        for which in [B::Records, B::Pairs, B::SmallRecords] {
            // Dropped before its successor is allocated.
            self.buffers[which] = None;
            self.allocate(gpu, which)?;
        }
        Ok(())
    }

    fn info(&self, which: LayerBuffer) -> vk::DescriptorBufferInfo {
        self.buffers[which].as_ref().expect("allocated before recording").info()
    }

    /// The layer texels, for the passes that trace against them (`trace`).
    pub fn layers_info(&self) -> vk::DescriptorBufferInfo {
        self.info(B::Layers)
    }

    /// The depth bounds (N-buffer levels or pyramid), for the passes that bound footprints with
    /// them (`trace`).
    pub fn bounds_info(&self) -> vk::DescriptorBufferInfo {
        self.info(B::Bounds)
    }

    /// Copies `bytes` from `offset` of buffer `which` to the host.
    fn read(&self, gpu: &mut Gpu, which: LayerBuffer, offset: u64, bytes: u64) -> Result<Vec<u8>> {
        gpu.read(self.buffer(which)?, offset, bytes, &format!("{}.readback", self.prefix))
    }

    /// Copies host bytes into buffer `which` through a staging buffer.
    fn write(&self, gpu: &mut Gpu, which: LayerBuffer, bytes: &[u8]) -> Result<()> {
        gpu.write(self.buffer(which)?, 0, bytes, &format!("{}.staging", self.prefix))
    }

    /// Every layer texel, read back.
    pub fn read_layers(&self, gpu: &mut Gpu) -> Result<LayerTexels> {
        let bytes = self.read(gpu, B::Layers, 0, self.pixels() * self.settings.layers as u64 * peel::TEXEL_BYTES)?;
        Ok(LayerTexels {
            width: self.width,
            height: self.height,
            layers: self.settings.layers,
            texels: bytemuck::pod_collect_to_vec(&bytes),
        })
    }

    /// Replaces the layer texels (`layers` per pixel, nearest first, `peel::EMPTY_TEXEL` for none),
    /// for building N-buffers over given layers.
    pub fn upload_layers(&self, gpu: &mut Gpu, texels: &[u64]) -> Result<()> {
        let want = self.pixels() * self.settings.layers as u64;
        if texels.len() as u64 != want {
            return Err(Error::Usage(format!("{} layer texels given, the image has {want}", texels.len())));
        }
        self.write(gpu, B::Layers, bytemuck::cast_slice(texels))
    }

    /// Per pixel, (nearest, farthest) depth of all its fragments (also those behind the kept
    /// layers); `None` where no fragment fell (needs `LayerSettings::debug_buffers`).
    pub fn read_pixel_range(&self, gpu: &mut Gpu) -> Result<Vec<Option<[f32; 2]>>> {
        if !self.settings.debug_buffers {
            return Err(Error::Usage("pixel depth ranges were not enabled in the layer settings".into()));
        }
        let bytes = self.read(gpu, B::PixelRange, 0, self.pixels() * 8)?;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(words.chunks_exact(2).map(|w| (w[0] != u32::MAX).then(|| [f32::from_bits(w[0]), f32::from_bits(!w[1])])).collect())
    }

    /// Fragments per pixel of the last build (needs `LayerSettings::debug_buffers`).
    pub fn read_fragment_counts(&self, gpu: &mut Gpu) -> Result<Vec<u32>> {
        if !self.settings.debug_buffers {
            return Err(Error::Usage("fragment counts were not enabled in the layer settings".into()));
        }
        let bytes = self.read(gpu, B::FragmentCounts, 0, self.pixels() * 4)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// The occupancy histogram of each pixel (`subintervals / 32` words).
    pub fn read_histogram(&self, gpu: &mut Gpu) -> Result<Vec<u32>> {
        let words = peel::histogram_words(self.settings.subintervals) as u64;
        let bytes = self.read(gpu, B::Histogram, 0, self.pixels() * words * 4)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// N-buffer level `level`: (min, max) per pixel, (+inf, -inf) where the window is empty.
    pub fn read_nbuffer_level(&self, gpu: &mut Gpu, level: u32) -> Result<Vec<[f32; 2]>> {
        if self.settings.depth_bounds != DepthBounds::NBuffers {
            return Err(Error::Usage("the image keeps a depth pyramid, not N-buffers".into()));
        }
        if level >= self.levels {
            return Err(Error::Usage(format!("N-buffer level {level} out of range: the image has {}", self.levels)));
        }
        let texel = self.settings.nbuffer_precision.texel_bytes();
        let size = self.pixels() * texel;
        let bytes = self.read(gpu, B::Bounds, level as u64 * size, size)?;
        Ok(nbuffer::decode_level(&bytemuck::pod_collect_to_vec(&bytes), self.settings.nbuffer_precision))
    }

    /// Every level of the depth pyramid, level 0 first: (min, max) per texel, row-major,
    /// (+inf, -inf) where the block is empty; of a paired pyramid, the hull of its two ranges.
    pub fn read_pyramid(&self, gpu: &mut Gpu) -> Result<Vec<Vec<[f32; 2]>>> {
        if self.settings.depth_bounds != DepthBounds::Pyramid {
            return Err(Error::Usage("the image keeps N-buffers, not a depth pyramid".into()));
        }
        let paired = self.settings.paired_pyramid;
        let total = if paired { pyramid::paired_bytes(self.width, self.height) } else { pyramid::bytes(self.width, self.height) };
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&self.read(gpu, B::Bounds, 0, total)?);
        let header = if paired { pyramid::paired_header(self.width, self.height) } else { pyramid::header(self.width, self.height) };
        let hull = |a: [f32; 2], b: [f32; 2]| [a[0].min(b[0]), a[1].max(b[1])];
        let gathered = |lo: u32, not_hi: u32| {
            let r = [f32::from_bits(lo), f32::from_bits(!not_hi)];
            if r[0] <= r[1] { r } else { [f32::INFINITY, f32::NEG_INFINITY] }
        };
        Ok((0..self.levels)
            .map(|k| {
                let (w, h) = pyramid::level_size(self.width, self.height, k);
                let at = header[k as usize] as usize;
                let n = (w * h) as usize;
                match (paired, k) {
                    (false, _) => nbuffer::decode_level(&words[at..at + n], NBufferPrecision::F16),
                    // The gap pyramid's level 0 ends as two f16 ranges in each pixel's first two words.
                    (true, 0) if self.settings.gap_split => {
                        let pairs: Vec<u32> = words[at..at + 4 * n].chunks_exact(4).flat_map(|t| [t[0], t[1]]).collect();
                        nbuffer::decode_level(&pairs, NBufferPrecision::F16).chunks_exact(2).map(|t| hull(t[0], t[1])).collect()
                    }
                    (true, 0) => words[at..at + 4 * n].chunks_exact(4).map(|t| hull(gathered(t[0], t[1]), gathered(t[2], t[3]))).collect(),
                    (true, _) => nbuffer::decode_level(&words[at..at + 2 * n], NBufferPrecision::F16).chunks_exact(2).map(|t| hull(t[0], t[1])).collect(),
                }
            })
            .collect())
    }
}

/// The primary stage's passes and the descriptor pool they bind from.
pub struct PrimaryLayers {
    raster: raster::RasterPasses,
    peel: peel::PeelPasses,
    nbuffer: ComputePipeline,
    /// The depth pyramid's pipelines (`pyramid::LevelPipeline::for_level` picks each level's).
    pyramid: pyramid::Pipelines,
    dispatch_args: ComputePipeline,
    arena: DescriptorArena,
}

impl PrimaryLayers {
    /// Compiles the primary stage's pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(PrimaryLayers {
            raster: raster::RasterPasses::new(ctx)?,
            peel: peel::PeelPasses::new(),
            nbuffer: nbuffer::pipeline(ctx)?,
            pyramid: pyramid::Pipelines::new(ctx)?,
            dispatch_args: crate::vk::indirect::pipeline(ctx)?,
            arena: DescriptorArena::new(ctx, 16)?,
        })
    }

    /// Builds the layered image of the engine's scene seen from `view`, in new buffers named
    /// `primary.*`.
    pub fn build(&mut self, gpu: &mut Gpu, view: &RasterView, settings: &LayerSettings) -> Result<LayerImage> {
        view.validate()?;
        let triangles = gpu.scene.ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?.triangle_count;
        let mut image = LayerImage::new(gpu, "primary", view.width, view.height, settings, triangles)?;
        self.render(gpu, view, &mut image)?;
        Ok(image)
    }

    /// Rebuilds `image` (same size and settings, its buffers reused) from `view`.
    pub fn render(&mut self, gpu: &mut Gpu, view: &RasterView, image: &mut LayerImage) -> Result<()> {
        self.render_culled(gpu, view, image, &ViewCulls::default())
    }

    /// `render` with a virtual viewpoint's culls.
    pub fn render_culled(&mut self, gpu: &mut Gpu, view: &RasterView, image: &mut LayerImage, culls: &ViewCulls) -> Result<()> {
        view.validate()?;
        let scene = gpu.scene.ok_or_else(|| Error::Usage("no scene: call set_scene first".into()))?;
        if (view.width, view.height) != (image.width, image.height) || scene.triangle_count != image.triangle_count {
            return Err(Error::Usage(format!(
                "layer image is {}x{} for {} triangles; the view is {}x{} and the scene has {}",
                image.width, image.height, image.triangle_count, view.width, view.height, scene.triangle_count
            )));
        }
        let groups = scene.triangle_count.div_ceil(64).max(image.record_capacity.div_ceil(64));
        if groups > gpu.ctx.limits.max_compute_work_group_count[0] {
            return Err(Error::Settings(format!(
                "{} triangles or records exceed what one dispatch covers on this device",
                groups as u64 * 64
            )));
        }
        image.allocate_missing(gpu)?;
        let ranges = image.settings.depth_bounds == DepthBounds::Pyramid;
        self.peel.ensure(gpu.ctx, image.settings.debug_buffers, ranges, ranges && image.settings.paired_pyramid)?;
        image.timings.clear();
        for attempt in 1..=3 {
            let timings = self.run(gpu, scene, view, image, culls)?;
            merge_timings(&mut image.timings, &timings);
            image.stats.attempts = attempt;
            if !(image.stats.overflowed() && image.settings.grow_on_overflow) || attempt == 3 {
                break;
            }
            let st = image.stats;
            // bin_scan.comp saturates the pair count at u32::MAX: 2^32 pairs or more, beyond
            // any buffer the device can bind (4 bytes each).
            if st.pairs == u32::MAX {
                return Err(Error::Settings(format!(
                    "the layered image of {}x{} needs 2^32 or more (triangle, bin) pairs ({} triangles set up): \
                     render it smaller, or with fewer or smaller triangles",
                    image.width, image.height, st.records
                )));
            }
            let records = st.records.max(image.record_capacity);
            let records = records.saturating_add(records / 8);
            // Pairs were counted for the records that fit only: scale them to all that were asked.
            let written = st.records.min(image.record_capacity).max(1) as u64;
            let pairs = (st.pairs as u64 * st.records.max(1) as u64 / written).min(u32::MAX as u64) as u32;
            let pairs = pairs.saturating_add(pairs / 8).max(image.pair_capacity).max(image.settings.pair_capacity_for(
                records,
                image.width,
                image.height,
            ));
            image.grow(gpu, records, pairs)?;
        }
        Ok(())
    }

    /// Runs `primary/bin_scan` alone over bins holding `counts` pairs each; returns each bin's
    /// first pair and the total (u32::MAX: 2^32 or more, the overflow flag). For tests of the
    /// scan's arithmetic past 2^32 pairs, which a real build reaches only with billions of
    /// (triangle, bin) pairs (minutes on lavapipe).
    pub fn scan_bin_counts(&mut self, gpu: &mut Gpu, counts: &[u32]) -> Result<(Vec<u32>, u32)> {
        let scan = self.run_bin_scan(gpu, counts, 0)?;
        Ok((scan.bins.chunks_exact(4).map(|b| b[1]).collect(), scan.stats[STAT_PAIRS_REQUESTED as usize]))
    }

    /// Runs `primary/bin_scan` alone as `scan_bin_counts` does, then the per-bin raster's
    /// `primary/dispatch_args` in rows of `row_groups` workgroups; returns the bins the scan
    /// listed (those that hold pairs, in order) and the dispatch's workgroup counts. For tests
    /// of the list and of grids with more bins than a dispatch dimension holds, which a real
    /// build reaches only at images of thousands of pixels a side.
    pub fn list_bins(&mut self, gpu: &mut Gpu, counts: &[u32], row_groups: u32) -> Result<(Vec<u32>, [u32; 3])> {
        let scan = self.run_bin_scan(gpu, counts, row_groups)?;
        let listed = scan.stats[STAT_LISTED_BINS as usize] as usize;
        Ok((scan.bins.chunks_exact(4).take(listed).map(|b| b[3]).collect(), scan.args))
    }

    fn run_bin_scan(&mut self, gpu: &mut Gpu, counts: &[u32], row_groups: u32) -> Result<BinScan> {
        let ctx = gpu.ctx;
        let n = counts.len() as u32;
        let params = RasterParams { size: [n * raster::BIN_SIZE, raster::BIN_SIZE, n, 1], ..Default::default() };
        let host = MemoryLocation::CpuToGpu;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let mut scan_params = gpu.memory.create_buffer("test.scan_params", 256, vk::BufferUsageFlags::UNIFORM_BUFFER, host)?;
        let mut scan_bins = gpu.memory.create_buffer("test.scan_bins", n as u64 * raster::BIN_BYTES, storage, MemoryLocation::GpuToCpu)?;
        let mut scan_stats = gpu.memory.create_buffer("test.scan_stats", 64 * 4, storage, MemoryLocation::GpuToCpu)?;
        let mut scan_args = gpu.memory.create_buffer("test.scan_args", crate::vk::indirect::ENTRY_BYTES, storage, MemoryLocation::GpuToCpu)?;
        scan_params.mapped_mut().expect("host-visible")[..std::mem::size_of::<RasterParams>()].copy_from_slice(bytemuck::bytes_of(&params));
        let words: Vec<u32> = counts.iter().flat_map(|&c| [c, 0, 0, 0]).collect();
        scan_bins.mapped_mut().expect("host-visible")[..words.len() * 4].copy_from_slice(bytemuck::cast_slice(&words));
        scan_stats.mapped_mut().expect("host-visible").fill(0);
        scan_args.mapped_mut().expect("host-visible").fill(0);
        self.arena.reset()?;
        let set = self.arena.bind(&self.raster.scan, 0, &[scan_params.info(), scan_bins.info(), scan_stats.info()])?;
        let args_set = self.arena.bind(&self.dispatch_args, 0, &[scan_stats.info(), scan_args.info()])?;
        let mut rec = gpu.commands.begin(ctx)?;
        rec.barrier();
        rec.pass(raster::SCAN_PASS, &self.raster.scan, &[set], &(), Grid::Threads([1, 1, 1]));
        crate::vk::indirect::record_rows(&mut rec, &self.dispatch_args, args_set, STAT_LISTED_BINS, n, 1, 0, row_groups);
        rec.barrier_to_host();
        gpu.commands.submit_and_wait(rec)?;
        let bins = bytemuck::cast_slice(&scan_bins.mapped().expect("host-visible")[..words.len() * 4]).to_vec();
        let stats = bytemuck::cast_slice(&scan_stats.mapped().expect("host-visible")[..64 * 4]).to_vec();
        let a: &[u32] = bytemuck::cast_slice(&scan_args.mapped().expect("host-visible")[..12]);
        Ok(BinScan { bins, stats, args: [a[0], a[1], a[2]] })
    }

    /// Builds the N-buffers of `image` from the layer texels it holds (after `upload_layers`).
    pub fn build_nbuffers(&mut self, gpu: &mut Gpu, image: &mut LayerImage) -> Result<()> {
        if image.settings.depth_bounds != DepthBounds::NBuffers {
            return Err(Error::Usage("the image keeps a depth pyramid, built with its layers".into()));
        }
        image.allocate_nbuffers(gpu)?;
        self.arena.reset()?;
        // Without the build's histogram, level 0 tallies nothing (any buffer stands in).
        let histogram = image.buffers[B::Histogram].as_ref().map(|b| b.info());
        let set = self.arena.bind(&self.nbuffer, 0, &[image.info(B::Layers), image.info(B::Bounds), histogram.unwrap_or_else(|| image.info(B::Layers)), image.info(B::Stats)])?;
        let mut rec = gpu.commands.begin(gpu.ctx)?;
        rec.barrier();
        self.record_nbuffers(&mut rec, image, set, histogram.is_some());
        image.timings = gpu.commands.submit_and_wait(rec)?;
        Ok(())
    }

    fn record_pyramid(&self, rec: &mut Recorder, image: &LayerImage, set: vk::DescriptorSet) {
        let levels = image.buffers[B::Bounds].as_ref().expect("allocated before recording").raw;
        let (width, height) = (image.width, image.height);
        let paired = image.settings.paired_pyramid;
        let header = if paired { pyramid::paired_header(width, height) } else { pyramid::header(width, height) };
        rec.update(levels, 0, bytemuck::cast_slice(&header));
        rec.barrier();
        for level in 0..image.levels {
            let Some(pipeline) = pyramid::LevelPipeline::for_level(paired, paired && image.settings.gap_split, level, image.levels) else { continue };
            let p = pyramid::PyramidParams {
                width,
                height,
                layers_per_pixel: image.settings.layers,
                level,
                level_count: image.levels,
                // A cluster image's truncated pixels are tallied for its debug buffers only
                // (no report reads them; the tally reads its whole histogram).
                histogram_words: if paired && !image.settings.debug_buffers { 0 } else { peel::histogram_words(image.settings.subintervals) },
            };
            let (w, h) = pyramid::level_size(width, height, level);
            rec.pass(pyramid::PASS, self.pyramid.get(pipeline), &[set], &p, Grid::Threads([w, h, 1]));
        }
    }

    fn record_nbuffers(&self, rec: &mut Recorder, image: &LayerImage, set: vk::DescriptorSet, with_histogram: bool) {
        // The global bound starts empty; level 0 gathers it.
        let pixels = image.width as u64 * image.height as u64;
        let global = nbuffer::global_offset(image.levels, pixels, image.settings.nbuffer_precision);
        let levels = image.buffers[B::Bounds].as_ref().expect("allocated before recording").raw;
        rec.fill_range(levels, global, nbuffer::GLOBAL_BYTES, u32::MAX);
        rec.barrier();
        for level in 0..image.levels {
            let p = nbuffer::NBufferParams {
                width: image.width,
                height: image.height,
                layers_per_pixel: image.settings.layers,
                level,
                half_precision: (image.settings.nbuffer_precision == NBufferPrecision::F16) as u32,
                level_count: image.levels,
                histogram_words: if with_histogram && level == 0 { peel::histogram_words(image.settings.subintervals) } else { 0 },
                _pad2: 0,
            };
            rec.pass(nbuffer::PASS, &self.nbuffer, &[set], &p, Grid::Threads([image.width, image.height, 1]));
        }
    }

    /// Records and runs every pass once, then reads the counters back.
    fn run(&mut self, gpu: &mut Gpu, scene: &GpuScene, view: &RasterView, image: &mut LayerImage, culls: &ViewCulls) -> Result<Vec<PassTiming>> {
        let ctx = gpu.ctx;
        let mut params = view.params();
        let s = &image.settings;
        params.caps = [image.record_capacity, image.pair_capacity, scene.triangle_count, s.layers];
        let paired = s.paired_pyramid && s.depth_bounds == DepthBounds::Pyramid;
        let split = s.split_specular && paired;
        let gap = s.gap_split && paired;
        let flags = if culls.surface.is_some() { raster::FLAG_CULL_SURFACE } else { 0 }
            | if paired && !gap { raster::FLAG_TAG_SPECULAR } else { 0 }
            | if split { raster::FLAG_SPLIT_SPECULAR } else { 0 }
            | if gap { raster::FLAG_GAP_SPLIT } else { 0 };
        params.peel = [s.subintervals, peel::histogram_words(s.subintervals), flags, 0];
        if let Some((axis, threshold)) = culls.cone {
            params.cull = axis.extend(threshold).into();
        }
        image.buffers[B::Params].as_mut().expect("params are kept").mapped_mut().expect("params are host-visible")
            [..std::mem::size_of::<RasterParams>()]
            .copy_from_slice(bytemuck::bytes_of(&params));

        self.arena.reset()?;
        let i = |w| image.info(w);
        let r = &self.raster;
        let p = &self.peel;
        let scene_set = self.arena.bind(&r.setup, 0, &scene.buffers(false))?;
        let setup_set = self.arena.bind(&r.setup, 1, &[i(B::Params), i(B::Records), i(B::Bins), i(B::BinRange), i(B::Stats), i(B::SmallRecords), i(B::KeptTriangles)])?;
        let cull_set = self.arena.bind(&r.cull, 1, &[i(B::Params), i(B::Stats), i(B::KeptTriangles), i(B::KeptChunks)])?;
        let chunk_set = self.arena.bind(&r.cull_chunks, 0, &[i(B::Params), i(B::Stats), scene.chunk_bounds.info(), i(B::KeptChunks)])?;
        let scan_set = self.arena.bind(&r.scan, 0, &[i(B::Params), i(B::Bins), i(B::Stats)])?;
        let scatter_set = self.arena.bind(&r.scatter, 0, &[i(B::Params), i(B::Records), i(B::Bins), i(B::Pairs), i(B::Stats)])?;
        let raster_buffers = [
            i(B::Params),
            i(B::Records),
            i(B::Bins),
            i(B::BinRange),
            i(B::Pairs),
            i(B::Stats),
            i(B::PixelRange),
            i(B::Histogram),
            i(B::Layers),
            i(B::FragmentCounts),
            i(B::SmallRecords),
            // Read only with FLAG_CULL_SURFACE: any buffer stands in without.
            culls.surface.unwrap_or_else(|| i(B::SmallRecords)),
            // A paired pyramid's level 0 is where the peeling gathers the ranges.
            if paired { i(B::Bounds) } else { i(B::TexelRange) },
            // The histogram again, read by pass 2 as a texel buffer.
            i(B::Histogram),
        ];
        let debug = s.debug_buffers;
        let ranges = s.depth_bounds == DepthBounds::Pyramid;
        let (histogram, histogram_small) = (p.histogram(debug), p.histogram_small(debug));
        let (buckets, buckets_small) = (p.buckets(ranges, paired), p.buckets_small(ranges, paired));
        // One layout serves the four geometry pipelines: a set bound for one binds for all.
        let raster_set = self.arena.bind(histogram, 0, &raster_buffers)?;
        let args_set = self.arena.bind(&self.dispatch_args, 0, &[i(B::Stats), i(B::DispatchArgs)])?;
        let bounds_set = match (s.depth_bounds, s.nbuffers_in_build) {
            (DepthBounds::NBuffers, true) => Some(self.arena.bind(&self.nbuffer, 0, &[i(B::Layers), i(B::Bounds), i(B::Histogram), i(B::Stats)])?),
            (DepthBounds::NBuffers, false) => None,
            (DepthBounds::Pyramid, _) => {
                // The pyramid three times: written as a storage buffer, read as a texel buffer
                // of words and of four-word quads.
                Some(self.arena.bind(self.pyramid.get(pyramid::LevelPipeline::PlainLevelZero), 0, &[i(B::Layers), i(B::Bounds), i(B::TexelRange), i(B::Histogram), i(B::Stats), i(B::Bounds), i(B::Bounds)])?)
            }
        };

        let bin_count = params.size[2] * params.size[3];
        let mut rec = gpu.commands.begin(ctx)?;
        rec.barrier();
        rec.begin_pass(CLEAR_PASS);
        let b = |w: LayerBuffer| image.buffers[w].as_ref().expect("allocated before recording").raw;
        for (which, value) in [
            (B::Stats, 0),
            (B::Bins, 0),
            (B::BinRange, u32::MAX),
            (B::PixelRange, u32::MAX),
            (B::Histogram, 0),
            (B::Layers, u32::MAX),
            (B::FragmentCounts, 0),
            (B::TexelRange, u32::MAX),
        ] {
            rec.fill(b(which), value);
        }
        if paired {
            // Level 0 starts empty (all ones) for the peeling's gather; the header and the
            // levels above are written by the pyramid's passes.
            rec.fill(b(B::Bounds), u32::MAX);
        }
        rec.end_pass();
        rec.barrier();
        let empty = ();
        let args = b(B::DispatchArgs);
        let at = |entry: u32| entry as u64 * crate::vk::indirect::ENTRY_BYTES;
        let n_chunks = chunks(scene.triangle_count);
        rec.pass(raster::CHUNK_CULL_PASS, &r.cull_chunks, &[chunk_set], &raster::CullChunksParams { chunks: n_chunks, _pad: [0; 3] }, Grid::Threads([n_chunks, 1, 1]));
        crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, STAT_CHUNKS_KEPT, n_chunks, 1, ARGS_CHUNKS);
        rec.pass(raster::CULL_PASS, &r.cull, &[scene_set, cull_set], &empty, Grid::Indirect(args, at(ARGS_CHUNKS)));
        crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, STAT_TRIANGLES_PLAIN, scene.triangle_count, 64, ARGS_SETUP);
        crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, STAT_TRIANGLES_CLIPPED, scene.triangle_count, 64, ARGS_SETUP_CLIPPING);
        rec.begin_pass(raster::SETUP_PASS);
        rec.dispatch_indirect(&r.setup, &[scene_set, setup_set], &empty, args, at(ARGS_SETUP));
        rec.dispatch_indirect(&r.setup_clipping, &[scene_set, setup_set], &empty, args, at(ARGS_SETUP_CLIPPING));
        rec.end_pass();
        rec.barrier();
        let cap = image.record_capacity;
        crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, STAT_RECORDS_REQUESTED, cap, 64, ARGS_RECORDS);
        crate::vk::indirect::record(&mut rec, &self.dispatch_args, args_set, STAT_SMALL_RECORDS, cap, 64, ARGS_SMALL);
        rec.pass(raster::SCAN_PASS, &r.scan, &[scan_set], &empty, Grid::Threads([1, 1, 1]));
        // The per-bin raster runs over the bins the scan listed (those that hold pairs), in rows
        // as long as the bin grid's (a big image has more bins than a dispatch dimension holds).
        crate::vk::indirect::record_rows(&mut rec, &self.dispatch_args, args_set, STAT_LISTED_BINS, bin_count, 1, ARGS_BINS, params.size[2]);
        rec.pass(raster::SCATTER_PASS, &r.scatter, &[scatter_set], &empty, Grid::Indirect(args, at(ARGS_RECORDS)));
        rec.pass_without_barrier(peel::HISTOGRAM_PASS, histogram, &[raster_set], &empty, Grid::Indirect(args, at(ARGS_BINS)));
        rec.pass(peel::HISTOGRAM_SMALL_PASS, histogram_small, &[raster_set], &empty, Grid::Indirect(args, at(ARGS_SMALL)));
        rec.pass_without_barrier(peel::BUCKETS_PASS, buckets, &[raster_set], &empty, Grid::Indirect(args, at(ARGS_BINS)));
        rec.pass(peel::BUCKETS_SMALL_PASS, buckets_small, &[raster_set], &empty, Grid::Indirect(args, at(ARGS_SMALL)));
        match (s.depth_bounds, bounds_set) {
            (DepthBounds::NBuffers, Some(set)) => self.record_nbuffers(&mut rec, image, set, true),
            (DepthBounds::Pyramid, Some(set)) => self.record_pyramid(&mut rec, image, set),
            _ => {}
        }
        rec.copy_buffer(b(B::Stats), 0, b(B::StatsReadback), 0, STAT_WORDS * 4);
        rec.barrier_to_host();
        let timings = gpu.commands.submit_and_wait(rec)?;

        let readback = image.buffers[B::StatsReadback].as_ref().expect("kept");
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(readback.mapped().expect("readback is host-visible"));
        image.stats =
            LayerStats { record_capacity: image.record_capacity, pair_capacity: image.pair_capacity, ..LayerStats::from_words(&words) };
        Ok(timings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The memory documented on `LayerSettings` and `release_build_buffers`: 800x600, default
    /// settings, a scene of 100K triangles.
    #[test]
    fn memory_at_800x600_with_the_defaults() {
        let m = LayerSettings::default().memory_estimate(800, 600, 100_000);
        let get = |n: &str| m.iter().find(|(k, _)| *k == n).unwrap().1;
        assert_eq!(get("layers"), 15_360_000);
        // Ten levels of 4-byte texels, and the global bound.
        assert_eq!(get("nbuffer"), 19_200_000 + 8);
        assert_eq!(get("histogram"), 7_680_000);
        // The fragments' depth ranges are a debug buffer; the conservative ranges are a pyramid's.
        assert_eq!(get("pixel_range"), 16);
        assert_eq!(get("texel_range"), 16);
        assert_eq!(get("records"), 126_024 * 48);
        assert_eq!(get("small_records"), 126_024 * 4);
        assert_eq!(get("pairs"), (2 * 126_024 + 4 * 1900) * 4);
        let total: u64 = m.iter().map(|(_, b)| b).sum();
        assert_eq!(get("kept_triangles"), 400_000);
        let build_only: u64 = ["records", "small_records", "bins", "bin_range", "pairs", "pixel_range", "histogram", "fragment_counts", "texel_range", "dispatch_args", "kept_triangles"]
            .iter()
            .map(|n| get(n))
            .sum();
        assert_eq!((total as f64 / 1e6 * 10.0).round() / 10.0, 50.3, "{m:?}");
        assert_eq!((build_only as f64 / 1e6 * 10.0).round() / 10.0, 15.7);
        // A cluster image at 512x512 with 8 layers and a pyramid: 1.4 MB of bounds, and the
        // conservative ranges (2 MB) only while it is built.
        let c = LayerSettings { layers: 8, depth_bounds: DepthBounds::Pyramid, ..Default::default() }.memory_estimate(512, 512, 0);
        let get_c = |n: &str| c.iter().find(|(k, _)| *k == n).unwrap().1;
        assert_eq!(get_c("pyramid"), (16 + 349_525) * 4);
        assert_eq!(get_c("texel_range"), 512 * 512 * 8);
        // Paired, as the cluster images are: 4.9 MB of bounds, level 0 the f32 ranges the
        // build gathers into it, and no ranges of their own.
        let p = LayerSettings { layers: 8, depth_bounds: DepthBounds::Pyramid, paired_pyramid: true, split_specular: true, ..Default::default() }.memory_estimate(512, 512, 0);
        let get_p = |n: &str| p.iter().find(|(k, _)| *k == n).unwrap().1;
        assert_eq!(get_p("pyramid"), (16 + 4 * 262_144 + 2 * 87_381 + 2) * 4);
        assert_eq!(get_p("texel_range"), 16);
        // f32 N-buffers double theirs.
        let f32s = LayerSettings { nbuffer_precision: NBufferPrecision::F32, ..Default::default() }.memory_estimate(800, 600, 0);
        assert_eq!(f32s.iter().find(|(k, _)| *k == "nbuffer").unwrap().1, 38_400_000 + 8);
    }

    #[test]
    fn settings_are_checked() {
        let ok = LayerSettings::default();
        assert!(ok.validate(800, 600).is_ok());
        assert!(LayerSettings { subintervals: 48, ..ok.clone() }.validate(8, 8).is_err());
        assert!(LayerSettings { nbuffer_levels: Some(11), ..ok.clone() }.validate(800, 600).is_err());
        assert!(LayerSettings { nbuffer_levels: Some(10), ..ok.clone() }.validate(800, 600).is_ok());
        // The specular ranges go apart only in a paired pyramid, and a pair needs a pyramid.
        let pyramid = LayerSettings { depth_bounds: DepthBounds::Pyramid, ..ok.clone() };
        assert!(LayerSettings { split_specular: true, ..pyramid.clone() }.validate(64, 64).is_err());
        assert!(LayerSettings { paired_pyramid: true, ..ok }.validate(64, 64).is_err());
        assert!(LayerSettings { paired_pyramid: true, split_specular: true, ..pyramid }.validate(64, 64).is_ok());
    }
}
