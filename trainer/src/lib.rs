#![doc = include_str!("../README.md")]
// Layers, each using only those above it in this list (checked by
// `tests/architecture.rs`): files, the recipe's types, maths, lights, scenes,
// training, export, evaluation, the command line.
pub mod cli;
pub mod config;
pub mod eval;
pub mod export;
pub mod fit;
pub mod fuzz_harness;
pub mod io;
pub mod light;
pub mod scene;
pub mod train;
