//! Spherical harmonics PRT (Sloan, Kautz, Snyder 2002), the classic baseline: the
//! transfer image and the lighting are projected onto the real SH basis on the
//! octahedral map's texels, and `y` is their dot product.

use std::sync::Arc;

use glam::Vec3;
use nbf_runtime::octahedral::Octahedral;

use super::environment::Environment;
use super::method::{Method, MethodRole, MethodStorage};
use super::rows::dot_rows;
use crate::scene::bake::Bake;
use crate::scene::truth::solid_angles;

/// Real orthonormal SH of bands `0..order` (`order^2` values, index `l^2 + l + m`)
/// at unit direction `d`, with Y up as the pole.
pub fn basis(order: usize, d: Vec3) -> Vec<f64> {
    let (x, y, z) = (f64::from(d.x), f64::from(d.z), f64::from(d.y));
    let phi = y.atan2(x);
    let mut out = vec![0.0; order * order];
    for m in 0..order {
        // Associated Legendre P_l^m(z) for l = m.., by the standard recurrence.
        let mut pmm = 1.0;
        let s = (1.0 - z * z).max(0.0).sqrt();
        for i in 0..m {
            pmm *= -((2 * i + 1) as f64) * s;
        }
        let (mut prev, mut current) = (0.0, pmm);
        for l in m..order {
            if l == m + 1 {
                prev = current;
                current = z * (2 * m + 1) as f64 * pmm;
            } else if l > m + 1 {
                let next = ((2 * l - 1) as f64 * z * current - (l + m - 1) as f64 * prev) / (l - m) as f64;
                prev = current;
                current = next;
            }
            let k = ((2 * l + 1) as f64 / (4.0 * std::f64::consts::PI) * factorial_ratio(l, m)).sqrt();
            if m == 0 {
                out[l * l + l] = k * current;
            } else {
                let root2 = std::f64::consts::SQRT_2;
                out[l * l + l + m] = root2 * k * (m as f64 * phi).cos() * current;
                out[l * l + l - m] = root2 * k * (m as f64 * phi).sin() * current;
            }
        }
    }
    out
}

/// `(l - m)! / (l + m)!`.
fn factorial_ratio(l: usize, m: usize) -> f64 {
    ((l - m + 1)..=(l + m)).fold(1.0, |acc, k| acc / k as f64)
}

/// `Y_i(w_t) dw_t` for every texel `t` (rows) and coefficient `i`: projecting an
/// image onto SH is one product with it.
pub fn projection_matrix(n: u32, order: usize) -> Vec<f64> {
    let map = Octahedral::new(n);
    let mut out = Vec::with_capacity(map.texel_count() * order * order);
    for j in 0..n {
        for i in 0..n {
            let w = map.solid_angle(i, j);
            out.extend(basis(order, map.texel_direction(i, j)).into_iter().map(|y| y * w));
        }
    }
    out
}

/// SH coefficients of `image` (N^2 texels): `c_i = sum_t image_t Y_i(w_t) dw_t`.
pub fn project(image: impl Iterator<Item = f32>, projection: &[f64], coefficients: usize) -> Vec<f64> {
    let mut c = vec![0.0; coefficients];
    for (value, row) in image.zip(projection.chunks_exact(coefficients)) {
        if value != 0.0 {
            for (ci, &p) in c.iter_mut().zip(row) {
                *ci += f64::from(value) * p;
            }
        }
    }
    c
}

/// Every vertex's transfer projected on SH up to the largest order asked for; lower
/// orders read the first `order^2` coefficients of each row.
pub struct ShData {
    /// Bands 0..max_order.
    pub max_order: usize,
    /// `[V, max_order^2]`, row-major.
    pub coefficients: Vec<f32>,
    /// The projection of an octahedral map on those SH functions (`projection_matrix`).
    pub projection: Vec<f64>,
}

impl ShData {
    /// Projects the scene's transfer onto SH up to `max_order`.
    pub fn new(scene: &Bake, max_order: usize) -> anyhow::Result<Self> {
        let n = scene.info().settings.resolution;
        let k = max_order * max_order;
        let projection = projection_matrix(n, max_order);
        let coefficients: Vec<f32> = scene
            .par_map_rows(|_, row| project(row.iter().copied(), &projection, k))?
            .into_iter()
            .flat_map(|c| c.into_iter().map(|c| c as f32))
            .collect();
        Ok(Self { max_order, coefficients, projection })
    }
}

/// SH PRT with `order^2` coefficients per vertex (f32); SH bases are analytic, so
/// nothing is shared.
pub struct Sh {
    /// Bands 0..order.
    pub order: usize,
    /// The scene's coefficients, shared by every order.
    pub data: Arc<ShData>,
}

impl Method for Sh {
    fn label(&self) -> String {
        format!("SH order {} ({} coeff.)", self.order, self.order * self.order)
    }

    fn slug(&self) -> String {
        format!("sh{}", self.order)
    }

    fn storage(&self) -> MethodStorage {
        let k = self.order * self.order;
        MethodStorage { bytes_per_vertex: (4 * k) as f64, stored_as: format!("{k} x f32"), shared_bytes: 0 }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Baseline
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        let ShData { max_order, coefficients, projection } = &*self.data;
        anyhow::ensure!(self.order <= *max_order, "SH order {} was not projected (up to {max_order})", self.order);
        let stride = max_order * max_order;
        let dw = solid_angles((env.texels.len() as f64).sqrt() as u32);
        let light: [Vec<f32>; 3] = std::array::from_fn(|c| {
            project(env.lhat(c, &dw).into_iter(), projection, stride).into_iter().map(|v| v as f32).collect()
        });
        let scale = nbf_runtime::radiance_scale(albedo, env.energy);
        Ok(dot_rows(coefficients, self.order * self.order, stride, &light, [0.0; 3], scale, vertices))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_orthonormal_on_the_octahedral_map() {
        let (n, order) = (64, 8);
        let p = projection_matrix(n, order);
        let map = Octahedral::new(n);
        let k = order * order;
        let mut gram = vec![0.0; k * k];
        for t in 0..map.texel_count() {
            let (i, j) = ((t as u32) % n, (t as u32) / n);
            let y = basis(order, map.texel_direction(i, j));
            for a in 0..k {
                for b in 0..k {
                    gram[a * k + b] += y[a] * p[t * k + b];
                }
            }
        }
        for a in 0..k {
            for b in 0..k {
                let expected = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a * k + b] - expected).abs() < 2e-3, "<Y{a}, Y{b}> = {}", gram[a * k + b]);
            }
        }
    }

    #[test]
    fn clamped_cosine_projects_to_its_known_band_zero() {
        // integral of max(0, cos) Y_0 = pi * sqrt(1 / (4 pi)) = sqrt(pi) / 2.
        let n = 64;
        let p = projection_matrix(n, 2);
        let map = Octahedral::new(n);
        let image = (0..map.texel_count()).map(|t| {
            let d = map.texel_direction(t as u32 % n, t as u32 / n);
            d.y.max(0.0)
        });
        let c = project(image, &p, 4);
        assert!((c[0] - std::f64::consts::PI.sqrt() / 2.0).abs() < 1e-3, "{}", c[0]);
    }
}
