//! A trained model in f32, evaluated by burn: what the blob approximates. `nbf
//! export` encodes vertices with it and measures what quantization adds; the parity
//! test holds the runtime to it.

use burn::tensor::Device;
use nbf_format::{DpiHead, LightInput, ModelKind};
use nbf_runtime::resample::energy;

use crate::config::Mode;
use crate::fit::coded::ClusteredCode;
use crate::fit::mlp::{Mlp, Trainable, dot_pairs, dpi_pairs, rows_tensor, to_vec};
use crate::scene::bake::TransferRows;
use crate::scene::truth::solid_angles;
use crate::train::checkpoint::Checkpoint;
use crate::train::data::channel_rows;
use crate::train::recipe::ModelParts;

/// A model's networks as the blob writer takes them.
#[derive(Debug, Clone)]
pub struct HostNetworks {
    /// The environment encoder (the shared encoder in shared mode).
    pub light_encoder: Mlp,
    /// The transfer encoder; no layers for a coded model (its clusters encode).
    pub transfer_encoder: Mlp,
    /// How `y` is made, with the DPI network where there is one.
    pub dpi: DpiHead<Mlp>,
}

/// The networks of a checkpoint, ready to evaluate on the CPU.
pub struct FloatModel {
    light_encoder: Trainable,
    transfer_encoder: Trainable,
    dpi: DpiHead<Trainable>,
    /// Host copies, for export.
    pub networks: HostNetworks,
    /// Separate or shared.
    pub kind: ModelKind,
    /// What the light encoder reads.
    pub light_input: LightInput,
    /// Octahedral side N.
    pub resolution: u32,
    /// Latent size D (what the encoders output).
    pub latent_dim: usize,
    /// The clustered coded basis (format 1.2), which encodes transfer images in place
    /// of a transfer encoder; else latents are stored int8.
    pub codes: Option<ClusteredCode>,
    device: Device,
}

impl FloatModel {
    /// The model of a (finished) checkpoint.
    pub fn new(checkpoint: &Checkpoint) -> anyhow::Result<Self> {
        let device = Device::flex();
        let recipe = &checkpoint.config.recipe;
        let ModelParts { light_encoder: l, transfer_encoder: t, dpi: d, codes } = recipe.steps().parts(checkpoint)?;
        let latent_dim = codes.as_ref().map_or(t.outputs(), ClusteredCode::latent_dim);
        Ok(Self {
            light_encoder: Trainable::new(&l, &device, false),
            transfer_encoder: Trainable::new(&t, &device, false),
            dpi: d.as_ref().map(|d| Trainable::new(d, &device, false)),
            networks: HostNetworks { light_encoder: l, transfer_encoder: t, dpi: d },
            kind: match recipe.mode() {
                Mode::Separate => ModelKind::Separate,
                Mode::Shared => ModelKind::Shared,
            },
            light_input: recipe.light_input(),
            resolution: checkpoint.resolution,
            latent_dim,
            codes,
            device,
        })
    }

    /// How `y` is made: a feature head (the neural recipe, format 1.3) is `y = z_L .
    /// [z_T; DPI(z_T); 1]`, its light latent `D + H + 1` wide.
    pub fn head(&self) -> DpiHead<()> {
        self.dpi.kind()
    }

    fn texels(&self) -> usize {
        (self.resolution * self.resolution) as usize
    }

    /// Transfer latents `[rows, D]` of a bake's transfer images,
    /// converted 2048 rows at a time so a large scene never exists in f32 whole.
    pub fn encode_transfer(&self, transfer: &TransferRows<'_>) -> anyhow::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(transfer.len() * self.latent_dim);
        for at in (0..transfer.len()).step_by(2048) {
            let rows = transfer.rows_f32(at..(at + 2048).min(transfer.len()));
            match &self.codes {
                Some(code) => out.extend(code.float_latents(&rows, self.resolution)),
                None => {
                    out.extend(to_vec(self.transfer_encoder.forward(rows_tensor(rows, self.texels(), &self.device)))?)
                }
            }
        }
        Ok(out)
    }

    /// Energy and the three channel latents (`[3, D]`) of an octahedral RGB map, as
    /// the runtime's `encode_light` computes them.
    pub fn encode_light(&self, env: &[[f32; 3]]) -> anyhow::Result<([f32; 3], Vec<f32>)> {
        anyhow::ensure!(
            env.len() == self.texels(),
            "environment has {} texels, the model reads {}",
            env.len(),
            self.texels()
        );
        let e = energy(env, self.resolution);
        let dw = solid_angles(self.resolution);
        let mut inputs = Vec::with_capacity(3 * self.texels());
        for c in 0..3 {
            let scale = if e[c] > 0.0 { 1.0 / e[c] } else { 0.0 };
            let lhat: Vec<f32> = env.iter().map(|t| (f64::from(t[c].max(0.0)) * scale) as f32).collect();
            inputs.extend(channel_rows(&lhat, &dw, self.light_input).0);
        }
        let z = to_vec(self.light_encoder.forward(rows_tensor(inputs, self.texels(), &self.device)))?;
        Ok((e.map(|x| x as f32), z))
    }

    /// `y` of every vertex `[V, D]` under light latents `[3, D]` (`[3, D + H + 1]` for
    /// a feature head), per channel.
    pub fn y(&self, light: &[f32], transfer_latents: &[f32]) -> anyhow::Result<Vec<[f32; 3]>> {
        let d = self.latent_dim;
        let mut out = Vec::with_capacity(transfer_latents.len() / d.max(1));
        // The feature head's light weights `[D + H + 1, 3]`, made once for every chunk.
        let head_light = matches!(self.dpi, DpiHead::FeatureHead(_))
            .then(|| rows_tensor(light.to_vec(), light.len() / 3, &self.device).transpose());
        for chunk in transfer_latents.chunks(4096 * d) {
            let pairs = |dpi: Option<&Trainable>, dot_product: bool| {
                let (light, transfer) =
                    (rows_tensor(light.to_vec(), d, &self.device), rows_tensor(chunk.to_vec(), d, &self.device));
                match dpi {
                    Some(dpi) => dpi_pairs(dpi, light, transfer, dot_product),
                    None => dot_pairs(light, transfer),
                }
            };
            let y = match (&self.dpi, &head_light) {
                (DpiHead::FeatureHead(dpi), Some(head_light)) => {
                    let z = rows_tensor(chunk.to_vec(), d, &self.device);
                    let rows = chunk.len() / d.max(1);
                    let features = dpi.forward(z.clone());
                    let ones = burn::tensor::Tensor::<2>::ones([rows, 1], &self.device);
                    let inputs = burn::tensor::Tensor::cat(vec![z, features, ones], 1);
                    let fits = inputs.dims()[1] * 3 == light.len();
                    anyhow::ensure!(fits, "the light latent does not fit the feature head");
                    inputs.matmul(head_light.clone())
                }
                (DpiHead::FeatureHead(_), None) => anyhow::bail!("the feature head's light weights are missing"),
                (DpiHead::DotProduct, _) => pairs(None, true),
                (DpiHead::Network(dpi), _) => pairs(Some(dpi), false),
                (DpiHead::NetworkPlusDotProduct(dpi), _) => pairs(Some(dpi), true),
            };
            out.extend(to_vec(y)?.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        Ok(out)
    }

    /// Radiance `albedo / pi * E * y` of every vertex under `env`.
    pub fn radiance(
        &self,
        env: &[[f32; 3]],
        transfer_latents: &[f32],
        albedo: [f32; 3],
    ) -> anyhow::Result<Vec<[f32; 3]>> {
        let (e, light) = self.encode_light(env)?;
        let y = self.y(&light, transfer_latents)?;
        let scale = nbf_runtime::radiance_scale(albedo, e);
        Ok(y.into_iter().map(|y| std::array::from_fn(|c| scale[c] * y[c])).collect())
    }
}
