//! # nbf-trainer
//!
//! The std side of nbf: everything that makes a blob. Each module is one step of the
//! pipeline; the `nbf` command line (`src/main.rs`) is a thin layer over them.

pub mod inspect;
