//! A wavelet light encoder's first layer (format 1.4): the light's tiled Haar
//! coefficients at each block's support, times that block's rows of the weight.

use nbf_format::{MAX_SUPPORT_BLOCKS, Matrix, WaveletSupport};

use super::first_layer::add_chunk;
use crate::error::Error;
use crate::haar;
use crate::kernel::Kernel;
use crate::model::unsupported;

/// A wavelet light encoder's first layer (format 1.4): the light's tiled Haar
/// coefficients at each block's support, times that block's rows of the weight.
pub(super) struct WaveletLayer<'w, 'a> {
    pub(super) weight: &'w Matrix<'a>,
    pub(super) support: &'w WaveletSupport<'a>,
    pub(super) kernel: Kernel,
}

impl WaveletLayer<'_, '_> {
    /// Adds the layer's output for the `n x n` map whose encoder inputs at texel `t`
    /// (one per channel) are `input(t)` to `out` (three channels of `MAX_ENCODER_WIDTH`),
    /// one tile at a time: `tile` holds a tile of each channel, `gathered` its
    /// coefficients that a block reads, `tmp` one more tile.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn add(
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
