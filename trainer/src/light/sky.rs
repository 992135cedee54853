//! Skies with a sun as files: the runtime's Preetham sky ([`nbf_runtime::sky`])
//! rendered into an equirectangular .hdr, its sun disc splatted with its exact
//! energy, one map or a sweep of sun positions; or a sweep straight into an
//! environment set, as a time-of-day engine lights (no image, no resample).

use std::path::{Path, PathBuf};

use anyhow::ensure;
use nbf_runtime::resample::equirect_direction;
use nbf_runtime::sky::{SUN_ANGULAR_RADIUS, Sky, SkyParams};

use crate::io::image::{EquirectImage, write_hdr};
use crate::light::envs::{EnvSetInfo, EnvSettings, MapInfo, SetBuilder};

/// Sub-samples per pixel axis that find the sun disc's share of a pixel.
const DISC_SAMPLES: u32 = 16;

/// Renders `sky` into a `width` x `width / 2` equirectangular image (the layout of
/// [`nbf_runtime::resample::Equirect`]): the sky and ground at 2 x 2 points per
/// pixel, then the sun's disc, its energy `L_sun * solid angle` shared among the
/// pixels it covers (by `DISC_SAMPLES^2` points each) and exact however small the
/// pixels are against it. A disc that falls between all points goes whole into the
/// pixel of its centre.
pub fn render_equirect(sky: &Sky, width: u32) -> anyhow::Result<EquirectImage> {
    ensure!(
        (2..=16384).contains(&width) && width.is_multiple_of(2),
        "sky width must be even, 2 to 16384 (got {width})"
    );
    let (w, h) = (width as usize, width as usize / 2);
    let (dtheta, dphi) = (std::f64::consts::PI / h as f64, std::f64::consts::TAU / w as f64);
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let mut sum = [0.0f32; 3];
            for (a, b) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                let d = equirect_direction(dtheta * (y as f64 + b), dphi * (x as f64 + a));
                let l = sky.radiance(d.as_vec3());
                for c in 0..3 {
                    sum[c] += 0.25 * l[c];
                }
            }
            pixels.push(sum);
        }
    }
    let mut image = EquirectImage { width, height: width / 2, pixels };
    add_sun_disc(&mut image, sky);
    Ok(image)
}

fn add_sun_disc(image: &mut EquirectImage, sky: &Sky) {
    let sun = sky.sun();
    let (w, h) = (image.width as usize, image.height as usize);
    let (dtheta, dphi) = (std::f64::consts::PI / h as f64, std::f64::consts::TAU / w as f64);
    let centre = sun.direction.as_dvec3().normalize();
    let cos_radius = SUN_ANGULAR_RADIUS.cos();
    let theta = centre.y.clamp(-1.0, 1.0).acos();
    let phi = centre.z.atan2(centre.x).rem_euclid(std::f64::consts::TAU);
    // Rows and columns that can hold part of the disc, a pixel of margin around it.
    let row = |t: f64| ((t / dtheta).floor().max(0.0) as usize).min(h - 1);
    let rows = row(theta - SUN_ANGULAR_RADIUS - dtheta)..=row(theta + SUN_ANGULAR_RADIUS + dtheta);
    let sin_nearest = (theta - SUN_ANGULAR_RADIUS).sin().min((theta + SUN_ANGULAR_RADIUS).sin());
    let half_width = if sin_nearest <= SUN_ANGULAR_RADIUS {
        w as i64
    } else {
        ((SUN_ANGULAR_RADIUS / sin_nearest).asin() / dphi).ceil() as i64 + 1
    };
    let column = (phi / dphi).floor() as i64;
    let columns: Vec<usize> = if 2 * half_width + 1 >= w as i64 {
        (0..w).collect()
    } else {
        (column - half_width..=column + half_width).map(|x| x.rem_euclid(w as i64) as usize).collect()
    };
    let s = f64::from(DISC_SAMPLES);
    let mut covered = Vec::new();
    for y in rows {
        for &x in &columns {
            let mut hits = 0u32;
            for b in 0..DISC_SAMPLES {
                for a in 0..DISC_SAMPLES {
                    let t = dtheta * (y as f64 + (f64::from(b) + 0.5) / s);
                    let p = dphi * (x as f64 + (f64::from(a) + 0.5) / s);
                    if equirect_direction(t, p).dot(centre) >= cos_radius {
                        hits += 1;
                    }
                }
            }
            if hits > 0 {
                covered.push((y, x, f64::from(hits) / (s * s) * image.pixel_solid_angle(y)));
            }
        }
    }
    if covered.is_empty() {
        covered.push((row(theta), (column.rem_euclid(w as i64)) as usize, 1.0));
    }
    let total: f64 = covered.iter().map(|c| c.2).sum();
    let energy = sun.energy();
    for (y, x, weight) in covered {
        let dw = image.pixel_solid_angle(y);
        let pixel = &mut image.pixels[y * w + x];
        for c in 0..3 {
            pixel[c] += (energy[c] * weight / total / dw) as f32;
        }
    }
}

/// The sun positions and turbidities of a sweep, every combination.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Sun elevations, degrees.
    pub elevations: Vec<f32>,
    /// Sun azimuths, degrees.
    pub azimuths: Vec<f32>,
    /// Turbidities.
    pub turbidities: Vec<f32>,
    /// Ground albedo.
    pub ground_albedo: f32,
}

impl Sweep {
    /// Every sky of the sweep, elevation slowest, with its file name.
    pub fn skies(&self) -> Vec<(String, SkyParams)> {
        let mut out = Vec::new();
        for &elevation_degrees in &self.elevations {
            for &azimuth_degrees in &self.azimuths {
                for &turbidity in &self.turbidities {
                    let name = format!("sky-e{elevation_degrees}-a{azimuth_degrees}-t{turbidity}.hdr");
                    out.push((
                        name,
                        SkyParams { elevation_degrees, azimuth_degrees, turbidity, ground_albedo: self.ground_albedo },
                    ));
                }
            }
        }
        out
    }
}

/// Writes the sweep's maps: one map to `out` itself when it names an .hdr file,
/// else every map into the folder `out`. Returns the files written.
pub fn write_sweep(sweep: &Sweep, width: u32, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let skies = sweep.skies();
    ensure!(!skies.is_empty(), "no sky to write: give at least one elevation, azimuth and turbidity");
    let single_file = out.extension().is_some_and(|e| e.eq_ignore_ascii_case("hdr"));
    ensure!(
        !single_file || skies.len() == 1,
        "{} names one .hdr file but the sweep holds {} skies: give a folder",
        out.display(),
        skies.len()
    );
    let progress = crate::io::progress::bar(skies.len() as u64, "skies");
    let mut written = Vec::new();
    for (name, params) in skies {
        let path = if single_file { out.to_path_buf() } else { out.join(name) };
        let sky = Sky::new(params).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        write_hdr(&render_equirect(&sky, width)?, &path)?;
        written.push(path);
        progress.inc(1);
    }
    progress.finish_and_clear();
    Ok(written)
}

/// Points per texel side where the sky is evaluated into an octahedral map (the sun
/// goes whole into its texel): 2 x 2 keep the horizon's texels within 0.2%.
pub const OCTAHEDRAL_SAMPLES: u32 = 2;

/// Writes the sweep's skies as the environment set file `out` at side `n`, each
/// evaluated straight into the octahedral map ([`Sky::octahedral_into`]): what an
/// engine's time of day lights with, for training on it. A map's `source` is the
/// name its .hdr file would have.
pub fn write_sweep_set(sweep: &Sweep, n: u32, out: &Path) -> anyhow::Result<EnvSetInfo> {
    ensure!((1..=256).contains(&n), "--res must be 1..=256");
    let skies = sweep.skies();
    ensure!(!skies.is_empty(), "no sky to write: give at least one elevation, azimuth and turbidity");
    let mut builder = SetBuilder::new(skies.len(), n);
    let mut maps = Vec::with_capacity(skies.len());
    let mut texels = vec![[0.0f32; 3]; (n * n) as usize];
    for (name, params) in skies {
        let sky = Sky::new(params).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        sky.octahedral_into(n, OCTAHEDRAL_SAMPLES, &mut texels).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        builder.push(&texels).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        maps.push(MapInfo { source: name, rotation: glam::Quat::IDENTITY.to_array() });
    }
    let settings = EnvSettings { resolution: n, rotations: 1, max_tilt_degrees: 0.0, seed: 0, sun_fraction: 0.0 };
    let info = EnvSetInfo { settings, maps };
    builder.finish(&info, out)?;
    Ok(info)
}
