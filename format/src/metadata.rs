//! The metadata record: what the model is, encoded with postcard into fixed-capacity
//! containers so that decoding never allocates and never grows without bound.

use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// The most layers one network may have.
pub const MAX_LAYERS: usize = 8;
/// Capacity of [`Metadata::producer`], in bytes.
pub const PRODUCER_CAPACITY: usize = 64;
/// Capacity of [`Metadata::description`], in bytes.
pub const DESCRIPTION_CAPACITY: usize = 256;
/// The largest octahedral map side N.
pub const MAX_RESOLUTION: u32 = 1024;
/// The largest latent size D.
pub const MAX_LATENT_DIM: u32 = 1024;
/// The largest layer width (inputs or outputs), other than the encoder's N*N inputs.
pub const MAX_WIDTH: u32 = 4096;

/// Which representation networks produced the latents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelKind {
    /// One autoencoder for environment maps and another for transfer functions (the paper).
    Separate,
    /// One autoencoder shared by both (Xu et al. 2022); the light encoder encodes transfer too.
    Shared,
}

/// How the light encoder's input is made from a normalized environment channel.
///
/// The base value of texel `t` is its share of the channel's energy scaled by the
/// texel count, `x_t = N^2 * L_t * dw_t / E`, whose mean over the map is 1. A sun
/// makes a few `x_t` huge, which `Log1p` tames for training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LightInput {
    /// `x_t` as is.
    Linear,
    /// `ln(1 + x_t)`.
    Log1p,
}

/// Nonlinearity applied after a dense layer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    /// `x`.
    Identity,
    /// `max(0, x)`.
    Relu,
    /// `x` if `x > 0`, else `slope * x`.
    LeakyRelu(f32),
    /// `1 / (1 + exp(-x))`.
    Sigmoid,
    /// `tanh(x)`.
    Tanh,
    /// `ln(1 + exp(x))`.
    Softplus,
}

/// One dense layer: `activation(W x + b)` with `W` of shape `[outputs, inputs]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LayerDesc {
    /// Input width.
    pub inputs: u32,
    /// Output width.
    pub outputs: u32,
    /// Applied to the outputs.
    pub activation: Activation,
}

/// A multilayer perceptron, first layer first.
pub type NetworkDesc = Vec<LayerDesc, MAX_LAYERS>;

/// The metadata record of format 1.0, field order as encoded (FORMAT.md, "Metadata").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Separate or shared representation networks.
    pub model_kind: ModelKind,
    /// Side N of the octahedral maps the encoders read (N x N texels).
    pub resolution: u32,
    /// Latent size D of both encoders.
    pub latent_dim: u32,
    /// Vertices whose transfer latents the blob stores.
    pub vertex_count: u32,
    /// What the light encoder reads.
    pub light_input: LightInput,
    /// Environment encoder: N*N texels of one normalized channel -> D.
    pub light_encoder: NetworkDesc,
    /// DPI network: `[z_L; z_T]` (2D) -> 1.
    pub dpi: NetworkDesc,
    /// Transfer encoder, N*N -> D, when shipped (separate models only).
    pub transfer_encoder: Option<NetworkDesc>,
    /// Software that wrote the blob, e.g. `nbf-trainer 0.1.0`.
    pub producer: String<PRODUCER_CAPACITY>,
    /// Free text: scene, training run.
    pub description: String<DESCRIPTION_CAPACITY>,
}
