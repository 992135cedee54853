//! Resampling an engine's environment (equirectangular or cubemap) into the
//! octahedral map, with area filtering and an optional rotation.
//!
//! Each source pixel is split into sub-pixels no larger than 1/32 of an
//! octahedral texel; each sub-pixel's radiance times its exact solid angle is added to
//! the texel its centre falls in, and each texel is divided by its own exact solid
//! angle. Energy `sum L dw` is therefore kept exactly (a sun keeps its energy
//! however small it is), which point sampling cannot promise.

use core::f64::consts::PI;

use glam::{DVec3, Quat};

use crate::error::Error;
use crate::octahedral::Octahedral;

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
/// larger than 1/32 of an octahedral texel: coarser splats alias visibly (7% error
/// per texel along the horizon at 1/4, 2% at 1/32, on a constant map).
fn subdivision(extent: f64, map: &Octahedral) -> u32 {
    let texel = 2.0 * libm::sqrt(PI) / f64::from(map.n());
    libm::ceil(extent * 32.0 / texel).clamp(1.0, 16.0) as u32
}

fn radiance(pixel: [f32; 3], at: usize) -> Result<[f32; 3], Error> {
    if pixel.iter().all(|c| c.is_finite()) {
        Ok(pixel.map(|c| c.max(0.0)))
    } else {
        Err(Error::NonFiniteTexel { index: at })
    }
}

fn splat(out: &mut [[f32; 3]], map: &Octahedral, rotation: Quat, dir: DVec3, l: [f32; 3], weight: f64) {
    let d = rotation * dir.as_vec3();
    if let Some(texel) = out.get_mut(map.index_of(d)) {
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
pub fn resample_equirect(src: &Equirect<'_>, rotation: Quat, n: u32, out: &mut [[f32; 3]]) -> Result<(), Error> {
    let map = check_output(out, n)?;
    let (w, h) = (src.width as usize, src.height as usize);
    if w == 0 || h == 0 || w.checked_mul(h) != Some(src.pixels.len()) {
        return Err(Error::WrongLength { expected: w.saturating_mul(h), actual: src.pixels.len() });
    }
    out.fill([0.0; 3]);
    let (dtheta, dphi) = (PI / h as f64, 2.0 * PI / w as f64);
    for (y, row) in src.pixels.chunks_exact(w).enumerate() {
        let (theta0, theta1) = (dtheta * y as f64, dtheta * (y + 1) as f64);
        let widest =
            if (theta0..=theta1).contains(&(PI / 2.0)) { 1.0 } else { libm::sin(theta0).max(libm::sin(theta1)) };
        let s = subdivision(dtheta.max(dphi * widest), &map);
        let (sub_theta, sub_phi) = (dtheta / f64::from(s), dphi / f64::from(s));
        for (x, &pixel) in row.iter().enumerate() {
            let l = radiance(pixel, y * w + x)?;
            if l == [0.0; 3] {
                continue;
            }
            for b in 0..s {
                let ta = theta0 + sub_theta * f64::from(b);
                let tb = ta + sub_theta;
                let weight = sub_phi * (libm::cos(ta) - libm::cos(tb));
                for a in 0..s {
                    let phi = dphi * x as f64 + sub_phi * (f64::from(a) + 0.5);
                    splat(out, &map, rotation, equirect_direction((ta + tb) * 0.5, phi), l, weight);
                }
            }
        }
    }
    finish(out, &map)
}

/// Solid angle of the cube face rectangle `[0, x] x [0, y]` (face at distance 1).
fn cube_area(x: f64, y: f64) -> f64 {
    libm::atan2(x * y, libm::sqrt(x * x + y * y + 1.0))
}

/// Resamples a cubemap into the N x N octahedral map `out`; see [`resample_equirect`].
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
    let mut e = [0.0f64; 3];
    for (index, texel) in texels.iter().enumerate().take(map.texel_count()) {
        let w = map.solid_angle(index as u32 % map.n(), index as u32 / map.n());
        for (acc, &c) in e.iter_mut().zip(texel) {
            *acc += f64::from(c.max(0.0)) * w;
        }
    }
    e
}

/// [`energy`], refused with [`Error::Overflow`] when a channel's does not fit in f32:
/// texels near f32's maximum each fit, their integral need not, and an infinite
/// energy would turn every normalized texel into 0 or NaN downstream.
pub fn checked_energy(texels: &[[f32; 3]], n: u32) -> Result<[f64; 3], Error> {
    let e = energy(texels, n);
    if e.iter().all(|&x| (x as f32).is_finite()) {
        Ok(e)
    } else {
        Err(Error::Overflow { what: "the environment's energy (sum of radiance x solid angle)" })
    }
}
