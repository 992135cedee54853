//! `nbf train`: a run folder from a configuration and its overrides, or resumed.

use std::path::PathBuf;

use crate::config::{Mode, Stage};
use crate::train::TrainConfig;
use crate::train::recipe::RecipeKind;
use crate::train::{Run, model_path};

#[derive(clap::Args)]
pub(super) struct Args {
    /// Configuration file (TOML, `trainer/configs/`); flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The recipe, with its defaults, where no `--config` gives one: `coded` (nbf's,
    /// the default), `neural`, `linear` or `networks` (the paper's); each is also
    /// `trainer/configs/KIND.toml`.
    #[arg(long, value_enum, conflicts_with = "config")]
    recipe: Option<RecipeKind>,
    /// Run folder: `checkpoint.ckpt` after every epoch, `model.ckpt` at the end.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in `--out` from its last checkpoint (its configuration wins).
    #[arg(long)]
    resume: bool,
    /// Separate (the paper) or shared (Xu et al.) representations (not the coded
    /// recipe, whose are separate).
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Bake files of the training objects (replace the configuration's).
    #[arg(long, num_args = 1..)]
    transfer: Vec<PathBuf>,
    /// Environment set files (replace the configuration's).
    #[arg(long, num_args = 1..)]
    envs: Vec<PathBuf>,
    /// Stage 1 epochs of the paper's autoencoders (`networks`; the other recipes solve
    /// stage 1).
    #[arg(long)]
    epochs: Option<u32>,
    /// Stage 2 epochs: the DPI network (`linear`, `networks`), the decoder (`neural`).
    #[arg(long)]
    dpi_epochs: Option<u32>,
    /// Latent size D (the coded recipe's directions per cluster).
    #[arg(long)]
    latent_dim: Option<usize>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Train on at most this many transfer images, drawn evenly from the training split.
    #[arg(long)]
    max_training_images: Option<usize>,
    /// Stop after this many epochs (continue later with --resume).
    #[arg(long)]
    max_epochs: Option<u32>,
}

impl Args {
    /// The configuration file (or the default) with the flags applied.
    fn config(&self) -> anyhow::Result<TrainConfig> {
        let mut c = match &self.config {
            Some(path) => TrainConfig::load(path)?,
            None => {
                TrainConfig { recipe: self.recipe.unwrap_or(RecipeKind::Coded).default_recipe(), ..Default::default() }
            }
        };
        if !self.transfer.is_empty() {
            c.transfer.clone_from(&self.transfer);
        }
        if !self.envs.is_empty() {
            c.envs.clone_from(&self.envs);
        }
        let recipe = c.recipe.steps_mut();
        if let Some(mode) = self.mode {
            recipe.set_mode(mode)?;
        }
        if let Some(epochs) = self.epochs {
            recipe.set_epochs(Stage::Representation, epochs)?;
        }
        if let Some(epochs) = self.dpi_epochs {
            recipe.set_epochs(Stage::Dpi, epochs)?;
        }
        if let Some(d) = self.latent_dim {
            recipe.set_latent_dim(d);
        }
        c.seed = self.seed.unwrap_or(c.seed);
        c.max_training_images = self.max_training_images.or(c.max_training_images);
        Ok(c)
    }
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let run = if args.resume { Run::resume(&args.out)? } else { Run::new(args.config()?, &args.out)? };
    eprintln!("backend: {}", crate::fit::device::backend_name());
    let started = std::time::Instant::now();
    let state = run.train(args.max_epochs)?;
    let seconds = started.elapsed().as_secs_f64();
    if state.progress.is_finished() {
        eprintln!("done in {seconds:.1} s; model: {}", model_path(&args.out).display());
    } else {
        eprintln!(
            "stopped after {seconds:.1} s at stage {} epoch {}; continue with --resume",
            state.progress.stage, state.progress.epochs_done
        );
    }
    Ok(())
}
