//! Checkpoints: every network, the optimizer state of the stage in progress and the
//! history, in one data file (`trainer/DATASET.md`, kind 3) written atomically after
//! every epoch. A finished run's checkpoint is the model `nbf export` reads.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, ensure};
use serde::{Deserialize, Serialize};

use super::NetId;
use super::TrainConfig;
use crate::config::Stage;
use crate::fit::coded::ClusteredCode;
use crate::fit::mlp::{Mlp, OptimizerState};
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
    pub networks: BTreeMap<NetId, Mlp>,
    /// Optimizers of the stage in progress, by group name.
    pub optimizers: BTreeMap<String, OptimizerState>,
    /// Every epoch so far.
    pub history: Vec<EpochReport>,
    /// What the recipe solved besides networks (nbf's coded basis, the neural
    /// recipe's basis), once stage 1 has solved it.
    pub solved: Option<Solved>,
}

/// The checkpoint's JSON header, written with the configuration and read with it as
/// JSON (`C = serde_json::Value`) until [`TrainConfig::from_checkpoint_json`] has read
/// it, since it may be of an older layout (the header itself is brought up to date by
/// `config::migrate::checkpoint_header` first).
#[derive(Serialize, Deserialize)]
struct Header<C> {
    config: C,
    resolution: u32,
    progress: Progress,
    networks: BTreeMap<NetId, Mlp>,
    optimizer_steps: BTreeMap<String, u64>,
    history: Vec<EpochReport>,
    /// What names the solved part's arrays, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    solved: Option<SolvedHeader>,
}

impl Checkpoint {
    /// Writes the checkpoint to `path` (atomically: a temporary beside it, then rename).
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let (solved, solved_arrays) = match self.solved.as_ref().map(Solved::to_arrays) {
            Some((header, arrays)) => (Some(header), arrays),
            None => (None, Vec::new()),
        };
        let header = Header {
            config: self.config.clone(),
            resolution: self.resolution,
            progress: self.progress,
            networks: self.networks.clone(),
            optimizer_steps: self.optimizers.iter().map(|(k, o)| (k.clone(), o.step)).collect(),
            history: self.history.clone(),
            solved,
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
        for (name, values) in solved_arrays {
            specs.push(ArraySpec::new(&name, Dtype::F32, values.len() as u64, 1));
            arrays.push(values);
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
        let header: Header<serde_json::Value> =
            serde_json::from_value(crate::config::migrate::checkpoint_header(file.metadata()))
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
        let solved = match header.solved {
            None => None,
            Some(part) => Some(Solved::read(&file, part, header.resolution).with_context(|| format!("{name}"))?),
        };
        Ok(Self {
            config,
            resolution: header.resolution,
            progress: header.progress,
            networks,
            optimizers,
            history: header.history,
            solved,
        })
    }

    /// nbf's clustered coded basis, where the recipe has solved one.
    pub fn codes(&self) -> Option<&ClusteredCode> {
        match &self.solved {
            Some(Solved::Coded(code)) => Some(code),
            _ => None,
        }
    }

    /// The neural recipe's basis, where it has solved one.
    pub fn neural(&self) -> Option<&NeuralBasis> {
        match &self.solved {
            Some(Solved::Neural(basis)) => Some(basis),
            _ => None,
        }
    }

    /// A network that must be there.
    pub fn network(&self, name: NetId) -> anyhow::Result<&Mlp> {
        self.networks.get(&name).with_context(|| format!("the checkpoint has no network {name}"))
    }
}

/// What a recipe solved that is not a network: a checkpoint keeps it beside them.
#[derive(Debug, Clone, PartialEq)]
pub enum Solved {
    /// nbf's clustered coded basis.
    Coded(ClusteredCode),
    /// The neural recipe's light-weighted basis.
    Neural(NeuralBasis),
}

/// How a checkpoint's header names its [`Solved`] part; its arrays hold the values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SolvedHeader {
    /// Record bytes and cluster count of a coded basis.
    Coded {
        /// Bytes of a vertex's record.
        record_len: u32,
        /// Clusters.
        clusters: usize,
    },
    /// A neural basis.
    Neural {
        /// Directions of the basis.
        directions: usize,
    },
}

impl Solved {
    /// Its header and its named arrays, as a checkpoint stores them.
    pub fn to_arrays(&self) -> (SolvedHeader, Vec<(String, Vec<f32>)>) {
        match self {
            Self::Coded(code) => (
                SolvedHeader::Coded { record_len: code.record_len, clusters: code.clusters.len() },
                code.checkpoint_arrays(),
            ),
            Self::Neural(basis) => (SolvedHeader::Neural { directions: basis.directions() }, basis.checkpoint_arrays()),
        }
    }

    /// Reads it back from `file`, checking every size against `header` and the
    /// resolution `n`.
    pub fn read(file: &DataFile, header: SolvedHeader, n: u32) -> anyhow::Result<Self> {
        match header {
            SolvedHeader::Coded { record_len, clusters } => {
                ClusteredCode::from_checkpoint(file, record_len, clusters, n).context("coded basis").map(Self::Coded)
            }
            SolvedHeader::Neural { directions } => {
                NeuralBasis::from_checkpoint(file, directions, n).context("neural basis").map(Self::Neural)
            }
        }
    }
}
