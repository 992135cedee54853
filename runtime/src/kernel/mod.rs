//! The dense-layer kernels: `out = W a` for a block of columns, in f32.
//!
//! `a` and `out` are column blocks stored k-major (`a[k * COLS + j]`): each row of
//! weights meets COLS contiguous activations, so one broadcast weight feeds a
//! whole vector of FMAs. Weights are read row-major straight from the blob (f32)
//! or from a panel of rows converted to f32 (f16, i8).
//!
//! Three implementations of the same contract: portable Rust (auto-vectorized with
//! the baseline target features, no FMA: Rust never contracts `a * b + c`), and
//! explicit AVX2+FMA and AVX-512 kernels, chosen at run time by CPUID.

mod portable;
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86;

/// Which implementation of the kernels runs. `repr(u8)` with `Portable = 0`, so an
/// all-zero [`crate::Scratch`] is valid (it is `bytemuck::Zeroable`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kernel {
    /// Portable Rust, any CPU.
    Portable = 0,
    /// x86-64 AVX2 + FMA (+ F16C).
    Avx2,
    /// x86-64 AVX-512 F (+ F16C).
    Avx512,
}

impl Kernel {
    /// Every kernel, fastest last.
    pub const ALL: [Kernel; 3] = [Kernel::Portable, Kernel::Avx2, Kernel::Avx512];

    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        // is_available reads CPUID once and caches it; this only picks.
        Kernel::ALL.into_iter().rev().find(|k| k.is_available()).unwrap_or(Kernel::Portable)
    }

    /// Whether this CPU (and its operating system) supports the kernel.
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => x86::features().avx2_fma_f16c,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => x86::features().avx512f && x86::features().avx2_fma_f16c,
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }
}

/// The column widths the kernels are built for: one vertex block (transfer half of
/// the first DPI layer) and three channels of it (every other DPI layer).
pub(crate) const BLOCK: usize = 16;
/// Three channels of a block.
pub(crate) const BLOCK3: usize = 3 * BLOCK;

/// Applied to each output in registers before it is stored: `y = x + bias[r]`, then
/// `max(y, 0) + slope * min(y, 0)`: slope 1 is the identity, 0 ReLU, else leaky
/// ReLU. Other activations run as a separate pass after the kernel.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Epilogue<'a> {
    /// One bias per row, or none.
    pub(crate) bias: Option<&'a [f32]>,
    /// Slope for negative values.
    pub(crate) slope: f32,
}

/// `out[r * COLS + j] = epilogue(sum_k w[r * stride + k] * a[k * COLS + j])` for
/// `r < rows`, `j < COLS`. Returns `None` (computing nothing) when a slice is too
/// short, which validated models never cause.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm<const COLS: usize>(
    kernel: Kernel,
    w: &[f32],
    stride: usize,
    rows: usize,
    k: usize,
    a: &[f32],
    out: &mut [f32],
    epilogue: Epilogue<'_>,
) -> Option<()> {
    if rows == 0 {
        return Some(());
    }
    let w_needed = (rows - 1).checked_mul(stride)?.checked_add(k)?;
    if k > stride || w.len() < w_needed || a.len() < k.checked_mul(COLS)? || out.len() < rows.checked_mul(COLS)? {
        return None;
    }
    if epilogue.bias.is_some_and(|b| b.len() < rows) {
        return None;
    }
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 if Kernel::Avx512.is_available() => {
            x86::gemm_avx512::<COLS>(w, stride, rows, k, a, out, epilogue)
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 if Kernel::Avx2.is_available() => x86::gemm_avx2::<COLS>(w, stride, rows, k, a, out, epilogue),
        _ => portable::gemm::<COLS>(w, stride, rows, k, a, out, epilogue),
    }
    Some(())
}

/// Converts f16 values to f32, with F16C where the kernel may use it.
pub(crate) fn f16_to_f32(kernel: Kernel, src: &[half::f16], dst: &mut [f32]) {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 | Kernel::Avx512 if kernel.is_available() => x86::f16_to_f32(src, dst),
        _ => {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = s.to_f32();
            }
        }
    }
}

/// `[w[r] . x[0], w[r] . x[1], w[r] . x[2]]` for `R` rows of f16 weights in one pass
/// (the light encoder's first layer: rows of up to N^2 weights, three channels; four
/// rows at once read each input once for all four), or `None` where the kernel has no
/// such path (the portable one: its caller converts and takes its own dot products,
/// as it always has).
pub(crate) fn dot3_f16_rows<const R: usize>(
    kernel: Kernel,
    w: [&[half::f16]; R],
    x: [&[f32]; 3],
) -> Option<[[f32; 3]; R]> {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 | Kernel::Avx512 if kernel.is_available() => Some(x86::dot3_f16_rows(w, x)),
        _ => {
            let _ = (w, x);
            None
        }
    }
}

/// `[w[r] . x[0], w[r] . x[1], w[r] . x[2]]` for `R` rows of int8 codes (unscaled:
/// the caller applies each row's scale and zero point), as [`dot3_f16_rows`] does for
/// f16: the factored light side's int8 images. `None` where the kernel has no such
/// path.
pub(crate) fn dot3_i8_rows<const R: usize>(kernel: Kernel, w: [&[i8]; R], x: [&[f32]; 3]) -> Option<[[f32; 3]; R]> {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 | Kernel::Avx512 if kernel.is_available() => Some(x86::dot3_i8_rows(w, x)),
        _ => {
            let _ = (w, x);
            None
        }
    }
}

/// FMAs per accumulator per [`fma_probe`] iteration, and accumulators: enough
/// independent chains to cover the FMA latency on current cores.
pub const PROBE_ACCUMULATORS: usize = 12;

/// Floating point operations one [`fma_probe`] call performs with `kernel`.
pub fn fma_probe_flops(kernel: Kernel, iterations: u64) -> f64 {
    let lanes = match kernel {
        Kernel::Portable => 4,
        Kernel::Avx2 => 8,
        Kernel::Avx512 => 16,
    };
    2.0 * lanes as f64 * PROBE_ACCUMULATORS as f64 * iterations as f64
}

/// Runs a chain of independent vector FMAs (multiply-adds for the portable kernel):
/// what this core peaks at, for benchmarks to report a fraction of peak. Returns a
/// value to keep the work alive.
pub fn fma_probe(kernel: Kernel, iterations: u64, seed: f32) -> f32 {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 if kernel.is_available() => x86::fma_probe_avx512(iterations, seed),
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 if kernel.is_available() => x86::fma_probe_avx2(iterations, seed),
        _ => {
            let mut acc = [[seed; 4]; PROBE_ACCUMULATORS];
            for _ in 0..iterations {
                for a in acc.iter_mut() {
                    for x in a.iter_mut() {
                        *x = *x * 0.999_999 + 1e-7;
                    }
                }
            }
            acc.iter().flatten().sum()
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use super::*;

    /// Random numbers of the tests (an LCG): 24 bits each.
    fn lcg(seed: u32) -> impl FnMut() -> u32 {
        let mut state = seed;
        move || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            state >> 8
        }
    }

    /// A fused dot of rows `w` (one row, then four) against f64 sums, within f32
    /// rounding of the sum of |w x|; the portable kernel declines.
    fn assert_fused_dots<W: Copy>(
        w: &[Vec<W>; 4],
        x: [&[f32]; 3],
        value: impl Fn(W) -> f64,
        dot: impl Fn(Kernel, &[&[W]]) -> Option<Vec<[f32; 3]>>,
    ) {
        assert_eq!(dot(Kernel::Portable, &[&w[0][..]]), None);
        for kernel in [Kernel::Avx2, Kernel::Avx512].into_iter().filter(|k| k.is_available()) {
            let one = dot(kernel, &[&w[0][..]]).expect("a fused path");
            let four = dot(kernel, &[&w[0][..], &w[1][..], &w[2][..], &w[3][..]]).expect("a fused path");
            for (r, got) in [(0, one[0]), (0, four[0]), (1, four[1]), (2, four[2]), (3, four[3])] {
                for c in 0..3 {
                    let terms = w[r].iter().zip(x[c]).map(|(&w, x)| value(w) * f64::from(*x));
                    let (want, size) = terms.fold((0.0, 0.0), |(s, a), t| (s + t, a + t.abs()));
                    let error = (f64::from(got[c]) - want).abs();
                    assert!(
                        error <= 1e-6 * size + 1e-30,
                        "{kernel:?}, length {}, row {r}, channel {c}: {} vs {want}",
                        w[r].len(),
                        got[c]
                    );
                }
            }
        }
    }

    /// One row or four through a fused dot of `R` rows.
    fn rows<W, const R: usize>(w: &[&[W]], dot: impl Fn([&[W]; R]) -> Option<[[f32; 3]; R]>) -> Option<Vec<[f32; 3]>> {
        dot(core::array::from_fn(|r| w[r])).map(|y| y.to_vec())
    }

    /// The fused f16 and int8 dot products on every length (the steps of 8 and the tail).
    #[test]
    fn fused_dot_products_match_f64_sums() {
        let mut next = lcg(7);
        for len in [0usize, 1, 7, 15, 16, 17, 33, 256, 1000] {
            let mut uniform = || next() as f32 / (1u32 << 24) as f32 - 0.5;
            let f16: [Vec<half::f16>; 4] =
                core::array::from_fn(|_| (0..len).map(|_| half::f16::from_f32(uniform())).collect());
            let i8: [Vec<i8>; 4] = core::array::from_fn(|_| (0..len).map(|_| (uniform() * 255.0) as i8).collect());
            let x: [Vec<f32>; 3] = core::array::from_fn(|_| (0..len).map(|_| 10.0 * uniform()).collect());
            let x = [&x[0][..], &x[1][..], &x[2][..]];
            assert_fused_dots(
                &f16,
                x,
                |w| f64::from(w.to_f32()),
                |k, w| match w.len() {
                    1 => rows::<_, 1>(w, |w| dot3_f16_rows(k, w, x)),
                    _ => rows::<_, 4>(w, |w| dot3_f16_rows(k, w, x)),
                },
            );
            assert_fused_dots(&i8, x, f64::from, |k, w| match w.len() {
                1 => rows::<_, 1>(w, |w| dot3_i8_rows(k, w, x)),
                _ => rows::<_, 4>(w, |w| dot3_i8_rows(k, w, x)),
            });
        }
    }
}
