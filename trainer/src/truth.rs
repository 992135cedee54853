//! Ground truth: the exact double product `y_c = sum_t Lhat_c,t T'_t dw_t` of a
//! normalized environment channel and a transfer image, and the radiance it gives.

use half::f16;
use nbf_runtime::octahedral::Octahedral;

/// Every texel's solid angle for side `n`, in texel order.
pub fn solid_angles(n: u32) -> Vec<f32> {
    let map = Octahedral::new(n);
    let mut out = vec![0.0; map.texel_count()];
    map.solid_angles_into(&mut out);
    out
}

/// `sum_t lhat_t T'_t dw_t`, summed in f64.
pub fn y(lhat: &[f32], transfer: &[f16], solid_angles: &[f32]) -> f64 {
    lhat.iter()
        .zip(transfer)
        .zip(solid_angles)
        .map(|((&l, &t), &w)| f64::from(l) * f64::from(t.to_f32()) * f64::from(w))
        .sum()
}

/// Radiance `B_c = albedo_c / pi * E_c * y_c`.
pub fn radiance(albedo: [f32; 3], energy: [f32; 3], y: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| f64::from(albedo[c]) / std::f64::consts::PI * f64::from(energy[c]) * y[c])
}
