//! An environment map as `nbf eval` shades with it: its texels at the scene's
//! resolution, loaded from a file or made.

use std::path::Path;

use glam::Quat;
use nbf_runtime::resample::{Equirect, PreparedMap, energy, resample_equirect};

use crate::io::image::load_equirect;
use crate::scene::truth::solid_angles;

/// An environment at the scene's resolution.
pub struct Environment {
    /// File stem, used for folder names.
    pub name: String,
    /// Octahedral RGB radiance.
    pub texels: Vec<[f32; 3]>,
    /// `E_c`.
    pub energy: [f32; 3],
    /// `Lhat_c,t dw_t` per channel.
    pub weights: [Vec<f32>; 3],
}

impl Environment {
    /// Loads an equirectangular .hdr or .exr and resamples it to side `n`, unrotated.
    pub fn load(path: &Path, n: u32) -> anyhow::Result<Self> {
        Self::load_by(path, n, |source, texels| resample_equirect(source, Quat::IDENTITY, n, texels))
    }

    /// [`Self::load`] by the runtime's prepared resampler, which turns a map every
    /// frame (`PreparedMap`): what an engine that rotates the map sees, to score
    /// against the exact resampling.
    pub fn load_prepared(path: &Path, n: u32) -> anyhow::Result<Self> {
        Self::load_by(path, n, |source, texels| {
            // Over the limits there is no length; preparing into no storage says why.
            let len = PreparedMap::equirect_storage_len(source.width, source.height, n).unwrap_or(0);
            PreparedMap::from_equirect(source, n, &mut vec![0.0f32; len])?.resample_into(Quat::IDENTITY, texels)
        })
    }

    /// The map at `path` resampled to side `n` by `resample`.
    fn load_by(
        path: &Path,
        n: u32,
        resample: impl FnOnce(&Equirect<'_>, &mut [[f32; 3]]) -> Result<(), nbf_runtime::Error>,
    ) -> anyhow::Result<Self> {
        let source = load_equirect(path)?;
        let mut texels = vec![[0.0f32; 3]; (n * n) as usize];
        resample(&source.view(), &mut texels).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let name = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        Ok(Self::from_texels(name, texels, n))
    }

    /// An environment from octahedral texels.
    pub fn from_texels(name: String, texels: Vec<[f32; 3]>, n: u32) -> Self {
        let e = energy(&texels, n);
        let dw = solid_angles(n);
        let weights = std::array::from_fn(|c| {
            let scale = if e[c] > 0.0 { 1.0 / e[c] } else { 0.0 };
            texels.iter().zip(&dw).map(|(t, &w)| (f64::from(t[c].max(0.0)) * scale) as f32 * w).collect()
        });
        Self { name, texels, energy: e.map(|x| x as f32), weights }
    }

    /// The normalized channel `Lhat_c` (what `truth::y` integrates with).
    pub(super) fn lhat(&self, c: usize, dw: &[f32]) -> Vec<f32> {
        self.weights[c].iter().zip(dw).map(|(w, d)| w / d).collect()
    }
}
