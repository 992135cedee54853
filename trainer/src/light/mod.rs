//! What lights a scene: environment sets made from HDR maps (`nbf envs`) and skies with
//! a sun (`nbf sky`).

pub mod envs;
pub mod sky;
