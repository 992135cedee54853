//! Resampling an engine's environment (equirectangular or cubemap) into the
//! octahedral map, with area filtering and an optional rotation.
//!
//! Each source pixel is split into sub-pixels no larger than 1/32 of an
//! octahedral texel; each sub-pixel's radiance times its exact solid angle is added to
//! the texel its centre falls in, and each texel is divided by its own exact solid
//! angle. (An equirect pixel's blocks of sub-pixels that lie inside one texel are
//! added whole: the same sum, without splatting what cannot straddle an edge.) Energy `sum L dw` is therefore kept exactly (a sun keeps its energy
//! however small it is), which point sampling cannot promise.

use core::f64::consts::PI;

use glam::{DVec3, Quat};

use crate::error::Error;
use crate::octahedral::{Octahedral, SolidAngles};

mod prepared;
pub use prepared::PreparedMap;

/// An equirectangular (latitude-longitude) image. Row 0 is the top (+Y); pixel
/// `(x, y)` spans polar angle `theta in [pi y / h, pi (y + 1) / h]` and azimuth
/// `phi in [2 pi x / w, 2 pi (x + 1) / w]`, direction
/// `(sin theta cos phi, cos theta, sin theta sin phi)`.
#[derive(Debug, Clone, Copy)]
pub struct Equirect<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` linear RGB radiances, row-major.
    pub pixels: &'a [[f32; 3]],
}

/// A cubemap: 6 square faces in OpenGL order +X, -X, +Y, -Y, +Z, -Z, each `size *
/// size` linear RGB radiances, row-major, orientation as in the OpenGL specification
/// (section "Cube Map Texture Selection").
#[derive(Debug, Clone, Copy)]
pub struct Cubemap<'a> {
    /// Side of each face in pixels.
    pub size: u32,
    /// `6 * size * size` pixels, face after face.
    pub pixels: &'a [[f32; 3]],
}

/// Direction of equirect angles.
pub fn equirect_direction(theta: f64, phi: f64) -> DVec3 {
    let s = libm::sin(theta);
    DVec3::new(s * libm::cos(phi), libm::cos(theta), s * libm::sin(phi))
}

/// Direction of cubemap face `face` at face coordinates `(s, t)` in `[-1, 1]`.
pub fn cube_direction(face: usize, s: f64, t: f64) -> DVec3 {
    match face {
        0 => DVec3::new(1.0, -t, -s),
        1 => DVec3::new(-1.0, -t, s),
        2 => DVec3::new(s, 1.0, t),
        3 => DVec3::new(s, -1.0, -t),
        4 => DVec3::new(s, -t, 1.0),
        _ => DVec3::new(-s, -t, -1.0),
    }
}

/// How many sub-pixels per axis make a source pixel of angular size `extent` no
/// larger than 1/32 of an octahedral texel: coarser splats alias visibly along the
/// horizon on a constant map (docs/results/runtime.md, "The runtime", "Accuracy").
fn subdivision(extent: f64, map: &Octahedral) -> u32 {
    let texel = 2.0 * libm::sqrt(PI) / f64::from(map.n());
    libm::ceil(extent * 32.0 / texel).clamp(1.0, f64::from(MAX_SUBDIVISION)) as u32
}

/// The most sub-pixels per axis of a source pixel.
const MAX_SUBDIVISION: u32 = 16;

/// Blocks per axis of an equirect pixel, each tested whole against the texels.
const BLOCKS: u32 = 4;

fn radiance(pixel: [f32; 3], at: usize) -> Result<[f32; 3], Error> {
    if pixel.iter().all(|c| c.is_finite()) {
        Ok(pixel.map(|c| c.max(0.0)))
    } else {
        Err(Error::NonFiniteTexel { index: at })
    }
}

fn splat(out: &mut [[f32; 3]], map: &Octahedral, rotation: Quat, dir: DVec3, l: [f32; 3], weight: f64) {
    splat_at(out, map.index_of(rotation * dir.as_vec3()), l, weight);
}

fn splat_at(out: &mut [[f32; 3]], index: usize, l: [f32; 3], weight: f64) {
    if let Some(texel) = out.get_mut(index) {
        for (t, c) in texel.iter_mut().zip(l) {
            *t += c * weight as f32;
        }
    }
}

/// Radiance from the splatted energy; an environment whose energy overflows f32 is
/// refused (its texels would be infinite).
fn finish(out: &mut [[f32; 3]], map: &Octahedral) -> Result<(), Error> {
    let n = map.n();
    for (index, texel) in out.iter_mut().enumerate() {
        let w = map.solid_angle(index as u32 % n, index as u32 / n) as f32;
        *texel = texel.map(|c| c / w);
        if !texel.iter().all(|c| c.is_finite()) {
            return Err(Error::Overflow { what: "the resampled radiance of a texel (the source is too bright)" });
        }
    }
    checked_energy(out, n).map(|_| ())
}

fn check_output(out: &[[f32; 3]], n: u32) -> Result<Octahedral, Error> {
    let map = Octahedral::new(n);
    if n == 0 || out.len() != map.texel_count() {
        return Err(Error::WrongLength { expected: map.texel_count(), actual: out.len() });
    }
    Ok(map)
}

/// Resamples `src` into the N x N octahedral map `out`, rotating the environment by
/// `rotation` (world direction = rotation * source direction; `Quat::IDENTITY` for
/// none). Negative radiance (left by lossy HDR compression) is clamped to 0.
///
/// # Errors
///
/// [`Error::WrongLength`] when `out` is not N x N texels or `src.pixels` is not `width
/// x height` (or either is 0).
///
/// # Example
///
/// A lighting change from an equirectangular map, turned about +Y (a uniform white
/// sky here, whose energy, 4 pi, the map keeps):
///
/// ```
/// use nbf_runtime::resample::{Equirect, energy, resample_equirect};
///
/// let pixels = vec![[1.0f32; 3]; 64 * 32];
/// let sky = Equirect { width: 64, height: 32, pixels: &pixels };
/// let mut map = vec![[0.0f32; 3]; 32 * 32]; // N = 32, the model's `resolution()`
/// resample_equirect(&sky, glam::Quat::from_rotation_y(0.5), 32, &mut map)?;
/// assert!((energy(&map, 32)[0] - 4.0 * std::f64::consts::PI).abs() < 1e-3);
/// # Ok::<(), nbf_runtime::Error>(())
/// ```
pub fn resample_equirect(src: &Equirect<'_>, rotation: Quat, n: u32, out: &mut [[f32; 3]]) -> Result<(), Error> {
    let map = check_output(out, n)?;
    let (w, h) = (src.width as usize, src.height as usize);
    if w == 0 || h == 0 || w.checked_mul(h) != Some(src.pixels.len()) {
        return Err(Error::WrongLength { expected: w.saturating_mul(h), actual: src.pixels.len() });
    }
    out.fill([0.0; 3]);
    let locate = |dir: DVec3| map.index_of(rotation * dir.as_vec3());
    let (dtheta, dphi) = (PI / h as f64, 2.0 * PI / w as f64);
    for (y, row) in src.pixels.chunks_exact(w).enumerate() {
        let sampling = RowSampling::new(dtheta * y as f64, dtheta, dphi, &map);
        for (x, &pixel) in row.iter().enumerate() {
            let l = radiance(pixel, y * w + x)?;
            if l != [0.0; 3] {
                sampling.splat_pixel(out, &locate, dphi * x as f64, l);
            }
        }
    }
    finish(out, &map)
}

/// How one row of equirect pixels is cut. A pixel is cut into `blocks x blocks`
/// blocks of `m x m` sub-pixels. A block whose corners fall in one texel goes there
/// whole, with its exact solid angle; only a block that a texel's edge crosses is
/// splatted sub-pixel by sub-pixel. At N = 128 a 512 x 256 map has 16 x 16
/// sub-pixels per pixel, and most blocks lie inside one texel.
struct RowSampling {
    blocks: usize,
    m: usize,
    sub_phi: f64,
    /// Per sub-row: its centre's (sin, cos) of theta and its solid angle per unit of phi.
    rows: [(f64, f64, f64); MAX_SUBDIVISION as usize],
    /// (sin, cos) of theta at each block edge.
    edges_theta: [(f64, f64); BLOCKS as usize + 1],
    /// (sin, cos) of a sub-pixel's step in phi, and of half of it.
    step: (f64, f64),
    half: (f64, f64),
}

impl RowSampling {
    fn new(theta0: f64, dtheta: f64, dphi: f64, map: &Octahedral) -> Self {
        let theta1 = theta0 + dtheta;
        let widest =
            if (theta0..=theta1).contains(&(PI / 2.0)) { 1.0 } else { libm::sin(theta0).max(libm::sin(theta1)) };
        let s = subdivision(dtheta.max(dphi * widest), map);
        let blocks = if s >= BLOCKS { BLOCKS } else { 1 };
        let m = s.div_ceil(blocks);
        let s = m * blocks;
        let (sub_theta, sub_phi) = (dtheta / f64::from(s), dphi / f64::from(s));
        let mut rows = [(0.0, 0.0, 0.0); MAX_SUBDIVISION as usize];
        for (b, r) in rows.iter_mut().enumerate().take(s as usize) {
            let ta = theta0 + sub_theta * b as f64;
            let mid = ta + sub_theta * 0.5;
            *r = (libm::sin(mid), libm::cos(mid), libm::cos(ta) - libm::cos(ta + sub_theta));
        }
        let mut edges_theta = [(0.0, 0.0); BLOCKS as usize + 1];
        for (b, e) in edges_theta.iter_mut().enumerate().take(blocks as usize + 1) {
            let t = theta0 + sub_theta * f64::from(m) * b as f64;
            *e = (libm::sin(t), libm::cos(t));
        }
        let sincos = |a: f64| (libm::sin(a), libm::cos(a));
        Self {
            blocks: blocks as usize,
            m: m as usize,
            sub_phi,
            rows,
            edges_theta,
            step: sincos(sub_phi),
            half: sincos(sub_phi * 0.5),
        }
    }

    /// Splats radiance `l` of the pixel whose azimuth starts at `phi0`.
    fn splat_pixel(&self, out: &mut [[f32; 3]], locate: &impl Fn(DVec3) -> usize, phi0: f64, l: [f32; 3]) {
        let (blocks, m) = (self.blocks, self.m);
        let mut edges_phi = [(0.0, 0.0); BLOCKS as usize + 1];
        for (a, e) in edges_phi.iter_mut().enumerate().take(blocks + 1) {
            let p = phi0 + self.sub_phi * (m * a) as f64;
            *e = (libm::sin(p), libm::cos(p));
        }
        let at = |(st, ct): (f64, f64), (sp, cp): (f64, f64)| DVec3::new(st * cp, ct, st * sp);
        let mut corners = [[0usize; BLOCKS as usize + 1]; BLOCKS as usize + 1];
        for (b, line) in corners.iter_mut().enumerate().take(blocks + 1) {
            for (a, corner) in line.iter_mut().enumerate().take(blocks + 1) {
                *corner = locate(at(self.edges_theta[b], edges_phi[a]));
            }
        }
        let ((step_sin, step_cos), (half_sin, half_cos)) = (self.step, self.half);
        for bj in 0..blocks {
            for bi in 0..blocks {
                let texel = corners[bj][bi];
                let sub_rows = &self.rows[bj * m..(bj + 1) * m];
                if corners[bj][bi + 1] == texel && corners[bj + 1][bi] == texel && corners[bj + 1][bi + 1] == texel {
                    let weight = self.sub_phi * m as f64 * sub_rows.iter().map(|r| r.2).sum::<f64>();
                    splat_at(out, texel, l, weight);
                    continue;
                }
                // Sub-column centres from the block's edge by the angle-addition rule:
                // no trigonometric call per sub-pixel.
                let (sp, cp) = edges_phi[bi];
                let first = (sp * half_cos + cp * half_sin, cp * half_cos - sp * half_sin);
                for &(sin_theta, cos_theta, band) in sub_rows {
                    let (mut sin_phi, mut cos_phi) = first;
                    for _ in 0..m {
                        let dir = DVec3::new(sin_theta * cos_phi, cos_theta, sin_theta * sin_phi);
                        splat_at(out, locate(dir), l, self.sub_phi * band);
                        (sin_phi, cos_phi) =
                            (sin_phi * step_cos + cos_phi * step_sin, cos_phi * step_cos - sin_phi * step_sin);
                    }
                }
            }
        }
    }
}

/// Solid angle of the cube face rectangle `[0, x] x [0, y]` (face at distance 1).
fn cube_area(x: f64, y: f64) -> f64 {
    libm::atan2(x * y, libm::sqrt(x * x + y * y + 1.0))
}

/// Resamples a cubemap into the N x N octahedral map `out`; see [`resample_equirect`].
///
/// # Errors
///
/// [`Error::WrongLength`] when `out` is not N x N texels or `src.pixels` is not six
/// faces of `size x size` (or `size` is 0).
pub fn resample_cubemap(src: &Cubemap<'_>, rotation: Quat, n: u32, out: &mut [[f32; 3]]) -> Result<(), Error> {
    let map = check_output(out, n)?;
    let size = src.size as usize;
    let face_len = size.saturating_mul(size);
    if size == 0 || face_len.checked_mul(6) != Some(src.pixels.len()) {
        return Err(Error::WrongLength { expected: face_len.saturating_mul(6), actual: src.pixels.len() });
    }
    out.fill([0.0; 3]);
    let step = 2.0 / size as f64;
    let s = subdivision(step, &map);
    let sub = step / f64::from(s);
    for (face, pixels) in src.pixels.chunks_exact(face_len).enumerate() {
        for (index, &pixel) in pixels.iter().enumerate() {
            let l = radiance(pixel, face * face_len + index)?;
            if l == [0.0; 3] {
                continue;
            }
            let (u, v) = ((index % size) as f64 * step - 1.0, (index / size) as f64 * step - 1.0);
            for b in 0..s {
                let t0 = v + sub * f64::from(b);
                for a in 0..s {
                    let s0 = u + sub * f64::from(a);
                    let weight = cube_area(s0 + sub, t0 + sub) - cube_area(s0, t0 + sub) - cube_area(s0 + sub, t0)
                        + cube_area(s0, t0);
                    let dir = cube_direction(face, s0 + sub * 0.5, t0 + sub * 0.5);
                    splat(out, &map, rotation, dir, l, weight);
                }
            }
        }
    }
    finish(out, &map)
}

/// The energy `E_c = sum_t max(L_c,t, 0) dw_t` of each channel of an octahedral map:
/// its one definition (the light encoder's, which reads negative radiance as 0).
pub fn energy(texels: &[[f32; 3]], n: u32) -> [f64; 3] {
    let map = Octahedral::new(n);
    energy_with(texels, map.texel_count(), |index| map.solid_angle(index as u32 % map.n(), index as u32 / map.n()))
}

/// [`energy`] of the first `count` texels, with each texel's solid angle from
/// `solid_angle` (a table of them, say).
fn energy_with(texels: &[[f32; 3]], count: usize, solid_angle: impl Fn(usize) -> f64) -> [f64; 3] {
    let mut e = [0.0f64; 3];
    for (index, texel) in texels.iter().enumerate().take(count) {
        let w = solid_angle(index);
        for (acc, &c) in e.iter_mut().zip(texel) {
            *acc += f64::from(c.max(0.0)) * w;
        }
    }
    e
}

/// [`energy`], refused with [`Error::Overflow`] when a channel's does not fit in f32:
/// texels near f32's maximum each fit, their integral need not, and an infinite
/// energy would turn every normalized texel into 0 or NaN downstream.
///
/// # Errors
///
/// [`Error::Overflow`] when a channel's energy does not fit in f32.
pub fn checked_energy(texels: &[[f32; 3]], n: u32) -> Result<[f64; 3], Error> {
    checked(energy(texels, n))
}

/// [`checked_energy`] with the solid angles of a table (the light encoder's).
pub(crate) fn checked_energy_with(texels: &[[f32; 3]], solid_angles: &SolidAngles<'_>) -> Result<[f64; 3], Error> {
    checked(energy_with(texels, solid_angles.texel_count(), |index| solid_angles.get(index)))
}

fn checked(e: [f64; 3]) -> Result<[f64; 3], Error> {
    if e.iter().all(|&x| (x as f32).is_finite()) {
        Ok(e)
    } else {
        Err(Error::Overflow { what: "the environment's energy (sum of radiance x solid angle)" })
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use super::*;

    /// [`resample_equirect`] without blocks: every sub-pixel splatted by its centre.
    fn every_sub_pixel(src: &Equirect<'_>, rotation: Quat, n: u32) -> Vec<[f32; 3]> {
        let map = Octahedral::new(n);
        let mut out = vec![[0.0f32; 3]; map.texel_count()];
        let (w, h) = (src.width as usize, src.height as usize);
        let (dtheta, dphi) = (PI / h as f64, 2.0 * PI / w as f64);
        for (y, row) in src.pixels.chunks_exact(w).enumerate() {
            let (theta0, theta1) = (dtheta * y as f64, dtheta * (y + 1) as f64);
            let widest =
                if (theta0..=theta1).contains(&(PI / 2.0)) { 1.0 } else { libm::sin(theta0).max(libm::sin(theta1)) };
            let s = subdivision(dtheta.max(dphi * widest), &map);
            let s = if s >= BLOCKS { s.div_ceil(BLOCKS) * BLOCKS } else { s };
            let (sub_theta, sub_phi) = (dtheta / f64::from(s), dphi / f64::from(s));
            for (x, &l) in row.iter().enumerate() {
                for b in 0..s {
                    let ta = theta0 + sub_theta * f64::from(b);
                    for a in 0..s {
                        let phi = dphi * x as f64 + sub_phi * (f64::from(a) + 0.5);
                        let weight = sub_phi * (libm::cos(ta) - libm::cos(ta + sub_theta));
                        splat(&mut out, &map, rotation, equirect_direction(ta + sub_theta * 0.5, phi), l, weight);
                    }
                }
            }
        }
        finish(&mut out, &map).unwrap();
        out
    }

    /// The blocks change where no sub-pixel lands: every texel as splatting each
    /// sub-pixel gives it, to float rounding, rotated or not, at the N the bakes use.
    #[test]
    fn whole_blocks_give_what_every_sub_pixel_gives() {
        let (w, h) = (96u32, 48u32);
        let pixels: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [
                    1.0 + (x * 0.37).sin() * (y * 0.21).cos(),
                    0.5 + (i % 7) as f32 * 0.1,
                    if i == 1000 { 500.0 } else { 0.2 },
                ]
            })
            .collect();
        let src = Equirect { width: w, height: h, pixels: &pixels };
        for (n, rotation) in [(16, Quat::IDENTITY), (32, Quat::from_rotation_y(0.7)), (64, Quat::from_rotation_x(0.3))]
        {
            let mut fast = vec![[0.0f32; 3]; (n * n) as usize];
            resample_equirect(&src, rotation, n, &mut fast).unwrap();
            let slow = every_sub_pixel(&src, rotation, n);
            for (t, (a, b)) in fast.iter().zip(&slow).enumerate() {
                for c in 0..3 {
                    assert!(
                        (a[c] - b[c]).abs() <= 1e-4 * b[c].abs().max(1e-3),
                        "N = {n}, texel {t}: {a:?} against {b:?}"
                    );
                }
            }
        }
    }
}
