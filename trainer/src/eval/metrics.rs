//! The error measures, defined once: every table of the project computes them here.

use crate::eval::render::Picture;

/// RMSE of the 8-bit sRGB values (0..255) over the pixels that see the scene in the
/// reference, all three channels; background pixels are excluded (the paper's measure).
pub fn image_rmse(picture: &Picture, reference: &Picture) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for ((a, b), &covered) in picture.rgb.iter().zip(&reference.rgb).zip(&reference.covered) {
        if covered {
            for c in 0..3 {
                sum += (f64::from(a[c]) - f64::from(b[c])).powi(2);
            }
            count += 3;
        }
    }
    if count == 0 { 0.0 } else { (sum / count as f64).sqrt() }
}

/// PSNR in dB of an 8-bit RMSE: `20 log10(255 / rmse)` (infinite when equal).
pub fn psnr(rmse: f64) -> f64 {
    20.0 * (255.0 / rmse).log10()
}

/// Per-vertex relative RMSE of linear radiance,
/// `sqrt(mean |B - B_ref|^2) / sqrt(mean |B_ref|^2)`, over vertices and channels.
pub fn relative_rmse(radiance: &[[f32; 3]], reference: &[[f32; 3]]) -> f64 {
    let (mut err, mut norm) = (0.0f64, 0.0f64);
    for (b, r) in radiance.iter().zip(reference) {
        for c in 0..3 {
            err += (f64::from(b[c]) - f64::from(r[c])).powi(2);
            norm += f64::from(r[c]).powi(2);
        }
    }
    if norm == 0.0 { err.sqrt() } else { (err / norm).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picture(values: &[u8], covered: &[bool]) -> Picture {
        Picture {
            width: values.len() as u32,
            height: 1,
            rgb: values.iter().map(|&v| [v; 3]).collect(),
            covered: covered.to_vec(),
        }
    }

    #[test]
    fn image_rmse_ignores_the_background() {
        let reference = picture(&[100, 100, 0], &[true, true, false]);
        let other = picture(&[103, 96, 255], &[true, true, false]);
        // (9 + 16) / 2 per channel, the background's 255 not counted.
        assert!((image_rmse(&other, &reference) - 12.5f64.sqrt()).abs() < 1e-12);
        assert!((psnr(12.5f64.sqrt()) - 20.0 * (255.0 / 12.5f64.sqrt()).log10()).abs() < 1e-12);
    }

    #[test]
    fn relative_rmse_is_scale_free() {
        let reference = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let off: Vec<[f32; 3]> = reference.iter().map(|r| r.map(|x| x * 1.1)).collect();
        assert!((relative_rmse(&off, &reference) - 0.1).abs() < 1e-6);
        let scaled_ref: Vec<[f32; 3]> = reference.iter().map(|r| r.map(|x| x * 7.0)).collect();
        let scaled_off: Vec<[f32; 3]> = off.iter().map(|r| r.map(|x| x * 7.0)).collect();
        assert!((relative_rmse(&scaled_off, &scaled_ref) - 0.1).abs() < 1e-6);
    }
}
