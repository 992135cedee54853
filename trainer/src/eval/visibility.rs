//! Candidate visibility codes for the sun term (issue 49): each vertex's visibility at
//! any direction from [`VISIBILITY_BYTES`] bytes, fitted to its transfer image. A
//! research stage, measured by `nbf eval --sun-term` and not yet in the blob
//! (docs/research/lights/README.md, "A sun term").
//!
//! A code is a profile over azimuth in elevation steps of `pi / 256` (0.7 degrees):
//! a horizon per azimuth (seen above it; a floor beside an object), or an occluded
//! band of elevations per azimuth (a floor under an overhang sees the sky below it
//! too), in the world's frame (Y up, azimuth `atan2(z, x)` as the sky's) or the
//! vertex normal's. Between sectors' centres a horizon's elevation is interpolated, a
//! band's visibility is.
//!
//! The fit: a texel's visibility is `T'_t / (n . m_t)` (the bit of a one-ray bake, the
//! share of rays that escaped otherwise), and it counts as much as it can light the
//! vertex, `(n . m_t) dw_t`. Per sector the code that misclassifies the least of that
//! weight is chosen exactly over every step: by prefix sums for a horizon, by the
//! largest-sum run (Kadane) for a band.

use std::f32::consts::{FRAC_PI_2, PI, TAU};

use glam::{Mat3, Vec3};

use crate::scene::bake::Bake;
use crate::scene::truth::{mean_directions, solid_angles};

/// Bytes of one vertex's code.
pub const VISIBILITY_BYTES: usize = 16;

/// Elevation steps over `[-pi / 2, pi / 2]`.
const ELEVATION_STEPS: usize = 256;

/// Below this cosine a texel barely lights the vertex, and its visibility, divided by
/// it, is noise.
const MIN_COSINE: f32 = 1e-3;

/// What each azimuth of a code holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// 16 azimuths, each the step `q` above which a direction is seen
    /// (`-pi / 2 + q pi / 256`; 0: seen everywhere).
    Horizon,
    /// 8 azimuths, each a pair `(low, high)` of steps: hidden from
    /// `-pi / 2 + low pi / 256` to `-pi / 2 + (high + 1) pi / 256` (`low > high`:
    /// seen everywhere).
    Bands,
}

/// Whose up the elevations are measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProfileFrame {
    /// The world's Y.
    World,
    /// The vertex normal, with glam's `any_orthonormal_pair` as X and Z.
    Normal,
}

/// A code's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VisibilityLayout {
    /// What each azimuth holds.
    pub profile: Profile,
    /// The frame.
    pub frame: ProfileFrame,
}

impl VisibilityLayout {
    /// Azimuth sectors.
    pub const fn azimuths(self) -> usize {
        match self.profile {
            Profile::Horizon => VISIBILITY_BYTES,
            Profile::Bands => VISIBILITY_BYTES / 2,
        }
    }

    /// How tables name it.
    pub fn name(self) -> String {
        let frame = match self.frame {
            ProfileFrame::World => "world",
            ProfileFrame::Normal => "normal's frame",
        };
        match self.profile {
            Profile::Horizon => format!("16 horizons, {frame}"),
            Profile::Bands => format!("8 bands, {frame}"),
        }
    }

    /// What takes a direction into the frame of a vertex with `normal`.
    fn frame_of(self, normal: Vec3) -> Mat3 {
        match self.frame {
            ProfileFrame::World => Mat3::IDENTITY,
            ProfileFrame::Normal => {
                let (x, z) = normal.any_orthonormal_pair();
                Mat3::from_cols(x, normal, z).transpose()
            }
        }
    }

    /// Visibility, 0 to 1, of direction `d` for a vertex with `normal` and `code`,
    /// each edge a ramp `2 softness` radians wide (0: a step).
    pub fn visibility(self, code: &[u8; VISIBILITY_BYTES], normal: Vec3, d: Vec3, softness: f32) -> f32 {
        let (elevation, azimuth) = elevation_azimuth(self.frame_of(normal) * d);
        let sectors = self.azimuths();
        // Between the centres of sectors k0 and k1, weight f on k1.
        let u = azimuth * (sectors as f32 / TAU) - 0.5;
        let f = u - u.floor();
        let k0 = (u.floor() as i32).rem_euclid(sectors as i32) as usize;
        let k1 = (k0 + 1) % sectors;
        let ramp = |x: f32| match softness > 0.0 {
            true => (0.5 + x / (2.0 * softness)).clamp(0.0, 1.0),
            false => f32::from(u8::from(x >= 0.0)),
        };
        match self.profile {
            Profile::Horizon => {
                let (h0, h1) = (step_elevation(code[k0].into()), step_elevation(code[k1].into()));
                ramp(elevation - (h0 + f * (h1 - h0)))
            }
            Profile::Bands => {
                let seen = |k: usize| {
                    let (low, high) = (code[2 * k], code[2 * k + 1]);
                    if low > high {
                        return 1.0;
                    }
                    let (a, b) = (step_elevation(low.into()), step_elevation(u32::from(high) + 1));
                    1.0 - ramp((elevation - a).min(b - elevation))
                };
                (1.0 - f) * seen(k0) + f * seen(k1)
            }
        }
    }
}

/// The elevation, in radians, where step `q` starts.
fn step_elevation(q: u32) -> f32 {
    -FRAC_PI_2 + q as f32 * (PI / ELEVATION_STEPS as f32)
}

/// The step that elevation `e` (radians) lies in.
fn elevation_step(e: f32) -> usize {
    (((e + FRAC_PI_2) * (ELEVATION_STEPS as f32 / PI)).max(0.0) as usize).min(ELEVATION_STEPS - 1)
}

/// Elevation and azimuth in `[0, 2 pi)` of a direction (need not be unit length).
fn elevation_azimuth(d: Vec3) -> (f32, f32) {
    let elevation = d.y.atan2((d.x * d.x + d.z * d.z).sqrt());
    let azimuth = d.z.atan2(d.x).rem_euclid(TAU);
    let finite = |x: f32| if x.is_finite() { x } else { 0.0 };
    (finite(elevation), finite(azimuth).min(TAU.next_down()))
}

/// The sector, of `sectors`, that azimuth `a` (radians, `[0, 2 pi)`) lies in.
fn azimuth_sector(a: f32, sectors: usize) -> usize {
    ((a * (sectors as f32 / TAU)).max(0.0) as usize).min(sectors - 1)
}

/// What fitting a layout at side N needs of each texel.
pub struct TexelProfile {
    layout: VisibilityLayout,
    /// Per texel, in the world's frame: its sector and elevation step.
    world_places: Vec<(u16, u8)>,
    mean_directions: Vec<Vec3>,
    solid_angles: Vec<f32>,
}

impl TexelProfile {
    /// For `layout` at side `n`.
    pub fn new(n: u32, layout: VisibilityLayout) -> Self {
        let mean_directions = mean_directions(n);
        let world_places = mean_directions.iter().map(|&m| place(m, layout.azimuths())).collect();
        Self { layout, world_places, mean_directions, solid_angles: solid_angles(n) }
    }

    /// The code of one vertex with `normal` and transfer image `row`.
    pub fn fit(&self, row: &[f32], normal: Vec3) -> [u8; VISIBILITY_BYTES] {
        let sectors = self.layout.azimuths();
        // Per sector and step: the weight seen and the weight hidden.
        let mut seen = vec![0.0f32; sectors * ELEVATION_STEPS];
        let mut hidden = vec![0.0f32; sectors * ELEVATION_STEPS];
        let frame = self.layout.frame_of(normal);
        for (t, &value) in row.iter().enumerate() {
            let cosine = normal.dot(self.mean_directions[t]);
            if cosine <= MIN_COSINE {
                continue;
            }
            let w = cosine * self.solid_angles[t];
            let v = (value / cosine).clamp(0.0, 1.0);
            let (sector, step) = match self.layout.frame {
                ProfileFrame::World => self.world_places[t],
                ProfileFrame::Normal => place(frame * self.mean_directions[t], sectors),
            };
            let at = sector as usize * ELEVATION_STEPS + step as usize;
            seen[at] += w * v;
            hidden[at] += w * (1.0 - v);
        }
        let mut code = [0u8; VISIBILITY_BYTES];
        for k in 0..sectors {
            let span = k * ELEVATION_STEPS..(k + 1) * ELEVATION_STEPS;
            let (seen, hidden) = (&seen[span.clone()], &hidden[span]);
            match self.layout.profile {
                Profile::Horizon => code[k] = best_horizon(seen, hidden),
                Profile::Bands => (code[2 * k], code[2 * k + 1]) = best_band(seen, hidden),
            }
        }
        code
    }
}

/// Direction `d`'s sector of `sectors` and its elevation step.
fn place(d: Vec3, sectors: usize) -> (u16, u8) {
    let (e, a) = elevation_azimuth(d);
    (azimuth_sector(a, sectors) as u16, elevation_step(e) as u8)
}

/// The step `q` that misclassifies the least: what is seen below it and what is
/// hidden at or above it.
fn best_horizon(seen: &[f32], hidden: &[f32]) -> u8 {
    // Step 0 hides nothing: everything hidden is an error.
    let mut cost: f32 = hidden.iter().sum();
    let (mut best, mut best_cost) = (0usize, cost);
    for q in 1..seen.len() {
        // Step q - 1 goes below the horizon.
        cost += seen[q - 1] - hidden[q - 1];
        if cost < best_cost {
            (best, best_cost) = (q, cost);
        }
    }
    best as u8
}

/// The run of steps whose hiding gains the most (hidden minus seen weight), or the
/// empty band `(255, 0)` where none gains.
fn best_band(seen: &[f32], hidden: &[f32]) -> (u8, u8) {
    let (mut best, mut best_gain) = ((255u8, 0u8), 0.0f32);
    let (mut start, mut run) = (0usize, 0.0f32);
    for q in 0..seen.len() {
        if run <= 0.0 {
            (start, run) = (q, 0.0);
        }
        run += hidden[q] - seen[q];
        if run > best_gain {
            (best, best_gain) = ((start as u8, q as u8), run);
        }
    }
    best
}

/// The code of every vertex of `scene` in `layout`.
pub fn fit_scene(scene: &Bake, layout: VisibilityLayout) -> anyhow::Result<Vec<[u8; VISIBILITY_BYTES]>> {
    let profile = TexelProfile::new(scene.info().settings.resolution, layout);
    let rows = scene.rows()?;
    scene.par_map_rows(|r, row| profile.fit(row, rows.normal(r)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direction(elevation_degrees: f32, azimuth_degrees: f32) -> Vec3 {
        let (e, a) = (elevation_degrees.to_radians(), azimuth_degrees.to_radians());
        Vec3::new(e.cos() * a.cos(), e.sin(), e.cos() * a.sin())
    }

    const HORIZON: VisibilityLayout = VisibilityLayout { profile: Profile::Horizon, frame: ProfileFrame::World };
    const BANDS: VisibilityLayout = VisibilityLayout { profile: Profile::Bands, frame: ProfileFrame::World };

    #[test]
    fn a_horizon_hides_what_is_below_it_and_a_band_only_itself() {
        let code = [elevation_step(20f32.to_radians()) as u8; VISIBILITY_BYTES];
        for azimuth in [0.0, 33.0, 200.0, 359.0] {
            let at = |e: f32, softness: f32| HORIZON.visibility(&code, Vec3::Y, direction(e, azimuth), softness);
            assert_eq!((at(25.0, 0.0), at(15.0, 0.0)), (1.0, 0.0));
            assert!((0.2..0.8).contains(&at(20.0, 0.1)));
        }
        let (low, high) = (elevation_step(10f32.to_radians()) as u8, elevation_step(30f32.to_radians()) as u8);
        let band: [u8; VISIBILITY_BYTES] = std::array::from_fn(|i| if i % 2 == 0 { low } else { high });
        let at = |e: f32| BANDS.visibility(&band, Vec3::Y, direction(e, 100.0), 0.0);
        assert_eq!((at(5.0), at(20.0), at(40.0)), (1.0, 0.0, 1.0));
        let empty: [u8; VISIBILITY_BYTES] = std::array::from_fn(|i| if i % 2 == 0 { 255 } else { 0 });
        assert_eq!(BANDS.visibility(&empty, Vec3::Y, direction(20.0, 100.0), 0.0), 1.0);
        // In the normal's frame, a horizon at 0 is the tangent plane.
        let tilted = VisibilityLayout { frame: ProfileFrame::Normal, ..HORIZON };
        let flat = [elevation_step(0.0) as u8; VISIBILITY_BYTES];
        assert_eq!(tilted.visibility(&flat, Vec3::X, Vec3::new(1.0, 0.9, 0.0).normalize(), 0.0), 1.0);
        assert_eq!(tilted.visibility(&flat, Vec3::X, Vec3::new(-0.1, 1.0, 0.0).normalize(), 0.0), 0.0);
    }

    #[test]
    fn any_direction_gives_a_visibility() {
        let code = [7u8; VISIBILITY_BYTES];
        for d in [Vec3::ZERO, Vec3::Y, -Vec3::Y, Vec3::splat(f32::NAN), Vec3::splat(f32::INFINITY)] {
            for layout in [HORIZON, BANDS] {
                let v = layout.visibility(&code, Vec3::Y, d, 0.01);
                assert!((0.0..=1.0).contains(&v), "{d} {v}");
            }
        }
    }

    #[test]
    fn a_horizon_and_a_band_are_fitted_where_they_are() {
        let n = 64;
        // An up-facing vertex that sees the sky above 30 degrees towards +x (azimuths
        // -60 to 60) and above 0 elsewhere; another under an overhang that hides 40 to
        // 70 degrees at every azimuth.
        let truth_horizon = |d: Vec3| {
            let (e, a) = elevation_azimuth(d);
            let toward_x = !(std::f32::consts::FRAC_PI_3..=5.0 * std::f32::consts::FRAC_PI_3).contains(&a);
            e > if toward_x { 30f32.to_radians() } else { 0.0 }
        };
        let truth_band = |d: Vec3| {
            let e = elevation_azimuth(d).0;
            !(40f32.to_radians()..70f32.to_radians()).contains(&e) && e > 0.0
        };
        let image = |seen: &dyn Fn(Vec3) -> bool| -> Vec<f32> {
            mean_directions(n)
                .iter()
                .map(|&m| if seen(m.normalize()) { Vec3::Y.dot(m).max(0.0) } else { 0.0 })
                .collect()
        };
        let check = |layout: VisibilityLayout, seen: &dyn Fn(Vec3) -> bool| {
            // A sector's width: where an edge across azimuths is resolved.
            let sector = 360.0 / layout.azimuths() as f32;
            let code = TexelProfile::new(n, layout).fit(&image(seen), Vec3::Y);
            let (mut wrong, mut total) = (0, 0);
            for e in (2..88).step_by(3) {
                for a in (0..360).step_by(7) {
                    let (e, a) = (e as f32, a as f32);
                    // Away from the edges, which a step and a sector blur.
                    let near_edge = [(-4.0, 0.0), (4.0, 0.0), (0.0, -sector), (0.0, sector)]
                        .iter()
                        .any(|&(de, da)| seen(direction(e + de, a + da)) != seen(direction(e, a)));
                    if !near_edge {
                        total += 1;
                        let v = layout.visibility(&code, Vec3::Y, direction(e, a), 0.0);
                        wrong += usize::from((v > 0.5) != seen(direction(e, a)));
                    }
                }
            }
            assert!(total > 500 && wrong == 0, "{layout:?}: {wrong} of {total} wrong, code {code:?}");
        };
        check(HORIZON, &truth_horizon);
        check(BANDS, &truth_band);
        check(BANDS, &truth_horizon);
    }

    #[test]
    fn the_least_misclassified_step_is_chosen() {
        // Seen from step 3 up, one stray seen texel at step 1.
        let seen = [0.0, 0.2, 0.0, 1.0, 1.0, 1.0];
        let hidden = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        assert_eq!(best_horizon(&seen, &hidden), 3);
        assert_eq!(best_band(&seen, &hidden), (0, 2));
        assert_eq!(best_band(&[1.0; 4], &[0.0; 4]), (255, 0));
    }
}
