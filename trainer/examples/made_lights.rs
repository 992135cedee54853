//! Writes held-out lights of kinds the training maps lack, as equirectangular .hdr
//! files, for choosing designs on lights the training never saw (issue 49): rooms lit
//! by a few small bright lamps and a window, and nights of a dim sky, a moon and far
//! street lights near the horizon. Each light is a disc of constant radiance with
//! its energy set exactly (`radiance = energy / solid angle`), so the maps span a
//! known dynamic range.
//!
//! `cargo run --release -p nbf-trainer --example made_lights -- OUT_DIR [COUNT] [WIDTH]`
//!
//! Writes `interior-<i>.hdr` and `night-<i>.hdr`, `i` in `0..COUNT` (default 3), each
//! `WIDTH x WIDTH / 2` (default 1024), laid out from a seed per map.
use std::path::PathBuf;

use glam::Vec3;
use nbf_runtime::resample::equirect_direction;
use nbf_trainer::fit::rng::SplitMix;
use nbf_trainer::io::image::{EquirectImage, write_hdr};

/// A disc light: where, how wide (radians) and how much it gives (radiance times
/// solid angle, per channel).
struct Disc {
    direction: Vec3,
    radius: f32,
    energy: [f32; 3],
}

/// A map: a background by direction, then its discs.
struct Scene {
    background: Box<dyn Fn(Vec3) -> [f32; 3]>,
    discs: Vec<Disc>,
}

fn direction(elevation_degrees: f32, azimuth_degrees: f32) -> Vec3 {
    let (e, a) = (elevation_degrees.to_radians(), azimuth_degrees.to_radians());
    Vec3::new(e.cos() * a.cos(), e.sin(), e.cos() * a.sin())
}

/// A room: warm walls, a darker floor, 2 to 4 ceiling lamps of 2 to 4 degrees and a
/// window's patch of sky on one wall; the lamps hold most of the energy.
fn interior(rng: &mut SplitMix) -> Scene {
    let wall = [0.06, 0.05, 0.04];
    let background = Box::new(move |d: Vec3| if d.y < -0.2 { [0.02, 0.018, 0.015] } else { wall });
    let mut discs = Vec::new();
    let lamps = 2 + (rng.uniform() * 3.0) as usize;
    for _ in 0..lamps {
        let d = direction(40.0 + rng.uniform() * 45.0, rng.uniform() * 360.0);
        let radius = (2.0 + rng.uniform() * 2.0f32).to_radians();
        let e = 1.0 + rng.uniform() * 2.0;
        discs.push(Disc { direction: d, radius, energy: [e, e * 0.85, e * 0.65] });
    }
    let window = direction(10.0 + rng.uniform() * 20.0, rng.uniform() * 360.0);
    discs.push(Disc { direction: window, radius: 12f32.to_radians(), energy: [0.6, 0.7, 0.9] });
    Scene { background, discs }
}

/// A night: a dim blue sky, a moon of 0.3 degrees anywhere from 5 to 60 degrees
/// up, and 3 to 6 street lights of 0.5 degrees just above the horizon.
fn night(rng: &mut SplitMix) -> Scene {
    let background = Box::new(|d: Vec3| if d.y < 0.0 { [0.0005, 0.0005, 0.0006] } else { [0.002, 0.003, 0.006] });
    let mut discs = vec![Disc {
        direction: direction(5.0 + rng.uniform() * 55.0, rng.uniform() * 360.0),
        radius: 0.3f32.to_radians(),
        energy: [0.02, 0.02, 0.022],
    }];
    let lights = 3 + (rng.uniform() * 4.0) as usize;
    for _ in 0..lights {
        let d = direction(0.5 + rng.uniform() * 3.0, rng.uniform() * 360.0);
        discs.push(Disc { direction: d, radius: 0.5f32.to_radians(), energy: [0.01, 0.007, 0.003] });
    }
    Scene { background, discs }
}

/// The map at `width`: the background at the pixel's centre, then each disc's
/// radiance over the share of the pixel's 8 x 8 points inside it.
fn render(scene: &Scene, width: u32) -> EquirectImage {
    let (w, h) = (width as usize, width as usize / 2);
    let (dtheta, dphi) = (std::f64::consts::PI / h as f64, std::f64::consts::TAU / w as f64);
    let radiance: Vec<[f32; 3]> = scene
        .discs
        .iter()
        .map(|disc| {
            let solid_angle = std::f32::consts::TAU * (1.0 - disc.radius.cos());
            disc.energy.map(|e| e / solid_angle)
        })
        .collect();
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let centre = equirect_direction(dtheta * (y as f64 + 0.5), dphi * (x as f64 + 0.5)).as_vec3();
            let mut value = (scene.background)(centre);
            for (disc, l) in scene.discs.iter().zip(&radiance) {
                if centre.angle_between(disc.direction) > disc.radius + 2.0 * dtheta as f32 {
                    continue;
                }
                let samples = 8;
                let mut inside = 0;
                for sy in 0..samples {
                    for sx in 0..samples {
                        let (a, b) = ((sx as f64 + 0.5) / samples as f64, (sy as f64 + 0.5) / samples as f64);
                        let d = equirect_direction(dtheta * (y as f64 + b), dphi * (x as f64 + a)).as_vec3();
                        inside += usize::from(d.angle_between(disc.direction) <= disc.radius);
                    }
                }
                let share = inside as f32 / (samples * samples) as f32;
                value.iter_mut().zip(l).for_each(|(v, l)| *v = *v * (1.0 - share) + l * share);
            }
            pixels.push(value);
        }
    }
    EquirectImage { width, height: h as u32, pixels }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!((2..=4).contains(&args.len()), "usage: made_lights OUT_DIR [COUNT] [WIDTH]");
    let out = PathBuf::from(&args[1]);
    let count: u64 = args.get(2).map_or(Ok(3), |s| s.parse())?;
    let width: u32 = args.get(3).map_or(Ok(1024), |s| s.parse())?;
    anyhow::ensure!(width >= 2 && width.is_multiple_of(2), "WIDTH must be even");
    std::fs::create_dir_all(&out)?;
    for i in 0..count {
        for (kind, make) in [("interior", interior as fn(&mut SplitMix) -> Scene), ("night", night)] {
            let mut rng = SplitMix::new(1000 * i + kind.len() as u64);
            let path = out.join(format!("{kind}-{i}.hdr"));
            write_hdr(&render(&make(&mut rng), width), &path)?;
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}
