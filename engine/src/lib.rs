//! dofray-engine: depth of field through mirrors and glass, as a raw Vulkan compute engine.
//!
//! The frame (DESIGN.md): primary layers, N-buffers, primary tracing, classification, per-cluster
//! secondary tracing, resolve. The reference tracer (`reference`) traces the same lens samples
//! through the same camera and shading against a BVH, and is the ground truth.

pub mod bvh;
pub mod error;
pub mod export;
pub mod scene;

pub use error::{Error, Result};
