//! The training configuration: a TOML file (`trainer/configs/*.toml`), every field
//! optional with the defaults below, unknown fields rejected. What a run trains is its
//! [`Recipe`], the `[recipe]` table tagged by `kind`, each kind with only the settings it
//! uses, so that a combination that cannot train cannot be written:
//!
//! - `coded` (the default, `configs/coded.toml`): nbf's clustered light-weighted
//!   basis solved in closed form, coded latents, `y = z_L . z_T`;
//! - `neural` (`configs/neural.toml`): a light-weighted basis and a nonlinear decoder
//!   whose features are the DPI network (the feature head);
//! - `linear` (`configs/linear.toml`): a principal subspace, int8 latents and an MLP's
//!   correction to `z_L . z_T`;
//! - `networks` (`configs/networks.toml`): the paper's autoencoders trained on
//!   reconstruction and an MLP DPI network.
//!
//! This is the schema alone: what each recipe does with its settings, checks of
//! their ranges included, is its module in `train::recipe`; older checkpoints'
//! layouts are brought up to this one by [`migrate`].

pub mod migrate;

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use nbf_format::{Activation, LightInput};
use serde::{Deserialize, Serialize};

/// Separate representation networks (the paper) or one shared by both (Xu et al.).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// An environment autoencoder and a transfer autoencoder.
    Separate,
    /// One autoencoder for environment channels and transfer images.
    Shared,
}

/// A nonlinearity by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActivationName {
    /// `max(0, x)`.
    Relu,
    /// Slope 0.01 below zero.
    LeakyRelu,
    /// `tanh`.
    Tanh,
    /// `ln(1 + e^x)`.
    Softplus,
    /// `x`.
    Identity,
}

impl ActivationName {
    /// The format's activation.
    pub fn activation(self) -> Activation {
        match self {
            Self::Relu => Activation::Relu,
            Self::LeakyRelu => Activation::LeakyRelu(0.01),
            Self::Tanh => Activation::Tanh,
            Self::Softplus => Activation::Softplus,
            Self::Identity => Activation::Identity,
        }
    }
}

/// What the light encoder reads (see `nbf_format::LightInput`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightInputName {
    /// The texel's share of the energy times N^2.
    Linear,
    /// `ln(1 + share)`: tames suns.
    Log1p,
}

impl LightInputName {
    /// The format's value.
    pub fn light_input(self) -> LightInput {
        match self {
            Self::Linear => LightInput::Linear,
            Self::Log1p => LightInput::Log1p,
        }
    }
}

/// Shape of an MLP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlpConfig {
    /// Hidden widths (an encoder's, mirrored by its decoder).
    pub hidden: Vec<usize>,
    /// After every hidden layer.
    pub activation: ActivationName,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self { hidden: Vec::new(), activation: ActivationName::LeakyRelu }
    }
}

/// The paper's DPI network: an MLP on `[z_L; z_T]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DpiConfig {
    /// Hidden widths (at least one layer).
    pub hidden: Vec<usize>,
    /// After every hidden layer.
    pub activation: ActivationName,
    /// `y = MLP([z_L; z_T]) + z_L . z_T` (blob format 1.1), the MLP's last layer
    /// starting at zero; otherwise `y = MLP([z_L; z_T])`.
    pub dot_product: bool,
}

impl Default for DpiConfig {
    fn default() -> Self {
        Self { hidden: vec![128, 128, 128], activation: ActivationName::LeakyRelu, dot_product: false }
    }
}

/// Adam on the autoencoders' reconstruction (the `networks` recipe's stage 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutoencoderTraining {
    /// Passes over the training transfer images.
    pub epochs: u32,
    /// Transfer images per step.
    pub batch_size: usize,
    /// Environment channels per step.
    pub env_batch_size: usize,
    /// Passes over the environment channels per epoch (there are far fewer of them).
    pub env_passes_per_epoch: u32,
    /// Adam's learning rate at the start; decays on a cosine to `final_learning_rate`.
    pub learning_rate: f64,
    /// At the last step.
    pub final_learning_rate: f64,
}

impl Default for AutoencoderTraining {
    fn default() -> Self {
        Self {
            epochs: 12,
            batch_size: 256,
            env_batch_size: 64,
            env_passes_per_epoch: 8,
            learning_rate: 1e-3,
            final_learning_rate: 5e-5,
        }
    }
}

/// Adam on the DPI network with the encoders frozen (stage 2 of `linear` and `networks`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DpiTraining {
    /// Epochs.
    pub epochs: u32,
    /// Steps per epoch.
    pub steps_per_epoch: u32,
    /// Vertices per step.
    pub vertices_per_step: usize,
    /// Environment channels per step: every pair of them with the step's vertices is
    /// one training sample.
    pub channels_per_step: usize,
    /// Learning rate at the start (cosine decay).
    pub learning_rate: f64,
    /// At the last step.
    pub final_learning_rate: f64,
}

impl Default for DpiTraining {
    fn default() -> Self {
        Self {
            epochs: 24,
            steps_per_epoch: 500,
            vertices_per_step: 128,
            channels_per_step: 32,
            learning_rate: 1e-3,
            final_learning_rate: 2e-5,
        }
    }
}

/// nbf's recipe: the transfer images fall into `clusters`; each has the basis that
/// minimizes the expected error of `y` over the training lights (`basis::light_weighted`,
/// vertices weighted by area), its coefficients coded in `bits_per_vertex` bits with a
/// Lloyd-Max codebook each (blob format 1.2). No DPI network: `y = z_L . z_T`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CodedRecipe {
    /// Directions of each cluster's basis before the bit allocation drops some.
    pub directions: usize,
    /// Ridge of the light metric, relative to its mean diagonal.
    pub light_ridge: f64,
    /// Bits of a vertex's record, shared out among the coefficients; a multiple of 8.
    pub bits_per_vertex: u32,
    /// The most bits one coefficient gets, 1..=8.
    pub max_bits: u8,
    /// Training coefficients the codebooks are fitted on (drawn by surface area).
    pub samples: usize,
    /// Clusters, each with its own basis and codebooks (a power of two, 1..=16); a
    /// vertex's record starts with its cluster's index.
    pub clusters: u32,
}

impl Default for CodedRecipe {
    fn default() -> Self {
        Self { directions: 255, light_ridge: 3.0, bits_per_vertex: 512, max_bits: 8, samples: 20_000, clusters: 4 }
    }
}

/// nbf's neural recipe: the transfer images in a light-weighted basis of `directions`
/// coefficients, a vertex's latent its first `latent_dim` coefficients (int8), and a
/// nonlinear decoder that predicts every coefficient from the latent and `features`
/// functions of it: `c = W [z; act(A z + a)] + b`. The DPI network is that feature layer
/// (blob format 1.3, the feature head): the light projects onto the decoder's outputs,
/// so `y` stays linear in the light and the network runs once per vertex. Stage 1
/// solves the basis, stage 2 trains the decoder on the int8-rounded latents, in the
/// light metric.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NeuralRecipe {
    /// Separate, or one basis of transfer images and lights (shared).
    pub mode: Mode,
    /// Latent size D: the basis coefficients a vertex stores.
    pub latent_dim: usize,
    /// Ridge of the light metric, relative to its mean diagonal.
    pub light_ridge: f64,
    /// Coefficients K of the basis the decoder predicts (at least `latent_dim`).
    pub directions: usize,
    /// Features H of the decoder's hidden layer (the feature head's width).
    pub features: usize,
    /// After the hidden layer.
    pub activation: ActivationName,
    /// Passes over the training transfer images (stage 2). More fit the training
    /// objects better and unseen ones worse (docs/RESULTS.md).
    pub epochs: u32,
    /// Steps (batches) of training when `nbf export` fine-tunes the decoder on a
    /// scene's own transfer images: a budget in steps, so that small and large
    /// objects get the same training.
    pub fine_tune_steps: u32,
    /// Transfer images per step.
    pub batch_size: usize,
    /// Adam's learning rate at the start; cosine decay to `final_learning_rate`.
    pub learning_rate: f64,
    /// At the last step.
    pub final_learning_rate: f64,
}

impl Default for NeuralRecipe {
    fn default() -> Self {
        Self {
            mode: Mode::Separate,
            latent_dim: 64,
            light_ridge: 3.0,
            directions: 384,
            features: 256,
            activation: ActivationName::LeakyRelu,
            epochs: 20,
            fine_tune_steps: 4000,
            batch_size: 2048,
            learning_rate: 1e-3,
            final_learning_rate: 2e-5,
        }
    }
}

/// The linear recipe: linear representation networks solved in closed form (the
/// principal subspace, what a linear autoencoder converges to), int8 latents and a DPI
/// network `y = z_L . z_T + MLP([z_L; z_T])` (blob format 1.1) trained on the frozen
/// latents; no hidden layers is the dot product alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinearRecipe {
    /// Separate, or one subspace of transfer images and lights (shared).
    pub mode: Mode,
    /// Latent size D.
    pub latent_dim: usize,
    /// Train the DPI network on new lights made on the fly from the training maps
    /// (`LightSet::augmented`): mixtures of two maps, and suns with this probability.
    pub sun_probability: Option<f32>,
    /// The MLP's correction (its last layer starts at zero).
    pub dpi: MlpConfig,
    /// Stage 2.
    pub dpi_training: DpiTraining,
}

impl Default for LinearRecipe {
    fn default() -> Self {
        Self {
            mode: Mode::Separate,
            latent_dim: 64,
            sun_probability: None,
            dpi: MlpConfig { hidden: vec![128, 128, 128], activation: ActivationName::LeakyRelu },
            dpi_training: DpiTraining::default(),
        }
    }
}

/// The paper's networks: MLP autoencoders trained by Adam on reconstruction (stage 1),
/// then an MLP DPI network on the frozen latents (stage 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworksRecipe {
    /// Separate (the paper) or one autoencoder for both (Xu et al.).
    pub mode: Mode,
    /// Latent size D.
    pub latent_dim: usize,
    /// What the light encoder reads.
    pub light_input: LightInputName,
    /// As [`LinearRecipe::sun_probability`], in both stages.
    pub sun_probability: Option<f32>,
    /// Encoder shape (mirrored by the decoder).
    pub encoder: MlpConfig,
    /// Stage 1.
    pub encoder_training: AutoencoderTraining,
    /// The DPI network.
    pub dpi: DpiConfig,
    /// Stage 2.
    pub dpi_training: DpiTraining,
}

impl Default for NetworksRecipe {
    fn default() -> Self {
        Self {
            mode: Mode::Separate,
            latent_dim: 64,
            light_input: LightInputName::Log1p,
            sun_probability: None,
            encoder: MlpConfig { hidden: vec![256], activation: ActivationName::LeakyRelu },
            encoder_training: AutoencoderTraining::default(),
            dpi: DpiConfig::default(),
            dpi_training: DpiTraining::default(),
        }
    }
}

/// What a run trains (the module docs list the kinds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Recipe {
    /// nbf's recipe.
    Coded(CodedRecipe),
    /// A light-weighted basis and a nonlinear decoder.
    Neural(NeuralRecipe),
    /// A principal subspace and an MLP's correction.
    Linear(LinearRecipe),
    /// The paper's networks.
    Networks(NetworksRecipe),
}

impl Default for Recipe {
    fn default() -> Self {
        Self::Coded(CodedRecipe::default())
    }
}

/// A recipe's kind alone: the `kind` of the TOML, the value of `nbf train --recipe`,
/// and the name of its file in `trainer/configs/` and in `train::recipe` (one name
/// for each, held by a test).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RecipeKind {
    /// nbf's recipe.
    Coded,
    /// A light-weighted basis and a nonlinear decoder.
    Neural,
    /// A principal subspace and an MLP's correction.
    Linear,
    /// The paper's networks.
    Networks,
}

impl RecipeKind {
    /// The recipe of this kind with its defaults.
    pub fn default_recipe(self) -> Recipe {
        match self {
            Self::Coded => Recipe::Coded(CodedRecipe::default()),
            Self::Neural => Recipe::Neural(NeuralRecipe::default()),
            Self::Linear => Recipe::Linear(LinearRecipe::default()),
            Self::Networks => Recipe::Networks(NetworksRecipe::default()),
        }
    }
}

/// A run's stages, in order; checkpoints store them as 1, 2 and 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(into = "u32", try_from = "u32")]
pub enum Stage {
    /// The representations: autoencoders trained, or a basis solved.
    Representation,
    /// The DPI network (the neural recipe's decoder), on frozen latents.
    Dpi,
    /// Training is complete.
    Finished,
}

impl Stage {
    /// 1, 2 or 3, as checkpoints and the epoch seeds use it.
    pub fn number(self) -> u32 {
        match self {
            Self::Representation => 1,
            Self::Dpi => 2,
            Self::Finished => 3,
        }
    }

    /// The stage after this one.
    pub fn next(self) -> Self {
        match self {
            Self::Representation => Self::Dpi,
            Self::Dpi | Self::Finished => Self::Finished,
        }
    }
}

impl From<Stage> for u32 {
    fn from(stage: Stage) -> u32 {
        stage.number()
    }
}

impl TryFrom<u32> for Stage {
    type Error = String;

    fn try_from(number: u32) -> Result<Self, String> {
        match number {
            1 => Ok(Self::Representation),
            2 => Ok(Self::Dpi),
            3 => Ok(Self::Finished),
            _ => Err(format!("stage {number} is not 1, 2 or 3 (finished)")),
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.number())
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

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
            let committed = committed(&format!("{name}.toml"));
            assert_eq!(committed.recipe.kind(), name, "configs/{name}.toml is of another kind");
            let module = root.join("src/train/recipe").join(format!("{name}.rs"));
            let source = std::fs::read_to_string(&module).unwrap();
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

    #[test]
    fn stages_are_stored_as_numbers() {
        for stage in [Stage::Representation, Stage::Dpi, Stage::Finished] {
            let json = serde_json::to_string(&stage).unwrap();
            assert_eq!(json, stage.number().to_string());
            assert_eq!(serde_json::from_str::<Stage>(&json).unwrap(), stage);
        }
        assert!(serde_json::from_str::<Stage>("4").unwrap_err().to_string().contains("not 1, 2 or 3"));
    }
}
