//! The `nbf` command line: one module per subcommand, each with its arguments and
//! its `run`. `main.rs` only parses and dispatches; the work itself lives in the
//! library modules (`scene`, `light`, `train`, `export`, `eval`, ...).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

mod bake;
pub mod demo;
mod downsample;
mod envs;
mod eval;
mod export;
pub mod inspect;
mod merge;
mod render;
mod sky;
mod train;

/// The parsed command line.
#[derive(Parser)]
#[command(name = "nbf", version, about = "Neural basis functions for precomputed radiance transfer")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bake the transfer image T'(w) = V(w) max(0, n.w) of every vertex of a mesh.
    Bake(bake::Args),
    /// Join bake shards of one mesh into one bake file.
    Merge(merge::Args),
    /// Average a bake down to a coarser octahedral side, from the same rays: what a
    /// perfect code at that side would reach.
    Downsample(downsample::Args),
    /// Resample HDR environment maps (.hdr, .exr) into an octahedral environment set.
    Envs(envs::Args),
    /// Write clear skies with a sun (Preetham et al. 1999) as .hdr maps: one, or a
    /// sweep of sun elevations and azimuths for time of day.
    Sky(sky::Args),
    /// Train a model (nbf's coded recipe by default; the neural recipe, the linear one
    /// or the paper's networks by --config): stage 1, then stage 2.
    Train(train::Args),
    /// Encode a baked scene with a trained model and write the blob.
    Export(export::Args),
    /// Render a baked scene under an environment: the exact reference, and a blob's
    /// image with its error x5 when one is given.
    Render(render::Args),
    /// Compare SH, PCA and blobs on a baked scene under environments: images,
    /// contact sheets and a table (Markdown and JSON).
    Eval(Box<eval::Args>),
    /// The whole pipeline on built-in data: bake, train, export, render, compare.
    Demo(demo::Args),
    /// Validate any file nbf writes and print what it holds (`--json` for scripts).
    Inspect(inspect::Args),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Bake(args) => bake::run(args),
            Command::Merge(args) => merge::run(args),
            Command::Downsample(args) => downsample::run(args),
            Command::Envs(args) => envs::run(args),
            Command::Sky(args) => sky::run(args),
            Command::Train(args) => train::run(args),
            Command::Export(args) => export::run(args),
            Command::Render(args) => render::run(args),
            Command::Eval(args) => eval::run(*args),
            Command::Demo(args) => demo::run(args),
            Command::Inspect(args) => inspect::run(args),
        }
    }
}

/// Camera and material of the pictures (`render` and `eval`).
#[derive(clap::Args)]
struct ViewArgs {
    /// Camera azimuth about the up axis, degrees, -360 to 360. Turn it to see a mesh
    /// from another side: some face away at the default (e.g. `--azimuth 215`).
    #[arg(long, default_value_t = 35.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, -360.0, 360.0, Low::Closed))]
    azimuth: f32,
    /// What the camera fits into its view: the whole scene (object and floor), the
    /// object alone, larger (the framing of docs/RESULTS.md), or the object and its
    /// shadow on the floor under each map.
    #[arg(long, value_enum, default_value_t = crate::eval::render::Frame::Scene)]
    frame: crate::eval::render::Frame,
    /// Camera elevation, degrees, -90 to 90.
    #[arg(long, default_value_t = 25.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, -90.0, 90.0, Low::Closed))]
    elevation: f32,
    /// Vertical field of view, degrees, in (0, 179].
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 179.0, Low::Open))]
    fov: f32,
    /// Image width, 1 to 8192.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(1..=8192))]
    width: u32,
    /// Image height, 1 to 8192.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(1..=8192))]
    height: u32,
    /// Diffuse albedo (grey), 0 to 1.
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 1.0, Low::Closed))]
    albedo: f32,
    /// The linear value the reference's 99th-percentile luminance maps to, in (0, 1]:
    /// 1 puts it at white (every table of docs/); less keeps a sunlit floor grey so
    /// that shadows read. It changes the pictures and so their 8-bit RMSE.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 1.0, Low::Open))]
    highlight: f32,
    /// Write only the contact sheets and tables, not every image.
    #[arg(long)]
    sheet_only: bool,
}

impl ViewArgs {
    fn settings(&self, out: &std::path::Path) -> crate::eval::EvalSettings {
        crate::eval::EvalSettings {
            camera: crate::eval::render::CameraSettings {
                azimuth: self.azimuth,
                elevation: self.elevation,
                fov: self.fov,
                width: self.width,
                height: self.height,
                frame: self.frame,
            },
            albedo: [self.albedo; 3],
            highlight: self.highlight,
            out: out.to_path_buf(),
            pictures: !self.sheet_only,
            folder_per_environment: true,
        }
    }
}

/// One line per row, the columns aligned to the longest map and method names.
fn print_rows(rows: &[crate::eval::Row]) {
    let width = |name: fn(&crate::eval::Row) -> &str| rows.iter().map(|r| name(r).chars().count()).max();
    let (env_width, method_width) = (width(|r| &r.env).unwrap_or(0), width(|r| &r.method).unwrap_or(0));
    for r in rows {
        eprintln!(
            "{:<env_width$}  {:<method_width$}  RMSE {:6.2}  PSNR {:6.2} dB  relative RMSE {:.4}  {:6.0} ns/vertex",
            r.env, r.method, r.rmse, r.psnr, r.relative_rmse, r.ns_per_vertex
        );
    }
}

/// Whether a float flag's lower bound is allowed.
#[derive(Clone, Copy)]
enum Low {
    Open,
    Closed,
}

/// A float flag's value: finite and in `lo..=hi` (or `(lo, hi]`), else an error
/// that clap prints with the flag's name.
fn float_in(s: &str, lo: f32, hi: f32, low: Low) -> Result<f32, String> {
    let x: f32 = s.trim().parse().map_err(|_| format!("{s:?} is not a number"))?;
    let above = match low {
        Low::Open => x > lo,
        Low::Closed => x >= lo,
    };
    if x.is_finite() && above && x <= hi {
        Ok(x)
    } else {
        let bracket = if matches!(low, Low::Open) { "(" } else { "[" };
        Err(format!("must be a finite number in {bracket}{lo}, {hi}]"))
    }
}

/// `NAME=FILE` of `--blob` and `--bake`, split at the last `=`: a name may hold one
/// ("the truth at N = 32"), a file name seldom does.
fn name_and_path<'a>(value: &'a str, flag: &str) -> anyhow::Result<(&'a str, PathBuf)> {
    let (name, path) =
        value.rsplit_once('=').ok_or_else(|| anyhow::anyhow!("{flag} takes NAME=FILE, not {value:?}"))?;
    Ok((name, PathBuf::from(path)))
}

/// A blob's bytes, read and validated, or an error naming the file.
fn read_blob(path: &std::path::Path) -> anyhow::Result<(Vec<u8>, nbf_runtime::format::ModelKind)> {
    use anyhow::Context as _;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let kind = nbf_runtime::Model::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?.kind();
    Ok((bytes, kind))
}
