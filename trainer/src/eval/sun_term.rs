//! The sun term (issue 49) as a method: a map's sun found and split off by the
//! runtime's rule (`nbf_runtime::sun`), the rest of the light shaded by another
//! method (a blob, or the bake exactly), the sun by each vertex's visibility at its
//! direction times its cosine:
//! `B_c += albedo_c / pi * E_sun,c * V(w_sun) max(0, n . w_sun)`.
//!
//! The visibility is a candidate code (`visibility`) fitted here on the scene's
//! bake, at the inner method's bytes plus 16; or the bake's own texel at the sun, the
//! reference row of what a perfect code would give. Neither is in the blob yet.

use glam::Vec3;
use nbf_runtime::octahedral::{Octahedral, SolidAngles};
use nbf_runtime::sun::split_sun;

use super::environment::Environment;
use super::method::{Method, MethodRole, MethodStorage};
use super::visibility::{VISIBILITY_BYTES, VisibilityLayout, fit_scene};
use crate::scene::bake::Bake;

/// Where the sun term's visibility comes from.
pub enum SunVisibility {
    /// A code per vertex.
    Code {
        /// Its layout.
        layout: VisibilityLayout,
        /// Every vertex's.
        codes: Vec<[u8; VISIBILITY_BYTES]>,
        /// Half the width of each edge's ramp, in radians.
        softness: f32,
    },
    /// The bake's texel at the sun (a reference: the whole bake per vertex).
    Bake(Box<Bake>),
}

/// Every vertex's visibility and normal, shared by each method that adds the sun
/// term with them.
pub struct SunCodes {
    visibility: SunVisibility,
    normals: Vec<Vec3>,
    n: u32,
}

impl SunCodes {
    /// The codes of every vertex of `scene` in `layout`, each edge a ramp
    /// `2 softness_texels` texel widths wide.
    pub fn fit(scene: &Bake, layout: VisibilityLayout, softness_texels: f32) -> anyhow::Result<Self> {
        let progress = crate::io::progress::spinner(&format!("fitting the visibility codes ({})", layout.name()));
        let codes = fit_scene(scene, layout)?;
        progress.finish_and_clear();
        let n = scene.info().settings.resolution;
        let softness = softness_texels * (4.0 * std::f32::consts::PI).sqrt() / n as f32;
        Self::new(scene, SunVisibility::Code { layout, codes, softness })
    }

    /// The bake `scene` itself as the visibility (opened again from its file).
    pub fn exact(scene: &Bake) -> anyhow::Result<Self> {
        Self::new(scene, SunVisibility::Bake(Box::new(Bake::open(scene.path())?)))
    }

    fn new(scene: &Bake, visibility: SunVisibility) -> anyhow::Result<Self> {
        let rows = scene.rows()?;
        let normals = (0..rows.len()).map(|r| rows.normal(r)).collect();
        Ok(Self { visibility, normals, n: scene.info().settings.resolution })
    }

    /// How tables name it.
    fn name(&self) -> String {
        match &self.visibility {
            SunVisibility::Code { layout, .. } => layout.name(),
            SunVisibility::Bake(_) => "the bake's visibility".into(),
        }
    }

    /// `V(d) max(0, n . d)` of every vertex, and its time per vertex in ns.
    fn shadowed_cosines(&self, d: Vec3) -> anyhow::Result<(Vec<f32>, f64)> {
        let start = std::time::Instant::now();
        let out = match &self.visibility {
            SunVisibility::Code { layout, codes, softness } => codes
                .iter()
                .zip(&self.normals)
                .map(|(code, normal)| {
                    let cosine = normal.dot(d).max(0.0);
                    if cosine > 0.0 { layout.visibility(code, *normal, d, *softness) * cosine } else { 0.0 }
                })
                .collect(),
            SunVisibility::Bake(bake) => {
                let t = Octahedral::new(self.n).index_of(d);
                bake.par_map_rows(|_, row| row[t])?
            }
        };
        Ok((out, start.elapsed().as_secs_f64() * 1e9 / self.normals.len().max(1) as f64))
    }
}

/// Another method with the sun term added.
pub struct SunTerm {
    /// What shades the light without its sun.
    pub inner: Box<dyn Method>,
    /// The visibility the sun is shaded with.
    pub codes: std::sync::Arc<SunCodes>,
}

impl Method for SunTerm {
    fn label(&self) -> String {
        format!("{} + sun term ({})", self.inner.label(), self.codes.name())
    }

    fn slug(&self) -> String {
        super::slug_of(&self.label())
    }

    fn storage(&self) -> MethodStorage {
        let inner = self.inner.storage();
        let (bytes, what) = match &self.codes.visibility {
            SunVisibility::Code { .. } => (VISIBILITY_BYTES as u64, "visibility".to_string()),
            SunVisibility::Bake(bake) => (bake.storage().bytes_per_vertex(self.codes.n), "the bake's".into()),
        };
        MethodStorage {
            bytes_per_vertex: inner.bytes_per_vertex + bytes as f64,
            stored_as: format!("{} + {bytes} B {what}", inner.stored_as),
            shared_bytes: inner.shared_bytes,
        }
    }

    fn role(&self) -> MethodRole {
        match self.codes.visibility {
            SunVisibility::Code { .. } => self.inner.role(),
            SunVisibility::Bake(_) => MethodRole::Reference,
        }
    }

    fn check_scene(&self, scene: &Bake, positions: &[Vec3]) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.codes.normals.len() == positions.len(),
            "the sun term's visibility is of {} vertices, the scene has {}",
            self.codes.normals.len(),
            positions.len()
        );
        self.inner.check_scene(scene, positions)
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        let n = self.codes.n;
        anyhow::ensure!(env.texels.len() == (n * n) as usize, "map {} is not at the sun term's side {n}", env.name);
        let mut texels = env.texels.clone();
        let mut table = vec![0.0f32; (n as usize).div_ceil(2).pow(2)];
        let angles = SolidAngles::new(Octahedral::new(n), &mut table);
        let sun = split_sun(&mut texels, &angles).map_err(|e| anyhow::anyhow!("map {}: {e}", env.name))?;
        let Some(sun) = sun else { return self.inner.radiance(env, vertices, albedo) };
        let rest = Environment::from_texels(env.name.clone(), texels, n);
        let (mut out, ns) = self.inner.radiance(&rest, vertices, albedo)?;
        let (shadowed, sun_ns) = self.codes.shadowed_cosines(sun.direction)?;
        let scale: [f32; 3] = std::array::from_fn(|c| albedo[c] / std::f32::consts::PI * sun.energy[c]);
        for (b, v) in out.iter_mut().zip(shadowed) {
            for c in 0..3 {
                b[c] += scale[c] * v;
            }
        }
        Ok((out, ns + sun_ns))
    }
}
