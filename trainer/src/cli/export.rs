//! `nbf export`: a trained model and a baked scene encoded into a blob; a scene list into one blob per part, or one for the whole level.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use nbf_format::Dtype;

use crate::eval::blob::network_bytes;
use crate::eval::budget;
use crate::export::float_model::FloatModel;
use crate::export::{
    ExportReport, ExportSettings, FineTune, LightSide, blob_of, export, fine_tune, scene_latents, write_and_check,
};
use crate::io::output::write_atomically;
use crate::light::envs::EnvSet;
use crate::scene::bake::Bake;
use crate::scene::list::{PartRange, SceneBlobManifest, SceneList};
use crate::train::checkpoint::Checkpoint;

#[derive(clap::Args)]
pub(super) struct Args {
    /// A finished training run's `model.ckpt`.
    #[arg(long)]
    model: PathBuf,
    /// Bake of the scene to shade (seen in training or not).
    #[arg(long, required_unless_present = "scene_list")]
    scene: Option<PathBuf>,
    /// A level instead of one bake: every object of this scene list (docs/SCENES.md),
    /// from its bake in --bakes, into --out/NAME.nbf, each fine-tuned on its own bake
    /// (the default for refittable models). With --pretrained, or for a model that
    /// cannot be refitted, one --out/scene.nbf that stores the shared model once and
    /// --out/scene.json with each object's vertex range in it.
    #[arg(long, conflicts_with_all = ["scene", "gltf"], requires = "bakes")]
    scene_list: Option<PathBuf>,
    /// With --scene-list: the folder of its bakes (`nbf bake --scene-list`'s --out).
    #[arg(long, requires = "scene_list")]
    bakes: Option<PathBuf>,
    /// With --scene-list: export only this object (a name, `floor`, or an index from
    /// 0), what a farm's array task exports.
    #[arg(long, requires = "scene_list")]
    object: Option<String>,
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
    /// (configs/coded.toml, configs/neural.toml), whose most accurate blobs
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
    /// The most bytes the vertices may share, beside their latents and positions
    /// (default: 4 MiB pretrained, 1 MiB fine-tuned, docs/RESULTS.md "Budgets"): a
    /// model over it is stored with a light side that fits (`--light-side`).
    #[arg(long, conflicts_with = "no_shared_budget")]
    shared_budget: Option<usize>,
    /// Store the model as it is, whatever its shared bytes.
    #[arg(long)]
    no_shared_budget: bool,
    /// How a light projection over the budget is made to fit: `factored` (int8
    /// images of the projection's principal directions, bounded for any light; the
    /// coded recipe), `support` (wavelet coefficients where the rows have the most
    /// energy, format 1.4) or `auto` (factored where it loses at most 0.5% of the
    /// projection).
    #[arg(long, value_enum, default_value_t = LightSide::Auto)]
    light_side: LightSide,
    /// Output .nbf file (with --scene-list: the folder the blobs go to).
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
        scene_list,
        bakes,
        object,
        weights,
        with_transfer_encoder,
        envs,
        fine_tune: refit,
        pretrained,
        clusters,
        directions,
        decoder_steps,
        shared_budget,
        no_shared_budget,
        light_side,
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
        !(with_transfer_encoder && checkpoint.codes().is_some()),
        "--with-transfer-encoder: {} is nbf's coded recipe, whose clusters encode vertices; it has no transfer encoder network to ship",
        model.display()
    );
    let refittable = checkpoint.config.recipe.steps().refittable();
    let tune = (refit || (!pretrained && refittable)).then_some(FineTune { clusters, directions, decoder_steps });
    let default_budget = if tune.is_some() { budget::FITTED_TO_OBJECT } else { budget::PRETRAINED };
    let shared_budget = (!no_shared_budget).then(|| shared_budget.unwrap_or(default_budget));
    let settings =
        ExportSettings { weights, include_transfer_encoder: with_transfer_encoder, shared_budget, light_side };
    let check = Check { envs: envs.as_deref(), weights };
    let Some(scene) = scene else {
        let list = SceneList::load(scene_list.as_deref().context("--scene or --scene-list is required")?)?;
        let bakes = bakes.context("--scene-list needs --bakes")?;
        return export_scene_list(&checkpoint, &list, &bakes, object.as_deref(), tune, &settings, &check, &out);
    };
    let bake = Bake::open(&scene)?;
    let checkpoint = match tune {
        Some(tune) => fine_tune(&checkpoint, &bake, tune)?,
        None => checkpoint,
    };
    let float = FloatModel::new(&checkpoint)?;
    let env = check.environment(&float)?;
    let r = export(&float, &bake, &settings, &env, &out)?;
    check.report(&float, &r, &out);
    if let Some(path) = gltf {
        let blob = std::fs::read(&out).with_context(|| format!("cannot read back {}", out.display()))?;
        crate::export::write_gltf(&bake, &blob, &path)?;
        eprintln!("wrote {} (the mesh, its latents as vertex attributes, the blob)", path.display());
    }
    Ok(())
}

/// The environment an export measures its quantization under, and how it says so.
struct Check<'a> {
    envs: Option<&'a Path>,
    weights: Dtype,
}

impl Check<'_> {
    /// Loaded before any blob is written, so that a bad one leaves nothing.
    fn environment(&self, float: &FloatModel) -> anyhow::Result<Vec<[f32; 3]>> {
        let n = float.resolution;
        let env = match self.envs {
            Some(path) => EnvSet::open(path)?.radiance_rgb(0)?,
            None => vec![[1.0; 3]; (n * n) as usize],
        };
        anyhow::ensure!(
            env.len() == (n * n) as usize,
            "{}: its maps have {} texels, the model's N = {n} needs {}",
            self.envs.map_or("the check environment".into(), |p| p.display().to_string()),
            env.len(),
            n * n
        );
        Ok(env)
    }

    fn report(&self, float: &FloatModel, r: &ExportReport, out: &Path) {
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
            self.weights.name(),
            self.envs.map_or("a white environment".into(), |p| format!("the first map of {}", p.display())),
            r.quantization_relative_rmse,
            r.quantization_max_relative
        );
    }
}

/// What a model fitted to one object may take beside its latents (docs/RESULTS.md).
const FITTED_BUDGET: usize = 1 << 20;

/// `nbf export --scene-list`: every part (or `only`) from `bakes`/NAME.bake. Fitted
/// per object when `tune` says so, into `out`/NAME.nbf; else one `out`/scene.nbf of
/// every part's vertices in order, its model stored once, and `out`/scene.json.
#[allow(clippy::too_many_arguments)]
fn export_scene_list(
    checkpoint: &Checkpoint,
    list: &SceneList,
    bakes: &Path,
    only: Option<&str>,
    tune: Option<FineTune>,
    settings: &ExportSettings,
    check: &Check<'_>,
    out: &Path,
) -> anyhow::Result<()> {
    let only = only.map(|name| list.find_part(name)).transpose()?;
    let names: Vec<&str> = list.part_names().into_iter().filter(|&n| only.is_none_or(|o| o == n)).collect();
    let bake_of = |name: &str| Bake::open(&bakes.join(format!("{name}.bake")));
    // Every bake is checked before anything is fitted or written, so that a missing one
    // fails at once, then opened again in turn: a part's pages leave memory with it.
    for name in &names {
        bake_of(name)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create the folder {}", out.display()))?;
    let Some(tune) = tune else {
        anyhow::ensure!(
            only.is_none(),
            "--object: a scene exported with its pretrained model is one blob of every object"
        );
        let float = FloatModel::new(checkpoint)?;
        let env = check.environment(&float)?;
        let (mut positions, mut latents, mut parts) = (Vec::new(), Vec::new(), Vec::new());
        for name in &names {
            let scene = &bake_of(name)?;
            let first_vertex = positions.len() as u32;
            latents.extend(scene_latents(&float, scene)?);
            positions.extend(scene.mesh()?.positions.iter().map(|p| p.to_array()));
            let vertex_count = positions.len() as u32 - first_vertex;
            parts.push(PartRange { name: name.to_string(), first_vertex, vertex_count });
        }
        let description = format!("scene list {}: {} parts", list.path.display(), names.len());
        let blob = blob_of(&float, positions, &latents, settings, &description)?;
        let manifest =
            SceneBlobManifest { blob: "scene.nbf".into(), scene_list: list.path.display().to_string(), parts };
        let path = out.join(&manifest.blob);
        let r = write_and_check(&float, &blob, &latents, &env, &path)?;
        write_atomically(&out.join(SceneBlobManifest::FILE), serde_json::to_string_pretty(&manifest)?.as_bytes())?;
        check.report(&float, &r, &path);
        let shared = nbf_runtime::Model::parse(&blob).map(|m| network_bytes(&m)).unwrap_or(0);
        eprintln!(
            "the shared model, stored once for {} parts: {} KB; scene.json has their vertex ranges",
            names.len(),
            shared.div_ceil(1024)
        );
        return Ok(());
    };
    // Every part's refit keeps the checkpoint's N: one check environment for all.
    let env = check.environment(&FloatModel::new(checkpoint)?)?;
    for name in &names {
        let scene = &bake_of(name)?;
        let float = FloatModel::new(&fine_tune(checkpoint, scene, tune)?)?;
        let path = out.join(format!("{name}.nbf"));
        let r = export(&float, scene, settings, &env, &path)?;
        check.report(&float, &r, &path);
        let blob = std::fs::read(&path).with_context(|| format!("cannot read back {}", path.display()))?;
        let fitted = nbf_runtime::Model::parse(&blob).map(|m| network_bytes(&m)).unwrap_or(0);
        eprintln!(
            "{name}: its fitted model takes {} KB, {} the 1 MiB budget of one object",
            fitted.div_ceil(1024),
            if fitted <= FITTED_BUDGET { "within" } else { "over" }
        );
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
