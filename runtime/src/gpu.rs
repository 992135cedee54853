//! What a GPU needs per lighting change, filled on the CPU: the uniform block that
//! `runtime/gpu/shade.wgsl` reads (`nbf-gpu` uploads it), and a sky's constants for
//! the light update that `runtime/gpu/light.wgsl` runs on the device. The layouts
//! are fixed and documented byte by byte, so that an engine can bind them from any
//! graphics API.

use crate::limits::{MAX_HIDDEN, MAX_LATENT};

/// The per-lighting-change uniform block of `runtime/gpu/shade.wgsl`, 15,376 bytes,
/// little-endian f32 throughout:
///
/// | offset | bytes | field |
/// |---|---|---|
/// | 0 | 16 | `energy_over_pi`: `E_c / pi` for c = 0, 1, 2, then 0 |
/// | 16 | 12,288 | `latent`: `z_L` of channel c, dimension k at `16 + 4 (c * 1024 + k)`; 0 past D |
/// | 12,304 | 3,072 | `first_layer`: the light half of the first DPI layer with its bias, channel c, unit h at `12,304 + 4 (c * 256 + h)`; 0 past the layer's width or without a DPI network |
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuLight {
    /// `E_c / pi`, and a 0 that pads to 16 bytes.
    pub energy_over_pi: [f32; 4],
    /// `z_L`, channel-major, `MAX_LATENT` per channel.
    pub latent: [f32; 3 * MAX_LATENT],
    /// The light half of the first DPI layer, channel-major, `MAX_HIDDEN` per channel.
    pub first_layer: [f32; 3 * MAX_HIDDEN],
}

impl GpuLight {
    /// Bytes of the block.
    pub const SIZE: usize = core::mem::size_of::<Self>();
}

// Filled by `Model::gpu_light` (model/light/mod.rs, beside the `Light` whose fields it reads).

/// A [`Sky`](crate::sky::Sky) as the GPU's light update evaluates it into the
/// octahedral map (`runtime/gpu/light.wgsl`, `nbf-gpu`'s `LightUpdate::encode_sky`):
/// the model's constants, computed once per sky on the CPU, 144 bytes, little-endian
/// f32 throughout.
///
/// | offset | bytes | field |
/// |---|---|---|
/// | 0 | 96 | `channels`: for luminance Y, then chromaticity x and y, Perez's A to E, the zenith value over `F(0, theta_s)`, then 0, 0 |
/// | 96 | 16 | `sun_direction`: unit x, y, z, then 0 |
/// | 112 | 16 | `ground`: RGB radiance below the horizon, then 0 |
/// | 128 | 16 | `sun_texel`: RGB radiance added to the texel holding the sun's centre (its energy over the texel's solid angle), then that texel's index `j N + i` as u32 bits |
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuSky {
    /// Perez's coefficients A to E, the scale, 0, 0: luminance, x, y.
    pub channels: [[f32; 8]; 3],
    /// Towards the sun's centre, then 0.
    pub sun_direction: [f32; 4],
    /// The ground's radiance, then 0.
    pub ground: [f32; 4],
    /// The sun's radiance in its texel, then the texel's index as bits.
    pub sun_texel: [f32; 4],
}

impl GpuSky {
    /// Bytes of the block.
    pub const SIZE: usize = core::mem::size_of::<Self>();
}

// Filled by `Sky::gpu_sky` (sky.rs, beside the constants it copies).

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_has_the_documented_layout() {
        assert_eq!(GpuLight::SIZE, 15_376);
        assert_eq!(core::mem::offset_of!(GpuLight, latent), 16);
        assert_eq!(core::mem::offset_of!(GpuLight, first_layer), 12_304);
        assert_eq!(GpuSky::SIZE, 144);
        assert_eq!(core::mem::offset_of!(GpuSky, sun_direction), 96);
        assert_eq!(core::mem::offset_of!(GpuSky, sun_texel), 128);
    }
}
