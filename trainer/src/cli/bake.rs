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
    #[arg(long, value_parser = parse_range, conflicts_with = "shard")]
    vertices: Option<std::ops::Range<u32>>,
    /// Bake shard I of N (0-based): vertices I * V / N .. (I + 1) * V / N of the V
    /// vertices of mesh and floor, what a farm's array task I of N bakes
    /// (`scripts/slurm/`, docs/FARM.md); join them with `nbf merge`.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(u32, u32)>,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output bake file.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args { mesh, floor, floor_size, floor_resolution, up, res, rays_per_texel, vertices, shard, seed, out } = args;
    let (mut m, report) = mesh::load(&mesh, up)?;
    eprintln!(
        "{}: {}, {}; {report}",
        mesh.display(),
        count(m.positions.len(), "vertex", "vertices"),
        count(m.triangles.len(), "triangle", "triangles")
    );
    let floor_first = floor.then(|| m.add_floor(floor_size, floor_resolution));
    let vertices = match shard {
        Some((i, n)) => Some(shard_range(i, n, m.positions.len() as u32)?),
        None => vertices,
    };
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

fn parse_shard(s: &str) -> Result<(u32, u32), String> {
    let (i, n) = s.split_once('/').ok_or("expected I/N, shard I of N counted from 0")?;
    let (i, n) = (i.parse::<u32>().map_err(|e| e.to_string())?, n.parse::<u32>().map_err(|e| e.to_string())?);
    if i < n { Ok((i, n)) } else { Err(format!("shard {i} of {n}: I runs from 0 to N - 1")) }
}

/// Vertices of shard `i` of `n` among `total`: contiguous, in order, covering all.
fn shard_range(i: u32, n: u32, total: u32) -> anyhow::Result<std::ops::Range<u32>> {
    let at = |k: u32| (u64::from(k) * u64::from(total) / u64::from(n)) as u32;
    let range = at(i)..at(i + 1);
    anyhow::ensure!(!range.is_empty(), "shard {i} of {n} of {total} vertices is empty: use at most {total} shards");
    Ok(range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_tile_the_vertices_in_order() {
        for (n, total) in [(1, 7), (4, 104_346), (3, 10), (7, 7)] {
            let ranges: Vec<_> = (0..n).map(|i| shard_range(i, n, total).unwrap()).collect();
            assert_eq!(ranges[0].start, 0);
            assert_eq!(ranges.last().unwrap().end, total);
            assert!(ranges.windows(2).all(|w| w[0].end == w[1].start), "{ranges:?}");
        }
        assert!(shard_range(0, 8, 7).unwrap_err().to_string().contains("at most 7 shards"));
        assert_eq!(parse_shard("2/4"), Ok((2, 4)));
        assert!(parse_shard("4/4").is_err() && parse_shard("x").is_err());
    }
}
