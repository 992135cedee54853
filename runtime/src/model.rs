//! The API engines call: parse a blob once, encode a light per lighting change, shade
//! vertex ranges (from any number of threads) with caller-owned buffers.

use core::f32::consts::FRAC_1_PI;

use nbf_format::{Blob, Latents, LightInput, Matrix, ModelKind, Network};

use crate::error::Error;
use crate::gpu::GpuLight;
use crate::kernel::{BLOCK, BLOCK3, Kernel};
use crate::network::{PANEL_ROWS, activate, dense, dense_chain};
use crate::octahedral::Octahedral;

/// The widest DPI layer this runtime evaluates (fixed-capacity scratch).
pub const MAX_HIDDEN: usize = 256;
/// The largest latent size D of a model without DPI layers (`y = z_L . z_T`).
pub const MAX_LATENT: usize = 1024;
/// The largest latent size D of a model with a DPI network.
pub const MAX_DPI_LATENT: usize = 256;
/// The widest hidden layer of the light encoder.
pub const MAX_ENCODER_WIDTH: usize = 1024;
/// Texels of the environment read per step of the encoder's first layer.
const TEXEL_CHUNK: usize = 64;

/// A validated model, borrowing its tensors from the blob's bytes.
#[derive(Debug, Clone)]
pub struct Model<'a> {
    blob: Blob<'a>,
    id: u32,
}

/// What a lighting change costs once: each channel's energy and latent, and the
/// light half of the DPI network's first layer. Plain data, `Sync`.
#[derive(Debug, Clone)]
pub struct Light {
    energy: [f32; 3],
    pub(crate) latent: [[f32; MAX_LATENT]; 3],
    first_layer: [[f32; MAX_HIDDEN]; 3],
    latent_dim: usize,
    width: usize,
    model: u32,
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

// SAFETY: f32 arrays and a Kernel, which is repr(u8) with Portable = 0: all zero is a
// valid Scratch that runs the portable kernel (`use_kernel` picks another).
#[allow(unsafe_code)]
unsafe impl bytemuck::Zeroable for Scratch {}

impl Default for Light {
    fn default() -> Self {
        Self::new()
    }
}

/// The model id of a light no model encoded.
const NO_MODEL: u32 = 0;

/// A new id for every parsed model, so that a light is bound to the parse that
/// encoded it (not merely to blob bytes with the same checksum).
#[cfg(target_has_atomic = "32")]
fn model_id(_checksum: u32) -> u32 {
    use core::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(1);
    // 0 is NO_MODEL; after 2^32 parses ids repeat, which only weakens the check.
    loop {
        let id = NEXT.fetch_add(1, Ordering::Relaxed);
        if id != NO_MODEL {
            return id;
        }
    }
}

/// Targets without 32-bit atomics bind lights to the blob's checksum instead.
#[cfg(not(target_has_atomic = "32"))]
fn model_id(checksum: u32) -> u32 {
    checksum.max(1) // 0 is NO_MODEL
}

/// Working memory of `encode_light_into` and `shade_with`: activations of one block
/// of vertices (or of the light encoder) and a weight panel. About 110 KB: engines
/// with small stacks keep it on the heap or in a static, one per thread.
/// [`Model::shade`] and [`Model::encode_light`] make their own on the stack.
#[derive(Clone)]
pub struct Scratch {
    kernel: Kernel,
    a: [f32; MAX_HIDDEN * BLOCK3],
    b: [f32; MAX_HIDDEN * BLOCK3],
    panel: [f32; PANEL_ROWS * MAX_HIDDEN],
    row: [f32; MAX_LATENT],
}

impl Scratch {
    /// Scratch that runs the fastest kernel this CPU supports.
    pub fn new() -> Self {
        Self::for_kernel(Kernel::best())
    }

    /// Scratch that runs `kernel`, if this CPU supports it.
    pub fn with_kernel(kernel: Kernel) -> Result<Self, Error> {
        if kernel.is_available() { Ok(Self::for_kernel(kernel)) } else { Err(Error::KernelUnavailable) }
    }

    /// Bytes of one scratch, for callers that size their own memory.
    pub const SIZE: usize = core::mem::size_of::<Self>();

    #[inline]
    fn for_kernel(kernel: Kernel) -> Self {
        Self {
            kernel,
            a: [0.0; MAX_HIDDEN * BLOCK3],
            b: [0.0; MAX_HIDDEN * BLOCK3],
            panel: [0.0; PANEL_ROWS * MAX_HIDDEN],
            row: [0.0; MAX_LATENT],
        }
    }

    /// Runs `kernel` from now on, if this CPU supports it (for a scratch made by
    /// `bytemuck::Zeroable`, which runs the portable kernel).
    pub fn use_kernel(&mut self, kernel: Kernel) -> Result<(), Error> {
        if !kernel.is_available() {
            return Err(Error::KernelUnavailable);
        }
        self.kernel = kernel;
        Ok(())
    }

    /// The kernel it runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Scratch").field("kernel", &self.kernel).finish_non_exhaustive()
    }
}

fn unsupported(what: &'static str) -> Error {
    Error::Unsupported { what }
}

impl<'a> Model<'a> {
    /// Validates the blob (see `nbf_format::Blob::parse`) and this runtime's limits.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, Error> {
        let blob = Blob::parse(bytes)?;
        let m = blob.metadata();
        if m.latent_dim as usize > MAX_LATENT {
            return Err(unsupported("latent_dim above 1024"));
        }
        if !m.dpi.is_empty() && m.latent_dim as usize > MAX_DPI_LATENT {
            return Err(unsupported("latent_dim above 256 with a DPI network"));
        }
        if m.dpi.iter().any(|l| l.outputs as usize > MAX_HIDDEN) {
            return Err(unsupported("a DPI layer wider than 256"));
        }
        if m.light_encoder.iter().any(|l| l.outputs as usize > MAX_ENCODER_WIDTH) {
            return Err(unsupported("a light encoder layer wider than 1024"));
        }
        if blob.light_latent_dim() > MAX_LATENT {
            return Err(unsupported("a light latent of more than 1024 values"));
        }
        let id = model_id(blob.container().header().checksum);
        Ok(Self { blob, id })
    }

    /// The validated blob underneath.
    pub fn blob(&self) -> &Blob<'a> {
        &self.blob
    }

    /// Vertices the model shades.
    pub fn vertex_count(&self) -> u32 {
        self.blob.metadata().vertex_count
    }

    /// Side N of the octahedral environment map `encode_light` takes.
    pub fn resolution(&self) -> u32 {
        self.blob.metadata().resolution
    }

    /// Latent size D.
    pub fn latent_dim(&self) -> usize {
        self.blob.metadata().latent_dim as usize
    }

    /// Separate or shared representation networks.
    pub fn kind(&self) -> ModelKind {
        self.blob.metadata().model_kind
    }

    /// Whether `y = MLP([z_L; z_T]) + z_L . z_T` (format 1.1) rather than the MLP alone.
    pub fn dot_product_head(&self) -> bool {
        self.blob.dpi_adds_dot_product()
    }

    /// Whether the DPI network is a feature head (format 1.3): `y = z_L[..D] . z_T +
    /// z_L[D..D + H] . f(z_T) + z_L[D + H]`, the network `f` evaluated once per vertex
    /// for the three channels.
    pub fn feature_head(&self) -> bool {
        self.blob.dpi_is_feature_head()
    }

    /// Width of the light half of the first DPI layer that a [`Light`] holds: 0 without
    /// DPI layers and for a feature head, whose network never sees the light.
    fn first_layer_width(&self) -> usize {
        if self.feature_head() { 0 } else { self.blob.dpi().first().map_or(0, |l| l.weight.rows) }
    }

    /// Whether `y = z_L . z_T` alone (format 1.2, no DPI layers): shading is a dot
    /// product per vertex and channel, with nothing else to evaluate.
    pub fn dot_product_only(&self) -> bool {
        self.blob.dpi().is_empty()
    }

    /// The per-lighting-change uniform block of the GPU shader
    /// (`runtime/gpu/shade.wgsl`) for `light`: its energies over pi, latents and the
    /// light half of the first DPI layer, at the offsets [`GpuLight`] documents.
    /// `Error::LightMismatch` when another model encoded `light`.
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

    fn first_dpi_layer(&self) -> Result<&nbf_format::DenseLayer<'a>, Error> {
        self.blob.dpi().first().ok_or(unsupported("empty DPI network"))
    }

    /// Encodes an environment: `env` holds the N x N octahedral texels (index
    /// `j * N + i`, see `octahedral`) as linear RGB radiance. Negative values (left by
    /// lossy HDR compression) count as 0; NaN or infinity is an error, and so is an
    /// environment whose energy overflows f32.
    ///
    /// Keeps a [`Scratch`] (110 KB) and the [`Light`] (15 KB) on the stack; small
    /// stacks call [`Model::encode_light_into`].
    pub fn encode_light(&self, env: &[[f32; 3]]) -> Result<Light, Error> {
        let mut light = Light::new();
        self.encode_light_into(env, &mut Scratch::new(), &mut light)?;
        Ok(light)
    }

    /// [`Model::encode_light`] into caller-owned memory: runs on a 32 KB stack
    /// (`tests/runtime_hostile.rs`), no heap.
    /// On error `light` is left empty (no model accepts it).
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
        let n = map.n();
        let solid_angle = |t: usize| map.solid_angle(t as u32 % n, t as u32 / n);
        let energy = crate::resample::checked_energy(env, n)?;
        // x_t = N^2 L_t dw_t / E: the texel's share of the energy, mean 1.
        let scale = energy.map(|e| if e > 0.0 { texels as f64 / e } else { 0.0 });
        let light_input = self.blob.metadata().light_input;

        let encoder: &Network<'a> = self.blob.light_encoder();
        let fail = || unsupported("scratch too small");
        // Three channels of MAX_ENCODER_WIDTH activations each, in the scratch.
        let Scratch { a, b, row: weights, kernel, .. } = scratch;
        let kernel = *kernel;
        let (current, next) =
            (a.get_mut(..ENCODER_SCRATCH).ok_or_else(fail)?, b.get_mut(..ENCODER_SCRATCH).ok_or_else(fail)?);
        current.fill(0.0);
        let first = encoder.first().ok_or(unsupported("empty light encoder"))?;
        // First layer: the input is N^2 texels, made chunk by chunk, never stored whole.
        let mut x = [[0.0f32; TEXEL_CHUNK]; 3];
        for start in (0..texels).step_by(TEXEL_CHUNK) {
            let len = TEXEL_CHUNK.min(texels - start);
            for (offset, texel) in env[start..start + len].iter().enumerate() {
                let w = solid_angle(start + offset);
                for c in 0..3 {
                    let share = (f64::from(texel[c].max(0.0)) * w * scale[c]) as f32;
                    x[c][offset] = light_encoder_input(share, light_input);
                }
            }
            for o in 0..first.weight.rows {
                let w = &mut weights[..len];
                row_segment_into(kernel, &first.weight, o, start, w).ok_or(unsupported("encoder weights"))?;
                for c in 0..3 {
                    current[c * MAX_ENCODER_WIDTH + o] += dot(w, &x[c][..len]);
                }
            }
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
        // The light half of the first DPI layer, with its bias: W[:, :D] z_L + b.
        let width = self.first_layer_width();
        if let Some(dpi0) = self.blob.dpi().first().filter(|_| width > 0) {
            for o in 0..width {
                let w = &mut weights[..d];
                dpi0.weight.row_segment_into(o, 0, w).ok_or(unsupported("dpi weights"))?;
                let b = dpi0.bias.get(o).copied().unwrap_or(0.0);
                for c in 0..3 {
                    light.first_layer[c][o] = dot(w, &light.latent[c][..d]) + b;
                }
            }
        }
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

    /// Radiance `B_c = albedo_c / pi * E_c * y_c` of vertices `first_vertex ..
    /// first_vertex + out.len()`, linear RGB, in the units of the environment's
    /// radiance. `albedo` is finite and non-negative; a result that would overflow
    /// f32 is an error, never NaN or infinity in `out`.
    ///
    /// A model without DPI layers (nbf's recipe) runs on a 32 KB stack here; one with
    /// a DPI network keeps a [`Scratch`] (110 KB) on the stack: small stacks call
    /// [`Model::shade_with`].
    pub fn shade(&self, light: &Light, first_vertex: u32, albedo: [f32; 3], out: &mut [[f32; 3]]) -> Result<(), Error> {
        if self.dot_product_only() {
            let radiance_scale = self.check_shade(light, first_vertex, albedo, out.len())?;
            let row = &mut [0.0; MAX_LATENT];
            return shade_dot_product(self.blob.latents(), light, first_vertex as usize, radiance_scale, row, out);
        }
        self.shade_with(&mut Scratch::new(), light, first_vertex, albedo, out)
    }

    /// Checks a shading call's arguments; returns each channel's `albedo / pi * E`.
    fn check_shade(&self, light: &Light, first_vertex: u32, albedo: [f32; 3], count: usize) -> Result<[f32; 3], Error> {
        self.check_light(light)?;
        self.check_shade_range(light.energy, first_vertex, albedo, count)
    }

    /// A light encoded by this parse of the model, for its first layer.
    pub(crate) fn check_light(&self, light: &Light) -> Result<(), Error> {
        if light.model == NO_MODEL || light.model != self.id || light.width != self.first_layer_width() {
            return Err(Error::LightMismatch);
        }
        Ok(())
    }

    /// Checks the vertex range and albedo of a shading call under a light of
    /// `energy`; returns each channel's `albedo / pi * E`.
    pub(crate) fn check_shade_range(
        &self,
        energy: [f32; 3],
        first_vertex: u32,
        albedo: [f32; 3],
        count: usize,
    ) -> Result<[f32; 3], Error> {
        let vertex_count = self.vertex_count();
        let range_error = Error::VertexRange { first: first_vertex, count, vertex_count };
        let end = (first_vertex as usize).checked_add(count).ok_or(range_error)?;
        if end > vertex_count as usize {
            return Err(range_error);
        }
        if !albedo.iter().all(|a| a.is_finite() && *a >= 0.0) {
            return Err(Error::OutOfRange { what: "albedo: each channel finite and at least 0" });
        }
        let radiance_scale = radiance_scale(albedo, energy);
        if !radiance_scale.iter().all(|s| s.is_finite()) {
            return Err(Error::Overflow { what: "albedo / pi x the light's energy" });
        }
        Ok(radiance_scale)
    }

    /// This parse's id, to which its lights are bound.
    pub(crate) fn id(&self) -> u32 {
        self.id
    }

    /// [`Model::shade`] with caller-provided scratch (and the kernel it selects):
    /// runs on a 32 KB stack, no heap.
    pub fn shade_with(
        &self,
        scratch: &mut Scratch,
        light: &Light,
        first_vertex: u32,
        albedo: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        let radiance_scale = self.check_shade(light, first_vertex, albedo, out.len())?;
        if self.dot_product_only() {
            let latents = self.blob.latents();
            shade_dot_product(latents, light, first_vertex as usize, radiance_scale, &mut scratch.row, out)
        } else if self.feature_head() {
            self.shade_features(scratch, light, first_vertex, radiance_scale, out)
        } else {
            self.shade_dpi(scratch, light, first_vertex, radiance_scale, out)
        }
    }

    /// The feature head (1.3): per block of vertices, `z_T` through the network once
    /// (shared by the three channels), then each channel's weights of `z_T`, of the
    /// features and its constant.
    fn shade_features(
        &self,
        scratch: &mut Scratch,
        light: &Light,
        first_vertex: u32,
        radiance_scale: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        let d = self.latent_dim();
        let latents = self.blob.latents();
        let layers = self.blob.dpi();
        let features = layers.last().map_or(0, |l| l.weight.rows);
        let Scratch { kernel, a, b, panel, row } = scratch;
        let fail = || unsupported("scratch too small");
        let channel = |c: usize| light.latent(c).get(..d + features + 1).ok_or_else(fail);
        let weights = [channel(0)?, channel(1)?, channel(2)?];
        for (block, out_block) in out.chunks_mut(BLOCK).enumerate() {
            let first = first_vertex as usize + block * BLOCK;
            // z_T of the block, k-major: a[k * BLOCK + v]; y starts at z_L[..D] . z_T plus
            // the constant.
            a.get_mut(..d * BLOCK).ok_or_else(fail)?.fill(0.0);
            let mut y = [[0.0f32; BLOCK]; 3];
            for v in 0..out_block.len() {
                latents.row_into(first + v, &mut row[..d]).ok_or_else(fail)?;
                for (k, &z) in row[..d].iter().enumerate() {
                    a[k * BLOCK + v] = z;
                }
                for (yc, w) in y.iter_mut().zip(weights) {
                    yc[v] = dot(&w[..d], &row[..d]) + w[d + features];
                }
            }
            let current =
                dense_chain::<BLOCK>(*kernel, layers.iter(), &mut a[..], &mut b[..], panel).ok_or_else(fail)?;
            // Features k-major: current[j * BLOCK + v].
            for (yc, w) in y.iter_mut().zip(weights) {
                for (j, &wj) in w[d..d + features].iter().enumerate() {
                    let f = current.get(j * BLOCK..(j + 1) * BLOCK).ok_or_else(fail)?;
                    for (o, &x) in yc.iter_mut().zip(f) {
                        *o += wj * x;
                    }
                }
            }
            for (v, radiance) in out_block.iter_mut().enumerate() {
                *radiance = core::array::from_fn(|c| radiance_scale[c] * y[c][v]);
            }
        }
        check_radiance(out)
    }

    fn shade_dpi(
        &self,
        scratch: &mut Scratch,
        light: &Light,
        first_vertex: u32,
        radiance_scale: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        let d = self.latent_dim();
        let latents = self.blob.latents();
        let dpi0 = self.first_dpi_layer()?;
        let Scratch { kernel, a, b, panel, row } = scratch;
        let fail = || unsupported("scratch too small");
        let dot_product = self.blob.dpi_adds_dot_product();
        for (block, out_block) in out.chunks_mut(BLOCK).enumerate() {
            let first = first_vertex as usize + block * BLOCK;
            // z_T of the block, k-major: a[k * BLOCK + v]; and z_L . z_T if the head has it.
            a[..d * BLOCK].fill(0.0);
            let mut dots = [[0.0f32; BLOCK]; 3];
            for v in 0..out_block.len() {
                latents.row_into(first + v, &mut row[..d]).ok_or_else(fail)?;
                for (k, &z) in row[..d].iter().enumerate() {
                    a[k * BLOCK + v] = z;
                }
                if dot_product {
                    for c in 0..3 {
                        dots[c][v] = dot(light.latent(c), &row[..d]);
                    }
                }
            }
            // The transfer half of the first layer, shared by the three channels.
            let width = light.width;
            dense::<BLOCK>(*kernel, &dpi0.weight, d, d, None, nbf_format::Activation::Identity, a, b, panel)
                .ok_or_else(fail)?;
            let activation = dpi0.desc.activation;
            for h in 0..width {
                for c in 0..3 {
                    let light_term = light.first_layer[c][h];
                    let dst = &mut a[h * BLOCK3 + c * BLOCK..h * BLOCK3 + (c + 1) * BLOCK];
                    for (o, &t) in dst.iter_mut().zip(&b[h * BLOCK..(h + 1) * BLOCK]) {
                        *o = activate(activation, light_term + t);
                    }
                }
            }
            let hidden = self.blob.dpi().iter().skip(1);
            let current = dense_chain::<BLOCK3>(*kernel, hidden, &mut a[..], &mut b[..], panel).ok_or_else(fail)?;
            // One output row: y of channel c, vertex v at c * BLOCK + v.
            for (v, radiance) in out_block.iter_mut().enumerate() {
                *radiance = core::array::from_fn(|c| radiance_scale[c] * (current[c * BLOCK + v] + dots[c][v]));
            }
        }
        check_radiance(out)
    }
}

/// Each channel's `albedo_c / pi * E_c`, the factor of `y_c` in the radiance
/// `B_c = albedo_c / pi * E_c * y_c`: the formula's one home (the trainer's float
/// model and its baselines call it; `truth` evaluates it in f64 as the reference).
pub fn radiance_scale(albedo: [f32; 3], energy: [f32; 3]) -> [f32; 3] {
    core::array::from_fn(|c| albedo[c] * FRAC_1_PI * energy[c])
}

/// NaN or infinity in a result is an error: the format does not bound the network's
/// hidden values, so the output is checked instead (the activations keep NaN).
pub(crate) fn check_radiance(out: &[[f32; 3]]) -> Result<(), Error> {
    if out.iter().all(|r| r.iter().all(|c| c.is_finite())) {
        Ok(())
    } else {
        Err(Error::Overflow { what: "a vertex's radiance (the model's weights or latents are too large)" })
    }
}

/// `y = z_L . z_T` for every vertex of `out` (format 1.2 blobs without DPI layers):
/// coded latents are decoded and summed in one pass, without a row buffer.
fn shade_dot_product(
    latents: &Latents<'_>,
    light: &Light,
    first_vertex: usize,
    radiance_scale: [f32; 3],
    row: &mut [f32; MAX_LATENT],
    out: &mut [[f32; 3]],
) -> Result<(), Error> {
    let d = light.latent_dim;
    let fail = || unsupported("latents");
    let [l0, l1, l2] = &light.latent;
    for (v, radiance) in out.iter_mut().enumerate() {
        let mut y = [0.0f32; 3];
        match latents {
            Latents::Coded { codes, .. } => {
                // The row's block only: the other blocks of z_T are 0.
                let block = codes.block;
                let values = row.get_mut(..block).ok_or_else(fail)?;
                let c = codes.decode_block_into(first_vertex + v, values).ok_or_else(fail)?;
                let at = c * block..(c + 1) * block;
                for (yc, l) in y.iter_mut().zip([l0, l1, l2]) {
                    *yc = dot(l.get(at.clone()).ok_or_else(fail)?, values);
                }
            }
            Latents::Matrix(_) => {
                latents.row_into(first_vertex + v, &mut row[..d]).ok_or_else(fail)?;
                for c in 0..3 {
                    y[c] = dot(light.latent(c), &row[..d]);
                }
            }
        }
        *radiance = core::array::from_fn(|c| radiance_scale[c] * y[c]);
    }
    check_radiance(out)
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

/// `Matrix::row_segment_into`, f16 rows converted by the kernel's F16C where it
/// has it: the light encoder's first layer reads N^2 x D weights per light.
fn row_segment_into(kernel: Kernel, matrix: &Matrix<'_>, row: usize, start: usize, out: &mut [f32]) -> Option<()> {
    if let nbf_format::MatrixData::F16(values) = matrix.data {
        let end = start.checked_add(out.len()).filter(|&end| end <= matrix.cols && row < matrix.rows)?;
        let base = row.checked_mul(matrix.cols)?;
        crate::kernel::f16_to_f32(kernel, values.get(base.checked_add(start)?..base.checked_add(end)?)?, out);
        return Some(());
    }
    matrix.row_segment_into(row, start, out)
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums: vectorizes, and is the same on every machine.
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// Floats of the light encoder's activations: three channels of `MAX_ENCODER_WIDTH`.
const ENCODER_SCRATCH: usize = 3 * MAX_ENCODER_WIDTH;
const _: () = assert!(ENCODER_SCRATCH <= MAX_HIDDEN * BLOCK3 && MAX_ENCODER_WIDTH <= MAX_LATENT);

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
