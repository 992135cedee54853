//! # nbf-runtime
//!
//! Shades the vertices of a static object under any environment map from an nbf blob:
//! `no_std`, no heap, zero-copy.
//!
//! ```
//! # fn demo(blob: &[u8], env: &[[f32; 3]]) -> Result<(), nbf_runtime::Error> {
//! use nbf_runtime::Model;
//! let model = Model::parse(blob)?;           // once: validates, borrows the tensors
//! let light = model.encode_light(env)?;      // per lighting change: N x N octahedral RGB
//! let mut radiance = [[0.0f32; 3]; 256];
//! model.shade(&light, 0, [0.8; 3], &mut radiance[..model.vertex_count().min(256) as usize])?;
//! # Ok(()) }
//! ```
//!
//! `Model` and `Light` are `Sync`: shade disjoint vertex ranges from many threads.
#![no_std]
// Numeric code over channels and rows reads better with index loops.
#![allow(clippy::needless_range_loop)]

mod error;
pub mod kernel;
mod model;
pub mod network;
pub mod octahedral;
pub mod resample;

pub use error::Error;
pub use kernel::Kernel;
pub use model::{
    Light, MAX_DPI_LATENT, MAX_ENCODER_WIDTH, MAX_HIDDEN, MAX_LATENT, Model, Scratch, light_encoder_input,
    radiance_scale,
};
pub use nbf_format::{self as format, Activation};
