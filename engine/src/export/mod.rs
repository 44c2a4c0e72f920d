//! Writing a scene for other renderers, to check the reference tracer independently.
//!
//! Place in the frame: none. Export reads the same `Scene` that the engine uploads, on the host,
//! and writes files; `tools/mitsuba_compare.py` renders them with Mitsuba 3 and measures the
//! difference from our EXR. Nothing here touches the GPU.

pub mod mitsuba;

pub use mitsuba::{export_mitsuba, MitsubaOptions};
