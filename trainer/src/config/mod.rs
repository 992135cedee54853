//! The training configuration's settings: a TOML file (`trainer/configs/*.toml`,
//! read as `train::TrainConfig`), every field optional with the defaults below,
//! unknown fields rejected. What a run trains is its `train::recipe::Recipe`, the
//! `[recipe]` table tagged by `kind`, each kind with only the settings it uses (its
//! struct here), so that a combination that cannot train cannot be written:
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
//! This is the settings alone: the list of kinds, and what each recipe does with its
//! settings, checks of their ranges included, are `train::recipe`'s (a recipe of the
//! tests may keep its settings in its own file there); older checkpoints' layouts
//! are brought up to this one by [`migrate`].

pub mod migrate;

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

#[cfg(test)]
mod tests {
    use super::*;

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
