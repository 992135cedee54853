//! A blob as a method: shaded by the runtime, as an engine would (coded latents by the
//! light's table), from its own bytes.

use std::time::Instant;

use glam::Vec3;
use nbf_runtime::{Model, Scratch, TableEntry};

use super::environment::Environment;
use super::method::{Method, MethodRole, MethodStorage};
pub use crate::export::{latent_bytes, network_bytes};
use crate::scene::bake::Bake;

/// A blob, shaded by the runtime.
pub struct BlobMethod {
    /// Name in tables and file names.
    pub name: String,
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// None for a blob of the scene alone; for a scene list's one blob
    /// (`scene.json`), the blob's vertex that is the scene's vertex 0.
    pub first_vertex: Option<u32>,
    /// The file it was read from, which its errors name (a table's name is not where
    /// a user looks for the blob that does not fit).
    pub file: Option<std::path::PathBuf>,
}

impl BlobMethod {
    /// A blob of the scene alone.
    pub fn new(name: impl Into<String>, bytes: Vec<u8>) -> Self {
        Self { name: name.into(), bytes, first_vertex: None, file: None }
    }

    /// A blob of the scene alone, read from `file`.
    pub fn from_file(name: impl Into<String>, bytes: Vec<u8>, file: &std::path::Path) -> Self {
        Self { file: Some(file.to_path_buf()), ..Self::new(name, bytes) }
    }

    /// How its errors name it: its file where it has one.
    fn described(&self) -> String {
        match &self.file {
            Some(file) => format!("{} ({})", file.display(), self.name),
            None => self.name.clone(),
        }
    }

    /// Its model, if it holds the scene's `vertices` vertices from its first.
    fn model_of_scene(&self, vertices: usize) -> anyhow::Result<Model<'_>> {
        let name = &self.described();
        let model = Model::parse(&self.bytes).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
        let holds = model.vertex_count() as usize;
        match self.first_vertex {
            None => anyhow::ensure!(
                holds == vertices,
                "blob {name} holds {holds} vertices, the scene {vertices}: export it for this scene"
            ),
            Some(first) => anyhow::ensure!(
                first as usize + vertices <= holds,
                "blob {name} holds {holds} vertices, not the scene's {vertices} from vertex {first}"
            ),
        }
        Ok(model)
    }
}

impl Method for BlobMethod {
    fn label(&self) -> String {
        self.name.clone()
    }

    fn slug(&self) -> String {
        super::slug_of(&self.name)
    }

    fn storage(&self) -> MethodStorage {
        match Model::parse(&self.bytes) {
            Ok(m) => {
                let stored_as = match m.blob().latents() {
                    nbf_format::Latents::Coded { .. } => "coded".to_string(),
                    nbf_format::Latents::Matrix(_) => {
                        format!("{} x {}", m.latent_dim(), m.blob().latents().dtype().name())
                    }
                };
                MethodStorage { bytes_per_vertex: latent_bytes(&m) as f64, stored_as, shared_bytes: network_bytes(&m) }
            }
            Err(_) => MethodStorage { bytes_per_vertex: f64::NAN, stored_as: "invalid".into(), shared_bytes: 0 },
        }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Blob
    }

    fn check_scene(&self, _scene: &Bake, positions: &[Vec3]) -> anyhow::Result<()> {
        let model = self.model_of_scene(positions.len())?;
        let Some(stored) = model.blob().positions() else { return Ok(()) };
        let stored = &stored[self.first_vertex.unwrap_or(0) as usize..];
        let scale = positions.iter().map(|p| p.abs().max_element()).fold(1e-30f32, f32::max);
        if let Some(v) =
            stored.iter().zip(positions).position(|(a, b)| (Vec3::from(*a) - *b).abs().max_element() > 1e-5 * scale)
        {
            anyhow::bail!(
                "blob {} was exported for another scene: its vertex {v} is at {:?}, the scene's at {}",
                self.described(),
                stored[v],
                positions[v]
            );
        }
        Ok(())
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        let name = &self.described();
        let failed = |e: nbf_runtime::Error| anyhow::anyhow!("blob {name}: {e}");
        let model = self.model_of_scene(vertices)?;
        let light = model.encode_light(&env.texels).map_err(failed)?;
        // Coded latents by the light's table, built once per light (outside the time
        // per vertex, as the light's encoding is).
        let mut entries = vec![TableEntry::default(); model.light_table_len()];
        let table = match entries.is_empty() {
            true => None,
            false => Some(model.light_table(&light, &mut entries).map_err(failed)?),
        };
        let mut out = vec![[0.0f32; 3]; vertices];
        let mut scratch = Scratch::new();
        let start = Instant::now();
        for (i, chunk) in out.chunks_mut(4096).enumerate() {
            let first = self.first_vertex.unwrap_or(0) + (i * 4096) as u32;
            match &table {
                Some(table) => model.shade_table(table, first, albedo, chunk),
                None => model.shade_with(&mut scratch, &light, first, albedo, chunk),
            }
            .map_err(failed)?;
        }
        Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
    }
}
