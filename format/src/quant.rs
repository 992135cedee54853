//! Int8 quantization, `real = scale * (q - zero_point)`: the one definition that the
//! trainer (quantizing) and the runtime (dequantizing) share.

/// Scale and zero point of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantParams {
    /// Step between adjacent codes; finite and positive.
    pub scale: f32,
    /// The code that stands for 0.0.
    pub zero_point: i8,
}

impl QuantParams {
    /// Symmetric parameters (zero point 0) covering `[-abs_max, abs_max]`; used for
    /// weights, per output channel, so that int8 dot products need no zero-point term.
    pub fn symmetric(abs_max: f32) -> Self {
        let abs_max = if abs_max.is_finite() { abs_max.abs() } else { 0.0 };
        let scale = if abs_max > 0.0 { abs_max / 127.0 } else { 1.0 };
        Self { scale: scale.max(f32::MIN_POSITIVE), zero_point: 0 }
    }

    /// Asymmetric parameters covering `[min, max]` (widened to contain 0, so that 0 is
    /// exact); used for transfer latents, per dimension, which are rarely centred.
    pub fn asymmetric(min: f32, max: f32) -> Self {
        let lo = if min.is_finite() { min.min(0.0) } else { 0.0 };
        let hi = if max.is_finite() { max.max(0.0) } else { 0.0 };
        if hi - lo <= 0.0 || !(hi - lo).is_finite() {
            return Self { scale: 1.0, zero_point: 0 };
        }
        let scale = ((hi - lo) / 255.0).max(f32::MIN_POSITIVE);
        let zero_point = libm::roundf(-128.0 - lo / scale).clamp(-128.0, 127.0) as i8;
        Self { scale, zero_point }
    }

    /// The nearest code to `x`, saturating. `|dequantize(quantize(x)) - x| <= scale / 2`
    /// for `x` inside the covered range.
    pub fn quantize(&self, x: f32) -> i8 {
        let q = libm::roundf(x / self.scale) + f32::from(self.zero_point);
        if q.is_nan() { self.zero_point } else { q.clamp(-128.0, 127.0) as i8 }
    }

    /// The real value of code `q`.
    #[inline(always)]
    pub fn dequantize(&self, q: i8) -> f32 {
        self.scale * (f32::from(q) - f32::from(self.zero_point))
    }
}

/// Quantizes a row-major `[rows, cols]` matrix per row (per output channel of a weight
/// matrix), symmetric. Returns `(codes, scales, zero_points)`.
#[cfg(feature = "alloc")]
pub fn quantize_rows(values: &[f32], cols: usize) -> (alloc::vec::Vec<i8>, alloc::vec::Vec<f32>, alloc::vec::Vec<i8>) {
    let mut codes = alloc::vec::Vec::with_capacity(values.len());
    let mut scales = alloc::vec::Vec::new();
    let mut zeros = alloc::vec::Vec::new();
    for row in values.chunks(cols.max(1)) {
        let params = QuantParams::symmetric(row.iter().fold(0.0f32, |m, v| m.max(v.abs())));
        codes.extend(row.iter().map(|&v| params.quantize(v)));
        scales.push(params.scale);
        zeros.push(params.zero_point);
    }
    (codes, scales, zeros)
}

/// Quantizes a row-major `[rows, cols]` matrix per column (per latent dimension),
/// asymmetric. Returns `(codes, scales, zero_points)`.
#[cfg(feature = "alloc")]
pub fn quantize_cols(values: &[f32], cols: usize) -> (alloc::vec::Vec<i8>, alloc::vec::Vec<f32>, alloc::vec::Vec<i8>) {
    let cols = cols.max(1);
    let mut lo = alloc::vec![f32::INFINITY; cols];
    let mut hi = alloc::vec![f32::NEG_INFINITY; cols];
    for row in values.chunks(cols) {
        for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(row) {
            *l = l.min(v);
            *h = h.max(v);
        }
    }
    let params: alloc::vec::Vec<QuantParams> =
        lo.iter().zip(&hi).map(|(&l, &h)| QuantParams::asymmetric(l, h)).collect();
    let codes = values.chunks(cols).flat_map(|row| row.iter().zip(&params).map(|(&v, p)| p.quantize(v))).collect();
    (codes, params.iter().map(|p| p.scale).collect(), params.iter().map(|p| p.zero_point).collect())
}
