//! Text into an 8-bit RGB image with the built-in 6x10 glyphs (`glyphs.rs`), on a darkened box
//! so that it reads over any image. Place: the last step of composing a frame, so the readout
//! is in screenshots too.

use super::glyphs::{GLYPHS, GLYPH_H, GLYPH_W};

pub const LINE_H: usize = GLYPH_H + 2;

/// Draws `lines` from (x, y) (top-left, pixels) into `rgb` of `width` x `height`, clipped.
pub fn draw_lines(rgb: &mut [u8], width: usize, height: usize, x: usize, y: usize, lines: &[String]) {
    let cols = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    // The box: the image darkened to a quarter under the text.
    let (bx1, by1) = ((x + cols * GLYPH_W + 4).min(width), (y + lines.len() * LINE_H + 2).min(height));
    for py in y.min(height)..by1 {
        for px in x.min(width)..bx1 {
            let i = (py * width + px) * 3;
            for c in &mut rgb[i..i + 3] {
                *c /= 4;
            }
        }
    }
    for (row, line) in lines.iter().enumerate() {
        for (col, ch) in line.chars().enumerate() {
            let code = ch as u32;
            let glyph = if (32..127).contains(&code) { &GLYPHS[(code - 32) as usize] } else { &GLYPHS[('?' as u32 - 32) as usize] };
            let gx = x + 2 + col * GLYPH_W;
            let gy = y + 1 + row * LINE_H;
            for (r, bits) in glyph.iter().enumerate() {
                for c in 0..GLYPH_W {
                    if bits & (0x80 >> c) != 0 {
                        let (px, py) = (gx + c, gy + r);
                        if px < width && py < height {
                            let i = (py * width + px) * 3;
                            rgb[i..i + 3].copy_from_slice(&[255, 255, 255]);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_drawn_and_clipped() {
        let (w, h) = (40, 12);
        let mut rgb = vec![200u8; w * h * 3];
        draw_lines(&mut rgb, w, h, 0, 0, &["AB".into(), "clipped below".into()]);
        assert!(rgb.iter().any(|&c| c == 255));
        assert!(rgb.iter().any(|&c| c == 50));
    }
}
