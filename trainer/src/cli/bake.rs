//! `nbf bake`: a mesh's transfer images, by ray casting.

use std::path::PathBuf;

use super::{Low, float_in};
use crate::bake::{BakeSettings, bake_to_file};
use crate::mesh::{self, UpAxis};
use crate::progress::count;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Mesh file: .ply, .obj or .off, optionally .gz.
    #[arg(long)]
    mesh: PathBuf,
    /// Add a floor under the mesh to receive its shadow.
    #[arg(long)]
    floor: bool,
    /// Floor side as a multiple of the mesh's larger horizontal extent, in (0, 100].
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 100.0, Low::Open))]
    floor_size: f32,
    /// Floor vertices per side, 2 to 1024.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(2..=1024))]
    floor_resolution: u32,
    /// The file's up axis.
    #[arg(long, value_enum, default_value_t = UpAxis::Y)]
    up: UpAxis,
    /// Octahedral map side N, 1 to 1024.
    #[arg(long, visible_alias = "resolution", default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=1024))]
    res: u32,
    /// Jittered rays per texel, 1 to 4096.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4096))]
    rays_per_texel: u32,
    /// Bake only vertices A..B (a shard; join shards with `nbf merge`).
    #[arg(long, value_parser = parse_range)]
    vertices: Option<std::ops::Range<u32>>,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output bake file.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args { mesh, floor, floor_size, floor_resolution, up, res, rays_per_texel, vertices, seed, out } = args;
    let (mut m, report) = mesh::load(&mesh, up)?;
    eprintln!(
        "{}: {}, {}; {report}",
        mesh.display(),
        count(m.positions.len(), "vertex", "vertices"),
        count(m.triangles.len(), "triangle", "triangles")
    );
    let floor_first = floor.then(|| m.add_floor(floor_size, floor_resolution));
    let settings = BakeSettings { resolution: res, rays_per_texel, seed, ..BakeSettings::default() };
    let stats = bake_to_file(&m, floor_first, &mesh.display().to_string(), &settings, vertices, &out)?;
    eprintln!(
        "baked {} ({} rays) in {:.1} s: {:.2} M rays/s; wrote {}",
        count(stats.vertices as usize, "vertex", "vertices"),
        stats.rays,
        stats.seconds,
        stats.rays as f64 / stats.seconds / 1e6,
        out.display()
    );
    Ok(())
}

fn parse_range(s: &str) -> Result<std::ops::Range<u32>, String> {
    let (a, b) = s.split_once("..").ok_or("expected A..B")?;
    let (a, b) = (a.parse::<u32>().map_err(|e| e.to_string())?, b.parse::<u32>().map_err(|e| e.to_string())?);
    if a < b { Ok(a..b) } else { Err(format!("empty range {a}..{b}")) }
}
