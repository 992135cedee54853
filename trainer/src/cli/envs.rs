//! `nbf envs`: HDR maps resampled (and rotated) into an octahedral environment set.

use std::path::PathBuf;

use anyhow::Context as _;

use super::{Low, float_in};
use crate::io::image::collect_files;
use crate::io::progress::count;
use crate::light::envs::{EnvSettings, prepare};

#[derive(clap::Args)]
pub(super) struct Args {
    /// Files, or folders of .hdr and .exr files.
    #[arg(long = "in", required = true, num_args = 1..)]
    inputs: Vec<PathBuf>,
    /// Octahedral map side N, 1 to 1024.
    #[arg(long, visible_alias = "resolution", default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=1024))]
    res: u32,
    /// Maps per file: the file itself, then random rotations; 1 to 4096.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096))]
    rotations: u32,
    /// Largest tilt of a random rotation, in degrees, 0 to 180.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 180.0, Low::Closed))]
    max_tilt: f32,
    /// Seed of the rotations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fraction of the rotated maps that get a synthetic sun added, 0 to 1.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 1.0, Low::Closed))]
    sun_fraction: f32,
    /// Output environment set file.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args { inputs, res, rotations, max_tilt, seed, sun_fraction, out } = args;
    let files = collect_files(&inputs)?;
    let settings = EnvSettings { resolution: res, rotations, max_tilt_degrees: max_tilt, seed, sun_fraction };
    let info = prepare(&files, &settings, &out).context("preparing environment maps")?;
    eprintln!(
        "wrote {} from {} to {}",
        count(info.maps.len(), "map", "maps"),
        count(files.len(), "file", "files"),
        out.display()
    );
    Ok(())
}
