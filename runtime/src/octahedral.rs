//! The octahedral map: the one parametrization of directions that trainer and
//! runtime share. World space is Y-up; the upper hemisphere (+Y) fills the inner
//! diamond of the N x N square, the lower one the four corners.
//!
//! Texel `(i, j)` (column `i`, row `j`, index `j * N + i`) covers
//! `p in [2i/N - 1, 2(i+1)/N - 1] x [2j/N - 1, 2(j+1)/N - 1]`, where `p = (p_x, p_z)`
//! are the unfolded octahedron coordinates.

use glam::{DVec2, DVec3, Vec3};

/// An N x N octahedral map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Octahedral {
    n: u32,
}

impl Octahedral {
    /// A map of side `n` (at least 1).
    pub const fn new(n: u32) -> Self {
        Self { n: if n == 0 { 1 } else { n } }
    }

    /// Side N.
    pub const fn n(&self) -> u32 {
        self.n
    }

    /// N * N.
    pub const fn texel_count(&self) -> usize {
        (self.n as usize) * (self.n as usize)
    }

    /// The point of the square `[-1, 1]^2` that direction `d` maps to.
    pub fn encode(d: Vec3) -> glam::Vec2 {
        let l1 = d.x.abs() + d.y.abs() + d.z.abs();
        if l1.is_nan() || l1 <= 0.0 {
            return glam::Vec2::ZERO;
        }
        let (x, z) = (d.x / l1, d.z / l1);
        if d.y >= 0.0 {
            glam::Vec2::new(x, z)
        } else {
            glam::Vec2::new((1.0 - z.abs()) * sign(x), (1.0 - x.abs()) * sign(z))
        }
    }

    /// The unit direction of point `p` of the square (inverse of [`Self::encode`]).
    pub fn decode(p: glam::Vec2) -> Vec3 {
        unfold(p.as_dvec2()).normalize_or_zero().as_vec3()
    }

    /// The texel containing direction `d`, as `(i, j)`.
    pub fn texel_of(&self, d: Vec3) -> (u32, u32) {
        let p = Self::encode(d);
        let n = self.n as f32;
        let to_index = |c: f32| (((c + 1.0) * 0.5 * n) as i64).clamp(0, i64::from(self.n) - 1) as u32;
        (to_index(p.x), to_index(p.y))
    }

    /// Index `j * N + i` of the texel containing `d`.
    pub fn index_of(&self, d: Vec3) -> usize {
        let (i, j) = self.texel_of(d);
        j as usize * self.n as usize + i as usize
    }

    /// The unit direction through the centre of texel `(i, j)`.
    pub fn texel_direction(&self, i: u32, j: u32) -> Vec3 {
        let n = f64::from(self.n);
        let p = DVec2::new((f64::from(i) + 0.5) / n * 2.0 - 1.0, (f64::from(j) + 0.5) / n * 2.0 - 1.0);
        unfold(p).normalize_or_zero().as_vec3()
    }

    /// The exact solid angle of texel `(i, j)`, in steradians. Over the map they sum
    /// to 4 pi.
    ///
    /// The unfolding is affine on each of the 8 triangles that the axes and the
    /// diamond `|p_x| + |p_z| = 1` cut the square into, so the texel, clipped to each
    /// triangle, is a flat polygon on one face of the octahedron; its radial
    /// projection is a spherical polygon, measured exactly by Van Oosterom and
    /// Strackee's formula on a fan of triangles.
    pub fn solid_angle(&self, i: u32, j: u32) -> f64 {
        let mut total = 0.0;
        self.texel_pieces(i, j, |piece| total += piece.solid_angle());
        total
    }

    /// The mean direction of texel `(i, j)`, `(1 / dw) * integral of w dw` over the
    /// texel: for a normal `n` whose horizon leaves the texel whole, `n . mean` is the
    /// texel's mean cosine, exactly, whatever point sample would be drawn in it. Not a
    /// unit vector (shorter by the texel's spread). Exact, like [`Self::solid_angle`]:
    /// the texel's pieces are spherical polygons, whose first moment is half the sum
    /// over their edges of each arc's angle times its plane's unit normal (Arvo 1995).
    pub fn mean_direction(&self, i: u32, j: u32) -> Vec3 {
        let (mut moment, mut weight) = (DVec3::ZERO, 0.0);
        self.texel_pieces(i, j, |piece| {
            moment += piece.moment();
            weight += piece.solid_angle();
        });
        if weight > 0.0 { (moment / weight).as_vec3() } else { Vec3::ZERO }
    }

    /// Calls `f` with each piece of texel `(i, j)` that lies in one of the 8
    /// triangles of the unfolding (most texels are one piece).
    fn texel_pieces(&self, i: u32, j: u32, mut f: impl FnMut(&Polygon)) {
        let n = f64::from(self.n);
        let (x0, x1) = (f64::from(i) / n * 2.0 - 1.0, f64::from(i + 1) / n * 2.0 - 1.0);
        let (z0, z1) = (f64::from(j) / n * 2.0 - 1.0, f64::from(j + 1) / n * 2.0 - 1.0);
        let square = Polygon::square(x0, x1, z0, z1);
        let one_quadrant = (x0 >= 0.0 || x1 <= 0.0) && (z0 >= 0.0 || z1 <= 0.0);
        let l1 = [x0.abs() + z0.abs(), x1.abs() + z0.abs(), x1.abs() + z1.abs(), x0.abs() + z1.abs()];
        if one_quadrant && (l1.iter().all(|&c| c <= 1.0) || l1.iter().all(|&c| c >= 1.0)) {
            return f(&square);
        }
        for sx in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                // The quadrant of signs (sx, sz), then its inner and outer triangle.
                let quadrant = square.clip(DVec2::new(sx, 0.0), 0.0).clip(DVec2::new(0.0, sz), 0.0);
                if quadrant.len < 3 {
                    continue;
                }
                let diagonal = DVec2::new(sx, sz);
                for piece in [quadrant.clip(-diagonal, -1.0), quadrant.clip(diagonal, 1.0)] {
                    if piece.len >= 3 {
                        f(&piece);
                    }
                }
            }
        }
    }

    /// Fills `out` (N * N values) with every texel's solid angle.
    pub fn solid_angles_into(&self, out: &mut [f32]) {
        let n = self.n;
        for (index, slot) in out.iter_mut().enumerate().take(self.texel_count()) {
            *slot = self.solid_angle(index as u32 % n, index as u32 / n) as f32;
        }
    }
}

/// Every texel's solid angle from one quadrant's: the map is symmetric under
/// `i -> N - 1 - i` and `j -> N - 1 - j`, so a table of `ceil(N / 2)^2` exact values
/// (in caller-owned memory) serves all N^2, for a quarter of the exact computations.
/// Where the memory given is too small, each value is computed exactly instead.
#[derive(Debug)]
pub struct SolidAngles<'t> {
    map: Octahedral,
    half: usize,
    quadrant: Option<&'t [f32]>,
}

impl<'t> SolidAngles<'t> {
    /// The table of `map` in `buffer` (at least `ceil(N / 2)^2` floats for a table).
    pub fn new(map: Octahedral, buffer: &'t mut [f32]) -> Self {
        let half = (map.n as usize).div_ceil(2);
        let quadrant = buffer.get_mut(..half * half).map(|quadrant| {
            for (index, slot) in quadrant.iter_mut().enumerate() {
                *slot = map.solid_angle((index % half) as u32, (index / half) as u32) as f32;
            }
            &*quadrant
        });
        Self { map, half, quadrant }
    }

    /// The table that [`Self::new`] made for `map` in `buffer`, reused as it is.
    pub(crate) fn from_table(map: Octahedral, buffer: &'t [f32]) -> Self {
        let half = (map.n as usize).div_ceil(2);
        Self { map, half, quadrant: buffer.get(..half * half) }
    }

    /// Whether the values come from a table (the buffer was large enough).
    pub(crate) fn has_table(&self) -> bool {
        self.quadrant.is_some()
    }

    /// Texels of the map, N^2.
    pub fn texel_count(&self) -> usize {
        self.map.texel_count()
    }

    /// The solid angle of texel `index` (`j * N + i`, below N^2).
    #[inline]
    pub fn get(&self, index: usize) -> f64 {
        let n = self.map.n as usize;
        let (i, j) = (index % n, index / n);
        match self.quadrant {
            Some(quadrant) => {
                let (qi, qj) = (i.min(n - 1 - i), j.min(n - 1 - j));
                quadrant.get(qj * self.half + qi).map_or(0.0, |&w| f64::from(w))
            }
            None => self.map.solid_angle(i as u32, j as u32),
        }
    }
}

fn sign(v: f32) -> f32 {
    if v >= 0.0 { 1.0 } else { -1.0 }
}

/// The point of the octahedron `|x| + |y| + |z| = 1` for square point `p`.
fn unfold(p: DVec2) -> DVec3 {
    let y = 1.0 - p.x.abs() - p.y.abs();
    if y >= 0.0 {
        DVec3::new(p.x, y, p.y)
    } else {
        let sx = if p.x >= 0.0 { 1.0 } else { -1.0 };
        let sz = if p.y >= 0.0 { 1.0 } else { -1.0 };
        DVec3::new((1.0 - p.y.abs()) * sx, y, (1.0 - p.x.abs()) * sz)
    }
}

/// A small convex polygon in the square, clipped in place without allocation.
#[derive(Clone, Copy)]
struct Polygon {
    points: [DVec2; 12],
    len: usize,
}

impl Polygon {
    fn square(x0: f64, x1: f64, z0: f64, z1: f64) -> Self {
        let mut points = [DVec2::ZERO; 12];
        points[..4].copy_from_slice(&[DVec2::new(x0, z0), DVec2::new(x1, z0), DVec2::new(x1, z1), DVec2::new(x0, z1)]);
        Self { points, len: 4 }
    }

    /// The part where `normal . p >= offset` (Sutherland-Hodgman, one edge).
    fn clip(&self, normal: DVec2, offset: f64) -> Self {
        let mut out = Self { points: [DVec2::ZERO; 12], len: 0 };
        let mut push = |p: DVec2| {
            if out.len < out.points.len() {
                out.points[out.len] = p;
                out.len += 1;
            }
        };
        for k in 0..self.len {
            let a = self.points[k];
            let b = self.points[(k + 1) % self.len];
            let (da, db) = (normal.dot(a) - offset, normal.dot(b) - offset);
            if da >= 0.0 {
                push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                push(a + (b - a) * (da / (da - db)));
            }
        }
        out
    }

    /// The vertices unfolded onto the octahedron. Every vertex lies in one closed
    /// triangle of the unfolding, where it is affine, so unfolding the vertices and
    /// joining them by straight lines is exact; each straight edge projects onto an
    /// arc of a great circle.
    fn lifted(&self) -> [DVec3; 12] {
        let centre = self.points[..self.len].iter().copied().sum::<DVec2>() / self.len.max(1) as f64;
        // Unfold by the centre's triangle, so that vertices on a fold get the side of
        // this piece (the two sides agree there anyway).
        let c = unfold(centre);
        let (sx, sz) = (if centre.x >= 0.0 { 1.0 } else { -1.0 }, if centre.y >= 0.0 { 1.0 } else { -1.0 });
        let lower = c.y < 0.0;
        let lift = |p: DVec2| {
            if lower {
                DVec3::new((1.0 - sz * p.y) * sx, 1.0 - sx * p.x - sz * p.y, (1.0 - sx * p.x) * sz)
            } else {
                DVec3::new(p.x, 1.0 - sx * p.x - sz * p.y, p.y)
            }
        };
        let mut out = [DVec3::ZERO; 12];
        for (slot, &p) in out.iter_mut().zip(&self.points[..self.len]) {
            *slot = lift(p);
        }
        out
    }

    /// Solid angle of the polygon unfolded onto the octahedron.
    fn solid_angle(&self) -> f64 {
        if self.len < 3 {
            return 0.0;
        }
        let v = self.lifted();
        let mut total = 0.0;
        for k in 1..self.len - 1 {
            total += triangle_solid_angle(v[0], v[k], v[k + 1]);
        }
        total.abs()
    }

    /// `integral of w dw` over the polygon unfolded onto the sphere: half the sum of
    /// `angle(a, b) * normalize(a x b)` over its edges `ab`, turned outwards.
    fn moment(&self) -> DVec3 {
        if self.len < 3 {
            return DVec3::ZERO;
        }
        let v = self.lifted();
        let mut sum = DVec3::ZERO;
        for k in 0..self.len {
            let (a, b) = (v[k].normalize(), v[(k + 1) % self.len].normalize());
            let cross = a.cross(b);
            let sine = cross.length();
            if sine > 0.0 {
                sum += cross / sine * libm::atan2(sine, a.dot(b));
            }
        }
        // The sum points inwards or outwards with the winding: the moment of a small
        // polygon points to it.
        let centre: DVec3 = v[..self.len].iter().copied().sum();
        if sum.dot(centre) < 0.0 { -0.5 * sum } else { 0.5 * sum }
    }
}

/// Van Oosterom & Strackee (1983): the solid angle of the flat triangle `abc` seen
/// from the origin.
fn triangle_solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let numerator = a.dot(b.cross(c));
    let denominator = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * libm::atan2(numerator.abs(), denominator)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solid_angles_sum_to_four_pi() {
        for n in [1, 2, 3, 5, 8, 16, 31, 32, 64, 100, 128] {
            let map = Octahedral::new(n);
            let mut sum = 0.0;
            for j in 0..n {
                for i in 0..n {
                    let w = map.solid_angle(i, j);
                    assert!(w > 0.0, "texel ({i}, {j}) of {n}: {w}");
                    sum += w;
                }
            }
            assert!((sum - 4.0 * core::f64::consts::PI).abs() < 1e-5, "N = {n}: {sum}");
        }
    }

    #[test]
    fn solid_angles_are_symmetric_and_match_a_fine_numerical_integral() {
        let map = Octahedral::new(8);
        for (i, j) in [(0, 0), (3, 3), (1, 6), (4, 2), (0, 3), (3, 0), (7, 4), (2, 1)] {
            let w = map.solid_angle(i, j);
            assert!((w - map.solid_angle(7 - i, j)).abs() < 1e-12);
            assert!((w - map.solid_angle(i, 7 - j)).abs() < 1e-12);
            assert!((w - map.solid_angle(j, i)).abs() < 1e-12);
            // Riemann sum of the Jacobian |d(dir)/dp| over 400 x 400 sub-points.
            let m = 400;
            let h = 2.0 / 8.0 / f64::from(m);
            let mut numeric = 0.0;
            for b in 0..m {
                for a in 0..m {
                    let p = DVec2::new(
                        f64::from(i) * 0.25 - 1.0 + (f64::from(a) + 0.5) * h,
                        f64::from(j) * 0.25 - 1.0 + (f64::from(b) + 0.5) * h,
                    );
                    let e = 1e-6;
                    let d = |q: DVec2| unfold(q).normalize();
                    let du = (d(p + DVec2::new(e, 0.0)) - d(p - DVec2::new(e, 0.0))) / (2.0 * e);
                    let dv = (d(p + DVec2::new(0.0, e)) - d(p - DVec2::new(0.0, e))) / (2.0 * e);
                    numeric += du.cross(dv).length() * h * h;
                }
            }
            assert!((w - numeric).abs() < 1e-4 * w, "({i}, {j}): exact {w}, numeric {numeric}");
        }
    }

    /// Against a fine Riemann sum of `w dw` (the Jacobian of the unfolding), on
    /// texels inside one face and across the folds, at N = 16 (texels of 13 degrees),
    /// where a midpoint rule of 16 x 16 sub-texels is still 7e-5 off.
    #[test]
    fn mean_directions_match_a_fine_numerical_integral() {
        let map = Octahedral::new(16);
        for (i, j) in [(0, 0), (7, 7), (1, 12), (8, 4), (0, 7), (15, 8)] {
            let m = 200;
            let h = 2.0 / 16.0 / f64::from(m);
            let (mut sum, mut weight) = (DVec3::ZERO, 0.0);
            for b in 0..m {
                for a in 0..m {
                    let p = DVec2::new(
                        f64::from(i) * 0.125 - 1.0 + (f64::from(a) + 0.5) * h,
                        f64::from(j) * 0.125 - 1.0 + (f64::from(b) + 0.5) * h,
                    );
                    let e = 1e-6;
                    let d = |q: DVec2| unfold(q).normalize();
                    let du = (d(p + DVec2::new(e, 0.0)) - d(p - DVec2::new(e, 0.0))) / (2.0 * e);
                    let dv = (d(p + DVec2::new(0.0, e)) - d(p - DVec2::new(0.0, e))) / (2.0 * e);
                    let dw = du.cross(dv).length() * h * h;
                    sum += d(p) * dw;
                    weight += dw;
                }
            }
            let (exact, numeric) = (map.mean_direction(i, j), (sum / weight).as_vec3());
            assert!(exact.length() < 1.0 && exact.length() > 0.99, "({i}, {j}): {exact}");
            assert!(exact.abs_diff_eq(numeric, 1e-6), "({i}, {j}): {exact} against {numeric}");
        }
    }

    #[test]
    fn texel_centres_round_trip() {
        for n in [1, 2, 7, 8, 32, 64, 128] {
            let map = Octahedral::new(n);
            for j in 0..n {
                for i in 0..n {
                    let d = map.texel_direction(i, j);
                    assert!((d.length() - 1.0).abs() < 1e-5);
                    assert_eq!(map.texel_of(d), (i, j), "N = {n}");
                }
            }
        }
    }

    #[test]
    fn encode_decode_round_trip_and_poles() {
        assert!(Octahedral::decode(glam::Vec2::ZERO).abs_diff_eq(Vec3::Y, 1e-6));
        assert!(Octahedral::decode(glam::Vec2::new(1.0, 1.0)).abs_diff_eq(-Vec3::Y, 1e-6));
        for k in 0..500 {
            let t = k as f32 * 0.618;
            let d = Vec3::new(libm::sinf(t * 3.1), libm::cosf(t * 1.7), libm::sinf(t * 0.9 + 1.0)).normalize();
            let back = Octahedral::decode(Octahedral::encode(d));
            assert!(back.abs_diff_eq(d, 1e-5), "{d} -> {back}");
        }
    }

    /// The quadrant table gives every texel's exact solid angle (to f32), at odd and
    /// even N; with too little memory it computes them, the same.
    #[test]
    fn the_solid_angle_table_matches_every_texel() {
        let mut buffer = [0.0f32; 64 * 64];
        for n in [1, 2, 3, 7, 8, 31, 32, 127, 128] {
            let map = Octahedral::new(n);
            let table = SolidAngles::new(map, &mut buffer);
            assert!(table.quadrant.is_some(), "N = {n} fits");
            for index in 0..map.texel_count() {
                let exact = map.solid_angle(index as u32 % n, index as u32 / n);
                let got = table.get(index);
                assert!((got - exact).abs() <= 1e-6 * exact, "N = {n}, texel {index}: {got} vs {exact}");
            }
        }
        let map = Octahedral::new(130);
        let computed = SolidAngles::new(map, &mut buffer);
        assert!(computed.quadrant.is_none(), "65^2 values do not fit in 64^2");
        assert_eq!(computed.get(1234), map.solid_angle(1234 % 130, 1234 / 130));
    }
}
