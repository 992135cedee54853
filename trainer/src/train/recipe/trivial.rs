//! A test's recipe (`kind = "trivial"`, no `configs/trivial.toml`: it is not shipped),
//! added as any recipe is: this file and its line in the kinds' list. Its stage 1
//! keeps, in each of its epochs, the mean of the training transfer images as a
//! one-dimensional basis: a latent is a vertex's projection on it, the light's its
//! integral against it, `y = z_L . z_T`. It trains, checkpoints, resumes and exports
//! through the run's one path, as its test shows.
#![cfg(test)]

use std::time::Instant;

use anyhow::{bail, ensure};
use nbf_format::{Activation, DpiHead};
use serde::{Deserialize, Serialize};

use super::{ModelParts, NetworkShapes, RecipeSteps};
use crate::config::{MlpConfig, Mode, Stage};
use crate::fit::mlp::{Layer, Mlp};
use crate::train::NetId;
use crate::train::checkpoint::{Checkpoint, EpochReport};
use crate::train::epoch::{Epoch, Fitted};

/// Its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrivialRecipe {
    /// Epochs of stage 1, each of which refits the mean over the training images.
    pub epochs: u32,
}

impl Default for TrivialRecipe {
    fn default() -> Self {
        Self { epochs: 2 }
    }
}

impl RecipeSteps for TrivialRecipe {
    fn kind(&self) -> &'static str {
        "trivial"
    }

    fn latent_dim(&self) -> usize {
        1
    }

    fn epochs(&self, stage: Stage) -> u32 {
        if stage == Stage::Representation { self.epochs } else { 0 }
    }

    fn validate(&self) -> anyhow::Result<()> {
        ensure!(self.epochs >= 1, "recipe.epochs must be at least 1");
        Ok(())
    }

    fn initial_networks(&self) -> NetworkShapes {
        NetworkShapes { encoder: MlpConfig::default(), dpi: None }
    }

    fn epoch(&self, epoch: &Epoch<'_>) -> anyhow::Result<(Fitted, EpochReport)> {
        if epoch.state.progress.stage != Stage::Representation {
            bail!("the trivial recipe has no stage {}", epoch.state.progress.stage);
        }
        let (start, work) = (Instant::now(), epoch.work);
        let texels = work.transfer.texels();
        let rows = work.transfer.rows(&crate::train::sample(&work.transfer_split.train, 256))?;
        let count = (rows.len() / texels).max(1) as f32;
        let mut mean = vec![0.0f32; texels];
        for row in rows.chunks_exact(texels) {
            mean.iter_mut().zip(row).for_each(|(m, v)| *m += v / count);
        }
        let layer = Layer { inputs: texels, outputs: 1, activation: Activation::Identity, weight: mean, bias: vec![0.0] };
        let mut fitted = Fitted::unchanged(epoch);
        fitted.networks.clear();
        fitted.networks.insert(NetId::LightEncoder, Mlp { layers: vec![layer.clone()] });
        fitted.networks.insert(NetId::TransferEncoder, Mlp { layers: vec![layer] });
        let report = EpochReport {
            stage: Stage::Representation,
            epoch: epoch.number(),
            train_loss: 0.0,
            val_loss: 0.0,
            val_secondary: 0.0,
            seconds: start.elapsed().as_secs_f64(),
        };
        Ok((fitted, report))
    }

    fn report_labels(&self, _stage: Stage) -> [&'static str; 3] {
        ["the mean image", "nothing", "nothing"]
    }

    fn parts(&self, checkpoint: &Checkpoint) -> anyhow::Result<ModelParts> {
        Ok(ModelParts {
            light_encoder: checkpoint.network(NetId::LightEncoder)?.clone(),
            transfer_encoder: checkpoint.network(NetId::TransferEncoder)?.clone(),
            dpi: DpiHead::DotProduct,
            codes: None,
        })
    }

    fn set_mode(&mut self, mode: Mode) -> anyhow::Result<()> {
        ensure!(mode == Mode::Separate, "--mode shared: the trivial recipe is separate");
        Ok(())
    }

    fn set_epochs(&mut self, _stage: Stage, epochs: u32) -> anyhow::Result<()> {
        self.epochs = epochs;
        Ok(())
    }

    fn set_latent_dim(&mut self, _latent_dim: usize) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::ExportSettings;
    use crate::export::float_model::FloatModel;
    use crate::scene::bake::Bake;
    use crate::scene::bake::rays::bake_to_file;
    use crate::train::recipe::Recipe;
    use crate::train::{Run, TrainConfig, checkpoint_path};

    /// Trained whole, or stopped after its first epoch and resumed, through the run's
    /// one path, the recipe ends at the same checkpoint; its model exports to a blob
    /// that the runtime shades as the trainer's f32 model does.
    #[test]
    fn a_recipe_of_one_file_trains_resumes_and_exports() {
        let dir = nbf_tests::ScratchDir::new("trivial-recipe");
        let mesh = crate::scene::bake::rays::tests::shaded_floor();
        let settings = crate::scene::bake::BakeSettings { resolution: 8, rays_per_texel: 2, ..Default::default() };
        let bake = dir.join("scene.bake");
        bake_to_file(&mesh, None, "floor", &settings, None, &bake).unwrap();
        let (map, envs) = (dir.join("sky.hdr"), dir.join("lights.envs"));
        let pixels = (0..32 * 16).map(|i| [1.0 + (i % 7) as f32, 1.0 + (i / 32) as f32, 0.5]).collect();
        crate::io::image::write_hdr(&crate::io::image::EquirectImage { width: 32, height: 16, pixels }, &map).unwrap();
        let lights = crate::light::envs::EnvSettings { resolution: 8, rotations: 4, max_tilt_degrees: 10.0, seed: 3, sun_fraction: 0.0 };
        crate::light::envs::prepare(&[map], &lights, &envs).unwrap();
        let config = TrainConfig {
            transfer: vec![bake.clone()],
            envs: vec![envs],
            val_fraction: 0.0,
            recipe: Recipe::Trivial(TrivialRecipe::default()),
            ..TrainConfig::default()
        };
        let whole = Run::new(config.clone(), &dir.join("whole")).unwrap().train(None).unwrap();
        let stopped = Run::new(config, &dir.join("resumed")).unwrap().train(Some(1)).unwrap();
        assert_eq!(stopped.progress.epochs_done, 1, "the run stopped after one epoch");
        assert!(checkpoint_path(&dir.join("resumed")).exists());
        let resumed = Run::resume(&dir.join("resumed")).unwrap().train(None).unwrap();
        assert!(resumed.progress.is_finished());
        assert_eq!(resumed.networks, whole.networks, "the resumed run differs from the whole one");
        assert_eq!(resumed.history.len(), 2);
        let scene = Bake::open(&bake).unwrap();
        let float = FloatModel::new(&resumed).unwrap();
        assert_eq!(float.head(), DpiHead::DotProduct);
        let latents = crate::export::scene_latents(&float, &scene).unwrap();
        let blob = crate::export::build_blob(&float, &scene, &latents, &ExportSettings::default(), "trivial").unwrap();
        let model = nbf_runtime::Model::parse(&blob).unwrap();
        let env = vec![[2.0f32, 1.0, 0.5]; 64];
        let light = model.encode_light(&env).unwrap();
        let mut shaded = vec![[0.0f32; 3]; scene.rows().unwrap().len()];
        model.shade(&light, 0, [0.8; 3], &mut shaded).unwrap();
        let expected = float.radiance(&env, &latents, [0.8; 3]).unwrap();
        let peak = expected.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
        for (a, b) in shaded.iter().zip(&expected) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() <= 0.02 * peak, "runtime {a:?} against the trainer's {b:?}");
            }
        }
    }
}
