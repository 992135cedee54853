//! The recipes, one module each behind one trait, [`RecipeSteps`]: how a recipe
//! checks its settings, fits (the stages of a run: each epoch a function of an
//! [`Epoch`] that returns what it [`Fitted`], calling nothing on the run), what its
//! model ships (the parts `nbf export` stores) and how it refits to a scene. The
//! schema's [`Recipe`] enum is made and matched here and nowhere else: a new recipe
//! is a new file beside these (its settings and its steps, as `trivial.rs` shows)
//! and its line in the list of `recipes!` below.

/// The kinds, each once: its module, its variant, its settings and what it is. It
/// makes the modules, the schema's [`Recipe`] (the `[recipe]` table, tagged by `kind`,
/// the variant's name in snake case), [`RecipeKind`] (`nbf train --recipe`) and the
/// one match on the kinds ([`Recipe::steps`]): a new recipe is its file and its line.
macro_rules! recipes {
    ($($(#[$cfg:meta])* $module:ident::$variant:ident($settings:ty): $doc:literal,)*) => {
        $($(#[$cfg])* mod $module;)*

        /// What a run trains: the configuration's `[recipe]` table, tagged by `kind`, each
        /// kind with only the settings it uses (`config`: their schema).
        #[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(tag = "kind", rename_all = "snake_case")]
        pub enum Recipe {
            $($(#[$cfg])* #[doc = $doc] $variant($settings),)*
        }

        /// A recipe's kind alone: the `kind` of the TOML, the value of `nbf train
        /// --recipe`, and the name of its module here and of its file in
        /// `trainer/configs/` (one name for each, held by a test).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
        pub enum RecipeKind {
            $($(#[$cfg])* #[doc = $doc] $variant,)*
        }

        impl RecipeKind {
            /// The recipe of this kind with its defaults.
            pub fn default_recipe(self) -> Recipe {
                match self {
                    $($(#[$cfg])* Self::$variant => Recipe::$variant(<$settings>::default()),)*
                }
            }
        }

        impl Recipe {
            /// This recipe's steps: the one match on the kinds.
            pub fn steps(&self) -> &dyn RecipeSteps {
                match self {
                    $($(#[$cfg])* Self::$variant(r) => r,)*
                }
            }

            /// As [`Recipe::steps`], to change settings.
            pub fn steps_mut(&mut self) -> &mut dyn RecipeSteps {
                match self {
                    $($(#[$cfg])* Self::$variant(r) => r,)*
                }
            }
        }
    };
}

recipes! {
    coded::Coded(crate::config::CodedRecipe): "nbf's recipe.",
    neural::Neural(crate::config::NeuralRecipe): "A light-weighted basis and a nonlinear decoder.",
    linear::Linear(crate::config::LinearRecipe): "A principal subspace and an MLP's correction.",
    networks::Networks(crate::config::NetworksRecipe): "The paper's networks.",
    #[cfg(test)] trivial::Trivial(trivial::TrivialRecipe): "A test's recipe: one new file and this line.",
}

impl Default for Recipe {
    fn default() -> Self {
        Self::Coded(crate::config::CodedRecipe::default())
    }
}

use std::time::Instant;

use anyhow::{bail, ensure};
use nbf_format::{DpiHead, LightInput};

use super::TrainConfig;
use super::checkpoint::{Checkpoint, EpochReport};
use super::epoch::{Epoch, Fitted};
use super::memory::{self, HeldBytes};
use super::{NetId, Roles, mse};
use crate::config::{DpiTraining, MlpConfig, Mode, Stage};
use crate::fit::coded::{CHUNK, ClusteredCode, FitData};
use crate::fit::metric::LightMetric;
use crate::fit::mlp::{Mlp, Trainable, cosine, dpi_pairs, rows_tensor, scalar, to_vec};
use crate::fit::rng::SplitMix;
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

    /// Runs the next epoch of the stage `epoch.state` stands at: what it fitted and
    /// its report, which the run keeps and checkpoints.
    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)>;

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
    /// How `y` is made, with the DPI network where there is one.
    pub dpi: DpiHead<Mlp>,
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

/// One epoch of stage 2 of the linear recipe and the paper's networks: the DPI
/// network trained on `(z_L, z_T) -> y` with the encoders frozen, then validated on
/// held-out vertices under held-out maps (every channel).
fn dpi_epoch(epoch: &Epoch<'_>, s2: &DpiTraining, dot: bool) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work, state) = (Instant::now(), epoch.work, epoch.state);
    let Roles { light_encoder: light_name, transfer_encoder: transfer_name, .. } =
        Roles::of(state.config.recipe.mode());
    let mut dpi = epoch.trainable(NetId::Dpi)?;
    let mut adam = epoch.adam("dpi", &dpi.params.iter().collect::<Vec<_>>())?;
    // Frozen: the principal encoders are already what y wants (trained along on y
    // with Adam, they only got worse: trainer/README.md).
    let light_encoder = Trainable::new(state.network(light_name)?, &work.device, false);
    let transfer_encoder = Trainable::new(state.network(transfer_name)?, &work.device, false);
    let mut rng = epoch.rng();
    let steps = u64::from(s2.steps_per_epoch);
    let total_steps = steps * u64::from(s2.epochs);
    let first_step = steps * u64::from(state.progress.epochs_done);
    let progress = crate::io::progress::bar(steps, "stage 2");
    let mut loss_sum = 0.0;
    let pick = |from: &[usize], count: usize, rng: &mut SplitMix| -> Vec<usize> {
        (0..count).map(|_| from[(rng.next_u64() % from.len() as u64) as usize]).collect()
    };
    let texels = work.transfer.texels();
    for s in 0..steps {
        let lr = cosine(s2.learning_rate, s2.final_learning_rate, first_step + s, total_steps);
        let vertices = pick(&work.transfer_split.train, s2.vertices_per_step, &mut rng);
        let channels = pick(&work.light_split.train, s2.channels_per_step, &mut rng);
        let t = rows_tensor(work.transfer.rows(&vertices)?, texels, &work.device);
        let (x, w) = epoch.light_batch(&channels, &mut rng);
        let (x, w) = (rows_tensor(x, texels, &work.device), rows_tensor(w, texels, &work.device));
        let target = t.clone().matmul(w.transpose()).reshape([vertices.len() * channels.len(), 1]);
        let (zl, zt) = (light_encoder.forward(x), transfer_encoder.forward(t));
        let loss = mse(dpi_pairs(&dpi, zl, zt, dot), target);
        let grads = loss.backward();
        let value = scalar(loss)?;
        ensure!(value.is_finite(), "training diverged (loss {value}) at stage 2 step {s}; lower the learning rate");
        adam.update(&mut dpi.params.iter_mut().collect::<Vec<_>>(), &grads, lr);
        loss_sum += value;
        progress.set_message(format!("loss {value:.3e}"));
        progress.inc(1);
    }
    progress.finish_and_clear();
    let mut fitted = Fitted::unchanged(epoch);
    fitted.store("dpi", &adam, &[(NetId::Dpi, &dpi)])?;
    let (val_loss, val_secondary) = dpi_validation(epoch, &fitted, dot)?;
    let report = EpochReport {
        stage: Stage::Dpi,
        epoch: epoch.number(),
        train_loss: loss_sum / steps.max(1) as f64,
        val_loss,
        val_secondary,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}

/// The MSE and relative error of `y` by `fitted`'s DPI network on held-out vertices
/// under held-out maps (every channel); NaN where either is empty.
fn dpi_validation(epoch: &Epoch<'_>, fitted: &Fitted, dot: bool) -> anyhow::Result<(f64, f64)> {
    let work = epoch.work;
    let roles = Roles::of(epoch.state.config.recipe.mode());
    let val_vertices = crate::train::sample(&work.transfer_split.validation, 1024);
    let (mut sq_err, mut sq_ref) = (0.0, 0.0);
    let mut val_loss = f64::NAN;
    if !val_vertices.is_empty() && !work.light_split.validation.is_empty() {
        let device = work.device.clone().inner();
        let texels = work.transfer.texels();
        let channels = &work.light_split.validation;
        let t = rows_tensor(work.transfer.rows(&val_vertices)?, texels, &device);
        let x = rows_tensor(work.lights.gather(&work.lights.inputs, channels), texels, &device);
        let w = rows_tensor(work.lights.gather(&work.lights.weights, channels), texels, &device);
        let target = to_vec(t.clone().matmul(w.transpose()))?;
        let zl = epoch.inference(fitted.network(roles.light_encoder)?).forward(x);
        let zt = epoch.inference(fitted.network(roles.transfer_encoder)?).forward(t);
        let predicted = to_vec(dpi_pairs(&epoch.inference(fitted.network(NetId::Dpi)?), zl, zt, dot))?;
        for (p, t) in predicted.iter().zip(&target) {
            sq_err += f64::from(p - t).powi(2);
            sq_ref += f64::from(*t).powi(2);
        }
        val_loss = sq_err / target.len() as f64;
    }
    Ok((val_loss, (sq_err / sq_ref).sqrt()))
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
