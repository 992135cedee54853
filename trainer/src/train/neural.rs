//! Stages 1 and 2 of the neural recipe (`Recipe::Neural`): the light-weighted basis
//! of [`crate::fit::neural`] solved on the training rows, then its decoder trained
//! epoch by epoch, resumable.

use std::time::Instant;

use anyhow::Context as _;

use super::checkpoint::EpochReport;
use super::{NetId, Run};
use crate::config::{Mode, NeuralRecipe, Stage};
use crate::fit::neural::{DecoderData, DecoderTrainer, NeuralBasis, evaluate, initial_decoder, light_encoder};
use crate::fit::rng::SplitMix;

/// Held-out rows the decoder is validated on.
const VALIDATION_ROWS: usize = 8192;

impl Run {
    /// Stage 1 of the neural recipe: the light metric of the training channels and the
    /// light-weighted basis of the training transfer images; the decoder starts as the
    /// linear model. The solve is one epoch.
    pub(super) fn stage1_neural(&mut self, neural: &NeuralRecipe) -> anyhow::Result<()> {
        let start = Instant::now();
        let ridge = neural.light_ridge;
        let basis = self
            .fit_training_rows("stage 1 (light-weighted basis)", 1, |data| match neural.mode {
                Mode::Separate => NeuralBasis::fit(data, neural.directions, ridge),
                Mode::Shared => {
                    let lights = self.lights.gather(&self.lights.inputs, &self.light_split.train);
                    NeuralBasis::fit_shared(data, &lights, neural.directions, ridge)
                }
            })
            .context("fitting the light-weighted basis")?;
        let d = neural.latent_dim;
        let mut rng = SplitMix::new(crate::fit::rng::mix(self.state.config.seed ^ 0x6e75));
        let (features, output) = initial_decoder(d, neural, basis.directions(), &mut rng);
        self.state.networks.clear();
        self.state.networks.insert(NetId::TransferEncoder, basis.transfer_encoder(d));
        let light = light_encoder(neural.mode, &basis, &output, self.state.resolution, d)?;
        self.state.networks.insert(NetId::LightEncoder, light);
        self.state.networks.insert(NetId::Dpi, features.clone());
        self.state.networks.insert(NetId::TransferDecoder, output.clone());
        self.state.neural = Some(basis);
        self.neural_data = None;
        let [train_data, val_data] = self.take_neural_data()?;
        let scale = self.state.neural.as_ref().map(|b| b.scale.clone()).unwrap_or_default();
        let (train_loss, val_loss) =
            (evaluate(&features, &output, &train_data, &scale)?, evaluate(&features, &output, &val_data, &scale)?);
        self.neural_data = Some([train_data, val_data]);
        eprintln!(
            "light-weighted basis of {} directions; the linear model (its first {d}, int8): error of y {train_loss:.4e} on the training rows, {val_loss:.4e} held out",
            neural.directions
        );
        self.finish_epoch(EpochReport {
            stage: Stage::Representation,
            epoch: 1,
            train_loss,
            val_loss,
            val_secondary: 1.0,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// One epoch of the neural recipe's decoder (stage 2), checkpointed.
    pub(super) fn neural_epoch(&mut self, neural: &NeuralRecipe) -> anyhow::Result<()> {
        let start = Instant::now();
        let basis = self.state.neural.clone().context("the checkpoint has no neural basis")?;
        let data = self.take_neural_data()?;
        let features = self.state.network(NetId::Dpi)?.clone();
        let output = self.state.network(NetId::TransferDecoder)?.clone();
        let mut trainer =
            DecoderTrainer::new(&features, &output, &basis.scale, self.state.optimizers.get("decoder"), &self.device)?;
        let steps = data[0].len().div_ceil(neural.batch_size.max(1)) as u64;
        let first = steps * u64::from(self.state.progress.epochs_done);
        let mut rng = self.epoch_rng();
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
        self.neural_data = Some(data);
        let light = light_encoder(neural.mode, &basis, &output, self.state.resolution, neural.latent_dim)?;
        self.state.networks.insert(NetId::LightEncoder, light);
        self.state.networks.insert(NetId::Dpi, features);
        self.state.networks.insert(NetId::TransferDecoder, output);
        self.state.optimizers.insert("decoder".into(), optimizer);
        let linear =
            self.state.history.iter().find(|r| r.stage == Stage::Representation).map_or(f64::NAN, |r| r.val_loss);
        self.finish_epoch(EpochReport {
            stage: Stage::Dpi,
            epoch: self.state.progress.epochs_done + 1,
            train_loss,
            val_loss,
            val_secondary: val_loss / linear,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The decoder's training and held-out data, made from the basis on first use.
    fn take_neural_data(&mut self) -> anyhow::Result<[DecoderData; 2]> {
        if let Some(data) = self.neural_data.take() {
            return Ok(data);
        }
        let basis = self.state.neural.as_ref().context("the run has no neural basis yet")?;
        let d = self.state.config.recipe.latent_dim();
        let make = |rows: &[usize], label: &str| self.fit_rows(rows, label, 1, &[], |data| basis.decoder_data(data, d));
        let validation = super::sample(&self.transfer_split.validation, VALIDATION_ROWS);
        Ok([make(&self.transfer_split.train, "coefficients")?, make(&validation, "held-out coefficients")?])
    }
}
