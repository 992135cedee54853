//! Checkpoints: every network, the optimizer state of the stage in progress and the
//! history, in one data file (`trainer/DATASET.md`, kind 3) written atomically after
//! every epoch. A finished run's checkpoint is the model `nbf export` reads.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, ensure};
use serde::{Deserialize, Serialize};

use super::NetId;
use crate::config::{Stage, TrainConfig};
use crate::fit::basis::LinearBasis;
use crate::fit::codebook::Codebook;
use crate::fit::coded::{Cluster, ClusteredCode};
use crate::fit::nets::{Network, OptimizerState};
use crate::fit::neural::NeuralBasis;
use crate::io::datafile::{ArraySpec, DataFile, DataFileWriter, Dtype, Kind, check_resolution};

/// The most layers a checkpoint's network may have.
const MAX_CHECKPOINT_LAYERS: usize = 64;
/// The widest layer a checkpoint may hold: an encoder of the largest octahedral map
/// takes `MAX_RESOLUTION^2` inputs. With the layer limit, parameter counts fit usize.
const MAX_CHECKPOINT_WIDTH: usize =
    (nbf_format::metadata::MAX_RESOLUTION * nbf_format::metadata::MAX_RESOLUTION) as usize;

/// What one epoch measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// The stage it belongs to.
    pub stage: Stage,
    /// 1-based within the stage.
    pub epoch: u32,
    /// Mean training loss (MSE) over the epoch's steps; for a light-weighted basis
    /// (solved, not trained) the relative error of y of its coded latents on
    /// training vertices under training lights.
    #[serde(with = "finite_or_null")]
    pub train_loss: f64,
    /// Validation MSE of the transfer reconstruction (stage 1) or of y (stage 2); for
    /// a light-weighted basis the relative error of y of its coded latents.
    #[serde(with = "finite_or_null")]
    pub val_loss: f64,
    /// Stage 1: validation MSE of the environment reconstruction. Stage 2: relative
    /// error of y on validation pairs, `sqrt(sum (y' - y)^2 / sum y^2)`. A
    /// light-weighted basis: the relative error of y with float latents.
    #[serde(with = "finite_or_null")]
    pub val_secondary: f64,
    /// Wall time of the epoch.
    pub seconds: f64,
}

/// A measure that may be missing (no validation data): NaN in memory, null in JSON
/// (which has no NaN), and back.
mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() { s.serialize_f64(*value) } else { s.serialize_none() }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Progress {
    /// The stage in progress, or [`Stage::Finished`].
    pub stage: Stage,
    /// Epochs of that stage completed.
    pub epochs_done: u32,
}

impl Progress {
    /// Whether training is complete.
    pub fn is_finished(&self) -> bool {
        self.stage == Stage::Finished
    }
}

/// A training run's complete state.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The configuration it trains.
    pub config: TrainConfig,
    /// Octahedral side N of its data.
    pub resolution: u32,
    /// Where it stands.
    pub progress: Progress,
    /// Networks by role.
    pub networks: BTreeMap<NetId, Network>,
    /// Optimizers of the stage in progress, by group name.
    pub optimizers: BTreeMap<String, OptimizerState>,
    /// Every epoch so far.
    pub history: Vec<EpochReport>,
    /// The clustered coded basis of nbf's recipe (`Recipe::Coded`), once stage 1 has solved it.
    pub codes: Option<ClusteredCode>,
    /// The basis of the neural recipe (`Recipe::Neural`), once stage 1 has solved it.
    pub neural: Option<NeuralBasis>,
}

/// The checkpoint's JSON header, written with the configuration and read with it as
/// JSON (`C = serde_json::Value`) until [`TrainConfig::from_checkpoint_json`] has read
/// it, since it may be of an older layout.
#[derive(Serialize, Deserialize)]
struct Header<C> {
    config: C,
    resolution: u32,
    progress: Progress,
    networks: BTreeMap<NetId, Network>,
    optimizer_steps: BTreeMap<String, u64>,
    history: Vec<EpochReport>,
    /// Record bytes and cluster count of the coded basis, when there is one.
    #[serde(default)]
    codes: Option<(u32, usize)>,
    /// Directions of the neural recipe's basis, when there is one.
    #[serde(default)]
    neural: Option<usize>,
}

impl Checkpoint {
    /// Writes the checkpoint to `path` (atomically: a temporary beside it, then rename).
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let header = Header {
            config: self.config.clone(),
            resolution: self.resolution,
            progress: self.progress,
            networks: self.networks.clone(),
            optimizer_steps: self.optimizers.iter().map(|(k, o)| (k.clone(), o.step)).collect(),
            history: self.history.clone(),
            codes: self.codes.as_ref().map(|c| (c.record_len, c.clusters.len())),
            neural: self.neural.as_ref().map(NeuralBasis::directions),
        };
        let mut specs = Vec::new();
        let mut arrays: Vec<Vec<f32>> = Vec::new();
        for (name, net) in &self.networks {
            specs.push(ArraySpec::new(&format!("net.{name}"), Dtype::F32, net.parameter_count() as u64, 1));
            arrays.push(net.flat());
        }
        for (name, o) in &self.optimizers {
            specs.push(ArraySpec::new(&format!("adam_m.{name}"), Dtype::F32, o.m.len() as u64, 1));
            specs.push(ArraySpec::new(&format!("adam_v.{name}"), Dtype::F32, o.v.len() as u64, 1));
            arrays.push(o.m.clone());
            arrays.push(o.v.clone());
        }
        if let Some(code) = &self.codes {
            for (name, values) in coded_arrays(code) {
                specs.push(ArraySpec::new(&name, Dtype::F32, values.len() as u64, 1));
                arrays.push(values);
            }
        }
        if let Some(neural) = &self.neural {
            for (name, values) in neural_arrays(neural) {
                specs.push(ArraySpec::new(&name, Dtype::F32, values.len() as u64, 1));
                arrays.push(values);
            }
        }
        let mut writer = DataFileWriter::create(path, Kind::Checkpoint, &serde_json::to_value(&header)?, specs)?;
        for a in &arrays {
            writer.write(bytemuck::cast_slice(a))?;
        }
        writer.finish()?;
        Ok(())
    }

    /// Reads and validates a checkpoint.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let file = DataFile::open(path)?;
        file.expect_kind(Kind::Checkpoint)?;
        let name = path.display();
        let header: Header<serde_json::Value> = serde_json::from_value(file.metadata().clone())
            .with_context(|| format!("{name}: bad checkpoint header"))?;
        check_resolution(path, header.resolution)?;
        let config = TrainConfig::from_checkpoint_json(&header.config)
            .with_context(|| format!("{name}: bad training configuration in the checkpoint"))?;
        let mut networks = header.networks;
        for (net_name, net) in &mut networks {
            let widths_ok = net.layers.len() <= MAX_CHECKPOINT_LAYERS
                && net.layers.iter().all(|l| (1..=MAX_CHECKPOINT_WIDTH).contains(&l.inputs))
                && net.layers.iter().all(|l| (1..=MAX_CHECKPOINT_WIDTH).contains(&l.outputs));
            ensure!(
                widths_ok,
                "{name}: network {net_name} has more than {MAX_CHECKPOINT_LAYERS} layers or a width outside 1..={MAX_CHECKPOINT_WIDTH}"
            );
            let (flat, _) = file.f32(&format!("net.{net_name}"), 1)?;
            net.set_flat(flat).with_context(|| format!("{name}: network {net_name}"))?;
        }
        let mut optimizers = BTreeMap::new();
        for (group, step) in header.optimizer_steps {
            let (m, _) = file.f32(&format!("adam_m.{group}"), 1)?;
            let (v, _) = file.f32(&format!("adam_v.{group}"), 1)?;
            ensure!(m.len() == v.len(), "{name}: optimizer {group} is inconsistent");
            optimizers.insert(group, OptimizerState { step, m: m.to_vec(), v: v.to_vec() });
        }
        let codes = match header.codes {
            None => None,
            Some((record_len, clusters)) => Some(
                read_coded(&file, record_len, clusters, header.resolution)
                    .with_context(|| format!("{name}: coded basis"))?,
            ),
        };
        let neural = match header.neural {
            None => None,
            Some(k) => Some(read_neural(&file, k, header.resolution).with_context(|| format!("{name}: neural basis"))?),
        };
        Ok(Self {
            config,
            resolution: header.resolution,
            progress: header.progress,
            networks,
            optimizers,
            history: header.history,
            codes,
            neural,
        })
    }

    /// A network that must be there.
    pub fn network(&self, name: NetId) -> anyhow::Result<&Network> {
        self.networks.get(&name).with_context(|| format!("the checkpoint has no network {name}"))
    }
}

/// The arrays that hold a coded basis: the light metric, then per cluster its mean,
/// encoder, decoder, score, code widths (small integers, exact in f32) and levels.
fn coded_arrays(code: &ClusteredCode) -> Vec<(String, Vec<f32>)> {
    let mut out = vec![("light_moment".to_string(), code.light_moment.clone())];
    for (i, c) in code.clusters.iter().enumerate() {
        let mut score = c.score.0.clone();
        score.push(c.score.1);
        out.push((format!("c{i}.mean"), c.mean.clone()));
        out.push((format!("c{i}.encoder"), c.encoder.clone()));
        out.push((format!("c{i}.decoder"), c.decoder.clone()));
        out.push((format!("c{i}.score"), score));
        out.push((format!("c{i}.widths"), c.books.iter().map(|b| f32::from(b.bits())).collect()));
        out.push((format!("c{i}.levels"), c.books.iter().flat_map(|b| b.levels.clone()).collect()));
    }
    out
}

/// The arrays of a neural basis: its light metric, mean, encoder, decoder, the
/// variances and spreads of its coefficients.
fn neural_arrays(neural: &NeuralBasis) -> Vec<(String, Vec<f32>)> {
    let b = &neural.basis;
    vec![
        ("neural.light_moment".to_string(), neural.light_moment.clone()),
        ("neural.mean".to_string(), b.mean.clone()),
        ("neural.encoder".to_string(), b.encoder.clone()),
        ("neural.decoder".to_string(), b.decoder.clone()),
        ("neural.variances".to_string(), b.variances.iter().map(|&v| v as f32).collect()),
        ("neural.scale".to_string(), neural.scale.clone()),
    ]
}

fn read_neural(file: &DataFile, k: usize, n: u32) -> anyhow::Result<NeuralBasis> {
    let t = (n * n) as usize;
    let read = |name: &str| file.f32(name, 1).map(|(v, _)| v.to_vec());
    let light_moment = read("neural.light_moment")?;
    let (mean, encoder, decoder) = (read("neural.mean")?, read("neural.encoder")?, read("neural.decoder")?);
    let (variances, scale) = (read("neural.variances")?, read("neural.scale")?);
    ensure!(
        (1..=t).contains(&k)
            && light_moment.len() == t * t
            && mean.len() == t
            && encoder.len() == k * t
            && decoder.len() == k * t
            && variances.len() == k
            && scale.len() == k,
        "its arrays disagree in size with {k} directions of {t} texels"
    );
    ensure!(scale.iter().all(|s| s.is_finite() && *s > 0.0), "a coefficient's spread is not finite and positive");
    let basis =
        LinearBasis { mean, encoder, decoder, variances: variances.iter().map(|&v| f64::from(v)).collect(), texels: t };
    Ok(NeuralBasis { basis, scale, light_moment })
}

fn read_coded(file: &DataFile, record_len: u32, clusters: usize, n: u32) -> anyhow::Result<ClusteredCode> {
    ensure!((1..=nbf_format::MAX_CLUSTERS).contains(&clusters), "{clusters} clusters, where 1 to 16 are possible");
    let t = (n * n) as usize;
    let read = |name: &str| file.f32(name, 1).map(|(v, _)| v.to_vec());
    let light_moment = read("light_moment")?;
    ensure!(light_moment.len() == t * t, "the light metric is not {t} x {t}");
    let mut out = Vec::with_capacity(clusters);
    for i in 0..clusters {
        let (mean, encoder, decoder) =
            (read(&format!("c{i}.mean"))?, read(&format!("c{i}.encoder"))?, read(&format!("c{i}.decoder"))?);
        let (mut score, widths, levels) =
            (read(&format!("c{i}.score"))?, read(&format!("c{i}.widths"))?, read(&format!("c{i}.levels"))?);
        let kept = widths.len();
        ensure!(
            mean.len() == t && encoder.len() == kept * t && decoder.len() == kept * t && score.len() == t + 1,
            "cluster {i}'s arrays disagree in size"
        );
        ensure!(
            widths.iter().all(|&w| (1.0..=8.0).contains(&w) && w.fract() == 0.0),
            "cluster {i}: code widths must be 1..=8 bits"
        );
        let mut books = Vec::with_capacity(kept);
        let mut at = 0;
        for &w in &widths {
            let len = 1usize << (w as u32);
            ensure!(at + len <= levels.len(), "cluster {i}: too few codebook levels");
            books.push(Codebook { levels: levels[at..at + len].to_vec() });
            at += len;
        }
        ensure!(at == levels.len(), "cluster {i}: too many codebook levels");
        let constant = score.pop().unwrap_or(0.0);
        out.push(Cluster { mean, encoder, decoder, books, score: (score, constant) });
    }
    Ok(ClusteredCode { clusters: out, record_len, light_moment, texels: t })
}
