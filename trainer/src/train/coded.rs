//! Stage 1 of nbf's recipe (`Recipe::Coded`): the clustered coded basis of
//! [`crate::fit::coded`], solved on the training rows (one epoch), and its errors of
//! `y` measured on training and held-out pairs.

use std::time::Instant;

use anyhow::Context as _;

use super::checkpoint::EpochReport;
use super::{NetId, Run};
use crate::config::{CodedRecipe, Stage};
use crate::fit::basis::Moments;
use crate::fit::coded::{CHUNK, FitData, ROUNDS, decode, fit};
use crate::fit::principal::times_transpose;

impl Run {
    /// Stage 1 of nbf's recipe: the light metric of the training channels, then the
    /// clustered coded basis of the training transfer images, solved (one epoch).
    pub(super) fn stage1_coded(&mut self, recipe: &CodedRecipe) -> anyhow::Result<()> {
        let start = Instant::now();
        let seed = self.state.config.seed;
        let passes = if recipe.clusters > 1 { 2 + 2 * ROUNDS } else { 2 };
        let model = self
            .fit_training_rows("stage 1 (clustered light-weighted basis)", passes, |data| fit(data, recipe, seed))
            .context("fitting the light-weighted basis")?;
        let train = self.transfer_split.train.clone();
        let n = self.state.resolution;
        // The coded basis encodes transfer images itself; the light encoder is its
        // projection. No other network takes part.
        self.state.networks.clear();
        self.state.networks.insert(NetId::LightEncoder, model.light_encoder(n));
        let kept: Vec<usize> = model.clusters.iter().map(|c| c.books.len()).collect();
        self.state.codes = Some(model);
        let (coded, float) =
            self.y_error(&self.transfer_split.validation.clone(), &self.light_split.validation.clone())?;
        let (train_coded, _) = self.y_error(&train, &self.light_split.train.clone())?;
        eprintln!(
            "light-weighted basis: {} clusters keeping {kept:?} directions, {} bits per vertex; relative error of y: training {train_coded:.4}, held out {coded:.4} ({float:.4} uncoded)",
            kept.len(),
            recipe.bits_per_vertex
        );
        self.finish_epoch(EpochReport {
            stage: Stage::Representation,
            epoch: 1,
            train_loss: train_coded,
            val_loss: coded,
            val_secondary: float,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// `fit` on the training split's transfer images (streamed by chunks, a progress
    /// bar for `passes` passes over them), their area weights and the training lights'
    /// metric.
    pub(super) fn fit_training_rows<T>(
        &self,
        label: &str,
        passes: usize,
        fit: impl FnOnce(&FitData<'_>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let light_moment = self.training_light_moment()?;
        self.fit_rows(&self.transfer_split.train, label, passes, &light_moment, fit)
    }

    /// `fit` on the transfer images `rows` of the training set (streamed by chunks, a
    /// progress bar for `passes` passes), their area weights and `light_moment`.
    pub(super) fn fit_rows<T>(
        &self,
        rows: &[usize],
        label: &str,
        passes: usize,
        light_moment: &[f64],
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
        let out = fit(&FitData { rows: &chunk, areas: &areas, light_moment, texels });
        progress.finish_and_clear();
        out
    }

    /// `E[w w^T]` of the training channels: the light metric every basis is fitted in.
    pub(super) fn training_light_moment(&self) -> anyhow::Result<Vec<f64>> {
        let mut lights = Moments::new(self.transfer.texels());
        let channels = &self.light_split.train;
        lights.add(&self.lights.gather(&self.lights.weights, channels), &vec![1.0; channels.len()]);
        lights.second_moment()
    }

    /// Relative error of `y` of coded latents on (up to 2048 of) `vertices` under (up
    /// to 256 of) `channels`, and that of their float latents.
    fn y_error(&self, vertices: &[usize], channels: &[usize]) -> anyhow::Result<(f64, f64)> {
        let vertices = super::sample(vertices, 2048);
        let channels = super::sample(channels, 256);
        let Some(code) = &self.state.codes else { return Ok((f64::NAN, f64::NAN)) };
        if vertices.is_empty() || channels.is_empty() {
            return Ok((f64::NAN, f64::NAN));
        }
        let t = self.transfer.texels();
        let rows = self.transfer.rows(&vertices)?;
        let w = self.lights.gather(&self.lights.weights, &channels);
        let truth = times_transpose(&rows, &w, t);
        let coded = code.encode(&rows);
        let n = self.state.resolution;
        let (widths, levels) = code.tables(n);
        let quantized = decode(&coded, code.block(), &widths, &levels, code.clusters.len());
        let float = code.float_latents(&rows, n);
        let light = code.light_encoder(n);
        let x = self.lights.gather(&self.lights.inputs, &channels);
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
}
