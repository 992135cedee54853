//! The light update on the GPU (`light.wgsl`, `LightUpdate`) against the CPU runtime:
//! the sky against `Sky::octahedral_into`, a turned prepared map against
//! `PreparedMap::resample_into`, and the encoder's block against `Model::gpu_light`
//! of the CPU's own light, on every golden blob and on sample models at N = 128
//! (dense and wavelet encoders, f16 and int8 weights, a feature head). The radiance
//! that the GPU's own light gives is then held to `Model::shade` within 1e-3.
//! Runs on whatever adapter wgpu finds (lavapipe in CI); skips without one, unless
//! `NBF_REQUIRE_GPU` is set.

#[path = "../../../tests/gpu_check.rs"]
mod gpu_check;

use nbf_format::AlignedBytes;
use nbf_gpu::{Gpu, GpuModel, LightUpdate};
use nbf_runtime::resample::{Equirect, PreparedMap};
use nbf_runtime::sky::{Sky, SkyParams};
use nbf_runtime::{GpuLight, Model};
use nbf_tests::samples::{SampleModel, WeightStorage};

/// Each value of `gpu` within `tolerance` of `cpu`'s, relative to it or to a
/// thousandth of the largest magnitude (near 0 a relative error means nothing).
/// Returns the largest such difference.
fn assert_close(what: &str, gpu: &[f32], cpu: &[f32], tolerance: f32) -> f32 {
    assert_eq!(gpu.len(), cpu.len(), "{what}");
    let peak = cpu.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let mut worst = 0.0f32;
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let error = (g - c).abs() / c.abs().max(1e-3 * peak).max(f32::MIN_POSITIVE);
        assert!(error <= tolerance, "{what}: value {i}: GPU {g} against CPU {c} (peak {peak})");
        worst = worst.max(error);
    }
    worst
}

fn floats(block: &GpuLight) -> &[f32] {
    bytemuck::cast_slice(bytemuck::bytes_of(block))
}

/// The GPU's sky, its block and the radiance shaded from it, each against the CPU's.
fn check_sky(gpu: &Gpu, name: &str, model: &Model<'_>, params: SkyParams) {
    let n = model.resolution();
    let sky = Sky::new(params).unwrap();
    let mut cpu_map = vec![[0.0f32; 3]; (n * n) as usize];
    sky.octahedral_into(n, 1, &mut cpu_map).unwrap();
    let update = LightUpdate::new(gpu, model).unwrap();
    let on_gpu = GpuModel::new(gpu, model).unwrap();
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    update.encode_sky(gpu, &sky, &mut encoder).unwrap();
    update.encode_light(&on_gpu, &mut encoder);
    gpu.queue().submit([encoder.finish()]);
    let gpu_map = update.read_environment(gpu).unwrap();
    let what = format!("{name}: the sky at e{}", params.elevation_degrees);
    let map_error = assert_close(&what, gpu_map.as_flattened(), cpu_map.as_flattened(), 1e-3);
    // The block from the CPU's light of the same map: the encoder alone.
    let cpu_block = model.gpu_light(&model.encode_light(&cpu_map).unwrap()).unwrap();
    let block_error = assert_close(&what, floats(&update.read_light(gpu).unwrap()), floats(&cpu_block), 5e-3);
    let mut cpu = vec![[0.0f32; 3]; model.vertex_count() as usize];
    model.shade(&model.encode_light(&cpu_map).unwrap(), 0, [0.8, 0.7, 0.6], &mut cpu).unwrap();
    // Through the block's differences, amplified where a random network's terms
    // cancel (a golden blob's radiance is near 0 at some vertices).
    let shaded_error = assert_close(&what, &shade(gpu, &on_gpu, model), cpu.as_flattened(), 2e-2);
    // The encoder alone, on the CPU's map: the block, and the radiance from it.
    update.write_environment(gpu, &cpu_map).unwrap();
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    update.encode_light(&on_gpu, &mut encoder);
    gpu.queue().submit([encoder.finish()]);
    let encoder_error = assert_close(&what, floats(&update.read_light(gpu).unwrap()), floats(&cpu_block), 1e-4);
    let radiance = shade(gpu, &on_gpu, model);
    gpu_check::assert_gpu_agrees(&format!("{what}, the CPU's map"), bytemuck::cast_slice(&radiance), &cpu);
    eprintln!(
        "{what}: map within {map_error:.1e}, block {block_error:.1e} (from the CPU's map {encoder_error:.1e}), radiance {shaded_error:.1e}"
    );
}

/// Every vertex of `model` shaded on the GPU under the light its block holds.
fn shade(gpu: &Gpu, on_gpu: &GpuModel, model: &Model<'_>) -> Vec<f32> {
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    gpu.encode_shade(on_gpu, 0, model.vertex_count(), [0.8, 0.7, 0.6], &mut encoder).unwrap();
    gpu.queue().submit([encoder.finish()]);
    let bytes = gpu.read_buffer(on_gpu.radiance(), 0, 12 * u64::from(model.vertex_count())).unwrap();
    bytemuck::cast_slice(&bytes).to_vec()
}

fn golden() -> Vec<(String, AlignedBytes)> {
    gpu_check::golden_blobs().into_iter().map(|(name, path)| (name, AlignedBytes::read(&path).unwrap())).collect()
}

/// Sample models at N = 128 of every encoder the format has.
fn at_128() -> Vec<(String, AlignedBytes)> {
    let base = SampleModel {
        resolution: 128,
        latent_dim: 16,
        vertices: 64,
        encoder_hidden: vec![64],
        ..SampleModel::default()
    };
    let recipes = [
        ("dense f16, log1p", SampleModel { weights: WeightStorage::F16, seed: 2, ..base.clone() }),
        (
            "wavelet int8, linear",
            SampleModel { weights: WeightStorage::I8, wavelet: Some((4, 512)), seed: 3, ..base.clone() },
        ),
        (
            "wavelet f32, feature head, log1p",
            SampleModel {
                wavelet: Some((2, 300)),
                feature_head: Some(8),
                dpi_hidden: vec![16],
                seed: 4,
                ..base.clone()
            },
        ),
        (
            "dot product only, N = 48",
            SampleModel { resolution: 48, dpi_hidden: vec![], dot_product: true, seed: 5, ..base },
        ),
    ];
    recipes.into_iter().map(|(name, r)| (name.to_string(), r.build().write().unwrap())).collect()
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn the_light_update_on_the_gpu_is_the_cpus() {
    let Some(gpu) = gpu_check::gpu() else { return };
    eprintln!("GPU: {}", gpu.adapter);
    for (name, bytes) in golden().into_iter().chain(at_128()) {
        let model = Model::parse(&bytes).unwrap();
        for elevation in [4.0, 35.0] {
            let params = SkyParams { elevation_degrees: elevation, azimuth_degrees: 70.0, ..SkyParams::default() };
            check_sky(&gpu, &name, &model, params);
        }
    }
}

/// An equirect: a sky gradient, a ground, and a sun two pixels wide.
fn equirect(width: u32, height: u32) -> Vec<[f32; 3]> {
    (0..width * height)
        .map(|p| {
            let (x, y) = (p % width, p / width);
            let v = y as f32 / height as f32;
            let sun = if (x == 100 || x == 101) && y == 40 { 5000.0 } else { 0.0 };
            let base = if v < 0.5 { [0.3 + v, 0.5 + v, 1.0] } else { [0.2, 0.15, 0.1] };
            base.map(|c| c + sun)
        })
        .collect()
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn a_map_turned_on_the_gpu_is_the_cpus() {
    let Some(gpu) = gpu_check::gpu() else { return };
    let bytes = at_128().swap_remove(1).1;
    let model = Model::parse(&bytes).unwrap();
    let n = model.resolution();
    let pixels = equirect(512, 256);
    let src = Equirect { width: 512, height: 256, pixels: &pixels };
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(512, 256, n).unwrap()];
    PreparedMap::from_equirect(&src, n, &mut storage).unwrap();
    let prepared = PreparedMap::from_storage(&storage).unwrap();
    let mut update = LightUpdate::new(&gpu, &model).unwrap();
    let on_gpu = GpuModel::new(&gpu, &model).unwrap();
    // Before a map is set, turning one is an error.
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    assert!(update.encode_turned_map(&gpu, glam::Quat::IDENTITY, &mut encoder).is_err());
    update.set_prepared_map(&gpu, &storage).unwrap();
    for angle in [0.0f32, 0.7, 2.9] {
        let rotation = glam::Quat::from_rotation_y(angle) * glam::Quat::from_rotation_x(0.3 * angle);
        let mut cpu_map = vec![[0.0f32; 3]; (n * n) as usize];
        prepared.resample_into(rotation, &mut cpu_map).unwrap();
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        update.encode_turned_map(&gpu, rotation, &mut encoder).unwrap();
        update.encode_light(&on_gpu, &mut encoder);
        gpu.queue().submit([encoder.finish()]);
        let gpu_map = update.read_environment(&gpu).unwrap();
        let what = format!("the map turned by {angle}");
        let map_error = assert_close(&what, gpu_map.as_flattened(), cpu_map.as_flattened(), 1e-3);
        let cpu_block = model.gpu_light(&model.encode_light(&cpu_map).unwrap()).unwrap();
        let block_error = assert_close(&what, floats(&update.read_light(&gpu).unwrap()), floats(&cpu_block), 1e-4);
        eprintln!("{what}: map within {map_error:.1e}, block within {block_error:.1e}");
    }
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn bad_maps_are_errors() {
    let Some(gpu) = gpu_check::gpu() else { return };
    let bytes = at_128().swap_remove(1).1;
    let model = Model::parse(&bytes).unwrap();
    let mut update = LightUpdate::new(&gpu, &model).unwrap();
    assert!(update.write_environment(&gpu, &[[1.0; 3]; 5]).is_err(), "a map of another size");
    assert!(update.set_prepared_map(&gpu, &[0.0; 3]).is_err(), "storage that is not a prepared map");
    let pixels = vec![[1.0f32; 3]; 64 * 32];
    let src = Equirect { width: 64, height: 32, pixels: &pixels };
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(64, 32, 32).unwrap()];
    PreparedMap::from_equirect(&src, 32, &mut storage).unwrap();
    assert!(update.set_prepared_map(&gpu, &storage).is_err(), "a map prepared for another N");
    update.write_environment(&gpu, &vec![[1.0; 3]; 128 * 128]).unwrap();
}
