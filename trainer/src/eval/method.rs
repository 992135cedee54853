//! What every way of shading the scene answers, so that the loop, the report and the
//! comparisons of `nbf eval` are written once: its names, what it stores, its role in
//! the comparisons, and the radiance of every vertex under an environment.

use glam::Vec3;

use super::environment::Environment;
use crate::scene::bake::Bake;

/// A way of shading the scene from what it stores: a baseline fitted here, another
/// bake, or a blob shaded by the runtime.
pub trait Method: Sync {
    /// Name in tables.
    fn label(&self) -> String;

    /// Name in file names.
    fn slug(&self) -> String;

    /// What it stores, per vertex and shared.
    fn storage(&self) -> MethodStorage;

    /// What the comparisons of `worst` do with its rows.
    fn role(&self) -> MethodRole;

    /// That it is of this scene (its vertex count, a blob's stored positions), before any
    /// work or picture: one of another scene with as many vertices would shade silently
    /// wrong.
    fn check_scene(&self, _scene: &Bake, _positions: &[Vec3]) -> anyhow::Result<()> {
        Ok(())
    }

    /// Radiance of every vertex under `env`, and the single-thread shading time per
    /// vertex in nanoseconds (the light's own projection or encoding excluded).
    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)>;
}

/// Bytes a method stores, at their stored precision.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodStorage {
    /// Per vertex (NaN for a blob that does not parse).
    pub bytes_per_vertex: f64,
    /// How, in words (`64 x int8`, `coded`).
    pub stored_as: String,
    /// Beside them, shared by every vertex: bases, means, network weights.
    pub shared_bytes: usize,
}

/// A method's part in the comparisons of each blob's worst map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MethodRole {
    /// A linear baseline (SH, PCA, CPCA): what blobs are measured against.
    Baseline,
    /// A blob: measured against every baseline of its bytes per vertex.
    Blob,
    /// Neither (another bake: how far the reference itself is from converged).
    Reference,
}
