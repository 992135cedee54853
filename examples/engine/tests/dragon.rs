//! The GPU draw against nbf's CPU renderer, on the demo's dragon (a real scan, 5,205
//! vertices, on a floor): baked, fitted with nbf's recipe, exported as blob and
//! `.glb`, then drawn twice under the demo's sunset through the same camera:
//!
//! - on the CPU: `Model::shade`, one primary ray per pixel, barycentric weights, the
//!   trainer's tone mapping (`nbf render`);
//! - on the GPU: the `.glb` loaded as an engine would (the latents from its
//!   `_NBF_RECORD_k` attributes, the tables and network from its blob), nbf-gpu's
//!   shade pass, this example's draw (rasterized, perspective-correct interpolation,
//!   the same curve).
//!
//! Tolerance: on the pixels both cover, the largest channel difference is at most 1
//! 8-bit level on 99.9% of them (f32 rounding in another order; the rest: pixel
//! centres on an edge, where a ray and the raster may pick different triangles) and
//! 0.05 levels on average; the two disagree on coverage (silhouettes: the raster's
//! edge rule against a ray's hit) on at most 0.1% of the pixels the CPU covers. Both
//! pictures and the difference x5 are written as PNGs, their paths printed.
//!
//! Runs on whatever adapter wgpu finds: Mesa's lavapipe in CI. Without one it skips
//! with a message, unless `NBF_REQUIRE_GPU` is set (CI).

#[path = "../../../tests/gpu_check.rs"]
mod gpu_check;

use std::path::{Path, PathBuf};

use nbf_engine_example::{FrameLight, Renderer, Scene, Settings};
use nbf_gpu::GpuModel;
use nbf_runtime::Model;
use nbf_trainer::eval::environment::Environment;
use nbf_trainer::eval::render::{BACKGROUND, Camera, CameraSettings, Coverage, Frame, Picture, exposure};
use nbf_trainer::export::float_model::FloatModel;
use nbf_trainer::export::{ExportSettings, export, shade_all, write_gltf};
use nbf_trainer::io::mesh::{self, UpAxis};
use nbf_trainer::light::envs::{EnvSettings, prepare};
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::scene::bake::{Bake, BakeSettings};
use nbf_trainer::train::Run;
use nbf_trainer::train::recipe::Recipe;

const N: u32 = 16;
const ALBEDO: [f32; 3] = [0.8; 3];

fn demo_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../trainer/demo").join(name)
}

/// The demo's pipeline at N = 16: bake, 4 training maps, nbf's recipe, export.
fn dragon(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (mut m, _) = mesh::load(&demo_file("dragon_vrip_res4.ply.gz"), UpAxis::Y).unwrap();
    let floor = m.add_floor(3.0, 64);
    let bake = dir.join("dragon.bake");
    let settings = BakeSettings { resolution: N, rays_per_texel: 2, ..BakeSettings::default() };
    bake_to_file(&m, Some(floor), "dragon", &settings, None, &bake).unwrap();
    let maps: Vec<PathBuf> =
        ["pmndrs_apartment.exr", "pmndrs_sky.exr", "pmndrs_studio.exr", "pmndrs_city.exr"].map(demo_file).to_vec();
    let envs = dir.join("train.envs");
    let env_settings = EnvSettings { resolution: N, rotations: 8, max_tilt_degrees: 5.0, seed: 1, sun_fraction: 0.0 };
    prepare(&maps, &env_settings, &envs).unwrap();
    let mut config = nbf_trainer::cli::demo::config(&bake, &[envs]);
    let Recipe::Coded(recipe) = &mut config.recipe else { panic!("the demo's recipe is nbf's coded one") };
    recipe.directions = 96;
    let model = Run::new(config, &dir.join("run")).unwrap().train(None).unwrap();
    let scene = Bake::open(&bake).unwrap();
    let sunset = Environment::load(&demo_file("blender_sunset.exr"), N).unwrap();
    let blob = dir.join("dragon.nbf");
    export(&FloatModel::new(&model).unwrap(), &scene, &ExportSettings::default(), &sunset.texels, &blob).unwrap();
    let glb = dir.join("dragon.glb");
    write_gltf(&scene, &std::fs::read(&blob).unwrap(), &glb).unwrap();
    (bake, blob, glb)
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn the_dragon_drawn_on_the_gpu_matches_the_cpu_render() {
    let Some(gpu) = gpu_check::gpu() else { return };
    eprintln!("GPU: {}", gpu.adapter);
    let dir = nbf_tests::ScratchDir::new("engine-dragon");
    let (bake, _, glb) = dragon(&dir);

    // The CPU picture, as `nbf render --frame object` draws it.
    let bake = Bake::open(&bake).unwrap();
    let mesh = bake.mesh().unwrap();
    let object = bake.info().floor_first_vertex.unwrap() as usize;
    let settings = CameraSettings { frame: Frame::Object, ..CameraSettings::default() };
    let camera = Camera::new(&mesh, object, &settings);
    let scene = Scene::load(&glb).unwrap();
    let model = Model::parse(scene.blob.as_slice()).unwrap();
    let sunset = Environment::load(&demo_file("blender_sunset.exr"), N).unwrap();
    let radiance = shade_all(&model, &sunset.texels, ALBEDO).unwrap();
    let linear = Coverage::from_camera(&mesh, &camera).shade(&radiance);
    let exposure = exposure(&linear);
    let cpu = Picture::tone_map(&linear, exposure, camera.width, camera.height);

    // The GPU picture: the .glb's mesh and blob, the shade pass, the draw.
    // The latents from the .glb's attributes: the layout docs/GLTF.md promises.
    let on_gpu = GpuModel::with_latents(&gpu, &model, scene.latents.as_deref().unwrap()).unwrap();
    let renderer = Renderer::new(&gpu, &scene, camera.width, camera.height);
    gpu.set_light(&on_gpu, &model.gpu_light(&model.encode_light(&sunset.texels).unwrap()).unwrap());
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    gpu.encode_shade(&on_gpu, 0, model.vertex_count(), ALBEDO, &mut encoder).unwrap();
    renderer.encode_draw(&gpu, &on_gpu, camera.view_projection(), exposure, &mut encoder);
    renderer.encode_read_back(&mut encoder);
    gpu.queue().submit([encoder.finish()]);
    let pixels = renderer.pixels(&gpu).unwrap();
    let gpu_picture = Picture { rgb: pixels, ..cpu.clone() };

    let out = dir.join("pictures");
    cpu.save_png(&out.join("cpu.png")).unwrap();
    gpu_picture.save_png(&out.join("gpu.png")).unwrap();
    gpu_picture.error_x5(&cpu).save_png(&out.join("difference_x5.png")).unwrap();
    eprintln!("pictures: {}/{{cpu,gpu,difference_x5}}.png", out.display());

    let (mut both, mut within, mut sum, mut worst, mut coverage_differs) = (0usize, 0usize, 0u64, 0u8, 0usize);
    let cpu_covered = cpu.covered.iter().filter(|&&c| c).count();
    for ((c, g), &covered) in cpu.rgb.iter().zip(&gpu_picture.rgb).zip(&cpu.covered) {
        let gpu_covered = *g != BACKGROUND;
        if covered != gpu_covered {
            coverage_differs += 1;
        } else if covered {
            let d = (0..3).map(|k| c[k].abs_diff(g[k])).max().unwrap();
            both += 1;
            within += usize::from(d <= 1);
            sum += u64::from(d);
            worst = worst.max(d);
        }
    }
    let (within, mean) = (within as f64 / both as f64, sum as f64 / both as f64);
    let coverage = coverage_differs as f64 / cpu_covered as f64;
    eprintln!(
        "{both} pixels covered by both: {:.3}% within 1 level, mean {mean:.4} levels, worst {worst}; coverage differs on {coverage_differs} pixels ({:.3}% of the CPU's {cpu_covered})",
        100.0 * within,
        100.0 * coverage
    );
    assert!(cpu_covered > 20_000, "the dragon fills the view: {cpu_covered} pixels");
    assert!(within >= 0.999, "{:.3}% of the pixels within 1 level", 100.0 * within);
    assert!(mean <= 0.05, "mean difference {mean} levels");
    assert!(coverage <= 0.001, "coverage differs on {:.3}% of the pixels", 100.0 * coverage);

    // The example's own frame loop on the same file: frames written, the light turning.
    let settings = Settings {
        scene: glb,
        lighting: FrameLight::Map(demo_file("blender_sunset.exr")),
        frames: 3,
        width: 128,
        height: 96,
        albedo: ALBEDO,
        out: dir.join("frames"),
        light_on_gpu: false,
    };
    let times = nbf_engine_example::run(&settings, |_, _| {}).unwrap();
    assert_eq!(times.len(), 3);
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|k| image::open(settings.out.join(format!("frame_{k:03}.png"))).unwrap().into_rgb8().into_raw())
        .collect();
    assert!(frames.iter().all(|f| f.len() == 128 * 96 * 3 && f.chunks(3).any(|p| p != BACKGROUND)));
    assert_ne!(frames[0], frames[1], "the environment turned between frames");

    // Time of day: the sun rises, crosses and sets; the sky goes straight into the
    // light, and the frames change with it.
    let settings = Settings { lighting: FrameLight::TimeOfDay { turbidity: 3.0 }, out: dir.join("day"), ..settings };
    let times = nbf_engine_example::run(&settings, |_, _| {}).unwrap();
    assert_eq!(times.len(), 3);
    let day: Vec<Vec<u8>> = (0..3)
        .map(|k| image::open(settings.out.join(format!("frame_{k:03}.png"))).unwrap().into_rgb8().into_raw())
        .collect();
    assert!(day.iter().all(|f| f.chunks(3).any(|p| p != BACKGROUND)));
    assert_ne!(day[0], day[2], "the sun moved between morning and evening");

    // The same frames with the light made on the GPU (`LightUpdate`): the sky and the
    // turned map as compute passes, then the encoder; the pictures as the CPU's light
    // gives them.
    for (lighting, cpu_frames) in [(FrameLight::TimeOfDay { turbidity: 3.0 }, &day), (settings_map(), &frames)] {
        let name = format!("{lighting:?}");
        let settings = Settings { lighting, out: dir.join("on_gpu"), light_on_gpu: true, ..settings.clone() };
        let times = nbf_engine_example::run(&settings, |_, _| {}).unwrap();
        assert!(times.iter().all(|t| t.gpu_update > 0.0 && t.encode_light == 0.0), "{name}: the light on the GPU");
        for (k, cpu) in cpu_frames.iter().enumerate() {
            let gpu = image::open(settings.out.join(format!("frame_{k:03}.png"))).unwrap().into_rgb8().into_raw();
            let worst = gpu.iter().zip(cpu).map(|(g, c)| g.abs_diff(*c)).max().unwrap();
            let within = gpu.iter().zip(cpu).filter(|(g, c)| g.abs_diff(**c) <= 1).count() as f64 / gpu.len() as f64;
            eprintln!(
                "{name}, frame {k}, light on the GPU: {:.3}% of values within 1 level, worst {worst}",
                100.0 * within
            );
            assert!(within >= 0.999, "{name}, frame {k}: {:.3}% within 1 level", 100.0 * within);
        }
    }
}

fn settings_map() -> FrameLight {
    FrameLight::Map(demo_file("blender_sunset.exr"))
}
