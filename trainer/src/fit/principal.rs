//! Principal subspaces: the optimum that a linear autoencoder trained on
//! reconstruction (MSE) converges to (Baldi & Hornik 1989), found directly. Used by
//! stage 1 of `nbf train` when the representation networks are linear, and by the
//! PCA baseline of `nbf eval`. Products and factorizations are faer's, on all
//! threads: the trainer's one library for dense linear algebra outside its networks
//! (burn), which reports a failure as an error rather than NaN.

use faer::{Mat, MatRef, Side};

use crate::fit::metric::sorted_eigen;
use crate::fit::rng::SplitMix;

/// Subspace-iteration steps: enough for the captured energy to settle at k = 64 of
/// 1024 texels (the trailing directions may still rotate among themselves, which
/// changes no projection; Rayleigh-Ritz then orders them).
const ITERATIONS: usize = 60;

/// `X^T X / rows` of the rows of `x` (`[rows, cols]`), accumulated over chunks that
/// `chunk(i)` returns (`None` when there are no more), in f64 between chunks.
pub fn second_moment(
    cols: usize,
    mut chunk: impl FnMut(usize) -> anyhow::Result<Option<Vec<f32>>>,
) -> anyhow::Result<Vec<f32>> {
    let mut sum = vec![0.0f64; cols * cols];
    let mut rows = 0usize;
    let mut i = 0;
    while let Some(values) = chunk(i)? {
        i += 1;
        if values.is_empty() {
            continue;
        }
        rows += values.len() / cols;
        for (s, v) in sum.iter_mut().zip(gram(&values, cols)) {
            *s += f64::from(v);
        }
    }
    anyhow::ensure!(rows > 0, "no rows to fit a subspace to");
    Ok(sum.into_iter().map(|s| (s / rows as f64) as f32).collect())
}

/// The `k` leading eigenvectors of the symmetric `matrix` (`[n, n]`), as the
/// orthonormal columns of `[n, k]` (row-major), by subspace iteration from `seed`
/// (faer's products and QR), then Rayleigh-Ritz (faer's eigendecomposition of
/// the `k x k` projection), so that the columns are in order of their eigenvalues.
/// Each step costs `n^2 k`, where a full eigendecomposition would cost `n^3`, which
/// N = 128 (`n = 16384`) cannot afford (trainer/README.md, "Linear algebra").
pub fn leading_subspace(matrix: &[f32], n: usize, k: usize, seed: u64) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!(matrix.len() == n * n, "the matrix is not {n} x {n}");
    anyhow::ensure!((1..=n).contains(&k), "a subspace of dimension {k} must be 1..={n}");
    anyhow::ensure!(matrix.iter().all(|v| v.is_finite()), "the matrix has a NaN or infinite entry");
    let m = MatRef::from_row_major_slice(matrix, n, n);
    let times_m = |q: &[f32]| row_major(&(m * MatRef::from_row_major_slice(q, n, k)));
    let mut rng = SplitMix::new(seed);
    let start: Vec<f32> = (0..n * k).map(|_| rng.uniform() - 0.5).collect();
    let mut q = orthonormalize(&start, n, k)?;
    for _ in 0..ITERATIONS {
        q = orthonormalize(&times_m(&q), n, k)?;
    }
    let projected = transpose_times(&q, &times_m(&q), n, k, k);
    let small = Mat::<f64>::from_fn(k, k, |i, j| 0.5 * f64::from(projected[i * k + j] + projected[j * k + i]));
    let eig = small
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| anyhow::anyhow!("the subspace's eigendecomposition did not converge ({e:?})"))?;
    let values = eig.S().column_vector();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&i, &j| values[j].total_cmp(&values[i]));
    let (u, q) = (eig.U(), Mat::<f64>::from_fn(n, k, |r, j| f64::from(q[r * k + j])));
    let ritz = &q * u;
    Ok((0..n * k).map(|i| ritz[(i / k, order[i % k])] as f32).collect())
}

/// Columns a streamed fit iterates on beyond the `k` it keeps.
const OVERSAMPLE: usize = 16;
/// Subspace-iteration steps of a streamed fit, each one pass over the rows; then one
/// more for Rayleigh-Ritz. Oversampled by 16 columns, 4 steps capture within 0.1% of
/// the energy the dense iteration's 60 do on a slowly decaying spectrum (unit test
/// below).
pub const STREAMED_STEPS: usize = 4;

/// What a [`RowPass`] calls per chunk: `visit(rows, scale)`, rows `[n, cols]`.
pub type RowVisit<'a> = dyn FnMut(&[f32], f64) -> anyhow::Result<()> + 'a;

/// One pass over the rows of a matrix, chunk by chunk: the matrix whose leading
/// subspace [`streamed_leading_subspace`] finds is `sum scale X^T X` over its chunks.
pub type RowPass<'a> = dyn Fn(&mut RowVisit<'_>) -> anyhow::Result<()> + 'a;

/// The `k` leading eigenvectors of `G = sum scale X^T X` over the chunks `X` that
/// `pass` visits, as the orthonormal columns of `[cols, k]` (row-major, in order of
/// their eigenvalues), by randomized subspace iteration (Halko, Martinsson & Tropp
/// 2011) from `seed` and Rayleigh-Ritz: [`STREAMED_STEPS`] + 1 passes, each
/// `rows x cols x (k + 16)` multiply-adds twice, and no `cols x cols` matrix, which
/// N = 128 cannot afford (16,384^2 per fit) and PCA does not need.
///
/// # Errors
/// A `k` out of range, non-finite rows, or a factorization that fails.
pub fn streamed_leading_subspace(pass: &RowPass<'_>, cols: usize, k: usize, seed: u64) -> anyhow::Result<Vec<f32>> {
    streamed_leading_subspace_about(pass, None, cols, k, seed)
}

/// [`streamed_leading_subspace`] of the rows less `centre` (`[cols]`, their mean for
/// a covariance), without a centred copy of any chunk: `(X - 1 c^T) z` is `X z`
/// less `c . z` on every row, and `(X - 1 c^T)^T y` is `X^T y - c sum(y)`.
///
/// # Errors
/// As [`streamed_leading_subspace`], or a `centre` that is not `cols` long.
pub fn streamed_leading_subspace_about(
    pass: &RowPass<'_>,
    centre: Option<&[f32]>,
    cols: usize,
    k: usize,
    seed: u64,
) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!((1..=cols).contains(&k), "a subspace of dimension {k} must be 1..={cols}");
    anyhow::ensure!(centre.is_none_or(|c| c.len() == cols), "a centre of {cols} values is needed");
    let centre = centre.map(|c| MatRef::from_column_major_slice(c, cols, 1));
    let p = (k + OVERSAMPLE).min(cols);
    let mut rng = SplitMix::new(seed);
    let mut q = Mat::<f64>::from_fn(cols, p, |_, _| f64::from(rng.uniform() - 0.5)).qr().compute_thin_Q();
    let times_g = |q: &Mat<f64>| -> anyhow::Result<Mat<f64>> {
        let z = Mat::<f32>::from_fn(cols, p, |i, j| q[(i, j)] as f32);
        let centre_z = centre.map(|c| c.transpose() * &z);
        let mut sum = Mat::<f64>::zeros(cols, p);
        pass(&mut |rows, scale| {
            anyhow::ensure!(rows.len() % cols == 0, "{} values are not rows of {cols}", rows.len());
            let x = MatRef::from_row_major_slice(rows, rows.len() / cols, cols);
            let mut y = x * &z;
            let back = match (centre, &centre_z) {
                (Some(c), Some(cz)) => {
                    for j in 0..p {
                        y.col_mut(j).iter_mut().for_each(|v| *v -= cz[(0, j)]);
                    }
                    let column_sums = Mat::<f32>::from_fn(1, p, |_, j| y.col(j).iter().sum());
                    x.transpose() * &y - c * column_sums
                }
                _ => x.transpose() * &y,
            };
            for j in 0..p {
                for (s, &b) in sum.col_mut(j).iter_mut().zip(back.col(j).iter()) {
                    *s += scale * f64::from(b);
                }
            }
            Ok(())
        })?;
        anyhow::ensure!(sum.as_ref().is_all_finite(), "a NaN or infinite value in the rows of a streamed fit");
        Ok(sum)
    };
    for _ in 0..STREAMED_STEPS {
        q = times_g(&q)?.qr().compute_thin_Q();
    }
    let y = times_g(&q)?;
    let small = q.transpose() * &y;
    let small = Mat::<f64>::from_fn(p, p, |i, j| 0.5 * (small[(i, j)] + small[(j, i)]));
    let (u, _) = sorted_eigen(&small, "the streamed subspace's projection")?;
    let v = &q * u.subcols(0, k);
    Ok((0..cols * k).map(|i| v[(i / k, i % k)] as f32).collect())
}

/// Orthonormal columns spanning what the `k` columns of `q` (`[rows, k]`, row-major)
/// span: the thin Q of faer's Householder QR, which is orthonormal even where the
/// columns are dependent (a matrix of rank below k), in f64.
pub fn orthonormalize(q: &[f32], rows: usize, k: usize) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!(q.len() == rows * k && k <= rows, "{} values are not {rows} x {k}, k <= rows", q.len());
    anyhow::ensure!(q.iter().all(|v| v.is_finite()), "a NaN or infinite value to orthonormalize");
    let thin = Mat::<f64>::from_fn(rows, k, |r, j| f64::from(q[r * k + j])).qr().compute_thin_Q();
    Ok((0..rows * k).map(|i| thin[(i / k, i % k)] as f32).collect())
}

/// `X^T X` of the rows of `x` (`[rows, cols]`, row-major), on all threads.
pub fn gram(x: &[f32], cols: usize) -> Vec<f32> {
    let x = MatRef::from_row_major_slice(x, x.len() / cols.max(1), cols);
    row_major(&(x.transpose() * x))
}

/// `a b^T` for `a` `[n, t]` and `b` `[k, t]` (row-major): `[n, k]`, on all threads.
pub fn times_transpose(a: &[f32], b: &[f32], t: usize) -> Vec<f32> {
    let t1 = t.max(1);
    let (a, b) = (MatRef::from_row_major_slice(a, a.len() / t1, t), MatRef::from_row_major_slice(b, b.len() / t1, t));
    row_major(&(a * b.transpose()))
}

/// A matrix's values, row by row.
fn row_major(m: &Mat<f32>) -> Vec<f32> {
    (0..m.nrows()).flat_map(|r| (0..m.ncols()).map(move |c| m[(r, c)])).collect()
}

/// `a^T b` for `a` `[n, p]` and `b` `[n, q]` (row-major): `[p, q]`, in f64.
pub fn transpose_times(a: &[f32], b: &[f32], n: usize, p: usize, q: usize) -> Vec<f32> {
    let a = Mat::<f64>::from_fn(n, p, |r, c| f64::from(a[r * p + c]));
    let b = Mat::<f64>::from_fn(n, q, |r, c| f64::from(b[r * q + c]));
    let product = a.transpose() * &b;
    (0..p * q).map(|i| product[(i / q, i % q)] as f32).collect()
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

    #[test]
    fn the_streamed_subspace_captures_what_the_dense_one_does() {
        // Rows with a decaying spectrum (variance 1/j^2 along direction j of 200) in
        // R^256, visited in chunks: 12 directions streamed hold the energy the dense
        // iteration's 12 do.
        let (n, rows, k) = (256, 1500, 12);
        let mut rng = SplitMix::new(9);
        let dirs: Vec<Vec<f32>> = (0..200).map(|_| (0..n).map(|_| rng.uniform() - 0.5).collect()).collect();
        let x: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let a: Vec<f32> = (0..200).map(|j| (rng.uniform() - 0.5) / (j + 1) as f32).collect();
                (0..n).map(|t| (0..200).map(|j| a[j] * dirs[j][t]).sum::<f32>()).collect::<Vec<_>>()
            })
            .collect();
        let m = second_moment(n, |i| Ok((i == 0).then(|| x.clone()))).unwrap();
        let captured = |q: &[f32]| -> f64 {
            let mq = transpose_times(&m, q, n, n, k);
            (0..k).map(|j| (0..n).map(|t| f64::from(q[t * k + j]) * f64::from(mq[t * k + j])).sum::<f64>()).sum()
        };
        let scale = 1.0 / rows as f64;
        let pass = |visit: &mut RowVisit<'_>| x.chunks(300 * n).try_for_each(|c| visit(c, scale));
        let streamed = streamed_leading_subspace(&pass, n, k, 5).unwrap();
        let dense = leading_subspace(&m, n, k, 5).unwrap();
        let gram = transpose_times(&streamed, &streamed, n, k, k);
        for i in 0..k {
            for j in 0..k {
                assert!((gram[i * k + j] - f32::from(u8::from(i == j))).abs() < 1e-4, "not orthonormal at {i}, {j}");
            }
        }
        let (s, d) = (captured(&streamed), captured(&dense));
        assert!(s > 0.999 * d, "streamed captures {s}, dense {d}");
    }
}
