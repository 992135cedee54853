//! Training data: transfer images read row by row from memory-mapped bakes (the set
//! may be larger than RAM), environment channels as encoder inputs, and the
//! train/validation split.

use std::path::PathBuf;

use anyhow::ensure;
use nbf_format::LightInput;
use nbf_runtime::light_encoder_input;

use crate::bake::Bake;
use crate::envmap::EnvSet;
use crate::rng::{SplitMix, mix};
use crate::truth::solid_angles;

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
        let all = bake.transfer()?;
        out.extend(all[row * self.texels..(row + 1) * self.texels].iter().map(|t| t.to_f32()));
        Ok(())
    }

    /// Rows `rows`, concatenated.
    pub fn rows(&self, rows: &[usize]) -> anyhow::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(rows.len() * self.texels);
        for &i in rows {
            self.push_row(i, &mut out)?;
        }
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

    /// Rows of `values` (`inputs` or `weights`), concatenated.
    pub fn gather(&self, values: &[f32], rows: &[usize]) -> Vec<f32> {
        let t = self.texels;
        rows.iter().flat_map(|&r| &values[r * t..(r + 1) * t]).copied().collect()
    }
}

/// The encoder input and the integration weights of one normalized channel `lhat`
/// (`sum lhat dw = 1`): `x_t = N^2 lhat_t dw_t`, through `light_input`.
pub fn channel_rows(lhat: &[f32], dw: &[f32], light_input: LightInput) -> (Vec<f32>, Vec<f32>) {
    let texels = lhat.len() as f32;
    let weights: Vec<f32> = lhat.iter().zip(dw).map(|(&l, &w)| l.max(0.0) * w).collect();
    let inputs = weights.iter().map(|&w| light_encoder_input(w * texels, light_input)).collect();
    (inputs, weights)
}

/// Splits `0..len` into training and validation indices by a hash of the index, so
/// the split of a row never depends on the others.
pub fn split(len: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let threshold = (val_fraction * u64::MAX as f64) as u64;
    (0..len).partition(|&i| mix(seed ^ mix(i as u64)) >= threshold)
}

/// Fisher-Yates with the trainer's generator.
pub fn shuffle(values: &mut [usize], rng: &mut SplitMix) {
    for i in (1..values.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        values.swap(i, j);
    }
}
