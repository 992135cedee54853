//! The training configuration: a TOML file (`trainer/configs/*.toml`), every field
//! optional with the defaults below, unknown fields rejected. The defaults are nbf's
//! recipe (`configs/reference.toml`): a clustered light-weighted basis solved in
//! closed form, coded latents and no DPI network; `configs/linear.toml` is the
//! previous recipe (a principal subspace and an MLP's correction), `configs/paper.toml`
//! the paper's networks.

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
    /// Hidden widths (the encoder's, mirrored by the decoder).
    pub hidden: Vec<usize>,
    /// After every hidden layer.
    pub activation: ActivationName,
}

/// Shape of the DPI network and its output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DpiConfig {
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// After every hidden layer.
    pub activation: ActivationName,
    /// `y = MLP([z_L; z_T]) + z_L . z_T` (blob format 1.1): the exact double product
    /// integral when both latents are coordinates in one linear basis, so the MLP only
    /// learns what the basis misses. Its last layer starts at zero.
    pub dot_product: bool,
}

/// Stage 1: the autoencoders on reconstruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage1Config {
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
    /// Linear autoencoders (`encoder.hidden = []`) solved in closed form instead of by
    /// Adam: the principal subspace of the training images, which is what such an
    /// autoencoder converges to. The encoders are then set up for `dpi.dot_product`.
    pub principal: bool,
    /// With `principal`: the basis that minimizes the expected error of `y` over the
    /// training lights (`basis::light_weighted`), with a mean, vertices weighted by
    /// their surface area, instead of the images' plain principal subspace.
    pub light_weighted: bool,
    /// Ridge of the light metric, relative to its mean diagonal (`light_weighted`).
    pub light_ridge: f64,
}

/// How the per-vertex latents are stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CodesConfig {
    /// Bits of a vertex's coded record (blob format 1.2), shared out among the basis
    /// coefficients with a Lloyd-Max codebook each (`codebook.rs`); a multiple of 8.
    /// 0: int8 per dimension (format 1.0/1.1).
    pub bits_per_vertex: u32,
    /// The most bits one coefficient gets, 1..=8.
    pub max_bits: u8,
    /// Training coefficients the codebooks are fitted on (drawn by surface area).
    pub samples: usize,
    /// Clusters, each with its own basis and codebooks (a power of two, 1..=16); a
    /// vertex's record starts with its cluster's index.
    pub clusters: u32,
}

impl Default for CodesConfig {
    fn default() -> Self {
        Self { bits_per_vertex: 512, max_bits: 8, samples: 20_000, clusters: 4 }
    }
}

/// nbf's neural recipe (`configs/neural.toml`): the transfer images in a
/// light-weighted basis of `directions` coefficients (the metric of the training
/// lights, `stage1.light_ridge`), a vertex's latent its first `latent_dim`
/// coefficients (int8), and a nonlinear decoder that predicts every coefficient from
/// the latent and `features` functions of it: `c = W [z; act(A z + a)] + b`. The DPI
/// network is that feature layer (blob format 1.3, the feature head): the light
/// projects onto the decoder's outputs, so `y` stays linear in the light and the
/// network runs once per vertex. Stage 1 solves the basis, stage 2 trains the decoder
/// on the int8-rounded latents, in the light metric.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NeuralConfig {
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
    /// objects get the same training (more keep helping on one object).
    pub fine_tune_steps: u32,
    /// Transfer images per step.
    pub batch_size: usize,
    /// Adam's learning rate at the start; cosine decay to `final_learning_rate`.
    pub learning_rate: f64,
    /// At the last step.
    pub final_learning_rate: f64,
}

impl Default for NeuralConfig {
    fn default() -> Self {
        Self {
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

/// Stage 2: the DPI network on frozen latents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage2Config {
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

/// Everything `nbf train` needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Separate or shared.
    pub mode: Mode,
    /// Latent size D.
    pub latent_dim: usize,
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
    /// What the light encoder reads.
    pub light_input: LightInputName,
    /// Encoder (and mirrored decoder) shape.
    pub encoder: MlpConfig,
    /// DPI network.
    pub dpi: DpiConfig,
    /// Train on new lights made on the fly from the training maps (`LightSet::augmented`):
    /// mixtures of two maps, and suns with this probability; negative: off.
    pub light_mix_sun_probability: f32,
    /// Stage 1.
    pub stage1: Stage1Config,
    /// Stage 2.
    pub stage2: Stage2Config,
    /// Latent storage.
    pub codes: CodesConfig,
    /// nbf's neural recipe instead of the networks above (`[neural]`).
    pub neural: Option<NeuralConfig>,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self { hidden: Vec::new(), activation: ActivationName::LeakyRelu }
    }
}

impl Default for DpiConfig {
    fn default() -> Self {
        Self { hidden: Vec::new(), activation: ActivationName::LeakyRelu, dot_product: true }
    }
}

impl Default for Stage1Config {
    fn default() -> Self {
        Self {
            epochs: 1,
            batch_size: 256,
            env_batch_size: 64,
            env_passes_per_epoch: 20,
            learning_rate: 1e-3,
            final_learning_rate: 5e-5,
            principal: true,
            light_weighted: true,
            light_ridge: 3.0,
        }
    }
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            epochs: 10,
            steps_per_epoch: 500,
            vertices_per_step: 128,
            channels_per_step: 32,
            learning_rate: 1e-3,
            final_learning_rate: 2e-5,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Separate,
            latent_dim: 255,
            seed: 1,
            transfer: Vec::new(),
            envs: Vec::new(),
            val_fraction: 0.05,
            max_training_images: None,
            light_input: LightInputName::Linear,
            light_mix_sun_probability: -1.0,
            encoder: MlpConfig::default(),
            dpi: DpiConfig::default(),
            stage1: Stage1Config::default(),
            stage2: Stage2Config::default(),
            codes: CodesConfig::default(),
            neural: None,
        }
    }
}

impl TrainConfig {
    /// Reads a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{} is not a valid training configuration", path.display()))
    }

    /// Rejects values that cannot train.
    pub fn validate(&self) -> anyhow::Result<()> {
        use anyhow::ensure;
        ensure!(!self.transfer.is_empty(), "no transfer training data: set `transfer` (bake files)");
        ensure!(!self.envs.is_empty(), "no environment training data: set `envs` (environment set files)");
        let max_latent = nbf_runtime::MAX_DPI_LATENT;
        ensure!(
            (1..=max_latent).contains(&self.latent_dim),
            "latent_dim must be 1..={max_latent} (the runtime's limit)"
        );
        ensure!((0.0..0.5).contains(&self.val_fraction), "val_fraction must be in [0, 0.5)");
        ensure!(self.max_training_images != Some(0), "max_training_images must be at least 1");
        if let Some(neural) = &self.neural {
            ensure!(
                !self.stage1.light_weighted && self.codes.bits_per_vertex == 0,
                "[neural] stores int8 latents of its own basis: set stage1.light_weighted = false, codes.bits_per_vertex = 0"
            );
            ensure!(
                self.encoder.hidden.is_empty() && self.dpi.hidden.is_empty(),
                "[neural] makes its own networks: set encoder.hidden = [] and dpi.hidden = []"
            );
            let texels = nbf_format::metadata::MAX_RESOLUTION as usize;
            ensure!(
                (self.latent_dim..=texels * texels).contains(&neural.directions),
                "neural.directions must be at least latent_dim"
            );
            ensure!(
                (1..=nbf_runtime::MAX_HIDDEN).contains(&neural.features)
                    && self.latent_dim <= nbf_runtime::MAX_DPI_LATENT
                    && self.latent_dim + neural.features < nbf_runtime::MAX_LATENT,
                "neural.features must be 1..={} and latent_dim at most {} (the runtime's limits)",
                nbf_runtime::MAX_HIDDEN,
                nbf_runtime::MAX_DPI_LATENT
            );
            ensure!(neural.batch_size > 0, "neural.batch_size must be positive");
        }
        ensure!(
            self.encoder.hidden.iter().all(|&w| (1..=nbf_runtime::MAX_ENCODER_WIDTH).contains(&w)),
            "encoder widths must be 1..={} (the runtime's light encoder limit)",
            nbf_runtime::MAX_ENCODER_WIDTH
        );
        ensure!(
            self.dpi.hidden.iter().all(|&w| (1..=nbf_runtime::MAX_HIDDEN).contains(&w)),
            "DPI hidden layers must be of width 1..={} (the runtime's limit)",
            nbf_runtime::MAX_HIDDEN
        );
        ensure!(
            !self.dpi.hidden.is_empty() || self.dpi.dot_product,
            "a DPI network without hidden layers is the dot product alone: set dpi.dot_product = true"
        );
        ensure!(
            !self.stage1.light_weighted || (self.stage1.principal && self.mode == Mode::Separate),
            "stage1.light_weighted is a closed-form separate-mode basis: set stage1.principal = true, mode = separate"
        );
        ensure!(self.stage1.light_ridge >= 0.0, "stage1.light_ridge must be >= 0");
        let codes = &self.codes;
        ensure!(
            codes.bits_per_vertex.is_multiple_of(8) && codes.bits_per_vertex <= 8 * 256,
            "codes.bits_per_vertex must be a multiple of 8, at most 2048"
        );
        ensure!(
            self.stage1.light_weighted == (codes.bits_per_vertex > 0),
            "stage1.light_weighted and coded latents (codes.bits_per_vertex > 0) go together"
        );
        ensure!((1..=8).contains(&codes.max_bits), "codes.max_bits must be 1..=8");
        ensure!(codes.samples >= 16, "codes.samples must be at least 16");
        ensure!(codes.clusters.is_power_of_two() && codes.clusters <= 16, "codes.clusters must be 1, 2, 4, 8 or 16");
        ensure!(
            !self.stage1.light_weighted || (self.latent_dim + 1) * codes.clusters as usize <= nbf_runtime::MAX_LATENT,
            "a light-weighted basis needs (latent_dim + 1) * codes.clusters <= {} (the runtime's latent limit)",
            nbf_runtime::MAX_LATENT
        );
        ensure!(self.encoder.hidden.len() < 8 && self.dpi.hidden.len() < 8, "at most 7 hidden layers (format limit)");
        let s1 = &self.stage1;
        ensure!(
            !s1.principal || self.encoder.hidden.is_empty(),
            "stage1.principal solves linear autoencoders: set encoder.hidden = []"
        );
        ensure!(!s1.principal || s1.epochs >= 1, "stage1.principal needs stage1.epochs >= 1 (the solve is one)");
        ensure!(s1.batch_size > 0 && s1.env_batch_size > 0, "stage1 batch sizes must be positive");
        let s2 = &self.stage2;
        ensure!(s2.vertices_per_step > 0 && s2.channels_per_step > 0, "stage2 batch sizes must be positive");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed(name: &str) -> TrainConfig {
        TrainConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(name)).unwrap()
    }

    #[test]
    fn the_committed_recipes_load_as_described() {
        let nbf = committed("reference.toml");
        assert!(nbf.stage1.principal && nbf.stage1.light_weighted && nbf.dpi.hidden.is_empty());
        assert_eq!((nbf.codes.bits_per_vertex, nbf.codes.clusters), (512, 4));
        nbf.validate().unwrap();
        let linear = committed("linear.toml");
        assert!(linear.stage1.principal && !linear.stage1.light_weighted && linear.dpi.dot_product);
        assert_eq!((linear.codes.bits_per_vertex, linear.latent_dim), (0, 64));
        let paper = committed("paper.toml");
        assert!(!paper.stage1.principal && !paper.dpi.dot_product && paper.codes.bits_per_vertex == 0);
        assert_eq!((paper.encoder.hidden.as_slice(), paper.light_input), (&[256][..], LightInputName::Log1p));
        // The two network recipes: the same data, DPI shape and stage-2 budget.
        assert_eq!(
            (&linear.transfer, &linear.envs, &linear.dpi.hidden),
            (&paper.transfer, &paper.envs, &paper.dpi.hidden)
        );
        assert_eq!(linear.stage2, paper.stage2);
        assert_eq!(nbf.transfer, paper.transfer);
        let neural = committed("neural.toml");
        neural.validate().unwrap();
        let n = neural.neural.as_ref().unwrap();
        assert_eq!((neural.latent_dim, n.directions, n.features), (64, 384, 256));
        assert!(!neural.stage1.light_weighted && neural.codes.bits_per_vertex == 0);
        assert_eq!((&neural.transfer, &neural.envs), (&nbf.transfer, &nbf.envs));
        assert_eq!(neural.stage1.light_ridge, nbf.stage1.light_ridge);
        // The defaults are nbf's recipe, all but its data.
        let d = TrainConfig { transfer: nbf.transfer.clone(), envs: nbf.envs.clone(), ..TrainConfig::default() };
        assert_eq!(d, nbf, "the defaults differ from configs/reference.toml");
    }

    #[test]
    fn the_neural_recipe_refuses_what_it_does_not_use() {
        let mut c = committed("neural.toml");
        c.codes.bits_per_vertex = 512;
        assert!(c.validate().unwrap_err().to_string().contains("int8 latents"));
        let mut c = committed("neural.toml");
        c.dpi.hidden = vec![32];
        assert!(c.validate().unwrap_err().to_string().contains("its own networks"));
        let mut c = committed("neural.toml");
        c.neural.as_mut().unwrap().directions = 10;
        assert!(c.validate().unwrap_err().to_string().contains("at least latent_dim"));
    }

    #[test]
    fn principal_stage_1_needs_linear_encoders() {
        let mut c = committed("linear.toml");
        c.encoder.hidden = vec![64];
        assert!(c.validate().unwrap_err().to_string().contains("encoder.hidden = []"));
    }
}
