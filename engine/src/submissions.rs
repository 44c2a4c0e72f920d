//! How a frame's lens rays are split into submissions, for both tracers' trace passes
//! (`reference/trace`, `primary/trace`).
//!
//! Place in the frame: the host's plan of the trace, before any of it is recorded. A submission
//! traces lens samples [begin, end) of a band of image rows. Each is bounded by the rays it
//! sends (`RenderSettings::rays_per_submission`), so that no dispatch runs long enough to trip
//! a driver watchdog, and by the samples it gives one pixel, so that no invocation runs past
//! lavapipe's loop budget (`LOOP_ITERATIONS_PER_DISPATCH`). Within those bounds a submission
//! gives its pixels as many samples as it can, in a band of rows as tall as the rays allow:
//! the rays of one pixel and its neighbours share their layer texels, triangles and footprint
//! bounds while they are in the cache, where a frame split by samples alone streams the whole
//! frame's data once per sample or two.
//!
//! Every pixel gets its samples in order, so that the image is the same bits however the frame
//! is split.

/// Loop iterations one invocation of a trace may be expected to run, at most, in one dispatch:
/// a quarter of what lavapipe allows. llvmpipe (gallivm) counts the iterations of every loop of
/// a shader invocation against one shared limit, 65535 (`LP_MAX_TGSI_LOOP_ITERATIONS`), and
/// past it breaks out of every loop: the invocation's later samples are silently lost (found as
/// workgroup-sized blocks of too-dark pixels in glass with deep paths). A lens sample costs about
/// its rays' expected loop iterations; the quarter leaves room for a SIMD group's slowest lane,
/// which every loop waits for.
pub const LOOP_ITERATIONS_PER_DISPATCH: f64 = 2048.0;

/// One submission: samples [begin, end) of rows [row_begin, row_end).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Submission {
    pub samples: (u32, u32),
    pub rows: (u32, u32),
}

impl Submission {
    /// The same submission moved to start at sample `first` (a range of a progressive frame).
    pub fn starting_at(self, first: u32) -> Submission {
        Submission { samples: (self.samples.0 + first, self.samples.1 + first), ..self }
    }
}

/// The bounds of one tracer's submissions.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Rays one submission may send, at most (at least one row's, or one band's, whatever).
    pub rays: u64,
    /// Lens samples one submission may give a pixel, at most (at least one).
    pub samples_per_pixel: u32,
    /// Bands start at multiples of this many rows (the layered trace's 8x8 screen tiles share
    /// one footprint bound per dispatch, so a band holds whole tiles).
    pub row_align: u32,
}

/// The size of the chunks that split `count` items into as few chunks of at most `most` as
/// possible, as even as they can be (100 by at most 32: four of 25, not 32, 32, 32, 4); at
/// least 1.
pub fn even_chunk(count: u32, most: u32) -> u32 {
    let count = count.max(1);
    count.div_ceil(count.div_ceil(most.max(1)))
}

/// The submissions of a frame of `width` x `height` pixels and `samples` lens samples: the
/// samples in chunks as even as the limits allow, each chunk in bands of rows.
pub fn submissions(samples: u32, width: u32, height: u32, limits: Limits) -> Vec<Submission> {
    let width = width.max(1) as u64;
    let align = limits.row_align.max(1) as u64;
    let rays = limits.rays.max(1);
    // As many samples as the loop budget allows and a band of one aligned row height can take.
    let most = (limits.samples_per_pixel.max(1) as u64).min((rays / (width * align)).max(1)).min(u32::MAX as u64) as u32;
    let per = even_chunk(samples, most);
    let rows = ((rays / (per as u64 * width)) / align * align).clamp(align, (height as u64).max(1).next_multiple_of(align)) as u32;
    let mut out = Vec::new();
    for begin in (0..samples).step_by(per as usize) {
        for r in (0..height).step_by(rows as usize) {
            out.push(Submission { samples: (begin, (begin + per).min(samples)), rows: (r, (r + rows).min(height)) });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(rays: u64, per_pixel: u32) -> Limits {
        Limits { rays, samples_per_pixel: per_pixel, row_align: 1 }
    }

    #[test]
    fn even_chunks_are_as_few_and_as_even_as_the_bound_allows() {
        assert_eq!(even_chunk(100, 32), 25);
        assert_eq!(even_chunk(36, 32), 18);
        assert_eq!(even_chunk(16, 32), 16);
        assert_eq!(even_chunk(7, 3), 3);
        assert_eq!(even_chunk(0, 0), 1);
    }

    #[test]
    fn cheap_rays_take_whole_frames_of_samples() {
        let s = submissions(16, 100, 50, reference(1 << 20, 68));
        assert_eq!(s, vec![Submission { samples: (0, 16), rows: (0, 50) }]);
    }

    #[test]
    fn costly_rays_split_into_bands_of_rows_in_sample_order() {
        // 256 rays a submission and one sample a pixel: 2 rows of 100 pixels.
        let s = submissions(3, 100, 5, reference(256, 1));
        assert_eq!(s.len(), 3 * 3);
        assert_eq!(s[0], Submission { samples: (0, 1), rows: (0, 2) });
        assert_eq!(s[2], Submission { samples: (0, 1), rows: (4, 5) });
        assert_eq!(s[3], Submission { samples: (1, 2), rows: (0, 2) });
        // At worst one row a submission.
        assert_eq!(submissions(1, 100, 5, reference(1, 1)).len(), 5);
    }

    #[test]
    fn no_submission_gives_a_pixel_more_samples_than_allowed() {
        let s = submissions(1024, 100, 100, reference(1 << 30, 4));
        assert!(s.iter().all(|s| s.samples.1 - s.samples.0 <= 4), "{:?}", &s[..2]);
        assert_eq!(s.len(), 256);
    }

    #[test]
    fn large_frames_trade_rows_for_samples_within_the_ray_bound() {
        // 800 x 600, 100 samples, 2^20 rays, 32 samples a pixel in 8-row tiles: four chunks of
        // 25 samples (not 32, 32, 32, 4), bands of 48 rows.
        let s = submissions(100, 800, 600, Limits { rays: 1 << 20, samples_per_pixel: 32, row_align: 8 });
        assert!(s.iter().all(|s| s.samples.1 - s.samples.0 == 25));
        assert!(s.iter().all(|s| s.rows.0 % 8 == 0 && (s.rows.1 - s.rows.0) as u64 * 800 * 25 <= 1 << 20));
        assert_eq!(s[0].rows, (0, 48));
        assert_eq!(s.len(), 4 * 13);
        assert_eq!(s.last().unwrap().rows, (576, 600));
    }

    #[test]
    fn a_range_of_samples_is_split_as_a_frame_of_as_many() {
        // The viewer's last four samples of 100 at 800 x 600: two bands of them, not 13.
        let limits = Limits { rays: 1 << 20, samples_per_pixel: 32, row_align: 8 };
        let s: Vec<Submission> = submissions(4, 800, 600, limits).into_iter().map(|s| s.starting_at(96)).collect();
        assert_eq!(s, vec![Submission { samples: (96, 100), rows: (0, 320) }, Submission { samples: (96, 100), rows: (320, 600) }]);
    }

    #[test]
    fn every_pixel_gets_every_sample_once_in_order() {
        for (n, w, h, limits) in [
            (100, 800, 600, Limits { rays: 1 << 20, samples_per_pixel: 32, row_align: 8 }),
            (7, 33, 21, Limits { rays: 500, samples_per_pixel: 3, row_align: 8 }),
            (5, 10, 3, Limits { rays: 1, samples_per_pixel: 1, row_align: 1 }),
        ] {
            let s = submissions(n, w, h, limits);
            for y in 0..h {
                let got: Vec<(u32, u32)> = s.iter().filter(|s| (s.rows.0..s.rows.1).contains(&y)).map(|s| s.samples).collect();
                let mut next = 0;
                for (b, e) in got {
                    assert_eq!(b, next, "row {y}");
                    assert!(e > b);
                    next = e;
                }
                assert_eq!(next, n, "row {y}");
            }
        }
    }
}
