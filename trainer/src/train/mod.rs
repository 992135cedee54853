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
use serde::{Deserialize, Serialize};

use self::checkpoint::{Checkpoint, EpochReport, Progress};
use self::data::{LightSet, Split, TransferSet, split};
use self::epoch::{Epoch, Fitted, Work};
use self::recipe::{NetworkShapes, Recipe};
use crate::config::{Mode, Stage, migrate};
use crate::fit::mlp::Mlp;
use crate::fit::rng::{SplitMix, mix};

/// Everything `nbf train` needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of initialization, splits and batches.
    pub seed: u64,
    /// Bake files of the training objects (relative paths: to the working directory).
    pub transfer: Vec<PathBuf>,
    /// Environment set files (`nbf envs`).
    pub envs: Vec<PathBuf>,
    /// Fraction of vertices and of environment maps held out for validation.
    pub val_fraction: f64,
    /// Train on at most this many transfer images, drawn evenly from the training
    /// split (all of them when unset): a larger set of objects in the time of a
    /// smaller one.
    pub max_training_images: Option<usize>,
    /// What it trains.
    pub recipe: Recipe,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            transfer: Vec::new(),
            envs: Vec::new(),
            val_fraction: 0.05,
            max_training_images: None,
            recipe: Recipe::default(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{} is not a valid training configuration", path.display()))
    }

    /// The configuration a checkpoint's header holds: today's, or the flat one of
    /// checkpoints written before the recipe was a type (`migrate::flat_config`).
    pub fn from_checkpoint_json(value: &serde_json::Value) -> anyhow::Result<Self> {
        if value.get("recipe").is_some() {
            return Ok(serde_json::from_value(value.clone())?);
        }
        Ok(serde_json::from_value(migrate::flat_config(value)?)?)
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{LightInputName, NeuralRecipe};
    use crate::train::recipe::RecipeKind;

    /// Each kind has one name: the TOML's `kind`, the CLI's value, the committed
    /// configuration's file and the recipe's module.
    #[test]
    fn each_recipe_kind_has_one_name() {
        use clap::ValueEnum as _;
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for kind in RecipeKind::value_variants() {
            let name = kind.to_possible_value().unwrap().get_name().to_string();
            let recipe = kind.default_recipe();
            assert_eq!(recipe.kind(), name);
            let module = root.join("src/train/recipe").join(format!("{name}.rs"));
            let source = std::fs::read_to_string(&module).unwrap();
            if source.lines().any(|l| l == "#![cfg(test)]") {
                // A recipe of the tests alone ships no configuration.
                continue;
            }
            let committed = committed(&format!("{name}.toml"));
            assert_eq!(committed.recipe.kind(), name, "configs/{name}.toml is of another kind");
            assert!(source.contains(&format!("`configs/{name}.toml`")), "{} names another config", module.display());
        }
    }

    fn committed(name: &str) -> TrainConfig {
        TrainConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(name)).unwrap()
    }

    #[test]
    fn the_committed_recipes_load_as_described() {
        let nbf = committed("coded.toml");
        nbf.validate().unwrap();
        let Recipe::Coded(coded) = &nbf.recipe else { panic!("coded.toml is not the coded recipe") };
        assert_eq!((coded.bits_per_vertex, coded.clusters, coded.directions), (512, 4, 255));
        let linear = committed("linear.toml");
        let Recipe::Linear(lin) = &linear.recipe else { panic!("linear.toml is not the linear recipe") };
        assert_eq!((lin.latent_dim, lin.sun_probability), (64, Some(0.5)));
        let paper = committed("networks.toml");
        let Recipe::Networks(net) = &paper.recipe else { panic!("networks.toml is not the networks recipe") };
        assert!(!net.dpi.dot_product);
        assert_eq!((net.encoder.hidden.as_slice(), net.light_input), (&[256][..], LightInputName::Log1p));
        // The two network recipes: the same data, DPI shape and stage-2 budget.
        assert_eq!((&linear.transfer, &linear.envs, &lin.dpi.hidden), (&paper.transfer, &paper.envs, &net.dpi.hidden));
        assert_eq!(lin.dpi_training, net.dpi_training);
        assert_eq!(nbf.transfer, paper.transfer);
        let neural = committed("neural.toml");
        neural.validate().unwrap();
        let Recipe::Neural(n) = &neural.recipe else { panic!("neural.toml is not the neural recipe") };
        assert_eq!((n.latent_dim, n.directions, n.features), (64, 384, 256));
        assert_eq!((&neural.transfer, &neural.envs), (&nbf.transfer, &nbf.envs));
        assert_eq!(n.light_ridge, coded.light_ridge);
        // The defaults are nbf's recipe, all but its data.
        let d = TrainConfig { transfer: nbf.transfer.clone(), envs: nbf.envs.clone(), ..TrainConfig::default() };
        assert_eq!(d, nbf, "the defaults differ from configs/coded.toml");
    }

    #[test]
    fn a_recipe_refuses_settings_of_another() {
        let with_recipe = |recipe: &str| {
            toml::from_str::<TrainConfig>(&format!("transfer = [\"a.bake\"]\nenvs = [\"a.envs\"]\n[recipe]\n{recipe}"))
                .map_err(|e| e.to_string())
        };
        assert!(with_recipe("kind = \"coded\"\nclusters = 2").is_ok());
        let e = with_recipe("kind = \"coded\"\nmode = \"shared\"").unwrap_err();
        assert!(e.contains("unknown field `mode`"), "{e}");
        let e = with_recipe("kind = \"neural\"\nbits_per_vertex = 512").unwrap_err();
        assert!(e.contains("unknown field `bits_per_vertex`"), "{e}");
        let e = with_recipe("kind = \"linear\"\nlight_input = \"log1p\"").unwrap_err();
        assert!(e.contains("unknown field `light_input`"), "{e}");
        let e = with_recipe("kind = \"pca\"").unwrap_err();
        assert!(e.contains("unknown variant `pca`"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_refused() {
        let mut c = committed("neural.toml");
        let Recipe::Neural(n) = &mut c.recipe else { unreachable!() };
        n.directions = 10;
        assert!(c.validate().unwrap_err().to_string().contains("at least recipe.latent_dim"));
        let mut c = committed("networks.toml");
        let Recipe::Networks(n) = &mut c.recipe else { unreachable!() };
        n.dpi.hidden.clear();
        assert!(c.validate().unwrap_err().to_string().contains("the dot product alone is the linear recipe"));
        let mut c = committed("coded.toml");
        let Recipe::Coded(r) = &mut c.recipe else { unreachable!() };
        r.bits_per_vertex = 0;
        assert!(c.validate().unwrap_err().to_string().contains("multiple of 8"));
    }

    /// A checkpoint's flat configuration of before the recipe was a type reads as the
    /// recipe it trained: the four committed configurations as they were then.
    #[test]
    fn flat_configurations_of_old_checkpoints_read_as_their_recipe() {
        let flat = |recipe: &str| -> serde_json::Value {
            let old: serde_json::Value = serde_json::from_str(&format!(
                r#"{{"mode":"separate","latent_dim":64,"seed":1,"transfer":["a.bake"],"envs":["a.envs"],
                "val_fraction":0.05,"max_training_images":null,"light_input":"linear","light_mix_sun_probability":-1.0,
                "encoder":{{"hidden":[],"activation":"leaky_relu"}},
                "dpi":{{"hidden":[128,128,128],"activation":"leaky_relu","dot_product":true}},
                "stage1":{{"epochs":1,"batch_size":256,"env_batch_size":64,"env_passes_per_epoch":20,
                  "learning_rate":0.001,"final_learning_rate":5e-5,"principal":true,"light_weighted":false,"light_ridge":3.0}},
                "stage2":{{"epochs":24,"steps_per_epoch":500,"vertices_per_step":128,"channels_per_step":32,
                  "learning_rate":0.001,"final_learning_rate":2e-5}},
                "codes":{{"bits_per_vertex":0,"max_bits":8,"samples":20000,"clusters":4}},"neural":null{recipe}}}"#
            ))
            .unwrap();
            old
        };
        let read = |v: &serde_json::Value| TrainConfig::from_checkpoint_json(v).unwrap();
        let linear = read(&flat(""));
        let Recipe::Linear(r) = &linear.recipe else { panic!("{linear:?}") };
        assert_eq!((r.latent_dim, r.sun_probability, r.dpi.hidden.len(), r.dpi_training.epochs), (64, None, 3, 24));
        let mut principal_without_dot = flat("");
        principal_without_dot["dpi"]["dot_product"] = false.into();
        let Recipe::Networks(r) = read(&principal_without_dot).recipe else { panic!() };
        assert!(!r.dpi.dot_product && r.encoder.hidden.is_empty());
        let mut coded = flat("");
        coded["stage1"]["light_weighted"] = true.into();
        coded["codes"]["bits_per_vertex"] = 512.into();
        coded["latent_dim"] = 255.into();
        assert_eq!(read(&coded).recipe, Recipe::default());
        let mut paper = flat("");
        paper["stage1"]["principal"] = false.into();
        paper["light_mix_sun_probability"] = 0.5.into();
        let Recipe::Networks(r) = read(&paper).recipe else { panic!() };
        assert_eq!(
            (r.sun_probability, r.encoder_training.env_passes_per_epoch, r.dpi.dot_product),
            (Some(0.5), 20, true)
        );
        let mut neural = flat("");
        neural["neural"] = serde_json::to_value(NeuralRecipe::default()).unwrap();
        for key in ["mode", "latent_dim", "light_ridge"] {
            neural["neural"].as_object_mut().unwrap().remove(key);
        }
        assert_eq!(read(&neural).recipe, Recipe::Neural(NeuralRecipe::default()));
        // Today's layout reads as itself.
        let today = serde_json::to_value(&linear).unwrap();
        assert_eq!(read(&today), linear);
    }
}
