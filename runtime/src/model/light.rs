//! A light: what a lighting change costs once (each channel's energy and latent, the
//! light half of the DPI network's first layer), encoded from the octahedral
//! environment, and its copy in the GPU's uniform block.

use core::f32::consts::FRAC_1_PI;

use nbf_format::{LightInput, MAX_SUPPORT_BLOCKS, Matrix, Network, WaveletSupport};

use super::{Model, NO_MODEL, Scratch, dot, unsupported};
use crate::error::Error;
use crate::gpu::GpuLight;
use crate::haar;
use crate::kernel::{BLOCK3, Kernel, dot3_f16_rows};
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

/// A wavelet light encoder's first layer (format 1.4): the light's tiled Haar
/// coefficients at each block's support, times that block's rows of the weight.
struct WaveletLayer<'w, 'a> {
    weight: &'w Matrix<'a>,
    support: &'w WaveletSupport<'a>,
    kernel: Kernel,
}

impl WaveletLayer<'_, '_> {
    /// Adds the layer's output for the `n x n` map whose encoder inputs at texel `t`
    /// (one per channel) are `input(t)` to `out` (three channels of `MAX_ENCODER_WIDTH`),
    /// one tile at a time: `tile` holds a tile of each channel, `gathered` its
    /// coefficients that a block reads, `tmp` one more tile.
    #[allow(clippy::too_many_arguments)]
    fn add(
        &self,
        n: usize,
        input: impl Fn(usize) -> [f32; 3],
        tile: &mut [&mut [f32]; 3],
        gathered: &mut [f32],
        tmp: &mut [f32],
        row: &mut [f32],
        out: &mut [f32],
    ) -> Result<(), Error> {
        let fail = || unsupported("scratch too small");
        let side = haar::tile_side(n);
        let per_tile = side * side;
        let per_row = n / side;
        let blocks = self.support.blocks;
        let rows_per_block = self.weight.rows / blocks;
        let (g0, rest) = gathered.get_mut(..3 * per_tile).ok_or_else(fail)?.split_at_mut(per_tile);
        let (g1, g2) = rest.split_at_mut(per_tile);
        // Where each block's next coefficient is: supports increase, tiles come in order.
        let mut cursor = [0usize; MAX_SUPPORT_BLOCKS];
        for t in 0..per_row * per_row {
            let (ty, tx) = (t / per_row, t % per_row);
            for r in 0..side {
                let texel = (ty * side + r) * n + tx * side;
                for i in 0..side {
                    for (c, v) in input(texel + i).into_iter().enumerate() {
                        *tile[c].get_mut(r * side + i).ok_or_else(fail)? = v;
                    }
                }
            }
            for x in tile.iter_mut() {
                haar::forward_tile(x.get_mut(..per_tile).ok_or_else(fail)?, side, tmp);
            }
            let (base, end) = (t * per_tile, (t + 1) * per_tile);
            for b in 0..blocks {
                let indices = self.support.block(b);
                let start = *cursor.get(b).ok_or_else(fail)?;
                let count =
                    indices.get(start..).unwrap_or_default().iter().take_while(|&&i| usize::from(i) < end).count();
                cursor[b] = start + count;
                for (k, &i) in indices.get(start..start + count).unwrap_or_default().iter().enumerate() {
                    let at = usize::from(i) - base;
                    g0[k] = tile[0][at];
                    g1[k] = tile[1][at];
                    g2[k] = tile[2][at];
                }
                if count > 0 {
                    let rows = b * rows_per_block..(b + 1) * rows_per_block;
                    add_chunk(
                        self.kernel,
                        self.weight,
                        rows,
                        start,
                        [&g0[..count], &g1[..count], &g2[..count]],
                        row,
                        out,
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// Adds a dense first layer's output for the `texels` inputs `input(t)` (one per
/// channel) to `out`: made chunk by chunk into `x`, never stored whole.
fn add_dense(
    kernel: Kernel,
    weight: &Matrix<'_>,
    texels: usize,
    input: impl Fn(usize) -> [f32; 3],
    x: &mut [&mut [f32]; 3],
    row: &mut [f32],
    out: &mut [f32],
) -> Result<(), Error> {
    for start in (0..texels).step_by(TEXEL_CHUNK) {
        let len = TEXEL_CHUNK.min(texels - start);
        for offset in 0..len {
            for (c, v) in input(start + offset).into_iter().enumerate() {
                *x[c].get_mut(offset).ok_or(unsupported("scratch too small"))? = v;
            }
        }
        let chunk = [&x[0][..len], &x[1][..len], &x[2][..len]];
        add_chunk(kernel, weight, 0..weight.rows, start, chunk, row, out)?;
    }
    Ok(())
}

/// Adds columns `start..` of rows `rows` of `weight` times `chunk` (one slice per
/// channel, of equal length) to `out` (three channels of `MAX_ENCODER_WIDTH`): a chunk
/// of texels, or of a block's wavelet coefficients, of the light encoder's first
/// layer. `row` holds a row segment where the kernel has no fused path for the weights.
fn add_chunk(
    kernel: Kernel,
    weight: &Matrix<'_>,
    rows: core::ops::Range<usize>,
    start: usize,
    chunk: [&[f32]; 3],
    row: &mut [f32],
    out: &mut [f32],
) -> Result<(), Error> {
    let len = chunk[0].len();
    let mut add = |o: usize, y: [f32; 3]| -> Result<(), Error> {
        for (c, y) in y.into_iter().enumerate() {
            *out.get_mut(c * MAX_ENCODER_WIDTH + o).ok_or(unsupported("encoder width"))? += y;
        }
        Ok(())
    };
    // Four rows per pass where the kernel fuses f16 weights: each input read once for
    // four rows (at N = 128 the dense encode 1.8x and the wavelet one 1.4x faster
    // than one row at a time).
    let mut o = rows.start;
    while o + 4 <= rows.end {
        let segments = [0, 1, 2, 3].map(|r| f16_row_segment(weight, o + r, start, len));
        let [Some(w0), Some(w1), Some(w2), Some(w3)] = segments else { break };
        let Some(y) = dot3_f16_rows(kernel, [w0, w1, w2, w3], chunk) else { break };
        for (r, y) in y.into_iter().enumerate() {
            add(o + r, y)?;
        }
        o += 4;
    }
    for o in o..rows.end {
        let fused = f16_row_segment(weight, o, start, len).and_then(|w| dot3_f16_rows(kernel, [w], chunk));
        let y = match fused {
            Some([y]) => y,
            None => {
                let w = row.get_mut(..len).ok_or(unsupported("scratch too small"))?;
                row_segment_into(kernel, weight, o, start, w).ok_or(unsupported("encoder weights"))?;
                chunk.map(|x| dot(w, x))
            }
        };
        add(o, y)?;
    }
    Ok(())
}

/// `Matrix::row_segment_into`, f16 rows converted by the kernel's F16C where it
/// has it: the light encoder's first layer reads N^2 x D weights per light.
fn row_segment_into(kernel: Kernel, matrix: &Matrix<'_>, row: usize, start: usize, out: &mut [f32]) -> Option<()> {
    if let Some(values) = f16_row_segment(matrix, row, start, out.len()) {
        crate::kernel::f16_to_f32(kernel, values, out);
        return Some(());
    }
    matrix.row_segment_into(row, start, out)
}

/// Values `start..start + len` of row `row` of an f16 matrix; `None` for another
/// storage or a range outside it.
fn f16_row_segment<'m>(matrix: &Matrix<'m>, row: usize, start: usize, len: usize) -> Option<&'m [half::f16]> {
    let nbf_format::MatrixData::F16(values) = matrix.data else { return None };
    let end = start.checked_add(len).filter(|&end| end <= matrix.cols && row < matrix.rows)?;
    let base = row.checked_mul(matrix.cols)?;
    values.get(base.checked_add(start)?..base.checked_add(end)?)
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
