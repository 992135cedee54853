//! Pictures: linear radiance per pixel tone mapped with one exposure shared by every
//! method of a comparison (the paper's figure 3), 8-bit sRGB, captions, contact
//! sheets and PNG files.

use std::path::Path;

use anyhow::Context as _;

use crate::io::output::write_atomically;

/// Background of every picture: neutral grey, 8-bit sRGB.
pub const BACKGROUND: [u8; 3] = [110, 110, 110];

/// Rec. 709 luminance.
pub(super) fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The exposure that maps the 99th-percentile luminance of `reference`'s covered
/// pixels to 1.0; used unchanged for every method of the comparison.
pub fn exposure(reference: &[Option<[f32; 3]>]) -> f32 {
    let mut l: Vec<f32> = reference.iter().flatten().map(|&c| luminance(c)).filter(|l| l.is_finite()).collect();
    if l.is_empty() {
        return 1.0;
    }
    let k = ((l.len() as f64 * 0.99) as usize).min(l.len() - 1);
    let (_, p99, _) = l.select_nth_unstable_by(k, f32::total_cmp);
    if *p99 > 0.0 { 1.0 / *p99 } else { 1.0 }
}

/// The sRGB transfer curve of a linear value in [0, 1].
fn srgb(x: f32) -> f32 {
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 }
}

/// An 8-bit sRGB picture; `covered` marks the pixels that see the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// RGB, row-major from the top.
    pub rgb: Vec<[u8; 3]>,
    /// Pixels that see the scene.
    pub covered: Vec<bool>,
}

impl Picture {
    /// Linear radiance, times `exposure`, through the sRGB curve, clamped, 8 bits.
    pub fn tone_map(linear: &[Option<[f32; 3]>], exposure: f32, width: u32, height: u32) -> Self {
        let rgb = linear
            .iter()
            .map(|p| match p {
                Some(c) => c.map(|x| (srgb((x * exposure).clamp(0.0, 1.0)) * 255.0 + 0.5) as u8),
                None => BACKGROUND,
            })
            .collect();
        Self { width, height, rgb, covered: linear.iter().map(Option::is_some).collect() }
    }

    /// `|self - reference| * 5` per channel on covered pixels (the paper's error
    /// image), background elsewhere.
    pub fn error_x5(&self, reference: &Picture) -> Picture {
        let rgb = self
            .rgb
            .iter()
            .zip(&reference.rgb)
            .zip(&self.covered)
            .map(|((a, b), &covered)| {
                if covered {
                    std::array::from_fn(|c| (a[c].abs_diff(b[c]) as u32 * 5).min(255) as u8)
                } else {
                    BACKGROUND
                }
            })
            .collect();
        Picture { rgb, ..self.clone() }
    }

    /// Writes a PNG, atomically.
    pub fn save_png(&self, path: &Path) -> anyhow::Result<()> {
        let mut bytes = Vec::new();
        let flat: Vec<u8> = self.rgb.iter().flatten().copied().collect();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut bytes),
            &flat,
            self.width,
            self.height,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("encoding {}", path.display()))?;
        write_atomically(path, &bytes)
    }

    /// A picture of one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Picture {
        let n = (width * height) as usize;
        Picture { width, height, rgb: vec![rgb; n], covered: vec![false; n] }
    }

    /// Writes `text` at `(x, y)` (its top left) in the 8 x 8 pixel font scaled by
    /// `scale`, clipped to the picture; characters outside ASCII show as `?`.
    pub fn draw_text(&mut self, x: u32, y: u32, text: &str, scale: u32, rgb: [u8; 3]) {
        for (i, ch) in text.chars().enumerate() {
            let glyph = font8x8::legacy::BASIC_LEGACY[if ch.is_ascii() { ch as usize } else { b'?' as usize }];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 0 {
                        continue;
                    }
                    for (dy, dx) in (0..scale * scale).map(|k| (k / scale, k % scale)) {
                        let px = x + (i as u32 * 8 + col) * scale + dx;
                        let py = y + row as u32 * scale + dy;
                        if px < self.width && py < self.height {
                            self.rgb[(py * self.width + px) as usize] = rgb;
                        }
                    }
                }
            }
        }
    }

    /// A contact sheet a person reads without the table: every row under a caption
    /// (the method's name and error), and a legend of the error image's scale at the
    /// bottom. Every picture must have the same size.
    pub fn labelled_sheet(rows: &[(String, Vec<&Picture>)]) -> Picture {
        let width = rows.iter().map(|(_, row)| row.iter().map(|p| p.width).sum::<u32>()).max().unwrap_or(0);
        let mut parts = Vec::new();
        for (caption, row) in rows {
            parts.push(caption_bar(width, caption));
            parts.push(Self::side_by_side(row));
        }
        parts.push(error_legend(width));
        Self::stack(&parts)
    }

    /// Pictures of one height side by side.
    fn side_by_side(row: &[&Picture]) -> Picture {
        let h = row.first().map_or(0, |p| p.height);
        let sw = row.iter().map(|p| p.width).sum::<u32>();
        let mut out = Picture::filled(sw, h, BACKGROUND);
        let mut x0 = 0;
        for p in row {
            for y in 0..h.min(p.height) {
                let src = &p.rgb[(y * p.width) as usize..((y + 1) * p.width) as usize];
                let at = (y * sw + x0) as usize;
                out.rgb[at..at + p.width as usize].copy_from_slice(src);
            }
            x0 += p.width;
        }
        out
    }

    /// Pictures stacked top to bottom, left aligned, on the background.
    fn stack(parts: &[Picture]) -> Picture {
        let sw = parts.iter().map(|p| p.width).max().unwrap_or(0);
        let sh = parts.iter().map(|p| p.height).sum::<u32>();
        let mut out = Picture::filled(sw, sh, BACKGROUND);
        let mut y0 = 0;
        for p in parts {
            for y in 0..p.height {
                let src = &p.rgb[(y * p.width) as usize..((y + 1) * p.width) as usize];
                let at = ((y0 + y) * sw) as usize;
                out.rgb[at..at + p.width as usize].copy_from_slice(src);
            }
            y0 += p.height;
        }
        out
    }
}

/// Height of a one-line caption bar: a line of the font at twice its size, padded.
pub const CAPTION_HEIGHT: u32 = 24;
const CAPTION_BACKGROUND: [u8; 3] = [24, 24, 24];
const CAPTION_TEXT: [u8; 3] = [235, 235, 235];

/// A dark bar with `text` in it at twice the font's size, wrapped at spaces onto as
/// many lines as it needs.
fn caption_bar(width: u32, text: &str) -> Picture {
    let per_line = (width.saturating_sub(16) / 16).max(1) as usize;
    let mut lines: Vec<String> = Vec::new();
    for word in text.split(' ') {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + word.chars().count() <= per_line => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    let line_height = CAPTION_HEIGHT - 6;
    let mut bar = Picture::filled(width, 6 + line_height * lines.len() as u32, CAPTION_BACKGROUND);
    for (i, line) in lines.iter().enumerate() {
        bar.draw_text(8, 4 + line_height * i as u32, line, 2, CAPTION_TEXT);
    }
    bar
}

/// The error image's colour scale: the 8-bit error of a channel, times 5, as grey.
fn error_legend(width: u32) -> Picture {
    let mut legend = Picture::filled(width, 3 * CAPTION_HEIGHT, CAPTION_BACKGROUND);
    legend.draw_text(8, 6, "right column: |method - reference| x 5, per 8-bit sRGB channel", 1, CAPTION_TEXT);
    let (x0, y0, bar_width, bar_height) = (8, 22, width.saturating_sub(16).min(512), 16);
    // The bar spans errors 0..=51: x5 saturates at 255 from an error of 51.
    for x in 0..bar_width {
        let grey = (x * 255 / bar_width.max(1)) as u8;
        for y in y0..y0 + bar_height {
            legend.rgb[(y * width + x0 + x) as usize] = [grey; 3];
        }
    }
    for error in [0u32, 10, 20, 30, 40, 51] {
        let x = x0 + error * bar_width.saturating_sub(1) / 51;
        let label = if error == 51 { "51+".to_string() } else { error.to_string() };
        let at = x.saturating_sub(4 * label.len() as u32).min(width.saturating_sub(8 * label.len() as u32));
        legend.draw_text(at, y0 + bar_height + 4, &label, 1, CAPTION_TEXT);
    }
    legend
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_labelled_sheet_has_a_caption_over_every_row_and_a_legend() {
        let image = Picture::filled(40, 30, [200, 0, 0]);
        let sheet = Picture::labelled_sheet(&[("A".into(), vec![&image, &image]), ("B".into(), vec![&image])]);
        assert_eq!((sheet.width, sheet.height), (80, 2 * (CAPTION_HEIGHT + 30) + 3 * CAPTION_HEIGHT));
        // Four words of 4 characters: one per line in 80 pixels (4 characters a line).
        let wrapped = Picture::labelled_sheet(&[("AAAA BBBB CCCC DDDD".into(), vec![&image, &image])]);
        assert_eq!(wrapped.height, 6 + 4 * (CAPTION_HEIGHT - 6) + 30 + 3 * CAPTION_HEIGHT);
        let row = |y: u32| &sheet.rgb[(y * 80) as usize..((y + 1) * 80) as usize];
        // Text pixels in the first caption, the picture under it, the background
        // beside the shorter second row.
        assert!((0..CAPTION_HEIGHT).any(|y| row(y).contains(&CAPTION_TEXT)));
        assert_eq!(row(CAPTION_HEIGHT)[0], [200, 0, 0]);
        assert_eq!(row(2 * CAPTION_HEIGHT + 30)[79], BACKGROUND);
    }

    #[test]
    fn text_is_clipped_to_the_picture() {
        let mut p = Picture::filled(10, 10, [0; 3]);
        p.draw_text(6, 6, "WW\u{e9}", 3, [255; 3]);
        assert!(p.rgb.contains(&[255; 3]));
    }
}
