//! The light encoder's first layer, row segments of its weights times chunks of its
//! input: the texels of a dense encoder, or a block's wavelet coefficients.

use nbf_format::{Matrix, MatrixData, QuantAxis, QuantParams};

use super::TEXEL_CHUNK;
use crate::error::Error;
use crate::kernel::{Kernel, dot3_f16_rows, dot3_i8_rows};
use crate::limits::MAX_ENCODER_WIDTH;
use crate::model::{dot, unsupported};

/// Adds a dense first layer's output for the `texels` inputs `input(t)` (one per
/// channel) to `out`: made chunk by chunk into `x`, never stored whole.
pub(super) fn add_dense(
    kernel: Kernel,
    weight: &Matrix<'_>,
    texels: usize,
    input: impl Fn(usize) -> [f32; 3],
    x: &mut [&mut [f32]; 3],
    row: &mut [f32],
    out: &mut [f32],
) -> Result<(), Error> {
    for start in (0..texels).step_by(TEXEL_CHUNK) {
        let len = TEXEL_CHUNK.min(texels - start);
        for offset in 0..len {
            for (c, v) in input(start + offset).into_iter().enumerate() {
                *x[c].get_mut(offset).ok_or(unsupported("scratch too small"))? = v;
            }
        }
        let chunk = [&x[0][..len], &x[1][..len], &x[2][..len]];
        add_chunk(kernel, weight, 0..weight.rows, start, chunk, row, out)?;
    }
    Ok(())
}

/// Adds columns `start..` of rows `rows` of `weight` times `chunk` (one slice per
/// channel, of equal length) to `out` (three channels of `MAX_ENCODER_WIDTH`): a chunk
/// of texels, or of a block's wavelet coefficients, of the light encoder's first
/// layer. `row` holds a row segment where the kernel has no fused path for the weights.
pub(super) fn add_chunk(
    kernel: Kernel,
    weight: &Matrix<'_>,
    rows: core::ops::Range<usize>,
    start: usize,
    chunk: [&[f32]; 3],
    row: &mut [f32],
    out: &mut [f32],
) -> Result<(), Error> {
    let len = chunk[0].len();
    let mut add = |o: usize, y: [f32; 3]| -> Result<(), Error> {
        for (c, y) in y.into_iter().enumerate() {
            *out.get_mut(c * MAX_ENCODER_WIDTH + o).ok_or(unsupported("encoder width"))? += y;
        }
        Ok(())
    };
    let mut o = rows.start;
    // Int8 rows (the factored light side's images), four per pass where the kernel
    // fuses them: `scale (sum q x - zero_point sum x)`.
    if let Some(sums) = i8_rows(weight).map(|_| chunk.map(|x| x.iter().sum::<f32>())) {
        while o + 4 <= rows.end {
            let segments = [0, 1, 2, 3].map(|r| i8_row_segment(weight, o + r, start, len));
            let [Some(s0), Some(s1), Some(s2), Some(s3)] = segments else { break };
            let Some(y) = dot3_i8_rows(kernel, [s0.0, s1.0, s2.0, s3.0], chunk) else { break };
            for (r, (y, (_, p))) in y.into_iter().zip([s0, s1, s2, s3]).enumerate() {
                let zero = f32::from(p.zero_point);
                add(o + r, core::array::from_fn(|c| p.scale * (y[c] - zero * sums[c])))?;
            }
            o += 4;
        }
    }
    // Four rows per pass where the kernel fuses f16 weights: each input read once for
    // four rows (at N = 128 the dense encode 1.8x and the wavelet one 1.4x faster
    // than one row at a time).
    while o + 4 <= rows.end {
        let segments = [0, 1, 2, 3].map(|r| f16_row_segment(weight, o + r, start, len));
        let [Some(w0), Some(w1), Some(w2), Some(w3)] = segments else { break };
        let Some(y) = dot3_f16_rows(kernel, [w0, w1, w2, w3], chunk) else { break };
        for (r, y) in y.into_iter().enumerate() {
            add(o + r, y)?;
        }
        o += 4;
    }
    for o in o..rows.end {
        let fused = f16_row_segment(weight, o, start, len).and_then(|w| dot3_f16_rows(kernel, [w], chunk));
        let y = match fused {
            Some([y]) => y,
            None => {
                let w = row.get_mut(..len).ok_or(unsupported("scratch too small"))?;
                row_segment_into(kernel, weight, o, start, w).ok_or(unsupported("encoder weights"))?;
                chunk.map(|x| dot(w, x))
            }
        };
        add(o, y)?;
    }
    Ok(())
}

/// `Matrix::row_segment_into`, f16 rows converted by the kernel's F16C where it
/// has it: the light encoder's first layer reads N^2 x D weights per light.
fn row_segment_into(kernel: Kernel, matrix: &Matrix<'_>, row: usize, start: usize, out: &mut [f32]) -> Option<()> {
    if let Some(values) = f16_row_segment(matrix, row, start, out.len()) {
        crate::kernel::f16_to_f32(kernel, values, out);
        return Some(());
    }
    matrix.row_segment_into(row, start, out)
}

/// Values `start..start + len` of row `row` of an f16 matrix; `None` for another
/// storage or a range outside it.
fn f16_row_segment<'m>(matrix: &Matrix<'m>, row: usize, start: usize, len: usize) -> Option<&'m [half::f16]> {
    let nbf_format::MatrixData::F16(values) = matrix.data else { return None };
    let end = start.checked_add(len).filter(|&end| end <= matrix.cols && row < matrix.rows)?;
    let base = row.checked_mul(matrix.cols)?;
    values.get(base.checked_add(start)?..base.checked_add(end)?)
}

/// The codes of an int8 matrix quantized per row; `None` for another storage.
fn i8_rows<'m>(matrix: &Matrix<'m>) -> Option<nbf_format::Quantized<'m>> {
    match matrix.data {
        MatrixData::I8(q) if q.axis == QuantAxis::Rows => Some(q),
        _ => None,
    }
}

/// Codes `start..start + len` of row `row` of an int8 matrix quantized per row, and
/// the row's scale and zero point; `None` for another storage or a range outside it.
fn i8_row_segment<'m>(matrix: &Matrix<'m>, row: usize, start: usize, len: usize) -> Option<(&'m [i8], QuantParams)> {
    let q = i8_rows(matrix)?;
    let end = start.checked_add(len).filter(|&end| end <= matrix.cols && row < matrix.rows)?;
    let base = row.checked_mul(matrix.cols)?;
    let codes = q.values.get(base.checked_add(start)?..base.checked_add(end)?)?;
    Some((codes, QuantParams { scale: *q.scale.get(row)?, zero_point: *q.zero_point.get(row)? }))
}
