//! A scene's transfer images as the baselines read them: by chunks, stored as int8,
//! dotted with a light.

use std::time::Instant;

use crate::scene::bake::Bake;

/// The scene's transfer images as f32, 4096 rows at a time: a whole scene in f32 is
/// twice its bake (1.8 GB for the full dragon).
pub(super) fn each_rows_chunk(scene: &Bake, mut f: impl FnMut(&[f32]) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let transfer = scene.rows()?;
    for at in (0..transfer.len()).step_by(4096) {
        let rows = at..(at + 4096).min(transfer.len());
        f(&transfer.rows_f32(rows.clone()))?;
        scene.release(rows);
    }
    Ok(())
}

/// `[rows, k]` values quantized to int8 per column and back, exactly as nbf stores
/// transfer latents (`nbf_format::quant::quantize_cols`).
pub(super) fn as_stored_int8(values: &[f32], k: usize) -> Vec<f32> {
    let (codes, scale, zero_point) = nbf_format::quant::quantize_cols(values, k);
    codes
        .chunks_exact(k)
        .flat_map(|row| {
            row.iter()
                .enumerate()
                .map(|(j, &q)| nbf_format::QuantParams { scale: scale[j], zero_point: zero_point[j] }.dequantize(q))
        })
        .collect()
}

/// `scale_c (offset_c + row[..k] . light_c)` for every row of `coefficients` (rows
/// of `stride` values), and the time per vertex: the shading of the linear baselines.
pub(super) fn dot_rows(
    coefficients: &[f32],
    k: usize,
    stride: usize,
    light: &[Vec<f32>; 3],
    offset: [f32; 3],
    scale: [f32; 3],
    vertices: usize,
) -> (Vec<[f32; 3]>, f64) {
    let start = Instant::now();
    let out: Vec<[f32; 3]> = coefficients
        .chunks_exact(stride)
        .map(|row| {
            std::array::from_fn(|c| {
                scale[c] * (offset[c] + row[..k].iter().zip(&light[c]).map(|(a, b)| a * b).sum::<f32>())
            })
        })
        .collect();
    (out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64)
}
