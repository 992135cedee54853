//! `exp` and `acos` in f32 by polynomials, for the sky's N^2 texels per frame: libm's
//! f64 versions took most of a sky's time at N = 128. Both are branch-light and
//! within a few f32 rounding steps of the exact value (bounds in the tests). And
//! `1 / sqrt(x)` by its exponent bits, for the prepared resampler's splats, whose
//! loop vectorizes with it and not with libm's `sqrtf` (std's `sqrt`, one
//! instruction, is faster still, but `no_std` cannot name it). The times are in
//! docs/results/runtime.md, "Time of day: sky to light" and "A map turned every frame".

/// `e^x`, relative error below 4e-7 for `x` in -87 to 88; 0 below, infinity above.
/// Cody and Waite's reduction `x = k ln 2 + r`, `|r| <= ln 2 / 2`, then a degree-7
/// Taylor polynomial of `e^r` (its truncation error is below 1e-8 there).
#[inline]
pub(crate) fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    if x < -87.0 {
        return 0.0;
    }
    if x > 88.0 {
        return f32::INFINITY;
    }
    let k = round(x * core::f32::consts::LOG2_E);
    let r = x - k * LN2_HI - k * LN2_LO;
    // Horner's rule on 1 + r + r^2/2! + ... + r^7/7!.
    let p = ((((((r * (1.0 / 5040.0) + 1.0 / 720.0) * r + 1.0 / 120.0) * r + 1.0 / 24.0) * r + 1.0 / 6.0) * r + 0.5)
        * r
        + 1.0)
        * r
        + 1.0;
    // 2^k by its exponent bits: k in -126 to 127 here.
    p * f32::from_bits(((k as i32 + 127) as u32) << 23)
}

/// Round to nearest by the 1.5 x 2^23 trick: no libm call, exact for `|y| < 2^22`.
#[inline]
fn round(y: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (y + MAGIC) - MAGIC
}

/// `acos(x)` for `x` in -1 to 1 (clamped), absolute error below 5e-7 (an f32 step
/// at pi): Abramowitz and Stegun's 4.4.46, `sqrt(1 - |x|)` times a degree-7
/// polynomial (2e-8 in exact arithmetic), mirrored for negative `x`.
#[inline]
pub(crate) fn acos(x: f32) -> f32 {
    const A: [f32; 8] = [
        core::f32::consts::FRAC_PI_2,
        -0.214_598_8,
        0.088_978_99,
        -0.050_174_3,
        0.030_891_88,
        -0.017_088_126,
        0.006_670_09,
        -0.001_262_491_1,
    ];
    let a = x.abs().min(1.0);
    let p = ((((((A[7] * a + A[6]) * a + A[5]) * a + A[4]) * a + A[3]) * a + A[2]) * a + A[1]) * a + A[0];
    let r = libm::sqrtf(1.0 - a) * p;
    if x < 0.0 { core::f32::consts::PI - r } else { r }
}

/// `1 / sqrt(x)` for positive normal `x`, relative error below 5e-6: the exponent
/// halved by the bits (Lomont's constant), then two Newton steps. Always inlined:
/// the prepared resampler's AVX2 loop needs it compiled there.
#[inline(always)]
pub(crate) fn rsqrt(x: f32) -> f32 {
    let y = f32::from_bits(0x5f37_5a86 - (x.to_bits() >> 1));
    let y = y * (1.5 - 0.5 * x * y * y);
    y * (1.5 - 0.5 * x * y * y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rsqrt_is_within_its_bound() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = 1e-6 * 1.0001f32.powi(i);
            let exact = 1.0 / libm::sqrt(f64::from(x));
            worst = worst.max((f64::from(rsqrt(x)) - exact).abs() / exact);
        }
        assert!(worst < 5e-6, "largest relative error {worst}");
    }

    #[test]
    fn exp_is_within_its_bound_of_libm() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 + 175.0 * i as f32 / 200_000.0;
            let exact = libm::exp(f64::from(x));
            worst = worst.max((f64::from(exp(x)) - exact).abs() / exact);
        }
        assert!(worst < 4e-7, "largest relative error {worst}");
        assert_eq!(exp(-100.0), 0.0);
        assert_eq!(exp(100.0), f32::INFINITY);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn acos_is_within_its_bound_of_libm() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -1.0 + 2.0 * i as f32 / 200_000.0;
            worst = worst.max((f64::from(acos(x)) - libm::acos(f64::from(x))).abs());
        }
        assert!(worst < 5e-7, "largest absolute error {worst}");
        assert_eq!(acos(1.0), 0.0);
        assert!((acos(-1.0) - core::f32::consts::PI).abs() < 1e-6);
        assert_eq!(acos(2.0), 0.0, "clamped");
    }
}
