//! Portable kernel: plain Rust that LLVM vectorizes over the COLS columns.

/// Rows per tile: 4 rows x COLS accumulators stay in registers at COLS = 16 (SSE2).
const MR: usize = 4;

use super::Epilogue;

pub(super) fn gemm<const COLS: usize>(
    w: &[f32],
    stride: usize,
    rows: usize,
    k: usize,
    a: &[f32],
    out: &mut [f32],
    epilogue: Epilogue<'_>,
) {
    let mut r0 = 0;
    while r0 + MR <= rows {
        tile::<MR, COLS>(w, stride, r0, k, a, out, epilogue);
        r0 += MR;
    }
    while r0 < rows {
        tile::<1, COLS>(w, stride, r0, k, a, out, epilogue);
        r0 += 1;
    }
}

#[inline(always)]
fn tile<const R: usize, const COLS: usize>(
    w: &[f32],
    stride: usize,
    r0: usize,
    k: usize,
    a: &[f32],
    out: &mut [f32],
    epilogue: Epilogue<'_>,
) {
    let mut acc = [[0.0f32; COLS]; R];
    let rows: [&[f32]; R] = core::array::from_fn(|r| w.get((r0 + r) * stride..).unwrap_or(&[]));
    for (kk, column) in a.chunks_exact(COLS).take(k).enumerate() {
        for (acc_row, row) in acc.iter_mut().zip(&rows) {
            let wv = row.get(kk).copied().unwrap_or(0.0);
            for (o, &x) in acc_row.iter_mut().zip(column) {
                *o += wv * x;
            }
        }
    }
    for (r, acc_row) in acc.iter().enumerate() {
        let bias = epilogue.bias.and_then(|b| b.get(r0 + r)).copied().unwrap_or(0.0);
        if let Some(dst) = out.get_mut((r0 + r) * COLS..(r0 + r + 1) * COLS) {
            for (o, &x) in dst.iter_mut().zip(acc_row) {
                let y = x + bias;
                // Keeps NaN, as `activate` does.
                *o = if y < 0.0 { epilogue.slope * y } else { y };
            }
        }
    }
}
