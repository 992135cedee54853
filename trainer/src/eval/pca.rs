//! PCA of transfer images: a learned linear basis, the strongest classic baseline at
//! equal coefficient count. The basis is fitted on training bakes; a vertex stores
//! its k coefficients, and `y = w . mean + sum_k a_k (w . b_k)` for `w_t = Lhat_t dw_t`.

use std::path::PathBuf;

use burn::tensor::Device;

use super::method::{Method, Role, Storage};
use super::{Environment, as_stored_int8, dot_rows, each_rows_chunk, fit_suffix};
use crate::fit::metric::DENSE_TEXELS;
use crate::fit::nets::{rows_tensor, to_vec};
use crate::fit::principal::{RowVisit, leading_subspace, second_moment, streamed_leading_subspace};
use crate::scene::bake::Bake;

/// Rows centred and projected at a time: 128 MiB of f32 at N = 128.
const CHUNK: usize = 2048;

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
    /// Fits the top-`k` principal subspace of `samples` (`[rows, texels]`).
    pub fn fit(samples: &[f32], texels: usize, k: usize, seed: u64) -> anyhow::Result<Self> {
        Self::fit_rows(samples, texels, None, k, seed)
    }

    /// Fits the top-`k` principal subspace of the rows `subset` of `samples` (all of
    /// them for `None`). Dense up to `DENSE_TEXELS` (N = 64); above it streamed over
    /// chunks of centred rows, so that N = 128 forms neither a 16,384^2 covariance nor
    /// a centred copy of the samples.
    pub fn fit_rows(
        samples: &[f32],
        texels: usize,
        subset: Option<&[usize]>,
        k: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let all: Vec<usize>;
        let subset = match subset {
            Some(s) => s,
            None => {
                all = (0..samples.len() / texels).collect();
                &all
            }
        };
        let rows = subset.len();
        anyhow::ensure!((1..=texels).contains(&k), "PCA k = {k} must be 1..={texels} (the texel count)");
        anyhow::ensure!(rows > k, "PCA with k = {k} needs more than {k} sample images");
        let row = |r: usize| &samples[r * texels..(r + 1) * texels];
        let mut mean = vec![0.0f64; texels];
        for &r in subset {
            for (m, &v) in mean.iter_mut().zip(row(r)) {
                *m += f64::from(v);
            }
        }
        let mean: Vec<f32> = mean.iter().map(|m| (m / rows as f64) as f32).collect();
        let centred = |rs: &[usize]| -> Vec<f32> {
            rs.iter().flat_map(|&r| row(r).iter().zip(&mean).map(|(v, m)| v - m)).collect()
        };
        let q = if texels <= DENSE_TEXELS {
            let mut once = Some(centred(subset));
            leading_subspace(&second_moment(texels, |_| Ok(once.take()))?, texels, k, seed)?
        } else {
            let scale = 1.0 / rows as f64;
            let pass = |visit: &mut RowVisit<'_>| subset.chunks(CHUNK).try_for_each(|rs| visit(&centred(rs), scale));
            streamed_leading_subspace(&pass, texels, k, seed)?
        };
        Ok(Self { mean, basis: q, k, texels })
    }

    /// Coefficients `[rows, k]` of images `[rows, texels]`.
    pub fn project(&self, images: &[f32]) -> anyhow::Result<Vec<f32>> {
        let device = Device::flex();
        let basis = rows_tensor(self.basis.clone(), self.k, &device);
        let mut out = Vec::new();
        for chunk in images.chunks(CHUNK * self.texels) {
            let centred: Vec<f32> =
                chunk.chunks_exact(self.texels).flat_map(|r| r.iter().zip(&self.mean).map(|(v, m)| v - m)).collect();
            out.extend(to_vec(rows_tensor(centred, self.texels, &device).matmul(basis.clone()))?);
        }
        Ok(out)
    }

    /// Values beside the coefficients: the mean and the k basis images.
    pub fn shared_values(&self) -> usize {
        self.texels * (self.k + 1)
    }

    /// The basis and mean rounded to f16, as an f16 store of them would hold.
    pub fn round_to_f16(&mut self) {
        for v in self.mean.iter_mut().chain(self.basis.iter_mut()) {
            *v = half::f16::from_f32(*v).to_f32();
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

/// PCA as a baseline: the scene's k coefficients per vertex in a fitted basis, f32, or
/// int8 quantized as nbf quantizes latents (per dimension, `nbf_format::quant`) with
/// the basis in f16.
pub struct PcaBaseline {
    /// The basis.
    pub pca: Pca,
    /// `[V, k]`, dequantized when int8.
    pub coefficients: Vec<f32>,
    /// Where the basis was fitted.
    pub fitted_on: String,
    /// Int8 coefficients and an f16 basis.
    pub int8: bool,
}

impl PcaBaseline {
    /// Fits k directions to `samples` and codes every vertex of `scene` in them.
    pub fn fit(scene: &Bake, samples: &[f32], fitted_on: &str, k: usize, int8: bool) -> anyhow::Result<Self> {
        let progress = crate::io::progress::spinner(&format!("fitting PCA k = {k} on {fitted_on}"));
        let mut pca = Pca::fit(samples, scene.texels(), k, 7)?;
        if int8 {
            pca.round_to_f16();
        }
        let mut coefficients = Vec::new();
        each_rows_chunk(scene, |rows| {
            coefficients.extend(pca.project(rows)?);
            Ok(())
        })?;
        if int8 {
            coefficients = as_stored_int8(&coefficients, k);
        }
        progress.finish_and_clear();
        Ok(Self { pca, coefficients, fitted_on: fitted_on.to_string(), int8 })
    }
}

impl Method for PcaBaseline {
    fn label(&self) -> String {
        let int8 = if self.int8 { " int8" } else { "" };
        format!("PCA k = {}{int8} (fit on {})", self.pca.k, self.fitted_on)
    }

    fn slug(&self) -> String {
        format!("pca{}{}{}", self.pca.k, if self.int8 { "_int8" } else { "" }, fit_suffix(&self.fitted_on))
    }

    fn storage(&self) -> Storage {
        let (k, shared) = (self.pca.k, self.pca.shared_values());
        match self.int8 {
            false => {
                Storage { bytes_per_vertex: (4 * k) as f64, stored_as: format!("{k} x f32"), shared_bytes: 4 * shared }
            }
            true => Storage { bytes_per_vertex: k as f64, stored_as: format!("{k} x int8"), shared_bytes: 2 * shared },
        }
    }

    fn role(&self) -> Role {
        Role::Baseline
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

/// Up to `count` transfer images, evenly spaced over `bakes` (or over the scene when
/// `bakes` is empty), and what they came from.
pub fn samples(scene: &Bake, bakes: &[PathBuf], count: usize) -> anyhow::Result<(Vec<f32>, String)> {
    let opened: Vec<Bake> = bakes.iter().map(|p| Bake::open(p)).collect::<anyhow::Result<_>>()?;
    let sources: Vec<&Bake> = if opened.is_empty() { vec![scene] } else { opened.iter().collect() };
    let label =
        if bakes.is_empty() { super::SCENE_ITSELF.to_string() } else { format!("{} training bakes", bakes.len()) };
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
    }
    Ok((samples, label))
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
