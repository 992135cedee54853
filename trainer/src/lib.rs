//! # nbf-trainer
//!
//! The std side of nbf: everything that makes a blob. Each module is one step of the
//! pipeline; the `nbf` command line (`src/main.rs`) is a thin layer over them.

pub mod bake;
pub mod basis;
pub mod codebook;
pub mod datafile;
pub mod demo;
pub mod envmap;
pub mod eval;
pub mod export;
pub mod float_model;
pub mod fuzz_harness;
pub mod inspect;
pub mod kmeans;
pub mod mesh;
pub mod metrics;
pub mod output;
pub mod principal;
pub mod progress;
pub mod raycast;
pub mod render;
pub mod rng;
pub mod train;
pub mod truth;
