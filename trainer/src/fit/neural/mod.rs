//! nbf's neural recipe (`Recipe::Neural`, `configs/neural.toml`): the transfer images in a
//! light-weighted basis of K coefficients (`fit::basis`: orthonormal in the metric of the
//! training lights); a vertex stores its first D, int8; a nonlinear decoder predicts
//! all K from them, `c = W [z; act(A z + a)] + b`. The light projects onto what the
//! decoder outputs, so the blob's DPI network is the feature layer `act(A z + a)`
//! alone (format 1.3, the feature head): `y` stays linear in the light, and the
//! network runs once per vertex for the three channels.
//!
//! Units: coefficient k is divided by its spread `S_k` over the fitting rows, so one
//! learning rate suits every parameter; the loss weighs output k by `S_k^2`, which is
//! the light metric. The decoder starts as the identity on the first D coefficients
//! (`W = [I 0]`, `b = 0`): the linear model, which training can only improve on.

pub mod checkpoint;
pub mod decoder;

use anyhow::{Context as _, ensure};
use nbf_format::Activation;

use self::decoder::DecoderData;
use crate::config::Mode;
use crate::fit::basis::{LinearBasis, Visit, fit_bases};
use crate::fit::coded::{CHUNK, FitData};
use crate::fit::metric::LightMetric;
use crate::fit::mlp::{Layer, Mlp};
use crate::fit::principal::times_transpose;

/// The ridge of shared mode's basis: the light metric a billionth of its lift, the
/// plain inner product (at N = 128 `LightMetric::apply` then leaves every direction out).
const PLAIN_RIDGE: f64 = 1e9;

/// The solved half of the recipe: the basis, the spread of its coefficients and the
/// light metric it was fitted in (kept for fine-tuning on a scene).
#[derive(Debug, Clone, PartialEq)]
pub struct NeuralBasis {
    /// K directions, coefficient `k = encoder_k . (T - mean)`.
    pub basis: LinearBasis,
    /// `S_k`: the weighted standard deviation of coefficient k over the fitting rows.
    pub scale: Vec<f32>,
    /// `E[w w^T]` of the training lights.
    pub metric: LightMetric,
}

impl NeuralBasis {
    /// The light-weighted basis of `directions` coefficients of the rows of `data`.
    pub fn fit(data: &FitData<'_>, directions: usize, ridge: f64) -> anyhow::Result<Self> {
        let pass = |visit: &mut Visit<'_>| -> anyhow::Result<()> {
            let mut at = 0;
            while let Some(rows) = (data.rows)(at)? {
                let n = rows.len() / data.texels;
                visit(&rows, &data.areas[at..at + n], &vec![0; n])?;
                at += n;
            }
            Ok(())
        };
        let basis = fit_bases(&pass, 1, data.metric, directions, ridge, 0x6e62)?
            .remove(0)
            .context("no transfer images of any weight to fit a basis to")?;
        Ok(Self::from_basis(basis, data.metric))
    }

    /// Shared mode (Xu et al.): one representation of transfer images and environment
    /// maps (`lights`: the light encoder's inputs of the training channels, `[rows,
    /// N^2]`), the principal basis of both kinds pooled. Three things make it one
    /// representation and not a failure (a relative RMSE of 0.83 at 128 without them):
    /// - a light weighs as much as a transfer image of its energy (an HDR map has
    ///   thousands of times a transfer image's: at equal weight the lights alone chose
    ///   the basis), all of them together as much as every transfer image;
    /// - the basis is orthonormal in the plain inner product, so that its encoder is
    ///   its decoder and a light's latent, the same encoder's output, is the light's
    ///   projection onto the basis functions (in the light metric the encoder is `M`
    ///   times the decoder, and the latent weighs the light by `M` once more);
    /// - it is not centred (its rows and their negatives are pooled): a transfer
    ///   mean outside the light's latent would leave the largest term of the
    ///   radiance, the mean's, to be guessed from the rest.
    ///
    /// With no lights (fine-tuning on a scene, which has no maps to pool with) the
    /// basis of the transfer images alone, plain and uncentred too. The model keeps
    /// the light metric for the least squares of
    /// [`NeuralBasis::shared_light_encoder`] and for fine-tuning.
    pub fn fit_shared(data: &FitData<'_>, lights: &[f32], directions: usize) -> anyhow::Result<Self> {
        let t = data.texels;
        let light_rows = lights.len() / t.max(1);
        let light_weights: Vec<f32> = if light_rows == 0 {
            Vec::new()
        } else {
            let total_area: f64 = data.areas.iter().map(|&a| f64::from(a)).sum();
            let per_light = total_area / light_rows as f64;
            let typical = mean(&energies(&energy_sample(data)?, t));
            energies(lights, t).iter().map(|&e| (per_light * typical / e.max(f64::MIN_POSITIVE)) as f32).collect()
        };
        let visit_both = |visit: &mut Visit<'_>, rows: &[f32], weights: &[f32]| -> anyhow::Result<()> {
            let negated: Vec<f32> = rows.iter().map(|v| -v).collect();
            visit(rows, weights, &vec![0; weights.len()])?;
            visit(&negated, weights, &vec![0; weights.len()])
        };
        let pass = |visit: &mut Visit<'_>| -> anyhow::Result<()> {
            let mut at = 0;
            while let Some(rows) = (data.rows)(at)? {
                let n = rows.len() / t;
                visit_both(visit, &rows, &data.areas[at..at + n])?;
                at += n;
            }
            for (chunk, weights) in lights.chunks(t * CHUNK).zip(light_weights.chunks(CHUNK)) {
                visit_both(visit, chunk, weights)?;
            }
            Ok(())
        };
        // M + lift I with M a billionth of the lift: the plain inner product, scaled.
        let lift = data.metric.lift(PLAIN_RIDGE);
        let mut basis = fit_bases(&pass, 1, data.metric, directions, PLAIN_RIDGE, 0x6e62)?
            .remove(0)
            .context("no transfer images of any weight to fit a basis to")?;
        let root = lift.sqrt() as f32;
        basis.mean.iter_mut().for_each(|m| *m = 0.0);
        basis.encoder.iter_mut().for_each(|w| *w /= root);
        basis.decoder.iter_mut().for_each(|w| *w *= root);
        basis.variances.iter_mut().for_each(|v| *v /= lift);
        Ok(Self::from_basis(basis, data.metric))
    }

    fn from_basis(mut basis: LinearBasis, metric: &LightMetric) -> Self {
        // As a checkpoint stores them (f32), so that a saved basis equals the fitted one.
        basis.variances.iter_mut().for_each(|v| *v = f64::from(*v as f32));
        let scale = basis.variances.iter().map(|&v| (v.sqrt() as f32).max(1e-12)).collect();
        Self { basis, scale, metric: metric.clone() }
    }

    /// Directions K.
    pub fn directions(&self) -> usize {
        self.basis.k()
    }

    /// The decoder's training data for `rows` (`[rows, N^2]`, streamed by `data`): the
    /// coefficients in units of `S`, and the first `d` of them rounded as the blob
    /// stores latents (int8 per dimension over all these rows).
    pub fn decoder_data(&self, data: &FitData<'_>, d: usize) -> anyhow::Result<DecoderData> {
        let k = self.directions();
        let mut targets = Vec::with_capacity(data.areas.len() * k);
        let mut at = 0;
        while let Some(rows) = (data.rows)(at)? {
            at += rows.len() / data.texels;
            let c = self.basis.encode(&rows);
            targets.extend(c.chunks_exact(k).flat_map(|row| row.iter().zip(&self.scale).map(|(x, s)| x / s)));
        }
        ensure!(at == data.areas.len(), "the rows and their areas differ in number");
        let latents: Vec<f32> = targets.chunks_exact(k).flat_map(|row| row[..d].iter().copied()).collect();
        Ok(DecoderData { inputs: int8_rounded(&latents, d), targets, weights: data.areas.to_vec() })
    }

    /// How far the decoder `(features, output)` reconstructs `images` (`[rows, N^2]`)
    /// from their int8 latents: `|T_hat - T| / |T|` over all rows, in the plain inner
    /// product, the one measure both modes share (their losses are in their own
    /// metrics).
    pub fn relative_reconstruction_error(
        &self,
        features: &Mlp,
        output: &Mlp,
        images: &[f32],
        d: usize,
    ) -> anyhow::Result<f64> {
        let (t, k) = (self.basis.texels, self.directions());
        let coefficients = self.basis.encode(images);
        let latents: Vec<f32> =
            coefficients.chunks_exact(k).flat_map(|row| row[..d].iter().zip(&self.scale).map(|(c, s)| c / s)).collect();
        let mut decoded = decoder::decode(features, output, &int8_rounded(&latents, d))?;
        for row in decoded.chunks_exact_mut(k) {
            row.iter_mut().zip(&self.scale).for_each(|(c, s)| *c *= s);
        }
        let decoder_t: Vec<f32> = (0..t * k).map(|i| self.basis.decoder[(i % k) * t + i / k]).collect();
        let back = times_transpose(&decoded, &decoder_t, k);
        let (mut error, mut energy) = (0.0f64, 0.0f64);
        for ((x, b), m) in images.iter().zip(&back).zip(self.basis.mean.iter().cycle()) {
            error += f64::from(x - b - m).powi(2);
            energy += f64::from(*x).powi(2);
        }
        Ok((error / energy.max(f64::MIN_POSITIVE)).sqrt())
    }

    /// The transfer encoder, `N^2 -> D`: the first D coefficients in units of `S`.
    pub fn transfer_encoder(&self, d: usize) -> Mlp {
        let (t, basis) = (self.basis.texels, &self.basis);
        let mut weight = Vec::with_capacity(d * t);
        let mut bias = Vec::with_capacity(d);
        for (row, &s) in basis.encoder.chunks_exact(t).zip(&self.scale).take(d) {
            weight.extend(row.iter().map(|w| w / s));
            bias.push(-row.iter().zip(&basis.mean).map(|(w, m)| w * m).sum::<f32>() / s);
        }
        Mlp { layers: vec![Layer { inputs: t, outputs: d, activation: Activation::Identity, weight, bias }] }
    }

    /// The light encoder of the feature head, `N^2 -> D + H + 1`: the light's weight of
    /// each decoder input (`z`, then the features) and its constant term, from the
    /// decoder's output layer `output` (`D + H -> K`, in units of `S`). The encoder reads
    /// `x_t = N^2 w_t` (FORMAT.md), hence the `1 / N^2`.
    pub fn light_encoder(&self, output: &Mlp, n: u32) -> anyhow::Result<Mlp> {
        let layer = output.layers.first().context("the decoder has no output layer")?;
        let (t, k, inputs) = (self.basis.texels, self.directions(), layer.inputs);
        ensure!(layer.outputs == k && output.layers.len() == 1, "the decoder's output layer does not fit the basis");
        // rows j < inputs: sum_k S_k W[k, j] decoder_k; the last: mean + sum_k S_k b_k decoder_k.
        let mut weighted = vec![0.0f32; (inputs + 1) * k];
        for kk in 0..k {
            let s = self.scale[kk];
            for j in 0..inputs {
                weighted[j * k + kk] = s * layer.weight[kk * inputs + j];
            }
            weighted[inputs * k + kk] = s * layer.bias[kk];
        }
        let decoder_t: Vec<f32> = (0..t * k).map(|i| self.basis.decoder[(i % k) * t + i / k]).collect();
        let mut weight = times_transpose(&weighted, &decoder_t, k);
        for (w, m) in weight[inputs * t..].iter_mut().zip(&self.basis.mean) {
            *w += m;
        }
        let scale = 1.0 / (n as f32 * n as f32);
        weight.iter_mut().for_each(|w| *w *= scale);
        let outputs = inputs + 1;
        Ok(Mlp {
            layers: vec![Layer {
                inputs: t,
                outputs,
                activation: Activation::Identity,
                weight,
                bias: vec![0.0; outputs],
            }],
        })
    }
}

impl NeuralBasis {
    /// The light encoder of shared mode: the light encoded by the one representation
    /// network (the transfer encoder's projection, `E`, D values), then mapped to the
    /// feature head's `D + H + 1` weights by the matrix `G` that best reproduces the
    /// free light encoder `R` of separate mode over the training lights: `G^T = R M E^T
    /// (E M E^T)^-1` (least squares in the light moment `M`). The blob's light
    /// encoder is `G^T E`: a light path of rank D, where separate mode's has D + H + 1.
    pub fn shared_light_encoder(&self, separate: &Mlp, d: usize) -> anyhow::Result<Mlp> {
        use faer::linalg::solvers::Solve as _;
        use faer::{Mat, Side};
        let t = self.basis.texels;
        let free = separate.layers.first().context("the light encoder has no layer")?;
        ensure!(free.inputs == t && separate.layers.len() == 1, "the light encoder is not one linear layer");
        let encoder = self.transfer_encoder(d);
        let f64_matrix =
            |rows: usize, values: &[f32]| Mat::<f64>::from_fn(rows, t, |i, j| f64::from(values[i * t + j]));
        let e = f64_matrix(d, &encoder.layers[0].weight);
        let r = f64_matrix(free.outputs, &free.weight);
        let me = self.metric.apply(e.transpose(), 0.0, |x| x);
        let mut a = &e * &me;
        let b = &r * &me;
        let lift = (0..d).map(|i| a[(i, i)]).sum::<f64>() / d.max(1) as f64 * 1e-9;
        (0..d).for_each(|i| a[(i, i)] += lift);
        let cholesky = a
            .llt(Side::Lower)
            .map_err(|_| anyhow::anyhow!("the light's projection onto the shared encoder is singular"))?;
        // G^T = R M E^T (E M E^T)^-1, the blob's light encoder G^T E; A is symmetric.
        let shared = cholesky.solve(b.transpose()).transpose() * &e;
        let weight: Vec<f32> = (0..free.outputs * t).map(|i| shared[(i / t, i % t)] as f32).collect();
        Ok(Mlp {
            layers: vec![Layer {
                inputs: t,
                outputs: free.outputs,
                activation: Activation::Identity,
                weight,
                bias: vec![0.0; free.outputs],
            }],
        })
    }
}

/// Rows the typical transfer image's energy is taken on: the first rows of chunks
/// spread over the data (at most 8 x 256).
fn energy_sample(data: &FitData<'_>) -> anyhow::Result<Vec<f32>> {
    const CHUNKS: usize = 8;
    const ROWS: usize = 256;
    let rows = data.areas.len();
    let mut sample = Vec::new();
    for i in 0..CHUNKS.min(rows) {
        if let Some(chunk) = (data.rows)(i * rows / CHUNKS)? {
            sample.extend_from_slice(&chunk[..chunk.len().min(ROWS * data.texels)]);
        }
    }
    ensure!(!sample.is_empty(), "no transfer images to pool the lights with");
    Ok(sample)
}

/// `|x|^2` of every row `x` of `rows` (`[rows, texels]`).
fn energies(rows: &[f32], texels: usize) -> Vec<f64> {
    rows.chunks_exact(texels).map(|x| x.iter().map(|&v| f64::from(v) * f64::from(v)).sum()).collect()
}

fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// Values `[rows, cols]` as the blob's int8 latents dequantize them (one scale and zero
/// point per column over all rows, `nbf_format::quant`).
pub fn int8_rounded(values: &[f32], cols: usize) -> Vec<f32> {
    let (codes, scale, zero_point) = nbf_format::quant::quantize_cols(values, cols);
    codes
        .iter()
        .enumerate()
        .map(|(i, &q)| {
            nbf_format::quant::QuantParams { scale: scale[i % cols], zero_point: zero_point[i % cols] }.dequantize(q)
        })
        .collect()
}

/// The light encoder of a model of `mode`: free in separate mode, through the shared
/// encoder in shared mode ([`NeuralBasis::shared_light_encoder`]).
pub fn light_encoder(mode: Mode, basis: &NeuralBasis, output: &Mlp, n: u32, d: usize) -> anyhow::Result<Mlp> {
    let free = basis.light_encoder(output, n)?;
    match mode {
        Mode::Separate => Ok(free),
        Mode::Shared => basis.shared_light_encoder(&free, d),
    }
}

#[cfg(test)]
mod tests {
    use super::decoder::initial_decoder;
    use super::*;
    use crate::config::NeuralRecipe;
    use crate::fit::rng::SplitMix;

    /// At its start the decoder is the linear model, `c_hat = [z, 0...]`, and the light
    /// encoder it makes gives `y = w . (mean + sum_j z_j S_j decoder_j)`.
    #[test]
    fn the_initial_decoder_is_the_linear_model() {
        let (t, k, d) = (16usize, 6usize, 3usize);
        let mut rng = SplitMix::new(3);
        let rows: Vec<f32> = (0..200 * t).map(|_| rng.uniform()).collect();
        let areas = vec![1.0f32; 200];
        let identity: Vec<f32> = (0..t * t).map(|i| f32::from(u8::from(i / t == i % t))).collect();
        let identity = LightMetric::from_moment(&identity, t).unwrap();
        let chunk =
            |at: usize| -> anyhow::Result<Option<Vec<f32>>> { Ok((at < 200).then(|| rows[at * t..200 * t].to_vec())) };
        let data = FitData { rows: &chunk, areas: &areas, metric: &identity, texels: t };
        let fit = NeuralBasis::fit(&data, k, 0.0).unwrap();
        let config = NeuralRecipe { features: 4, ..NeuralRecipe::default() };
        let (features, output) = initial_decoder(d, &config, k, &mut rng);
        let light = fit.light_encoder(&output, 4).unwrap();
        let encoder = fit.transfer_encoder(d);
        let row = &rows[..t];
        let z: Vec<f32> = (0..d)
            .map(|j| {
                let l = &encoder.layers[0];
                l.weight[j * t..(j + 1) * t].iter().zip(row).map(|(w, x)| w * x).sum::<f32>() + l.bias[j]
            })
            .collect();
        // A light that sees texel 5 only: x = N^2 w, so y is the light latent times [z; f; 1].
        let mut x = vec![0.0f32; t];
        x[5] = 16.0;
        let l = &light.layers[0];
        let latent: Vec<f32> =
            (0..l.outputs).map(|o| l.weight[o * t..(o + 1) * t].iter().zip(&x).map(|(a, b)| a * b).sum()).collect();
        let y: f32 = z.iter().zip(&latent).map(|(a, b)| a * b).sum::<f32>() + latent[d + config.features];
        let coefficients = fit.basis.encode(row);
        let want: f32 = fit.basis.mean[5] + (0..d).map(|j| coefficients[j] * fit.basis.decoder[j * t + 5]).sum::<f32>();
        assert!((y - want).abs() < 1e-4, "y {y} vs the linear model's {want}");
        assert_eq!(features.outputs(), 4);
    }

    /// Lights a million times the transfer images' scale, spread over more
    /// directions, do not take shared mode's basis: it holds the transfer images'
    /// four directions whole, beside two of the lights' eight, and it is plain
    /// (encoder = decoder, no mean).
    #[test]
    fn shared_lights_weigh_as_their_energy() {
        let (t, k) = (16usize, 6usize);
        let mut rng = SplitMix::new(9);
        let axis = |i: usize| -> Vec<f32> { (0..t).map(|j| f32::from(u8::from(j == i))).collect() };
        let mix = |rng: &mut SplitMix, axes: std::ops::Range<usize>, scale: f32| -> Vec<f32> {
            let mut row = vec![0.0f32; t];
            for a in axes {
                let c = scale * (rng.uniform() - 0.5);
                row.iter_mut().zip(axis(a)).for_each(|(r, x)| *r += c * x);
            }
            row
        };
        let rows: Vec<f32> = (0..400).flat_map(|_| mix(&mut rng, 0..4, 1.0)).collect();
        let lights: Vec<f32> = (0..100).flat_map(|_| mix(&mut rng, 4..12, 1e6)).collect();
        let areas = vec![1.0f32; 400];
        let metric = LightMetric::of_lights(&lights, t).unwrap();
        let chunk = |at: usize| -> anyhow::Result<Option<Vec<f32>>> { Ok((at < 400).then(|| rows[at * t..].to_vec())) };
        let data = FitData { rows: &chunk, areas: &areas, metric: &metric, texels: t };
        let fit = NeuralBasis::fit_shared(&data, &lights, k).unwrap();
        let basis = &fit.basis;
        assert!(basis.mean.iter().all(|&m| m == 0.0));
        for (e, d) in basis.encoder.iter().zip(&basis.decoder) {
            assert!((e - d).abs() < 1e-4, "encoder {e} against decoder {d}");
        }
        let coefficients = basis.encode(&rows);
        let (mut error, mut energy) = (0.0f64, 0.0f64);
        for (row, c) in rows.chunks_exact(t).zip(coefficients.chunks_exact(k)) {
            for (i, &x) in row.iter().enumerate() {
                let back: f32 = (0..k).map(|j| c[j] * basis.decoder[j * t + i]).sum();
                error += f64::from(x - back).powi(2);
                energy += f64::from(x).powi(2);
            }
        }
        assert!(error < 1e-6 * energy, "the transfer images lose {:.3e} of their energy", error / energy);
    }

    /// With as many latents as texels the shared encoder is invertible, and the light
    /// path through it is the free one; with fewer it has rank D.
    #[test]
    fn the_shared_light_path_is_the_free_one_at_full_rank() {
        let t = 9usize;
        let mut rng = SplitMix::new(5);
        let rows: Vec<f32> = (0..300 * t).map(|_| rng.uniform()).collect();
        let areas = vec![1.0f32; 300];
        let moment: Vec<f32> = (0..t * t).map(|i| if i / t == i % t { 2.0 } else { 0.3 }).collect();
        let moment = LightMetric::from_moment(&moment, t).unwrap();
        let chunk = |at: usize| -> anyhow::Result<Option<Vec<f32>>> { Ok((at < 300).then(|| rows[at * t..].to_vec())) };
        let data = FitData { rows: &chunk, areas: &areas, metric: &moment, texels: t };
        let lights: Vec<f32> = (0..40 * t).map(|_| rng.uniform()).collect();
        let fit = NeuralBasis::fit_shared(&data, &lights, t).unwrap();
        let config = NeuralRecipe { features: 3, ..NeuralRecipe::default() };
        let (_, mut output) = initial_decoder(t, &config, t, &mut rng);
        output.layers[0].weight.iter_mut().for_each(|w| *w += 0.1 * (rng.uniform() - 0.5));
        let free = fit.light_encoder(&output, 3).unwrap();
        let shared = fit.shared_light_encoder(&free, t).unwrap();
        let (a, b) = (&free.layers[0].weight, &shared.layers[0].weight);
        let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-3 * scale, "{x} vs {y}");
        }
        let low = fit.shared_light_encoder(&free, 2).unwrap();
        let weight = &low.layers[0].weight;
        let m = faer::Mat::<f64>::from_fn(free.layers[0].outputs, t, |i, j| f64::from(weight[i * t + j]));
        let singular = m.singular_values().unwrap();
        let rank = singular.iter().filter(|&&s| s > 1e-4 * f64::from(scale)).count();
        assert_eq!(rank, 2, "the light path of 2 shared latents has rank 2: singular values {singular:?}");
    }
}
