#![doc = include_str!("../README.md")]
#![no_std]
// Every public item documented, with `# Errors` where it returns one: these are the
// crates an engine reads (the workspace only warns of a missing doc).
#![deny(missing_docs)]
#![warn(clippy::missing_errors_doc)]
// Numeric code over channels and rows reads better with index loops.
#![allow(clippy::needless_range_loop)]

mod error;
mod fast_math;
pub mod gpu;
pub mod haar;
pub mod kernel;
mod limits;
mod model;
pub mod network;
pub mod octahedral;
#[cfg(feature = "std")]
mod parallel;
pub mod resample;
pub mod sky;
pub mod sun;
pub mod table;

pub use error::Error;
pub use gpu::{GpuLight, GpuSky};
pub use kernel::Kernel;
pub use limits::{MAX_DPI_LATENT, MAX_ENCODER_WIDTH, MAX_HIDDEN, MAX_LATENT};
pub use model::{Light, Model, Scratch, light_encoder_input, radiance_scale};
pub use nbf_format::{self as format, Activation};
#[cfg(feature = "std")]
pub use parallel::Lighting;
pub use table::{LightTable, MAX_GROUP_BITS, TableEntry};
