//! `nbf bake`: a mesh's transfer images, or every part's of a scene list, by ray casting.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use super::{Low, float_in};
use crate::io::mesh::{self, UpAxis};
use crate::io::progress::count;
use crate::scene::bake::rays::{bake_part_to_file, bake_to_file};
use crate::scene::bake::{BakeSettings, BakeStats};
use crate::scene::list::SceneList;
use crate::scene::raycast::RayScene;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Mesh file: .ply, .obj, .off, .gltf or .glb, optionally .gz.
    #[arg(long, required_unless_present = "scene_list", conflicts_with = "scene_list")]
    mesh: Option<PathBuf>,
    /// A level instead of one mesh: a scene list (TOML, docs/SCENES.md) whose every
    /// object (and floor) is baked against the whole scene into `--out`/NAME.bake.
    #[arg(long, conflicts_with_all = ["floor", "floor_size", "floor_resolution", "up", "vertices"])]
    scene_list: Option<PathBuf>,
    /// With --scene-list: bake only this object (a name, `floor`, or an index from 0),
    /// what a farm's array task bakes; --shard then splits the object.
    #[arg(long, requires = "scene_list")]
    object: Option<String>,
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
    /// Jittered rays per texel, 1 to 4096. One ray per texel (and no --edge-rays)
    /// stores a bit per texel (trainer/DATASET.md).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4096))]
    rays_per_texel: u32,
    /// Rays added to each texel on a shadow edge or the horizon, 0 to 4096: a truth
    /// that converges where rays disagree and takes the exact mean cosine elsewhere.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=4096))]
    edge_rays: u32,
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
    /// Output bake file (with --scene-list: the folder the bakes go to).
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        mesh,
        scene_list,
        object,
        floor,
        floor_size,
        floor_resolution,
        up,
        res,
        rays_per_texel,
        edge_rays,
        vertices,
        shard,
        seed,
        out,
    } = args;
    let settings = BakeSettings { resolution: res, rays_per_texel, seed, edge_rays, ..BakeSettings::default() };
    let Some(mesh) = mesh else {
        let list = SceneList::load(scene_list.as_deref().context("--mesh or --scene-list is required")?)?;
        return bake_scene_list(&list, object.as_deref(), shard, &settings, &out);
    };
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
    let stats = bake_to_file(&m, floor_first, &mesh.display().to_string(), &settings, vertices, &out)?;
    report_stats(&stats, &out);
    Ok(())
}

/// Every part of `list` (or the one named), each into `out`/NAME.bake.
fn bake_scene_list(
    list: &SceneList,
    object: Option<&str>,
    shard: Option<(u32, u32)>,
    settings: &BakeSettings,
    out: &Path,
) -> anyhow::Result<()> {
    let only = object.map(|name| list.find_part(name)).transpose()?;
    anyhow::ensure!(
        shard.is_none() || only.is_some(),
        "--shard with --scene-list splits one object: name it with --object"
    );
    let assembled = list.assemble()?;
    let scene = RayScene::new(&assembled.mesh.positions, &assembled.mesh.triangles);
    eprintln!(
        "{}: {} in {}, {}",
        list.path.display(),
        count(assembled.mesh.positions.len(), "vertex", "vertices"),
        count(assembled.parts.len(), "part", "parts"),
        count(assembled.mesh.triangles.len(), "triangle", "triangles")
    );
    std::fs::create_dir_all(out).with_context(|| format!("cannot create the folder {}", out.display()))?;
    for part in assembled.parts.iter().filter(|p| only.is_none_or(|name| p.name == name)) {
        let vertices = part.vertices.end - part.vertices.start;
        let range = shard.map(|(i, n)| shard_range(i, n, vertices)).transpose()?;
        let path = out.join(format!("{}.bake", part.name));
        let stats = bake_part_to_file(&assembled, &scene, part, settings, range, &path)?;
        report_stats(&stats, &path);
    }
    Ok(())
}

fn report_stats(stats: &BakeStats, out: &Path) {
    eprintln!(
        "baked {} ({} rays) in {:.1} s: {:.2} M rays/s; wrote {}",
        count(stats.vertices, "vertex", "vertices"),
        stats.rays,
        stats.seconds,
        stats.rays as f64 / stats.seconds / 1e6,
        out.display()
    );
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
