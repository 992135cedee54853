//! Pictures of a baked scene: a camera framed on the object, one primary ray per
//! pixel, per-vertex radiance interpolated with barycentrics (`camera`), then one tone
//! mapping shared by every method of a comparison, the paper's figure 3 (`picture`).

mod camera;
mod picture;

pub use camera::{Camera, CameraSettings, Coverage, Frame, SHADOW_LEVEL};
pub use picture::{BACKGROUND, CAPTION_HEIGHT, Picture, exposure};
