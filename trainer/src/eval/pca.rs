//! PCA of transfer images: a learned linear basis, the strongest classic baseline at
//! equal coefficient count. The basis is fitted on training bakes; a vertex stores
//! its k coefficients, and `y = w . mean + sum_k a_k (w . b_k)` for `w_t = Lhat_t dw_t`.

use std::path::PathBuf;

use faer::MatRef;
use rayon::prelude::*;

use super::budget::{self, BasisPrecision};
use super::environment::Environment;
use super::fit_suffix;
use super::method::{Method, MethodRole, MethodStorage};
use super::rows::{as_stored_int8, dot_rows, each_rows_chunk};
use crate::fit::metric::DENSE_TEXELS;
use crate::fit::principal::{RowVisit, leading_subspace, second_moment, streamed_leading_subspace_about};
use crate::scene::bake::Bake;

/// Rows a streamed fit multiplies at a time: 128 MiB of f32 at N = 128.
const CHUNK: usize = 2048;

/// The mean of the rows of `rows` (`[rows, texels]`), summed in f64 on all threads.
pub fn column_means(rows: &[f32], texels: usize) -> Vec<f32> {
    let count = rows.len() / texels.max(1);
    let sums = rows
        .par_chunks(CHUNK * texels)
        .map(|chunk| {
            let mut sum = vec![0.0f64; texels];
            for row in chunk.chunks_exact(texels) {
                sum.iter_mut().zip(row).for_each(|(s, &v)| *s += f64::from(v));
            }
            sum
        })
        .reduce(
            || vec![0.0f64; texels],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        );
    sums.iter().map(|s| (s / count.max(1) as f64) as f32).collect()
}

/// A mean image and k orthonormal basis images.
pub struct Pca {
    /// N^2 values.
    pub mean: Vec<f32>,
    /// `[texels, k]`, row-major: column `j` is basis image `j`.
    pub basis: Vec<f32>,
    /// k.
    pub k: usize,
    texels: usize,
}

impl Pca {
    /// Fits the top-`k` principal subspace of the rows of `samples` (`[rows, texels]`).
    /// Dense up to `DENSE_TEXELS` (N = 64); above it streamed over chunks of rows
    /// centred on the fly, so that N = 128 forms neither a 16,384^2 covariance nor a
    /// centred copy of the samples.
    pub fn fit(samples: &[f32], texels: usize, k: usize, seed: u64) -> anyhow::Result<Self> {
        let rows = samples.len() / texels.max(1);
        anyhow::ensure!((1..=texels).contains(&k), "PCA k = {k} must be 1..={texels} (the texel count)");
        anyhow::ensure!(rows > k, "PCA with k = {k} needs more than {k} sample images");
        let mean = column_means(samples, texels);
        let q = if texels <= DENSE_TEXELS {
            let centred: Vec<f32> =
                samples.chunks_exact(texels).flat_map(|r| r.iter().zip(&mean).map(|(v, m)| v - m)).collect();
            let mut once = Some(centred);
            leading_subspace(&second_moment(texels, |_| Ok(once.take()))?, texels, k, seed)?
        } else {
            let scale = 1.0 / rows as f64;
            let pass =
                |visit: &mut RowVisit<'_>| samples.chunks(CHUNK * texels).try_for_each(|rows| visit(rows, scale));
            streamed_leading_subspace_about(&pass, Some(&mean), texels, k, seed)?
        };
        Ok(Self { mean, basis: q, k, texels })
    }

    /// A basis of `k` directions at `texels` from its mean and basis, if they are as
    /// long as that.
    pub fn from_parts(mean: Vec<f32>, basis: Vec<f32>, k: usize, texels: usize) -> Option<Self> {
        (k >= 1 && mean.len() == texels && basis.len() == texels * k).then_some(Self { mean, basis, k, texels })
    }

    /// The leading `k` of its directions: what a fit of `k` finds, from one fit of
    /// the largest `k` a run asks for (Rayleigh-Ritz orders them).
    pub fn leading(&self, k: usize) -> Self {
        let k = k.min(self.k);
        let basis = self.basis.chunks_exact(self.k).flat_map(|row| row[..k].iter().copied()).collect();
        Self { mean: self.mean.clone(), basis, k, texels: self.texels }
    }

    /// Coefficients `[rows, k]` of images `[rows, texels]`: `x B - mean B`, one product
    /// with no centred copy.
    pub fn project(&self, images: &[f32]) -> anyhow::Result<Vec<f32>> {
        let rows = images.len() / self.texels;
        let x = MatRef::from_row_major_slice(&images[..rows * self.texels], rows, self.texels);
        let basis = MatRef::from_row_major_slice(&self.basis, self.texels, self.k);
        let mean_on_basis = self.mean_on_basis();
        let product = x * basis;
        Ok((0..rows * self.k).map(|i| product[(i / self.k, i % self.k)] - mean_on_basis[i % self.k]).collect())
    }

    /// `mean B`: what centring takes off every coefficient.
    pub fn mean_on_basis(&self) -> Vec<f32> {
        let mut out = vec![0.0f64; self.k];
        for (&m, row) in self.mean.iter().zip(self.basis.chunks_exact(self.k)) {
            out.iter_mut().zip(row).for_each(|(o, &b)| *o += f64::from(m) * f64::from(b));
        }
        out.into_iter().map(|v| v as f32).collect()
    }

    /// The basis and mean rounded as a store at `precision` holds them: int8 basis
    /// images round to their own scale, `max |b| / 127`.
    pub fn store_as(&mut self, precision: BasisPrecision) {
        let to_f16 = |v: &mut f32| *v = half::f16::from_f32(*v).to_f32();
        match precision {
            BasisPrecision::F32 => {}
            BasisPrecision::F16 => self.mean.iter_mut().chain(self.basis.iter_mut()).for_each(to_f16),
            BasisPrecision::Int8 => {
                self.mean.iter_mut().for_each(to_f16);
                for j in 0..self.k {
                    let column = || self.basis.iter().skip(j).step_by(self.k);
                    let scale = column().fold(0.0f32, |m, v| m.max(v.abs())) / 127.0;
                    if scale > 0.0 {
                        for v in self.basis.iter_mut().skip(j).step_by(self.k) {
                            *v = (*v / scale).round().clamp(-127.0, 127.0) * scale;
                        }
                    }
                }
            }
        }
    }

    /// What a light contributes: `(w . mean, [w . b_j])` for `w_t = Lhat_t dw_t`.
    pub fn light(&self, weights: &[f32]) -> (f32, Vec<f32>) {
        let offset = weights.iter().zip(&self.mean).map(|(w, m)| w * m).sum();
        let mut coefficients = vec![0.0f32; self.k];
        for (w, row) in weights.iter().zip(self.basis.chunks_exact(self.k)) {
            for (c, b) in coefficients.iter_mut().zip(row) {
                *c += w * b;
            }
        }
        (offset, coefficients)
    }
}

/// PCA as a baseline: the scene's k coefficients per vertex in a fitted basis, f32
/// with an f32 basis, or int8 quantized as nbf quantizes latents (per dimension,
/// `nbf_format::quant`) with an f16 or int8 basis.
pub struct PcaBaseline {
    /// The basis.
    pub pca: Pca,
    /// `[V, k]`, dequantized when int8.
    pub coefficients: Vec<f32>,
    /// Where the basis was fitted.
    pub fitted_on: String,
    /// Int8 coefficients.
    pub int8: bool,
    /// How the basis is stored.
    pub basis: BasisPrecision,
}

impl PcaBaseline {
    /// Codes every vertex of `scene` in the basis `pca` (fitted on `fitted_on`), stored
    /// at `basis`: the coefficients are those of the stored basis.
    pub fn new(scene: &Bake, mut pca: Pca, fitted_on: &str, int8: bool, basis: BasisPrecision) -> anyhow::Result<Self> {
        let k = pca.k;
        let progress = crate::io::progress::spinner(&format!("coding the scene in PCA k = {k} of {fitted_on}"));
        pca.store_as(basis);
        let mut coefficients = Vec::new();
        each_rows_chunk(scene, |rows| {
            coefficients.extend(pca.project(rows)?);
            Ok(())
        })?;
        if int8 {
            coefficients = as_stored_int8(&coefficients, k);
        }
        progress.finish_and_clear();
        Ok(Self { pca, coefficients, fitted_on: fitted_on.to_string(), int8, basis })
    }

    /// What `saved` keeps of it: the mean, the basis and the coefficients.
    pub fn saved_arrays(&self) -> [&[f32]; 3] {
        [&self.pca.mean, &self.pca.basis, &self.coefficients]
    }

    /// It again from `saved_arrays` of a fit of `k` directions at `texels`, if they
    /// are as long as that.
    pub fn from_saved(
        arrays: Vec<Vec<f32>>,
        k: usize,
        texels: usize,
        fitted_on: &str,
        (int8, basis): (bool, BasisPrecision),
    ) -> Option<Self> {
        let [mean, basis_images, coefficients]: [Vec<f32>; 3] = arrays.try_into().ok()?;
        let pca = Pca::from_parts(mean, basis_images, k, texels)?;
        (coefficients.len() % k.max(1) == 0).then(|| Self {
            pca,
            coefficients,
            fitted_on: fitted_on.to_string(),
            int8,
            basis,
        })
    }
}

impl Method for PcaBaseline {
    fn label(&self) -> String {
        let int8 = if self.int8 { " int8" } else { "" };
        let over = budget::label_suffix(self.storage().shared_bytes, &self.fitted_on);
        format!("PCA k = {}{int8}{} (fit on {}){over}", self.pca.k, self.basis.label(), self.fitted_on)
    }

    fn slug(&self) -> String {
        let int8 = if self.int8 { "_int8" } else { "" };
        format!("pca{}{int8}{}{}", self.pca.k, self.basis.slug(), fit_suffix(&self.fitted_on))
    }

    fn storage(&self) -> MethodStorage {
        let k = self.pca.k;
        let shared_bytes = self.basis.shared_bytes(k, self.pca.texels);
        let (bytes, stored) = if self.int8 { (k, "int8") } else { (4 * k, "f32") };
        MethodStorage { bytes_per_vertex: bytes as f64, stored_as: format!("{k} x {stored}"), shared_bytes }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Baseline
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        let mut offset = [0.0; 3];
        let light: [Vec<f32>; 3] = std::array::from_fn(|c| {
            let (o, l) = self.pca.light(&env.weights[c]);
            offset[c] = o;
            l
        });
        let scale = nbf_runtime::radiance_scale(albedo, env.energy);
        let k = self.pca.k;
        Ok(dot_rows(&self.coefficients, k, k, &light, offset, scale, vertices))
    }
}

/// What a basis fitted on `bakes` says it was fitted on (the scene when empty).
pub fn fitted_on(bakes: &[PathBuf]) -> String {
    if bakes.is_empty() { super::SCENE_ITSELF.to_string() } else { format!("{} training bakes", bakes.len()) }
}

/// Up to `count` transfer images, evenly spaced over `bakes` (or over the scene when
/// `bakes` is empty).
pub fn samples(scene: &Bake, bakes: &[PathBuf], count: usize) -> anyhow::Result<Vec<f32>> {
    let opened: Vec<Bake> = bakes.iter().map(|p| Bake::open(p)).collect::<anyhow::Result<_>>()?;
    let sources: Vec<&Bake> = if opened.is_empty() { vec![scene] } else { opened.iter().collect() };
    let per = count / sources.len();
    let mut samples = Vec::new();
    for (b, path) in sources.iter().zip(bakes.iter().map(Some).chain(std::iter::repeat(None))) {
        anyhow::ensure!(
            b.texels() == scene.texels(),
            "{}: PCA training bakes must have the scene's resolution",
            path.map_or("the scene".into(), |p| p.display().to_string())
        );
        let t = b.rows()?;
        let rows = t.len();
        for i in 0..per.min(rows) {
            let r = i * rows / per.min(rows);
            t.extend_rows(r..r + 1, &mut samples);
        }
        // The pages read are the bake's, not the samples': at 128 a third of the
        // dragon's 3.4 GB would stay resident beside them.
        b.release(0..rows);
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    #[test]
    fn recovers_a_low_rank_set_exactly() {
        recovers_a_low_rank_set_of(64);
    }

    #[test]
    fn recovers_a_low_rank_set_exactly_when_streamed() {
        recovers_a_low_rank_set_of(DENSE_TEXELS + 512);
    }

    #[test]
    fn an_int8_basis_rounds_each_image_to_its_own_scale() {
        let (texels, k) = (300, 2);
        let mut rng = SplitMix::new(2);
        // Column 1 is a hundred times smaller than column 0: one shared scale would
        // flatten it.
        let basis: Vec<f32> = (0..texels * k).map(|i| (rng.uniform() - 0.5) * [1.0, 0.01][i % k]).collect();
        let mean: Vec<f32> = (0..texels).map(|t| 0.1 + t as f32 * 1e-3).collect();
        let mut pca = Pca::from_parts(mean.clone(), basis.clone(), k, texels).unwrap();
        pca.store_as(BasisPrecision::Int8);
        for j in 0..k {
            let top = (0..texels).map(|t| basis[t * k + j].abs()).fold(0.0, f32::max);
            let step = top / 127.0;
            let mut levels = std::collections::BTreeSet::new();
            for t in 0..texels {
                let (stored, exact) = (pca.basis[t * k + j], basis[t * k + j]);
                assert!((stored - exact).abs() <= step * 0.501, "image {j} texel {t}: {stored} vs {exact}");
                levels.insert((stored / step).round() as i32);
            }
            assert!(levels.len() > 100 && levels.iter().all(|l| l.abs() <= 127), "image {j}: {} levels", levels.len());
        }
        // The mean is f16, not int8.
        assert!(pca.mean.iter().zip(&mean).all(|(a, b)| (a - b).abs() <= b.abs() * 1e-3));
        assert_eq!(BasisPrecision::Int8.shared_bytes(k, texels), 2 * texels + k * (texels + 4));
    }

    fn recovers_a_low_rank_set_of(texels: usize) {
        // Images on a 3-dimensional affine subspace: k = 3 reconstructs them.
        let rows = 200;
        let mut rng = SplitMix::new(5);
        let dirs: Vec<Vec<f32>> = (0..3).map(|_| (0..texels).map(|_| rng.uniform()).collect()).collect();
        let mut samples = Vec::new();
        for _ in 0..rows {
            let a: Vec<f32> = (0..3).map(|_| rng.uniform() * 2.0 - 1.0).collect();
            samples.extend((0..texels).map(|t| 0.5 + (0..3).map(|j| a[j] * dirs[j][t]).sum::<f32>()));
        }
        let pca = Pca::fit(&samples, texels, 3, 1).unwrap();
        let coefficients = pca.project(&samples).unwrap();
        for (r, image) in samples.chunks_exact(texels).enumerate() {
            for (t, &value) in image.iter().enumerate() {
                let rec = pca.mean[t] + (0..3).map(|j| coefficients[r * 3 + j] * pca.basis[t * 3 + j]).sum::<f32>();
                assert!((rec - value).abs() < 1e-3, "row {r} texel {t}: {rec} vs {value}");
            }
        }
    }
}
