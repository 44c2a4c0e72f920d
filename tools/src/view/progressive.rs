//! Progressive refinement: the lens samples of a view are rendered in batches, each a range of
//! `RenderSettings::lens_sample_range` continuing the sums the engine kept, until the target
//! count is reached; the image after all of them is the bits `dofray render --spp N` writes.
//! Batches are sized to hold a target frame time from the last batch's cost per sample (or
//! fixed with `--batch`). Place: the app calls `next_range` before a frame and `finish` after.

use dofray_engine::image_io::Image;
use dofray_engine::Frame;

pub struct Progressive {
    pub target: u32,
    pub done: u32,
    pub target_ms: f64,
    pub fixed_batch: Option<u32>,
    /// Milliseconds a lens sample cost in the last batch (fixed costs included).
    ms_per_sample: Option<f64>,
    /// The sums after `done` samples (the mean once `done == target`).
    frame: Option<Frame>,
    /// What restarted the accumulation last, for the readout.
    pub restart_reason: String,
    pub restarts: u32,
    /// The last batch: (samples, wall milliseconds, per-pass GPU times).
    pub last_batch: Option<(u32, f64, Vec<(String, f64)>)>,
}

impl Progressive {
    pub fn new(target: u32, target_ms: f64, fixed_batch: Option<u32>) -> Self {
        Progressive { target, done: 0, target_ms, fixed_batch, ms_per_sample: None, frame: None, restart_reason: "start".into(), restarts: 0, last_batch: None }
    }

    /// Drops the accumulation; the next batch starts again from sample 0.
    pub fn restart(&mut self, reason: &str) {
        self.done = 0;
        self.frame = None;
        self.restart_reason = reason.to_string();
        self.restarts += 1;
    }

    pub fn converged(&self) -> bool {
        self.done >= self.target
    }

    /// The range of lens samples the next batch renders, `None` once the target is reached.
    pub fn next_range(&self) -> Option<(u32, u32)> {
        if self.converged() {
            return None;
        }
        let n = match (self.fixed_batch, self.ms_per_sample) {
            (Some(b), _) => b.max(1),
            // The first batch after a start measures what a sample costs.
            (None, None) => 1,
            (None, Some(ms)) => (self.target_ms / ms.max(1e-3)).floor().clamp(1.0, 4096.0) as u32,
        };
        Some((self.done, (self.done + n).min(self.target)))
    }

    pub fn finish(&mut self, range: (u32, u32), frame: Frame) {
        let samples = range.1 - range.0;
        let ms = frame.wall_seconds * 1e3;
        self.ms_per_sample = Some(ms / samples as f64);
        let mut passes: Vec<(String, f64)> = frame.timings.iter().map(|t| (t.name.clone(), t.ms)).collect();
        passes.sort_by(|a, b| b.1.total_cmp(&a.1));
        self.last_batch = Some((samples, ms, passes));
        self.done = range.1;
        self.frame = Some(frame);
    }

    /// The image after `done` samples: the sums divided by their count (exactly the engine's
    /// mean once converged). `None` before the first batch.
    pub fn image(&self) -> Option<Image> {
        let f = self.frame.as_ref()?;
        let pixels = if self.converged() {
            f.pixels.clone()
        } else {
            let k = self.done.max(1) as f32;
            f.pixels.iter().map(|p| p.map(|c| c / k)).collect()
        };
        Some(Image { width: f.width, height: f.height, pixels })
    }

    pub fn nonfinite_samples(&self) -> u64 {
        self.frame.as_ref().map(|f| f.nonfinite_samples).unwrap_or(0)
    }
}
