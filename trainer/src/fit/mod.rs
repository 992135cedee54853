//! The maths the recipes fit with, on rows of transfer images and light channels:
//! principal subspaces, the light-weighted basis, codebooks, k-means, the clustered
//! code of nbf's recipe, the neural recipe's basis and decoder, and the networks
//! (host layers, burn's forward and backward, Adam). Nothing here opens a file or
//! knows a training run: a fit that resumes reads its part of a checkpoint that the
//! caller opened (`from_checkpoint` takes a [`DataFile`](crate::io::datafile::DataFile)).

pub mod basis;
pub mod codebook;
pub mod coded;
pub mod device;
pub mod kmeans;
pub mod metric;
pub mod mlp;
pub mod neural;
pub mod principal;
pub mod rng;
