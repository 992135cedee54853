//! The forward pass of a dense layer over a block of columns: weights fetched as f32
//! panels, the kernel, then bias and activation. Used for the DPI network per vertex
//! block; `model/` drives it.

use nbf_format::{Activation, DenseLayer, Matrix, MatrixData};

use crate::kernel::{Epilogue, Kernel, f16_to_f32, gemm};

/// Rows of f16 or i8 weights converted to f32 at a time.
pub(crate) const PANEL_ROWS: usize = 8;

/// `max(x, 0)` that keeps NaN (`f32::max` would turn it into 0, hiding an overflow
/// from the checked output).
#[inline]
fn relu(x: f32) -> f32 {
    if x < 0.0 { 0.0 } else { x }
}

/// The activation, as the format defines it. NaN in, NaN out.
#[inline]
pub fn activate(activation: Activation, x: f32) -> f32 {
    match activation {
        Activation::Identity => x,
        Activation::Relu => relu(x),
        Activation::LeakyRelu(slope) => {
            if x < 0.0 {
                slope * x
            } else {
                x
            }
        }
        Activation::Sigmoid => 1.0 / (1.0 + libm::expf(-x)),
        Activation::Tanh => libm::tanhf(x),
        // ln(1 + e^x) without overflow: x + ln(1 + e^-x) for large x.
        Activation::Softplus => relu(x) + libm::log1pf(libm::expf(-x.abs())),
    }
}

/// `x = activation(x + bias)` over rows of `cols` values; one match, then tight loops.
pub(crate) fn bias_activation(out: &mut [f32], cols: usize, bias: Option<&[f32]>, activation: Activation) {
    for (r, row) in out.chunks_exact_mut(cols).enumerate() {
        let b = bias.and_then(|b| b.get(r)).copied().unwrap_or(0.0);
        match activation {
            Activation::Identity => row.iter_mut().for_each(|x| *x += b),
            Activation::Relu => row.iter_mut().for_each(|x| *x = relu(*x + b)),
            Activation::LeakyRelu(s) => row.iter_mut().for_each(|x| {
                let v = *x + b;
                *x = if v < 0.0 { s * v } else { v };
            }),
            other => row.iter_mut().for_each(|x| *x = activate(other, *x + b)),
        }
    }
}

/// Rows `o0..o0 + rows`, columns `k0..k0 + k` of `m` as f32 with their row stride:
/// borrowed from the blob when stored as f32, converted into `panel` otherwise.
fn weight_panel<'p, 'b: 'p>(
    kernel: Kernel,
    m: &Matrix<'b>,
    o0: usize,
    rows: usize,
    k0: usize,
    k: usize,
    panel: &'p mut [f32],
) -> Option<(&'p [f32], usize)> {
    match m.data {
        MatrixData::F32(values) => Some((values.get(o0.checked_mul(m.cols)?.checked_add(k0)?..)?, m.cols)),
        MatrixData::F16(values) => {
            for r in 0..rows {
                let start = (o0 + r).checked_mul(m.cols)?.checked_add(k0)?;
                f16_to_f32(kernel, values.get(start..start + k)?, panel.get_mut(r * k..(r + 1) * k)?);
            }
            Some((panel, k))
        }
        MatrixData::I8(_) => {
            for r in 0..rows {
                m.row_segment_into(o0 + r, k0, panel.get_mut(r * k..(r + 1) * k)?)?;
            }
            Some((panel, k))
        }
    }
}

/// `out = activation(W[:, k0..k0 + k] a + bias)` for a block of COLS columns; `a` and
/// `out` k-major. `None` when a buffer is too small (never for validated models).
#[allow(clippy::too_many_arguments)]
pub(crate) fn dense<const COLS: usize>(
    kernel: Kernel,
    m: &Matrix<'_>,
    k0: usize,
    k: usize,
    bias: Option<&[f32]>,
    activation: Activation,
    a: &[f32],
    out: &mut [f32],
    panel: &mut [f32],
) -> Option<()> {
    let rows = m.rows;
    // Piecewise-linear activations run inside the kernel, the others after it.
    let (slope, fused) = match activation {
        Activation::Identity => (1.0, true),
        Activation::Relu => (0.0, true),
        Activation::LeakyRelu(slope) => (slope, true),
        _ => (1.0, false),
    };
    let step = if matches!(m.data, MatrixData::F32(_)) { rows } else { PANEL_ROWS };
    let mut o0 = 0;
    while o0 < rows {
        let n = step.min(rows - o0);
        let (w, stride) = weight_panel(kernel, m, o0, n, k0, k, panel)?;
        let panel_bias = match bias {
            Some(b) => Some(b.get(o0..o0 + n)?),
            None => None,
        };
        let epilogue = Epilogue { bias: panel_bias, slope };
        gemm::<COLS>(kernel, w, stride, n, k, a, out.get_mut(o0 * COLS..(o0 + n) * COLS)?, epilogue)?;
        o0 += n;
    }
    if !fused {
        bias_activation(out.get_mut(..rows * COLS)?, COLS, None, activation);
    }
    Some(())
}

/// `layers` one after another on a block of COLS columns, k-major, alternating
/// between `a` (holding the input) and `b`; returns the one holding the last output.
/// `None` when a buffer is too small (never for validated models).
pub(crate) fn dense_chain<'s, 'l: 'x, 'x, const COLS: usize>(
    kernel: Kernel,
    layers: impl IntoIterator<Item = &'x DenseLayer<'l>>,
    a: &'s mut [f32],
    b: &'s mut [f32],
    panel: &mut [f32],
) -> Option<&'s mut [f32]> {
    let (mut current, mut next) = (a, b);
    for layer in layers {
        let k = layer.weight.cols;
        dense::<COLS>(kernel, &layer.weight, 0, k, Some(layer.bias), layer.desc.activation, current, next, panel)?;
        core::mem::swap(&mut current, &mut next);
    }
    Some(current)
}
