//! nbf's recipe (`kind = "coded"`, `configs/coded.toml`): the clustered coded
//! basis of [`crate::fit::coded`], solved on the training rows in stage 1 (one epoch;
//! there is no stage 2), its errors of `y` measured on training and held-out pairs;
//! refitted to a scene by `nbf export`; kept in a checkpoint as arrays.

use std::time::Instant;

use anyhow::{Context as _, bail, ensure};

use super::{FineTune, ModelParts, NetworkShapes, RecipeSteps, check_latent_dim, with_scene_rows};
use nbf_format::DpiHead;

use super::Recipe;
use crate::config::{CodedRecipe, MlpConfig, Mode, Stage};
use crate::fit::coded::{ClusteredCode, ROUNDS, decode, fit};
use crate::fit::mlp::Mlp;
use crate::fit::principal::times_transpose;
use crate::scene::bake::Bake;
use crate::train::NetId;
use crate::train::checkpoint::{Checkpoint, EpochReport, Solved};
use crate::train::epoch::{Epoch, Fitted, Work};
use crate::train::memory::{self, HeldBytes};

impl RecipeSteps for CodedRecipe {
    fn kind(&self) -> &'static str {
        "coded"
    }

    /// The directions per cluster before the bit allocation.
    fn latent_dim(&self) -> usize {
        self.directions
    }

    fn epochs(&self, stage: Stage) -> u32 {
        u32::from(stage == Stage::Representation)
    }

    fn validate(&self) -> anyhow::Result<()> {
        use nbf_runtime::MAX_LATENT;
        check_latent_dim(self.directions, "recipe.directions")?;
        ensure!(self.light_ridge >= 0.0, "recipe.light_ridge must be >= 0");
        ensure!(
            self.bits_per_vertex > 0 && self.bits_per_vertex.is_multiple_of(8) && self.bits_per_vertex <= 8 * 256,
            "recipe.bits_per_vertex must be a multiple of 8, 8 to 2048"
        );
        ensure!((1..=8).contains(&self.max_bits), "recipe.max_bits must be 1..=8");
        ensure!(self.samples >= 16, "recipe.samples must be at least 16");
        ensure!(self.clusters.is_power_of_two() && self.clusters <= 16, "recipe.clusters must be 1, 2, 4, 8 or 16");
        ensure!(
            (self.directions + 1) * self.clusters as usize <= MAX_LATENT,
            "the coded recipe needs (directions + 1) * clusters <= {MAX_LATENT} (the runtime's latent limit)"
        );
        Ok(())
    }

    /// Stage 1 replaces them with the coded basis's light encoder.
    fn initial_networks(&self) -> NetworkShapes {
        NetworkShapes { encoder: MlpConfig::default(), dpi: None }
    }

    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
        match epoch.state.progress.stage {
            Stage::Representation => stage1(epoch, self),
            stage => bail!("the coded recipe has no stage {stage}"),
        }
    }

    fn report_labels(&self, _stage: Stage) -> [&'static str; 3] {
        ["clustered light-weighted basis", "val y relative error (coded latents)", "with float latents"]
    }

    /// The clusters encode; no DPI network: `y = z_L . z_T` (format 1.2).
    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts> {
        Ok(ModelParts {
            light_encoder: checkpoint.network(NetId::LightEncoder)?.clone(),
            transfer_encoder: Mlp { layers: Vec::new() },
            dpi: DpiHead::DotProduct,
            codes: Some(checkpoint.codes().context("a coded model without its coded basis")?.clone()),
        })
    }

    fn refittable(&self) -> bool {
        true
    }

    /// The coded basis refitted to `scene` with `settings`' clusters and directions, in
    /// the light metric of the training lights.
    fn fine_tune(&self, checkpoint: &Checkpoint, scene: &Bake, settings: FineTune) -> anyhow::Result<Checkpoint> {
        let code = checkpoint.codes().context("a coded model without its coded basis")?;
        ensure!(
            scene.texels() == code.texels,
            "{} was baked at another resolution than the model's",
            scene.info().source
        );
        let mut config = checkpoint.config.clone();
        let refitted = CodedRecipe { clusters: settings.clusters, directions: settings.directions, ..self.clone() };
        config.recipe = Recipe::Coded(refitted.clone());
        config.validate().context("fine-tune settings")?;
        let progress = crate::io::progress::spinner(&format!("fine-tuning on {}", scene.info().source));
        let refit = with_scene_rows(scene, &code.metric, |data| fit(data, &refitted, config.seed))?;
        progress.finish_and_clear();
        let mut tuned = checkpoint.clone();
        tuned.networks.insert(NetId::LightEncoder, refit.light_encoder(checkpoint.resolution));
        tuned.solved = Some(Solved::Coded(refit));
        tuned.config = config;
        Ok(tuned)
    }

    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()> {
        ensure!(mode == Mode::Separate, "--mode shared: the coded recipe's basis is separate");
        Ok(())
    }

    fn set_epochs(&mut self, stage: Stage, _epochs: u32) -> anyhow::Result<()> {
        match stage {
            Stage::Dpi => bail!("--dpi-epochs: the coded recipe has no DPI network"),
            _ => bail!("--epochs: the coded recipe solves stage 1; only `networks` trains it in epochs"),
        }
    }

    fn set_latent_dim(&mut self, latent_dim: usize) {
        self.directions = latent_dim;
    }

    fn working_set(&self, texels: usize, channels: usize) -> Vec<HeldBytes> {
        let mut parts = memory::common(texels, channels);
        parts.push(memory::light_metric(texels, channels));
        parts.push(super::basis_blocks(texels, self.clusters as usize, self.directions));
        // The codebooks' sample images, and a cluster's own gathered from them.
        parts.push(("the codebooks' sample images", 2.0 * self.samples as f64 * texels as f64 * 4.0));
        parts
    }
}

/// Stage 1 of nbf's recipe: the light metric of the training channels, then the
/// clustered coded basis of the training transfer images, solved (one epoch).
fn stage1(epoch: &Epoch<'_>, recipe: &CodedRecipe) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work) = (Instant::now(), epoch.work);
    let seed = epoch.state.config.seed;
    // A basis fit's passes, then a pass that encodes every row (after the first
    // clustering's fit and after each round's).
    let fit_passes = crate::fit::basis::passes(work.transfer.texels()) + 1;
    let passes = if recipe.clusters > 1 { fit_passes * (1 + ROUNDS) } else { fit_passes };
    let model = work
        .fit_training_rows("stage 1 (clustered light-weighted basis)", passes, |data| fit(data, recipe, seed))
        .context("fitting the light-weighted basis")?;
    let n = epoch.state.resolution;
    // The coded basis encodes transfer images itself; the light encoder is its
    // projection. No other network takes part.
    let mut fitted = Fitted::unchanged(epoch);
    fitted.networks.clear();
    fitted.networks.insert(NetId::LightEncoder, model.light_encoder(n));
    let kept: Vec<usize> = model.clusters.iter().map(|c| c.books.len()).collect();
    let (coded, float) = y_error(work, &model, n, &work.transfer_split.validation, &work.light_split.validation)?;
    let (train_coded, _) = y_error(work, &model, n, &work.transfer_split.train, &work.light_split.train)?;
    eprintln!(
        "light-weighted basis: {} clusters keeping {kept:?} directions, {} bits per vertex; relative error of y: training {train_coded:.4}, held out {coded:.4} ({float:.4} uncoded)",
        kept.len(),
        recipe.bits_per_vertex
    );
    fitted.solved = Some(Solved::Coded(model));
    let report = EpochReport {
        stage: Stage::Representation,
        epoch: 1,
        train_loss: train_coded,
        val_loss: coded,
        val_secondary: float,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}

/// Relative error of `y` of `code`'s coded latents on (up to 2048 of) `vertices` under
/// (up to 256 of) `channels`, and that of their float latents.
fn y_error(
    work: &Work,
    code: &ClusteredCode,
    n: u32,
    vertices: &[usize],
    channels: &[usize],
) -> anyhow::Result<(f64, f64)> {
    let vertices = crate::train::sample(vertices, 2048);
    let channels = crate::train::sample(channels, 256);
    if vertices.is_empty() || channels.is_empty() {
        return Ok((f64::NAN, f64::NAN));
    }
    let t = work.transfer.texels();
    let rows = work.transfer.rows(&vertices)?;
    let w = work.lights.gather(&work.lights.weights, &channels);
    let truth = times_transpose(&rows, &w, t);
    let coded = code.encode(&rows);
    let (widths, levels) = code.tables(n);
    let quantized = decode(&coded, code.block(), &widths, &levels, code.clusters.len());
    let float = code.float_latents(&rows, n);
    let light = code.light_encoder(n);
    let x = work.lights.gather(&work.lights.inputs, &channels);
    let zl = times_transpose(&x, &light.layers[0].weight, t);
    let d = code.latent_dim();
    let error = |z: &[f32]| {
        let y = times_transpose(z, &zl, d);
        let (e, r) = y
            .iter()
            .zip(&truth)
            .fold((0.0f64, 0.0f64), |(e, r), (a, b)| (e + f64::from(a - b).powi(2), r + f64::from(*b).powi(2)));
        (e / r.max(f64::MIN_POSITIVE)).sqrt()
    };
    Ok((error(&quantized), error(&float)))
}
