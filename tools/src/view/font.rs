//! Text into the readout mask of a frame (`compose`) with the built-in 6x10 glyphs
//! (`glyphs.rs`), on a darkened box so that it reads over any image. Place: the last step of
//! composing a frame; the present pass draws the mask, so the readout is in screenshots too.

use super::compose::{BOX, TEXT};
use super::glyphs::{GLYPHS, GLYPH_H, GLYPH_W};

pub const LINE_H: usize = GLYPH_H + 2;

/// Draws `lines` from (x, y) (top-left, pixels) into `mask` of `width` x `height`, clipped.
pub fn draw_lines(mask: &mut [u8], width: usize, height: usize, x: usize, y: usize, lines: &[String]) {
    let cols = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    // The box: the image darkened to a quarter under the text.
    let (bx1, by1) = ((x + cols * GLYPH_W + 4).min(width), (y + lines.len() * LINE_H + 2).min(height));
    for py in y.min(height)..by1 {
        for px in x.min(width)..bx1 {
            mask[py * width + px] = BOX;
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
                            mask[py * width + px] = TEXT;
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
        let mut mask = vec![0u8; w * h];
        draw_lines(&mut mask, w, h, 0, 0, &["AB".into(), "clipped below".into()]);
        assert!(mask.contains(&TEXT));
        assert!(mask.contains(&BOX));
    }
}
