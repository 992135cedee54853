//! The recipes, one module each behind one trait, [`RecipeSteps`]: how a recipe
//! checks its settings, fits (the stages of a run), what its model ships (the parts
//! `nbf export` stores) and how it refits to a scene. The schema's [`Recipe`] enum is
//! matched here and nowhere else: a new recipe is a new file beside these, its
//! settings in the schema (`config`) and a variant of the enum; one that keeps more
//! than networks adds its part to the checkpoint's `Solved`.

mod coded;
mod linear;
mod networks;
mod neural;

use anyhow::{bail, ensure};
use nbf_format::LightInput;

use super::Run;
use super::checkpoint::Checkpoint;
use super::memory::{self, HeldBytes};
use crate::config::{MlpConfig, Mode, Recipe, Stage, TrainConfig};
use crate::fit::coded::{CHUNK, ClusteredCode, FitData};
use crate::fit::metric::LightMetric;
use crate::fit::mlp::Mlp;
use crate::scene::bake::Bake;

/// The blocks of columns a streamed fit of `clusters` bases of `k` directions holds
/// (`fit::basis`: the iterate, its product and its f32 copy, k + 16 columns each), or
/// the dense moments of one below `DENSE_TEXELS`.
fn basis_blocks(texels: usize, clusters: usize, k: usize) -> HeldBytes {
    let t = texels as f64;
    let bytes = match texels <= crate::fit::metric::DENSE_TEXELS {
        true => clusters as f64 * t * t * 8.0 * 2.0,
        false => clusters as f64 * t * (k + 16) as f64 * 20.0,
    };
    ("the bases being fitted", bytes)
}

/// What each recipe does, from its settings in the schema.
pub trait RecipeSteps {
    /// The `kind` of the TOML.
    fn kind(&self) -> &'static str;

    /// Separate or shared representations.
    fn mode(&self) -> Mode {
        Mode::Separate
    }

    /// Latent size D of the light encoder's basis.
    fn latent_dim(&self) -> usize;

    /// What the light encoder reads: linear wherever `y` is a dot product in the light.
    fn light_input(&self) -> LightInput {
        LightInput::Linear
    }

    /// Lights made on the fly for training, when the recipe makes them.
    fn sun_probability(&self) -> Option<f32> {
        None
    }

    /// Epochs of stage 1 or 2 (a solve counts as one, an absent stage as none).
    fn epochs(&self, stage: Stage) -> u32;

    /// Rejects settings that cannot train (ranges, the runtime's limits); the
    /// configuration's own checks come first ([`TrainConfig::validate`]).
    fn validate(&self) -> anyhow::Result<()>;

    /// The networks a run starts from.
    fn initial_networks(&self) -> NetworkShapes;

    /// Runs the next epoch of `stage` of `run` and checkpoints it.
    fn epoch(&self, run: &mut Run, stage: Stage) -> anyhow::Result<()>;

    /// What an epoch's report of `stage` names: the stage, its `val_loss` and its
    /// `val_secondary`.
    fn report_labels(&self, stage: Stage) -> [&'static str; 3];

    /// What a finished checkpoint's model ships, for `nbf export` and the f32 model.
    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts>;

    /// Whether `nbf export` refits the model to its scene by default.
    fn refittable(&self) -> bool {
        false
    }

    /// The model of `checkpoint` refitted to `scene`'s own transfer images.
    fn fine_tune(&self, checkpoint: &Checkpoint, _scene: &Bake, _settings: FineTune) -> anyhow::Result<Checkpoint> {
        bail!(
            "--fine-tune refits nbf's coded basis (configs/coded.toml) or the neural recipe (configs/neural.toml); this checkpoint is of the {} recipe",
            checkpoint.config.recipe.kind()
        )
    }

    /// `nbf train --mode`.
    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()>;

    /// `nbf train --epochs` (stage 1) and `--dpi-epochs` (stage 2).
    fn set_epochs(&mut self, stage: Stage, epochs: u32) -> anyhow::Result<()>;

    /// `nbf train --latent-dim`.
    fn set_latent_dim(&mut self, latent_dim: usize);

    /// What a run holds at once at `texels` with `channels` training light channels
    /// (`train::memory`), checked before it starts.
    fn working_set(&self, texels: usize, channels: usize) -> Vec<HeldBytes> {
        memory::common(texels, channels)
    }
}

impl Recipe {
    /// This recipe's steps: the one match on the kinds.
    pub fn steps(&self) -> &dyn RecipeSteps {
        match self {
            Self::Coded(r) => r,
            Self::Neural(r) => r,
            Self::Linear(r) => r,
            Self::Networks(r) => r,
        }
    }

    /// As [`Recipe::steps`], to change settings.
    pub fn steps_mut(&mut self) -> &mut dyn RecipeSteps {
        match self {
            Self::Coded(r) => r,
            Self::Neural(r) => r,
            Self::Linear(r) => r,
            Self::Networks(r) => r,
        }
    }

    /// [`RecipeSteps::kind`].
    pub fn kind(&self) -> &'static str {
        self.steps().kind()
    }

    /// [`RecipeSteps::mode`].
    pub fn mode(&self) -> Mode {
        self.steps().mode()
    }

    /// [`RecipeSteps::latent_dim`].
    pub fn latent_dim(&self) -> usize {
        self.steps().latent_dim()
    }

    /// [`RecipeSteps::light_input`].
    pub fn light_input(&self) -> LightInput {
        self.steps().light_input()
    }

    /// [`RecipeSteps::sun_probability`].
    pub fn sun_probability(&self) -> Option<f32> {
        self.steps().sun_probability()
    }

    /// Epochs of `stage`: [`RecipeSteps::epochs`], none once finished.
    pub fn epochs(&self, stage: Stage) -> u32 {
        if stage == Stage::Finished { 0 } else { self.steps().epochs(stage) }
    }
}

impl TrainConfig {
    /// Rejects values that cannot train: the data, the split, then the recipe's own
    /// ranges and the runtime's limits (the recipe's type already rules out settings
    /// that do not go together).
    pub fn validate(&self) -> anyhow::Result<()> {
        ensure!(!self.transfer.is_empty(), "no transfer training data: set `transfer` (bake files)");
        ensure!(!self.envs.is_empty(), "no environment training data: set `envs` (environment set files)");
        ensure!((0.0..0.5).contains(&self.val_fraction), "val_fraction must be in [0, 0.5)");
        ensure!(self.max_training_images != Some(0), "max_training_images must be at least 1");
        if let Some(p) = self.recipe.sun_probability() {
            ensure!((0.0..=1.0).contains(&p), "recipe.sun_probability must be in [0, 1]");
        }
        self.recipe.steps().validate()
    }
}

/// `recipe.latent_dim` (or another field, `what`) within the runtime's DPI latent limit.
fn check_latent_dim(d: usize, what: &str) -> anyhow::Result<()> {
    use nbf_runtime::MAX_DPI_LATENT;
    ensure!((1..=MAX_DPI_LATENT).contains(&d), "{what} must be 1..={MAX_DPI_LATENT} (the runtime's limit)");
    Ok(())
}

/// At most 7 hidden layers, each of width `1..=max`.
fn hidden_widths_ok(hidden: &[usize], max: usize) -> bool {
    hidden.len() < 8 && hidden.iter().all(|&w| (1..=max).contains(&w))
}

/// The networks a run starts from: linear autoencoders unless `encoder` has hidden
/// layers, and a DPI network where the recipe trains one.
#[derive(Debug, Clone)]
pub struct NetworkShapes {
    /// The encoders' shape (the decoders mirror it).
    pub encoder: MlpConfig,
    /// The DPI network: its hidden layers and activation, and whether its output adds
    /// `z_L . z_T` (its last layer then starts at zero).
    pub dpi: Option<(MlpConfig, bool)>,
}

/// What a model ships.
#[derive(Debug, Clone)]
pub struct ModelParts {
    /// The light encoder (a shared model's one encoder).
    pub light_encoder: Mlp,
    /// The transfer encoder; no layers where the clusters encode.
    pub transfer_encoder: Mlp,
    /// The DPI network; no layers when `y = z_L . z_T`.
    pub dpi: Mlp,
    /// The DPI's output adds `z_L . z_T`.
    pub dot_product: bool,
    /// The DPI is a feature head (format 1.3).
    pub feature_head: bool,
    /// The clustered coded basis (format 1.2), which encodes transfer images in place
    /// of a transfer encoder.
    pub codes: Option<ClusteredCode>,
}

/// What `nbf export --fine-tune` refits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FineTune {
    /// Clusters of the refit basis.
    pub clusters: u32,
    /// Directions of each cluster's refit basis.
    pub directions: usize,
    /// The neural recipe: steps of its decoder's training on the scene (default: the
    /// checkpoint's `neural.fine_tune_steps`; 0 keeps the linear model).
    pub decoder_steps: Option<u32>,
}

impl Default for FineTune {
    /// Two clusters of 240 directions: their f16 light projection (2 x 241 x N^2
    /// values at N = 32, 964 KB) and codebooks stay within the 1 MiB a model fitted
    /// to one object may take (trainer/README.md).
    fn default() -> Self {
        Self { clusters: 2, directions: 240, decoder_steps: None }
    }
}

impl Run {
    /// `fit` on the training split's transfer images (streamed by chunks, a progress
    /// bar for `passes` passes over them), their area weights and the training lights'
    /// metric.
    fn fit_training_rows<T>(
        &self,
        label: &str,
        passes: usize,
        fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let metric = self.training_light_metric()?;
        self.fit_rows(&self.transfer_split.train, label, passes, &metric, fit)
    }

    /// `fit` on the transfer images `rows` of the training set (streamed by chunks, a
    /// progress bar for `passes` passes), their area weights and the light `metric`.
    fn fit_rows<T>(
        &self,
        rows: &[usize],
        label: &str,
        passes: usize,
        metric: &LightMetric,
        fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let all_areas = self.transfer.area_weights()?;
        let areas: Vec<f32> = rows.iter().map(|&r| all_areas[r]).collect();
        let progress = crate::io::progress::bar((rows.len().div_ceil(CHUNK) * passes) as u64, label);
        let chunk = |at: usize| -> anyhow::Result<Option<Vec<f32>>> {
            if at >= rows.len() {
                return Ok(None);
            }
            progress.inc(1);
            self.transfer.rows(&rows[at..(at + CHUNK).min(rows.len())]).map(Some)
        };
        let texels = self.transfer.texels();
        let out = fit(&FitData { rows: &chunk, areas: &areas, metric, texels });
        progress.finish_and_clear();
        out
    }

    /// `E[w w^T]` of the training channels: the light metric every basis is fitted in.
    fn training_light_metric(&self) -> anyhow::Result<LightMetric> {
        let channels = &self.light_split.train;
        LightMetric::of_lights(&self.lights.gather(&self.lights.weights, channels), self.transfer.texels())
    }
}

/// `fit` on the transfer images of `scene` (streamed by chunks), their area
/// weights and the light `metric`: what fine-tuning reads.
fn with_scene_rows<T>(
    scene: &Bake,
    metric: &LightMetric,
    fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let texels = scene.texels();
    let transfer = scene.rows()?;
    let vertices = transfer.len();
    let rows = |at: usize| -> anyhow::Result<Option<Vec<f32>>> {
        if at >= vertices {
            return Ok(None);
        }
        Ok(Some(transfer.rows_f32(at..(at + CHUNK).min(vertices))))
    };
    let areas = super::data::relative_areas(scene)?;
    fit(&FitData { rows: &rows, areas: &areas, metric, texels })
}
