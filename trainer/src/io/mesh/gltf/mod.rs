//! glTF 2.0 in one place: reading a scene's triangles (`read`), and writing a baked
//! scene as binary glTF with its latents and blob (`write`).

mod read;
mod write;

pub(crate) use read::parse;
pub use write::{VertexBytes, write};
