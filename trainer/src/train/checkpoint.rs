//! Checkpoints: every network, the optimizer state of the stage in progress and the
//! history, in one data file (`trainer/DATASET.md`, kind 3) written atomically after
//! every epoch. A finished run's checkpoint is the model `nbf export` reads.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, ensure};
use serde::{Deserialize, Serialize};

use super::config::TrainConfig;
use super::nets::Network;
use crate::datafile::{ArraySpec, DataFile, DataFileWriter, Dtype, Kind};

/// What one epoch measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// 1: autoencoders, 2: DPI.
    pub stage: u32,
    /// 1-based within the stage.
    pub epoch: u32,
    /// Mean training loss (MSE) over the epoch's steps.
    pub train_loss: f64,
    /// Validation MSE of the transfer reconstruction (stage 1) or of y (stage 2).
    pub val_loss: f64,
    /// Stage 1: validation MSE of the environment reconstruction. Stage 2: relative
    /// error of y on validation pairs, `sqrt(sum (y' - y)^2 / sum y^2)`.
    pub val_secondary: f64,
    /// Wall time of the epoch.
    pub seconds: f64,
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Progress {
    /// The stage in progress: 1, 2, or 3 when training is complete.
    pub stage: u32,
    /// Epochs of that stage completed.
    pub epochs_done: u32,
}

/// Adam's state for one group of networks.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerState {
    /// Steps taken.
    pub step: u64,
    /// First moments, flat in parameter order.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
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
    /// Networks by name (`light_encoder`, `transfer_decoder`, `shared_encoder`, `dpi`, ...).
    pub networks: BTreeMap<String, Network>,
    /// Optimizers of the stage in progress, by group name.
    pub optimizers: BTreeMap<String, OptimizerState>,
    /// Every epoch so far.
    pub history: Vec<EpochReport>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    config: TrainConfig,
    resolution: u32,
    progress: Progress,
    networks: BTreeMap<String, Network>,
    optimizer_steps: BTreeMap<String, u64>,
    history: Vec<EpochReport>,
}

impl Checkpoint {
    /// Writes the checkpoint to `path` (atomically: `path.tmp`, then rename).
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let header = Header {
            config: self.config.clone(),
            resolution: self.resolution,
            progress: self.progress,
            networks: self.networks.clone(),
            optimizer_steps: self.optimizers.iter().map(|(k, o)| (k.clone(), o.step)).collect(),
            history: self.history.clone(),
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
        let header: Header = serde_json::from_value(file.metadata().clone())
            .with_context(|| format!("{name}: bad checkpoint header"))?;
        let mut networks = header.networks;
        for (net_name, net) in &mut networks {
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
        Ok(Self {
            config: header.config,
            resolution: header.resolution,
            progress: header.progress,
            networks,
            optimizers,
            history: header.history,
        })
    }

    /// A network that must be there.
    pub fn network(&self, name: &str) -> anyhow::Result<&Network> {
        self.networks.get(name).with_context(|| format!("the checkpoint has no network {name}"))
    }
}
