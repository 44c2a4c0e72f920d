//! dofray-engine: depth of field through mirrors and glass, as a raw Vulkan compute engine.
//!
//! The frame (engine/ARCHITECTURE.md): primary layers, N-buffers, primary tracing, classification, per-cluster
//! secondary tracing, resolve. The reference tracer (`reference`) traces the same lens samples
//! through the same camera and shading against a BVH, and is the ground truth.
//!
//! ```no_run
//! use dofray_engine::{Engine, EngineDesc, RenderSettings, scene};
//! let scene = scene::file::load_scene("scenes/teapot_mirror.toml".as_ref())?;
//! let mut engine = Engine::new(&EngineDesc::default())?;
//! let frame = engine.render_scene(&scene, &RenderSettings { width: 320, height: 240, ..Default::default() })?;
//! dofray_engine::image_io::write_exr("out.exr".as_ref(), &frame)?;
//! # Ok::<(), dofray_engine::Error>(())
//! ```

#![warn(missing_docs)]

#[cfg(feature = "bench")]
pub mod bench;
mod bvh;
pub mod engine;
pub mod error;
pub mod export;
mod files;
mod gpu;
mod gpu_scene;
pub mod image_io;
mod lens_table;
pub mod primary;
mod progressive;
#[cfg(feature = "bench")]
pub mod metrics;
mod reference;
mod resolve;
mod submissions;
pub mod scene;
pub mod secondary;
pub mod settings;
pub mod vk;

pub use engine::{Engine, EngineDesc, Frame};
pub use error::{Error, Result};
pub use settings::{FresnelReflections, Glass, HitTest, LayeredSettings, PixelFilter, RenderSettings, SecondarySettings, Tracer};
