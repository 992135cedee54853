//! The paper's networks (`kind = "networks"`, `configs/networks.toml`): MLP autoencoders
//! trained by Adam on reconstruction in stage 1, then an MLP DPI network on the
//! frozen latents in stage 2 (`recipe::dpi_epoch`).

use std::time::Instant;

use anyhow::{bail, ensure};
use burn::tensor::Tensor;
use nbf_format::{DpiHead, LightInput};

use super::{ModelParts, NetworkShapes, RecipeSteps, check_latent_dim, hidden_widths_ok};
use crate::config::{Mode, NetworksRecipe, Stage};
use crate::fit::mlp::{Adam, Trainable, cosine, rows_tensor, scalar};
use crate::fit::rng::shuffle;
use crate::train::checkpoint::{Checkpoint, EpochReport};
use crate::train::epoch::{Epoch, Fitted};
use crate::train::{NetId, Roles, mse};

impl RecipeSteps for NetworksRecipe {
    fn kind(&self) -> &'static str {
        "networks"
    }

    fn mode(&self) -> Mode {
        self.mode
    }

    fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    fn light_input(&self) -> LightInput {
        self.light_input.light_input()
    }

    fn sun_probability(&self) -> Option<f32> {
        self.sun_probability
    }

    fn epochs(&self, stage: Stage) -> u32 {
        match stage {
            Stage::Representation => self.encoder_training.epochs,
            _ => self.dpi_training.epochs,
        }
    }

    fn validate(&self) -> anyhow::Result<()> {
        use nbf_runtime::{MAX_ENCODER_WIDTH, MAX_HIDDEN};
        check_latent_dim(self.latent_dim, "recipe.latent_dim")?;
        ensure!(
            hidden_widths_ok(&self.encoder.hidden, MAX_ENCODER_WIDTH),
            "recipe.encoder: at most 7 hidden layers of width 1..={MAX_ENCODER_WIDTH} (the runtime's light encoder limit)"
        );
        ensure!(
            !self.dpi.hidden.is_empty() && hidden_widths_ok(&self.dpi.hidden, MAX_HIDDEN),
            "recipe.dpi: 1 to 7 hidden layers of width 1..={MAX_HIDDEN} (the runtime's limit); the dot product alone is the linear recipe"
        );
        let s1 = &self.encoder_training;
        ensure!(s1.batch_size > 0 && s1.env_batch_size > 0, "recipe.encoder_training batch sizes must be positive");
        let t = &self.dpi_training;
        ensure!(t.vertices_per_step > 0 && t.channels_per_step > 0, "recipe.dpi_training batch sizes must be positive");
        Ok(())
    }

    fn initial_networks(&self) -> NetworkShapes {
        let dpi = crate::config::MlpConfig { hidden: self.dpi.hidden.clone(), activation: self.dpi.activation };
        NetworkShapes { encoder: self.encoder.clone(), dpi: Some((dpi, self.dpi.dot_product)) }
    }

    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
        match epoch.state.progress.stage {
            Stage::Representation => stage1_epoch(epoch, self),
            Stage::Dpi => super::dpi_epoch(epoch, &self.dpi_training, self.dpi.dot_product),
            Stage::Finished => bail!("the run is finished"),
        }
    }

    fn report_labels(&self, stage: Stage) -> [&'static str; 3] {
        labels(stage)
    }

    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts> {
        parts(checkpoint, self.mode, self.dpi.dot_product)
    }

    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()> {
        self.mode = mode;
        Ok(())
    }

    fn set_epochs(&mut self, stage: Stage, epochs: u32) -> anyhow::Result<()> {
        match stage {
            Stage::Representation => self.encoder_training.epochs = epochs,
            _ => self.dpi_training.epochs = epochs,
        }
        Ok(())
    }

    fn set_latent_dim(&mut self, latent_dim: usize) {
        self.latent_dim = latent_dim;
    }
}

/// The reports of representation networks and a DPI network (this recipe's and the
/// linear one's).
pub(super) fn labels(stage: Stage) -> [&'static str; 3] {
    match stage {
        Stage::Representation => ["autoencoders", "val transfer MSE", "val env MSE"],
        _ => ["DPI", "val y MSE", "val y relative error"],
    }
}

/// A model of representation networks in `mode` and a DPI network (the linear
/// recipe's too): its transfer encoder, and the DPI network where it has one.
pub(super) fn parts(checkpoint: &Checkpoint, mode: Mode, dot_product: bool) -> anyhow::Result<ModelParts> {
    let dpi = match (checkpoint.networks.get(&NetId::Dpi).cloned(), dot_product) {
        (Some(dpi), true) => DpiHead::NetworkPlusDotProduct(dpi),
        (Some(dpi), false) => DpiHead::Network(dpi),
        (None, true) => DpiHead::DotProduct,
        (None, false) => anyhow::bail!("a model without a DPI network whose y is not the dot product"),
    };
    let roles = Roles::of(mode);
    Ok(ModelParts {
        light_encoder: checkpoint.network(roles.light_encoder)?.clone(),
        transfer_encoder: checkpoint.network(roles.transfer_encoder)?.clone(),
        dpi,
        codes: None,
    })
}

/// A stage-1 autoencoder on the training device with its optimizer.
struct Autoencoder {
    group: &'static str,
    names: (NetId, NetId),
    encoder: Trainable,
    decoder: Trainable,
    adam: Adam,
}

impl Autoencoder {
    fn step(&mut self, x: Tensor<2>, lr: f64) -> anyhow::Result<f64> {
        let z = self.encoder.forward(x.clone());
        let loss = mse(self.decoder.forward(z), x);
        let grads = loss.backward();
        let value = scalar(loss)?;
        let mut params: Vec<&mut Tensor<2>> =
            self.encoder.params.iter_mut().chain(self.decoder.params.iter_mut()).collect();
        self.adam.update(&mut params, &grads, lr);
        Ok(value)
    }
}

/// One epoch of the paper's autoencoders, trained on reconstruction (stage 1).
fn stage1_epoch(epoch: &Epoch<'_>, recipe: &NetworksRecipe) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work) = (Instant::now(), epoch.work);
    let s1 = &recipe.encoder_training;
    let mut rng = epoch.rng();
    let mut transfer_rows = work.transfer_split.train.clone();
    shuffle(&mut transfer_rows, &mut rng);
    let mut light_rows: Vec<usize> =
        (0..s1.env_passes_per_epoch).flat_map(|_| work.light_split.train.clone()).collect();
    shuffle(&mut light_rows, &mut rng);
    let transfer_batches: Vec<&[usize]> = transfer_rows.chunks(s1.batch_size).collect();
    let light_batches: Vec<&[usize]> = light_rows.chunks(s1.env_batch_size).collect();
    let (nt, nl) = (transfer_batches.len() as u64, light_batches.len() as u64);
    let steps = nt + nl;
    let total_steps = steps * u64::from(s1.epochs);
    let first_step = steps * u64::from(epoch.state.progress.epochs_done);

    let mut aes = Vec::new();
    for (group, enc, dec) in Roles::of(recipe.mode).autoencoders() {
        let encoder = epoch.trainable(enc)?;
        let decoder = epoch.trainable(dec)?;
        let params: Vec<&Tensor<2>> = encoder.params.iter().chain(&decoder.params).collect();
        let adam = epoch.adam(group, &params)?;
        aes.push(Autoencoder { group, names: (enc, dec), encoder, decoder, adam });
    }
    // Separate: environment batches train the first autoencoder, transfer batches
    // the second. Shared: both train the one.
    let (light_ae, transfer_ae) = (0, aes.len() - 1);
    let texels = work.transfer.texels();
    let progress = crate::io::progress::bar(steps, "stage 1");
    let (mut done_t, mut done_l, mut loss_sum) = (0u64, 0u64, 0.0);
    for s in 0..steps {
        let lr = cosine(s1.learning_rate, s1.final_learning_rate, first_step + s, total_steps);
        // Environment batches spread evenly among the transfer batches.
        let light_turn = done_l < nl && (done_t >= nt || done_l * steps < (s + 1) * nl);
        let loss = if light_turn {
            let rows = epoch.light_batch(light_batches[done_l as usize], &mut rng).0;
            done_l += 1;
            aes[light_ae].step(rows_tensor(rows, texels, &work.device), lr)?
        } else {
            let rows = work.transfer.rows(transfer_batches[done_t as usize])?;
            done_t += 1;
            let l = aes[transfer_ae].step(rows_tensor(rows, texels, &work.device), lr)?;
            loss_sum += l;
            l
        };
        ensure!(loss.is_finite(), "training diverged (loss {loss}) at stage 1 step {s}; lower the learning rate");
        progress.set_message(format!("loss {loss:.3e}"));
        progress.inc(1);
    }
    progress.finish_and_clear();
    let mut fitted = Fitted::unchanged(epoch);
    for ae in &aes {
        fitted.store(ae.group, &ae.adam, &[(ae.names.0, &ae.encoder), (ae.names.1, &ae.decoder)])?;
    }
    let (val_transfer, val_light) = epoch.validation_reconstruction(&fitted)?;
    let report = EpochReport {
        stage: Stage::Representation,
        epoch: epoch.number(),
        train_loss: loss_sum / nt.max(1) as f64,
        val_loss: val_transfer,
        val_secondary: val_light,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}
