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
pub mod epoch;
pub mod memory;
pub mod recipe;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, ensure};
use burn::tensor::Tensor;
use nbf_format::Activation;

use self::checkpoint::{Checkpoint, EpochReport, Progress};
use self::data::{LightSet, Split, TransferSet, split};
use self::epoch::{Epoch, Fitted, Work};
use self::recipe::NetworkShapes;
use crate::config::{Mode, Recipe, Stage, TrainConfig};
use crate::fit::mlp::Mlp;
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

/// A training run: its data, where it stands and where it writes. Its own code is
/// this module's: it hands each epoch to the recipe ([`epoch::Epoch`]) and keeps what
/// the recipe fitted.
pub struct Run {
    state: Checkpoint,
    out_dir: PathBuf,
    work: Work,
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
            work: Work::new(transfer, lights, transfer_split, light_split),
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
            self.work.transfer.len(),
            self.work.transfer_split.validation.len(),
            self.work.lights.len(),
            self.work.light_split.validation.len(),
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
                let (fitted, report) = config.recipe.steps().epoch(&Epoch { work: &self.work, state: &self.state })?;
                self.keep(fitted, report)?;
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

    /// Keeps what an epoch fitted, prints its report and checkpoints the run.
    fn keep(&mut self, fitted: Fitted, report: EpochReport) -> anyhow::Result<()> {
        self.state.networks = fitted.networks;
        self.state.optimizers = fitted.optimizers;
        if let Some(solved) = fitted.solved {
            self.state.solved = Some(solved);
        }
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
}

/// At most `count` of `rows`, evenly spaced (deterministic).
pub(crate) fn sample(rows: &[usize], count: usize) -> Vec<usize> {
    if rows.len() <= count {
        return rows.to_vec();
    }
    (0..count).map(|i| rows[i * rows.len() / count]).collect()
}
