//! What a frame shows, before the present pass: the linear image (the accumulation's mean) at
//! the swapchain's extent and the readout's mask over it (0: the image, 1: darkened box, 2:
//! text). `rgb8` is the host's version of `present.comp`: image_io's tone map rounded to bytes,
//! a quarter of each byte under the box, white text; the copy path presents it and screenshots
//! of the copy path save it.

pub struct Composed {
    pub width: u32,
    pub height: u32,
    /// RGB triplets, row-major, top row first.
    pub linear: Vec<f32>,
    pub mask: Vec<u8>,
}

pub const BOX: u8 = 1;
pub const TEXT: u8 = 2;

impl Composed {
    /// Black, no readout, `width` x `height`.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Composed { width, height, linear: vec![0.0; n * 3], mask: vec![0; n] }
    }

    /// Copies `rgb` (linear, `w` x `h`) into the top-left corner, clipped.
    pub fn put_image(&mut self, w: u32, h: u32, rgb: &[[f32; 3]]) {
        let (cw, ch) = (self.width as usize, self.height as usize);
        let (w, h) = (w as usize, h as usize);
        for y in 0..h.min(ch) {
            for x in 0..w.min(cw) {
                self.linear[(y * cw + x) * 3..(y * cw + x) * 3 + 3].copy_from_slice(&rgb[y * w + x]);
            }
        }
    }

    pub fn rgb8(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.mask.len() * 3);
        for (p, &m) in self.linear.chunks_exact(3).zip(&self.mask) {
            for &c in p {
                let b = (dofray_engine::image_io::linear_to_srgb(c) * 255.0 + 0.5) as u8;
                out.push(match m {
                    BOX => b / 4,
                    TEXT => 255,
                    _ => b,
                });
            }
        }
        out
    }
}
