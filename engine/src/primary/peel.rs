//! Adaptive bucket depth peeling (Liu et al. 2009): passes `primary/peel_histogram`,
//! `primary/peel_buckets` and `primary/compact_layers` (glsl/primary/).
//!
//! Place in the frame: after the raster's binning, before the N-buffers. Two geometry passes, each
//! the per-bin raster with its own fragment operation: the first takes each pixel's depth range
//! (atomic min/max) and an occupancy histogram of depth subintervals (atomic OR); the second sends
//! each fragment to the bucket of its subinterval's rank among the occupied ones, with a 64-bit
//! atomicMin of (depth bits, triangle id). Buckets are the layer texels; compaction keeps the
//! layout (occupied first) and tallies the statistics.
//!
//! The subintervals cut each 16x16 bin's depth range, known before pass 1 from the setup (the
//! depth of every triangle's plane at the bin's corners, clamped to its vertices): so the range
//! and the histogram are built in the same pass, and the two passes are all the geometry work.
//! They are equal runs of float bit patterns, uniform in log depth to within a factor of two.

use crate::error::Result;
use crate::vk::{Binding, ComputePipeline, Context, PipelineDesc};

pub const HISTOGRAM_PASS: &str = "primary/peel_histogram";
pub const BUCKETS_PASS: &str = "primary/peel_buckets";
pub const COMPACT_PASS: &str = "primary/compact_layers";

/// Most layers a pixel can keep (`MAX_LAYERS` in glsl/common/layers.glsl).
pub const MAX_LAYERS: u32 = 16;
/// Bytes of one layer texel: depth bits << 32 | triangle id.
pub const TEXEL_BYTES: u64 = 8;
/// The value of an empty layer texel ("no surface").
pub const EMPTY_TEXEL: u64 = u64::MAX;

pub struct PeelPasses {
    pub histogram: ComputePipeline,
    pub buckets: ComputePipeline,
    pub compact: ComputePipeline,
}

/// Bindings of the per-bin raster (glsl/primary/raster_bins.glsl): params, records, bins, bin
/// depth ranges, pairs, stats, pixel ranges, histogram, layers, fragment counts.
const RASTER_BINDINGS: &[Binding] = &[
    Binding::Uniform,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
    Binding::Storage,
];

impl PeelPasses {
    pub fn new(ctx: &Context) -> Result<Self> {
        let raster = |name| {
            ComputePipeline::new(ctx, &PipelineDesc { name, sets: &[RASTER_BINDINGS], push_constant_bytes: 0, local_size: [16, 16, 1] })
        };
        let mut histogram = raster(HISTOGRAM_PASS)?;
        let mut buckets = match raster(BUCKETS_PASS) {
            Ok(p) => p,
            Err(e) => {
                histogram.destroy(ctx);
                return Err(e);
            }
        };
        let compact = ComputePipeline::new(
            ctx,
            &PipelineDesc {
                name: COMPACT_PASS,
                sets: &[&[Binding::Uniform, Binding::Storage, Binding::Storage, Binding::Storage]],
                push_constant_bytes: 0,
                local_size: [64, 1, 1],
            },
        );
        match compact {
            Ok(compact) => Ok(PeelPasses { histogram, buckets, compact }),
            Err(e) => {
                histogram.destroy(ctx);
                buckets.destroy(ctx);
                Err(e)
            }
        }
    }

    pub fn destroy(&mut self, ctx: &Context) {
        self.histogram.destroy(ctx);
        self.buckets.destroy(ctx);
        self.compact.destroy(ctx);
    }
}

/// Words of 32 occupancy bits per pixel for `subintervals` subintervals.
pub fn histogram_words(subintervals: u32) -> u32 {
    subintervals.div_ceil(32)
}

/// A layer texel's depth, or `None` for an empty one.
pub fn texel_depth(t: u64) -> Option<f32> {
    (t != EMPTY_TEXEL).then(|| f32::from_bits((t >> 32) as u32))
}

/// A layer texel's triangle id (BVH order), or `None` for an empty one.
pub fn texel_triangle(t: u64) -> Option<u32> {
    (t != EMPTY_TEXEL).then_some(t as u32)
}

/// The texel of a surface at `depth` (positive) from triangle `tri`.
pub fn texel(depth: f32, tri: u32) -> u64 {
    ((depth.to_bits() as u64) << 32) | tri as u64
}
