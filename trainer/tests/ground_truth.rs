//! The baked double product against an independent Monte Carlo estimate: shadow rays
//! straight against the source equirectangular image, no octahedral map involved.

mod common;

use nbf_runtime::resample::resample_equirect;
use nbf_trainer::io::image::{EquirectImage, load_equirect};
use nbf_trainer::io::mesh::{Mesh, UpAxis};
use nbf_trainer::scene::bake::BakeSettings;
use nbf_trainer::scene::bake::rays::bake_vertex;
use nbf_trainer::scene::raycast::RayScene;
use nbf_trainer::scene::truth::{monte_carlo, solid_angles};

/// Relative difference between `sum_t L_t T'_t dw_t` and the Monte Carlo estimate,
/// over the vertices and channels: `sum |baked - mc| / sum mc` (dim vertices in deep
/// shadow, where Monte Carlo itself is noisiest, weigh little).
fn difference(mesh: &Mesh, source: &EquirectImage, vertices: &[u32], n: u32) -> f64 {
    let scene = RayScene::new(&mesh.positions, &mesh.triangles);
    let settings = BakeSettings { resolution: n, rays_per_texel: 8, ..BakeSettings::default() };
    let offset = settings.epsilon * mesh.scale();
    let mut octahedral = vec![[0.0f32; 3]; (n * n) as usize];
    resample_equirect(&source.view(), glam::Quat::IDENTITY, n, &mut octahedral).unwrap();
    let dw = solid_angles(n);
    let (mut diff, mut total) = (0.0f64, 0.0f64);
    for &v in vertices {
        let (p, normal) = (mesh.positions[v as usize], mesh.normals[v as usize]);
        let mut transfer = vec![half::f16::ZERO; (n * n) as usize];
        bake_vertex(&scene, &settings, v, p, normal, offset, &mut transfer);
        let baked: [f64; 3] = std::array::from_fn(|c| {
            octahedral.iter().zip(&transfer).zip(&dw).map(|((l, t), w)| f64::from(l[c] * t.to_f32() * w)).sum()
        });
        let mc = monte_carlo(&scene, source, p, normal, offset, 256, u64::from(v));
        for c in 0..3 {
            diff += (baked[c] - mc[c]).abs();
            total += mc[c];
        }
    }
    diff / total
}

fn smooth_sky() -> EquirectImage {
    let (w, h) = (512u32, 256u32);
    let pixels = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let theta = std::f32::consts::PI * (y as f32 + 0.5) / h as f32;
            let phi = std::f32::consts::TAU * (x as f32 + 0.5) / w as f32;
            [1.0 + theta.cos(), 0.7 + 0.3 * phi.sin() * theta.sin(), 0.5 + 0.4 * theta.cos().max(0.0)]
        })
        .collect();
    EquirectImage { width: w, height: h, pixels }
}

#[test]
fn baked_integrals_match_monte_carlo_on_a_self_shadowing_scene() {
    // A bumpy grid with a floor: occlusion from neighbours and from the floor.
    let mut mesh = common::bumpy_grid(16, 0.3, 0.15, 9.0, 7.0);
    let floor = mesh.add_floor(3.0, 8);
    let vertices: Vec<u32> = (0..256).step_by(37).chain([floor + 27, floor + 36]).collect();
    let worst = difference(&mesh, &smooth_sky(), &vertices, 32);
    assert!(worst < 0.02, "baked and Monte Carlo radiance differ by {:.2}%", 100.0 * worst);
}

/// On the real dragon (low resolution, with floor), N = 32, every map of the assets:
/// within 2% where the map has no sun or lamp smaller than a texel (pmndrs_venice is
/// asserted; 16 of the 21 maps are under 2%). Where one is, the stated bound is 15%:
/// a small source is spread over its texel, which moves the shadow edges crossing it
/// (measured: blender_city 6.5%, pmndrs_esplanade 7.8%, pmndrs_sky 12.0%; the error
/// shrinks as N grows, 15% -> 12% -> 6% at N = 32, 64, 128 on the worst studio
/// vertex). Every map's figure is printed.
#[test]
#[cfg_attr(nbf_no_assets, ignore = "needs ../shared/assets, which a fresh clone lacks")]
fn baked_integrals_match_monte_carlo_on_the_dragon() {
    let Some(assets) = nbf_tests::shared_assets() else { return };
    let (mut mesh, _) = nbf_trainer::io::mesh::load(&assets.join("meshes/dragon_vrip_res4.ply.gz"), UpAxis::Y).unwrap();
    let floor = mesh.add_floor(3.0, 16);
    let vertices: Vec<u32> = (0..floor).step_by(173).chain((floor..floor + 256).step_by(41)).collect();
    let files = nbf_trainer::io::image::collect_files(&[assets.join("env/train"), assets.join("env/test")]).unwrap();
    let mut worst = 0.0f64;
    for file in &files {
        let d = difference(&mesh, &load_equirect(file).unwrap(), &vertices, 32);
        eprintln!("{}: baked vs Monte Carlo {:.2}%", file.display(), 100.0 * d);
        if file.ends_with("pmndrs_venice.exr") {
            assert!(d < 0.02, "{}: {:.2}%", file.display(), 100.0 * d);
        }
        worst = worst.max(d);
    }
    assert!(worst < 0.15, "worst map differs by {:.2}%", 100.0 * worst);
}
