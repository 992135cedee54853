//! `nbf`: bake transfer functions, prepare environment maps, train, export and inspect blobs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use nbf_trainer::bake::{BakeSettings, bake_to_file, merge};
use nbf_trainer::envmap::{EnvSettings, collect_files, prepare};
use nbf_trainer::mesh::{self, UpAxis};

#[derive(Parser)]
#[command(name = "nbf", version, about = "Neural basis functions for precomputed radiance transfer")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bake the transfer image T'(w) = V(w) max(0, n.w) of every vertex of a mesh.
    Bake {
        /// Mesh file: .ply, .obj or .off, optionally .gz.
        #[arg(long)]
        mesh: PathBuf,
        /// Add a floor under the mesh to receive its shadow.
        #[arg(long)]
        floor: bool,
        /// Floor side as a multiple of the mesh's larger horizontal extent.
        #[arg(long, default_value_t = 3.0)]
        floor_size: f32,
        /// Floor vertices per side.
        #[arg(long, default_value_t = 64)]
        floor_resolution: u32,
        /// The file's up axis.
        #[arg(long, value_enum, default_value_t = UpAxis::Y)]
        up: UpAxis,
        /// Octahedral map side N.
        #[arg(long, default_value_t = 32)]
        res: u32,
        /// Jittered rays per texel.
        #[arg(long, default_value_t = 4)]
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
    },
    /// Join bake shards of one mesh into one bake file.
    Merge {
        /// Output bake file.
        #[arg(long)]
        out: PathBuf,
        /// Shards, in any order.
        shards: Vec<PathBuf>,
    },
    /// Resample HDR environment maps (.hdr, .exr) into an octahedral environment set.
    Envs {
        /// Files, or folders of .hdr and .exr files.
        #[arg(long = "in", required = true, num_args = 1..)]
        inputs: Vec<PathBuf>,
        /// Octahedral map side N.
        #[arg(long, default_value_t = 32)]
        res: u32,
        /// Maps per file: the file itself, then random rotations.
        #[arg(long, default_value_t = 1)]
        rotations: u32,
        /// Largest tilt of a random rotation, in degrees.
        #[arg(long, default_value_t = 5.0)]
        max_tilt: f32,
        /// Seed of the rotations.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output environment set file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Validate a blob and print what it holds.
    Inspect {
        /// The .nbf file.
        file: PathBuf,
    },
}

fn parse_range(s: &str) -> Result<std::ops::Range<u32>, String> {
    let (a, b) = s.split_once("..").ok_or("expected A..B")?;
    let (a, b) = (a.parse::<u32>().map_err(|e| e.to_string())?, b.parse::<u32>().map_err(|e| e.to_string())?);
    if a < b { Ok(a..b) } else { Err(format!("empty range {a}..{b}")) }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Bake { mesh, floor, floor_size, floor_resolution, up, res, rays_per_texel, vertices, seed, out } => {
            let (mut m, report) = mesh::load(&mesh, up)?;
            eprintln!("{}: {} vertices, {} triangles; {report}", mesh.display(), m.positions.len(), m.triangles.len());
            let floor_first = floor.then(|| m.add_floor(floor_size, floor_resolution));
            let settings = BakeSettings { resolution: res, rays_per_texel, seed, ..BakeSettings::default() };
            let stats = bake_to_file(&m, floor_first, &mesh.display().to_string(), &settings, vertices, &out)?;
            eprintln!(
                "baked {} vertices ({} rays) in {:.1} s: {:.2} M rays/s; wrote {}",
                stats.vertices,
                stats.rays,
                stats.seconds,
                stats.rays as f64 / stats.seconds / 1e6,
                out.display()
            );
        }
        Command::Merge { out, shards } => {
            merge(&shards, &out)?;
            eprintln!("merged {} shards into {}", shards.len(), out.display());
        }
        Command::Envs { inputs, res, rotations, max_tilt, seed, out } => {
            let files = collect_files(&inputs)?;
            let settings = EnvSettings { resolution: res, rotations, max_tilt_degrees: max_tilt, seed };
            let info = prepare(&files, &settings, &out).context("preparing environment maps")?;
            eprintln!("wrote {} maps from {} files to {}", info.maps.len(), files.len(), out.display());
        }
        Command::Inspect { file } => print!("{}", nbf_trainer::inspect::inspect_file(&file)?),
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
