//! A clear sky with a sun, for time of day: Preetham, Shirley and Smits, "A Practical
//! Analytic Model for Daylight" (SIGGRAPH 1999), with the sun as a disc of its real
//! angular size whose radiance is the extraterrestrial sun's through the same
//! atmosphere (Rayleigh and aerosol extinction over the relative optical mass).
//!
//! Units are kcd/m² (the paper's zenith luminance), in linear sRGB (Rec. 709
//! primaries, white of luminance 1). The ground below the horizon is a Lambertian
//! plane of the given albedo, lit by the sky and the sun above it.
//!
//! An engine evaluates the sky straight into the octahedral map every frame
//! ([`Sky::octahedral_into`], no equirectangular image in between); the trainer's
//! `nbf sky` writes the same model as an .hdr.

use core::f64::consts::PI;

use glam::{DVec3, Vec2, Vec3};

use crate::error::Error;
use crate::fast_math;
use crate::octahedral::Octahedral;

/// Angular radius of the sun's disc seen from the Earth, mean over the year (0.2666
/// degrees).
pub const SUN_ANGULAR_RADIUS: f64 = 0.004_653;

/// Illuminance of the sun outside the atmosphere, in klx (the solar illuminance
/// constant, Darula, Kittler and Gueymard 2005: 128 to 134 klx).
pub const SUN_ILLUMINANCE_EXTRATERRESTRIAL: f64 = 128.0;

/// The sky's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkyParams {
    /// Sun elevation above the horizon, degrees, 0 to 90.
    pub elevation_degrees: f32,
    /// Sun azimuth, degrees, from +X towards +Z: the sun lies towards
    /// `(cos e cos a, sin e, cos e sin a)`.
    pub azimuth_degrees: f32,
    /// Atmospheric turbidity, 1.7 (very clear) to 10 (hazy); 2 to 3 is a clear day.
    pub turbidity: f32,
    /// Albedo of the ground below the horizon, 0 to 1.
    pub ground_albedo: f32,
}

impl Default for SkyParams {
    fn default() -> Self {
        Self { elevation_degrees: 30.0, azimuth_degrees: 0.0, turbidity: 3.0, ground_albedo: 0.2 }
    }
}

/// The sun's disc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sun {
    /// Unit direction towards its centre.
    pub direction: Vec3,
    /// Radiance of the disc (uniform, no limb darkening), kcd/m², linear sRGB.
    pub radiance: [f32; 3],
    /// Solid angle of the disc, steradians.
    pub solid_angle: f64,
}

impl Sun {
    /// `sum L dw` of the disc per channel: what a resampler must keep.
    pub fn energy(&self) -> [f64; 3] {
        self.radiance.map(|l| f64::from(l) * self.solid_angle)
    }
}

/// Perez et al.'s sky luminance distribution's five coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Perez([f64; 5]);

impl Perez {
    fn linear(t: f64, rows: [[f64; 2]; 5]) -> Self {
        Self(rows.map(|[a, b]| a * t + b))
    }

    /// `F(theta, gamma)` from `cos theta` (view zenith), `gamma` (angle to the sun)
    /// and its cosine (the caller has it: no `cos` per channel and sample).
    fn f(&self, cos_theta: f64, gamma: f64, cos_gamma: f64) -> f64 {
        let [a, b, c, d, e] = self.0;
        (1.0 + a * libm::exp(b / cos_theta.max(0.01))) * (1.0 + c * libm::exp(d * gamma) + e * cos_gamma * cos_gamma)
    }
}

/// One channel of the sky: zenith value over `F(0, theta_s)`, and the distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Channel {
    perez: Perez,
    scale: f64,
}

impl Channel {
    fn new(perez: Perez, zenith: f64, sun_zenith: f64) -> Self {
        Self { perez, scale: zenith / perez.f(1.0, sun_zenith, libm::cos(sun_zenith)) }
    }
}

/// The three channels (luminance, chromaticity x and y) in f32, evaluated together
/// by [`fast_math`]: what each of a frame's N^2 directions costs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Distributions {
    /// Each channel's Perez coefficients A to E.
    perez: [[f32; 5]; 3],
    /// Each channel's zenith value over `F(0, theta_s)`.
    scale: [f32; 3],
}

impl Distributions {
    fn new(channels: [Channel; 3]) -> Self {
        Self { perez: channels.map(|c| c.perez.0.map(|v| v as f32)), scale: channels.map(|c| c.scale as f32) }
    }

    /// Each channel's value at `L` directions' view zenith cosines `cos_theta` and
    /// angles `gamma` to the sun (with their cosines): `values[channel][lane]`.
    #[inline(always)]
    fn at<const L: usize>(&self, cos_theta: &[f32; L], gamma: &[f32; L], cos_gamma: &[f32; L]) -> [[f32; L]; 3] {
        let mut values = [[0.0f32; L]; 3];
        for (k, channel) in values.iter_mut().enumerate() {
            let ([a, b, c, d, e], scale) = (self.perez[k], self.scale[k]);
            for l in 0..L {
                let (inverse_cos_theta, cos2_gamma) = (1.0 / cos_theta[l].max(0.01), cos_gamma[l] * cos_gamma[l]);
                channel[l] = scale
                    * (1.0 + a * fast_math::exp(b * inverse_cos_theta))
                    * (1.0 + c * fast_math::exp(d * gamma[l]) + e * cos2_gamma);
            }
        }
        values
    }
}

/// Directions the octahedral map evaluates together: a loop over lanes that the
/// compiler turns into vector code (docs/results/runtime.md, "Time of day: sky to light").
const LANES: usize = 8;

/// A Preetham sky with its sun and ground, ready to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sky {
    params: SkyParams,
    sun_direction: Vec3,
    distributions: Distributions,
    sun: Sun,
    ground: [f32; 3],
}

fn in_range(v: f32, lo: f32, hi: f32) -> bool {
    v.is_finite() && (lo..=hi).contains(&v)
}

impl Sky {
    /// The sky of `params`; parameters outside their documented ranges are refused.
    ///
    /// # Errors
    ///
    /// [`Error::OutOfRange`] for a sun elevation outside 0 to 90 degrees, an azimuth
    /// outside -360 to 360, a turbidity outside 1.7 to 10 or a ground albedo outside 0
    /// to 1.
    pub fn new(params: SkyParams) -> Result<Self, Error> {
        if !in_range(params.elevation_degrees, 0.0, 90.0) {
            return Err(Error::OutOfRange { what: "sun elevation (0 to 90 degrees)" });
        }
        if !in_range(params.azimuth_degrees, -360.0, 360.0) {
            return Err(Error::OutOfRange { what: "sun azimuth (-360 to 360 degrees)" });
        }
        if !in_range(params.turbidity, 1.7, 10.0) {
            return Err(Error::OutOfRange { what: "turbidity (1.7 to 10)" });
        }
        if !in_range(params.ground_albedo, 0.0, 1.0) {
            return Err(Error::OutOfRange { what: "ground albedo (0 to 1)" });
        }
        let t = f64::from(params.turbidity);
        let elevation = f64::from(params.elevation_degrees).to_radians();
        let azimuth = f64::from(params.azimuth_degrees).to_radians();
        let sun_direction = DVec3::new(
            libm::cos(elevation) * libm::cos(azimuth),
            libm::sin(elevation),
            libm::cos(elevation) * libm::sin(azimuth),
        );
        let theta_s = PI / 2.0 - elevation;

        // Appendix A.2 of the paper: zenith luminance (kcd/m²) and chromaticity.
        let chi = (4.0 / 9.0 - t / 120.0) * (PI - 2.0 * theta_s);
        let zenith_luminance = ((4.0453 * t - 4.9710) * libm::tan(chi) - 0.2155 * t + 2.4192).max(0.0);
        let cubic = |m: [[f64; 4]; 3]| {
            let th = [theta_s * theta_s * theta_s, theta_s * theta_s, theta_s, 1.0];
            let tt = [t * t, t, 1.0];
            (0..3).map(|r| tt[r] * (0..4).map(|c| m[r][c] * th[c]).sum::<f64>()).sum::<f64>()
        };
        let zenith_x = cubic([
            [0.00166, -0.00375, 0.00209, 0.0],
            [-0.02903, 0.06377, -0.03202, 0.00394],
            [0.11693, -0.21196, 0.06052, 0.25886],
        ]);
        let zenith_y = cubic([
            [0.00275, -0.00610, 0.00317, 0.0],
            [-0.04214, 0.08970, -0.04153, 0.00516],
            [0.15346, -0.26756, 0.06670, 0.26688],
        ]);
        let luminance = Channel::new(
            Perez::linear(
                t,
                [[0.1787, -1.4630], [-0.3554, 0.4275], [-0.0227, 5.3251], [0.1206, -2.5771], [-0.0670, 0.3703]],
            ),
            zenith_luminance,
            theta_s,
        );
        let chroma_x = Channel::new(
            Perez::linear(
                t,
                [[-0.0193, -0.2592], [-0.0665, 0.0008], [-0.0004, 0.2125], [-0.0641, -0.8989], [-0.0033, 0.0452]],
            ),
            zenith_x,
            theta_s,
        );
        let chroma_y = Channel::new(
            Perez::linear(
                t,
                [[-0.0167, -0.2608], [-0.0950, 0.0092], [-0.0079, 0.2102], [-0.0441, -1.6537], [-0.0109, 0.0529]],
            ),
            zenith_y,
            theta_s,
        );
        let sun = sun_disc(sun_direction, theta_s, t);
        let distributions = Distributions::new([luminance, chroma_x, chroma_y]);
        let mut sky = Self { params, sun_direction: sun_direction.as_vec3(), distributions, sun, ground: [0.0; 3] };
        let irradiance = sky.horizontal_illuminance();
        sky.ground = irradiance.map(|e| (e * f64::from(params.ground_albedo) / PI) as f32);
        Ok(sky)
    }

    /// Its parameters.
    pub fn params(&self) -> SkyParams {
        self.params
    }

    /// The sun's disc.
    pub fn sun(&self) -> Sun {
        self.sun
    }

    /// The same sky with a black sun disc (its light still on the ground): for engines
    /// that light the sun apart from the sky.
    pub fn without_sun(mut self) -> Self {
        self.sun.radiance = [0.0; 3];
        self
    }

    /// Radiance of the ground seen from above it.
    pub fn ground(&self) -> [f32; 3] {
        self.ground
    }

    /// Radiance towards direction `d` (any length), the sun's disc excluded: the sky
    /// above the horizon, the ground below.
    pub fn radiance(&self, d: Vec3) -> [f32; 3] {
        let d = d.normalize_or_zero();
        if d.y < 0.0 {
            return self.ground;
        }
        self.sky_radiance(&[d])[0]
    }

    /// [`Self::radiance`] at the octahedral map's sample points `p` (of the square):
    /// the horizon runs along texel diagonals, where a grid puts points; those see
    /// half sky, half ground, or the sky would get more than its share of every
    /// horizon texel.
    fn texel_samples(&self, p: &[Vec2; LANES]) -> [[f32; 3]; LANES] {
        const HORIZON: f32 = 1e-5;
        // Below the horizon by the unfolded point's height, which is at most the
        // direction's: half the map's chunks need no direction.
        if p.iter().all(|p| 1.0 - p.x.abs() - p.y.abs() < -HORIZON) {
            return [self.ground; LANES];
        }
        let d = p.map(Octahedral::decode);
        let towards: [Vec3; LANES] = core::array::from_fn(|l| {
            if d[l].y.abs() > HORIZON { d[l] } else { Vec3::new(d[l].x, 0.0, d[l].z).normalize_or_zero() }
        });
        let sky = self.sky_radiance(&towards);
        core::array::from_fn(|l| match d[l].y {
            y if y > HORIZON => sky[l],
            y if y < -HORIZON => self.ground,
            _ => core::array::from_fn(|c| 0.5 * (sky[l][c] + self.ground[c])),
        })
    }

    /// The sky towards `L` unit directions `d` above the horizon.
    #[inline(always)]
    fn sky_radiance<const L: usize>(&self, d: &[Vec3; L]) -> [[f32; 3]; L] {
        let (mut cos_theta, mut gamma, mut cos_gamma) = ([0.0f32; L], [0.0f32; L], [0.0f32; L]);
        for l in 0..L {
            cos_theta[l] = d[l].y;
            cos_gamma[l] = d[l].dot(self.sun_direction).clamp(-1.0, 1.0);
            gamma[l] = fast_math::acos(cos_gamma[l]);
        }
        let [luminance, x, y] = self.distributions.at(&cos_theta, &gamma, &cos_gamma);
        let mut out = [[0.0f32; 3]; L];
        for l in 0..L {
            let (luminance, x, y) = (luminance[l].max(0.0), x[l], y[l]);
            let rgb = xyz_to_srgb([x * luminance / y, luminance, (1.0 - x - y) * luminance / y]);
            out[l] = if luminance > 0.0 && y > 1e-6 { rgb } else { [0.0; 3] };
        }
        out
    }

    /// Illuminance on the horizontal ground from the sky and the sun, per channel:
    /// the sky by a midpoint rule in (cos theta, phi), the sun exactly.
    pub fn horizontal_illuminance(&self) -> [f64; 3] {
        // Within 1% of a rule of 64 times the points (tested): enough for the ground.
        self.horizontal_illuminance_by(24, 48)
    }

    fn horizontal_illuminance_by(&self, rings: usize, sectors: usize) -> [f64; 3] {
        let mut e = [0.0f64; 3];
        let dw = (1.0 / rings as f64) * (2.0 * PI / sectors as f64);
        // LANES sectors at a time, their (cos phi, sin phi) once for every ring.
        for first in (0..sectors).step_by(LANES) {
            let lanes = LANES.min(sectors - first);
            let sector: [(f64, f64); LANES] = core::array::from_fn(|l| {
                let phi = 2.0 * PI * ((first + l.min(lanes - 1)) as f64 + 0.5) / sectors as f64;
                (libm::cos(phi), libm::sin(phi))
            });
            for r in 0..rings {
                let cos_theta = (r as f64 + 0.5) / rings as f64;
                let sin_theta = libm::sqrt(1.0 - cos_theta * cos_theta);
                let d = sector.map(|(cos_phi, sin_phi)| {
                    DVec3::new(sin_theta * cos_phi, cos_theta, sin_theta * sin_phi).as_vec3()
                });
                for l in self.sky_radiance(&d).iter().take(lanes) {
                    for c in 0..3 {
                        e[c] += f64::from(l[c]) * cos_theta * dw;
                    }
                }
            }
        }
        let cos_sun = f64::from(self.sun_direction.y.max(0.0));
        for (c, sun) in self.sun.energy().into_iter().enumerate() {
            e[c] += sun * cos_sun;
        }
        e
    }

    /// Evaluates the sky into the N x N octahedral map `out`: each texel the mean of
    /// `samples x samples` points of its square (1, the centre, keeps the energy to a
    /// fraction of a percent at N = 32, as a test holds: the sky is smooth), and the
    /// sun's whole energy added to the texel holding its centre, so that a sun far
    /// smaller than a texel keeps its energy exactly.
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `out` is not N x N texels; [`Error::OutOfRange`] for
    /// `samples` outside 1 to 16.
    ///
    /// # Example
    ///
    /// The light of an hour of the day, straight into a model's octahedral map:
    ///
    /// ```
    /// use nbf_runtime::sky::{Sky, SkyParams};
    ///
    /// let sky = Sky::new(SkyParams { elevation_degrees: 20.0, azimuth_degrees: 120.0, ..SkyParams::default() })?;
    /// let mut map = vec![[0.0f32; 3]; 32 * 32]; // N = 32, the model's `resolution()`
    /// sky.octahedral_into(32, 1, &mut map)?;
    /// assert!(map.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
    /// # Ok::<(), nbf_runtime::Error>(())
    /// ```
    pub fn octahedral_into(&self, n: u32, samples: u32, out: &mut [[f32; 3]]) -> Result<(), Error> {
        let map = Octahedral::new(n);
        if n == 0 || out.len() != map.texel_count() {
            return Err(Error::WrongLength { expected: map.texel_count(), actual: out.len() });
        }
        if !(1..=16).contains(&samples) {
            return Err(Error::OutOfRange { what: "samples per texel axis (1 to 16)" });
        }
        let (nf, sf) = (n as f32, samples as f32);
        let weight = 1.0 / (sf * sf);
        for (j, row) in out.chunks_exact_mut(n as usize).enumerate() {
            for (chunk, texels) in row.chunks_mut(LANES).enumerate() {
                let mut sum = [[0.0f32; 3]; LANES];
                for b in 0..samples {
                    for a in 0..samples {
                        // A short last chunk repeats its last texel.
                        let p = core::array::from_fn(|l| {
                            let i = (chunk * LANES + l.min(texels.len() - 1)) as f32;
                            Vec2::new(
                                (i + (a as f32 + 0.5) / sf) / nf * 2.0 - 1.0,
                                (j as f32 + (b as f32 + 0.5) / sf) / nf * 2.0 - 1.0,
                            )
                        });
                        for (s, l) in sum.iter_mut().zip(self.texel_samples(&p)) {
                            for c in 0..3 {
                                s[c] += l[c] * weight;
                            }
                        }
                    }
                }
                texels.copy_from_slice(&sum[..texels.len()]);
            }
        }
        let (index, radiance) = self.sun_in_texel(map);
        let texel = &mut out[index];
        for c in 0..3 {
            texel[c] += radiance[c];
        }
        Ok(())
    }

    /// The texel of `map` that holds the sun's centre, and the radiance that puts the
    /// sun's whole energy in it.
    fn sun_in_texel(&self, map: Octahedral) -> (usize, [f32; 3]) {
        let (i, j) = map.texel_of(self.sun.direction);
        let dw = map.solid_angle(i, j);
        (j as usize * map.n() as usize + i as usize, self.sun.energy().map(|e| (e / dw) as f32))
    }

    /// This sky's constants for the GPU's light update, which evaluates it into the
    /// N x N map at the texels' centres as [`Self::octahedral_into`] does with one
    /// sample per texel.
    ///
    /// # Errors
    ///
    /// [`Error::OutOfRange`] for N = 0 or over 65,535 (a texel index past u32).
    pub fn gpu_sky(&self, n: u32) -> Result<crate::gpu::GpuSky, Error> {
        if !(1..=u32::from(u16::MAX)).contains(&n) {
            return Err(Error::OutOfRange { what: "N (1 to 65,535)" });
        }
        let (index, [r, g, b]) = self.sun_in_texel(Octahedral::new(n));
        let Distributions { perez, scale } = self.distributions;
        let [x, y, z] = self.sun_direction.to_array();
        let [ground_r, ground_g, ground_b] = self.ground;
        Ok(crate::gpu::GpuSky {
            channels: core::array::from_fn(|k| {
                let [p0, p1, p2, p3, p4] = perez[k];
                [p0, p1, p2, p3, p4, scale[k], 0.0, 0.0]
            }),
            sun_direction: [x, y, z, 0.0],
            ground: [ground_r, ground_g, ground_b, 0.0],
            sun_texel: [r, g, b, f32::from_bits(index as u32)],
        })
    }
}

/// CIE XYZ to linear sRGB (Rec. 709 primaries, D65), negatives clamped.
fn xyz_to_srgb([x, y, z]: [f32; 3]) -> [f32; 3] {
    [3.2406 * x - 1.5372 * y - 0.4986 * z, -0.9689 * x + 1.8758 * y + 0.0415 * z, 0.0557 * x - 0.2040 * y + 1.0570 * z]
        .map(|c| c.max(0.0))
}

/// The sun's disc through the atmosphere: extraterrestrial radiance times the
/// Rayleigh and aerosol transmittance (Preetham et al.'s Appendix A.1, with their
/// aerosol coefficient `beta = 0.04608 T - 0.04586` and Angstrom exponent 1.3) over
/// Kasten's relative optical mass, at one wavelength per sRGB channel.
fn sun_disc(direction: DVec3, theta_s: f64, turbidity: f64) -> Sun {
    let solid_angle = 2.0 * PI * (1.0 - libm::cos(SUN_ANGULAR_RADIUS));
    // kcd/m² of a disc giving the solar illuminance constant.
    let radiance_outside = SUN_ILLUMINANCE_EXTRATERRESTRIAL / solid_angle;
    let zenith_degrees = theta_s.to_degrees().min(90.0);
    let mass = 1.0 / (libm::cos(theta_s).max(0.0) + 0.15 * libm::pow(93.885 - zenith_degrees, -1.253));
    let beta = 0.04608 * turbidity - 0.04586;
    // Micrometres, near each sRGB primary's dominant wavelength.
    let wavelengths = [0.61, 0.55, 0.465];
    let radiance = wavelengths.map(|lambda: f64| {
        let rayleigh = 0.008735 * libm::pow(lambda, -4.08);
        let aerosol = beta * libm::pow(lambda, -1.3);
        (radiance_outside * libm::exp(-mass * (rayleigh + aerosol))) as f32
    });
    Sun { direction: direction.as_vec3(), radiance, solid_angle }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    fn sky(elevation: f32, turbidity: f32) -> Sky {
        Sky::new(SkyParams { elevation_degrees: elevation, turbidity, ..SkyParams::default() }).unwrap()
    }

    fn luminance(c: [f64; 3]) -> f64 {
        0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
    }

    /// Measured clear-sky daylight (the CIE's and Darula and Kittler's data): a high
    /// sun gives 70 to 110 klx of direct normal illuminance, and the sky 10 to 35% of
    /// the illuminance on the ground. Preetham's sky is known to run bright (Zotti,
    /// Wilkie and Purgathofer 2007), so it sits near the top of that range.
    #[test]
    fn sun_and_sky_are_in_the_measured_ranges() {
        let high = sky(60.0, 3.0);
        let sun = high.sun();
        let direct_normal = luminance(sun.energy());
        assert!((70.0..110.0).contains(&direct_normal), "direct normal {direct_normal} klx");
        let total = luminance(high.horizontal_illuminance());
        let diffuse = total - direct_normal * 60f64.to_radians().sin();
        assert!((0.1..0.35).contains(&(diffuse / total)), "diffuse {diffuse} klx of {total}");
        let low = sky(2.0, 3.0).sun();
        std::eprintln!(
            "sun at 60 degrees: {direct_normal:.1} klx direct normal, diffuse share {:.0}%; at 2 degrees: {:?} kcd/m²",
            100.0 * diffuse / total,
            low.radiance
        );
        assert!(luminance(low.energy()) < 0.3 * direct_normal, "a setting sun is dimmer");
        let redness = |s: Sun| s.radiance[0] / s.radiance[2];
        assert!(redness(low) > 2.0 * redness(sun), "a setting sun is redder: {:?} {:?}", low.radiance, sun.radiance);
    }

    /// The sky in f64 with libm, from the same (f32) coefficients: what the f32
    /// evaluation by polynomials replaced.
    fn reference_radiance(s: &Sky, d: DVec3) -> [f64; 3] {
        let cos_gamma = d.dot(s.sun_direction.as_dvec3()).clamp(-1.0, 1.0);
        let gamma = libm::acos(cos_gamma);
        let [luminance, x, y] = core::array::from_fn(|k| {
            let [a, b, c, dd, e] = s.distributions.perez[k].map(f64::from);
            f64::from(s.distributions.scale[k])
                * (1.0 + a * libm::exp(b / d.y.max(0.01)))
                * (1.0 + c * libm::exp(dd * gamma) + e * cos_gamma * cos_gamma)
        });
        let luminance = luminance.max(0.0);
        let (x, z) = (x * luminance / y, (1.0 - x - y) * luminance / y);
        [
            3.2406 * x - 1.5372 * luminance - 0.4986 * z,
            -0.9689 * x + 1.8758 * luminance + 0.0415 * z,
            0.0557 * x - 0.2040 * luminance + 1.0570 * z,
        ]
        .map(|c| c.max(0.0))
    }

    /// Every direction of the upper half of a 64 x 64 octahedral grid, at low and
    /// high suns, clear and hazy: within 2e-5 of the brightest channel.
    #[test]
    fn the_f32_sky_matches_its_f64_evaluation() {
        for (elevation, turbidity) in [(0.5, 2.0), (5.0, 3.0), (30.0, 6.0), (85.0, 9.0)] {
            let s = sky(elevation, turbidity);
            let mut worst = 0.0f64;
            for index in 0..64 * 64 {
                let p = Vec2::new((index % 64) as f32 + 0.5, (index / 64) as f32 + 0.5) / 32.0 - 1.0;
                let d = Octahedral::decode(p);
                if d.y <= 1e-5 {
                    continue;
                }
                let (fast, exact) = (s.radiance(d), reference_radiance(&s, d.as_dvec3()));
                let scale = exact.iter().fold(0.0f64, |m, &c| m.max(c));
                for c in 0..3 {
                    worst = worst.max((f64::from(fast[c]) - exact[c]).abs() / scale);
                }
            }
            assert!(worst < 2e-5, "elevation {elevation}, turbidity {turbidity}: {worst}");
        }
    }

    #[test]
    fn the_sky_is_bluer_and_brighter_near_the_sun() {
        let s = sky(30.0, 3.0);
        let zenith = s.radiance(Vec3::Y);
        assert!(zenith[2] > zenith[0], "a clear zenith is blue: {zenith:?}");
        let near_sun = s.radiance(Vec3::new(0.85, 0.5, 0.05));
        let away = s.radiance(Vec3::new(-0.85, 0.5, 0.0));
        assert!(near_sun[1] > 2.0 * away[1], "circumsolar {near_sun:?} against {away:?}");
        assert_eq!(s.radiance(-Vec3::Y), s.ground());
    }

    #[test]
    fn the_octahedral_map_keeps_the_suns_energy() {
        let with_sun = sky(10.0, 2.5);
        let without_sun = with_sun.without_sun();
        let n = 32;
        let (mut a, mut b) = ([[0.0f32; 3]; 1024], [[0.0f32; 3]; 1024]);
        with_sun.octahedral_into(n, 2, &mut a).unwrap();
        without_sun.octahedral_into(n, 2, &mut b).unwrap();
        let (ea, eb) = (crate::resample::energy(&a, n), crate::resample::energy(&b, n));
        for c in 0..3 {
            let added = ea[c] - eb[c];
            let expected = with_sun.sun().energy()[c];
            assert!((added / expected - 1.0).abs() < 1e-4, "channel {c}: {added} against {expected}");
        }
    }

    #[test]
    fn one_sample_a_texel_keeps_the_skys_energy() {
        let n = 32;
        for elevation in [3.0, 30.0, 80.0] {
            let s = sky(elevation, 3.0).without_sun();
            let (mut one, mut many) = ([[0.0f32; 3]; 1024], [[0.0f32; 3]; 1024]);
            s.octahedral_into(n, 1, &mut one).unwrap();
            s.octahedral_into(n, 8, &mut many).unwrap();
            let (a, b) = (crate::resample::energy(&one, n), crate::resample::energy(&many, n));
            for c in 0..3 {
                assert!((a[c] / b[c] - 1.0).abs() < 0.005, "elevation {elevation}: {a:?} against {b:?}");
            }
        }
    }

    #[test]
    fn the_ground_illuminance_rule_is_fine_enough() {
        for elevation in [1.0, 5.0, 20.0, 60.0, 90.0] {
            let s = sky(elevation, 3.0).without_sun();
            let (coarse, fine) = (s.horizontal_illuminance(), s.horizontal_illuminance_by(192, 384));
            for c in 0..3 {
                assert!((coarse[c] / fine[c] - 1.0).abs() < 0.01, "elevation {elevation}: {coarse:?} against {fine:?}");
            }
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        for params in [
            SkyParams { elevation_degrees: -1.0, ..SkyParams::default() },
            SkyParams { elevation_degrees: f32::NAN, ..SkyParams::default() },
            SkyParams { turbidity: 11.0, ..SkyParams::default() },
            SkyParams { ground_albedo: 2.0, ..SkyParams::default() },
        ] {
            assert!(matches!(Sky::new(params), Err(Error::OutOfRange { .. })), "{params:?}");
        }
        let mut small = [[0.0f32; 3]; 3];
        assert!(sky(20.0, 3.0).octahedral_into(2, 2, &mut small).is_err());
        assert!(sky(20.0, 3.0).gpu_sky(0).is_err());
        assert!(sky(20.0, 3.0).gpu_sky(70_000).is_err());
    }

    /// The GPU's block holds what `octahedral_into` uses: the sun's texel and the
    /// radiance it adds there, the ground, the sun's direction.
    #[test]
    fn the_gpu_block_is_the_skys_constants() {
        let n = 16u32;
        let with_sun = sky(25.0, 3.0);
        let block = with_sun.gpu_sky(n).unwrap();
        let (mut a, mut b) = ([[0.0f32; 3]; 256], [[0.0f32; 3]; 256]);
        with_sun.octahedral_into(n, 1, &mut a).unwrap();
        with_sun.without_sun().octahedral_into(n, 1, &mut b).unwrap();
        let index = block.sun_texel[3].to_bits() as usize;
        for c in 0..3 {
            let added = a[index][c] - b[index][c];
            assert!((added - block.sun_texel[c]).abs() <= 1e-3 * block.sun_texel[c], "{added} vs {block:?}");
        }
        assert_eq!(&block.ground[..3], &with_sun.ground()[..]);
        assert_eq!(&block.sun_direction[..3], &with_sun.sun().direction.to_array()[..]);
    }
}
