//! nbf's neural recipe (`kind = "neural"`, `configs/neural.toml`): the light-weighted
//! basis of [`crate::fit::neural`] solved on the training rows in stage 1, then its
//! decoder trained epoch by epoch in stage 2, resumable; refitted to a scene by
//! `nbf export`; kept in a checkpoint as arrays.

use std::time::Instant;

use anyhow::{Context as _, bail, ensure};

use super::{FineTune, ModelParts, NetworkShapes, RecipeSteps, check_latent_dim, with_scene_rows};
use crate::config::{MlpConfig, Mode, NeuralRecipe, Stage};
use nbf_format::DpiHead;

use crate::fit::neural::decoder::{DecoderData, DecoderTrainer, evaluate, initial_decoder, train_decoder};
use crate::fit::neural::{NeuralBasis, light_encoder};
use crate::fit::rng::SplitMix;
use crate::scene::bake::Bake;
use crate::train::NetId;
use crate::train::checkpoint::{Checkpoint, EpochReport, Solved};
use crate::train::epoch::{Epoch, Fitted, Work};
use crate::train::memory::{self, HeldBytes};

impl RecipeSteps for NeuralRecipe {
    fn kind(&self) -> &'static str {
        "neural"
    }

    fn mode(&self) -> Mode {
        self.mode
    }

    fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    fn epochs(&self, stage: Stage) -> u32 {
        if stage == Stage::Representation { 1 } else { self.epochs }
    }

    fn validate(&self) -> anyhow::Result<()> {
        use nbf_runtime::{MAX_HIDDEN, MAX_LATENT};
        let d = self.latent_dim;
        check_latent_dim(d, "recipe.latent_dim")?;
        ensure!(self.light_ridge >= 0.0, "recipe.light_ridge must be >= 0");
        let texels = nbf_format::metadata::MAX_RESOLUTION as usize;
        ensure!(
            (d..=texels * texels).contains(&self.directions),
            "recipe.directions must be at least recipe.latent_dim"
        );
        ensure!(
            (1..=MAX_HIDDEN).contains(&self.features) && d + self.features < MAX_LATENT,
            "recipe.features must be 1..={MAX_HIDDEN} and latent_dim + features below {MAX_LATENT} (the runtime's limits)"
        );
        ensure!(self.batch_size > 0, "recipe.batch_size must be positive");
        Ok(())
    }

    /// Stage 1 replaces them with the basis and the decoder.
    fn initial_networks(&self) -> NetworkShapes {
        NetworkShapes { encoder: MlpConfig::default(), dpi: None }
    }

    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
        match epoch.state.progress.stage {
            Stage::Representation => stage1(epoch, self),
            Stage::Dpi => decoder_epoch(epoch, self),
            Stage::Finished => bail!("the run is finished"),
        }
    }

    fn report_labels(&self, stage: Stage) -> [&'static str; 3] {
        let what = match (stage, self.mode) {
            (Stage::Representation, Mode::Separate) => "light-weighted basis",
            (Stage::Representation, Mode::Shared) => "shared plain basis",
            _ => "decoder",
        };
        // Shared mode's basis, and so its loss, is in the plain inner product.
        let loss = match self.mode {
            Mode::Separate => "val error of y (light metric)",
            Mode::Shared => "val error of the transfer images (plain metric)",
        };
        [what, loss, "relative to the linear model"]
    }

    /// Separate networks in both modes (its shared mode factors the light encoder
    /// through the transfer encoder instead); the DPI network is a feature head.
    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts> {
        Ok(ModelParts {
            light_encoder: checkpoint.network(NetId::LightEncoder)?.clone(),
            transfer_encoder: checkpoint.network(NetId::TransferEncoder)?.clone(),
            dpi: DpiHead::FeatureHead(checkpoint.network(NetId::Dpi)?.clone()),
            codes: None,
        })
    }

    fn refittable(&self) -> bool {
        true
    }

    /// Its own light-weighted basis (in the light metric of the training lights) and
    /// a decoder trained on `scene`'s own transfer images, as training does
    /// (`fit::neural`), the latents rounded as the blob stores them. A shared model's
    /// basis is the scene's alone, plain and uncentred as in training (there are no
    /// maps to pool with); its light still passes through that encoder.
    fn fine_tune(&self, checkpoint: &Checkpoint, scene: &Bake, settings: FineTune) -> anyhow::Result<Checkpoint> {
        let pretrained = checkpoint.neural().context("a neural model without its basis")?;
        ensure!(
            scene.texels() == pretrained.basis.texels,
            "{} was baked at another resolution than the model's",
            scene.info().source
        );
        let progress = crate::io::progress::spinner(&format!("fitting a basis to {}", scene.info().source));
        let d = self.latent_dim;
        let (basis, decoder_data) = with_scene_rows(scene, &pretrained.metric, |data| {
            let basis = match self.mode {
                Mode::Separate => NeuralBasis::fit(data, self.directions, self.light_ridge)?,
                Mode::Shared => NeuralBasis::fit_shared(data, &[], self.directions)?,
            };
            let decoder_data = basis.decoder_data(data, d)?;
            Ok((basis, decoder_data))
        })?;
        progress.finish_and_clear();
        let label = format!("fine-tuning the decoder on {}", scene.info().source);
        let steps = settings.decoder_steps.unwrap_or(self.fine_tune_steps);
        let (features, output) =
            train_decoder(&decoder_data, &basis.scale, self, steps, checkpoint.config.seed, &label)?;
        let mut tuned = checkpoint.clone();
        let light = light_encoder(self.mode, &basis, &output, checkpoint.resolution, d)?;
        tuned.networks.insert(NetId::LightEncoder, light);
        tuned.networks.insert(NetId::TransferEncoder, basis.transfer_encoder(d));
        tuned.networks.insert(NetId::Dpi, features);
        tuned.networks.insert(NetId::TransferDecoder, output);
        tuned.solved = Some(Solved::Neural(basis));
        tuned.optimizers.clear();
        Ok(tuned)
    }

    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()> {
        self.mode = mode;
        Ok(())
    }

    fn set_epochs(&mut self, stage: Stage, epochs: u32) -> anyhow::Result<()> {
        match stage {
            Stage::Dpi => self.epochs = epochs,
            _ => bail!("--epochs: the neural recipe solves stage 1; only `networks` trains it in epochs"),
        }
        Ok(())
    }

    fn set_latent_dim(&mut self, latent_dim: usize) {
        self.latent_dim = latent_dim;
    }

    fn working_set(&self, texels: usize, channels: usize) -> Vec<HeldBytes> {
        let mut parts = memory::common(texels, channels);
        parts.push(memory::light_metric(texels, channels));
        parts.push(super::basis_blocks(texels, 1, self.directions));
        parts
    }
}

/// Held-out rows the last epoch's reconstruction error is measured on.
const RECONSTRUCTION_ROWS: usize = 1024;

/// Held-out rows the decoder is validated on.
const VALIDATION_ROWS: usize = 8192;

/// Stage 1 of the neural recipe: the light metric of the training channels and the
/// light-weighted basis of the training transfer images; the decoder starts as the
/// linear model. The solve is one epoch.
fn stage1(epoch: &Epoch<'_>, neural: &NeuralRecipe) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work) = (Instant::now(), epoch.work);
    let ridge = neural.light_ridge;
    let passes = crate::fit::basis::passes(work.transfer.texels());
    let basis = work
        .fit_training_rows("stage 1 (basis)", passes, |data| match neural.mode {
            Mode::Separate => NeuralBasis::fit(data, neural.directions, ridge),
            Mode::Shared => {
                let lights = work.lights.gather(&work.lights.inputs, &work.light_split.train);
                NeuralBasis::fit_shared(data, &lights, neural.directions)
            }
        })
        .context("fitting the basis")?;
    let d = neural.latent_dim;
    let mut rng = SplitMix::new(crate::fit::rng::mix(epoch.state.config.seed ^ 0x6e75));
    let (features, output) = initial_decoder(d, neural, basis.directions(), &mut rng);
    let mut fitted = Fitted::unchanged(epoch);
    fitted.networks.clear();
    fitted.networks.insert(NetId::TransferEncoder, basis.transfer_encoder(d));
    let light = light_encoder(neural.mode, &basis, &output, epoch.state.resolution, d)?;
    fitted.networks.insert(NetId::LightEncoder, light);
    fitted.networks.insert(NetId::Dpi, features.clone());
    fitted.networks.insert(NetId::TransferDecoder, output.clone());
    let [train_data, val_data] = decoder_data(work, &basis, d)?;
    let scale = &basis.scale;
    let (train_loss, val_loss) =
        (evaluate(&features, &output, &train_data, scale)?, evaluate(&features, &output, &val_data, scale)?);
    work.keep([train_data, val_data]);
    eprintln!(
        "{} of {} directions; the linear model (its first {d}, int8): error {train_loss:.4e} on the training rows, {val_loss:.4e} held out",
        neural.report_labels(Stage::Representation)[0],
        neural.directions
    );
    fitted.solved = Some(Solved::Neural(basis));
    let report = EpochReport {
        stage: Stage::Representation,
        epoch: 1,
        train_loss,
        val_loss,
        val_secondary: 1.0,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}

/// One epoch of the neural recipe's decoder (stage 2).
fn decoder_epoch(epoch: &Epoch<'_>, neural: &NeuralRecipe) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work, state) = (Instant::now(), epoch.work, epoch.state);
    let basis = state.neural().context("the checkpoint has no neural basis")?;
    let data = match work.take_kept::<[DecoderData; 2]>() {
        Some(data) => data,
        None => decoder_data(work, basis, state.config.recipe.latent_dim())?,
    };
    let features = state.network(NetId::Dpi)?.clone();
    let output = state.network(NetId::TransferDecoder)?.clone();
    let mut trainer =
        DecoderTrainer::new(&features, &output, &basis.scale, state.optimizers.get("decoder"), &work.device)?;
    let steps = data[0].len().div_ceil(neural.batch_size.max(1)) as u64;
    let first = steps * u64::from(state.progress.epochs_done);
    let mut rng = epoch.rng();
    let train_loss = trainer.epoch(
        &data[0],
        neural.batch_size,
        (neural.learning_rate, neural.final_learning_rate),
        (first, steps * u64::from(neural.epochs)),
        &mut rng,
        "stage 2 (decoder)",
    )?;
    let (features, output, optimizer) = trainer.download()?;
    let val_loss = evaluate(&features, &output, &data[1], &basis.scale)?;
    work.keep(data);
    let mut fitted = Fitted::unchanged(epoch);
    let light = light_encoder(neural.mode, basis, &output, state.resolution, neural.latent_dim)?;
    fitted.networks.insert(NetId::LightEncoder, light);
    fitted.networks.insert(NetId::Dpi, features);
    fitted.networks.insert(NetId::TransferDecoder, output);
    fitted.optimizers.insert("decoder".into(), optimizer);
    if epoch.number() == neural.epochs && !work.transfer_split.validation.is_empty() {
        let held_out = crate::train::sample(&work.transfer_split.validation, RECONSTRUCTION_ROWS);
        let images = work.transfer.rows(&held_out)?;
        let error = basis.relative_reconstruction_error(
            fitted.network(NetId::Dpi)?,
            fitted.network(NetId::TransferDecoder)?,
            &images,
            neural.latent_dim,
        )?;
        eprintln!("held-out transfer images ({} of them): relative reconstruction error {error:.4}", held_out.len());
    }
    let linear = state.history.iter().find(|r| r.stage == Stage::Representation).map_or(f64::NAN, |r| r.val_loss);
    let report = EpochReport {
        stage: Stage::Dpi,
        epoch: epoch.number(),
        train_loss,
        val_loss,
        val_secondary: val_loss / linear,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}

/// The decoder's training and held-out data, made from `basis` (D = `d`).
fn decoder_data(work: &Work, basis: &NeuralBasis, d: usize) -> anyhow::Result<[DecoderData; 2]> {
    let make =
        |rows: &[usize], label: &str| work.fit_rows(rows, label, 1, &basis.metric, |data| basis.decoder_data(data, d));
    let validation = crate::train::sample(&work.transfer_split.validation, VALIDATION_ROWS);
    Ok([make(&work.transfer_split.train, "coefficients")?, make(&validation, "held-out coefficients")?])
}
