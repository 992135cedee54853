//! A light: what a lighting change costs once (each channel's energy and latent, the
//! light half of the DPI network's first layer), encoded from the octahedral
//! environment, and its copy in the GPU's uniform block.

mod first_layer;
mod wavelet;

use core::f32::consts::FRAC_1_PI;

use nbf_format::{LightInput, Matrix, Network};

use self::first_layer::add_dense;
use self::wavelet::WaveletLayer;
use super::{Model, NO_MODEL, Scratch, dot, unsupported};
use crate::error::Error;
use crate::gpu::GpuLight;
use crate::haar;
use crate::kernel::BLOCK3;
use crate::limits::{MAX_ENCODER_WIDTH, MAX_HIDDEN, MAX_LATENT};
use crate::network::activate;
use crate::octahedral::{Octahedral, SolidAngles};

/// Texels of the environment read per step of the encoder's first layer: a wavelet
/// encoder's tile of the largest side (the assert on the scratch pins the two together),
/// which also keeps the dense encoder's rows of weights long.
const TEXEL_CHUNK: usize = 1024;

/// What a lighting change costs once: each channel's energy and latent, and the
/// light half of the DPI network's first layer. Plain data, `Sync`.
#[derive(Debug, Clone)]
pub struct Light {
    pub(super) energy: [f32; 3],
    pub(crate) latent: [[f32; MAX_LATENT]; 3],
    pub(super) first_layer: [[f32; MAX_HIDDEN]; 3],
    pub(super) latent_dim: usize,
    pub(super) width: usize,
    pub(super) model: u32,
}

impl Light {
    /// An empty light, to be filled by [`Model::encode_light_into`] (in place: a
    /// caller with a small stack keeps it on the heap or in a static).
    pub const fn new() -> Self {
        Self {
            energy: [0.0; 3],
            latent: [[0.0; MAX_LATENT]; 3],
            first_layer: [[0.0; MAX_HIDDEN]; 3],
            latent_dim: 0,
            width: 0,
            model: NO_MODEL,
        }
    }

    /// Per-channel energy `E_c = sum_t L_c,t dw_t`.
    pub fn energy(&self) -> [f32; 3] {
        self.energy
    }

    /// The environment latent `z_L` of channel `c` (0, 1, 2).
    pub fn latent(&self, c: usize) -> &[f32] {
        self.latent.get(c).and_then(|l| l.get(..self.latent_dim)).unwrap_or_default()
    }
}

// SAFETY: every field of Light is f32 arrays or integers; all zero is Light::new()
// (NO_MODEL is 0). Lets a caller build one on the heap without a stack copy.
#[allow(unsafe_code)]
unsafe impl bytemuck::Zeroable for Light {}

impl Default for Light {
    fn default() -> Self {
        Self::new()
    }
}

impl<'a> Model<'a> {
    /// The per-lighting-change uniform block of the GPU shader
    /// (`runtime/gpu/shade.wgsl`) for `light`: its energies over pi, latents and the
    /// light half of the first DPI layer, at the offsets [`GpuLight`] documents.
    /// `Error::LightMismatch` when another model encoded `light`.
    ///
    /// # Errors
    ///
    /// [`Error::LightMismatch`] when another model (or another parse of this blob)
    /// encoded `light`.
    pub fn gpu_light(&self, light: &Light) -> Result<GpuLight, Error> {
        let width = self.first_layer_width();
        if light.model == NO_MODEL || light.model != self.id || light.width != width {
            return Err(Error::LightMismatch);
        }
        let mut block: GpuLight = bytemuck::Zeroable::zeroed();
        let fail = || unsupported("a light wider than the GPU block");
        for c in 0..3 {
            block.energy_over_pi[c] = light.energy[c] * FRAC_1_PI;
            let latent = block.latent.get_mut(c * MAX_LATENT..).and_then(|l| l.get_mut(..light.latent_dim));
            latent.ok_or_else(fail)?.copy_from_slice(light.latent(c));
            let first = light.first_layer.get(c).and_then(|f| f.get(..light.width)).ok_or_else(fail)?;
            block
                .first_layer
                .get_mut(c * MAX_HIDDEN..)
                .and_then(|l| l.get_mut(..light.width))
                .ok_or_else(fail)?
                .copy_from_slice(first);
        }
        Ok(block)
    }

    /// Encodes an environment: `env` holds the N x N octahedral texels (index
    /// `j * N + i`, see `octahedral`) as linear RGB radiance. Negative values (left by
    /// lossy HDR compression) count as 0; NaN or infinity is an error, and so is an
    /// environment whose energy overflows f32.
    ///
    /// Keeps a [`Scratch`] (110 KB) and the [`Light`] (15 KB) on the stack; small
    /// stacks call [`Model::encode_light_into`].
    ///
    /// # Errors
    ///
    /// As [`Model::encode_light_into`].
    pub fn encode_light(&self, env: &[[f32; 3]]) -> Result<Light, Error> {
        let mut light = Light::new();
        self.encode_light_into(env, &mut Scratch::new(), &mut light)?;
        Ok(light)
    }

    /// [`Model::encode_light`] into caller-owned memory: runs on a 32 KB stack
    /// (`runtime/tests/runtime_hostile.rs`), no heap.
    /// On error `light` is left empty (no model accepts it).
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `env` is not N x N texels; [`Error::NonFiniteTexel`]
    /// for a NaN or infinite texel; [`Error::Overflow`] when the environment's energy
    /// or the encoder's output does not fit in f32.
    pub fn encode_light_into(&self, env: &[[f32; 3]], scratch: &mut Scratch, light: &mut Light) -> Result<(), Error> {
        light.model = NO_MODEL;
        let map = Octahedral::new(self.resolution());
        let texels = map.texel_count();
        if env.len() != texels {
            return Err(Error::WrongLength { expected: texels, actual: env.len() });
        }
        if let Some(index) = env.iter().position(|t| !t.iter().all(|c| c.is_finite())) {
            return Err(Error::NonFiniteTexel { index });
        }
        let encoder: &Network<'a> = self.blob.light_encoder();
        let fail = || unsupported("scratch too small");
        // Three channels of MAX_ENCODER_WIDTH activations each, in the scratch; after
        // the first, a chunk of the first layer's input (a wavelet encoder's gathered
        // coefficients and a tile's transform after it), after the second, the solid
        // angles' table (up to N = 192), kept from one light to the next.
        let Scratch { a, b, row: weights, kernel, solid_angles_of, .. } = scratch;
        let kernel = *kernel;
        let (current, inputs) = a.split_at_mut_checked(ENCODER_SCRATCH).ok_or_else(fail)?;
        let (inputs, spare) = inputs.split_at_mut_checked(3 * TEXEL_CHUNK).ok_or_else(fail)?;
        let (x0, rest) = inputs.split_at_mut(TEXEL_CHUNK);
        let (x1, x2) = rest.split_at_mut(TEXEL_CHUNK);
        let mut x = [x0, x1, x2];
        let (next, table) = b.split_at_mut_checked(ENCODER_SCRATCH).ok_or_else(fail)?;
        let solid_angles = kept_solid_angles(map, table, solid_angles_of);
        let energy = crate::resample::checked_energy_with(env, &solid_angles)?;
        // x_t = N^2 L_t dw_t / E: the texel's share of the energy, mean 1.
        let scale = energy.map(|e| if e > 0.0 { texels as f64 / e } else { 0.0 });
        let light_input = self.blob.metadata().light_input;
        current.fill(0.0);
        let first = encoder.first().ok_or(unsupported("empty light encoder"))?;
        // Each texel's three inputs at once: one solid angle for the three.
        let input = |t: usize| {
            let dw = solid_angles.get(t);
            core::array::from_fn(|c| {
                light_encoder_input((f64::from(env[t][c].max(0.0)) * dw * scale[c]) as f32, light_input)
            })
        };
        if let Some(support) = self.blob.light_support() {
            let (gathered, tmp) = spare.split_at_mut_checked(3 * TEXEL_CHUNK).ok_or_else(fail)?;
            let first_layer = WaveletLayer { weight: &first.weight, support, kernel };
            first_layer.add(self.resolution() as usize, input, &mut x, gathered, tmp, weights, current)?;
        } else {
            add_dense(kernel, &first.weight, texels, input, &mut x, weights, current)?;
        }
        finish_layer(current, first.weight.rows, first.bias, first.desc.activation);
        let (mut current, mut next) = (current, next);
        for layer in encoder.iter().skip(1) {
            matvec3(&layer.weight, current, next, weights).ok_or(unsupported("encoder weights"))?;
            finish_layer(next, layer.weight.rows, layer.bias, layer.desc.activation);
            core::mem::swap(&mut current, &mut next);
        }
        // D values, or D + H + 1 for a feature head.
        let d = self.blob.light_latent_dim();
        for c in 0..3 {
            let channel = current.get(c * MAX_ENCODER_WIDTH..c * MAX_ENCODER_WIDTH + d).ok_or_else(fail)?;
            light.latent[c].get_mut(..d).ok_or_else(fail)?.copy_from_slice(channel);
        }
        let width = self.first_layer_width();
        self.light_half_of_first_layer(weights, light, d, width)?;
        let values =
            light.latent.iter().flat_map(|l| &l[..d]).chain(light.first_layer.iter().flat_map(|l| &l[..width]));
        if values.into_iter().any(|v| !v.is_finite()) {
            return Err(Error::Overflow { what: "the light encoder's output (its weights are too large)" });
        }
        light.energy = energy.map(|e| e as f32);
        light.latent_dim = d;
        light.width = width;
        light.model = self.id;
        Ok(())
    }

    /// The light half of the first DPI layer, with its bias: `W[:, :D] z_L + b` for
    /// each of its `width` outputs, per channel, from `light.latent`.
    fn light_half_of_first_layer(
        &self,
        weights: &mut [f32],
        light: &mut Light,
        d: usize,
        width: usize,
    ) -> Result<(), Error> {
        let Some(dpi0) = self.blob.dpi().first().filter(|_| width > 0) else { return Ok(()) };
        let w = weights.get_mut(..d).ok_or(unsupported("scratch too small"))?;
        for o in 0..width {
            dpi0.weight.row_segment_into(o, 0, w).ok_or(unsupported("dpi weights"))?;
            let b = dpi0.bias.get(o).copied().unwrap_or(0.0);
            for c in 0..3 {
                light.first_layer[c][o] = dot(w, &light.latent[c][..d]) + b;
            }
        }
        Ok(())
    }
}

/// The solid angles' table of `map` in `table`, made only when `made_for` (the
/// scratch's record of it) names another resolution: exact, it costs a third of a
/// wavelet encode at N = 128, and a light update per frame needs it once.
fn kept_solid_angles<'t>(map: Octahedral, table: &'t mut [f32], made_for: &mut u32) -> SolidAngles<'t> {
    if *made_for == map.n() {
        return SolidAngles::from_table(map, table);
    }
    let solid_angles = SolidAngles::new(map, table);
    *made_for = if solid_angles.has_table() { map.n() } else { 0 };
    solid_angles
}

/// What the light encoder reads at a texel whose share of the channel's energy,
/// scaled by the texel count, is `share` (`N^2 L_t dw_t / E`, mean 1 over the map).
/// The trainer makes its training inputs with this same function.
#[inline]
pub fn light_encoder_input(share: f32, input: LightInput) -> f32 {
    match input {
        LightInput::Linear => share,
        LightInput::Log1p => libm::log1pf(share),
    }
}

/// Floats of the light encoder's activations: three channels of `MAX_ENCODER_WIDTH`.
const ENCODER_SCRATCH: usize = 3 * MAX_ENCODER_WIDTH;
const _: () = assert!(
    ENCODER_SCRATCH + 3 * TEXEL_CHUNK <= MAX_HIDDEN * BLOCK3
        && MAX_ENCODER_WIDTH <= MAX_LATENT
        && TEXEL_CHUNK <= MAX_LATENT
        && TEXEL_CHUNK == haar::MAX_TILE_SIDE * haar::MAX_TILE_SIDE
        // A wavelet encoder's gathered coefficients and a tile's transform, after the input.
        && ENCODER_SCRATCH + 7 * TEXEL_CHUNK <= MAX_HIDDEN * BLOCK3
);

/// `out[c][o] = W[o] . input[c]` for the three channels (each `MAX_ENCODER_WIDTH` long).
fn matvec3(m: &Matrix<'_>, input: &[f32], out: &mut [f32], weights: &mut [f32]) -> Option<()> {
    let k = m.cols;
    for o in 0..m.rows {
        m.row_into(o, weights.get_mut(..k)?)?;
        for c in 0..3 {
            let at = c * MAX_ENCODER_WIDTH;
            *out.get_mut(at + o)? = dot(weights.get(..k)?, input.get(at..at + k)?);
        }
    }
    Some(())
}

fn finish_layer(values: &mut [f32], rows: usize, bias: &[f32], activation: nbf_format::Activation) {
    for channel in values.chunks_exact_mut(MAX_ENCODER_WIDTH) {
        for (x, &b) in channel.iter_mut().zip(bias).take(rows) {
            *x = activate(activation, *x + b);
        }
    }
}
