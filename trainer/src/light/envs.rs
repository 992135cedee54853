//! Environment sets: equirectangular maps resampled into the octahedral map (the
//! runtime's resampler: energy kept exactly), augmented with rotations and mixed
//! suns, in the environment set file the trainer learns from.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, ensure};
use glam::{Quat, Vec3};
use nbf_runtime::resample::{checked_energy, energy, resample_equirect};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::io::datafile::{ArraySpec, DataFile, DataFileWriter, Dtype, Kind, check_resolution};
use crate::io::image::load_equirect;

/// How to prepare an environment set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvSettings {
    /// Octahedral map side N.
    pub resolution: u32,
    /// Maps made from each file: the file as is, then random rotations.
    pub rotations: u32,
    /// Largest tilt of the up axis, in degrees (rotations about the up axis are uniform).
    pub max_tilt_degrees: f32,
    /// Seed of the rotations.
    pub seed: u64,
    /// Fraction of the rotated maps (not the originals) that get a synthetic sun
    /// added: 16 training files hold few suns, and the test maps' suns cast the
    /// hardest shadows.
    #[serde(default)]
    pub sun_fraction: f32,
}

/// Adds a synthetic sun to `octahedral`, maybe: with probability `fraction`, one
/// texel in a random direction 5 to 70 degrees above the horizon gets a warm light
/// holding 20 to 95% of the map's energy.
fn add_sun(octahedral: &mut [[f32; 3]], n: u32, fraction: f32, seed: u64) {
    let mut rng = crate::fit::rng::SplitMix::new(seed);
    if rng.uniform() >= fraction {
        return;
    }
    let elevation = (5.0 + 65.0 * rng.uniform()).to_radians();
    let azimuth = rng.uniform() * std::f32::consts::TAU;
    let d = Vec3::new(elevation.cos() * azimuth.cos(), elevation.sin(), elevation.cos() * azimuth.sin());
    let share = 0.2 + 0.75 * rng.uniform();
    let warmth = rng.uniform();
    let color = [1.0, 0.75 + 0.25 * warmth, 0.45 + 0.55 * warmth];
    let map = nbf_runtime::octahedral::Octahedral::new(n);
    let (i, j) = map.texel_of(d);
    let solid_angle = map.solid_angle(i, j);
    let e = energy(octahedral, n);
    let mean = (e[0] + e[1] + e[2]) / 3.0;
    let sun_energy = mean * f64::from(share / (1.0 - share));
    let texel = &mut octahedral[(j * n + i) as usize];
    for c in 0..3 {
        texel[c] += (sun_energy * f64::from(color[c]) / solid_angle) as f32;
    }
}

/// One map of a set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    /// Source file.
    pub source: String,
    /// Rotation applied, quaternion x, y, z, w.
    pub rotation: [f32; 4],
}

/// The metadata of an environment set file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSetInfo {
    /// How it was made.
    pub settings: EnvSettings,
    /// Its maps, in order.
    pub maps: Vec<MapInfo>,
}

/// The rotation of map `r` of a file: none for `r = 0`, else a uniform turn about +Y
/// and a tilt of up to `max_tilt` degrees about a random horizontal axis.
pub fn augmentation(seed: u64, file: usize, r: u32, max_tilt_degrees: f32) -> Quat {
    if r == 0 {
        return Quat::IDENTITY;
    }
    let mut rng = crate::fit::rng::SplitMix::new(seed ^ ((file as u64) << 32) ^ u64::from(r));
    let mut uniform = || rng.uniform();
    let yaw = uniform() * std::f32::consts::TAU;
    let axis_angle = uniform() * std::f32::consts::TAU;
    let tilt = (uniform() * 2.0 - 1.0) * max_tilt_degrees.to_radians();
    let axis = Vec3::new(axis_angle.cos(), 0.0, axis_angle.sin());
    Quat::from_axis_angle(axis, tilt) * Quat::from_rotation_y(yaw)
}

/// Resamples every file `rotations` times into the set file `out`: per map and
/// channel the normalized image `Lhat = L / E` (N * N f32, so that `sum Lhat dw = 1`)
/// and the energy `E`. Returns the set's metadata.
pub fn prepare(files: &[PathBuf], settings: &EnvSettings, out: &Path) -> anyhow::Result<EnvSetInfo> {
    ensure!((1..=256).contains(&settings.resolution), "--res must be 1..=256");
    ensure!(settings.rotations >= 1, "--rotations must be at least 1");
    let n = settings.resolution;
    let texels = (n * n) as usize;
    let mut maps = Vec::new();
    for (f, file) in files.iter().enumerate() {
        for r in 0..settings.rotations {
            let q = augmentation(settings.seed, f, r, settings.max_tilt_degrees);
            maps.push(MapInfo { source: file.display().to_string(), rotation: q.to_array() });
        }
    }
    let info = EnvSetInfo { settings: *settings, maps };
    let progress = crate::io::progress::bar(info.maps.len() as u64, "resampling");
    let mut writer = SetBuilder::new(info.maps.len(), n);
    for (f, (file, maps)) in files.iter().zip(info.maps.chunks(settings.rotations as usize)).enumerate() {
        let source = load_equirect(file)?;
        // A file's rotations in parallel, kept in order (N = 128: 192 KiB a map).
        let resampled: Vec<Vec<[f32; 3]>> = maps
            .par_iter()
            .enumerate()
            .map(|(r, map)| {
                let mut octahedral = vec![[0.0f32; 3]; texels];
                resample_equirect(&source.view(), Quat::from_array(map.rotation), n, &mut octahedral)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
                if r > 0 && settings.sun_fraction > 0.0 {
                    let seed = crate::fit::rng::mix(settings.seed ^ 0x5011 ^ ((f as u64) << 32) ^ r as u64);
                    add_sun(&mut octahedral, n, settings.sun_fraction, seed);
                }
                progress.inc(1);
                Ok(octahedral)
            })
            .collect::<anyhow::Result<_>>()?;
        for octahedral in &resampled {
            writer.push(octahedral).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        }
    }
    progress.finish_and_clear();
    writer.finish(&info, out)?;
    Ok(info)
}

/// The arrays of an environment set, map by map: energies come first in the file
/// but last from the work, so the (small) normalized images wait in memory.
pub struct SetBuilder {
    n: u32,
    energies: Vec<f32>,
    images: Vec<f32>,
}

impl SetBuilder {
    /// For `maps` maps of side `n`.
    pub fn new(maps: usize, n: u32) -> Self {
        Self { n, energies: Vec::with_capacity(maps * 3), images: Vec::with_capacity(maps * 3 * (n * n) as usize) }
    }

    /// Adds one octahedral map: its energy, checked to fit in f32, and per channel
    /// its image over that energy.
    pub fn push(&mut self, octahedral: &[[f32; 3]]) -> anyhow::Result<()> {
        let e = checked_energy(octahedral, self.n).map_err(|e| anyhow::anyhow!("{e}"))?;
        self.energies.extend(e.map(|x| x as f32));
        for c in 0..3 {
            let scale = if e[c] > 0.0 { 1.0 / e[c] } else { 0.0 };
            self.images.extend(octahedral.iter().map(|t| (f64::from(t[c]) * scale) as f32));
        }
        Ok(())
    }

    /// Writes the set file `out` with `info`, whose maps are those pushed.
    pub fn finish(self, info: &EnvSetInfo, out: &Path) -> anyhow::Result<()> {
        let count = self.energies.len() as u64 / 3;
        ensure!(count == info.maps.len() as u64, "{} maps pushed for {} in the metadata", count, info.maps.len());
        let specs = vec![
            ArraySpec::new("energy", Dtype::F32, count, 3),
            ArraySpec::new("radiance_hat", Dtype::F32, count * 3, u64::from(self.n * self.n)),
        ];
        let mut writer = DataFileWriter::create(out, Kind::Envs, &serde_json::to_value(info)?, specs)?;
        writer.write(bytemuck::cast_slice(&self.energies))?;
        writer.write(bytemuck::cast_slice(&self.images))?;
        writer.finish()?;
        Ok(())
    }
}

/// An environment set file, memory-mapped.
pub struct EnvSet {
    file: DataFile,
    info: EnvSetInfo,
}

impl EnvSet {
    /// Opens and validates a set file.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let file = DataFile::open(path)?;
        file.expect_kind(Kind::Envs)?;
        let info: EnvSetInfo = serde_json::from_value(file.metadata().clone())
            .with_context(|| format!("{}: bad environment set metadata", path.display()))?;
        check_resolution(path, info.settings.resolution)?;
        let set = Self { file, info };
        let (_, rows) = set.file.f32("energy", 3)?;
        ensure!(rows == set.info.maps.len() as u64, "{}: energy rows differ from the metadata", path.display());
        set.file.f32("radiance_hat", set.texels() as u64)?;
        Ok(set)
    }

    /// Its metadata.
    pub fn info(&self) -> &EnvSetInfo {
        &self.info
    }

    /// Maps in the set.
    pub fn len(&self) -> usize {
        self.info.maps.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.info.maps.is_empty()
    }

    /// N * N.
    pub fn texels(&self) -> usize {
        (self.info.settings.resolution * self.info.settings.resolution) as usize
    }

    /// Energy `E_c` of map `m`.
    pub fn energy(&self, m: usize) -> anyhow::Result<[f32; 3]> {
        let (e, _) = self.file.f32("energy", 3)?;
        let e = e.get(3 * m..3 * m + 3).with_context(|| format!("map {m} is not in the set ({} maps)", self.len()))?;
        Ok([e[0], e[1], e[2]])
    }

    /// Normalized image `Lhat_c` of map `m`, channel `c` (N * N values).
    pub fn radiance_hat(&self, m: usize, c: usize) -> anyhow::Result<&[f32]> {
        let (all, _) = self.file.f32("radiance_hat", self.texels() as u64)?;
        let t = self.texels();
        let row = 3 * m + c;
        all.get(row * t..(row + 1) * t).with_context(|| format!("map {m} is not in the set"))
    }

    /// Radiance (not normalized) of map `m` as octahedral RGB texels: what an engine
    /// hands to `Model::encode_light`.
    pub fn radiance_rgb(&self, m: usize) -> anyhow::Result<Vec<[f32; 3]>> {
        let e = self.energy(m)?;
        let channels = [self.radiance_hat(m, 0)?, self.radiance_hat(m, 1)?, self.radiance_hat(m, 2)?];
        Ok((0..self.texels()).map(|t| std::array::from_fn(|c| channels[c][t] * e[c])).collect())
    }
}
