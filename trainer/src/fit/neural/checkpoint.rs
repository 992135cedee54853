//! The neural basis in a checkpoint: the arrays it keeps, and reading them back with
//! their sizes checked.

use anyhow::ensure;

use super::NeuralBasis;
use crate::fit::basis::LinearBasis;
use crate::fit::metric::LightMetric;
use crate::io::datafile::DataFile;

impl NeuralBasis {
    /// The arrays a checkpoint keeps of the basis: its light metric, mean, encoder, decoder, the
    /// variances and spreads of its coefficients.
    pub fn checkpoint_arrays(&self) -> Vec<(String, Vec<f32>)> {
        let (neural, b) = (self, &self.basis);
        let mut arrays = neural.metric.checkpoint_arrays("neural.light_metric.");
        arrays.extend([
            ("neural.mean".to_string(), b.mean.clone()),
            ("neural.encoder".to_string(), b.encoder.clone()),
            ("neural.decoder".to_string(), b.decoder.clone()),
            ("neural.variances".to_string(), b.variances.iter().map(|&v| v as f32).collect()),
            ("neural.scale".to_string(), neural.scale.clone()),
        ]);
        arrays
    }

    /// The neural basis a checkpoint's `file` holds, its sizes checked against `k`
    /// directions and the resolution `n`.
    pub fn from_checkpoint(file: &DataFile, k: usize, n: u32) -> anyhow::Result<Self> {
        let t = (n * n) as usize;
        let read = |name: &str| file.f32(name, 1).map(|(v, _)| v.to_vec());
        let metric = LightMetric::from_checkpoint(&read, "neural.light_metric.", "neural.light_moment", t)?;
        let (mean, encoder, decoder) = (read("neural.mean")?, read("neural.encoder")?, read("neural.decoder")?);
        let (variances, scale) = (read("neural.variances")?, read("neural.scale")?);
        ensure!(
            (1..=t).contains(&k)
                && mean.len() == t
                && encoder.len() == k * t
                && decoder.len() == k * t
                && variances.len() == k
                && scale.len() == k,
            "its arrays disagree in size with {k} directions of {t} texels"
        );
        ensure!(scale.iter().all(|s| s.is_finite() && *s > 0.0), "a coefficient's spread is not finite and positive");
        let basis = LinearBasis {
            mean,
            encoder,
            decoder,
            variances: variances.iter().map(|&v| f64::from(v)).collect(),
            texels: t,
        };
        Ok(NeuralBasis { basis, scale, metric })
    }
}
