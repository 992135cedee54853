//! # nbf-runtime
//!
//! Shades the vertices of a static object under any environment map from an nbf blob:
//! `no_std`, no heap, zero-copy.
#![no_std]

mod error;
pub mod octahedral;
pub mod resample;

pub use error::Error;
