//! Explicit AVX2+FMA and AVX-512 kernels. Each is an `unsafe` function with its
//! target features enabled, called only after CPUID said the CPU has them and after
//! `super::gemm` checked every slice length, so every pointer below stays in bounds.

use core::arch::x86_64::*;

/// What this CPU and its OS support, read once from CPUID and XCR0.
#[derive(Clone, Copy)]
pub(super) struct Features {
    pub(super) avx2_fma_f16c: bool,
    pub(super) avx512f: bool,
}

pub(super) fn features() -> Features {
    use core::sync::atomic::{AtomicU8, Ordering};
    static CACHE: AtomicU8 = AtomicU8::new(0);
    let bits = match CACHE.load(Ordering::Relaxed) {
        0 => {
            let bits = detect() | 0x80;
            CACHE.store(bits, Ordering::Relaxed);
            bits
        }
        bits => bits,
    };
    Features { avx2_fma_f16c: bits & 1 != 0, avx512f: bits & 2 != 0 }
}

fn detect() -> u8 {
    // CPUID is safe on x86-64; higher leaves are read only when leaf 0 reports them.
    let max_leaf = __cpuid(0).eax;
    if max_leaf < 7 {
        return 0;
    }
    let (leaf1, leaf7) = (__cpuid(1), __cpuid_count(7, 0));
    let osxsave = leaf1.ecx & (1 << 27) != 0;
    if !osxsave {
        return 0;
    }
    // SAFETY: OSXSAVE is set, so XGETBV is supported and enabled by the OS.
    let xcr0 = unsafe { xgetbv0() };
    let ymm_state = xcr0 & 0b110 == 0b110;
    let zmm_state = xcr0 & 0b1110_0110 == 0b1110_0110;
    let fma = leaf1.ecx & (1 << 12) != 0;
    let avx = leaf1.ecx & (1 << 28) != 0;
    let f16c = leaf1.ecx & (1 << 29) != 0;
    let avx2 = leaf7.ebx & (1 << 5) != 0;
    let avx512f = leaf7.ebx & (1 << 16) != 0;
    let base = ymm_state && avx && avx2 && fma && f16c;
    u8::from(base) | (u8::from(base && zmm_state && avx512f) << 1)
}

#[target_feature(enable = "xsave")]
unsafe fn xgetbv0() -> u64 {
    // SAFETY: the caller checked OSXSAVE.
    unsafe { _xgetbv(0) }
}

/// Generates a tile function: R rows x V vectors of accumulators, kept in registers.
macro_rules! tile_fn {
    ($name:ident, $features:literal, $vec:ty, $lanes:expr, $zero:ident, $load:ident, $set1:ident, $fma:ident, $store:ident,
     $add:ident, $min:ident, $max:ident) => {
        /// `bias` is null or points to R biases.
        #[target_feature(enable = $features)]
        #[inline]
        unsafe fn $name<const R: usize, const V: usize>(
            w: *const f32,
            stride: usize,
            k: usize,
            a: *const f32,
            out: *mut f32,
            bias: *const f32,
            slope: f32,
        ) {
            let cols = V * $lanes;
            let mut acc: [[$vec; V]; R] = [[$zero(); V]; R];
            // The caller checked a.len() >= k * cols, that rows 0..R of stride
            // `stride` hold k weights, and that out holds R * cols values.
            for kk in 0..k {
                // SAFETY: column block kk is inside a (see above).
                let b: [$vec; V] = core::array::from_fn(|v| unsafe { $load(a.add(kk * cols + v * $lanes)) });
                for r in 0..R {
                    // SAFETY: weight (r, kk) is inside w (see above).
                    let wv = $set1(unsafe { *w.add(r * stride + kk) });
                    for v in 0..V {
                        acc[r][v] = $fma(wv, b[v], acc[r][v]);
                    }
                }
            }
            let (zero, slope) = ($zero(), $set1(slope));
            for r in 0..R {
                // SAFETY: bias is null or holds R values (super::gemm checked).
                let b = if bias.is_null() { zero } else { $set1(unsafe { *bias.add(r) }) };
                for v in 0..V {
                    let y = $add(acc[r][v], b);
                    // min/max return their second operand when one is NaN: y, so NaN
                    // reaches the checked output instead of becoming 0.
                    let y = $fma($min(zero, y), slope, $max(zero, y));
                    // SAFETY: row r of out (see above).
                    unsafe { $store(out.add(r * cols + v * $lanes), y) };
                }
            }
        }
    };
}

tile_fn!(
    tile_avx2,
    "avx2,fma",
    __m256,
    8,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_set1_ps,
    _mm256_fmadd_ps,
    _mm256_storeu_ps,
    _mm256_add_ps,
    _mm256_min_ps,
    _mm256_max_ps
);
tile_fn!(
    tile_avx512,
    "avx512f",
    __m512,
    16,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_set1_ps,
    _mm512_fmadd_ps,
    _mm512_storeu_ps,
    _mm512_add_ps,
    _mm512_min_ps,
    _mm512_max_ps
);

/// Rows R and vectors V of a tile, per ISA and column width: as many accumulators
/// as the register file holds (16 ymm, 32 zmm) with room for the operands.
macro_rules! gemm_fn {
    ($name:ident, $tile:ident, $features:literal, $lanes:expr, [$(($cols:expr, $r:expr)),*]) => {
        pub(super) fn $name<const COLS: usize>(
            w: &[f32],
            stride: usize,
            rows: usize,
            k: usize,
            a: &[f32],
            out: &mut [f32],
            epilogue: super::Epilogue<'_>,
        ) {
            // SAFETY: super::gemm checked the slice lengths and the CPU features.
            unsafe { inner::<COLS>(w, stride, rows, k, a, out, epilogue) }

            #[target_feature(enable = $features)]
            unsafe fn inner<const COLS: usize>(
                w: &[f32],
                stride: usize,
                rows: usize,
                k: usize,
                a: &[f32],
                out: &mut [f32],
                epilogue: super::Epilogue<'_>,
            ) {
                let (wp, ap, op) = (w.as_ptr(), a.as_ptr(), out.as_mut_ptr());
                let slope = epilogue.slope;
                // SAFETY: the bias, when given, holds `rows` values (super::gemm checked).
                let bias = |r0: usize| epilogue.bias.map_or(core::ptr::null(), |b| unsafe { b.as_ptr().add(r0) });
                $(
                    if COLS == $cols {
                        const V: usize = $cols / $lanes;
                        let mut r0 = 0;
                        while r0 + $r <= rows {
                            // SAFETY: rows r0..r0+R exist (loop bound), see tile_fn.
                            unsafe { $tile::<$r, V>(wp.add(r0 * stride), stride, k, ap, op.add(r0 * COLS), bias(r0), slope) };
                            r0 += $r;
                        }
                        while r0 < rows {
                            // SAFETY: row r0 exists.
                            unsafe { $tile::<1, V>(wp.add(r0 * stride), stride, k, ap, op.add(r0 * COLS), bias(r0), slope) };
                            r0 += 1;
                        }
                        return;
                    }
                )*
                // Widths without a tuned tile.
                super::portable::gemm::<COLS>(w, stride, rows, k, a, out, epilogue);
            }
        }
    };
}

gemm_fn!(gemm_avx2, tile_avx2, "avx2,fma", 8, [(16, 4), (48, 2)]);
gemm_fn!(gemm_avx512, tile_avx512, "avx512f", 16, [(16, 8), (48, 8)]);

/// f16 -> f32 with F16C, 8 at a time.
pub(super) fn f16_to_f32(src: &[half::f16], dst: &mut [f32]) {
    // SAFETY: called only when features().avx2_fma_f16c holds.
    unsafe { inner(src, dst) }

    #[target_feature(enable = "f16c,avx")]
    unsafe fn inner(src: &[half::f16], dst: &mut [f32]) {
        let n = src.len().min(dst.len());
        let mut i = 0;
        while i + 8 <= n {
            // SAFETY: i + 8 <= n elements in both slices.
            unsafe {
                let h = _mm_loadu_si128(src.as_ptr().add(i).cast());
                _mm256_storeu_ps(dst.as_mut_ptr().add(i), _mm256_cvtph_ps(h));
            }
            i += 8;
        }
        for (d, s) in dst[i..n].iter_mut().zip(&src[i..n]) {
            *d = s.to_f32();
        }
    }
}

/// `[w[r] . x[0], w[r] . x[1], w[r] . x[2]]` for `R` rows of `$weight` (8 per step,
/// widened to f32 by `$load`, then the tail in scalar by `$value`): each step loads
/// the three channels' inputs once for all rows, and the rows' weights stream side
/// by side.
macro_rules! dot3_rows_fn {
    ($name:ident, $weight:ty, $features:literal, |$p:ident| $load:expr, |$v:ident| $value:expr) => {
        pub(super) fn $name<const R: usize>(w: [&[$weight]; R], x: [&[f32]; 3]) -> [[f32; 3]; R] {
            #[target_feature(enable = $features)]
            unsafe fn inner<const R: usize>(w: [&[$weight]; R], x: [&[f32]; 3]) -> [[f32; 3]; R] {
                let n = w.iter().map(|w| w.len()).fold(x[0].len().min(x[1].len()).min(x[2].len()), usize::min);
                let mut acc = [[_mm256_setzero_ps(); 3]; R];
                let mut i = 0;
                while i + 8 <= n {
                    // SAFETY: i + 8 <= n elements in every slice.
                    unsafe {
                        // Plain loads: a closure here would not inherit the target features.
                        let xs = [
                            _mm256_loadu_ps(x[0].as_ptr().add(i)),
                            _mm256_loadu_ps(x[1].as_ptr().add(i)),
                            _mm256_loadu_ps(x[2].as_ptr().add(i)),
                        ];
                        for r in 0..R {
                            // Inline, not a closure: it keeps the target features.
                            let wr = {
                                let $p: *const $weight = w[r].as_ptr().add(i);
                                $load
                            };
                            for c in 0..3 {
                                acc[r][c] = _mm256_fmadd_ps(wr, xs[c], acc[r][c]);
                            }
                        }
                    }
                    i += 8;
                }
                let mut out = [[0.0f32; 3]; R];
                for r in 0..R {
                    for c in 0..3 {
                        let mut lanes = [0.0f32; 8];
                        // SAFETY: 8 floats into an array of 8.
                        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc[r][c]) };
                        let tail: f32 = w[r][i..n].iter().zip(&x[c][i..n]).map(|(&$v, x)| $value * x).sum();
                        out[r][c] = lanes.iter().sum::<f32>() + tail;
                    }
                }
                out
            }

            // SAFETY: called only when the CPU has these features (Kernel::is_available).
            unsafe { inner(w, x) }
        }
    };
}

// f16 rows through F16C.
dot3_rows_fn!(dot3_f16_rows, half::f16, "avx2,fma,f16c", |p| _mm256_cvtph_ps(_mm_loadu_si128(p.cast())), |w| w
    .to_f32());
// int8 rows sign-extended to i32, then to f32 (exact).
dot3_rows_fn!(
    dot3_i8_rows,
    i8,
    "avx2,fma",
    |p| _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(p.cast()))),
    |w| f32::from(w)
);

macro_rules! probe_fn {
    ($name:ident, $features:literal, $vec:ty, $set1:ident, $fma:ident, $add:ident, $reduce:expr) => {
        pub(super) fn $name(iterations: u64, seed: f32) -> f32 {
            #[target_feature(enable = $features)]
            unsafe fn inner(iterations: u64, seed: f32) -> f32 {
                let (a, b) = ($set1(0.999_999), $set1(1e-7));
                let mut acc: [$vec; super::PROBE_ACCUMULATORS] = [$set1(seed); super::PROBE_ACCUMULATORS];
                for _ in 0..iterations {
                    for x in acc.iter_mut() {
                        *x = $fma(*x, a, b);
                    }
                }
                let mut total = acc[0];
                for x in &acc[1..] {
                    total = $add(total, *x);
                }
                $reduce(total)
            }

            // SAFETY: called only when the CPU has these features (Kernel::is_available).
            unsafe { inner(iterations, seed) }
        }
    };
}

probe_fn!(fma_probe_avx2, "avx2,fma", __m256, _mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps, |v: __m256| {
    let mut lanes = [0.0f32; 8];
    // SAFETY: 8 writable floats.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
    lanes.iter().sum::<f32>()
});
probe_fn!(fma_probe_avx512, "avx512f", __m512, _mm512_set1_ps, _mm512_fmadd_ps, _mm512_add_ps, _mm512_reduce_add_ps);
