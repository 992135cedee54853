//! Shading: every vertex's radiance under a light, from its stored latents, through
//! the DPI network when the blob has one.

use core::f32::consts::FRAC_1_PI;

use nbf_format::{DpiHead, Latents};

use super::{Light, Model, NO_MODEL, Scratch, dot, unsupported};
use crate::error::Error;
use crate::kernel::{BLOCK, BLOCK3};
use crate::limits::MAX_LATENT;
use crate::network::{activate, dense, dense_chain};

impl Model<'_> {
    /// Radiance `B_c = albedo_c / pi * E_c * y_c` of vertices `first_vertex ..
    /// first_vertex + out.len()`, linear RGB, in the units of the environment's
    /// radiance. `albedo` is finite and non-negative; a result that would overflow
    /// f32 is an error, never NaN or infinity in `out`.
    ///
    /// A model without DPI layers (nbf's recipe) runs on a 32 KB stack here; one with
    /// a DPI network keeps a [`Scratch`] (110 KB) on the stack: small stacks call
    /// [`Model::shade_with`].
    ///
    /// # Errors
    ///
    /// [`Error::LightMismatch`] when another model encoded `light`;
    /// [`Error::VertexRange`] when the range runs past the model's vertices;
    /// [`Error::OutOfRange`] for a negative or non-finite albedo; [`Error::Overflow`]
    /// when the radiance would not fit in f32.
    pub fn shade(&self, light: &Light, first_vertex: u32, albedo: [f32; 3], out: &mut [[f32; 3]]) -> Result<(), Error> {
        match self.head() {
            DpiHead::DotProduct => {
                let radiance_scale = self.check_shade(light, first_vertex, albedo, out.len())?;
                let row = &mut [0.0; MAX_LATENT];
                shade_dot_product(self.blob.latents(), light, first_vertex as usize, radiance_scale, row, out)
            }
            DpiHead::Network(()) | DpiHead::NetworkPlusDotProduct(()) | DpiHead::FeatureHead(()) => {
                self.shade_with(&mut Scratch::new(), light, first_vertex, albedo, out)
            }
        }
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
    ///
    /// # Errors
    ///
    /// As [`Model::shade`].
    pub fn shade_with(
        &self,
        scratch: &mut Scratch,
        light: &Light,
        first_vertex: u32,
        albedo: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        let radiance_scale = self.check_shade(light, first_vertex, albedo, out.len())?;
        match self.head() {
            DpiHead::DotProduct => {
                let latents = self.blob.latents();
                shade_dot_product(latents, light, first_vertex as usize, radiance_scale, &mut scratch.row, out)
            }
            DpiHead::FeatureHead(()) => self.shade_features(scratch, light, first_vertex, radiance_scale, out),
            DpiHead::Network(()) => self.shade_dpi(scratch, light, first_vertex, radiance_scale, false, out),
            DpiHead::NetworkPlusDotProduct(()) => {
                self.shade_dpi(scratch, light, first_vertex, radiance_scale, true, out)
            }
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
        let Scratch { kernel, a, b, panel, row, solid_angles_of } = scratch;
        *solid_angles_of = 0; // b is overwritten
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

    /// A DPI network (1.0), its output plus `z_L . z_T` where `dot_product` (1.1).
    fn shade_dpi(
        &self,
        scratch: &mut Scratch,
        light: &Light,
        first_vertex: u32,
        radiance_scale: [f32; 3],
        dot_product: bool,
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        let d = self.latent_dim();
        let latents = self.blob.latents();
        let dpi0 = self.first_dpi_layer()?;
        let Scratch { kernel, a, b, panel, row, solid_angles_of } = scratch;
        *solid_angles_of = 0; // b is overwritten
        let fail = || unsupported("scratch too small");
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
