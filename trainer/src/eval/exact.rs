//! The exact integral of a bake, `y_c = sum_t Lhat_c,t T'_t dw_t` per vertex: the
//! reference every method is scored against, and another bake of the same mesh (another
//! seed, ray count or resolution) as a method, which says how far the reference is
//! from converged.

use std::time::Instant;

use glam::Vec3;

use super::environment::Environment;
use super::method::{Method, MethodRole, MethodStorage};
use crate::scene::bake::Bake;
use crate::scene::truth::{radiance, solid_angles, y};

/// The exact radiance of every vertex of `scene` under `env` (the reference).
pub fn reference_radiance(scene: &Bake, env: &Environment, albedo: [f32; 3]) -> anyhow::Result<Vec<[f32; 3]>> {
    let n = scene.info().settings.resolution;
    let dw = solid_angles(n);
    let lhat: [Vec<f32>; 3] = std::array::from_fn(|c| env.lhat(c, &dw));
    scene.par_map_rows(|_, t| {
        let yv = std::array::from_fn(|c| y(&lhat[c], t, &dw));
        radiance(albedo, env.energy, yv).map(|b| b as f32)
    })
}

/// Another bake of the scene's mesh, integrated exactly.
pub struct OtherBake {
    /// Name in tables and file names.
    pub name: String,
    /// The bake.
    pub bake: Box<Bake>,
    /// Its own maps, by name: resampled to this bake's resolution where it is not the
    /// scene's (a bake at N = 32 scored against an N = 64 reference), or resampled
    /// otherwise (the prepared resampler's maps).
    pub environments: Vec<Environment>,
}

impl OtherBake {
    /// That the bake has `vertices` vertices.
    fn check_vertices(&self, vertices: usize) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.bake.info().vertex_count as usize == vertices,
            "bake {} is not of the scene's mesh ({} vertices, the scene has {vertices})",
            self.name,
            self.bake.info().vertex_count
        );
        Ok(())
    }

    /// This bake's own map of `env`'s name, else `env` if it is at this bake's
    /// resolution.
    fn environment<'a>(&'a self, env: &'a Environment) -> anyhow::Result<&'a Environment> {
        let own = self.environments.iter().find(|e| e.name == env.name && e.texels.len() == self.bake.texels());
        match own {
            Some(own) => Ok(own),
            None if env.texels.len() == self.bake.texels() => Ok(env),
            None => anyhow::bail!("bake {} is at another resolution and has no map {} at its own", self.name, env.name),
        }
    }
}

impl Method for OtherBake {
    fn label(&self) -> String {
        self.name.clone()
    }

    fn slug(&self) -> String {
        super::slug_of(&self.name)
    }

    fn storage(&self) -> MethodStorage {
        let texels = self.bake.texels();
        MethodStorage {
            bytes_per_vertex: (2 * texels) as f64,
            stored_as: format!("{texels} x f16 (the bake)"),
            shared_bytes: 0,
        }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Reference
    }

    fn check_scene(&self, _scene: &Bake, positions: &[Vec3]) -> anyhow::Result<()> {
        self.check_vertices(positions.len())
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        self.check_vertices(vertices)?;
        let env = self.environment(env)?;
        let start = Instant::now();
        let out = reference_radiance(&self.bake, env, albedo)?;
        Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
    }
}
