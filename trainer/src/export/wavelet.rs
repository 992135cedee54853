//! A compact light side at large N (format 1.4, FORMAT.md "Wavelet light encoder").
//! `nbf export --light-side support`; a coded model's default where little of its
//! rank fits whole is this, and otherwise [`super::light_basis`].
//! The light encoder's first layer projects the light onto D images of N^2 texels:
//! 820 x 16,384 f16 values, 27 MB, for nbf's coded recipe at N = 128, where a
//! pretrained model may ship 4 MiB. Each row is taken through the tiled Haar
//! transform (orthonormal: the projection is unchanged), and each block of rows (a
//! cluster's images) keeps the coefficients where its rows' energy is largest, the
//! same for all its rows, stored as the other weights are (f16 by default): as many
//! as the budget holds. In f16, half as many coefficients as int8 would keep shade
//! closer to the truth: int8's one scale per row, set by the row's coarse
//! coefficients, leaves its many fine ones coarse steps, which shadows show (8-bit
//! RMSE 7.52 against 8.79 on a training object under ten skies no step uses,
//! `docs/research/n128/selection.sh`). The selection depends on the images alone,
//! not on any light (counting a tenth of the energy below the horizon, where no sun
//! is, did no better there: docs/results/reference-128.md, "A compact light side").

use anyhow::Context as _;
use nbf_format::Dtype;
use nbf_format::writer::{LayerBuf, SupportBuf, TensorBuf};
use nbf_runtime::haar;

/// Bytes one kept coefficient costs: its u16 index once per block, a weight of
/// `weight_bytes` per row.
fn bytes_per_coefficient(blocks: usize, rows: usize, weight_bytes: usize) -> usize {
    2 * blocks + rows * weight_bytes
}

/// The first light encoder layer `layer` (f32 weights over the `n x n` texels)
/// stored on the tiled Haar coefficients of `blocks` blocks of rows as `dtype` (one
/// of [`Dtype::WEIGHTS`]), keeping at most `budget` bytes of weights and indices
/// (int8 scales and bias apart). `None` when the
/// layer is not one this applies to: weights not f32 over N^2 texels, N not a power
/// of two, `blocks` not dividing the rows.
pub fn sparse_first_layer(
    layer: &LayerBuf,
    n: u32,
    blocks: usize,
    budget: usize,
    dtype: Dtype,
) -> anyhow::Result<Option<(LayerBuf, SupportBuf)>> {
    let texels = (n as usize).pow(2);
    let rows = layer.outputs as usize;
    let TensorBuf::F32(weights) = &layer.weight else { return Ok(None) };
    if !n.is_power_of_two() || layer.inputs as usize != texels || blocks == 0 || !rows.is_multiple_of(blocks) {
        return Ok(None);
    }
    anyhow::ensure!(texels <= 1 << 16, "a wavelet light encoder indexes its coefficients in u16: N = {n} is over 256");
    let keep = (budget / bytes_per_coefficient(blocks, rows, dtype.size())).clamp(1, texels);
    let mut coefficients = vec![0.0f32; rows * texels];
    let mut tmp = vec![0.0f32; haar::MAX_TILE_SIDE * haar::MAX_TILE_SIDE];
    for (row, out) in weights.chunks_exact(texels).zip(coefficients.chunks_exact_mut(texels)) {
        haar::forward_map(row, n as usize, out, &mut tmp);
    }
    let per_block = rows / blocks;
    let mut indices = Vec::with_capacity(blocks * keep);
    let mut kept = Vec::with_capacity(rows * keep);
    for block in coefficients.chunks_exact(per_block * texels) {
        let mut energy = vec![0.0f64; texels];
        for row in block.chunks_exact(texels) {
            for (e, &w) in energy.iter_mut().zip(row) {
                *e += f64::from(w) * f64::from(w);
            }
        }
        let mut order: Vec<usize> = (0..texels).collect();
        order.select_nth_unstable_by(keep - 1, |&a, &b| energy[b].total_cmp(&energy[a]));
        let mut support: Vec<usize> = order[..keep].to_vec();
        support.sort_unstable();
        for row in block.chunks_exact(texels) {
            kept.extend(support.iter().map(|&i| row[i]));
        }
        indices.extend(support.iter().map(|&i| i as u16));
    }
    let weight = TensorBuf::weights(dtype, &kept, keep)?;
    let first = LayerBuf { weight, ..layer.clone() };
    let blocks = u32::try_from(blocks).context("too many blocks")?;
    Ok(Some((first, SupportBuf { blocks, indices })))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(n: u32, rows: u32) -> LayerBuf {
        let texels = n * n;
        let weight = (0..rows * texels).map(|i| ((i % texels) as f32 * 0.01 + (i / texels) as f32).sin()).collect();
        LayerBuf {
            inputs: texels,
            outputs: rows,
            activation: nbf_format::Activation::Identity,
            weight: TensorBuf::F32(weight),
            bias: vec![0.0; rows as usize],
        }
    }

    #[test]
    fn the_budget_sets_the_coefficients_kept() {
        let (first, support) = sparse_first_layer(&layer(64, 8), 64, 2, 2_000, Dtype::I8).unwrap().unwrap();
        let keep = 2_000 / bytes_per_coefficient(2, 8, 1);
        assert_eq!(support.per_block() as usize, keep);
        assert_eq!(support.indices.len(), 2 * keep);
        let TensorBuf::I8 { values, .. } = &first.weight else { panic!("int8 weights") };
        assert_eq!(values.len(), 8 * keep);
        assert!(values.len() + 2 * support.indices.len() <= 2_000);
        let (first, support) = sparse_first_layer(&layer(64, 8), 64, 2, 2_000, Dtype::F16).unwrap().unwrap();
        assert_eq!(support.per_block() as usize, 2_000 / bytes_per_coefficient(2, 8, 2));
        assert!(matches!(first.weight, TensorBuf::F16(_)));
        // Each block's support increases, as the format requires.
        for block in support.indices.chunks(support.per_block() as usize) {
            assert!(block.windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn layers_it_does_not_apply_to_are_left_alone() {
        assert!(sparse_first_layer(&layer(6, 4), 6, 1, 1_000, Dtype::F16).unwrap().is_none(), "N not a power of two");
        assert!(sparse_first_layer(&layer(8, 6), 8, 4, 1_000, Dtype::F16).unwrap().is_none(), "4 blocks of 6 rows");
    }
}
