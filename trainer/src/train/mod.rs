//! `nbf train`, in two stages whose meaning depends on the recipe: nbf's coded recipe
//! solves its clustered basis in stage 1 and has no stage 2 (`coded.rs`); the neural
//! recipe solves its basis in stage 1 and trains its nonlinear decoder in stage 2
//! (`neural.rs`); the linear recipe and the paper's networks make their
//! representation networks in stage 1 (solved, or autoencoders trained on
//! reconstruction) and train the DPI network on `(z_L, z_T) -> y` in stage 2 with the
//! encoders frozen. Everything random comes from the seed, per stage and epoch, so a
//! run resumed from a checkpoint continues exactly as if it had never stopped.

pub mod checkpoint;
mod coded;
pub mod data;
mod neural;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, ensure};
use burn::tensor::{Device, Tensor};
use nbf_format::Activation;

use self::checkpoint::{Checkpoint, EpochReport, Progress};
use self::data::{LightSet, Split, TransferSet, split};
use crate::config::{DpiTraining, MlpConfig, Mode, NetworksRecipe, Recipe, Stage, TrainConfig};
use crate::fit::nets::{Adam, Network, OptimizerState, Trainable, cosine, dpi_pairs, rows_tensor, scalar, to_vec};
use crate::fit::neural::DecoderData;
use crate::fit::principal::{leading_subspace, second_moment, transpose_times};
use crate::fit::rng::{SplitMix, mix, shuffle};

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
fn initial_networks(recipe: &Recipe, seed: u64, n: u32) -> BTreeMap<NetId, Network> {
    let texels = (n * n) as usize;
    let d = recipe.latent_dim();
    let (encoder, dpi) = match recipe {
        Recipe::Networks(r) => (r.encoder.clone(), Some((r.dpi.hidden.clone(), r.dpi.activation, r.dpi.dot_product))),
        Recipe::Linear(r) => (MlpConfig::default(), Some((r.dpi.hidden.clone(), r.dpi.activation, true))),
        Recipe::Coded(_) | Recipe::Neural(_) => (MlpConfig::default(), None),
    };
    let hidden = encoder.activation.activation();
    let mut enc_widths = vec![texels];
    enc_widths.extend(&encoder.hidden);
    enc_widths.push(d);
    let dec_widths: Vec<usize> = enc_widths.iter().rev().copied().collect();
    let mut rng = SplitMix::new(mix(seed ^ 0x1417));
    let mut nets = BTreeMap::new();
    for (_, enc, dec) in Roles::of(recipe.mode()).autoencoders() {
        nets.insert(enc, Network::new(&enc_widths, hidden, Activation::Identity, &mut rng));
        nets.insert(dec, Network::new(&dec_widths, hidden, Activation::Identity, &mut rng));
    }
    let Some((dpi_hidden, activation, dot_product)) = dpi.filter(|(hidden, ..)| !hidden.is_empty()) else {
        // No DPI network: y = z_L . z_T (blob format 1.2).
        return nets;
    };
    let mut dpi_widths = vec![2 * d];
    dpi_widths.extend(&dpi_hidden);
    dpi_widths.push(1);
    let mut dpi = Network::new(&dpi_widths, activation.activation(), Activation::Identity, &mut rng);
    if dot_product {
        // The MLP learns a correction to z_L . z_T, which starts at nothing.
        if let Some(last) = dpi.layers.last_mut() {
            last.weight.fill(0.0);
        }
    }
    nets.insert(NetId::Dpi, dpi);
    nets
}

fn mse(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    (a - b).powf_scalar(2.0).mean()
}

/// A stage-1 autoencoder on the training device with its optimizer.
struct Autoencoder {
    group: &'static str,
    names: (NetId, NetId),
    encoder: Trainable,
    decoder: Trainable,
    adam: Adam,
}

impl Autoencoder {
    fn step(&mut self, x: Tensor<2>, lr: f64) -> anyhow::Result<f64> {
        let z = self.encoder.forward(x.clone());
        let loss = mse(self.decoder.forward(z), x);
        let grads = loss.backward();
        let value = scalar(loss)?;
        let mut params: Vec<&mut Tensor<2>> =
            self.encoder.params.iter_mut().chain(self.decoder.params.iter_mut()).collect();
        self.adam.update(&mut params, &grads, lr);
        Ok(value)
    }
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
        let state = Checkpoint {
            networks: initial_networks(&config.recipe, config.seed, n),
            config,
            resolution: n,
            progress: Progress { stage: Stage::Representation, epochs_done: 0 },
            optimizers: BTreeMap::new(),
            history: Vec::new(),
            codes: None,
            neural: None,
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
                match (&config.recipe, stage) {
                    (Recipe::Coded(r), Stage::Representation) => self.stage1_coded(r)?,
                    (Recipe::Neural(r), Stage::Representation) => self.stage1_neural(r)?,
                    (Recipe::Neural(r), _) => self.neural_epoch(r)?,
                    (Recipe::Linear(_), Stage::Representation) => self.stage1_principal()?,
                    (Recipe::Networks(r), Stage::Representation) => self.stage1_epoch(r)?,
                    (Recipe::Linear(r), _) => self.stage2_epoch(&r.dpi_training, true)?,
                    (Recipe::Networks(r), _) => self.stage2_epoch(&r.dpi_training, r.dpi.dot_product)?,
                    (Recipe::Coded(_), _) => anyhow::bail!("the coded recipe has no stage {stage}"),
                }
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
        let (what, a, b) = match (recipe, report.stage) {
            (Recipe::Neural(_), Stage::Representation) => {
                ("light-weighted basis", "val error of y (light metric)", "relative to the linear model")
            }
            (Recipe::Neural(_), _) => ("decoder", "val error of y (light metric)", "relative to the linear model"),
            (Recipe::Coded(_), _) => {
                ("clustered light-weighted basis", "val y relative error (coded latents)", "with float latents")
            }
            (_, Stage::Representation) => ("autoencoders", "val transfer MSE", "val env MSE"),
            _ => ("DPI", "val y MSE", "val y relative error"),
        };
        eprintln!(
            "stage {} ({what}) epoch {}/{total}: train {:.3e}, {a} {:.3e}, {b} {:.4} ({:.1} s)",
            report.stage, report.epoch, report.train_loss, report.val_loss, report.val_secondary, report.seconds
        );
        self.state.progress.epochs_done += 1;
        self.state.history.push(report);
        self.state.save(&checkpoint_path(&self.out_dir))
    }

    fn stage1_epoch(&mut self, recipe: &NetworksRecipe) -> anyhow::Result<()> {
        let start = Instant::now();
        let s1 = &recipe.encoder_training;
        let mut rng = self.epoch_rng();
        let mut transfer_rows = self.transfer_split.train.clone();
        shuffle(&mut transfer_rows, &mut rng);
        let mut light_rows: Vec<usize> =
            (0..s1.env_passes_per_epoch).flat_map(|_| self.light_split.train.clone()).collect();
        shuffle(&mut light_rows, &mut rng);
        let transfer_batches: Vec<&[usize]> = transfer_rows.chunks(s1.batch_size).collect();
        let light_batches: Vec<&[usize]> = light_rows.chunks(s1.env_batch_size).collect();
        let (nt, nl) = (transfer_batches.len() as u64, light_batches.len() as u64);
        let steps = nt + nl;
        let total_steps = steps * u64::from(s1.epochs);
        let first_step = steps * u64::from(self.state.progress.epochs_done);

        let mut aes = Vec::new();
        for (group, enc, dec) in Roles::of(recipe.mode).autoencoders() {
            let encoder = self.trainable(enc)?;
            let decoder = self.trainable(dec)?;
            let params: Vec<&Tensor<2>> = encoder.params.iter().chain(&decoder.params).collect();
            let adam = self.adam(group, &params)?;
            aes.push(Autoencoder { group, names: (enc, dec), encoder, decoder, adam });
        }
        // Separate: environment batches train the first autoencoder, transfer batches
        // the second. Shared: both train the one.
        let (light_ae, transfer_ae) = (0, aes.len() - 1);
        let texels = self.transfer.texels();
        let progress = crate::io::progress::bar(steps, "stage 1");
        let (mut done_t, mut done_l, mut loss_sum) = (0u64, 0u64, 0.0);
        for s in 0..steps {
            let lr = cosine(s1.learning_rate, s1.final_learning_rate, first_step + s, total_steps);
            // Environment batches spread evenly among the transfer batches.
            let light_turn = done_l < nl && (done_t >= nt || done_l * steps < (s + 1) * nl);
            let loss = if light_turn {
                let rows = self.light_batch(light_batches[done_l as usize], &mut rng).0;
                done_l += 1;
                aes[light_ae].step(rows_tensor(rows, texels, &self.device), lr)?
            } else {
                let rows = self.transfer.rows(transfer_batches[done_t as usize])?;
                done_t += 1;
                let l = aes[transfer_ae].step(rows_tensor(rows, texels, &self.device), lr)?;
                loss_sum += l;
                l
            };
            ensure!(loss.is_finite(), "training diverged (loss {loss}) at stage 1 step {s}; lower the learning rate");
            progress.set_message(format!("loss {loss:.3e}"));
            progress.inc(1);
        }
        progress.finish_and_clear();
        for ae in &aes {
            self.store(ae.group, &ae.adam, &[(ae.names.0, &ae.encoder), (ae.names.1, &ae.decoder)])?;
        }
        let (val_transfer, val_light) = self.validation_reconstruction()?;
        self.finish_epoch(EpochReport {
            stage: Stage::Representation,
            epoch: self.state.progress.epochs_done + 1,
            train_loss: loss_sum / nt.max(1) as f64,
            val_loss: val_transfer,
            val_secondary: val_light,
            seconds: start.elapsed().as_secs_f64(),
        })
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

    /// Stage 1 for linear autoencoders, solved: the principal subspace of the
    /// training images (the transfer images in separate mode, both kinds weighted
    /// equally in shared mode). Latents are coordinates divided by N, so that light
    /// and transfer latents are both of order 1 and `z_L . z_T` is `y` wherever the
    /// basis holds the transfer image. The separate light encoder is the projection
    /// onto the transfer basis: for the dot product that is the least-squares optimum
    /// given the transfer latents, while an environment map's own 64-dimensional
    /// subspace cannot hold a sun at an arbitrary place (docs/RESULTS.md, "The
    /// linear recipe's DPI correction").
    /// The solve is stage 1's one epoch.
    fn stage1_principal(&mut self) -> anyhow::Result<()> {
        let start = Instant::now();
        let config = self.state.config.clone();
        let mode = config.recipe.mode();
        let (d, texels) = (config.recipe.latent_dim(), self.transfer.texels());
        let n = f64::from(self.state.resolution) as f32;
        let chunk = 2048;
        let light_chunks = if mode == Mode::Shared { self.light_split.train.len().div_ceil(chunk) } else { 0 };
        let progress = crate::io::progress::bar(
            (self.transfer_split.train.len().div_ceil(chunk) + light_chunks) as u64,
            "stage 1 (principal subspace)",
        );
        let transfer_moment = second_moment(texels, |i| {
            progress.inc(1);
            self.transfer_split.train.chunks(chunk).nth(i).map(|rows| self.transfer.rows(rows)).transpose()
        })?;
        let light_moment = || {
            second_moment(texels, |i| {
                progress.inc(1);
                Ok(self
                    .light_split
                    .train
                    .chunks(chunk)
                    .nth(i)
                    .map(|rows| self.lights.gather(&self.lights.inputs, rows)))
            })
        };
        let seed = mix(config.seed ^ 0x9c1);
        // Encoder `B^T / N` (`[D, texels]`) and decoder `B N` of the basis `b` (`[texels, D]`).
        let encoder =
            |b: &[f32]| -> Vec<f32> { (0..d * texels).map(|i| b[(i % texels) * d + i / texels] / n).collect() };
        let decoder = |b: &[f32]| -> Vec<f32> { b.iter().map(|v| v * n).collect() };
        fn set(networks: &mut BTreeMap<NetId, Network>, name: NetId, weight: Vec<f32>) -> anyhow::Result<()> {
            let net = networks.get_mut(&name).with_context(|| format!("network {name} is missing from the run"))?;
            ensure!(net.layers.len() == 1, "the linear recipe needs one-layer encoders and decoders");
            net.layers[0].weight = weight;
            net.layers[0].bias.fill(0.0);
            Ok(())
        }
        let roles = Roles::of(mode);
        let networks = [roles.transfer_encoder, roles.light_encoder, roles.transfer_decoder, roles.light_decoder];
        let moment = match mode {
            Mode::Separate => transfer_moment.clone(),
            Mode::Shared => transfer_moment.iter().zip(&light_moment()?).map(|(a, b)| a + b).collect(),
        };
        progress.finish_and_clear();
        let basis = leading_subspace(&moment, texels, d, seed)?;
        for (i, name) in networks.into_iter().enumerate() {
            let weight = if i < 2 { encoder(&basis) } else { decoder(&basis) };
            set(&mut self.state.networks, name, weight)?;
        }
        let (val_transfer, val_light) = self.validation_reconstruction()?;
        // Training reconstruction MSE from the second moment: (tr G - tr B^T G B) / texels.
        let captured =
            transpose_times(&basis, &transpose_times(&transfer_moment, &basis, texels, texels, d), texels, d, d);
        let trace = (0..texels).map(|t| f64::from(transfer_moment[t * texels + t])).sum::<f64>();
        let train_loss = (trace - (0..d).map(|j| f64::from(captured[j * d + j])).sum::<f64>()) / texels as f64;
        self.finish_epoch(EpochReport {
            stage: Stage::Representation,
            epoch: 1,
            train_loss,
            val_loss: val_transfer,
            val_secondary: val_light,
            seconds: start.elapsed().as_secs_f64(),
        })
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
fn sample(rows: &[usize], count: usize) -> Vec<usize> {
    if rows.len() <= count {
        return rows.to_vec();
    }
    (0..count).map(|i| rows[i * rows.len() / count]).collect()
}
