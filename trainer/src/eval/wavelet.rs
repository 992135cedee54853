//! Per-vertex wavelet PRT (Ng, Ramamoorthi, Hanrahan 2003), the all-frequency
//! baseline: each vertex keeps its own largest Haar coefficients, so a sharp shadow
//! stays sharp wherever it is, at the price of storing where each coefficient is.
//!
//! A vertex's transfer image, weighted by `sqrt(dw_t)`, goes through the orthonormal
//! non-standard Haar transform of the whole `N x N` octahedral map (`nbf_runtime::haar`
//! with one tile of side N); the light's `Lhat_t sqrt(dw_t)` is transformed whole, and
//! `y` is the dot product of the two over the kept coefficients. The weighting makes
//! the kept coefficients the best approximation of the image on the sphere (texels of
//! more solid angle count more), and the product is unchanged: `T . w = H(T sqrt(dw))
//! . H(w / sqrt(dw))`.
//!
//! Stored per vertex: an f16 scale (the largest kept magnitude over 127), then per
//! coefficient a u16 index and an int8 value in units of the scale: `(B - 2) / 3`
//! coefficients in `B` bytes (20 in 64 B). Nothing is shared.

use std::time::Instant;

use nbf_format::QuantParams;
use rayon::prelude::*;

use super::environment::Environment;
use super::method::{Method, MethodRole, MethodStorage};
use super::rows::each_rows_chunk;
use crate::scene::bake::Bake;
use crate::scene::truth::solid_angles;

/// Bytes of a vertex's scale.
const SCALE_BYTES: usize = 2;
/// Bytes of one kept coefficient: a u16 index and an int8 value.
const COEFFICIENT_BYTES: usize = 3;

/// Coefficients a vertex keeps in `bytes` per vertex.
pub fn kept_in(bytes: usize) -> usize {
    bytes.saturating_sub(SCALE_BYTES) / COEFFICIENT_BYTES
}

/// The smallest bytes per vertex that keep one coefficient.
pub const MIN_BYTES: usize = SCALE_BYTES + COEFFICIENT_BYTES;

/// Every vertex's kept coefficients at one rate, as the runtime would read them back.
pub struct WaveletBaseline {
    bytes: usize,
    kept: usize,
    /// `[V, kept]`: indices into the map's Haar coefficients.
    indices: Vec<u16>,
    /// `[V, kept]`: the stored values, dequantized (0 past a vertex's nonzero ones).
    values: Vec<f32>,
    /// The map side.
    n: u32,
}

impl WaveletBaseline {
    /// Codes every vertex of `scene` at each rate of `bytes` (each at least
    /// [`MIN_BYTES`]), with one transform of each image for all of them.
    pub fn fit(scene: &Bake, bytes: &[usize]) -> anyhow::Result<Vec<Self>> {
        let n = scene.info().settings.resolution;
        let progress = crate::io::progress::spinner("coding the scene in per-vertex Haar wavelets");
        let mut coders = Self::empty(n, bytes)?;
        let weights: Vec<f32> = solid_angles(n).iter().map(|w| w.sqrt()).collect();
        each_rows_chunk(scene, |rows| {
            encode_rows(rows, n, &weights, &mut coders);
            Ok(())
        })?;
        progress.finish_and_clear();
        Ok(coders)
    }

    /// Whether a bake of side `n` can be coded: the Haar transform needs a power of
    /// two, and a u16 index holds at most 256 x 256 texels.
    pub fn supports(n: u32) -> bool {
        n.is_power_of_two() && n <= 256
    }

    /// Coders of each rate with no vertex yet.
    fn empty(n: u32, bytes: &[usize]) -> anyhow::Result<Vec<Self>> {
        anyhow::ensure!(Self::supports(n), "wavelet PRT needs a side that is a power of two up to 256, not {n}");
        bytes
            .iter()
            .map(|&b| {
                anyhow::ensure!(b >= MIN_BYTES, "wavelet PRT needs at least {MIN_BYTES} bytes per vertex, not {b}");
                let kept = kept_in(b).min((n * n) as usize);
                Ok(Self { bytes: b, kept, indices: Vec::new(), values: Vec::new(), n })
            })
            .collect()
    }

    /// The light's Haar coefficients for one channel: `H(Lhat sqrt(dw))`.
    fn light(&self, weights: &[f32], dw: &[f32]) -> Vec<f32> {
        let side = self.n as usize;
        let mut map: Vec<f32> =
            weights.iter().zip(dw).map(|(w, d)| if *d > 0.0 { w / d.sqrt() } else { 0.0 }).collect();
        let mut tmp = vec![0.0f32; map.len()];
        nbf_runtime::haar::forward_tile(&mut map, side, &mut tmp);
        map
    }
}

/// Appends the codes of `rows` (`[rows, N^2]` transfer images) to every coder.
fn encode_rows(rows: &[f32], n: u32, sqrt_dw: &[f32], coders: &mut [WaveletBaseline]) {
    let texels = (n * n) as usize;
    let most = coders.iter().map(|c| c.kept).max().unwrap_or(0);
    // Each row's largest coefficients, largest first, for the largest rate.
    let ordered: Vec<Vec<(u16, f32)>> = rows
        .par_chunks_exact(texels)
        .map_init(
            || (vec![0.0f32; texels], vec![0.0f32; texels]),
            |(image, tmp), row| {
                image.iter_mut().zip(row.iter().zip(sqrt_dw)).for_each(|(v, (t, w))| *v = t * w);
                nbf_runtime::haar::forward_tile(image, n as usize, tmp);
                largest(image, most)
            },
        )
        .collect();
    for coder in coders {
        for row in &ordered {
            let kept = &row[..coder.kept.min(row.len())];
            let params = stored_params(kept.iter().fold(0.0f32, |m, (_, v)| m.max(v.abs())));
            for slot in 0..coder.kept {
                let (index, value) = kept.get(slot).copied().unwrap_or((0, 0.0));
                coder.indices.push(index);
                coder.values.push(params.dequantize(params.quantize(value)));
            }
        }
    }
}

/// Symmetric int8 parameters covering `[-abs_max, abs_max]` with the scale as a vertex
/// stores it, in f16, rounded up so that no value passes 127.
fn stored_params(abs_max: f32) -> QuantParams {
    let exact = QuantParams::symmetric(abs_max);
    let mut scale = half::f16::from_f32(exact.scale);
    if scale.to_f32() < exact.scale {
        scale = half::f16::from_bits(scale.to_bits() + 1);
    }
    QuantParams { scale: scale.to_f32(), ..exact }
}

/// The `count` coefficients of largest magnitude, largest first (zeros left out).
fn largest(coefficients: &[f32], count: usize) -> Vec<(u16, f32)> {
    let mut order: Vec<u16> = (0..coefficients.len()).filter(|&i| coefficients[i] != 0.0).map(|i| i as u16).collect();
    let by_magnitude = |a: &u16, b: &u16| coefficients[*b as usize].abs().total_cmp(&coefficients[*a as usize].abs());
    if order.len() > count && count > 0 {
        order.select_nth_unstable_by(count - 1, by_magnitude);
    }
    order.truncate(count);
    order.sort_unstable_by(by_magnitude);
    order.into_iter().map(|i| (i, coefficients[i as usize])).collect()
}

impl Method for WaveletBaseline {
    fn label(&self) -> String {
        format!("wavelet PRT, {} Haar coeff. per vertex", self.kept)
    }

    fn slug(&self) -> String {
        format!("wavelet{}", self.bytes)
    }

    fn storage(&self) -> MethodStorage {
        let stored_as = format!("f16 scale + {} x (u16 index, int8)", self.kept);
        MethodStorage {
            bytes_per_vertex: (SCALE_BYTES + COEFFICIENT_BYTES * self.kept) as f64,
            stored_as,
            shared_bytes: 0,
        }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Baseline
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        let dw = solid_angles(self.n);
        let light: [Vec<f32>; 3] = std::array::from_fn(|c| self.light(&env.weights[c], &dw));
        let scale = nbf_runtime::radiance_scale(albedo, env.energy);
        let start = Instant::now();
        let out = self
            .indices
            .chunks_exact(self.kept.max(1))
            .zip(self.values.chunks_exact(self.kept.max(1)))
            .map(|(indices, values)| {
                let mut sum = [0.0f32; 3];
                for (&i, &v) in indices.iter().zip(values) {
                    sum.iter_mut().zip(&light).for_each(|(s, l)| *s += v * l[i as usize]);
                }
                std::array::from_fn(|c| scale[c] * sum[c])
            })
            .collect();
        Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    fn coded(rows: &[f32], n: u32, bytes: &[usize]) -> Vec<WaveletBaseline> {
        let mut coders = WaveletBaseline::empty(n, bytes).unwrap();
        let sqrt_dw: Vec<f32> = solid_angles(n).iter().map(|w| w.sqrt()).collect();
        encode_rows(rows, n, &sqrt_dw, &mut coders);
        coders
    }

    /// `scale * T . w` of every row for one channel: what the truth integrates.
    fn exact(rows: &[f32], texels: usize, weights: &[f32]) -> Vec<f32> {
        rows.chunks_exact(texels).map(|r| r.iter().zip(weights).map(|(a, b)| a * b).sum()).collect()
    }

    fn environment(n: u32, seed: u64) -> Environment {
        let mut rng = SplitMix::new(seed);
        let texels = (0..n * n).map(|_| [rng.uniform() * 4.0, rng.uniform(), rng.uniform() * 0.5]).collect();
        Environment::from_texels("random".into(), texels, n)
    }

    #[test]
    fn every_coefficient_kept_shades_as_the_truth_within_int8() {
        let (n, rows) = (8u32, 5);
        let texels = (n * n) as usize;
        let mut rng = SplitMix::new(3);
        let images: Vec<f32> = (0..rows * texels).map(|_| rng.uniform()).collect();
        let env = environment(n, 4);
        let coders = coded(&images, n, &[SCALE_BYTES + COEFFICIENT_BYTES * texels]);
        assert_eq!(coders[0].kept, texels);
        let (shaded, _) = coders[0].radiance(&env, rows, [1.0; 3]).unwrap();
        let scale = nbf_runtime::radiance_scale([1.0; 3], env.energy);
        for c in 0..3 {
            for (v, truth) in exact(&images, texels, &env.weights[c]).iter().enumerate() {
                let y = shaded[v][c] / scale[c];
                assert!((y - truth).abs() <= 0.01 * truth.abs(), "vertex {v} channel {c}: {y} vs {truth}");
            }
        }
    }

    #[test]
    fn an_image_of_few_haar_functions_shades_within_a_percent() {
        // A texel-sized shadow in a lit image is a handful of Haar functions over the
        // weighted image; a low rate keeps its largest ones, and more bytes do better.
        let n = 16u32;
        let texels = (n * n) as usize;
        let dw = solid_angles(n);
        let image: Vec<f32> = (0..texels).map(|t| if t == 37 { 0.0 } else { 1.0 / dw[t].sqrt() }).collect();
        let env = environment(n, 9);
        let rates = [MIN_BYTES, 32, 64, SCALE_BYTES + COEFFICIENT_BYTES * texels];
        let coders = coded(&image, n, &rates);
        let truth = exact(&image, texels, &env.weights[0])[0];
        let errors: Vec<f32> = coders
            .iter()
            .map(|c| {
                let (y, _) = c.radiance(&env, 1, [1.0; 3]).unwrap();
                (y[0][0] / nbf_runtime::radiance_scale([1.0; 3], env.energy)[0] - truth).abs()
            })
            .collect();
        // The weighted image is a constant less one texel: its mean and the three
        // details of each of the texel's 4 blocks, 13 functions, are all of it.
        assert!(errors[2] <= 0.01 * truth.abs(), "{errors:?} of {truth}");
        assert!(errors[0] >= errors[1] && errors[1] >= errors[2], "{errors:?}");
        assert_eq!(coders.iter().map(|c| c.kept).collect::<Vec<_>>(), vec![1, 10, 20, texels]);
    }

    #[test]
    fn the_largest_are_kept_largest_first() {
        let values = [0.5, -3.0, 0.0, 2.0, -0.1, 1.0];
        assert_eq!(largest(&values, 3), vec![(1, -3.0), (3, 2.0), (5, 1.0)]);
        assert_eq!(largest(&values, 9).len(), 5, "zeros are not kept");
        assert_eq!((kept_in(16), kept_in(64), kept_in(256), kept_in(4)), (4, 20, 84, 0));
    }

    #[test]
    fn too_few_bytes_or_an_odd_side_is_an_error() {
        assert!(WaveletBaseline::empty(32, &[4]).is_err());
        assert!(WaveletBaseline::empty(24, &[64]).is_err());
        assert!(WaveletBaseline::empty(512, &[64]).is_err(), "a u16 index holds 65,536 texels");
        assert!(WaveletBaseline::empty(32, &[5, 64]).is_ok());
    }
}
