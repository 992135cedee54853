//! The networks: a host-side MLP (the form checkpoints and blobs store), its burn
//! twin that trains, and Adam. Weights are row-major `[outputs, inputs]` on the host,
//! as in the blob; burn holds them transposed (`[inputs, outputs]`) so a batch of
//! row vectors multiplies them directly.

use burn::tensor::{Device, Gradients, Tensor, TensorData, activation};
use nbf_format::writer::{LayerBuf, TensorBuf};
use nbf_format::{Activation, Dtype, FormatError};
use serde::{Deserialize, Serialize};

use crate::fit::rng::SplitMix;

/// One dense layer on the host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Applied after the affine map.
    pub activation: Activation,
    /// `[outputs, inputs]`, row-major.
    #[serde(skip)]
    pub weight: Vec<f32>,
    /// `[outputs]`.
    #[serde(skip)]
    pub bias: Vec<f32>,
}

/// A multilayer perceptron on the host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// First layer first.
    pub layers: Vec<Layer>,
}

impl Mlp {
    /// A network of `widths[0] -> ... -> widths[last]`, `hidden` after every layer but
    /// the last, `output` after the last. He-uniform weights (suited to ReLU-like
    /// units), zero biases.
    pub fn new(widths: &[usize], hidden: Activation, output: Activation, rng: &mut SplitMix) -> Self {
        let count = widths.len().saturating_sub(1);
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let (inputs, outputs) = (w[0], w[1]);
                let bound = (6.0 / inputs as f32).sqrt();
                let weight = (0..inputs * outputs).map(|_| (rng.uniform() * 2.0 - 1.0) * bound).collect();
                let activation = if i + 1 == count { output } else { hidden };
                Layer { inputs, outputs, activation, weight, bias: vec![0.0; outputs] }
            })
            .collect();
        Self { layers }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Weights and biases of every layer, concatenated: what a checkpoint stores.
    pub fn flat(&self) -> Vec<f32> {
        self.layers.iter().flat_map(|l| l.weight.iter().chain(&l.bias)).copied().collect()
    }

    /// Parameters in `flat` order.
    pub fn parameter_count(&self) -> usize {
        self.layers.iter().map(|l| l.outputs * (l.inputs + 1)).sum()
    }

    /// Refills the weights from `flat` (the shapes stay).
    pub fn set_flat(&mut self, flat: &[f32]) -> anyhow::Result<()> {
        anyhow::ensure!(flat.len() == self.parameter_count(), "parameter count differs from the network's shape");
        let mut at = 0;
        for l in &mut self.layers {
            l.weight = flat[at..at + l.inputs * l.outputs].to_vec();
            at += l.inputs * l.outputs;
            l.bias = flat[at..at + l.outputs].to_vec();
            at += l.outputs;
        }
        Ok(())
    }

    /// The layers as the blob writer takes them, weights stored as `dtype` (one of
    /// [`Dtype::WEIGHTS`]).
    pub fn to_layer_bufs(&self, dtype: Dtype) -> Result<Vec<LayerBuf>, FormatError> {
        self.layers
            .iter()
            .map(|l| {
                Ok(LayerBuf {
                    inputs: l.inputs as u32,
                    outputs: l.outputs as u32,
                    activation: l.activation,
                    weight: TensorBuf::weights(dtype, &l.weight, l.inputs)?,
                    bias: l.bias.clone(),
                })
            })
            .collect()
    }
}

/// `activation(x)` on a burn tensor, as the format defines it.
pub fn activate<const D: usize>(x: Tensor<D>, a: Activation) -> Tensor<D> {
    match a {
        Activation::Identity => x,
        Activation::Relu => activation::relu(x),
        Activation::LeakyRelu(slope) => activation::leaky_relu(x, f64::from(slope)),
        Activation::Sigmoid => activation::sigmoid(x),
        Activation::Tanh => activation::tanh(x),
        Activation::Softplus => activation::softplus(x, 1.0),
    }
}

/// A network as burn tensors: per layer the transposed weight `[inputs, outputs]`
/// and the bias `[1, outputs]`, in `params` as `w0, b0, w1, b1, ...`.
#[derive(Clone)]
pub struct Trainable {
    /// The tensors, leaves of the autodiff graph when the device has autodiff.
    pub params: Vec<Tensor<2>>,
    activations: Vec<Activation>,
    shapes: Vec<(usize, usize)>,
}

impl Trainable {
    /// Uploads `net` to `device`; `track` makes the tensors require gradients.
    pub fn new(net: &Mlp, device: &Device, track: bool) -> Self {
        let mut params = Vec::new();
        for l in &net.layers {
            let w =
                Tensor::<2>::from_data(TensorData::new(l.weight.clone(), [l.outputs, l.inputs]), device).transpose();
            let b = Tensor::<2>::from_data(TensorData::new(l.bias.clone(), [1, l.outputs]), device);
            if track {
                params.push(w.require_grad());
                params.push(b.require_grad());
            } else {
                params.push(w);
                params.push(b);
            }
        }
        Self {
            params,
            activations: net.layers.iter().map(|l| l.activation).collect(),
            shapes: net.layers.iter().map(|l| (l.inputs, l.outputs)).collect(),
        }
    }

    /// Downloads the tensors into a host network.
    pub fn to_network(&self) -> anyhow::Result<Mlp> {
        let mut layers = Vec::new();
        for (i, (&(inputs, outputs), &activation)) in self.shapes.iter().zip(&self.activations).enumerate() {
            let weight = to_vec(self.params[2 * i].clone().transpose())?;
            let bias = to_vec(self.params[2 * i + 1].clone())?;
            layers.push(Layer { inputs, outputs, activation, weight, bias });
        }
        Ok(Mlp { layers })
    }

    /// Layers `from..` applied to the batch of rows `x`.
    fn forward_from(&self, mut x: Tensor<2>, from: usize) -> Tensor<2> {
        for i in from..self.activations.len() {
            x = activate(x.matmul(self.params[2 * i].clone()) + self.params[2 * i + 1].clone(), self.activations[i]);
        }
        x
    }

    /// The network on a batch of rows `[batch, inputs]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_from(x, 0)
    }

    /// The DPI network on every pair of a batch of light latents `[m, D]` and transfer
    /// latents `[v, D]`: rows `v * m + j` of the result hold `y(z_L,j, z_T,v)`. Its
    /// first layer is split as in the runtime (`W [z_L; z_T] = W_L z_L + W_T z_T`), so
    /// each latent meets the first layer once, not once per pair.
    pub fn forward_pairs(&self, light: Tensor<2>, transfer: Tensor<2>) -> Tensor<2> {
        let [m, d] = light.dims();
        let [v, _] = transfer.dims();
        let (_, width) = self.shapes[0];
        let w = self.params[0].clone();
        let light_term = light.matmul(w.clone().slice([0..d, 0..width])) + self.params[1].clone();
        let transfer_term = transfer.matmul(w.slice([d..2 * d, 0..width]));
        let hidden: Tensor<3> = transfer_term.reshape([v, 1, width]) + light_term.reshape([1, m, width]);
        let hidden = activate(hidden.reshape([v * m, width]), self.activations[0]);
        self.forward_from(hidden, 1)
    }
}

/// The DPI's `y` on every pair of `light` `[m, D]` and `transfer` `[v, D]` latents,
/// rows as [`Trainable::forward_pairs`] orders them, plus `z_L . z_T` when
/// `dot_product` (the head of format 1.1).
pub fn dpi_pairs(dpi: &Trainable, light: Tensor<2>, transfer: Tensor<2>, dot_product: bool) -> Tensor<2> {
    if dpi.shapes.is_empty() {
        // No DPI layers (format 1.2): the dot product alone.
        return dot_pairs(light, transfer);
    }
    let y = dpi.forward_pairs(light.clone(), transfer.clone());
    if !dot_product {
        return y;
    }
    y + dot_pairs(light, transfer)
}

/// `z_L . z_T` of every pair of `light` `[m, D]` and `transfer` `[v, D]` latents, rows
/// as [`dpi_pairs`] orders them.
pub fn dot_pairs(light: Tensor<2>, transfer: Tensor<2>) -> Tensor<2> {
    let ([m, _], [v, _]) = (light.dims(), transfer.dims());
    transfer.matmul(light.transpose()).reshape([v * m, 1])
}

/// A tensor's values, row-major.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> anyhow::Result<Vec<f32>> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("reading a tensor: {e:?}"))
}

/// A batch of rows as a tensor.
pub fn rows_tensor(values: Vec<f32>, cols: usize, device: &Device) -> Tensor<2> {
    let rows = values.len() / cols.max(1);
    Tensor::from_data(TensorData::new(values, [rows, cols]), device)
}

/// Adam (Kingma & Ba) with bias correction, over the parameters of one or more
/// [`Trainable`]s. Its moments live on the host between epochs so a checkpoint
/// holds them and a resumed run continues exactly.
pub struct Adam {
    /// Steps taken.
    pub step: u64,
    m: Vec<Tensor<2>>,
    v: Vec<Tensor<2>>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPSILON: f64 = 1e-8;

impl Adam {
    /// Zero moments shaped like `params`.
    pub fn new(params: &[&Tensor<2>], device: &Device) -> Self {
        let zeros = || params.iter().map(|p| Tensor::<2>::zeros(p.dims(), device)).collect();
        Self { step: 0, m: zeros(), v: zeros() }
    }

    /// Moments restored from their flat host copies (`moments` from a checkpoint).
    pub fn restore(params: &[&Tensor<2>], step: u64, m: &[f32], v: &[f32], device: &Device) -> anyhow::Result<Self> {
        let total: usize = params.iter().map(|p| p.dims().iter().product::<usize>()).sum();
        anyhow::ensure!(m.len() == total && v.len() == total, "optimizer state does not fit the network");
        let split = |flat: &[f32]| {
            let mut at = 0;
            params
                .iter()
                .map(|p| {
                    let dims = p.dims();
                    let n = dims[0] * dims[1];
                    let t = Tensor::<2>::from_data(TensorData::new(flat[at..at + n].to_vec(), dims), device);
                    at += n;
                    t
                })
                .collect()
        };
        Ok(Self { step, m: split(m), v: split(v) })
    }

    /// Both moments, flat, in parameter order.
    pub fn moments(&self) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
        let flat = |ts: &[Tensor<2>]| -> anyhow::Result<Vec<f32>> {
            let mut out = Vec::new();
            for t in ts {
                out.extend(to_vec(t.clone())?);
            }
            Ok(out)
        };
        Ok((flat(&self.m)?, flat(&self.v)?))
    }

    /// One update of `params` (autodiff leaves) from `grads` at learning rate `lr`.
    pub fn update(&mut self, params: &mut [&mut Tensor<2>], grads: &Gradients, lr: f64) {
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - BETA1.powi(t), 1.0 - BETA2.powi(t));
        for ((p, m), v) in params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
            let Some(g) = p.grad(grads) else { continue };
            *m = m.clone().mul_scalar(BETA1) + g.clone().mul_scalar(1.0 - BETA1);
            *v = v.clone().mul_scalar(BETA2) + g.clone().mul(g).mul_scalar(1.0 - BETA2);
            let step = m.clone().div_scalar(c1).div(v.clone().div_scalar(c2).sqrt().add_scalar(EPSILON));
            let updated = (*p).clone().inner() - step.mul_scalar(lr);
            **p = Tensor::from_inner(updated).require_grad();
        }
    }
}
/// Adam's state for one group of networks.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerState {
    /// Steps taken.
    pub step: u64,
    /// First moments, flat in parameter order.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
}

/// Learning rate at `step` of `total`: cosine from `start` to `end`.
pub fn cosine(start: f64, end: f64, step: u64, total: u64) -> f64 {
    let t = step as f64 / total.max(1) as f64;
    end + 0.5 * (start - end) * (1.0 + (std::f64::consts::PI * t).cos())
}

/// The value of a one-element tensor (the loss), NaN if empty.
pub fn scalar(t: Tensor<1>) -> anyhow::Result<f64> {
    Ok(f64::from(to_vec(t)?.first().copied().unwrap_or(f32::NAN)))
}
