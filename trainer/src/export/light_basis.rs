//! A light side bounded for any light: the light projection `W` (`[D, N^2]`, what
//! the light encoder's first layer does) factored through `r` images, `W ~ A B` with
//! `B` (`[r, N^2]`, orthonormal rows) and `A = W B^T` (`[D, r]`).
//!
//! A vertex of latent `z` shades `z . W x` under a light `x` (the coded recipe's
//! dot-product head), so what it reconstructs of its transfer image is `W^T z`. With
//! `s_k` the typical size of latent `k` (the spread of its codebook, which the model
//! alone sets), the rows of `B` are the right singular vectors of `diag(s) W`: by
//! Eckart and Young the best rank-`r` light side in that metric, whatever the light,
//! its error at most `sigma_{r+1} |x|`. Keeping each block's coefficients where its
//! rows have the most energy (the tiled Haar support of [`super::wavelet`]) drops
//! whatever an unseen light puts elsewhere, a low sun's horizon above all. The factors
//! are two layers of the light encoder (no format change), and the light update
//! multiplies by `r` rows instead of `D`.

use anyhow::ensure;
use faer::Mat;

use crate::fit::metric::sorted_eigen;

/// Squared singular values below this fraction of the largest are taken as zero
/// (f64 noise on the Gram matrix of f32 weights).
const NULL: f64 = 1e-12;

/// `W ~ A B`, both f32 row-major, `B`'s rows by decreasing singular value.
#[derive(Debug, Clone)]
pub struct LightBasis {
    /// `[rank, texels]`: orthonormal rows.
    pub images: Vec<f32>,
    /// `[outputs, rank]`: `W B^T`.
    pub mix: Vec<f32>,
    /// Every nonzero squared singular value of `diag(s) W`, decreasing (more than the
    /// rank kept): the squared error at rank `r` is the sum past `r`.
    pub energy: Vec<f64>,
    /// `N^2`, the columns of `images`.
    pub texels: usize,
    /// `D`, the rows of `mix`.
    pub outputs: usize,
}

impl LightBasis {
    /// Images kept.
    pub fn rank(&self) -> usize {
        self.images.len() / self.texels.max(1)
    }

    /// Images of nonzero singular value: the rank at which nothing is lost.
    pub fn full_rank(&self) -> usize {
        self.energy.len()
    }

    /// What rank `r` loses, as a fraction of `|diag(s) W|^2`: the squared error of
    /// what the vertices reconstruct, for latents of the typical sizes.
    pub fn relative_loss(&self, r: usize) -> f64 {
        let total: f64 = self.energy.iter().sum();
        let lost: f64 = self.energy.iter().skip(r).sum();
        if total > 0.0 { lost / total } else { 0.0 }
    }

    /// The factors truncated to rank `r` (at most [`Self::rank`]): `(B, A)`.
    pub fn truncated(&self, r: usize) -> (Vec<f32>, Vec<f32>) {
        let (rank, r) = (self.rank(), r.min(self.rank()));
        let images = self.images[..r * self.texels].to_vec();
        let mix = self.mix.chunks_exact(rank.max(1)).flat_map(|row| &row[..r]).copied().collect();
        (images, mix)
    }
}

/// The factors of `weight` (`[outputs, texels]`) up to `max_rank` images, for latents
/// whose typical sizes are `scales` (`[outputs]`; 0 for a latent no vertex has).
///
/// # Errors
/// Sizes that disagree, a non-finite value, no latent of nonzero size, or an
/// eigendecomposition that fails.
pub fn factor(weight: &[f32], texels: usize, scales: &[f32], max_rank: usize) -> anyhow::Result<LightBasis> {
    let outputs = scales.len();
    ensure!(
        texels > 0 && outputs > 0 && weight.len() == outputs * texels,
        "a light projection of {} values for {outputs} outputs over {texels} texels",
        weight.len()
    );
    ensure!(weight.iter().chain(scales).all(|v| v.is_finite()), "a NaN or infinite weight or latent size");
    let w = Mat::<f64>::from_fn(outputs, texels, |i, j| f64::from(weight[i * texels + j]));
    let s = Mat::<f64>::from_fn(outputs, texels, |i, j| f64::from(scales[i]) * w[(i, j)]);
    let (u, lambda) = sorted_eigen(&(&s * s.transpose()), "the scaled light projection's Gram matrix")?;
    let top = lambda.first().copied().unwrap_or(0.0);
    let nonzero = lambda.iter().take_while(|&&l| l > top * NULL && l > 0.0).count();
    let rank = nonzero.min(max_rank);
    ensure!(rank > 0, "the light projection is zero for latents of these sizes");
    // B = diag(lambda)^(-1/2) U^T S: the right singular vectors of S = diag(s) W.
    let b = Mat::<f64>::from_fn(rank, outputs, |i, j| u[(j, i)] / lambda[i].sqrt()) * &s;
    let a = &w * b.transpose();
    let images = (0..rank * texels).map(|k| b[(k / texels, k % texels)] as f32).collect();
    let mix = (0..outputs * rank).map(|k| a[(k / rank, k % rank)] as f32).collect();
    Ok(LightBasis { images, mix, energy: lambda[..nonzero].to_vec(), texels, outputs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    fn random(len: usize, rng: &mut SplitMix) -> Vec<f32> {
        (0..len).map(|_| rng.uniform() - 0.5).collect()
    }

    /// `[a, b] x [b, c]`, row-major.
    fn product(x: &[f32], y: &[f32], a: usize, b: usize, c: usize) -> Vec<f32> {
        (0..a * c).map(|i| (0..b).map(|k| x[(i / c) * b + k] * y[k * c + i % c]).sum()).collect()
    }

    /// `|diag(s) (W - A B)|^2 / |diag(s) W|^2` at rank `r`.
    fn loss(basis: &LightBasis, w: &[f32], scales: &[f32], r: usize) -> f64 {
        let (t, d) = (basis.texels, basis.outputs);
        let (b, a) = basis.truncated(r);
        let approx = product(&a, &b, d, r, t);
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (k, (x, y)) in w.iter().zip(&approx).enumerate() {
            let s = f64::from(scales[k / t]);
            err += (s * f64::from(x - y)).powi(2);
            norm += (s * f64::from(*x)).powi(2);
        }
        err / norm
    }

    #[test]
    fn a_projection_of_low_rank_is_recovered_and_each_rank_loses_what_it_says() {
        let mut rng = SplitMix::new(7);
        let (d, t, true_rank) = (6, 48, 3);
        let w = product(&random(d * true_rank, &mut rng), &random(true_rank * t, &mut rng), d, true_rank, t);
        let scales: Vec<f32> = (0..d).map(|k| 0.1 + k as f32).collect();
        let basis = factor(&w, t, &scales, d).unwrap();
        assert_eq!((basis.rank(), basis.full_rank()), (true_rank, true_rank));
        assert!(loss(&basis, &w, &scales, true_rank) < 1e-8);
        for r in 1..true_rank {
            let (measured, said) = (loss(&basis, &w, &scales, r), basis.relative_loss(r));
            assert!((measured - said).abs() < 1e-4 * said, "rank {r}: lost {measured}, said {said}");
            assert!(said > basis.relative_loss(r + 1), "a rank more loses as much");
        }
        // The images are orthonormal.
        let (b, _) = basis.truncated(true_rank);
        for i in 0..true_rank {
            for j in 0..true_rank {
                let dot: f32 = (0..t).map(|k| b[i * t + k] * b[j * t + k]).sum();
                assert!((dot - f32::from(u8::from(i == j))).abs() < 1e-4, "images {i}, {j}: {dot}");
            }
        }
    }

    /// A latent no vertex has costs nothing, however large its row: the images span
    /// what the vertices reconstruct, not the projection.
    #[test]
    fn rows_of_latents_of_size_zero_are_not_kept() {
        let mut rng = SplitMix::new(3);
        let (d, t) = (4, 32);
        let mut w = random(d * t, &mut rng);
        w[3 * t..].iter_mut().for_each(|x| *x *= 1000.0);
        let scales = [1.0, 0.5, 2.0, 0.0];
        let basis = factor(&w, t, &scales, d).unwrap();
        assert_eq!(basis.full_rank(), 3);
        assert!(loss(&basis, &w, &scales, 3) < 1e-8);
        // Truncated below the rank, the largest direction goes first.
        assert_eq!(factor(&w, t, &scales, 1).unwrap().rank(), 1);
    }

    #[test]
    fn bad_sizes_and_values_are_errors() {
        assert!(factor(&[1.0; 10], 4, &[1.0; 2], 2).is_err(), "10 weights for 2 outputs of 4 texels");
        assert!(factor(&[f32::NAN; 8], 4, &[1.0; 2], 2).is_err());
        assert!(factor(&[1.0; 8], 4, &[f32::INFINITY, 1.0], 2).is_err());
        assert!(factor(&[1.0; 8], 4, &[0.0; 2], 2).is_err(), "no latent has a size");
        assert!(factor(&[1.0; 8], 4, &[1.0; 2], 0).is_err(), "rank 0");
    }
}
