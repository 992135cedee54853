//! The neural recipe's decoder, `c = W [z; act(A z + a)] + b`: what it learns from,
//! its start (the linear model) and its training by Adam in the light metric.

use std::time::Instant;

use anyhow::ensure;
use burn::tensor::{Device, Tensor};
use nbf_format::Activation;

use crate::config::NeuralRecipe;
use crate::fit::mlp::{Adam, Layer, Mlp, OptimizerState, Trainable, cosine, rows_tensor, scalar, to_vec};
use crate::fit::rng::{SplitMix, shuffle};

/// What the decoder learns from: per row its int8-rounded latent, its coefficients
/// (both in units of `S`) and its area weight.
pub struct DecoderData {
    /// `[rows, D]`.
    pub inputs: Vec<f32>,
    /// `[rows, K]`.
    pub targets: Vec<f32>,
    /// `[rows]`.
    pub weights: Vec<f32>,
}

impl DecoderData {
    /// Rows held.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
}

/// The decoder before training: `H` features of the D latents, and the output layer
/// `[I 0]` (the linear model).
pub fn initial_decoder(d: usize, config: &NeuralRecipe, k: usize, rng: &mut SplitMix) -> (Mlp, Mlp) {
    let h = config.features;
    let activation = config.activation.activation();
    let features = Mlp::new(&[d, h], activation, activation, rng);
    let mut weight = vec![0.0f32; k * (d + h)];
    for j in 0..d.min(k) {
        weight[j * (d + h) + j] = 1.0;
    }
    let output = Mlp {
        layers: vec![Layer { inputs: d + h, outputs: k, activation: Activation::Identity, weight, bias: vec![0.0; k] }],
    };
    (features, output)
}

/// The decoder on the training device with its optimizer.
pub struct DecoderTrainer {
    features: Trainable,
    output: Trainable,
    adam: Adam,
    scale2: Tensor<2>,
    device: Device,
    d: usize,
    k: usize,
}

impl DecoderTrainer {
    /// Uploads the two networks; `state` continues an optimizer (a resumed run).
    pub fn new(
        features: &Mlp,
        output: &Mlp,
        scale: &[f32],
        state: Option<&OptimizerState>,
        device: &Device,
    ) -> anyhow::Result<Self> {
        let features_t = Trainable::new(features, device, true);
        let output_t = Trainable::new(output, device, true);
        let params: Vec<&Tensor<2>> = features_t.params.iter().chain(&output_t.params).collect();
        let inner = device.clone().inner();
        let adam = match state {
            Some(o) => Adam::restore(&params, o.step, &o.m, &o.v, &inner)?,
            None => Adam::new(&params, &inner),
        };
        let scale2: Vec<f32> = scale.iter().map(|s| s * s).collect();
        Ok(Self {
            features: features_t,
            output: output_t,
            adam,
            scale2: rows_tensor(scale2, scale.len(), device),
            device: device.clone(),
            d: features.inputs(),
            k: scale.len(),
        })
    }

    /// One pass over `data` in batches of `batch` (order from `rng`), the learning rate
    /// at `step` of `total` on `schedule` (start, end); returns the mean loss.
    pub fn epoch(
        &mut self,
        data: &DecoderData,
        batch: usize,
        schedule: (f64, f64),
        (first_step, total): (u64, u64),
        rng: &mut SplitMix,
        label: &str,
    ) -> anyhow::Result<f64> {
        let mut order: Vec<usize> = (0..data.len()).collect();
        shuffle(&mut order, rng);
        let batches: Vec<&[usize]> = order.chunks(batch.max(1)).collect();
        let progress = crate::io::progress::bar(batches.len() as u64, label);
        let (mut loss_sum, mut weight_sum) = (0.0, 0.0);
        for (s, rows) in batches.iter().enumerate() {
            let lr = cosine(schedule.0, schedule.1, first_step + s as u64, total);
            let (u, target, w) = batch_tensors(data, rows, self.d, self.k, &self.device);
            let batch_weight: f64 = rows.iter().map(|&r| f64::from(data.weights[r])).sum();
            let loss = weighted_loss(&self.features, &self.output, u, target, w, self.scale2.clone());
            let grads = loss.backward();
            let value = scalar(loss)?;
            ensure!(value.is_finite(), "training diverged (loss {value}); lower neural.learning_rate");
            let mut params: Vec<&mut Tensor<2>> =
                self.features.params.iter_mut().chain(self.output.params.iter_mut()).collect();
            self.adam.update(&mut params, &grads, lr);
            loss_sum += value * batch_weight;
            weight_sum += batch_weight;
            progress.set_message(format!("loss {value:.3e}"));
            progress.inc(1);
        }
        progress.finish_and_clear();
        Ok(loss_sum / weight_sum.max(f64::MIN_POSITIVE))
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.adam.step
    }

    /// The networks and the optimizer's state, on the host.
    pub fn download(&self) -> anyhow::Result<(Mlp, Mlp, OptimizerState)> {
        let (m, v) = self.adam.moments()?;
        Ok((self.features.to_network()?, self.output.to_network()?, OptimizerState { step: self.adam.step, m, v }))
    }
}

fn batch_tensors(
    data: &DecoderData,
    rows: &[usize],
    d: usize,
    k: usize,
    device: &Device,
) -> (Tensor<2>, Tensor<2>, Tensor<2>) {
    let u: Vec<f32> = rows.iter().flat_map(|&r| data.inputs[r * d..(r + 1) * d].iter().copied()).collect();
    let target: Vec<f32> = rows.iter().flat_map(|&r| data.targets[r * k..(r + 1) * k].iter().copied()).collect();
    let w: Vec<f32> = rows.iter().map(|&r| data.weights[r]).collect();
    (rows_tensor(u, d, device), rows_tensor(target, k, device), rows_tensor(w, 1, device))
}

/// `sum_r w_r sum_k S_k^2 (c_hat_rk - c_rk)^2 / sum_r w_r`: the area-weighted error of
/// `y` over the training lights, in units of `S`.
fn weighted_loss(
    features: &Trainable,
    output: &Trainable,
    u: Tensor<2>,
    target: Tensor<2>,
    w: Tensor<2>,
    scale2: Tensor<2>,
) -> Tensor<1> {
    let f = features.forward(u.clone());
    let c_hat = output.forward(Tensor::cat(vec![u, f], 1));
    let per_row = ((c_hat - target).powf_scalar(2.0) * scale2).sum_dim(1);
    (per_row * w.clone()).sum() / w.sum()
}

/// The loss of the decoder `(features, output)` on `data`, evaluated in chunks.
pub fn evaluate(features: &Mlp, output: &Mlp, data: &DecoderData, scale: &[f32]) -> anyhow::Result<f64> {
    if data.is_empty() {
        return Ok(f64::NAN);
    }
    let device = Device::flex();
    let (f, o) = (Trainable::new(features, &device, false), Trainable::new(output, &device, false));
    let scale2 = rows_tensor(scale.iter().map(|s| s * s).collect(), scale.len(), &device);
    let (d, k) = (features.inputs(), scale.len());
    let (mut total, mut weight) = (0.0, 0.0);
    let all: Vec<usize> = (0..data.len()).collect();
    for rows in all.chunks(4096) {
        let (u, target, w) = batch_tensors(data, rows, d, k, &device);
        let batch_weight: f64 = rows.iter().map(|&r| f64::from(data.weights[r])).sum();
        let loss = to_vec(weighted_loss(&f, &o, u, target, w, scale2.clone()))?;
        total += f64::from(loss.first().copied().unwrap_or(f32::NAN)) * batch_weight;
        weight += batch_weight;
    }
    Ok(total / weight.max(f64::MIN_POSITIVE))
}

/// The decoder's coefficients `[rows, K]` (units of `S`) of the int8 latents `inputs`
/// (`[rows, D]`).
pub fn decode(features: &Mlp, output: &Mlp, inputs: &[f32]) -> anyhow::Result<Vec<f32>> {
    let device = Device::flex();
    let (f, o) = (Trainable::new(features, &device, false), Trainable::new(output, &device, false));
    let d = features.inputs();
    let mut out = Vec::with_capacity(inputs.len() / d.max(1) * output.outputs());
    for chunk in inputs.chunks(4096 * d.max(1)) {
        let u = rows_tensor(chunk.to_vec(), d, &device);
        let f_u = f.forward(u.clone());
        out.extend(to_vec(o.forward(Tensor::cat(vec![u, f_u], 1)))?);
    }
    Ok(out)
}

/// Trains a fresh decoder on `data` for at least `steps` steps, in whole epochs (what
/// `nbf export` does when it fine-tunes on a scene); returns (features, output).
pub fn train_decoder(
    data: &DecoderData,
    scale: &[f32],
    config: &NeuralRecipe,
    steps: u32,
    seed: u64,
    label: &str,
) -> anyhow::Result<(Mlp, Mlp)> {
    let d = data.inputs.len() / data.len().max(1);
    let mut rng = SplitMix::new(crate::fit::rng::mix(seed ^ 0x6e75));
    let (features, output) = initial_decoder(d, config, scale.len(), &mut rng);
    let device = crate::fit::device::training_device();
    let mut trainer = DecoderTrainer::new(&features, &output, scale, None, &device)?;
    let per_epoch = data.len().div_ceil(config.batch_size.max(1)).max(1) as u64;
    let epochs = u64::from(steps).div_ceil(per_epoch) as u32;
    let total = per_epoch * u64::from(epochs);
    for epoch in 0..epochs {
        let start = Instant::now();
        let mut epoch_rng = SplitMix::new(crate::fit::rng::mix(seed ^ u64::from(epoch) ^ 0x5eed));
        let last = trainer.epoch(
            data,
            config.batch_size,
            (config.learning_rate, config.final_learning_rate),
            (per_epoch * u64::from(epoch), total),
            &mut epoch_rng,
            &format!("{label}, epoch {}/{epochs}", epoch + 1),
        )?;
        if epoch + 1 == epochs {
            eprintln!("{label}: {epochs} epochs, loss {last:.4e} ({:.1} s per epoch)", start.elapsed().as_secs_f64());
        }
    }
    let (features, output, _) = trainer.download()?;
    Ok((features, output))
}
