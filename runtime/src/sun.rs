//! The sun apart from the rest of the light: found in an octahedral map by one
//! documented rule, removed from it, its direction and energy kept, so that it can be
//! shaded by each vertex's visibility at its direction and the rest of the light,
//! smooth now, by the transfer code (issue 49's sun term; the trainer measures
//! candidate visibility codes with `nbf eval --sun-term`, none is in the blob yet).
//!
//! **The rule.** The sun is the brightest texel (by luminance) and every texel within
//! [`SUN_CAP_TEXELS`] texel widths of its direction. What it holds above the light
//! around it (the mean radiance of the ring out to twice that angle, per channel) is
//! the sun's energy, and its luminance-weighted direction the sun's. It is a sun only
//! when that energy is at least [`MIN_SUN_SHARE`] of the map's luminous energy: a
//! map without a compact bright region is left as it is, and shaded as before. Its
//! texels are then clipped to the ring's radiance, so that the map keeps exactly the
//! energy not given to the sun.

use glam::Vec3;

use crate::Error;
use crate::octahedral::SolidAngles;

/// The sun's cap radius, in texel widths (`sqrt(4 pi) / N` radians each): 3.2
/// degrees at N = 128, wide enough for `nbf sky`'s disc resampled into a texel and
/// its neighbours, narrow enough to leave the circumsolar sky to the map.
pub const SUN_CAP_TEXELS: f32 = 2.0;

/// The least share of the map's luminous energy a sun holds.
pub const MIN_SUN_SHARE: f32 = 0.2;

/// A sun found in a map: what the map no longer holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SunLight {
    /// Unit direction towards it.
    pub direction: Vec3,
    /// `sum L dw` per channel taken from the map.
    pub energy: [f32; 3],
}

/// Luminance of linear sRGB (Rec. 709).
fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// Finds the sun of the octahedral map `texels` (side `N` of `solid_angles`) by the
/// rule of this module, removes it from `texels` and returns it; `None`, and `texels`
/// untouched, when the map has none.
///
/// # Errors
///
/// [`Error::WrongLength`] when `texels` is not `N^2` long, [`Error::NonFiniteTexel`]
/// for a NaN or infinite texel.
pub fn split_sun(texels: &mut [[f32; 3]], solid_angles: &SolidAngles<'_>) -> Result<Option<SunLight>, Error> {
    let count = solid_angles.texel_count();
    if texels.len() != count {
        return Err(Error::WrongLength { expected: count, actual: texels.len() });
    }
    let n = libm::sqrt(count as f64) as u32;
    let (mut brightest, mut peak, mut total) = (0usize, f32::NEG_INFINITY, 0.0f64);
    for (index, texel) in texels.iter().enumerate() {
        if texel.iter().any(|c| !c.is_finite()) {
            return Err(Error::NonFiniteTexel { index });
        }
        let l = luminance(texel.map(|c| c.max(0.0)));
        total += f64::from(l) * solid_angles.get(index);
        if l > peak {
            (brightest, peak) = (index, l);
        }
    }
    if total <= 0.0 {
        return Ok(None);
    }
    let centre = texel_point(n, brightest).normalize();
    let cap = SUN_CAP_TEXELS * libm::sqrtf(4.0 * core::f32::consts::PI) / n as f32;
    let (cos_cap, cos_ring) = (libm::cosf(cap), libm::cosf(2.0 * cap));
    // One pass for the ring's mean radiance, per channel, and the cap's texels.
    let (mut ring, mut ring_weight) = ([0.0f64; 3], 0.0f64);
    let mut in_cap = heapless::Vec::<(u32, Vec3), MAX_CAP_TEXELS>::new();
    for (index, texel) in texels.iter().enumerate() {
        let p = texel_point(n, index);
        let (along, length) = (p.dot(centre), p.length());
        if along < cos_ring * length {
            continue;
        }
        let d = p / length;
        if along >= cos_cap * length {
            if in_cap.push((index as u32, d)).is_err() {
                // Never at the sides the runtime takes; a cap this full is no sun.
                return Ok(None);
            }
        } else {
            let w = solid_angles.get(index);
            for k in 0..3 {
                ring[k] += f64::from(texel[k].max(0.0)) * w;
            }
            ring_weight += w;
        }
    }
    let around = ring.map(|r| if ring_weight > 0.0 { (r / ring_weight) as f32 } else { 0.0 });
    let (mut energy, mut moment) = ([0.0f64; 3], Vec3::ZERO);
    for &(index, d) in &in_cap {
        let w = solid_angles.get(index as usize);
        let excess: [f32; 3] = core::array::from_fn(|k| (texels[index as usize][k] - around[k]).max(0.0));
        for k in 0..3 {
            energy[k] += f64::from(excess[k]) * w;
        }
        moment += d * (luminance(excess) * w as f32);
    }
    let energy = energy.map(|e| e as f32);
    if f64::from(luminance(energy)) < f64::from(MIN_SUN_SHARE) * total {
        return Ok(None);
    }
    for &(index, _) in &in_cap {
        let texel = &mut texels[index as usize];
        for k in 0..3 {
            texel[k] -= (texel[k] - around[k]).max(0.0);
        }
    }
    let direction = moment.try_normalize().unwrap_or(centre);
    Ok(Some(SunLight { direction, energy }))
}

/// The most texels a cap holds: it covers about `4 pi` texels' worth of solid angle,
/// and the octahedral map's texels differ in size by less than 4x.
const MAX_CAP_TEXELS: usize = 128;

/// The point of the octahedron `|x| + |y| + |z| = 1` at the centre of texel `index`:
/// [`crate::octahedral::Octahedral::texel_direction`] before its normalization, in f32.
fn texel_point(n: u32, index: usize) -> Vec3 {
    let (i, j) = (index as u32 % n, index as u32 / n);
    let px = (i as f32 + 0.5) / n as f32 * 2.0 - 1.0;
    let pz = (j as f32 + 0.5) / n as f32 * 2.0 - 1.0;
    let y = 1.0 - px.abs() - pz.abs();
    if y >= 0.0 {
        Vec3::new(px, y, pz)
    } else {
        Vec3::new((1.0 - pz.abs()) * px.signum(), y, (1.0 - px.abs()) * pz.signum())
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::{vec, vec::Vec};

    use super::*;
    use crate::octahedral::Octahedral;

    fn sky_with_sun(n: u32, sun: Vec3, sun_energy: f32) -> Vec<[f32; 3]> {
        let map = Octahedral::new(n);
        let mut texels: Vec<[f32; 3]> = (0..n * n)
            .map(|t| if map.texel_direction(t % n, t / n).y > 0.0 { [1.0, 1.5, 2.0] } else { [0.1; 3] })
            .collect();
        let at = map.index_of(sun);
        let w = map.solid_angle(at as u32 % n, at as u32 / n) as f32;
        for c in &mut texels[at] {
            *c += sun_energy / w;
        }
        texels
    }

    #[test]
    fn a_sun_is_found_where_it_is_and_removed_whole() {
        let n = 64;
        let mut buffer = vec![0.0f32; 32 * 32];
        let angles = SolidAngles::new(Octahedral::new(n), &mut buffer);
        let sun = Vec3::new(0.3, 0.2, -0.9).normalize();
        let mut texels = sky_with_sun(n, sun, 20.0);
        let before = crate::resample::energy(&texels, n);
        let found = split_sun(&mut texels, &angles).unwrap().expect("a sun");
        let after = crate::resample::energy(&texels, n);
        assert!(found.direction.dot(sun) > libm::cosf(2f32.to_radians()), "{found:?}");
        for c in 0..3 {
            assert!((found.energy[c] - 20.0).abs() < 0.05, "{found:?}");
            assert!(((before[c] - after[c]) as f32 - found.energy[c]).abs() < 1e-3 * before[c] as f32);
        }
    }

    #[test]
    fn a_map_without_a_sun_is_left_as_it_is() {
        let n = 32;
        let mut buffer = vec![0.0f32; 16 * 16];
        let angles = SolidAngles::new(Octahedral::new(n), &mut buffer);
        // A sun of 1% of the sky's energy is not one.
        let mut texels = sky_with_sun(n, Vec3::new(0.0, 0.5, 1.0).normalize(), 0.07);
        let copy = texels.clone();
        assert_eq!(split_sun(&mut texels, &angles).unwrap(), None);
        assert_eq!(texels, copy);
        let mut black = vec![[0.0f32; 3]; 32 * 32];
        assert_eq!(split_sun(&mut black, &angles).unwrap(), None);
    }

    #[test]
    fn texel_points_are_the_maps_directions() {
        for n in [1, 7, 32] {
            let map = Octahedral::new(n);
            for index in 0..(n * n) as usize {
                let (i, j) = (index as u32 % n, index as u32 / n);
                let d = texel_point(n, index).normalize();
                assert!(d.dot(map.texel_direction(i, j)) > 1.0 - 1e-6, "{n} {index}");
            }
        }
    }

    #[test]
    fn bad_maps_are_refused() {
        let mut buffer = vec![0.0f32; 16 * 16];
        let angles = SolidAngles::new(Octahedral::new(32), &mut buffer);
        assert!(matches!(split_sun(&mut [[0.0; 3]; 10], &angles), Err(Error::WrongLength { .. })));
        let mut texels = vec![[1.0f32; 3]; 32 * 32];
        texels[5][1] = f32::NAN;
        assert_eq!(split_sun(&mut texels, &angles), Err(Error::NonFiniteTexel { index: 5 }));
    }
}
