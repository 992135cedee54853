//! The prepared resampler, which turns a map (equirect or cubemap) every frame:
//! energy exact under any rotation, a sun where it is, the exact resampler's map to
//! about a texel's blur, the same from its storage alone, and errors for bad input.

use glam::{Quat, Vec3};
use nbf_runtime::Error;
use nbf_runtime::octahedral::Octahedral;
use nbf_runtime::resample::{
    Cubemap, Equirect, PreparedMap, cube_direction, energy, equirect_direction, resample_cubemap, resample_equirect,
};
use nbf_runtime::sky::{Sky, SkyParams};

fn equirect(w: u32, h: u32, f: impl Fn(Vec3) -> [f32; 3]) -> Vec<[f32; 3]> {
    let mut px = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let theta = std::f64::consts::PI * (f64::from(y) + 0.5) / f64::from(h);
            let phi = std::f64::consts::TAU * (f64::from(x) + 0.5) / f64::from(w);
            px.push(f(equirect_direction(theta, phi).as_vec3()));
        }
    }
    px
}

fn exact(src: &Equirect<'_>, rotation: Quat, n: u32) -> Vec<[f32; 3]> {
    let mut out = vec![[0.0; 3]; (n * n) as usize];
    resample_equirect(src, rotation, n, &mut out).unwrap();
    out
}

fn prepared(src: &Equirect<'_>, rotation: Quat, n: u32) -> Vec<[f32; 3]> {
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(src.width, src.height, n).unwrap()];
    let map = PreparedMap::from_equirect(src, n, &mut storage).unwrap();
    let mut out = vec![[0.0; 3]; (n * n) as usize];
    map.resample_into(rotation, &mut out).unwrap();
    out
}

const TURNS: [Quat; 3] =
    [Quat::IDENTITY, Quat::from_xyzw(0.0, 0.2955, 0.0, 0.9553), Quat::from_xyzw(0.3, 0.1, -0.2, 0.9274)];

/// A sun of one source pixel, anywhere, turned any way, at every N: the map's
/// energy is the source's to float rounding (the bilinear weights sum to 1).
#[test]
fn the_energy_is_exact_under_any_rotation() {
    let (w, h) = (512, 256);
    let sky = Sky::new(SkyParams { elevation_degrees: 30.0, ..SkyParams::default() }).unwrap();
    let mut px = equirect(w, h, |d| sky.radiance(d));
    px[7 * w as usize + 300] = [3.0e5, 2.5e5, 2.0e5];
    let src = Equirect { width: w, height: h, pixels: &px };
    for n in [8, 32, 64, 128] {
        let reference = energy(&exact(&src, Quat::IDENTITY, n), n);
        for rotation in TURNS {
            let e = energy(&prepared(&src, rotation.normalize(), n), n);
            for c in 0..3 {
                assert!(
                    (e[c] - reference[c]).abs() < 1e-5 * reference[c],
                    "N = {n}, {rotation}: {e:?} vs {reference:?}"
                );
            }
        }
    }
}

/// The sun (0.53 degrees, a third of a texel at 128), near the horizon, halfway up and
/// near the zenith: its energy stays in the texels whose centres are within twice the
/// largest texel's side of where it is turned to (a splat's reach).
#[test]
fn a_sun_keeps_its_energy_where_it_is() {
    let (w, h, n) = (2048u32, 1024u32, 128u32);
    let map = Octahedral::new(n);
    let largest = (0..n * n).map(|t| map.solid_angle(t % n, t / n)).fold(0.0, f64::max);
    let reach = 2.0 * largest.sqrt() as f32;
    for theta in [1.55, 1.1, 0.08] {
        let sun = equirect_direction(theta, 2.0).as_vec3();
        let radius = 0.265f32.to_radians();
        let px = equirect(w, h, |d| if d.angle_between(sun) < radius { [6.0e4, 5.0e4, 4.0e4] } else { [0.0; 3] });
        let src = Equirect { width: w, height: h, pixels: &px };
        for rotation in TURNS {
            let rotation = rotation.normalize();
            let out = prepared(&src, rotation, n);
            let all = energy(&out, n)[0];
            let near: Vec<[f32; 3]> = (0..n * n)
                .map(|t| {
                    let d = map.texel_direction(t % n, t / n);
                    if d.angle_between(rotation * sun) < reach { out[t as usize] } else { [0.0; 3] }
                })
                .collect();
            let near = energy(&near, n)[0];
            assert!(near > 0.999 * all, "theta {theta}, {rotation}: {near} of {all} near the sun");
        }
    }
}

/// Solid-angle-weighted relative L2 distance of channel 0.
fn relative_l2(a: &[[f32; 3]], b: &[[f32; 3]], n: u32) -> f64 {
    let map = Octahedral::new(n);
    let (mut num, mut den) = (0.0, 0.0);
    for (t, (x, y)) in a.iter().zip(b).enumerate() {
        let w = map.solid_angle(t as u32 % n, t as u32 / n);
        num += f64::from(x[0] - y[0]).powi(2) * w;
        den += f64::from(y[0]).powi(2) * w;
    }
    (num / den).sqrt()
}

/// Against the exact resampler: a constant map and skies, texel by texel (the
/// blur and the aliasing where texels are smallest, at the octahedron's vertices:
/// 3.3 to 4.0% relative L2 when written), and what a diffuse surface sees (the
/// irradiance at 64 normals: within 2.1e-5 when written).
#[test]
fn it_is_the_exact_resampler_to_about_a_texel() {
    let (w, h, n) = (1024, 512, 128);
    let map = Octahedral::new(n);
    let skies: Vec<Sky> = [3.0, 25.0, 80.0]
        .map(|e| Sky::new(SkyParams { elevation_degrees: e, azimuth_degrees: 40.0, ..SkyParams::default() }).unwrap())
        .into();
    let mut maps = vec![equirect(w, h, |_| [1.0; 3])];
    maps.extend(skies.iter().map(|sky| equirect(w, h, |d| sky.radiance(d))));
    let rotation = Quat::from_rotation_y(0.3);
    for (m, px) in maps.iter().enumerate() {
        let src = Equirect { width: w, height: h, pixels: px };
        let (reference, fast) = (exact(&src, rotation, n), prepared(&src, rotation, n));
        let distance = relative_l2(&fast, &reference, n);
        assert!(distance < 0.05, "map {m}: {distance}");
        for k in 0..64 {
            let z = 1.0 - 2.0 * (k as f32 + 0.5) / 64.0;
            let (r, a) = ((1.0 - z * z).sqrt(), k as f32 * 2.399_963);
            let normal = Vec3::new(r * a.cos(), z, r * a.sin());
            let irradiance = |texels: &[[f32; 3]]| -> f64 {
                (0..n * n)
                    .map(|t| {
                        let cos = f64::from(normal.dot(map.texel_direction(t % n, t / n)).max(0.0));
                        cos * map.solid_angle(t % n, t / n) * f64::from(texels[t as usize][0])
                    })
                    .sum()
            };
            let (a, b) = (irradiance(&fast), irradiance(&reference));
            assert!((a - b).abs() < 2e-4 * b, "map {m}, normal {normal}: {a} vs {b}");
        }
    }
}

/// A caller that keeps only the storage (the C ABI) gets the same map back.
#[test]
fn the_storage_alone_gives_the_same_map() {
    let (w, h, n) = (256, 128, 32);
    let px = equirect(w, h, |d| [1.0 + d.y, 2.0 - d.x, 0.5]);
    let src = Equirect { width: w, height: h, pixels: &px };
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(w, h, n).unwrap()];
    let rotation = Quat::from_rotation_x(0.4);
    let mut first = vec![[0.0; 3]; (n * n) as usize];
    PreparedMap::from_equirect(&src, n, &mut storage).unwrap().resample_into(rotation, &mut first).unwrap();
    let mut again = vec![[1.0; 3]; (n * n) as usize];
    let read_back = PreparedMap::from_storage(&storage).unwrap();
    read_back.resample_into(rotation, &mut again).unwrap();
    assert_eq!(first, again);
    // The storage it uses is what the length asked for, and that much alone reads back.
    assert_eq!(read_back.storage_len(), storage.len());
    assert!(PreparedMap::from_storage(&storage[..read_back.storage_len() - 1]).is_err());
}

#[test]
fn bad_input_is_an_error_and_any_storage_is_safe() {
    let ok = vec![[1.0f32; 3]; 64 * 32];
    let src = Equirect { width: 64, height: 32, pixels: &ok };
    let len = PreparedMap::equirect_storage_len(64, 32, 8).unwrap();
    let mut storage = vec![0.0f32; len];
    let short = &mut vec![0.0f32; len - 1];
    assert!(matches!(PreparedMap::from_equirect(&src, 8, short), Err(Error::WrongLength { .. })));
    assert!(matches!(PreparedMap::from_equirect(&src, 0, &mut storage), Err(Error::OutOfRange { .. })));
    let tall = vec![[1.0f32; 3]; 70_000];
    let tall = Equirect { width: 1, height: 70_000, pixels: &tall };
    assert!(matches!(PreparedMap::from_equirect(&tall, 8, &mut storage), Err(Error::OutOfRange { .. })));
    let wrong = Equirect { width: 63, height: 32, pixels: &ok };
    assert!(matches!(PreparedMap::from_equirect(&wrong, 8, &mut storage), Err(Error::WrongLength { .. })));
    let mut nan = ok.clone();
    nan[100] = [f32::NAN, 0.0, 0.0];
    let bad = Equirect { width: 64, height: 32, pixels: &nan };
    assert!(matches!(PreparedMap::from_equirect(&bad, 8, &mut storage), Err(Error::NonFiniteTexel { index: 100 })));
    let map = PreparedMap::from_equirect(&src, 8, &mut storage).unwrap();
    assert!(matches!(map.resample_into(Quat::IDENTITY, &mut [[0.0; 3]; 63]), Err(Error::WrongLength { .. })));
    assert!(PreparedMap::from_storage(&storage[..len - 1]).is_err());
    // Sizes no storage holds, answered at once.
    for (w, h, n) in [(u32::MAX, u32::MAX, u32::MAX), (64, 32, 0), (0, 32, 8), (1 << 17, 32, 8)] {
        assert_eq!(PreparedMap::equirect_storage_len(w, h, n), None);
        assert_eq!(PreparedMap::cubemap_storage_len(w, n), None);
    }
    let faces = vec![[1.0f32; 3]; 6 * 16 * 16];
    let cube = Cubemap { size: 16, pixels: &faces[1..] };
    assert!(matches!(PreparedMap::from_cubemap(&cube, 8, &mut storage), Err(Error::WrongLength { .. })));
    let cube = Cubemap { size: 16, pixels: &faces };
    let short = &mut vec![0.0f32; PreparedMap::cubemap_storage_len(16, 8).unwrap() - 1];
    assert!(matches!(PreparedMap::from_cubemap(&cube, 8, short), Err(Error::WrongLength { .. })));
    // Storage of hostile floats, behind a true header or read as one: an error or a
    // map, never a panic; behind headers that do not fit the storage, an error.
    for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -f32::MAX, 1e-45] {
        let mut hostile = vec![value; len];
        hostile[..2].copy_from_slice(&storage[..2]);
        let map = PreparedMap::from_storage(&hostile).unwrap();
        let _ = map.resample_into(Quat::from_rotation_z(0.2), &mut [[0.0; 3]; 64]);
        let headless = vec![value; len];
        if let Ok(map) = PreparedMap::from_storage(&headless) {
            let _ = map.resample_into(Quat::IDENTITY, &mut vec![[0.0; 3]; (map.n() * map.n()) as usize]);
        }
    }
    for header in [[0u32, 10], [8, u32::MAX], [u32::MAX, 1], [8, (len / 7) as u32]] {
        let mut hostile = storage.clone();
        hostile[..2].copy_from_slice(&header.map(f32::from_bits));
        assert!(PreparedMap::from_storage(&hostile).is_err(), "{header:?}");
    }
    assert!(PreparedMap::from_storage(&[]).is_err());
    let bright = vec![[f32::MAX; 3]; 64 * 32];
    let src = Equirect { width: 64, height: 32, pixels: &bright };
    let map = PreparedMap::from_equirect(&src, 8, &mut storage).unwrap();
    assert!(matches!(map.resample_into(Quat::IDENTITY, &mut [[0.0; 3]; 64]), Err(Error::Overflow { .. })));
}

fn cubemap(size: u32, f: impl Fn(Vec3) -> [f32; 3]) -> Vec<[f32; 3]> {
    let mut px = Vec::with_capacity((6 * size * size) as usize);
    for face in 0..6 {
        for v in 0..size {
            for u in 0..size {
                let s = (f64::from(u) + 0.5) / f64::from(size) * 2.0 - 1.0;
                let t = (f64::from(v) + 0.5) / f64::from(size) * 2.0 - 1.0;
                px.push(f(cube_direction(face, s, t).normalize().as_vec3()));
            }
        }
    }
    px
}

/// A cubemap prepared: its energy the exact cubemap resampler's under any rotation,
/// the sun where that one puts it, and the sky away from the sun within 4% of it on
/// the mean over texels (2.5% when written: the aliasing where texels are smallest).
#[test]
fn a_cubemap_is_prepared_as_an_equirect_is() {
    let (size, n) = (256u32, 64u32);
    let sky = Sky::new(SkyParams { elevation_degrees: 20.0, azimuth_degrees: 70.0, ..SkyParams::default() }).unwrap();
    let mut px = cubemap(size, |d| sky.radiance(d));
    // A sun of one pixel (the sky's own disc is smaller than these pixels).
    px[(4 * size * size + 100 * size + 170) as usize] = [2.0e5, 1.8e5, 1.5e5];
    let src = Cubemap { size, pixels: &px };
    let mut storage = vec![0.0f32; PreparedMap::cubemap_storage_len(size, n).unwrap()];
    let map = PreparedMap::from_cubemap(&src, n, &mut storage).unwrap();
    let octahedral = Octahedral::new(n);
    for rotation in TURNS {
        let rotation = rotation.normalize();
        let mut reference = vec![[0.0; 3]; (n * n) as usize];
        resample_cubemap(&src, rotation, n, &mut reference).unwrap();
        let mut fast = vec![[0.0; 3]; (n * n) as usize];
        map.resample_into(rotation, &mut fast).unwrap();
        let (e, r) = (energy(&fast, n), energy(&reference, n));
        for c in 0..3 {
            assert!((e[c] - r[c]).abs() < 1e-4 * r[c], "{rotation}: {e:?} vs {r:?}");
        }
        let brightest = |m: &[[f32; 3]]| (0..m.len()).max_by(|&a, &b| m[a][0].total_cmp(&m[b][0])).unwrap() as u32;
        let (a, b) = (brightest(&fast), brightest(&reference));
        let (da, db) = (octahedral.texel_direction(a % n, a / n), octahedral.texel_direction(b % n, b / n));
        assert!(da.angle_between(db) < 4f32.to_radians(), "{rotation}: the sun at {da} against {db}");
        // Away from the sun (whose splitting between texels differs), texel by texel.
        let away: Vec<f64> = (0..n * n)
            .filter(|&t| octahedral.texel_direction(t % n, t / n).angle_between(db) > 10f32.to_radians())
            .map(|t| f64::from((fast[t as usize][1] - reference[t as usize][1]) / reference[t as usize][1]).abs())
            .collect();
        let mean = away.iter().sum::<f64>() / away.len() as f64;
        assert!(mean < 0.04, "{rotation}: mean relative difference {mean} away from the sun");
    }
    let count = map.pixel_count();
    assert_eq!(PreparedMap::from_storage(&storage).unwrap().pixel_count(), count);
}

/// A side of prime length has no divisor near the prepared pixel's size: it is cut
/// into runs of uneven length, so a 2048 x 1021 map (or a cubemap of 509) prepares
/// about as many pixels as its neighbour of even size, not every source pixel, and
/// gives the exact resampler's map as closely.
#[test]
fn a_side_of_prime_length_is_prepared_as_its_neighbours() {
    let n = 128;
    let sky = Sky::new(SkyParams { elevation_degrees: 25.0, azimuth_degrees: 40.0, ..SkyParams::default() }).unwrap();
    let count = |w, h| PreparedMap::equirect_storage_len(w, h, n).unwrap();
    let (prime, even) = (count(2048, 1021), count(2048, 1024));
    assert!(prime < even * 11 / 10, "2048 x 1021: {prime} floats of storage against {even} at 2048 x 1024");
    let cubes = (PreparedMap::cubemap_storage_len(509, n).unwrap(), PreparedMap::cubemap_storage_len(512, n).unwrap());
    assert!(cubes.0 < cubes.1 * 11 / 10, "faces of 509: {} floats against {} at 512", cubes.0, cubes.1);
    let (w, h) = (1024, 509);
    let px = equirect(w, h, |d| sky.radiance(d));
    let src = Equirect { width: w, height: h, pixels: &px };
    let rotation = Quat::from_rotation_y(0.3);
    let (reference, fast) = (exact(&src, rotation, n), prepared(&src, rotation, n));
    let e = (energy(&fast, n), energy(&reference, n));
    for c in 0..3 {
        assert!((e.0[c] - e.1[c]).abs() < 1e-4 * e.1[c], "{e:?}");
    }
    let distance = relative_l2(&fast, &reference, n);
    assert!(distance < 0.05, "1024 x 509: {distance}");
    let faces = cubemap(509, |d| sky.radiance(d));
    let cube = Cubemap { size: 509, pixels: &faces };
    let mut storage = vec![0.0f32; cubes.0];
    let mut fast = vec![[0.0; 3]; (n * n) as usize];
    PreparedMap::from_cubemap(&cube, n, &mut storage).unwrap().resample_into(rotation, &mut fast).unwrap();
    let mut reference = vec![[0.0; 3]; (n * n) as usize];
    resample_cubemap(&cube, rotation, n, &mut reference).unwrap();
    let distance = relative_l2(&fast, &reference, n);
    assert!(distance < 0.05, "faces of 509: {distance}");
}

/// Preparing that fails midway (a NaN pixel) leaves no map in the storage: neither
/// the new one nor the map it held before, partly overwritten.
#[test]
fn a_failed_prepare_leaves_no_map_in_the_storage() {
    let (w, h, n) = (64, 32, 8);
    let good = equirect(w, h, |d| [1.0 + d.y, 1.0, 1.0]);
    let mut bad = equirect(w, h, |_| [2.0; 3]);
    bad[(w * h / 2) as usize] = [f32::NAN, 0.0, 0.0];
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(w, h, n).unwrap()];
    PreparedMap::from_equirect(&Equirect { width: w, height: h, pixels: &good }, n, &mut storage).unwrap();
    assert!(PreparedMap::from_storage(&storage).is_ok());
    let failed = PreparedMap::from_equirect(&Equirect { width: w, height: h, pixels: &bad }, n, &mut storage);
    assert!(matches!(failed, Err(Error::NonFiniteTexel { .. })));
    assert!(PreparedMap::from_storage(&storage).is_err(), "a failed prepare left a map behind");
    let faces = vec![[1.0f32; 3]; 6 * 16 * 16];
    let mut storage = vec![0.0f32; PreparedMap::cubemap_storage_len(16, n).unwrap()];
    PreparedMap::from_cubemap(&Cubemap { size: 16, pixels: &faces }, n, &mut storage).unwrap();
    let mut nan = faces.clone();
    nan[700] = [0.0, f32::INFINITY, 0.0];
    assert!(PreparedMap::from_cubemap(&Cubemap { size: 16, pixels: &nan }, n, &mut storage).is_err());
    assert!(PreparedMap::from_storage(&storage).is_err(), "a failed cubemap prepare left a map behind");
}
