//! The light-weighted principal basis: the rank-k linear code of transfer images that
//! minimizes the expected squared error of what ships, `y = w . T` for the lights `w`
//! of the training set, rather than the texel error `|T - T_hat|^2` that PCA
//! minimizes.
//!
//! With `C` the (area-weighted) covariance of the transfer images and `M = E[w w^T]`
//! the second moment of the training lights, `E[(w . (T - T_hat))^2]` is
//! `|R (T - T_hat)|^2` averaged, `R = M^(1/2)`. Its rank-k optimum (reduced-rank
//! regression) is PCA in that metric: with `V` the top-k eigenvectors of `R C R`,
//! a vertex stores `c = V^T R (T - mean)` and a light projects onto `R^-1 V`:
//! `y ~ w . mean + (V^T R^-1 w) . c` (what it gains over plain PCA on held-out
//! training objects and maps: trainer/README.md).

use faer::{Mat, MatRef};

use crate::fit::metric::{DENSE_TEXELS, LightMetric, sorted_eigen};
use crate::fit::rng::{SplitMix, mix};

/// A linear code of transfer images: `T ~ mean + sum_j c_j decoder_j`, `c_j =
/// encoder_j . (T - mean)`, the directions ordered by the variance of `c_j`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearBasis {
    /// N^2 texels.
    pub mean: Vec<f32>,
    /// `[k, N^2]`: row j makes coefficient j.
    pub encoder: Vec<f32>,
    /// `[k, N^2]`: row j is what coefficient j stands for, and what a light projects onto.
    pub decoder: Vec<f32>,
    /// Variance of each coefficient over the fitting images (weighted), decreasing.
    pub variances: Vec<f64>,
    /// Texels.
    pub texels: usize,
}

/// Weighted first and second moments of rows, accumulated in f64.
#[derive(Debug, Clone)]
pub struct Moments {
    texels: usize,
    weight: f64,
    sum: Vec<f64>,
    /// `sum_v a_v T_v T_v^T`, row-major.
    outer: Vec<f64>,
}

impl Moments {
    /// Nothing accumulated yet.
    pub fn new(texels: usize) -> Self {
        Self { texels, weight: 0.0, sum: vec![0.0; texels], outer: vec![0.0; texels * texels] }
    }

    /// Adds rows `[rows, texels]` with weights `[rows]`.
    pub fn add(&mut self, rows: &[f32], weights: &[f32]) {
        let t = self.texels;
        // Rows scaled by sqrt(weight), then X^T X in blocks on all threads.
        let scaled: Vec<f32> = rows
            .chunks_exact(t)
            .zip(weights)
            .flat_map(|(r, &a)| {
                let s = a.max(0.0).sqrt();
                r.iter().map(move |v| v * s)
            })
            .collect();
        for (r, &a) in rows.chunks_exact(t).zip(weights) {
            self.weight += f64::from(a);
            for (s, &v) in self.sum.iter_mut().zip(r) {
                *s += f64::from(a) * f64::from(v);
            }
        }
        let gram = crate::fit::principal::gram(&scaled, t);
        for (o, g) in self.outer.iter_mut().zip(gram) {
            *o += f64::from(g);
        }
    }

    /// Total weight so far.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Weighted mean and covariance (`[texels, texels]`).
    pub fn mean_and_covariance(&self) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
        anyhow::ensure!(self.weight > 0.0, "no rows to fit a basis to");
        let t = self.texels;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / self.weight).collect();
        let cov = (0..t * t).map(|i| self.outer[i] / self.weight - mean[i / t] * mean[i % t]).collect();
        Ok((mean, cov))
    }
}

/// Subspace-iteration steps of a streamed fit, each a pass over the rows (then one
/// more for Rayleigh-Ritz).
const POWER_STEPS: usize = 3;
/// Columns a streamed fit iterates on beyond the `k` it keeps.
const OVERSAMPLE: usize = 16;

/// What a pass calls per chunk: `visit(rows, weights, clusters)` with rows
/// `[n, N^2]`, their weights `[n]` and clusters `[n]`.
pub type Visit<'a> = dyn FnMut(&[f32], &[f32], &[u32]) -> anyhow::Result<()> + 'a;

/// One pass over weighted rows, chunk by chunk, calling its [`Visit`] on each.
pub type Pass<'a> = dyn Fn(&mut Visit<'_>) -> anyhow::Result<()> + 'a;

/// Passes over the rows that [`fit_bases`] makes at `texels`.
pub fn passes(texels: usize) -> usize {
    if texels <= DENSE_TEXELS { 1 } else { 2 + POWER_STEPS }
}

/// The top-`k` light-weighted principal basis of each of `clusters` clusters of the
/// rows that `pass` visits (weighted by their weights), under the light `metric` plus
/// `ridge` (relative to its mean diagonal: directions no training light covers still
/// count a little). `None` for a cluster of no weight. Dense up to
/// [`DENSE_TEXELS`]; above, streamed: no `N^2 x N^2` matrix is ever formed.
///
/// # Errors
/// A `k` out of range, non-finite rows, or a factorization that fails.
pub fn fit_bases(
    pass: &Pass<'_>,
    clusters: usize,
    metric: &LightMetric,
    k: usize,
    ridge: f64,
    seed: u64,
) -> anyhow::Result<Vec<Option<LinearBasis>>> {
    anyhow::ensure!(clusters > 0, "a fit of no clusters");
    if metric.texels <= DENSE_TEXELS {
        dense(pass, clusters, metric, k, ridge)
    } else {
        streamed(pass, clusters, metric, k, ridge, seed)
    }
}

fn dense(
    pass: &Pass<'_>,
    clusters: usize,
    metric: &LightMetric,
    k: usize,
    ridge: f64,
) -> anyhow::Result<Vec<Option<LinearBasis>>> {
    let t = metric.texels;
    let mut moments = vec![Moments::new(t); clusters];
    pass(&mut |rows, weights, of| {
        for (c, m) in moments.iter_mut().enumerate() {
            let (own, w) = members(rows, weights, of, c as u32, t, None);
            if !w.is_empty() {
                m.add(&own, &w);
            }
        }
        Ok(())
    })?;
    moments
        .iter()
        .map(|m| {
            if m.weight() <= 0.0 {
                return Ok(None);
            }
            let (mean, covariance) = m.mean_and_covariance()?;
            light_weighted(&mean, &covariance, metric, k, ridge).map(Some)
        })
        .collect()
}

/// The rows of cluster `c` (minus `mean`, if given) and their weights.
fn members(rows: &[f32], weights: &[f32], of: &[u32], c: u32, t: usize, mean: Option<&[f32]>) -> (Vec<f32>, Vec<f32>) {
    let (mut own, mut w) = (Vec::new(), Vec::new());
    for ((row, &a), _) in rows.chunks_exact(t).zip(weights).zip(of).filter(|(_, o)| **o == c) {
        match mean {
            Some(m) => own.extend(row.iter().zip(m).map(|(v, m)| v - m)),
            None => own.extend_from_slice(row),
        }
        w.push(a);
    }
    (own, w)
}

/// Randomized subspace iteration (Halko, Martinsson & Tropp 2011) on `A = R C R`,
/// `R = (M + lift I)^(1/2)`, for every cluster at once: each step is one pass, in
/// which a chunk's centred rows `X` of a cluster add `X^T (a * X Z)` for `Z = R Q`;
/// then Rayleigh-Ritz on the last block. A pass costs `rows x N^2 x (k + 16)`
/// multiply-adds; the metric's products `N^2 x rank x (k + 16)`.
fn streamed(
    pass: &Pass<'_>,
    clusters: usize,
    metric: &LightMetric,
    k: usize,
    ridge: f64,
    seed: u64,
) -> anyhow::Result<Vec<Option<LinearBasis>>> {
    let t = metric.texels;
    anyhow::ensure!((1..=t).contains(&k), "a basis of {k} directions must have 1..={t}");
    let p = (k + OVERSAMPLE).min(t);
    let lift = metric.lift(ridge);
    let (means, total) = means_of(pass, clusters, t)?;
    let mut q: Vec<Mat<f64>> = (0..clusters)
        .map(|c| {
            let mut rng = SplitMix::new(mix(seed ^ (0x5b_0000 + c as u64)));
            Mat::<f64>::from_fn(t, p, |_, _| f64::from(rng.uniform() - 0.5)).qr().compute_thin_Q()
        })
        .collect();
    let root = |x: MatRef<'_, f64>| metric.apply(x, lift, f64::sqrt);
    let times_a = |q: &[Mat<f64>]| times_root_c_root(pass, q, &root, &means, &total);
    for _ in 0..POWER_STEPS {
        q = times_a(&q)?.into_iter().map(|y| y.qr().compute_thin_Q()).collect();
    }
    let last = times_a(&q)?;
    (0..clusters)
        .map(|c| {
            if total[c] <= 0.0 {
                return Ok(None);
            }
            // Rayleigh-Ritz: the eigenvectors of Q^T A Q, lifted by Q.
            let small = q[c].transpose() * &last[c];
            let small = Mat::<f64>::from_fn(p, p, |i, j| 0.5 * (small[(i, j)] + small[(j, i)]));
            let (u, values) = sorted_eigen(&small, "the streamed subspace's projection")?;
            let v = &q[c] * u.subcols(0, k);
            Ok(Some(from_metric_directions(means[c].clone(), v.as_ref(), &values[..k], metric, lift)))
        })
        .collect()
}

/// Each cluster's weighted mean row and total weight: one pass.
fn means_of(pass: &Pass<'_>, clusters: usize, t: usize) -> anyhow::Result<(Vec<Vec<f32>>, Vec<f64>)> {
    let (mut sums, mut total) = (vec![vec![0.0f64; t]; clusters], vec![0.0f64; clusters]);
    pass(&mut |rows, weights, of| {
        for ((row, &a), &c) in rows.chunks_exact(t).zip(weights).zip(of) {
            let c = c as usize;
            anyhow::ensure!(c < clusters, "a row of cluster {c} of {clusters}");
            total[c] += f64::from(a);
            for (s, &v) in sums[c].iter_mut().zip(row) {
                *s += f64::from(a) * f64::from(v);
            }
        }
        Ok(())
    })?;
    let means = sums
        .iter()
        .zip(&total)
        .map(|(s, &w)| s.iter().map(|&v| (v / w.max(f64::MIN_POSITIVE)) as f32).collect())
        .collect();
    Ok((means, total))
}

/// `R C R Q` for every cluster's block `Q` (`[texels, p]`), `C` its rows' weighted
/// covariance about `means`: one pass over the rows.
fn times_root_c_root(
    pass: &Pass<'_>,
    q: &[Mat<f64>],
    root: &dyn Fn(MatRef<'_, f64>) -> Mat<f64>,
    means: &[Vec<f32>],
    total: &[f64],
) -> anyhow::Result<Vec<Mat<f64>>> {
    let (t, p) = (q[0].nrows(), q[0].ncols());
    let z: Vec<Mat<f32>> =
        q.iter().map(|q| root(q.as_ref())).map(|z| Mat::from_fn(t, p, |i, j| z[(i, j)] as f32)).collect();
    let mut products: Vec<Mat<f64>> = vec![Mat::zeros(t, p); q.len()];
    pass(&mut |rows, weights, of| {
        for (c, sum) in products.iter_mut().enumerate() {
            let (own, w) = members(rows, weights, of, c as u32, t, Some(&means[c]));
            if w.is_empty() {
                continue;
            }
            let x = MatRef::from_row_major_slice(&own, w.len(), t);
            let mut projected = x * &z[c];
            for (r, &a) in w.iter().enumerate() {
                projected.row_mut(r).iter_mut().for_each(|v| *v *= a.max(0.0));
            }
            let back = x.transpose() * projected;
            for j in 0..p {
                for (s, &b) in sum.col_mut(j).iter_mut().zip(back.col(j).iter()) {
                    *s += f64::from(b);
                }
            }
        }
        Ok(())
    })?;
    products
        .iter()
        .enumerate()
        .map(|(c, sum)| {
            let y = root((sum * faer::Scale(1.0 / total[c].max(f64::MIN_POSITIVE))).as_ref());
            anyhow::ensure!(y.as_ref().is_all_finite(), "cluster {c}: a NaN or infinite value in the streamed fit");
            Ok(y)
        })
        .collect()
}

/// The basis whose directions are the columns of `v` (orthonormal, `[texels, k]`) in
/// the metric `M + lift I`: a vertex's coefficient is `v^T R (T - mean)`, what a light
/// projects onto `R^-1 v`.
fn from_metric_directions(
    mean: Vec<f32>,
    v: MatRef<'_, f64>,
    variances: &[f64],
    metric: &LightMetric,
    lift: f64,
) -> LinearBasis {
    let rows = |m: Mat<f64>| -> Vec<f32> {
        (0..m.ncols()).flat_map(|j| m.col(j).iter().map(|&x| x as f32).collect::<Vec<_>>()).collect()
    };
    LinearBasis {
        texels: mean.len(),
        mean,
        encoder: rows(metric.apply(v, lift, f64::sqrt)),
        decoder: rows(metric.apply(v, lift, |x| 1.0 / x.sqrt())),
        variances: variances.iter().map(|&x| x.max(0.0)).collect(),
    }
}

/// The top-`k` light-weighted principal basis of transfer images with `mean` and
/// covariance `covariance` (`[texels, texels]`), under the light `metric` plus
/// `ridge`, by two dense eigendecompositions: for N <= 64.
///
/// # Errors
/// Sizes that disagree, a `k` out of range, or an eigendecomposition that fails.
pub fn light_weighted(
    mean: &[f64],
    covariance: &[f64],
    metric: &LightMetric,
    k: usize,
    ridge: f64,
) -> anyhow::Result<LinearBasis> {
    let t = mean.len();
    anyhow::ensure!(covariance.len() == t * t && metric.texels == t, "moments of different sizes");
    anyhow::ensure!((1..=t).contains(&k), "a basis of {k} directions must have 1..={t}");
    let lift = metric.lift(ridge);
    let root = metric.dense(lift, f64::sqrt);
    let c = MatRef::from_row_major_slice(covariance, t, t);
    let a = &root * c * &root;
    let (u, values) =
        sorted_eigen(&Mat::from_fn(t, t, |i, j| 0.5 * (a[(i, j)] + a[(j, i)])), "the covariance in the light metric")?;
    let mean = mean.iter().map(|&x| x as f32).collect();
    Ok(from_metric_directions(mean, u.subcols(0, k), &values[..k], metric, lift))
}

impl LinearBasis {
    /// Directions held.
    pub fn k(&self) -> usize {
        self.variances.len()
    }

    /// Coefficients `[rows, k]` of images `[rows, texels]`.
    pub fn encode(&self, images: &[f32]) -> Vec<f32> {
        let t = self.texels;
        let centered: Vec<f32> =
            images.chunks_exact(t).flat_map(|r| r.iter().zip(&self.mean).map(|(v, m)| v - m)).collect();
        crate::fit::principal::times_transpose(&centered, &self.encoder, t)
    }

    /// Keeps only the directions `keep` (in that order).
    pub fn select(&self, keep: &[usize]) -> Self {
        let t = self.texels;
        let rows = |m: &[f32]| keep.iter().flat_map(|&j| m[j * t..(j + 1) * t].iter().copied()).collect();
        Self {
            mean: self.mean.clone(),
            encoder: rows(&self.encoder),
            decoder: rows(&self.decoder),
            variances: keep.iter().map(|&j| self.variances[j]).collect(),
            texels: t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    /// With a white light metric the light-weighted basis is plain PCA: encoder and
    /// decoder are the same orthonormal directions, and k = rank reconstructs exactly.
    #[test]
    fn under_white_light_it_is_pca_and_exact_at_full_rank() {
        let (t, rows) = (12, 400);
        let mut rng = SplitMix::new(8);
        let dirs: Vec<Vec<f32>> = (0..3).map(|_| (0..t).map(|_| rng.uniform() - 0.5).collect()).collect();
        let x: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let a: Vec<f32> = (0..3).map(|_| rng.uniform() * 2.0 - 1.0).collect();
                (0..t).map(|i| 0.3 + (0..3).map(|j| a[j] * dirs[j][i]).sum::<f32>()).collect::<Vec<_>>()
            })
            .collect();
        let mut m = Moments::new(t);
        m.add(&x, &vec![1.0; rows]);
        let (mean, cov) = m.mean_and_covariance().unwrap();
        let identity: Vec<f32> = (0..t * t).map(|i| f32::from(u8::from(i / t == i % t))).collect();
        let basis = light_weighted(&mean, &cov, &LightMetric::from_moment(&identity, t).unwrap(), 3, 0.0).unwrap();
        for (e, d) in basis.encoder.iter().zip(&basis.decoder) {
            assert!((e - d).abs() < 1e-4, "encoder and decoder differ under a white metric");
        }
        let c = basis.encode(&x);
        for (r, row) in x.chunks_exact(t).enumerate() {
            for (i, &truth) in row.iter().enumerate() {
                let rec = basis.mean[i] + (0..3).map(|j| c[r * 3 + j] * basis.decoder[j * t + i]).sum::<f32>();
                assert!((rec - truth).abs() < 1e-3, "row {r} texel {i}: {rec} vs {truth}");
            }
        }
    }

    /// Under lights that only ever see texel 0, one direction captures y exactly even
    /// when the images vary most elsewhere (where plain PCA would look).
    #[test]
    fn it_spends_its_directions_where_the_lights_are() {
        let (t, rows) = (6, 300);
        let mut rng = SplitMix::new(2);
        let x: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let mut r: Vec<f32> = (0..t).map(|_| 10.0 * rng.uniform()).collect();
                r[0] = rng.uniform();
                r
            })
            .collect();
        let mut images = Moments::new(t);
        images.add(&x, &vec![1.0; rows]);
        let (mean, cov) = images.mean_and_covariance().unwrap();
        let mut light = vec![0.0f32; t * t];
        light[0] = 1.0;
        let basis = light_weighted(&mean, &cov, &LightMetric::from_moment(&light, t).unwrap(), 1, 1e-6).unwrap();
        let c = basis.encode(&x);
        for (r, row) in x.chunks_exact(t).enumerate() {
            // y under the light w = e_0 is T_0.
            let y = basis.mean[0] + c[r] * basis.decoder[0];
            assert!((y - row[0]).abs() < 1e-3, "row {r}: y {y} vs {}", row[0]);
        }
    }

    /// The streamed fit, which never forms an `N^2 x N^2` matrix, finds what the
    /// dense one finds: per cluster, the same captured variances and the same
    /// subspace (the coefficients reconstruct y alike), from rows in chunks.
    #[test]
    fn the_streamed_fit_finds_the_dense_basis_of_every_cluster() {
        let (t, rows, k) = (48usize, 900usize, 4usize);
        let mut rng = SplitMix::new(11);
        let dirs: Vec<Vec<f32>> = (0..6).map(|_| (0..t).map(|_| rng.uniform() - 0.5).collect()).collect();
        let strengths = [4.0f32, 3.0, 2.0, 1.5, 0.3, 0.2];
        let x: Vec<f32> = (0..rows)
            .flat_map(|r| {
                let a: Vec<f32> = (0..6).map(|j| strengths[j] * (rng.uniform() - 0.5)).collect();
                let offset = if r % 3 == 0 { 1.0 } else { 0.2 };
                (0..t)
                    .map(|i| offset + 0.01 * rng.uniform() + (0..6).map(|j| a[j] * dirs[j][i]).sum::<f32>())
                    .collect::<Vec<_>>()
            })
            .collect();
        let weights: Vec<f32> = (0..rows).map(|_| 0.5 + rng.uniform()).collect();
        let of: Vec<u32> = (0..rows).map(|r| u32::from(r % 3 == 0)).collect();
        let lights: Vec<f32> = (0..20 * t).map(|_| rng.uniform()).collect();
        let metric = LightMetric::of_lights(&lights, t).unwrap();
        let pass = |visit: &mut Visit<'_>| -> anyhow::Result<()> {
            for at in (0..rows).step_by(128) {
                let end = (at + 128).min(rows);
                visit(&x[at * t..end * t], &weights[at..end], &of[at..end])?;
            }
            Ok(())
        };
        let dense = dense(&pass, 3, &metric, k, 0.5).unwrap();
        let streamed = streamed(&pass, 3, &metric, k, 0.5, 7).unwrap();
        assert!(dense[2].is_none() && streamed[2].is_none(), "cluster 2 has no rows");
        for c in 0..2 {
            let (a, b) = (dense[c].as_ref().unwrap(), streamed[c].as_ref().unwrap());
            for (u, v) in a.variances.iter().zip(&b.variances) {
                assert!(
                    (u - v).abs() <= 1e-3 * a.variances[0],
                    "cluster {c}: variances {:?} vs {:?}",
                    a.variances,
                    b.variances
                );
            }
            for (u, v) in a.mean.iter().zip(&b.mean) {
                assert!((u - v).abs() < 1e-4);
            }
            // Same subspace: the projector decoder^T encoder of one reproduces the other's.
            let (ea, eb) = (a.encode(&x[..t]), b.encode(&x[..t]));
            let rec = |basis: &LinearBasis, c: &[f32]| -> Vec<f32> {
                (0..t).map(|i| (0..k).map(|j| c[j] * basis.decoder[j * t + i]).sum()).collect()
            };
            for (u, v) in rec(a, &ea).iter().zip(rec(b, &eb)) {
                assert!((u - v).abs() < 2e-3, "cluster {c}: reconstructions {u} vs {v}");
            }
        }
    }
}
