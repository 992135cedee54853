//! Training data: transfer images read row by row from memory-mapped bakes (the set
//! may be larger than RAM), environment channels as encoder inputs, and the
//! train/validation split.

use std::path::PathBuf;

use anyhow::ensure;
use nbf_format::LightInput;
use nbf_runtime::light_encoder_input;

use crate::fit::rng::{SplitMix, mix};
use crate::light::envs::EnvSet;
use crate::scene::bake::Bake;
use crate::scene::truth::solid_angles;

/// The transfer images of several bakes, as one list of rows.
pub struct TransferSet {
    bakes: Vec<Bake>,
    /// First row of each bake, then the total.
    starts: Vec<usize>,
    texels: usize,
}

impl TransferSet {
    /// Opens the bakes; they must share the resolution.
    pub fn open(paths: &[PathBuf]) -> anyhow::Result<Self> {
        let bakes: Vec<Bake> = paths.iter().map(|p| Bake::open(p)).collect::<anyhow::Result<_>>()?;
        let texels = bakes.first().map_or(0, Bake::texels);
        let mut starts = vec![0];
        for (b, p) in bakes.iter().zip(paths) {
            ensure!(b.texels() == texels, "{} has another resolution than {}", p.display(), paths[0].display());
            starts.push(starts.last().copied().unwrap_or(0) + b.info().vertex_count as usize);
        }
        Ok(Self { bakes, starts, texels })
    }

    /// Rows in all bakes.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// N * N.
    pub fn texels(&self) -> usize {
        self.texels
    }

    /// Appends row `i` as f32.
    pub fn push_row(&self, i: usize, out: &mut Vec<f32>) -> anyhow::Result<()> {
        let b = self.starts.partition_point(|&s| s <= i) - 1;
        let bake = &self.bakes[b];
        let row = i - self.starts[b];
        bake.rows()?.extend_rows(row..row + 1, out);
        Ok(())
    }

    /// Each row's vertex area (`Mesh::vertex_areas`), scaled so that the rows of each
    /// bake average 1: objects count by their vertices, and within an object a vertex
    /// by the surface it stands for.
    pub fn area_weights(&self) -> anyhow::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(self.len());
        for bake in &self.bakes {
            out.extend(relative_areas(bake)?);
        }
        Ok(out)
    }

    /// Rows `rows`, concatenated.
    pub fn rows(&self, rows: &[usize]) -> anyhow::Result<Vec<f32>> {
        use rayon::prelude::*;
        let views = self.bakes.iter().map(|b| b.rows()).collect::<anyhow::Result<Vec<_>>>()?;
        let mut out = vec![0.0; rows.len() * self.texels];
        // On all threads, as `TransferRows::extend_rows`.
        out.par_chunks_exact_mut(self.texels.max(1)).zip(rows.par_iter()).for_each(|(o, &i)| {
            let b = self.starts.partition_point(|&s| s <= i) - 1;
            views[b].row_into(i - self.starts[b], o);
        });
        Ok(out)
    }
}

/// Every environment channel of the sets: what the light encoder reads and what the
/// ground truth integrates against. Row `3 m + c` is channel `c` of map `m`.
pub struct LightSet {
    /// Encoder inputs, `[rows, N^2]`.
    pub inputs: Vec<f32>,
    /// `Lhat_t dw_t`, `[rows, N^2]`: `y = sum_t weights_t T'_t`.
    pub weights: Vec<f32>,
    /// N * N.
    pub texels: usize,
}

impl LightSet {
    /// Loads every map of the sets.
    pub fn open(paths: &[PathBuf], light_input: LightInput) -> anyhow::Result<Self> {
        let mut inputs = Vec::new();
        let mut weights = Vec::new();
        let mut texels = 0;
        for p in paths {
            let set = EnvSet::open(p)?;
            ensure!(texels == 0 || set.texels() == texels, "{} has another resolution", p.display());
            texels = set.texels();
            let n = set.info().settings.resolution;
            let dw = solid_angles(n);
            for m in 0..set.len() {
                for c in 0..3 {
                    let channel = set.radiance_hat(m, c)?;
                    let (i, w) = channel_rows(channel, &dw, light_input);
                    inputs.extend(i);
                    weights.extend(w);
                }
            }
        }
        Ok(Self { inputs, weights, texels })
    }

    /// Channels held.
    pub fn len(&self) -> usize {
        self.inputs.len() / self.texels.max(1)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// New lights made from the set's channels, one per entry of `rows`: each mixes
    /// channel `rows[i]` with another random training channel (a random convex
    /// combination), and with probability `sun_probability` puts a random share (up
    /// to 90%) of the energy into one random texel, a sun. `y` is linear in the
    /// weights, so the exact target stays one product. Returns (inputs, weights).
    pub fn augmented(
        &self,
        rows: &[usize],
        pool: &[usize],
        sun_probability: f32,
        light_input: LightInput,
        rng: &mut SplitMix,
    ) -> (Vec<f32>, Vec<f32>) {
        let t = self.texels;
        let mut weights = Vec::with_capacity(rows.len() * t);
        for &a in rows {
            let b = pool[(rng.next_u64() % pool.len() as u64) as usize];
            let alpha = rng.uniform();
            let (wa, wb) = (&self.weights[a * t..(a + 1) * t], &self.weights[b * t..(b + 1) * t]);
            let start = weights.len();
            weights.extend(wa.iter().zip(wb).map(|(x, y)| alpha * x + (1.0 - alpha) * y));
            if rng.uniform() < sun_probability {
                let share = 0.9 * rng.uniform();
                let texel = (rng.next_u64() % t as u64) as usize;
                let row = &mut weights[start..];
                row.iter_mut().for_each(|w| *w *= 1.0 - share);
                row[texel] += share;
            }
        }
        let inputs = weights.iter().map(|&w| light_encoder_input(w * t as f32, light_input)).collect();
        (inputs, weights)
    }

    /// Rows of `values` (`inputs` or `weights`), concatenated.
    pub fn gather(&self, values: &[f32], rows: &[usize]) -> Vec<f32> {
        let t = self.texels;
        rows.iter().flat_map(|&r| &values[r * t..(r + 1) * t]).copied().collect()
    }
}

/// The vertex areas of a bake's rows, scaled to average 1.
pub fn relative_areas(bake: &Bake) -> anyhow::Result<Vec<f32>> {
    let info = bake.info();
    let areas = bake.mesh()?.vertex_areas();
    let first = info.first_vertex as usize;
    let rows = &areas[first..first + info.vertex_count as usize];
    let mean = rows.iter().map(|&a| f64::from(a)).sum::<f64>() / rows.len().max(1) as f64;
    Ok(rows.iter().map(|&a| if mean > 0.0 { (f64::from(a) / mean) as f32 } else { 1.0 }).collect())
}

/// The encoder input and the integration weights of one normalized channel `lhat`
/// (`sum lhat dw = 1`): `x_t = N^2 lhat_t dw_t`, through `light_input`.
pub fn channel_rows(lhat: &[f32], dw: &[f32], light_input: LightInput) -> (Vec<f32>, Vec<f32>) {
    let texels = lhat.len() as f32;
    let weights: Vec<f32> = lhat.iter().zip(dw).map(|(&l, &w)| l.max(0.0) * w).collect();
    let inputs = weights.iter().map(|&w| light_encoder_input(w * texels, light_input)).collect();
    (inputs, weights)
}

/// Indices split into the ones trained on and the ones held out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Split {
    /// Trained on.
    pub train: Vec<usize>,
    /// Held out for validation (may be empty).
    pub validation: Vec<usize>,
}

/// Splits `0..len` into training and validation indices by a hash of the index, so
/// the split of a row never depends on the others.
pub fn split(len: usize, val_fraction: f64, seed: u64) -> Split {
    let threshold = (val_fraction * u64::MAX as f64) as u64;
    let (train, validation) = (0..len).partition(|&i| mix(seed ^ mix(i as u64)) >= threshold);
    Split { train, validation }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn augmented_lights_are_normalized_and_encoded_like_the_runtime() {
        let texels = 16;
        let mut rng = SplitMix::new(3);
        let mut weights = Vec::new();
        for _ in 0..4 {
            let row: Vec<f32> = (0..texels).map(|_| rng.uniform()).collect();
            let sum: f32 = row.iter().sum();
            weights.extend(row.iter().map(|w| w / sum));
        }
        let set = LightSet { inputs: Vec::new(), weights, texels };
        let (inputs, out) = set.augmented(&[0, 1, 2, 3, 0, 1], &[0, 1, 2, 3], 0.5, LightInput::Log1p, &mut rng);
        assert_eq!(out.len(), 6 * texels);
        for (row, input) in out.chunks_exact(texels).zip(inputs.chunks_exact(texels)) {
            let sum: f32 = row.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "a light's weights sum to {sum}");
            for (w, x) in row.iter().zip(input) {
                assert!(*w >= 0.0);
                assert_eq!(*x, light_encoder_input(w * texels as f32, LightInput::Log1p));
            }
        }
        // Half of them carry a sun: one texel with a large share.
        let suns = out.chunks_exact(texels).filter(|r| r.iter().any(|&w| w > 0.3)).count();
        assert!(suns >= 1, "no sun among 6 lights at probability 0.5 (seeded)");
    }
}
