//! Progressive refinement: the lens samples of a view are rendered in batches, each a range of
//! `RenderSettings::lens_sample_range` continuing the sums the engine kept, until the target
//! count is reached; the image after all of them is the bits `dofray render --spp N` writes.
//! Batches are sized to hold a target frame time (or fixed with `--batch`) from a model of a
//! batch's cost, fixed + per-sample, fitted to the last two batches of different sizes: the
//! layered tracer pays for its layered images and clusters once a batch (about 3 s at 800x600 on
//! lavapipe, against 0.2 s a sample). Where the fixed cost alone exceeds the target, batches grow
//! (at most doubling) until the fixed cost is no more than half of one. Place: the app calls `next_range` before a frame and `finish` after.

use dofray_engine::image_io::Image;
use dofray_engine::Frame;

pub struct Progressive {
    pub target: u32,
    pub done: u32,
    pub target_ms: f64,
    pub fixed_batch: Option<u32>,
    /// (samples, milliseconds) of the last batches since the restart, of different sizes.
    costs: Vec<(u32, f64)>,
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
        Progressive { target, done: 0, target_ms, fixed_batch, costs: Vec::new(), frame: None, restart_reason: "start".into(), restarts: 0, last_batch: None }
    }

    /// Drops the accumulation; the next batch starts again from sample 0.
    pub fn restart(&mut self, reason: &str) {
        self.done = 0;
        self.frame = None;
        self.restart_reason = reason.to_string();
        // What changed may change the cost (tracer, size, glass): measured again.
        self.costs.clear();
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
        let n = match self.fixed_batch {
            Some(b) => b.max(1),
            None => batch_size(&self.costs, self.target_ms),
        };
        Some((self.done, (self.done + n).min(self.target)))
    }

    pub fn finish(&mut self, range: (u32, u32), frame: Frame) {
        let samples = range.1 - range.0;
        let ms = frame.wall_seconds * 1e3;
        self.costs.retain(|c| c.0 != samples);
        self.costs.push((samples, ms));
        if self.costs.len() > 2 {
            self.costs.remove(0);
        }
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

/// The next batch's size from the (samples, ms) of the last batches: 1 after a restart, then
/// twice the first (telling the fixed cost from the per-sample one), then from the model.
pub fn batch_size(costs: &[(u32, f64)], target_ms: f64) -> u32 {
    let ((k1, t1), (k2, t2)) = match costs {
        [] => return 1,
        [(k, _)] => return (2 * k).min(4096),
        [.., a, b] => (*a, *b),
    };
    let per_sample = ((t2 - t1) / (k2 as f64 - k1 as f64)).max(1e-3);
    let fixed = (t2 - per_sample * k2 as f64).max(0.0);
    let n = if fixed + per_sample <= target_ms {
        (target_ms - fixed) / per_sample
    } else {
        // The target cannot be held: batches large enough that the fixed cost is at most half.
        (fixed / per_sample).min(2.0 * k2 as f64)
    };
    n.floor().clamp(1.0, 4096.0) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_hold_the_target_or_amortise_a_fixed_cost() {
        assert_eq!(batch_size(&[], 50.0), 1);
        assert_eq!(batch_size(&[(1, 10.0)], 50.0), 2);
        // 10 ms a sample, no fixed cost: 5 samples hold 50 ms.
        assert_eq!(batch_size(&[(1, 10.0), (2, 20.0)], 50.0), 5);
        // 390 ms a sample (reference, 800x600 on lavapipe): one sample a batch.
        assert_eq!(batch_size(&[(1, 390.0), (2, 780.0)], 50.0), 1);
        // 3 s fixed and 0.2 s a sample (layered): growing, at most doubling, towards 15.
        assert_eq!(batch_size(&[(1, 3200.0), (2, 3400.0)], 50.0), 4);
        assert_eq!(batch_size(&[(4, 3800.0), (8, 4600.0)], 50.0), 15);
    }

    #[test]
    fn the_last_batch_ends_at_the_target() {
        let mut p = Progressive::new(5, 50.0, Some(2));
        assert_eq!(p.next_range(), Some((0, 2)));
        p.done = 4;
        assert_eq!(p.next_range(), Some((4, 5)));
        p.done = 5;
        assert_eq!(p.next_range(), None);
    }
}
