//! Int8 quantization, `real = scale * (q - zero_point)`, and the bit-packed codes of
//! coded latents: the one definition that the trainer (quantizing) and the runtime
//! (dequantizing) share.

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

/// The widest code of coded latents (1.2), in bits: a code is at most one byte.
pub const MAX_CODE_BITS: u8 = 8;

/// The `bits`-wide code (`bits <= 8`) starting at bit `offset` of a packed record, in
/// which bit `i` is bit `i % 8` of byte `i / 8` (little endian, FORMAT.md "Coded
/// latents"). `None` when the code runs past the record.
#[inline]
pub fn code_at(record: &[u8], offset: usize, bits: u8) -> Option<u32> {
    if bits == 0 {
        return Some(0);
    }
    let byte = offset / 8;
    let end = offset.checked_add(usize::from(bits))?;
    if end > record.len().checked_mul(8)? || bits > MAX_CODE_BITS {
        return None;
    }
    let low = u32::from(*record.get(byte)?);
    let high = u32::from(record.get(byte + 1).copied().unwrap_or(0));
    Some(((low | high << 8) >> (offset % 8)) & ((1u32 << bits) - 1))
}

/// Packs `codes` (code `k` is `widths[k]` bits wide, `< 2^widths[k]`) into `record`,
/// which must be zeroed and hold the widths' sum in bits. The inverse of [`code_at`].
pub fn pack_codes(codes: &[u32], widths: &[u8], record: &mut [u8]) -> Option<()> {
    let mut offset = 0usize;
    for (&code, &bits) in codes.iter().zip(widths) {
        if bits > MAX_CODE_BITS || u64::from(code) >> bits != 0 {
            return None;
        }
        for i in 0..usize::from(bits) {
            if code >> i & 1 == 1 {
                let at = offset + i;
                *record.get_mut(at / 8)? |= 1 << (at % 8);
            }
        }
        offset += usize::from(bits);
    }
    Some(())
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
