//! A layered frame of several bounces rendered in parts (`Engine::render` with
//! `RenderSettings::bounces` above 1). Each later bounce queues the rays its specular hits send
//! into a buffer of at most `SecondarySettings::bounce_rays`; the count of what a bounce sends
//! is known only once it has run. A frame whose bounce sent more than its queue holds is
//! rendered again, its lens samples split into as many parts as that takes (each part a range
//! of lens samples, `RenderSettings::lens_sample_range`, carried into the next as the viewer's
//! progressive frames are), the sums carried into the frame restored first. A frame that fits
//! is rendered in one part, as any other.

use ash::vk;

use super::{Engine, Frame};
use crate::error::{Error, Result};
use crate::scene::Camera;
use crate::settings::RenderSettings;
use crate::vk::commands::merge_timings;
use crate::vk::{Buffer, MemoryLocation};

impl Engine {
    pub(super) fn render_in_parts<'p>(&mut self, camera: &Camera, settings: &RenderSettings, mut progress: Option<&mut (dyn FnMut(u64, u64) + 'p)>) -> Result<Frame> {
        let started = std::time::Instant::now();
        let (first, last) = settings.lens_sample_range.unwrap_or((0, settings.lens_samples));
        let span = last - first;
        // The sums the frame continues (a progressive range), kept to start again from.
        let saved = match (&self.carried, first > 0) {
            (Some(b), true) => Some(self.copy_of(b, "frame.saved_accum")?),
            _ => None,
        };
        let mut parts = 1u32;
        loop {
            match self.render_parts(camera, settings, (first, last), parts, progress.as_deref_mut())? {
                Ok(mut frame) => {
                    frame.parts = parts;
                    frame.wall_seconds = started.elapsed().as_secs_f64();
                    return Ok(frame);
                }
                Err((needed, capacity)) => {
                    let part = span.div_ceil(parts);
                    if part <= 1 {
                        return Err(Error::Settings(format!(
                            "a later bounce of one lens sample sends {needed} rays, more than the {capacity} its queue holds: raise SecondarySettings::bounce_rays, or render fewer pixels or bounces"
                        )));
                    }
                    // As many more parts as the count asks, with a margin (a part's bounces
                    // need not send the same share), at least twice as many.
                    let ratio = (needed as f64 / capacity as f64 * 1.25).ceil() as u32;
                    parts = parts.saturating_mul(ratio.max(2)).min(span);
                    self.carried = match &saved {
                        Some(b) => Some(self.copy_of(b, "primary.accum")?),
                        None => None,
                    };
                }
            }
        }
    }

    /// The frame's lens samples [first, last) in `parts` ranges one after the other, the last
    /// one's frame with the timings of them all; `Err` with a queue's (rays asked, capacity)
    /// where a part overflowed it.
    fn render_parts<'p>(
        &mut self,
        camera: &Camera,
        settings: &RenderSettings,
        (first, last): (u32, u32),
        parts: u32,
        mut progress: Option<&mut (dyn FnMut(u64, u64) + 'p)>,
    ) -> Result<std::result::Result<Frame, (u64, u32)>> {
        if parts == 1 {
            let (frame, overflow) = self.render_range(camera, settings, progress)?;
            return Ok(overflow.map_or(Ok(frame), Err));
        }
        let span = (last - first) as u64;
        let mut timings = Vec::new();
        let mut frame = None;
        for i in 0..parts as u64 {
            let range = (first + (span * i / parts as u64) as u32, first + (span * (i + 1) / parts as u64) as u32);
            if range.0 == range.1 {
                continue;
            }
            let s = RenderSettings { lens_sample_range: Some(range), ..settings.clone() };
            let (f, overflow) = self.render_range(camera, &s, progress.as_deref_mut())?;
            if let Some(o) = overflow {
                return Ok(Err(o));
            }
            merge_timings(&mut timings, &f.timings);
            frame = Some(f);
        }
        let mut frame = frame.expect("a non-empty range has a part");
        frame.timings = timings;
        Ok(Ok(frame))
    }

    /// A device copy of `b`, named `name`.
    fn copy_of(&self, b: &Buffer, name: &str) -> Result<Buffer> {
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let copy = self.memory.create_buffer(name, b.size, usage, MemoryLocation::GpuOnly)?;
        let rec = self.commands.begin(&self.ctx)?;
        rec.copy_buffer(b.raw, 0, copy.raw, 0, b.size);
        self.commands.submit_and_wait(rec)?;
        Ok(copy)
    }
}
