//! `nbf export`: a trained model and a baked scene encoded into a blob.

use std::path::PathBuf;

use anyhow::Context as _;
use nbf_format::Dtype;

use crate::bake::Bake;
use crate::envmap::EnvSet;
use crate::export::{ExportSettings, FineTune, export, fine_tune};
use crate::float_model::FloatModel;
use crate::train::checkpoint::Checkpoint;

#[derive(clap::Args)]
pub(super) struct Args {
    /// A finished training run's `model.ckpt`.
    #[arg(long)]
    model: PathBuf,
    /// Bake of the scene to shade (seen in training or not).
    #[arg(long)]
    scene: PathBuf,
    /// Weights of the environment encoder and the DPI network: f32, f16 or i8.
    #[arg(long, default_value = "f16", value_parser = parse_weights)]
    weights: Dtype,
    /// Also store the transfer encoder (f16), for encoding new vertices later.
    #[arg(long)]
    with_transfer_encoder: bool,
    /// Environment set whose first map measures the error quantization adds
    /// (default: a uniform white environment).
    #[arg(long)]
    envs: Option<PathBuf>,
    /// Refit the model to the scene's own transfer images first (a model fitted to
    /// one object): nbf's coded basis (within 1 MiB by default; a minute or two) or
    /// the neural recipe's basis and decoder. The default for those two
    /// (configs/reference.toml, configs/neural.toml), whose most accurate blobs
    /// they make (docs/RESULTS.md); an error for other models.
    #[arg(long, conflicts_with = "pretrained")]
    fine_tune: bool,
    /// Keep a coded or neural model's pretrained basis and decoder (shared by every
    /// object) instead of fine-tuning them on the scene.
    #[arg(long)]
    pretrained: bool,
    /// Fine-tuning: clusters (1, 2, 4, 8 or 16).
    #[arg(long, default_value_t = FineTune::default().clusters)]
    clusters: u32,
    /// Fine-tuning: directions per cluster before the bit allocation.
    #[arg(long, default_value_t = FineTune::default().directions)]
    directions: usize,
    /// Fine-tuning the neural recipe: steps of its decoder's training on the scene
    /// (default: the model's `neural.fine_tune_steps`; 0 keeps the linear model).
    #[arg(long)]
    decoder_steps: Option<u32>,
    /// Output .nbf file.
    #[arg(long)]
    out: PathBuf,
    /// Also write the scene as binary glTF: the mesh, every vertex's latents as vertex
    /// attributes and the blob (docs/GLTF.md).
    #[arg(long)]
    gltf: Option<PathBuf>,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        model,
        scene,
        weights,
        with_transfer_encoder,
        envs,
        fine_tune: refit,
        pretrained,
        clusters,
        directions,
        decoder_steps,
        out,
        gltf,
    } = args;
    anyhow::ensure!(gltf.as_ref() != Some(&out), "--gltf and --out name the same file ({})", out.display());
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
    let refittable = checkpoint.codes.is_some() || checkpoint.neural.is_some();
    let checkpoint = if refit || (!pretrained && refittable) {
        fine_tune(&checkpoint, &bake, FineTune { clusters, directions, decoder_steps })?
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
        "{against} and {} weights against the f32 model with float latents, under {}: relative RMSE {:.2e}, largest error {:.2e} of the peak radiance",
        weights.name(),
        envs.as_ref().map_or("a white environment".into(), |p| format!("the first map of {}", p.display())),
        r.quantization_relative_rmse,
        r.quantization_max_relative
    );
    if let Some(path) = gltf {
        let blob = std::fs::read(&out).with_context(|| format!("cannot read back {}", out.display()))?;
        crate::export::write_gltf(&bake, &blob, &path)?;
        eprintln!("wrote {} (the mesh, its latents as vertex attributes, the blob)", path.display());
    }
    Ok(())
}

/// A weight dtype by its FORMAT.md name.
fn parse_weights(s: &str) -> Result<Dtype, String> {
    Dtype::from_name(s).filter(|d| Dtype::WEIGHTS.contains(d)).ok_or_else(|| {
        let names: Vec<&str> = Dtype::WEIGHTS.iter().map(|d| d.name()).collect();
        format!("weights are stored as one of {}", names.join(", "))
    })
}
