//! What a recipe's epoch receives and gives back. The run hands each epoch an
//! [`Epoch`]: the training data ([`Work`]) and where the run stands (its checkpoint,
//! read-only); the recipe returns what it [`Fitted`] and its report, which the run
//! keeps, prints and checkpoints. A recipe calls nothing back on the run: one way, run to recipe.

use std::any::Any;
use std::cell::RefCell;
use std::collections::BTreeMap;

use anyhow::Context as _;
use burn::tensor::{Device, Tensor};

use super::checkpoint::{Checkpoint, Solved};
use super::data::{LightSet, Split, TransferSet};
use super::{NetId, Roles, mse};
use crate::fit::coded::{CHUNK, FitData};
use crate::fit::metric::LightMetric;
use crate::fit::mlp::{Adam, Mlp, OptimizerState, Trainable, rows_tensor, scalar};
use crate::fit::rng::{SplitMix, mix};

/// The data a run trains on, split; what every epoch reads.
pub struct Work {
    /// The transfer images of the training objects (memory-mapped bakes).
    pub transfer: TransferSet,
    /// The training environment channels: encoder inputs and integration weights.
    pub lights: LightSet,
    /// Transfer images for training and held out.
    pub transfer_split: Split,
    /// Environment channels for training and held out (maps split whole).
    pub light_split: Split,
    /// Where training runs.
    pub device: Device,
    /// What a recipe keeps from one epoch to the next beside its checkpoint, made
    /// again after a resume (the neural recipe's decoder data).
    kept: RefCell<Option<Box<dyn Any>>>,
}

impl Work {
    /// The data of a run, nothing kept yet.
    pub fn new(transfer: TransferSet, lights: LightSet, transfer_split: Split, light_split: Split) -> Self {
        let device = crate::fit::device::training_device();
        Self { transfer, lights, transfer_split, light_split, device, kept: RefCell::new(None) }
    }

    /// What a recipe kept of type `T`, taken (`None` when nothing of that type is).
    pub fn take_kept<T: 'static>(&self) -> Option<T> {
        let kept = self.kept.borrow_mut().take()?;
        kept.downcast::<T>().ok().map(|b| *b)
    }

    /// Keeps `value` for a later epoch, in place of what was kept.
    pub fn keep<T: 'static>(&self, value: T) {
        *self.kept.borrow_mut() = Some(Box::new(value));
    }

    /// `fit` on the transfer images `rows` of the training set (streamed by chunks, a
    /// progress bar for `passes` passes), their area weights and the light `metric`.
    pub fn fit_rows<T>(
        &self,
        rows: &[usize],
        label: &str,
        passes: usize,
        metric: &LightMetric,
        fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let all_areas = self.transfer.area_weights()?;
        let areas: Vec<f32> = rows.iter().map(|&r| all_areas[r]).collect();
        let progress = crate::io::progress::bar((rows.len().div_ceil(CHUNK) * passes) as u64, label);
        let chunk = |at: usize| -> anyhow::Result<Option<Vec<f32>>> {
            if at >= rows.len() {
                return Ok(None);
            }
            progress.inc(1);
            self.transfer.rows(&rows[at..(at + CHUNK).min(rows.len())]).map(Some)
        };
        let texels = self.transfer.texels();
        let out = fit(&FitData { rows: &chunk, areas: &areas, metric, texels });
        progress.finish_and_clear();
        out
    }

    /// `fit` on the training split's transfer images (streamed by chunks, a progress
    /// bar for `passes` passes over them), their area weights and the training lights'
    /// metric.
    pub fn fit_training_rows<T>(
        &self,
        label: &str,
        passes: usize,
        fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let metric = self.training_light_metric()?;
        self.fit_rows(&self.transfer_split.train, label, passes, &metric, fit)
    }

    /// `E[w w^T]` of the training channels: the light metric every basis is fitted in.
    pub fn training_light_metric(&self) -> anyhow::Result<LightMetric> {
        let channels = &self.light_split.train;
        LightMetric::of_lights(&self.lights.gather(&self.lights.weights, channels), self.transfer.texels())
    }
}

/// One epoch's arguments: the data and the run's checkpoint as it stands.
pub struct Epoch<'r> {
    /// The data.
    pub work: &'r Work,
    /// Where the run stands: its networks, optimizers, solved parts and history.
    pub state: &'r Checkpoint,
}

impl Epoch<'_> {
    /// 1-based number of this epoch within its stage.
    pub fn number(&self) -> u32 {
        self.state.progress.epochs_done + 1
    }

    /// The random draws of this epoch: from the seed, the stage and the epoch, so that a
    /// resumed run draws what it would have.
    pub fn rng(&self) -> SplitMix {
        let p = self.state.progress;
        SplitMix::new(mix(self.state.config.seed ^ (u64::from(p.stage.number()) << 40) ^ u64::from(p.epochs_done)))
    }

    /// The checkpoint's network `name` on the training device, to train.
    pub fn trainable(&self, name: NetId) -> anyhow::Result<Trainable> {
        Ok(Trainable::new(self.state.network(name)?, &self.work.device, true))
    }

    /// `net` for inference only.
    pub fn inference(&self, net: &Mlp) -> Trainable {
        Trainable::new(net, &self.work.device.clone().inner(), false)
    }

    /// Adam for `params`, its moments restored from the checkpoint's `group`.
    pub fn adam(&self, group: &str, params: &[&Tensor<2>]) -> anyhow::Result<Adam> {
        let inner = self.work.device.clone().inner();
        match self.state.optimizers.get(group) {
            Some(o) => Adam::restore(params, o.step, &o.m, &o.v, &inner),
            None => Ok(Adam::new(params, &inner)),
        }
    }

    fn reconstruction_mse(&self, encoder: &Mlp, decoder: &Mlp, rows: Vec<f32>) -> anyhow::Result<f64> {
        if rows.is_empty() {
            return Ok(f64::NAN);
        }
        let device = self.work.device.clone().inner();
        let x = rows_tensor(rows, self.work.transfer.texels(), &device);
        let r = self.inference(decoder).forward(self.inference(encoder).forward(x.clone()));
        scalar(mse(r, x))
    }

    /// Reconstruction MSE of held-out transfer images and environment channels by the
    /// autoencoders of `fitted`.
    pub fn validation_reconstruction(&self, fitted: &Fitted) -> anyhow::Result<(f64, f64)> {
        let work = self.work;
        let roles = Roles::of(self.state.config.recipe.mode());
        let val_t = super::sample(&work.transfer_split.validation, 2048);
        let transfer_rows = work.transfer.rows(&val_t)?;
        let (encoder, decoder) = (fitted.network(roles.transfer_encoder)?, fitted.network(roles.transfer_decoder)?);
        let val_transfer = self.reconstruction_mse(encoder, decoder, transfer_rows)?;
        let light_rows = work.lights.gather(&work.lights.inputs, &work.light_split.validation);
        let (encoder, decoder) = (fitted.network(roles.light_encoder)?, fitted.network(roles.light_decoder)?);
        let val_light = self.reconstruction_mse(encoder, decoder, light_rows)?;
        Ok((val_transfer, val_light))
    }

    /// Encoder inputs and integration weights of `channels`, or of new lights made from
    /// them when the recipe makes lights on the fly.
    pub fn light_batch(&self, channels: &[usize], rng: &mut SplitMix) -> (Vec<f32>, Vec<f32>) {
        let (work, recipe) = (self.work, &self.state.config.recipe);
        if let Some(p) = recipe.sun_probability() {
            work.lights.augmented(channels, &work.light_split.train, p, recipe.light_input(), rng)
        } else {
            (work.lights.gather(&work.lights.inputs, channels), work.lights.gather(&work.lights.weights, channels))
        }
    }
}

/// What an epoch fitted, for the run to keep: its networks and optimizer states after
/// the epoch, a solved part, and its report.
pub struct Fitted {
    /// The run's networks after this epoch (those it did not touch as they were).
    pub networks: BTreeMap<NetId, Mlp>,
    /// The optimizers' states after this epoch, by group.
    pub optimizers: BTreeMap<String, OptimizerState>,
    /// A solved part (a basis), in place of the checkpoint's; `None` keeps it.
    pub solved: Option<Solved>,
}

impl Fitted {
    /// The run as it stands: its networks and optimizers, its solved part kept.
    pub fn unchanged(epoch: &Epoch<'_>) -> Self {
        Self { networks: epoch.state.networks.clone(), optimizers: epoch.state.optimizers.clone(), solved: None }
    }

    /// Network `name` after this epoch.
    pub fn network(&self, name: NetId) -> anyhow::Result<&Mlp> {
        self.networks.get(&name).with_context(|| format!("the run has no network {name}"))
    }

    /// Keeps `nets` as trained, and `adam`'s state as `group`'s.
    pub fn store(&mut self, group: &str, adam: &Adam, nets: &[(NetId, &Trainable)]) -> anyhow::Result<()> {
        for (name, t) in nets {
            self.networks.insert(*name, t.to_network()?);
        }
        let (m, v) = adam.moments()?;
        self.optimizers.insert(group.to_string(), OptimizerState { step: adam.step, m, v });
        Ok(())
    }
}
