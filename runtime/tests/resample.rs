//! The resamplers keep energy exactly, reproduce smooth maps, and rotate.

use glam::{Quat, Vec3};
use nbf_runtime::octahedral::Octahedral;
use nbf_runtime::resample::{
    Cubemap, Equirect, cube_direction, energy, equirect_direction, resample_cubemap, resample_equirect,
};

/// A smooth sky: brighter towards +Y and +X, different per channel.
fn sky(d: Vec3) -> [f32; 3] {
    [1.0 + 0.5 * d.y, 1.0 + 0.3 * d.x, 0.8 + 0.2 * d.z * d.y]
}

fn equirect(w: u32, h: u32, f: impl Fn(Vec3) -> [f32; 3]) -> Vec<[f32; 3]> {
    let mut px = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let theta = std::f64::consts::PI * (f64::from(y) + 0.5) / f64::from(h);
            let phi = 2.0 * std::f64::consts::PI * (f64::from(x) + 0.5) / f64::from(w);
            px.push(f(equirect_direction(theta, phi).as_vec3()));
        }
    }
    px
}

fn source_energy(w: u32, h: u32, px: &[[f32; 3]]) -> [f64; 3] {
    let mut e = [0.0; 3];
    for (i, p) in px.iter().enumerate() {
        let y = (i as u32 / w) as f64;
        let (t0, t1) = (std::f64::consts::PI * y / f64::from(h), std::f64::consts::PI * (y + 1.0) / f64::from(h));
        let dw = 2.0 * std::f64::consts::PI / f64::from(w) * (t0.cos() - t1.cos());
        for c in 0..3 {
            e[c] += f64::from(p[c].max(0.0)) * dw;
        }
    }
    e
}

#[test]
fn equirect_keeps_energy_even_for_a_one_pixel_sun() {
    let (w, h) = (512, 256);
    let mut px = equirect(w, h, sky);
    px[40 * w as usize + 100] = [30000.0, 25000.0, 20000.0];
    px[3] = [-0.5, 0.0, 0.0]; // lossy compression left a negative: clamped
    for n in [8, 32, 64, 128] {
        let mut out = vec![[0.0; 3]; (n * n) as usize];
        resample_equirect(&Equirect { width: w, height: h, pixels: &px }, Quat::IDENTITY, n, &mut out).unwrap();
        let (src, dst) = (source_energy(w, h, &px), energy(&out, n));
        for c in 0..3 {
            assert!((src[c] - dst[c]).abs() < 1e-4 * src[c], "N = {n}, channel {c}: {} vs {}", src[c], dst[c]);
        }
    }
}

/// The sun (0.53 degrees) is a third of a texel at N = 128: rotated, it keeps its
/// energy, and the energy stays where the sun is, in the texels around its direction.
#[test]
fn a_sun_smaller_than_a_texel_keeps_its_energy_where_it_is_at_128() {
    let (w, h) = (2048u32, 1024u32);
    let sun = equirect_direction(1.1, 2.0).as_vec3();
    let radius = 0.265f32.to_radians();
    let px = equirect(w, h, |d| if d.angle_between(sun) < radius { [6.0e4, 5.0e4, 4.0e4] } else { [0.0; 3] });
    let src = source_energy(w, h, &px);
    assert!(src[0] > 0.0);
    let n = 128;
    let map = Octahedral::new(n);
    for rotation in [Quat::IDENTITY, Quat::from_rotation_y(0.7) * Quat::from_rotation_x(0.1)] {
        let mut out = vec![[0.0; 3]; (n * n) as usize];
        resample_equirect(&Equirect { width: w, height: h, pixels: &px }, rotation, n, &mut out).unwrap();
        let all = energy(&out, n);
        // Within 2.5 degrees of the sun: its texel and the neighbours its disc reaches.
        let near: Vec<[f32; 3]> = (0..n * n)
            .map(|t| {
                let d = map.texel_direction(t % n, t / n);
                if d.angle_between(rotation * sun) < 2.5f32.to_radians() { out[t as usize] } else { [0.0; 3] }
            })
            .collect();
        let near = energy(&near, n);
        for c in 0..3 {
            assert!((all[c] - src[c]).abs() < 0.01 * src[c], "{rotation}: channel {c}: {} vs {}", all[c], src[c]);
            assert!(near[c] > 0.99 * src[c], "{rotation}: channel {c}: {} of {} near the sun", near[c], src[c]);
        }
    }
}

#[test]
fn equirect_reproduces_a_smooth_map() {
    let (w, h) = (1024, 512);
    let px = equirect(w, h, sky);
    let n = 32;
    let mut out = vec![[0.0; 3]; n * n];
    resample_equirect(&Equirect { width: w, height: h, pixels: &px }, Quat::IDENTITY, n as u32, &mut out).unwrap();
    let map = Octahedral::new(n as u32);
    for (t, texel) in out.iter().enumerate() {
        let expected = sky(map.texel_direction((t % n) as u32, (t / n) as u32));
        for c in 0..3 {
            assert!((texel[c] - expected[c]).abs() < 0.05 * expected[c], "texel {t}: {texel:?} vs {expected:?}");
        }
    }
}

#[test]
fn cubemap_and_equirect_agree() {
    let size = 128u32;
    let mut px = Vec::new();
    for face in 0..6 {
        for v in 0..size {
            for u in 0..size {
                let s = (f64::from(u) + 0.5) / f64::from(size) * 2.0 - 1.0;
                let t = (f64::from(v) + 0.5) / f64::from(size) * 2.0 - 1.0;
                px.push(sky(cube_direction(face, s, t).normalize().as_vec3()));
            }
        }
    }
    let n = 16u32;
    let mut from_cube = vec![[0.0; 3]; (n * n) as usize];
    resample_cubemap(&Cubemap { size, pixels: &px }, Quat::IDENTITY, n, &mut from_cube).unwrap();
    let eq = equirect(1024, 512, sky);
    let mut from_eq = vec![[0.0; 3]; (n * n) as usize];
    resample_equirect(&Equirect { width: 1024, height: 512, pixels: &eq }, Quat::IDENTITY, n, &mut from_eq).unwrap();
    for (a, b) in from_cube.iter().zip(&from_eq) {
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 0.03 * b[c], "{a:?} vs {b:?}");
        }
    }
    let e = energy(&from_cube, n);
    let exact = [4.0 * std::f64::consts::PI, 4.0 * std::f64::consts::PI, 0.8 * 4.0 * std::f64::consts::PI];
    for c in 0..3 {
        assert!((e[c] - exact[c]).abs() < 1e-3 * exact[c], "{e:?}");
    }
}

#[test]
fn rotation_moves_a_sun() {
    let (w, h) = (256, 128);
    let mut px = vec![[0.0f32; 3]; (w * h) as usize];
    // A bright pixel just above the horizon at phi ~ 0: direction ~ +X.
    px[(h / 2 - 1) as usize * w as usize] = [100.0, 100.0, 100.0];
    let n = 16u32;
    let rotation = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2); // +X -> -Z
    let mut out = vec![[0.0; 3]; (n * n) as usize];
    resample_equirect(&Equirect { width: w, height: h, pixels: &px }, rotation, n, &mut out).unwrap();
    let brightest = (0..out.len()).max_by(|&a, &b| out[a][0].total_cmp(&out[b][0])).unwrap();
    let map = Octahedral::new(n);
    let d = map.texel_direction(brightest as u32 % n, brightest as u32 / n);
    assert!(d.dot(-Vec3::Z) > 0.9, "sun went to {d}");
}

#[test]
fn bad_input_is_an_error() {
    let px = vec![[f32::NAN, 0.0, 0.0]; 8];
    let mut out = vec![[0.0; 3]; 4];
    let src = Equirect { width: 4, height: 2, pixels: &px };
    assert!(resample_equirect(&src, Quat::IDENTITY, 2, &mut out).is_err());
    let ok = vec![[1.0; 3]; 8];
    assert!(resample_equirect(&Equirect { width: 4, height: 2, pixels: &ok }, Quat::IDENTITY, 3, &mut out).is_err());
    assert!(resample_equirect(&Equirect { width: 5, height: 2, pixels: &ok }, Quat::IDENTITY, 2, &mut out).is_err());
    assert!(resample_cubemap(&Cubemap { size: 2, pixels: &ok }, Quat::IDENTITY, 2, &mut out).is_err());
}
