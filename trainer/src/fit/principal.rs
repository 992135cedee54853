//! Principal subspaces: the optimum that a linear autoencoder trained on
//! reconstruction (MSE) converges to (Baldi & Hornik 1989), found directly. Used by
//! stage 1 of `nbf train` when the representation networks are linear, and by the
//! PCA baseline of `nbf eval`.

use burn::tensor::{Device, Tensor};

use crate::fit::nets::{rows_tensor, to_vec};
use crate::fit::rng::SplitMix;

/// Subspace-iteration steps: enough for the captured energy to settle at k = 64 of
/// 1024 texels (the trailing directions may still rotate among themselves, which
/// changes no projection).
const ITERATIONS: usize = 60;

/// `X^T X / rows` of the rows of `x` (`[rows, cols]`), accumulated over chunks that
/// `chunk(i)` returns (`None` when there are no more), in f64 between chunks.
pub fn second_moment(
    cols: usize,
    mut chunk: impl FnMut(usize) -> anyhow::Result<Option<Vec<f32>>>,
) -> anyhow::Result<Vec<f32>> {
    let device = Device::flex();
    let mut sum = vec![0.0f64; cols * cols];
    let mut rows = 0usize;
    let mut i = 0;
    while let Some(values) = chunk(i)? {
        i += 1;
        if values.is_empty() {
            continue;
        }
        rows += values.len() / cols;
        let x = rows_tensor(values, cols, &device);
        for (s, v) in sum.iter_mut().zip(to_vec(x.clone().transpose().matmul(x))?) {
            *s += f64::from(v);
        }
    }
    anyhow::ensure!(rows > 0, "no rows to fit a subspace to");
    Ok(sum.into_iter().map(|s| (s / rows as f64) as f32).collect())
}

/// The `k` leading eigenvectors of the symmetric `matrix` (`[n, n]`), as the
/// orthonormal columns of `[n, k]` (row-major), by subspace iteration from `seed`.
pub fn leading_subspace(matrix: &[f32], n: usize, k: usize, seed: u64) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!(matrix.len() == n * n, "the matrix is not {n} x {n}");
    anyhow::ensure!((1..=n).contains(&k), "a subspace of dimension {k} must be 1..={n}");
    let device = Device::flex();
    let m: Tensor<2> = rows_tensor(matrix.to_vec(), n, &device);
    let mut rng = SplitMix::new(seed);
    let mut q: Vec<f32> = (0..n * k).map(|_| rng.uniform() - 0.5).collect();
    orthonormalize(&mut q, n, k);
    for _ in 0..ITERATIONS {
        q = to_vec(m.clone().matmul(rows_tensor(q, k, &device)))?;
        orthonormalize(&mut q, n, k);
    }
    Ok(q)
}

/// Orthonormal columns spanning what the `k` columns of `q` (`[rows, k]`, row-major)
/// span: modified Gram-Schmidt, each column orthogonalized twice ("twice is enough"
/// in f32). A column that is (nearly) dependent on the ones before it, as happens
/// when the matrix has rank below k, is replaced by a fixed pseudo-random direction
/// orthogonal to them, so the result is always orthonormal.
pub fn orthonormalize(q: &mut [f32], rows: usize, k: usize) {
    let column_norm = |q: &[f32], j: usize| (0..rows).map(|r| f64::from(q[r * k + j]).powi(2)).sum::<f64>().sqrt();
    for j in 0..k {
        let mut fallback = SplitMix::new(0x5eed ^ j as u64);
        for attempt in 0..4 {
            let before = column_norm(q, j);
            for _ in 0..2 {
                for i in 0..j {
                    let dot: f64 = (0..rows).map(|r| f64::from(q[r * k + i]) * f64::from(q[r * k + j])).sum();
                    for r in 0..rows {
                        q[r * k + j] -= (dot as f32) * q[r * k + i];
                    }
                }
            }
            let norm = column_norm(q, j);
            if norm > 1e-4 * before && norm > 1e-30 || attempt == 3 {
                for r in 0..rows {
                    q[r * k + j] = (f64::from(q[r * k + j]) / norm.max(1e-30)) as f32;
                }
                break;
            }
            for r in 0..rows {
                q[r * k + j] = fallback.uniform() - 0.5;
            }
        }
    }
}

/// `X^T X` of the rows of `x` (`[rows, cols]`), on all threads.
pub fn gram(x: &[f32], cols: usize) -> Vec<f32> {
    if x.is_empty() {
        return vec![0.0; cols * cols];
    }
    let device = Device::flex();
    let x = rows_tensor(x.to_vec(), cols, &device);
    to_vec(x.clone().transpose().matmul(x)).unwrap_or_else(|_| vec![f32::NAN; cols * cols])
}

/// `a b^T` for `a` `[n, t]` and `b` `[k, t]` (row-major): `[n, k]`, in blocks of rows.
pub fn times_transpose(a: &[f32], b: &[f32], t: usize) -> Vec<f32> {
    let device = Device::flex();
    let k = b.len() / t.max(1);
    let bt = rows_tensor(b.to_vec(), t, &device).transpose();
    let mut out = Vec::with_capacity(a.len() / t.max(1) * k);
    for chunk in a.chunks(4096 * t.max(1)) {
        let y = rows_tensor(chunk.to_vec(), t, &device).matmul(bt.clone());
        out.extend(to_vec(y).unwrap_or_else(|_| vec![f32::NAN; chunk.len() / t.max(1) * k]));
    }
    out
}

/// `a^T b` for `a` `[n, p]` and `b` `[n, q]` (row-major): `[p, q]`.
pub fn transpose_times(a: &[f32], b: &[f32], n: usize, p: usize, q: usize) -> Vec<f32> {
    let mut out = vec![0.0f64; p * q];
    for r in 0..n {
        for i in 0..p {
            let x = f64::from(a[r * p + i]);
            for j in 0..q {
                out[i * q + j] += x * f64::from(b[r * q + j]);
            }
        }
    }
    out.into_iter().map(|v| v as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subspace_wider_than_the_rank_is_still_orthonormal() {
        // Rank 2 in R^8, asked for all 8 directions: a complete orthonormal basis.
        let (n, rows) = (8, 50);
        let mut rng = SplitMix::new(4);
        let x: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let (a, b) = (rng.uniform(), rng.uniform());
                (0..n).map(move |t| a * t as f32 + b).collect::<Vec<_>>()
            })
            .collect();
        let m = second_moment(n, |i| Ok((i == 0).then(|| x.clone()))).unwrap();
        let q = leading_subspace(&m, n, n, 2).unwrap();
        let gram = transpose_times(&q, &q, n, n, n);
        for i in 0..n {
            for j in 0..n {
                assert!((gram[i * n + j] - f32::from(u8::from(i == j))).abs() < 1e-4, "not orthonormal at {i}, {j}");
            }
        }
    }

    #[test]
    fn finds_the_subspace_of_a_low_rank_second_moment() {
        // Rows on a 3-dimensional subspace of R^16: the fitted subspace holds them.
        let (n, rows) = (16, 300);
        let mut rng = SplitMix::new(3);
        let dirs: Vec<Vec<f32>> = (0..3).map(|_| (0..n).map(|_| rng.uniform() - 0.5).collect()).collect();
        let x: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let a: Vec<f32> = (0..3).map(|_| rng.uniform() * 2.0 - 1.0).collect();
                (0..n).map(|t| (0..3).map(|j| a[j] * dirs[j][t]).sum::<f32>()).collect::<Vec<_>>()
            })
            .collect();
        let chunks: Vec<Vec<f32>> = x.chunks(100 * n).map(<[f32]>::to_vec).collect();
        let m = second_moment(n, |i| Ok(chunks.get(i).cloned())).unwrap();
        let q = leading_subspace(&m, n, 3, 1).unwrap();
        let gram = transpose_times(&q, &q, n, 3, 3);
        for i in 0..3 {
            for j in 0..3 {
                assert!((gram[i * 3 + j] - f32::from(u8::from(i == j))).abs() < 1e-4, "orthonormal columns");
            }
        }
        for row in x.chunks_exact(n) {
            let c = transpose_times(row, &q, n, 1, 3);
            let residual: f32 =
                (0..n).map(|t| (row[t] - (0..3).map(|j| c[j] * q[t * 3 + j]).sum::<f32>()).powi(2)).sum();
            assert!(residual < 1e-6, "a row leaves the subspace: residual {residual}");
        }
    }
}
