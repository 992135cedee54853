//! The linear recipe (`kind = "linear"`, `configs/linear.toml`): linear
//! representation networks solved in closed form in stage 1 (the principal
//! subspace), then a DPI network `y = z_L . z_T + MLP([z_L; z_T])` trained on the
//! frozen latents in stage 2 (`recipe::dpi_epoch`).

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context as _, bail, ensure};

use super::{ModelParts, NetworkShapes, RecipeSteps, check_latent_dim, hidden_widths_ok};
use crate::config::{LinearRecipe, MlpConfig, Mode, Stage};
use crate::fit::metric::DENSE_TEXELS;
use crate::fit::mlp::Mlp;
use crate::fit::principal::{
    RowVisit, STREAMED_STEPS, leading_subspace, second_moment, streamed_leading_subspace, transpose_times,
};
use crate::fit::rng::mix;
use crate::train::checkpoint::{Checkpoint, EpochReport};
use crate::train::epoch::{Epoch, Fitted, Work};
use crate::train::memory::{self, HeldBytes};
use crate::train::{NetId, Roles};

impl RecipeSteps for LinearRecipe {
    fn kind(&self) -> &'static str {
        "linear"
    }

    fn mode(&self) -> Mode {
        self.mode
    }

    fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    fn sun_probability(&self) -> Option<f32> {
        self.sun_probability
    }

    /// Without hidden layers the DPI is the dot product alone: no stage 2.
    fn epochs(&self, stage: Stage) -> u32 {
        match stage {
            Stage::Representation => 1,
            _ if self.dpi.hidden.is_empty() => 0,
            _ => self.dpi_training.epochs,
        }
    }

    fn validate(&self) -> anyhow::Result<()> {
        use nbf_runtime::MAX_HIDDEN;
        check_latent_dim(self.latent_dim, "recipe.latent_dim")?;
        ensure!(
            hidden_widths_ok(&self.dpi.hidden, MAX_HIDDEN),
            "recipe.dpi: at most 7 hidden layers of width 1..={MAX_HIDDEN} (the runtime's limit)"
        );
        let t = &self.dpi_training;
        ensure!(t.vertices_per_step > 0 && t.channels_per_step > 0, "recipe.dpi_training batch sizes must be positive");
        Ok(())
    }

    fn initial_networks(&self) -> NetworkShapes {
        NetworkShapes { encoder: MlpConfig::default(), dpi: Some((self.dpi.clone(), true)) }
    }

    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
        match epoch.state.progress.stage {
            Stage::Representation => stage1(epoch),
            Stage::Dpi => super::dpi_epoch(epoch, &self.dpi_training, true),
            Stage::Finished => bail!("the run is finished"),
        }
    }

    fn report_labels(&self, stage: Stage) -> [&'static str; 3] {
        super::networks::labels(stage)
    }

    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts> {
        super::networks::parts(checkpoint, self.mode, true)
    }

    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()> {
        self.mode = mode;
        Ok(())
    }

    fn set_epochs(&mut self, stage: Stage, epochs: u32) -> anyhow::Result<()> {
        match stage {
            Stage::Dpi => self.dpi_training.epochs = epochs,
            _ => bail!("--epochs: the linear recipe solves stage 1; only `networks` trains it in epochs"),
        }
        Ok(())
    }

    fn set_latent_dim(&mut self, latent_dim: usize) {
        self.latent_dim = latent_dim;
    }

    fn working_set(&self, texels: usize, channels: usize) -> Vec<HeldBytes> {
        let mut parts = memory::common(texels, channels);
        parts.push(super::basis_blocks(texels, 1, self.latent_dim));
        parts
    }
}

/// Rows read and multiplied at a time.
const CHUNK: usize = 2048;

/// Stage 1 for linear autoencoders, solved: the principal subspace of the
/// training images (the transfer images in separate mode, both kinds weighted
/// equally in shared mode). Latents are coordinates divided by N, so that light
/// and transfer latents are both of order 1 and `z_L . z_T` is `y` wherever the
/// basis holds the transfer image. The separate light encoder is the projection
/// onto the transfer basis: for the dot product that is the least-squares optimum
/// given the transfer latents, while an environment map's own 64-dimensional
/// subspace cannot hold a sun at an arbitrary place (docs/results/trainer.md, "The
/// linear recipe's DPI correction").
/// The solve is stage 1's one epoch.
fn stage1(epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
    let (start, work) = (Instant::now(), epoch.work);
    let config = epoch.state.config.clone();
    let mode = config.recipe.mode();
    let (d, texels) = (config.recipe.latent_dim(), work.transfer.texels());
    let n = f64::from(epoch.state.resolution) as f32;
    let seed = mix(config.seed ^ 0x9c1);
    // Encoder `B^T / N` (`[D, texels]`) and decoder `B N` of the basis `b` (`[texels, D]`).
    let encoder = |b: &[f32]| -> Vec<f32> { (0..d * texels).map(|i| b[(i % texels) * d + i / texels] / n).collect() };
    let decoder = |b: &[f32]| -> Vec<f32> { b.iter().map(|v| v * n).collect() };
    fn set(networks: &mut BTreeMap<NetId, Mlp>, name: NetId, weight: Vec<f32>) -> anyhow::Result<()> {
        let net = networks.get_mut(&name).with_context(|| format!("network {name} is missing from the run"))?;
        ensure!(net.layers.len() == 1, "the linear recipe needs one-layer encoders and decoders");
        net.layers[0].weight = weight;
        net.layers[0].bias.fill(0.0);
        Ok(())
    }
    let roles = Roles::of(mode);
    let networks = [roles.transfer_encoder, roles.light_encoder, roles.transfer_decoder, roles.light_decoder];
    let (basis, train_loss) = if texels <= DENSE_TEXELS {
        dense_principal(work, mode, d, seed)?
    } else {
        streamed_principal(work, mode, d, seed)?
    };
    let mut fitted = Fitted::unchanged(epoch);
    for (i, name) in networks.into_iter().enumerate() {
        let weight = if i < 2 { encoder(&basis) } else { decoder(&basis) };
        set(&mut fitted.networks, name, weight)?;
    }
    let (val_transfer, val_light) = epoch.validation_reconstruction(&fitted)?;
    let report = EpochReport {
        stage: Stage::Representation,
        epoch: 1,
        train_loss,
        val_loss: val_transfer,
        val_secondary: val_light,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((fitted, report))
}

/// Stage 1's basis from the dense second moments (N <= 64) and its training
/// reconstruction MSE, `(tr G - tr B^T G B) / texels` of the transfer moment `G`.
fn dense_principal(work: &Work, mode: Mode, d: usize, seed: u64) -> anyhow::Result<(Vec<f32>, f64)> {
    let texels = work.transfer.texels();
    let light_chunks = if mode == Mode::Shared { work.light_split.train.len().div_ceil(CHUNK) } else { 0 };
    let progress = crate::io::progress::bar(
        (work.transfer_split.train.len().div_ceil(CHUNK) + light_chunks) as u64,
        "stage 1 (principal subspace)",
    );
    let transfer_moment = second_moment(texels, |i| {
        progress.inc(1);
        work.transfer_split.train.chunks(CHUNK).nth(i).map(|rows| work.transfer.rows(rows)).transpose()
    })?;
    let light_moment = || {
        second_moment(texels, |i| {
            progress.inc(1);
            Ok(work.light_split.train.chunks(CHUNK).nth(i).map(|rows| work.lights.gather(&work.lights.inputs, rows)))
        })
    };
    let moment = match mode {
        Mode::Separate => transfer_moment.clone(),
        Mode::Shared => transfer_moment.iter().zip(&light_moment()?).map(|(a, b)| a + b).collect(),
    };
    progress.finish_and_clear();
    let basis = leading_subspace(&moment, texels, d, seed)?;
    let captured = transpose_times(&basis, &transpose_times(&transfer_moment, &basis, texels, texels, d), texels, d, d);
    let trace = (0..texels).map(|t| f64::from(transfer_moment[t * texels + t])).sum::<f64>();
    let train_loss = (trace - (0..d).map(|j| f64::from(captured[j * d + j])).sum::<f64>()) / texels as f64;
    Ok((basis, train_loss))
}

/// Stage 1's basis streamed over the rows (N = 128: no 16,384^2 moment), the
/// lights' rows counting as much in all as the transfer images' in shared mode,
/// and the same training MSE from one more pass.
fn streamed_principal(work: &Work, mode: Mode, d: usize, seed: u64) -> anyhow::Result<(Vec<f32>, f64)> {
    let texels = work.transfer.texels();
    let (transfer_rows, light_rows) = (&work.transfer_split.train, &work.light_split.train);
    let chunks =
        transfer_rows.len().div_ceil(CHUNK) + if mode == Mode::Shared { light_rows.len().div_ceil(CHUNK) } else { 0 };
    let progress = crate::io::progress::bar(
        (chunks * (STREAMED_STEPS + 1) + transfer_rows.len().div_ceil(CHUNK)) as u64,
        "stage 1 (principal subspace, streamed)",
    );
    let transfer_pass = |visit: &mut RowVisit<'_>| {
        let scale = 1.0 / transfer_rows.len().max(1) as f64;
        transfer_rows.chunks(CHUNK).try_for_each(|rows| {
            progress.inc(1);
            visit(&work.transfer.rows(rows)?, scale)
        })
    };
    let pass = |visit: &mut RowVisit<'_>| {
        transfer_pass(visit)?;
        if mode == Mode::Shared {
            let scale = 1.0 / light_rows.len().max(1) as f64;
            light_rows.chunks(CHUNK).try_for_each(|rows| {
                progress.inc(1);
                visit(&work.lights.gather(&work.lights.inputs, rows), scale)
            })?;
        }
        Ok(())
    };
    let basis = streamed_leading_subspace(&pass, texels, d, seed)?;
    let (mut trace, mut captured) = (0.0f64, 0.0f64);
    let b = faer::MatRef::from_row_major_slice(&basis, texels, d);
    transfer_pass(&mut |rows, scale| {
        let x = faer::MatRef::from_row_major_slice(rows, rows.len() / texels, texels);
        trace += scale * rows.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>();
        captured += scale * (x * b).norm_l2().powi(2) as f64;
        Ok(())
    })?;
    progress.finish_and_clear();
    Ok((basis, (trace - captured) / texels as f64))
}
