//! What is lit: scenes of meshes (one object, or a scene list's placed parts and the
//! floor under them), the ray caster, the bake of transfer functions, and the
//! ground truth shaded from a bake.

pub mod bake;
pub mod downsample;
pub mod list;
pub mod raycast;
pub mod truth;
