//! Baking against scenes whose transfer is known in closed form, and determinism.

mod common;

use glam::Vec3;
use nbf_trainer::io::mesh::{Mesh, area_weighted_normals};
use nbf_trainer::scene::bake::BakeSettings;
use nbf_trainer::scene::bake::rays::{bake_range, bake_vertex};
use nbf_trainer::scene::raycast::RayScene;
use nbf_trainer::scene::truth::solid_angles;

/// A mesh of triangles plus extra isolated vertices (the points we bake).
fn scene(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Mesh {
    let normals = area_weighted_normals(&positions, &triangles);
    Mesh { positions, normals, triangles }
}

fn bake_point(mesh: &Mesh, p: Vec3, n: Vec3, settings: &BakeSettings) -> Vec<f32> {
    let scene = RayScene::new(&mesh.positions, &mesh.triangles);
    let mut out = vec![half::f16::ZERO; (settings.resolution * settings.resolution) as usize];
    bake_vertex(&scene, settings, 0, p, n, 1e-4, &mut out);
    out.iter().map(|x| x.to_f32()).collect()
}

/// `sum_t T'_t dw_t`: the cosine-weighted unoccluded solid angle (pi when nothing occludes).
fn integral(transfer: &[f32], n: u32) -> f64 {
    transfer.iter().zip(solid_angles(n)).map(|(&t, w)| f64::from(t) * f64::from(w)).sum()
}

fn big_plane(normal: Vec3) -> Mesh {
    let (u, v) = (normal.any_orthonormal_vector() * 100.0, normal.cross(normal.any_orthonormal_vector()) * 100.0);
    let corners = vec![-u - v, u - v, u + v, -u + v];
    scene(corners, vec![[0, 1, 2], [0, 2, 3]])
}

#[test]
fn an_unoccluded_plane_sees_the_cosine() {
    let settings = BakeSettings { resolution: 32, rays_per_texel: 4, ..BakeSettings::default() };
    for normal in [Vec3::Y, Vec3::new(0.3, 0.8, -0.5).normalize()] {
        let plane = big_plane(normal);
        let t = bake_point(&plane, Vec3::ZERO, normal, &settings);
        let map = nbf_runtime::octahedral::Octahedral::new(32);
        for (i, &v) in t.iter().enumerate() {
            let centre = map.texel_direction(i as u32 % 32, i as u32 / 32);
            // Within a texel the cosine varies by about the texel's angular size.
            assert!((v - normal.dot(centre).max(0.0)).abs() < 0.08, "texel {i}: {v}");
        }
        // Under a constant environment, Lhat = 1 / (4 pi): y = pi / (4 pi) = 1/4.
        let y = integral(&t, 32) / (4.0 * std::f64::consts::PI);
        assert!((y - 0.25).abs() < 0.25 * 0.005, "y = {y}");
    }
}

#[test]
fn a_point_inside_a_closed_box_sees_nothing() {
    let c: Vec<Vec3> =
        (0..8).map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32) * 2.0 - 1.0).collect();
    let faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
    let triangles = faces.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).collect();
    let cube = scene(c, triangles);
    let inside = Vec3::new(0.1, -0.2, 0.3);
    let tracer = RayScene::new(&cube.positions, &cube.triangles);
    for axis in [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z] {
        assert!(!tracer.unoccluded(inside, axis), "a ray along {axis} escaped the box");
    }
    let settings = BakeSettings { resolution: 16, rays_per_texel: 2, ..BakeSettings::default() };
    for normal in [Vec3::Y, Vec3::X, Vec3::new(-0.2, -0.9, 0.4).normalize()] {
        let t = bake_point(&cube, Vec3::new(0.1, -0.2, 0.3), normal, &settings);
        let leaks: Vec<(usize, f32)> = t.iter().copied().enumerate().filter(|&(_, v)| v != 0.0).collect();
        assert!(leaks.is_empty(), "light leaked into the box: {leaks:?}");
    }
}

#[test]
fn a_disc_overhead_hides_a_known_cone() {
    // A disc of radius r at height h over a point facing up hides the cone of
    // half-angle a, tan a = r / h; the cosine-weighted visible solid angle is
    // pi - pi sin^2 a = pi cos^2 a.
    let (r, h) = (1.0f32, 0.75f32);
    let segments = 256;
    let mut positions = vec![Vec3::new(0.0, h, 0.0)];
    for s in 0..segments {
        let angle = s as f32 / segments as f32 * std::f32::consts::TAU;
        positions.push(Vec3::new(r * angle.cos(), h, r * angle.sin()));
    }
    let triangles = (0..segments).map(|s| [0, 1 + s, 1 + (s + 1) % segments]).collect();
    let disc = scene(positions, triangles);
    let settings = BakeSettings { resolution: 64, rays_per_texel: 4, ..BakeSettings::default() };
    let t = bake_point(&disc, Vec3::ZERO, Vec3::Y, &settings);
    let cos2 = f64::from(h * h / (h * h + r * r));
    let expected = std::f64::consts::PI * cos2;
    let got = integral(&t, 64);
    assert!((got - expected).abs() < 0.01 * expected, "visible {got}, expected {expected}");
}

#[test]
fn a_bake_is_bit_identical_across_runs_and_thread_counts() {
    // A small bumpy grid that shadows itself.
    let mesh = common::bumpy_grid(12, 0.0, 0.1, 17.0, 13.0);
    let scene = RayScene::new(&mesh.positions, &mesh.triangles);
    let settings = BakeSettings { resolution: 8, rays_per_texel: 3, seed: 42, ..BakeSettings::default() };
    let bake = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut out = Vec::new();
        pool.install(|| {
            bake_range(&mesh, &scene, &settings, 0..144, &indicatif::ProgressBar::hidden(), |v| {
                out.extend(v.iter().map(|x| x.to_bits()));
                Ok(())
            })
            .unwrap()
        });
        out
    };
    let one = bake(1);
    assert_eq!(one, bake(1), "two runs differ");
    assert_eq!(one, bake(2), "thread counts differ");
    assert!(one.iter().any(|&b| b != 0) && one.iter().any(|&b| half::f16::from_bits(b).to_f32() < 0.99));
}
