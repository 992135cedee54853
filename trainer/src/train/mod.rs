//! `nbf train`, in two stages whose meaning depends on the recipe (`recipe/`, one
//! module each): nbf's coded recipe solves its clustered basis in stage 1 and has no
//! stage 2; the neural recipe solves its basis in stage 1 and trains its nonlinear
//! decoder in stage 2; the linear recipe and the paper's networks make their
//! representation networks in stage 1 (solved, or autoencoders trained on
//! reconstruction) and train the DPI network on `(z_L, z_T) -> y` in stage 2 with the
//! encoders frozen (here, shared by both). Everything random comes from the seed, per
//! stage and epoch, so a run resumed from a checkpoint continues exactly as if it had
//! never stopped.

pub mod checkpoint;
pub mod data;
pub mod memory;
pub mod recipe;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, ensure};
use burn::tensor::{Device, Tensor};
use nbf_format::Activation;

use self::checkpoint::{Checkpoint, EpochReport, Progress};
use self::data::{LightSet, Split, TransferSet, split};
use self::recipe::NetworkShapes;
use crate::config::{DpiTraining, Mode, Recipe, Stage, TrainConfig};
use crate::fit::mlp::{Adam, Mlp, OptimizerState, Trainable, cosine, dpi_pairs, rows_tensor, scalar, to_vec};
use crate::fit::neural::decoder::DecoderData;
use crate::fit::rng::{SplitMix, mix};

/// A network of a run, by its role; checkpoints store it by [`NetId::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetId {
    /// Environment encoder (separate).
    LightEncoder,
    /// Environment decoder (separate).
    LightDecoder,
    /// Transfer encoder (separate).
    TransferEncoder,
    /// Transfer decoder (separate).
    TransferDecoder,
    /// The one encoder of a shared model.
    SharedEncoder,
    /// The one decoder of a shared model.
    SharedDecoder,
    /// The DPI network (the neural recipe's feature layer).
    Dpi,
}

impl NetId {
    /// The name checkpoints store it under.
    pub fn name(self) -> &'static str {
        match self {
            Self::LightEncoder => "light_encoder",
            Self::LightDecoder => "light_decoder",
            Self::TransferEncoder => "transfer_encoder",
            Self::TransferDecoder => "transfer_decoder",
            Self::SharedEncoder => "shared_encoder",
            Self::SharedDecoder => "shared_decoder",
            Self::Dpi => "dpi",
        }
    }
}

impl std::fmt::Display for NetId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which network plays each role in a mode: the one home of that mapping (in shared
/// mode one autoencoder plays both the light's and the transfer's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roles {
    /// Makes environment latents.
    pub light_encoder: NetId,
    /// Reconstructs environments from their latents (stage 1 only).
    pub light_decoder: NetId,
    /// Makes transfer latents.
    pub transfer_encoder: NetId,
    /// Reconstructs transfer images from their latents (stage 1 only).
    pub transfer_decoder: NetId,
}

impl Roles {
    /// The networks of `mode`.
    pub fn of(mode: Mode) -> Self {
        match mode {
            Mode::Separate => Self {
                light_encoder: NetId::LightEncoder,
                light_decoder: NetId::LightDecoder,
                transfer_encoder: NetId::TransferEncoder,
                transfer_decoder: NetId::TransferDecoder,
            },
            Mode::Shared => Self {
                light_encoder: NetId::SharedEncoder,
                light_decoder: NetId::SharedDecoder,
                transfer_encoder: NetId::SharedEncoder,
                transfer_decoder: NetId::SharedDecoder,
            },
        }
    }

    /// The autoencoders stage 1 trains: (optimizer group, encoder, decoder).
    fn autoencoders(self) -> Vec<(&'static str, NetId, NetId)> {
        if self.light_encoder == self.transfer_encoder {
            vec![("shared", self.light_encoder, self.light_decoder)]
        } else {
            vec![
                ("light", self.light_encoder, self.light_decoder),
                ("transfer", self.transfer_encoder, self.transfer_decoder),
            ]
        }
    }
}

/// Fresh networks for `recipe` at resolution `n`: autoencoders (linear ones but for
/// the paper's networks) and the DPI network where the recipe trains one. The coded
/// and neural recipes replace them with their own in stage 1.
fn initial_networks(recipe: &Recipe, seed: u64, n: u32) -> BTreeMap<NetId, Mlp> {
    let texels = (n * n) as usize;
    let d = recipe.latent_dim();
    let NetworkShapes { encoder, dpi } = recipe.steps().initial_networks();
    let hidden = encoder.activation.activation();
    let mut enc_widths = vec![texels];
    enc_widths.extend(&encoder.hidden);
    enc_widths.push(d);
    let dec_widths: Vec<usize> = enc_widths.iter().rev().copied().collect();
    let mut rng = SplitMix::new(mix(seed ^ 0x1417));
    let mut nets = BTreeMap::new();
    for (_, enc, dec) in Roles::of(recipe.mode()).autoencoders() {
        nets.insert(enc, Mlp::new(&enc_widths, hidden, Activation::Identity, &mut rng));
        nets.insert(dec, Mlp::new(&dec_widths, hidden, Activation::Identity, &mut rng));
    }
    let Some((dpi, dot_product)) = dpi.filter(|(mlp, _)| !mlp.hidden.is_empty()) else {
        // No DPI network: y = z_L . z_T (blob format 1.2).
        return nets;
    };
    let mut dpi_widths = vec![2 * d];
    dpi_widths.extend(&dpi.hidden);
    dpi_widths.push(1);
    let mut dpi = Mlp::new(&dpi_widths, dpi.activation.activation(), Activation::Identity, &mut rng);
    if dot_product {
        // The MLP learns a correction to z_L . z_T, which starts at nothing.
        if let Some(last) = dpi.layers.last_mut() {
            last.weight.fill(0.0);
        }
    }
    nets.insert(NetId::Dpi, dpi);
    nets
}

/// The mean squared difference of two batches.
fn mse(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    (a - b).powf_scalar(2.0).mean()
}

/// A training run: its data, where it stands and its networks.
pub struct Run {
    state: Checkpoint,
    out_dir: PathBuf,
    transfer: TransferSet,
    lights: LightSet,
    transfer_split: Split,
    light_split: Split,
    device: Device,
    /// The neural recipe's decoder data (training rows, held-out rows), made once.
    neural_data: Option<[DecoderData; 2]>,
}

/// The latest checkpoint of a run in `dir` (rewritten after every epoch).
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.ckpt")
}

/// The finished model of a run in `dir`.
pub fn model_path(dir: &Path) -> PathBuf {
    dir.join("model.ckpt")
}

impl Run {
    /// A new run of `config` writing into `out_dir`.
    pub fn new(config: TrainConfig, out_dir: &Path) -> anyhow::Result<Self> {
        config.validate()?;
        let transfer = TransferSet::open(&config.transfer)?;
        let n = (transfer.texels() as f64).sqrt() as u32;
        ensure!(!transfer.is_empty(), "the transfer training set is empty");
        let channels = LightSet::open(&config.envs, config.recipe.light_input())?.len();
        memory::check(&config.recipe.steps().working_set(transfer.texels(), channels), n)?;
        let state = Checkpoint {
            networks: initial_networks(&config.recipe, config.seed, n),
            config,
            resolution: n,
            progress: Progress { stage: Stage::Representation, epochs_done: 0 },
            optimizers: BTreeMap::new(),
            history: Vec::new(),
            solved: None,
        };
        Self::with_state(state, transfer, out_dir)
    }

    /// Continues the run whose checkpoint is in `out_dir`.
    pub fn resume(out_dir: &Path) -> anyhow::Result<Self> {
        let path = checkpoint_path(out_dir);
        let state = Checkpoint::load(&path).with_context(|| format!("cannot resume from {}", path.display()))?;
        let transfer = TransferSet::open(&state.config.transfer)?;
        Self::with_state(state, transfer, out_dir)
    }

    fn with_state(state: Checkpoint, transfer: TransferSet, out_dir: &Path) -> anyhow::Result<Self> {
        let config = &state.config;
        let lights = LightSet::open(&config.envs, config.recipe.light_input())?;
        ensure!(
            lights.texels == transfer.texels(),
            "environment maps ({} texels) and bakes ({} texels) differ in resolution",
            lights.texels,
            transfer.texels()
        );
        ensure!(!lights.is_empty(), "the environment training set is empty");
        let mut transfer_split = split(transfer.len(), config.val_fraction, config.seed ^ 0x7a5);
        if let Some(max) = config.max_training_images {
            transfer_split.train = sample(&transfer_split.train, max);
        }
        // Environment maps split whole (their three channels together).
        let maps = split(lights.len() / 3, config.val_fraction, config.seed ^ 0x11);
        let channels =
            |maps: Vec<usize>| -> Vec<usize> { maps.into_iter().flat_map(|m| [3 * m, 3 * m + 1, 3 * m + 2]).collect() };
        let light_split = Split { train: channels(maps.train), validation: channels(maps.validation) };
        ensure!(
            !transfer_split.train.is_empty() && !light_split.train.is_empty(),
            "nothing left to train on after the validation split"
        );
        std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
        Ok(Self {
            state,
            out_dir: out_dir.to_path_buf(),
            transfer,
            lights,
            transfer_split,
            light_split,
            device: crate::fit::device::training_device(),
            neural_data: None,
        })
    }

    /// Trains until done, or until `max_epochs` more epochs have run (to test
    /// resumption). Returns the final state.
    pub fn train(mut self, max_epochs: Option<u32>) -> anyhow::Result<Checkpoint> {
        let mut budget = max_epochs.unwrap_or(u32::MAX);
        let config = self.state.config.clone();
        eprintln!(
            "training the {} recipe ({:?}): {} transfer images ({} held out), {} environment channels ({} held out), N = {}, D = {}",
            config.recipe.kind(),
            config.recipe.mode(),
            self.transfer.len(),
            self.transfer_split.validation.len(),
            self.lights.len(),
            self.light_split.validation.len(),
            self.state.resolution,
            config.recipe.latent_dim()
        );
        loop {
            let Progress { stage, epochs_done } = self.state.progress;
            if stage == Stage::Finished {
                break;
            }
            if epochs_done >= config.recipe.epochs(stage) {
                self.next_stage();
            } else if budget == 0 {
                break;
            } else {
                config.recipe.steps().epoch(&mut self, stage)?;
                budget -= 1;
            }
        }
        if self.state.progress.is_finished() {
            self.state.save(&model_path(&self.out_dir))?;
            self.state.save(&checkpoint_path(&self.out_dir))?;
        }
        Ok(self.state)
    }

    fn next_stage(&mut self) {
        self.state.progress = Progress { stage: self.state.progress.stage.next(), epochs_done: 0 };
        self.state.optimizers.clear();
    }

    fn epoch_rng(&self) -> SplitMix {
        let p = self.state.progress;
        SplitMix::new(mix(self.state.config.seed ^ (u64::from(p.stage.number()) << 40) ^ u64::from(p.epochs_done)))
    }

    fn trainable(&self, name: NetId) -> anyhow::Result<Trainable> {
        Ok(Trainable::new(self.state.network(name)?, &self.device, true))
    }

    fn adam(&self, group: &str, params: &[&Tensor<2>]) -> anyhow::Result<Adam> {
        let inner = self.device.clone().inner();
        match self.state.optimizers.get(group) {
            Some(o) => Adam::restore(params, o.step, &o.m, &o.v, &inner),
            None => Ok(Adam::new(params, &inner)),
        }
    }

    fn store(&mut self, group: &str, adam: &Adam, nets: &[(NetId, &Trainable)]) -> anyhow::Result<()> {
        for (name, t) in nets {
            self.state.networks.insert(*name, t.to_network()?);
        }
        let (m, v) = adam.moments()?;
        self.state.optimizers.insert(group.to_string(), OptimizerState { step: adam.step, m, v });
        Ok(())
    }

    fn finish_epoch(&mut self, report: EpochReport) -> anyhow::Result<()> {
        let recipe = &self.state.config.recipe;
        let total = recipe.epochs(report.stage);
        let [what, a, b] = recipe.steps().report_labels(report.stage);
        eprintln!(
            "stage {} ({what}) epoch {}/{total}: train {:.3e}, {a} {:.3e}, {b} {:.4} ({:.1} s)",
            report.stage, report.epoch, report.train_loss, report.val_loss, report.val_secondary, report.seconds
        );
        self.state.progress.epochs_done += 1;
        self.state.history.push(report);
        self.state.save(&checkpoint_path(&self.out_dir))
    }

    fn inference(&self, name: NetId) -> anyhow::Result<Trainable> {
        Ok(Trainable::new(self.state.network(name)?, &self.device.clone().inner(), false))
    }

    fn reconstruction_mse(&self, encoder: NetId, decoder: NetId, rows: Vec<f32>) -> anyhow::Result<f64> {
        if rows.is_empty() {
            return Ok(f64::NAN);
        }
        let device = self.device.clone().inner();
        let x = rows_tensor(rows, self.transfer.texels(), &device);
        let r = self.inference(decoder)?.forward(self.inference(encoder)?.forward(x.clone()));
        scalar(mse(r, x))
    }

    /// Reconstruction MSE of held-out transfer images and environment channels.
    fn validation_reconstruction(&self) -> anyhow::Result<(f64, f64)> {
        let roles = Roles::of(self.state.config.recipe.mode());
        let val_t = sample(&self.transfer_split.validation, 2048);
        let transfer_rows = self.transfer.rows(&val_t)?;
        let val_transfer = self.reconstruction_mse(roles.transfer_encoder, roles.transfer_decoder, transfer_rows)?;
        let light_rows = self.lights.gather(&self.lights.inputs, &self.light_split.validation);
        let val_light = self.reconstruction_mse(roles.light_encoder, roles.light_decoder, light_rows)?;
        Ok((val_transfer, val_light))
    }

    /// Encoder inputs and integration weights of `channels`, or of new lights made from
    /// them when the config makes lights on the fly.
    fn light_batch(&self, channels: &[usize], rng: &mut SplitMix) -> (Vec<f32>, Vec<f32>) {
        let recipe = &self.state.config.recipe;
        if let Some(p) = recipe.sun_probability() {
            self.lights.augmented(channels, &self.light_split.train, p, recipe.light_input(), rng)
        } else {
            (self.lights.gather(&self.lights.inputs, channels), self.lights.gather(&self.lights.weights, channels))
        }
    }

    fn stage2_epoch(&mut self, s2: &DpiTraining, dot: bool) -> anyhow::Result<()> {
        let start = Instant::now();
        let Roles { light_encoder: light_name, transfer_encoder: transfer_name, .. } =
            Roles::of(self.state.config.recipe.mode());
        let mut dpi = self.trainable(NetId::Dpi)?;
        let mut adam = self.adam("dpi", &dpi.params.iter().collect::<Vec<_>>())?;
        // Frozen: the principal encoders are already what y wants (trained along on y
        // with Adam, they only got worse: trainer/README.md).
        let light_encoder = Trainable::new(self.state.network(light_name)?, &self.device, false);
        let transfer_encoder = Trainable::new(self.state.network(transfer_name)?, &self.device, false);
        let mut rng = self.epoch_rng();
        let steps = u64::from(s2.steps_per_epoch);
        let total_steps = steps * u64::from(s2.epochs);
        let first_step = steps * u64::from(self.state.progress.epochs_done);
        let progress = crate::io::progress::bar(steps, "stage 2");
        let mut loss_sum = 0.0;
        let pick = |from: &[usize], count: usize, rng: &mut SplitMix| -> Vec<usize> {
            (0..count).map(|_| from[(rng.next_u64() % from.len() as u64) as usize]).collect()
        };
        let texels = self.transfer.texels();
        for s in 0..steps {
            let lr = cosine(s2.learning_rate, s2.final_learning_rate, first_step + s, total_steps);
            let vertices = pick(&self.transfer_split.train, s2.vertices_per_step, &mut rng);
            let channels = pick(&self.light_split.train, s2.channels_per_step, &mut rng);
            let t = rows_tensor(self.transfer.rows(&vertices)?, texels, &self.device);
            let (x, w) = self.light_batch(&channels, &mut rng);
            let (x, w) = (rows_tensor(x, texels, &self.device), rows_tensor(w, texels, &self.device));
            let target = t.clone().matmul(w.transpose()).reshape([vertices.len() * channels.len(), 1]);
            let (zl, zt) = (light_encoder.forward(x), transfer_encoder.forward(t));
            let loss = mse(dpi_pairs(&dpi, zl, zt, dot), target);
            let grads = loss.backward();
            let value = scalar(loss)?;
            ensure!(value.is_finite(), "training diverged (loss {value}) at stage 2 step {s}; lower the learning rate");
            adam.update(&mut dpi.params.iter_mut().collect::<Vec<_>>(), &grads, lr);
            loss_sum += value;
            progress.set_message(format!("loss {value:.3e}"));
            progress.inc(1);
        }
        progress.finish_and_clear();
        self.store("dpi", &adam, &[(NetId::Dpi, &dpi)])?;
        // Validation: held-out vertices under held-out maps (every channel).
        let val_vertices = sample(&self.transfer_split.validation, 1024);
        let (mut sq_err, mut sq_ref) = (0.0, 0.0);
        let mut val_loss = f64::NAN;
        if !val_vertices.is_empty() && !self.light_split.validation.is_empty() {
            let device = self.device.clone().inner();
            let channels = &self.light_split.validation;
            let t = rows_tensor(self.transfer.rows(&val_vertices)?, texels, &device);
            let x = rows_tensor(self.lights.gather(&self.lights.inputs, channels), texels, &device);
            let w = rows_tensor(self.lights.gather(&self.lights.weights, channels), texels, &device);
            let target = to_vec(t.clone().matmul(w.transpose()))?;
            let zl = self.inference(light_name)?.forward(x);
            let zt = self.inference(transfer_name)?.forward(t);
            let predicted = to_vec(dpi_pairs(&self.inference(NetId::Dpi)?, zl, zt, dot))?;
            for (p, t) in predicted.iter().zip(&target) {
                sq_err += f64::from(p - t).powi(2);
                sq_ref += f64::from(*t).powi(2);
            }
            val_loss = sq_err / target.len() as f64;
        }
        self.finish_epoch(EpochReport {
            stage: Stage::Dpi,
            epoch: self.state.progress.epochs_done + 1,
            train_loss: loss_sum / steps.max(1) as f64,
            val_loss,
            val_secondary: (sq_err / sq_ref).sqrt(),
            seconds: start.elapsed().as_secs_f64(),
        })
    }
}

/// At most `count` of `rows`, evenly spaced (deterministic).
pub(crate) fn sample(rows: &[usize], count: usize) -> Vec<usize> {
    if rows.len() <= count {
        return rows.to_vec();
    }
    (0..count).map(|i| rows[i * rows.len() / count]).collect()
}
