//! Progressive rendering (`RenderSettings::lens_sample_range`, used by `dofray view`): what
//! `Engine::render` does differently for a range of lens samples, kept here so that the frame's
//! code in engine.rs changes by a line at each place. A range [first, last) of the
//! `lens_samples` traces only those samples (the sampler's strata stay those of all of them),
//! adding them to the per-pixel sums the engine carried from the range that ended at `first`; a
//! range ending before `lens_samples` resolves to the sums (divided by 1: exact), and its
//! accumulation buffer is carried to the next range; the last one resolves to the mean.

use ash::vk;

use crate::error::{Error, Result};
use crate::vk::{Buffer, Memory, MemoryLocation};

/// The frame's accumulation buffer: the carried sums when `first > 0` (which must be there, and
/// of this size), else a new buffer (any carried one freed).
pub(crate) fn accumulation(carried: &mut Option<Buffer>, memory: &Memory, first: u32, name: &str, bytes: u64, usage: vk::BufferUsageFlags) -> Result<Buffer> {
    match carried.take() {
        Some(b) if first > 0 && b.size == bytes => Ok(b),
        _ if first > 0 => Err(Error::Usage(format!("lens sample range from {first}: no sums of this frame's size were carried"))),
        old => {
            // A carried buffer of another frame is freed before the new one is made.
            drop(old);
            memory.create_buffer(name, bytes, usage, MemoryLocation::GpuOnly)
        }
    }
}

/// What the resolve divides by: 1 (the sums) before the last range, the sample count at it.
pub(crate) fn resolve_divisor(last: u32, lens_samples: u32) -> u32 {
    if last < lens_samples {
        1
    } else {
        lens_samples
    }
}

/// Whether the frame's accumulation is carried to the next range.
pub(crate) fn carries(range: Option<(u32, u32)>, lens_samples: u32) -> bool {
    range.is_some_and(|(_, last)| last < lens_samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_last_range_divides_and_all_but_it_carry() {
        assert_eq!(resolve_divisor(5, 9), 1);
        assert_eq!(resolve_divisor(9, 9), 9);
        assert!(carries(Some((0, 5)), 9) && !carries(Some((5, 9)), 9) && !carries(None, 9));
    }
}
