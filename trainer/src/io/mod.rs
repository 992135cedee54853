//! Files in and out, and nothing of the method: nbf's data files (.bake, .envs,
//! .ckpt), atomic output, progress on the terminal, equirectangular images, meshes
//! (PLY, OBJ, OFF, glTF read and written).

pub mod datafile;
pub mod image;
pub mod mesh;
pub mod output;
pub mod progress;
