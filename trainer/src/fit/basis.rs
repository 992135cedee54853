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

use faer::linalg::solvers::SelfAdjointEigen;
use faer::{Mat, MatRef, Side};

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

    /// Pools `other` into `self` with `other`'s weights scaled by `scale`.
    pub fn merge(&mut self, other: &Moments, scale: f64) {
        self.weight += other.weight * scale;
        for (a, b) in self.sum.iter_mut().zip(&other.sum) {
            *a += b * scale;
        }
        for (a, b) in self.outer.iter_mut().zip(&other.outer) {
            *a += b * scale;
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

    /// `E[x x^T]` (no centring): for lights, where it is the metric.
    pub fn second_moment(&self) -> anyhow::Result<Vec<f64>> {
        anyhow::ensure!(self.weight > 0.0, "no rows to take a second moment of");
        Ok(self.outer.iter().map(|o| o / self.weight).collect())
    }
}

/// The top-`k` light-weighted principal basis of transfer images with `mean` and
/// covariance `covariance`, under lights of second moment `light_moment`. `ridge`
/// (relative to the mean diagonal of `light_moment`) keeps the metric invertible in
/// directions no training light covers, so that they still count a little.
pub fn light_weighted(
    mean: &[f64],
    covariance: &[f64],
    light_moment: &[f64],
    k: usize,
    ridge: f64,
) -> anyhow::Result<LinearBasis> {
    let t = mean.len();
    anyhow::ensure!(covariance.len() == t * t && light_moment.len() == t * t, "moments of different sizes");
    anyhow::ensure!((1..=t).contains(&k), "a basis of {k} directions must have 1..={t}");
    let symmetric = |m: &dyn Fn(usize, usize) -> f64| Mat::<f64>::from_fn(t, t, |i, j| 0.5 * (m(i, j) + m(j, i)));
    let lift = ridge_lift(light_moment, ridge);
    let metric = symmetric(&|i, j| light_moment[i * t + j] + if i == j { lift } else { 0.0 });
    let eig = eigen(&metric, "the light metric")?;
    let (u, values) = (eig.U(), eig.S().column_vector());
    let scaled = |f: &dyn Fn(f64) -> f64| {
        let mut s = u.to_owned();
        for j in 0..t {
            let c = f(values[j].max(lift * 1e-6));
            s.col_mut(j).iter_mut().for_each(|x| *x *= c);
        }
        &s * u.transpose()
    };
    let root = scaled(&f64::sqrt);
    let root_inverse = scaled(&|x| 1.0 / x.sqrt());
    let c = MatRef::from_row_major_slice(covariance, t, t);
    let a = &root * c * &root;
    let eig = eigen(&symmetric(&|i, j| a[(i, j)]), "the covariance in the light metric")?;
    let values = eig.S().column_vector();
    let mut order: Vec<usize> = (0..t).collect();
    order.sort_by(|&i, &j| values[j].total_cmp(&values[i]));
    let mut encoder = Vec::with_capacity(k * t);
    let mut decoder = Vec::with_capacity(k * t);
    let mut variances = Vec::with_capacity(k);
    for &j in order.iter().take(k) {
        let v = eig.U().col(j);
        let e = &root * v;
        let d = &root_inverse * v;
        encoder.extend(e.iter().map(|&x| x as f32));
        decoder.extend(d.iter().map(|&x| x as f32));
        variances.push(values[j].max(0.0));
    }
    Ok(LinearBasis { mean: mean.iter().map(|&x| x as f32).collect(), encoder, decoder, variances, texels: t })
}

/// The eigendecomposition of the symmetric `m` (faer's), or an error naming `what`.
fn eigen(m: &Mat<f64>, what: &str) -> anyhow::Result<SelfAdjointEigen<f64>> {
    anyhow::ensure!(m.as_ref().is_all_finite(), "{what} has a NaN or infinite entry");
    m.self_adjoint_eigen(Side::Lower).map_err(|e| anyhow::anyhow!("the eigendecomposition of {what} failed ({e:?})"))
}

/// What the ridge adds to the light metric's diagonal: `ridge` times its mean diagonal.
/// The fitted metric is `M + ridge_lift I`; coefficients are orthonormal in it.
pub fn ridge_lift(light_moment: &[f64], ridge: f64) -> f64 {
    let t = (light_moment.len() as f64).sqrt() as usize;
    let mean_diagonal = (0..t).map(|i| light_moment[i * t + i]).sum::<f64>() / t.max(1) as f64;
    ridge * mean_diagonal.max(f64::MIN_POSITIVE)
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
        let identity: Vec<f64> = (0..t * t).map(|i| f64::from(u8::from(i / t == i % t))).collect();
        let basis = light_weighted(&mean, &cov, &identity, 3, 0.0).unwrap();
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
        let mut light = vec![0.0f64; t * t];
        light[0] = 1.0;
        let basis = light_weighted(&mean, &cov, &light, 1, 1e-6).unwrap();
        let c = basis.encode(&x);
        for (r, row) in x.chunks_exact(t).enumerate() {
            // y under the light w = e_0 is T_0.
            let y = basis.mean[0] + c[r] * basis.decoder[0];
            assert!((y - row[0]).abs() < 1e-3, "row {r}: y {y} vs {}", row[0]);
        }
    }
}
