//! `nbf`: bake transfer functions, prepare environment maps, train, export and inspect blobs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use nbf_runtime::Model;
use nbf_trainer::bake::Bake;
use nbf_trainer::bake::{BakeSettings, bake_to_file, merge};
use nbf_trainer::envmap::EnvSet;
use nbf_trainer::envmap::{EnvSettings, collect_files, prepare};
use nbf_trainer::eval::{Baselines, Environment, EvalSettings, Method, evaluate};
use nbf_trainer::export::{ExportSettings, FineTune, export};
use nbf_trainer::float_model::FloatModel;
use nbf_trainer::mesh::{self, UpAxis};
use nbf_trainer::progress::count;
use nbf_trainer::render::CameraSettings;
use nbf_trainer::train::checkpoint::Checkpoint;
use nbf_trainer::train::config::{Mode, TrainConfig};
use nbf_trainer::train::nets::Precision;
use nbf_trainer::train::{Run, model_path};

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
    },
    /// Train the autoencoders and the DPI network (stage 1, then stage 2).
    Train {
        /// Configuration file (TOML, `trainer/configs/`); flags below override it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder: `checkpoint.ckpt` after every epoch, `model.ckpt` at the end.
        #[arg(long)]
        out: PathBuf,
        /// Continue the run in `--out` from its last checkpoint (its configuration wins).
        #[arg(long)]
        resume: bool,
        /// Separate (the paper) or shared (Xu et al.) representation networks.
        #[arg(long, value_enum)]
        mode: Option<Mode>,
        /// Bake files of the training objects (replace the configuration's).
        #[arg(long, num_args = 1..)]
        transfer: Vec<PathBuf>,
        /// Environment set files (replace the configuration's).
        #[arg(long, num_args = 1..)]
        envs: Vec<PathBuf>,
        /// Stage 1 epochs.
        #[arg(long)]
        epochs: Option<u32>,
        /// Stage 2 epochs.
        #[arg(long)]
        dpi_epochs: Option<u32>,
        /// Latent size D.
        #[arg(long)]
        latent_dim: Option<usize>,
        /// Seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Stop after this many epochs (continue later with --resume).
        #[arg(long)]
        max_epochs: Option<u32>,
    },
    /// Encode a baked scene with a trained model and write the blob.
    Export {
        /// A finished training run's `model.ckpt`.
        #[arg(long)]
        model: PathBuf,
        /// Bake of the scene to shade (seen in training or not).
        #[arg(long)]
        scene: PathBuf,
        /// Weights of the environment encoder and the DPI network.
        #[arg(long, value_enum, default_value_t = Precision::F16)]
        weights: Precision,
        /// Also store the transfer encoder (f16), for encoding new vertices later.
        #[arg(long)]
        with_transfer_encoder: bool,
        /// Environment set whose first map measures the error quantization adds
        /// (default: a uniform white environment).
        #[arg(long)]
        envs: Option<PathBuf>,
        /// Refit nbf's coded basis to the scene's own transfer images first (a
        /// model fitted to one object; within 1 MiB by default; a minute or two).
        /// The default for a coded model (configs/reference.toml), which it is the
        /// most accurate blob of (docs/RESULTS.md); an error for other models.
        #[arg(long, conflicts_with = "pretrained")]
        fine_tune: bool,
        /// Keep a coded model's pretrained basis (shared by every object) instead of
        /// fine-tuning it on the scene.
        #[arg(long)]
        pretrained: bool,
        /// Fine-tuning: clusters (1, 2, 4, 8 or 16).
        #[arg(long, default_value_t = FineTune::default().clusters)]
        clusters: u32,
        /// Fine-tuning: directions per cluster before the bit allocation.
        #[arg(long, default_value_t = FineTune::default().directions)]
        directions: usize,
        /// Output .nbf file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Render a baked scene under an environment: the exact reference, and a blob's
    /// image with its error x5 when one is given.
    Render {
        /// Bake of the scene.
        #[arg(long)]
        scene: PathBuf,
        /// Equirectangular .hdr or .exr.
        #[arg(long)]
        env: PathBuf,
        /// Blob exported for this scene.
        #[arg(long)]
        blob: Option<PathBuf>,
        #[command(flatten)]
        view: ViewArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Compare SH, PCA and blobs on a baked scene under environments: images,
    /// contact sheets and a table (Markdown and JSON).
    Eval {
        /// Bake of the scene.
        #[arg(long)]
        scene: PathBuf,
        /// Environment maps: equirectangular .hdr or .exr files, or folders of them
        /// (not .envs sets, which `train` and `export` take as --envs).
        #[arg(long, required = true, num_args = 1..)]
        maps: Vec<PathBuf>,
        /// Blobs exported for this scene, as NAME=FILE.
        #[arg(long, num_args = 1..)]
        blob: Vec<String>,
        /// SH orders, 1 to 32 (order n stores n^2 coefficients, at most the map's
        /// N^2 texels); the flag alone: none.
        #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "2,3,4,5,6,7,8",
              value_parser = |s: &str| -> Result<usize, String> {
                  match s.parse::<usize>() {
                      Ok(n) if (1..=32).contains(&n) => Ok(n),
                      _ => Err("an SH order is a whole number from 1 to 32".into()),
                  }
              })]
        sh_orders: Vec<usize>,
        /// PCA component counts, f32 coefficients; the flag alone: none.
        #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "16,32,64")]
        pca_k: Vec<usize>,
        /// PCA component counts, int8 coefficients quantized as nbf quantizes latents
        /// (k bytes per vertex, f16 basis); the flag alone: none.
        #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "64")]
        pca_int8_k: Vec<usize>,
        /// Clustered PCA (Sloan et al. 2003) as CLUSTERSxK: a cluster index byte and K
        /// int8 coefficients per vertex, f16 bases.
        #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
        cpca: Vec<(usize, usize)>,
        /// Bakes PCA and CPCA are fitted on (the training objects); default: the scene.
        #[arg(long, num_args = 1..)]
        pca_train: Vec<PathBuf>,
        /// PCA component counts, int8, fitted on the scene itself (beside --pca-train).
        #[arg(long, value_delimiter = ',')]
        scene_pca_int8_k: Vec<usize>,
        /// CPCA as CLUSTERSxK fitted on the scene itself (beside --pca-train).
        #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
        scene_cpca: Vec<(usize, usize)>,
        /// Other bakes of the scene's mesh as NAME=FILE, shaded exactly: how far the
        /// reference is from converged (another seed) or what a cheaper bake loses.
        #[arg(long, num_args = 1..)]
        bake: Vec<String>,
        #[command(flatten)]
        view: ViewArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The whole pipeline on built-in data: bake, train, export, render, compare.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "nbf-demo")]
        out: PathBuf,
    },
    /// Validate any file nbf writes and print what it holds (`--json` for scripts).
    Inspect {
        /// Any file nbf writes: a blob (.nbf), a bake, an environment set (.envs) or a
        /// checkpoint (.ckpt).
        file: PathBuf,
        /// One JSON object instead of text: the header or metadata, and every section or
        /// array with its shape, offset and bytes.
        #[arg(long)]
        json: bool,
    },
}

/// Camera and material of the pictures.
#[derive(clap::Args)]
struct ViewArgs {
    /// Camera azimuth about the up axis, degrees, -360 to 360 (turn it to see a mesh
    /// from another side: some face away at the default).
    #[arg(long, default_value_t = 35.0, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, -360.0, 360.0, Low::Closed))]
    azimuth: f32,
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
    /// Write only the contact sheets and tables, not every image.
    #[arg(long)]
    sheet_only: bool,
}

impl ViewArgs {
    fn settings(&self, out: &std::path::Path) -> EvalSettings {
        EvalSettings {
            camera: CameraSettings {
                azimuth: self.azimuth,
                elevation: self.elevation,
                fov: self.fov,
                width: self.width,
                height: self.height,
            },
            albedo: [self.albedo; 3],
            out: out.to_path_buf(),
            pictures: !self.sheet_only,
            folder_per_environment: true,
        }
    }
}

fn blob_method(name: String, path: &std::path::Path) -> anyhow::Result<Method> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Model::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(Method::Blob { name, bytes })
}

/// One line per row, the columns aligned to the longest map and method names.
fn print_rows(rows: &[nbf_trainer::eval::Row]) {
    let width = |name: fn(&nbf_trainer::eval::Row) -> &str| rows.iter().map(|r| name(r).chars().count()).max();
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

fn parse_range(s: &str) -> Result<std::ops::Range<u32>, String> {
    let (a, b) = s.split_once("..").ok_or("expected A..B")?;
    let (a, b) = (a.parse::<u32>().map_err(|e| e.to_string())?, b.parse::<u32>().map_err(|e| e.to_string())?);
    if a < b { Ok(a..b) } else { Err(format!("empty range {a}..{b}")) }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Bake { mesh, floor, floor_size, floor_resolution, up, res, rays_per_texel, vertices, seed, out } => {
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
                "baked {} vertices ({} rays) in {:.1} s: {:.2} M rays/s; wrote {}",
                stats.vertices,
                stats.rays,
                stats.seconds,
                stats.rays as f64 / stats.seconds / 1e6,
                out.display()
            );
        }
        Command::Merge { out, shards } => {
            let same =
                |a: &std::path::Path| a.canonicalize().ok().zip(out.canonicalize().ok()).is_some_and(|(a, b)| a == b);
            if let Some(input) = shards.iter().find(|s| same(s)) {
                anyhow::bail!(
                    "--out {} is one of the shards ({}): merge into a new file",
                    out.display(),
                    input.display()
                );
            }
            merge(&shards, &out)?;
            eprintln!("merged {} shards into {}", shards.len(), out.display());
        }
        Command::Envs { inputs, res, rotations, max_tilt, seed, sun_fraction, out } => {
            let files = collect_files(&inputs)?;
            let settings = EnvSettings { resolution: res, rotations, max_tilt_degrees: max_tilt, seed, sun_fraction };
            let info = prepare(&files, &settings, &out).context("preparing environment maps")?;
            eprintln!(
                "wrote {} from {} to {}",
                count(info.maps.len(), "map", "maps"),
                count(files.len(), "file", "files"),
                out.display()
            );
        }
        Command::Train {
            config,
            out,
            resume,
            mode,
            transfer,
            envs,
            epochs,
            dpi_epochs,
            latent_dim,
            seed,
            max_epochs,
        } => {
            let run = if resume {
                Run::resume(&out)?
            } else {
                let mut c = match &config {
                    Some(path) => TrainConfig::load(path)?,
                    None => TrainConfig::default(),
                };
                c.mode = mode.unwrap_or(c.mode);
                if !transfer.is_empty() {
                    c.transfer = transfer;
                }
                if !envs.is_empty() {
                    c.envs = envs;
                }
                c.stage1.epochs = epochs.unwrap_or(c.stage1.epochs);
                c.stage2.epochs = dpi_epochs.unwrap_or(c.stage2.epochs);
                c.latent_dim = latent_dim.unwrap_or(c.latent_dim);
                c.seed = seed.unwrap_or(c.seed);
                Run::new(c, &out)?
            };
            eprintln!("backend: {}", nbf_trainer::train::device::backend_name());
            let started = std::time::Instant::now();
            let state = run.train(max_epochs)?;
            let seconds = started.elapsed().as_secs_f64();
            if state.progress.is_finished() {
                eprintln!("done in {seconds:.1} s; model: {}", model_path(&out).display());
            } else {
                eprintln!(
                    "stopped after {seconds:.1} s at stage {} epoch {}; continue with --resume",
                    state.progress.stage, state.progress.epochs_done
                );
            }
        }
        Command::Export {
            model,
            scene,
            weights,
            with_transfer_encoder,
            envs,
            fine_tune,
            pretrained,
            clusters,
            directions,
            out,
        } => {
            let checkpoint = Checkpoint::load(&model)?;
            anyhow::ensure!(
                checkpoint.progress.is_finished(),
                "{} is an unfinished run (stage {}); finish it with `nbf train --resume`",
                model.display(),
                checkpoint.progress.stage
            );
            anyhow::ensure!(
                !(with_transfer_encoder && checkpoint.codes.is_some()),
                "--with-transfer-encoder: {} is nbf's coded recipe, whose clusters encode vertices; it has no transfer encoder network to ship",
                model.display()
            );
            let bake = Bake::open(&scene)?;
            let checkpoint = if fine_tune || (!pretrained && checkpoint.codes.is_some()) {
                nbf_trainer::export::fine_tune(&checkpoint, &bake, FineTune { clusters, directions })?
            } else {
                checkpoint
            };
            let float = FloatModel::new(&checkpoint)?;
            let n = float.resolution;
            let env = match &envs {
                Some(path) => EnvSet::open(path)?.radiance_rgb(0)?,
                None => vec![[1.0; 3]; (n * n) as usize],
            };
            // Checked before the blob is written, so that a failure leaves nothing.
            anyhow::ensure!(
                env.len() == (n * n) as usize,
                "{}: its maps have {} texels, the model's N = {n} needs {}",
                envs.as_ref().map_or("the check environment".into(), |p| p.display().to_string()),
                env.len(),
                n * n
            );
            let settings = ExportSettings { weights, include_transfer_encoder: with_transfer_encoder };
            let r = export(&float, &bake, &settings, &env, &out)?;
            eprintln!(
                "wrote {} ({} bytes, {} vertices: {:.1} bytes per vertex in all, {} of them the latent)",
                out.display(),
                r.bytes,
                r.vertices,
                r.bytes as f64 / f64::from(r.vertices),
                r.latent_bytes_per_vertex
            );
            let against = if float.codes.is_some() {
                "the coded latents (what the blob stores, the coding's own error included)"
            } else {
                "the stored latents"
            };
            eprintln!(
                "{against} and {weights:?} weights against the f32 model with float latents, under {}: relative RMSE {:.2e}, largest error {:.2e} of the peak radiance",
                envs.as_ref().map_or("a white environment".into(), |p| format!("the first map of {}", p.display())),
                r.quantization_relative_rmse,
                r.quantization_max_relative
            );
        }
        Command::Render { scene, env, blob, view, out } => {
            let bake = Bake::open(&scene)?;
            let environment = Environment::load(&env, bake.info().settings.resolution)?;
            let methods = match blob {
                Some(path) => {
                    // Pictures are named after the model kind: separate.png, shared.png.
                    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
                    let kind = Model::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?.kind();
                    vec![Method::Blob { name: format!("{kind:?}").to_lowercase(), bytes }]
                }
                None => Vec::new(),
            };
            let settings = EvalSettings { folder_per_environment: false, ..view.settings(&out) };
            let rows = evaluate(&bake, &[environment], &methods, &settings)?;
            print_rows(&rows);
            eprintln!("images in {}", out.display());
        }
        Command::Eval {
            scene,
            maps,
            blob,
            sh_orders,
            pca_k,
            pca_int8_k,
            cpca,
            pca_train,
            scene_pca_int8_k,
            scene_cpca,
            bake: other_bakes,
            view,
            out,
        } => {
            let bake = Bake::open(&scene)?;
            let n = bake.info().settings.resolution;
            let files = collect_files(&maps)?;
            let environments: Vec<Environment> =
                files.iter().map(|f| Environment::load(f, n)).collect::<anyhow::Result<_>>()?;
            // Blobs first: a bad one fails before any fitting.
            let mut blobs = Vec::new();
            for b in blob {
                let (name, path) = b.split_once('=').context("--blob takes NAME=FILE")?;
                blobs.push(blob_method(name.to_string(), std::path::Path::new(path))?);
            }
            for b in other_bakes {
                let (name, path) = b.split_once('=').context("--bake takes NAME=FILE")?;
                blobs.push(Method::Bake {
                    name: name.to_string(),
                    bake: Box::new(Bake::open(std::path::Path::new(path))?),
                });
            }
            let baselines =
                Baselines { sh_orders, pca_k, pca_int8_k, cpca, train: pca_train, scene_pca_int8_k, scene_cpca };
            let mut methods = baselines.methods(&bake)?;
            methods.extend(blobs);
            let rows = evaluate(&bake, &environments, &methods, &view.settings(&out))?;
            print_rows(&rows);
            eprintln!("table: {}", out.join("results.md").display());
        }
        Command::Demo { out } => {
            nbf_trainer::demo::run(&out)?;
        }
        Command::Inspect { file, json } => print!("{}", nbf_trainer::inspect::inspect_file(&file, json)?),
    }
    Ok(())
}

fn parse_cpca(s: &str) -> Result<(usize, usize), String> {
    let (c, k) = s.split_once('x').ok_or("expected CLUSTERSxK, e.g. 16x63")?;
    let (c, k) = (c.parse::<usize>().map_err(|e| e.to_string())?, k.parse::<usize>().map_err(|e| e.to_string())?);
    if (1..=256).contains(&c) && k >= 1 {
        Ok((c, k))
    } else {
        Err(format!("{c} clusters of k = {k}: clusters must be 1..=256, k >= 1"))
    }
}

fn main() -> ExitCode {
    nbf_trainer::output::remove_temporaries_on_interrupt();
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
