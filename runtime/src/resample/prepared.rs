//! An environment map (equirectangular or a cubemap) prepared once, then resampled
//! under a new rotation every frame within the light update's budget.
//!
//! [`resample_equirect`](super::resample_equirect) is exact per texel: it cuts every
//! source pixel into sub-pixels 1/32 of a texel wide, hundreds of milliseconds for a
//! 1024 x 512 map at N = 128. Turning the map every frame needs less. Here the map is
//! first box-filtered in solid angle, once, to pixels about half a texel wide (an
//! equirect's rows near the poles merged along the azimuth too; a cubemap's faces in
//! square blocks), each keeping its energy, its energy's centroid and how far its
//! energy spreads about it. Each resampling then splats every prepared pixel as a
//! square of that spread at its centroid, its energy shared among the (at most four)
//! texels the square overlaps. The shares sum to 1, so the map's energy is exact
//! however it is turned; a sun smaller than a pixel is a square of the sun's size
//! where the sun is, so it lands in one texel or two, as in the exact resampler, and
//! its shadows stay sharp. The price is aliasing where the octahedral map's texels are
//! smallest, near the octahedron's vertices, where a prepared pixel is nearly a texel
//! wide, and a blur of under a texel elsewhere (both measured in
//! docs/results/runtime.md, "A map turned every frame: the prepared resampler"; bounded by tests/resample_prepared.rs).

use core::f64::consts::PI;

use glam::{Mat3, Quat};

use super::{Cubemap, Equirect, check_output, cube_area, cube_direction, radiance};
use crate::error::Error;
use crate::octahedral::Octahedral;

/// A prepared pixel is at most this fraction of the mean texel's side: finer costs
/// splats, twice as wide along the azimuth aliased a constant map three times as much
/// (docs/results/runtime.md, "A map turned every frame: the prepared resampler").
const PIXEL_PER_TEXEL: f64 = 0.5;

/// The largest source side and N prepared: beyond, the storage lengths are `None` and
/// preparing is `Error::OutOfRange`, so that sizes from a caller (the C ABI's) neither
/// overflow nor make it count for long.
const MAX_SOURCE_SIDE: u32 = 1 << 16;
const MAX_N: u32 = 1 << 13;

/// An environment map (equirectangular or a cubemap) box-filtered for one N, in
/// caller-owned storage; see the module. The storage holds, as f32: N and the
/// prepared pixels' count as u32 bits, every texel's `1 / dw` (N^2), each pixel's
/// energy (3 per pixel), then its centroid's x, y and z and its side (one array
/// each); `nbf-gpu`'s `light.wgsl` reads it so on the device.
///
/// # Example
///
/// A map prepared once at load time, then turned every frame:
///
/// ```
/// use nbf_runtime::resample::{Equirect, PreparedMap, energy};
///
/// let pixels = vec![[1.0f32; 3]; 256 * 128];
/// let sky = Equirect { width: 256, height: 128, pixels: &pixels };
/// let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(256, 128, 32).unwrap()];
/// let prepared = PreparedMap::from_equirect(&sky, 32, &mut storage)?;
/// let mut map = vec![[0.0f32; 3]; 32 * 32];
/// for frame in 0..3 {
///     prepared.resample_into(glam::Quat::from_rotation_y(0.1 * frame as f32), &mut map)?;
///     assert!((energy(&map, 32)[0] - 4.0 * std::f64::consts::PI).abs() < 1e-3);
/// }
/// # Ok::<(), nbf_runtime::Error>(())
/// ```
#[derive(Debug)]
pub struct PreparedMap<'s> {
    n: u32,
    /// Each prepared pixel's energy `L dw`.
    energies: &'s [[f32; 3]],
    /// Each prepared pixel's centroid direction, weighted by its energy (a sun
    /// smaller than the pixel is splatted where it is, not at the pixel's centre),
    /// as three arrays of x, y and z: the placing of splats vectorizes on them.
    centroids: [&'s [f32]; 3],
    /// The side of the square that each prepared pixel is splatted as, in texels where
    /// the octahedral map's texels are smallest (the octahedron's vertices): the side
    /// of the square of the same spread as the pixel's energy about its centroid. For
    /// a pixel lit evenly, the pixel's own side; for a sun in it, the sun's.
    sides: &'s [f32],
    /// The reciprocal of every texel's solid angle.
    inverse_solid_angles: &'s [f32],
}

/// Floats before the arrays: N and the prepared pixels' count, as u32 bits, so that
/// the storage alone says what it holds.
const HEADER: usize = 2;

/// An equirect's prepared pixels: `rows` rows of whole source rows each (row `r`
/// from source row [`Self::row_start`]); row `r` holds `width(r)` pixels, each of a
/// run of whole source columns.
#[derive(Debug, Clone, Copy)]
struct Grid {
    source_height: u32,
    rows: u32,
    /// Prepared pixels of a row at the equator.
    equator: u32,
}

/// The prepared pixel's side to aim at for N, in radians.
fn target_side(n: u32) -> f64 {
    PIXEL_PER_TEXEL * 2.0 * libm::sqrt(PI) / f64::from(n.max(1))
}

impl Grid {
    fn new(width: u32, height: u32, n: u32) -> Self {
        let limit = (target_side(n) / (PI / f64::from(height.max(1)))) as u32;
        let rows = blocks(height, limit.min(width));
        let equator = (u64::from(width) * u64::from(rows) / u64::from(height.max(1))) as u32;
        Self { source_height: height, rows, equator: equator.max(1) }
    }

    /// The first source row of prepared row `r` (`source_height` for `rows`).
    fn row_start(&self, r: u32) -> u32 {
        block_start(r, self.rows, self.source_height)
    }

    /// Polar angle of the top of prepared row `r`.
    fn theta(&self, r: u32) -> f64 {
        if self.source_height.is_multiple_of(self.rows) {
            PI * f64::from(r) / f64::from(self.rows)
        } else {
            PI * f64::from(self.row_start(r)) / f64::from(self.source_height)
        }
    }

    /// Pixels of prepared row `r`: as many as keep the row's widest point about a
    /// target pixel wide, so that rows near the poles have fewer.
    fn width(&self, r: u32) -> u32 {
        let (t0, t1) = (self.theta(r), self.theta(r + 1));
        let widest = if (t0..=t1).contains(&(PI / 2.0)) { 1.0 } else { libm::sin(t0).max(libm::sin(t1)) };
        (libm::ceil(f64::from(self.equator) * widest) as u32).clamp(1, self.equator)
    }

    fn pixel_count(&self) -> usize {
        (0..self.rows).map(|r| self.width(r) as usize).sum()
    }
}

/// Blocks of a cubemap's face side: a face's pixels are on average `sqrt(4 pi / 6) /
/// size` radians wide (1.4 times that at the face's centre, 0.6 times at its
/// corners).
fn cube_blocks(size: u32, n: u32) -> u32 {
    let mean_side = libm::sqrt(4.0 * PI / 6.0) / f64::from(size.max(1));
    blocks(size, (target_side(n) / mean_side) as u32)
}

/// Into how many runs of whole source pixels a side of `len` is cut when a run is at
/// most `limit` long: runs of one length, a divisor of `len`, where one is over half
/// the limit (always, for a side that is a power of two); else runs of `limit` or one
/// less. A side of prime length would otherwise keep every source pixel (a 2048 x
/// 1021 map 16 times the pixels of a 2048 x 1024 one, and as many splats a frame).
fn blocks(len: u32, limit: u32) -> u32 {
    let len = len.max(1);
    let limit = limit.clamp(1, len);
    let divisor = (1..=limit).rev().find(|d| len.is_multiple_of(*d)).unwrap_or(1);
    if 2 * divisor > limit || limit == 1 { len / divisor } else { len.div_ceil(limit) }
}

/// The first source pixel of run `b` of `blocks` along a side of `len`.
fn block_start(b: u32, blocks: u32, len: u32) -> u32 {
    (u64::from(b) * u64::from(len) / u64::from(blocks.max(1))) as u32
}

/// Floats of storage for `pixels` prepared pixels at N.
fn storage_for(pixels: usize, n: u32) -> usize {
    HEADER + Octahedral::new(n).texel_count() + 7 * pixels
}

/// The arrays of a storage for `count` pixels at N, to be filled.
struct Arrays<'s> {
    /// Written last, by [`Self::map`]: a storage whose preparing failed midway (a NaN
    /// pixel) has no header, so it is never read as a map, neither as the new one nor
    /// as a mix of the old one and the new.
    header: &'s mut [f32],
    n: u32,
    count: usize,
    inverse_solid_angles: &'s mut [f32],
    energies: &'s mut [[f32; 3]],
    centroids: [&'s mut [f32]; 3],
    sides: &'s mut [f32],
}

impl<'s> Arrays<'s> {
    /// Clears the header (N = 0 is no map) and writes the solid angles; `storage` is
    /// at least [`storage_for`] long.
    fn new(storage: &'s mut [f32], n: u32, count: usize) -> Self {
        let (header, rest) = storage.split_at_mut(HEADER);
        header.fill(f32::from_bits(0));
        let (inverse_solid_angles, pixels) = rest.split_at_mut(Octahedral::new(n).texel_count());
        inverse_solid_angles_into(Octahedral::new(n), inverse_solid_angles);
        let (energies, rest) = pixels.split_at_mut(3 * count);
        let (xs, rest) = rest.split_at_mut(count);
        let (ys, rest) = rest.split_at_mut(count);
        let (zs, sides) = rest.split_at_mut(count);
        let sides = &mut sides[..count];
        let energies = bytemuck::cast_slice_mut(energies);
        Self { header, n, count, inverse_solid_angles, energies, centroids: [xs, ys, zs], sides }
    }

    fn set(&mut self, index: usize, pixel: &Pixel, centre: glam::DVec3, n: u32) {
        let (energy, centroid, side) = pixel.finish(centre, n);
        self.energies[index] = energy;
        for (axis, value) in self.centroids.iter_mut().zip(centroid) {
            axis[index] = value;
        }
        self.sides[index] = side;
    }

    /// Writes the header, now that every array is filled: the storage is a map.
    fn map(self) -> PreparedMap<'s> {
        self.header[0] = f32::from_bits(self.n);
        self.header[1] = f32::from_bits(u32::try_from(self.count).unwrap_or(u32::MAX));
        let [xs, ys, zs] = self.centroids;
        PreparedMap {
            n: self.n,
            energies: self.energies,
            centroids: [xs, ys, zs],
            sides: self.sides,
            inverse_solid_angles: self.inverse_solid_angles,
        }
    }
}

/// One prepared pixel's sums over its source pixels.
#[derive(Default)]
struct Pixel {
    energy: [f64; 3],
    moment: glam::DVec3,
    weight: f64,
}

impl Pixel {
    fn add(&mut self, l: [f32; 3], solid_angle: f64, direction: glam::DVec3) {
        let mut sum = 0.0;
        for (e, c) in self.energy.iter_mut().zip(l) {
            *e += f64::from(c) * solid_angle;
            sum += f64::from(c) * solid_angle;
        }
        if sum > 0.0 {
            self.moment += direction * sum;
            self.weight += sum;
        }
    }

    /// Energy, centroid (`centre` for a dark pixel) and side.
    fn finish(&self, centre: glam::DVec3, n: u32) -> ([f32; 3], [f32; 3], f32) {
        let (centroid, mean) = if self.weight > 0.0 {
            (self.moment.normalize_or(centre), self.moment / self.weight)
        } else {
            (centre, glam::DVec3::ZERO)
        };
        // A square of side a spreads a^2 / 6 about its centre, and the spread of unit
        // vectors about their mean m is 1 - |m|^2.
        let spread = (1.0 - mean.length_squared()).max(0.0);
        let side = libm::sqrt(6.0 * spread) * f64::from(n) * 0.5;
        (self.energy.map(|v| v as f32), centroid.as_vec3().to_array(), side as f32)
    }
}

impl<'s> PreparedMap<'s> {
    /// How many f32 of storage [`Self::from_equirect`] needs for a `width x height`
    /// map at N; `None` when a side is 0 or over 65,536, or N is 0 or over 8,192.
    pub fn equirect_storage_len(width: u32, height: u32, n: u32) -> Option<usize> {
        let sides = 1..=MAX_SOURCE_SIDE;
        if !sides.contains(&width) || !sides.contains(&height) || !(1..=MAX_N).contains(&n) {
            return None;
        }
        Some(storage_for(Grid::new(width, height, n).pixel_count(), n))
    }

    /// How many f32 of storage [`Self::from_cubemap`] needs for faces of `size x
    /// size` at N; `None` when `size` is 0 or over 65,536, or N is 0 or over 8,192.
    pub fn cubemap_storage_len(size: u32, n: u32) -> Option<usize> {
        if !(1..=MAX_SOURCE_SIDE).contains(&size) || !(1..=MAX_N).contains(&n) {
            return None;
        }
        let side = cube_blocks(size, n) as usize;
        Some(storage_for(6 * side * side, n))
    }

    /// Prepares `src` for resampling into N x N maps, in `storage` (at least
    /// [`Self::equirect_storage_len`] floats). Negative radiance is clamped to 0.
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `src.pixels` is not `width x height` (or either is
    /// 0) or `storage` is too short; [`Error::OutOfRange`] for sizes over the limits
    /// of [`Self::equirect_storage_len`]; [`Error::NonFiniteTexel`] for a NaN or
    /// infinite source pixel.
    pub fn from_equirect(src: &Equirect<'_>, n: u32, storage: &'s mut [f32]) -> Result<Self, Error> {
        let (w, h) = (src.width as usize, src.height as usize);
        if w == 0 || h == 0 || w.checked_mul(h) != Some(src.pixels.len()) {
            return Err(Error::WrongLength { expected: w.saturating_mul(h), actual: src.pixels.len() });
        }
        let Some(needed) = Self::equirect_storage_len(src.width, src.height, n) else {
            return Err(Error::OutOfRange { what: "a side of the map (1 to 65,536) or N (1 to 8,192)" });
        };
        let given = storage.len();
        let storage = storage.get_mut(..needed).ok_or(Error::WrongLength { expected: needed, actual: given })?;
        let grid = Grid::new(src.width, src.height, n);
        let mut arrays = Arrays::new(storage, n, grid.pixel_count());
        let dphi = 2.0 * PI / w as f64;
        let mut index = 0;
        for r in 0..grid.rows {
            let width = grid.width(r) as usize;
            for c in 0..width {
                let (x0, x1) = (c * w / width, (c + 1) * w / width);
                let mut pixel = Pixel::default();
                for y in grid.row_start(r) as usize..grid.row_start(r + 1) as usize {
                    let (t0, t1) = (PI * y as f64 / h as f64, PI * (y + 1) as f64 / h as f64);
                    let solid_angle = dphi * (libm::cos(t0) - libm::cos(t1));
                    for x in x0..x1 {
                        let direction = super::equirect_direction((t0 + t1) * 0.5, dphi * (x as f64 + 0.5));
                        pixel.add(radiance(src.pixels[y * w + x], y * w + x)?, solid_angle, direction);
                    }
                }
                let theta = (grid.theta(r) + grid.theta(r + 1)) * 0.5;
                arrays.set(index, &pixel, super::equirect_direction(theta, dphi * (x0 + x1) as f64 * 0.5), n);
                index += 1;
            }
        }
        Ok(arrays.map())
    }

    /// Prepares the cubemap `src` as [`Self::from_equirect`] does an equirect, in
    /// `storage` (at least [`Self::cubemap_storage_len`] floats).
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `src.pixels` is not six faces of `size x size` (or
    /// `size` is 0) or `storage` is too short; [`Error::OutOfRange`] for sizes over
    /// the limits of [`Self::cubemap_storage_len`]; [`Error::NonFiniteTexel`] for a NaN
    /// or infinite source pixel.
    pub fn from_cubemap(src: &Cubemap<'_>, n: u32, storage: &'s mut [f32]) -> Result<Self, Error> {
        let size = src.size as usize;
        let face_len = size.saturating_mul(size);
        if size == 0 || face_len.checked_mul(6) != Some(src.pixels.len()) {
            return Err(Error::WrongLength { expected: face_len.saturating_mul(6), actual: src.pixels.len() });
        }
        let Some(needed) = Self::cubemap_storage_len(src.size, n) else {
            return Err(Error::OutOfRange { what: "the cubemap's face size (1 to 65,536) or N (1 to 8,192)" });
        };
        let given = storage.len();
        let storage = storage.get_mut(..needed).ok_or(Error::WrongLength { expected: needed, actual: given })?;
        let blocks = cube_blocks(src.size, n);
        let side = blocks as usize;
        let mut arrays = Arrays::new(storage, n, 6 * side * side);
        let step = 2.0 / size as f64;
        let at = |i: usize| i as f64 * step - 1.0;
        let run = |b: usize| {
            let start = |b: usize| block_start(b as u32, blocks, src.size) as usize;
            start(b)..start(b + 1)
        };
        for face in 0..6 {
            for (bv, bu) in (0..side).flat_map(|bv| (0..side).map(move |bu| (bv, bu))) {
                let mut pixel = Pixel::default();
                for v in run(bv) {
                    for u in run(bu) {
                        let (s0, t0) = (at(u), at(v));
                        let solid_angle =
                            cube_area(s0 + step, t0 + step) - cube_area(s0, t0 + step) - cube_area(s0 + step, t0)
                                + cube_area(s0, t0);
                        let direction = cube_direction(face, s0 + step * 0.5, t0 + step * 0.5).normalize();
                        let index = face * face_len + v * size + u;
                        pixel.add(radiance(src.pixels[index], index)?, solid_angle, direction);
                    }
                }
                let centre = |b: usize| (run(b).start + run(b).end) as f64 * 0.5 * step - 1.0;
                let index = (face * side + bv) * side + bu;
                arrays.set(index, &pixel, cube_direction(face, centre(bu), centre(bv)).normalize(), n);
            }
        }
        Ok(arrays.map())
    }

    /// The map that [`Self::from_equirect`] or [`Self::from_cubemap`] prepared in
    /// `storage`, read back (for a caller that keeps only the storage, as the C ABI
    /// does): the storage says its N and size. Any floats are safe there; only a
    /// prepared storage gives the map it prepared.
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `storage` is shorter than its header says (or than
    /// a header), or the header's N is 0 or over 8,192.
    pub fn from_storage(storage: &'s [f32]) -> Result<Self, Error> {
        let bad = Error::WrongLength { expected: HEADER, actual: storage.len() };
        let [n, count] = match storage.get(..HEADER) {
            Some(&[n, count]) => [n.to_bits(), count.to_bits()],
            _ => return Err(bad),
        };
        if !(1..=MAX_N).contains(&n) {
            return Err(bad);
        }
        let needed = (count as usize).checked_mul(7).and_then(|p| p.checked_add(storage_for(0, n)));
        let storage = needed.and_then(|needed| storage.get(HEADER..needed)).ok_or(bad)?;
        let count = count as usize;
        let (inverse_solid_angles, pixels) = storage.split_at(Octahedral::new(n).texel_count());
        let (energies, rest) = pixels.split_at(3 * count);
        let (xs, rest) = rest.split_at(count);
        let (ys, rest) = rest.split_at(count);
        let (zs, sides) = rest.split_at(count);
        let energies = bytemuck::cast_slice(energies);
        Ok(Self { n, energies, centroids: [xs, ys, zs], sides, inverse_solid_angles })
    }

    /// The N this map was prepared for.
    pub fn n(&self) -> u32 {
        self.n
    }

    /// Prepared pixels, each one splat per resampling.
    pub fn pixel_count(&self) -> usize {
        self.energies.len()
    }

    /// Floats of the storage this map uses (its storage may be longer): what a copy
    /// of it, to a GPU's buffer say, needs.
    pub fn storage_len(&self) -> usize {
        storage_for(self.pixel_count(), self.n)
    }

    /// Resamples the map into the N x N octahedral map `out`, turned by `rotation`
    /// (world direction = rotation * source direction), as
    /// [`resample_equirect`](super::resample_equirect) does to within a texel's blur.
    ///
    /// # Errors
    ///
    /// [`Error::WrongLength`] when `out` is not N x N texels; [`Error::Overflow`] when
    /// a texel's radiance does not fit in f32.
    pub fn resample_into(&self, rotation: Quat, out: &mut [[f32; 3]]) -> Result<(), Error> {
        let n = self.n;
        check_output(out, n)?;
        out.fill([0.0; 3]);
        let turn = Mat3::from_quat(rotation);
        self.splat_all_fastest(&turn, out);
        let mut finite = true;
        for (texel, &inverse) in out.iter_mut().zip(self.inverse_solid_angles) {
            *texel = texel.map(|c| c * inverse);
            finite &= texel.iter().all(|c| c.is_finite());
        }
        if finite {
            Ok(())
        } else {
            Err(Error::Overflow { what: "the resampled radiance of a texel (the source is too bright)" })
        }
    }
}

impl PreparedMap<'_> {
    /// [`Self::splat_all`] compiled for AVX2 where the CPU has it: the placing of
    /// splats on 8 lanes at once (IEEE operations alike, so the same result to the
    /// bit; the gain is in docs/results/runtime.md, "A map turned every frame: the prepared resampler").
    #[allow(unsafe_code)]
    fn splat_all_fastest(&self, turn: &Mat3, out: &mut [[f32; 3]]) {
        #[cfg(target_arch = "x86_64")]
        if crate::kernel::Kernel::Avx2.is_available() {
            // SAFETY: the CPU has AVX2, just checked (CPUID, cached).
            unsafe { self.splat_all_avx2(turn, out) };
            return;
        }
        self.splat_all(turn, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn splat_all_avx2(&self, turn: &Mat3, out: &mut [[f32; 3]]) {
        self.splat_all(turn, out);
    }

    /// Adds every prepared pixel's energy, turned by `turn`, to the texels of `out`
    /// that its splat overlaps.
    #[inline(always)]
    fn splat_all(&self, turn: &Mat3, out: &mut [[f32; 3]]) {
        let n = self.n;
        let [xs, ys, zs] = self.centroids;
        for (start, energies) in (0..).step_by(LANES).zip(self.energies.chunks(LANES)) {
            let lanes = start..start + energies.len();
            let (Some(x), Some(y), Some(z), Some(side)) =
                (xs.get(lanes.clone()), ys.get(lanes.clone()), zs.get(lanes.clone()), self.sides.get(lanes))
            else {
                break;
            };
            let splats = Splats::place(turn, [x, y, z], side, n);
            for (k, e) in energies.iter().enumerate() {
                splats.add(k, out, n, *e);
            }
        }
    }
}

/// Every texel's `1 / dw`, each computed once for the four texels that the map's
/// symmetry (`i -> N - 1 - i`, `j -> N - 1 - j`) gives the same.
fn inverse_solid_angles_into(map: Octahedral, out: &mut [f32]) {
    let n = map.n();
    for j in 0..n.div_ceil(2) {
        for i in 0..n.div_ceil(2) {
            let inverse = (1.0 / map.solid_angle(i, j)) as f32;
            for (x, y) in [(i, j), (n - 1 - i, j), (i, n - 1 - j), (n - 1 - i, n - 1 - j)] {
                if let Some(slot) = out.get_mut((y * n + x) as usize) {
                    *slot = inverse;
                }
            }
        }
    }
}

/// Pixels whose splats are placed together, before they are added one by one: the
/// placing vectorizes, the adding cannot.
const LANES: usize = 8;

/// Where [`LANES`] splats go: the texel at the lower left of the four each may
/// overlap, and its share in each. Each prepared pixel is splatted as a square of
/// its side (see [`PreparedMap::sides`]) in the octahedral square, where
/// texels are `|d|_1^3` times larger in solid angle than at the octahedron's
/// vertices, its area shared among the texels it overlaps: a sun mostly lands in one
/// texel, as in the exact resampler; an evenly lit pixel spreads as a bilinear
/// splat. Placed lane by lane, in loops that vectorize.
struct Splats {
    i0: [i32; LANES],
    j0: [i32; LANES],
    /// The share in the lower column and in the lower row.
    fx: [f32; LANES],
    fz: [f32; LANES],
}

impl Splats {
    #[inline(always)]
    fn place(turn: &Mat3, [xs, ys, zs]: [&[f32]; 3], sides: &[f32], n: u32) -> Self {
        // Fixed-length lanes (a short last chunk padded), so that the loops vectorize.
        let lanes = |values: &[f32], pad: f32| {
            let mut lanes = [pad; LANES];
            for (lane, &v) in lanes.iter_mut().zip(values) {
                *lane = v;
            }
            lanes
        };
        let (xs, ys, zs, sides) = (lanes(xs, 0.0), lanes(ys, 1.0), lanes(zs, 0.0), lanes(sides, 1.0));
        let mut d = [[0.0f32; LANES]; 3];
        let [a, b, c] = [turn.x_axis, turn.y_axis, turn.z_axis];
        for k in 0..LANES {
            d[0][k] = a.x * xs[k] + b.x * ys[k] + c.x * zs[k];
            d[1][k] = a.y * xs[k] + b.y * ys[k] + c.y * zs[k];
            d[2][k] = a.z * xs[k] + b.z * ys[k] + c.z * zs[k];
        }
        let half_n = n as f32 * 0.5;
        let mut out = Self { i0: [0; LANES], j0: [0; LANES], fx: [0.0; LANES], fz: [0.0; LANES] };
        for k in 0..LANES {
            // Octahedral::encode without its branches (d is a unit vector).
            let l1 = d[0][k].abs() + d[1][k].abs() + d[2][k].abs();
            let inv = 1.0 / l1;
            let (x, z) = (d[0][k] * inv, d[2][k] * inv);
            let (lower_x, lower_z) = ((1.0 - z.abs()).copysign(x), (1.0 - x.abs()).copysign(z));
            let up = d[1][k] >= 0.0;
            // Clamped, so that a storage of any floats (`from_storage`) splats in the square.
            let px = if up { x } else { lower_x }.clamp(-1.0, 1.0);
            let pz = if up { z } else { lower_z }.clamp(-1.0, 1.0);
            let width = (sides[k] * inv * crate::fast_math::rsqrt(l1)).clamp(1e-3, 1.0);
            let (x, z) = ((px + 1.0) * half_n - 0.5 * width, (pz + 1.0) * half_n - 0.5 * width);
            // Both are at least -0.5: truncation past 1 is the floor (libm's floor is
            // not an instruction on x86-64's baseline).
            let (i0, j0) = ((x + 1.0) as i32 - 1, (z + 1.0) as i32 - 1);
            let inverse_width = 1.0 / width;
            out.i0[k] = i0;
            out.j0[k] = j0;
            out.fx[k] = ((i0 + 1) as f32 - x).min(width) * inverse_width;
            out.fz[k] = ((j0 + 1) as f32 - z).min(width) * inverse_width;
        }
        out
    }

    /// Adds energy `e` of lane `k` to its four texels; a neighbour beyond the
    /// square's edge is the texel the octahedron folds it onto (mirrored along that
    /// edge).
    #[inline(always)]
    fn add(&self, k: usize, out: &mut [[f32; 3]], n: u32, e: [f32; 3]) {
        let (i0, j0, fx, fz) = (self.i0[k], self.j0[k], self.fx[k], self.fz[k]);
        let weights = [fx * fz, (1.0 - fx) * fz, fx * (1.0 - fz), (1.0 - fx) * (1.0 - fz)];
        let n = n as i32;
        if i0 >= 0 && j0 >= 0 && i0 < n - 1 && j0 < n - 1 {
            // Inside the square (nearly every splat): the four texels are two pairs.
            let first = j0 as usize * n as usize + i0 as usize;
            for (row, pair) in [(first, [weights[0], weights[1]]), (first + n as usize, [weights[2], weights[3]])] {
                if let Some(texels) = out.get_mut(row..row + 2) {
                    for (texel, weight) in texels.iter_mut().zip(pair) {
                        for c in 0..3 {
                            texel[c] += e[c] * weight;
                        }
                    }
                }
            }
            return;
        }
        for (corner, weight) in weights.into_iter().enumerate() {
            let (i, j) = fold(i0 + (corner & 1) as i32, j0 + (corner >> 1) as i32, n);
            if let Some(texel) = out.get_mut(j as usize * n as usize + i as usize) {
                for c in 0..3 {
                    texel[c] += e[c] * weight;
                }
            }
        }
    }
}

/// The texel that column `i`, row `j` (at most one beyond an edge) is on the sphere.
#[inline]
fn fold(mut i: i32, mut j: i32, n: i32) -> (i32, i32) {
    if i < 0 || i >= n {
        i = i.clamp(0, n - 1);
        j = n - 1 - j;
    }
    if j < 0 || j >= n {
        j = j.clamp(0, n - 1);
        i = n - 1 - i;
    }
    (i, j)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 copy of the splat loop gives the portable one's result to the bit
    /// (Rust contracts no multiply-add; the operations are the same IEEE ones).
    #[test]
    fn the_fastest_splat_loop_is_the_portable_one() {
        extern crate std;
        let (w, h, n) = (128u32, 64u32, 32u32);
        let pixels: std::vec::Vec<[f32; 3]> = (0..w * h)
            .map(|p| [1.0 + (p % 7) as f32, 0.5 + (p % 13) as f32 * 0.1, if p == 300 { 900.0 } else { 0.2 }])
            .collect();
        let src = super::super::Equirect { width: w, height: h, pixels: &pixels };
        let mut storage = std::vec![0.0f32; PreparedMap::equirect_storage_len(w, h, n).unwrap()];
        let map = PreparedMap::from_equirect(&src, n, &mut storage).unwrap();
        let turn = Mat3::from_quat(Quat::from_rotation_y(0.7) * Quat::from_rotation_x(0.2));
        let (mut portable, mut fastest) = (std::vec![[0.0f32; 3]; 1024], std::vec![[0.0f32; 3]; 1024]);
        map.splat_all(&turn, &mut portable);
        map.splat_all_fastest(&turn, &mut fastest);
        assert!(portable.iter().flatten().zip(fastest.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    /// Folding is the octahedron's own continuity: the direction just past an edge of
    /// the square is the one just inside the folded texel.
    #[test]
    fn a_neighbour_past_an_edge_is_the_texel_the_octahedron_folds_it_onto() {
        let n = 16u32;
        let map = Octahedral::new(n);
        let texel_side = 2.0 / n as f32;
        for j in 0..n as i32 {
            for (i, x) in [(-1, -1.0 - 0.25 * texel_side), (n as i32, 1.0 + 0.25 * texel_side)] {
                let z = -1.0 + (j as f32 + 0.5) * texel_side;
                // Past the edge x = +-1 the square mirrors: (x, z) is (2 sign x - x, -z).
                let mirrored = glam::Vec2::new(2.0 * x.signum() - x, -z);
                let (fi, fj) = fold(i, j, n as i32);
                assert_eq!((fi as u32, fj as u32), map.texel_of(Octahedral::decode(mirrored)), "({i}, {j})");
            }
        }
    }
}
