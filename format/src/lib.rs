#![doc = include_str!("../README.md")]
#![no_std]
// Every public item documented, with `# Errors` where it returns one: these are the
// crates an engine reads (the workspace only warns of a missing doc).
#![deny(missing_docs)]
#![warn(clippy::missing_errors_doc)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "alloc")]
mod aligned;
#[deny(clippy::indexing_slicing)]
pub mod container;
mod error;
pub mod kind;
pub mod layout;
pub mod metadata;
#[deny(clippy::indexing_slicing)]
pub mod model;
pub mod quant;
pub mod section;
#[cfg(feature = "alloc")]
pub mod writer;

#[cfg(feature = "alloc")]
pub use aligned::AlignedBytes;
pub use container::{
    Container, FLAG_CODED_LATENTS, FLAG_DOT_PRODUCT, FLAG_FEATURE_HEAD, FLAG_WAVELET_LIGHT, Header, Section, Values,
};
pub use error::FormatError;
pub use half::f16;
pub use kind::{DpiHead, LatentStorage, LightEncoding, ModelShape};
pub use metadata::{Activation, LayerDesc, LightInput, Metadata, ModelKind, NetworkDesc};
pub use model::{
    Blob, Codes, DenseLayer, Latents, MAX_CLUSTERS, MAX_SUPPORT_BLOCKS, Matrix, MatrixData, Network, QuantAxis,
    Quantized, WaveletSupport,
};
pub use quant::QuantParams;
pub use section::{Dtype, Role, SectionInfo, SectionKey, SectionKind};
#[cfg(feature = "alloc")]
pub use writer::container::RawSection;
#[cfg(feature = "alloc")]
pub use writer::{LayerBuf, ModelBuf, SupportBuf, TensorBuf};
