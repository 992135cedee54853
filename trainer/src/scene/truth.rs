//! Ground truth: the exact double product `y_c = sum_t Lhat_c,t T'_t dw_t` of a
//! normalized environment channel and a transfer image, and the radiance it gives.

use nbf_runtime::octahedral::Octahedral;

/// Every texel's solid angle for side `n`, in texel order.
pub fn solid_angles(n: u32) -> Vec<f32> {
    let map = Octahedral::new(n);
    let mut out = vec![0.0; map.texel_count()];
    map.solid_angles_into(&mut out);
    out
}

/// Every texel's mean direction for side `n` (`Octahedral::mean_direction`), in
/// texel order: `n . m_t` is a texel's mean cosine.
pub fn mean_directions(n: u32) -> Vec<glam::Vec3> {
    use rayon::prelude::*;
    let map = Octahedral::new(n);
    (0..n * n).into_par_iter().map(|t| map.mean_direction(t % n, t / n)).collect()
}

/// `sum_t lhat_t T'_t dw_t`, summed in f64.
pub fn y(lhat: &[f32], transfer: &[f32], solid_angles: &[f32]) -> f64 {
    lhat.iter().zip(transfer).zip(solid_angles).map(|((&l, &t), &w)| f64::from(l) * f64::from(t) * f64::from(w)).sum()
}

/// Radiance `B_c = albedo_c / pi * E_c * y_c`.
pub fn radiance(albedo: [f32; 3], energy: [f32; 3], y: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| f64::from(albedo[c]) / std::f64::consts::PI * f64::from(energy[c]) * y[c])
}

/// An independent estimate of `integral L(w) V(w) max(0, n.w) dw` at a point: `m^2`
/// stratified cosine-weighted shadow rays against the source equirectangular image
/// (nearest pixel), no octahedral map involved. Compare with `sum_t L_t T'_t dw_t`.
pub fn monte_carlo(
    scene: &crate::scene::raycast::RayScene,
    source: &crate::io::image::EquirectImage,
    position: glam::Vec3,
    normal: glam::Vec3,
    offset: f32,
    m: u32,
    seed: u64,
) -> [f64; 3] {
    let (t, b) = normal.any_orthonormal_pair();
    let origin = position + normal * offset;
    let mut sum = [0.0f64; 3];
    let mut rng = crate::fit::rng::SplitMix::new(seed);
    let mut uniform = || rng.uniform();
    for a in 0..m {
        for c in 0..m {
            let u1 = (a as f32 + uniform()) / m as f32;
            let u2 = (c as f32 + uniform()) / m as f32;
            let (r, phi) = (u1.sqrt(), u2 * std::f32::consts::TAU);
            let dir = (t * (r * phi.cos()) + b * (r * phi.sin()) + normal * (1.0 - u1).max(0.0).sqrt()).normalize();
            if scene.unoccluded(origin, dir) {
                let l = source.lookup(dir);
                for k in 0..3 {
                    sum[k] += f64::from(l[k]);
                }
            }
        }
    }
    let samples = f64::from(m * m);
    sum.map(|s| s * std::f64::consts::PI / samples)
}
