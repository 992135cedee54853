//! The GPU path against `Model::shade`: every vertex of every golden blob (each
//! format version, dtype, recipe: dot product only, coded, DPI networks with and
//! without the dot-product head) under a sky with a sun, within 1e-3 relative.
//! Runs on whatever adapter wgpu finds: Mesa's lavapipe in CI (`.ci/run` installs
//! `mesa-vulkan-drivers`); without one it skips with a message, unless
//! `NBF_REQUIRE_GPU` is set (CI), where that is a failure.

#[path = "../../../tests/gpu_check.rs"]
mod gpu_check;

use nbf_format::AlignedBytes;
use nbf_gpu::GpuModel;
use nbf_runtime::Model;

/// A sky: a blue gradient and a small bright sun, N x N octahedral texels.
fn sky(n: u32) -> Vec<[f32; 3]> {
    (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f32 / n as f32, (i / n) as f32 / n as f32);
            let sun = if (x - 0.3).abs() < 0.08 && (y - 0.6).abs() < 0.08 { 40.0 } else { 0.0 };
            [0.2 + 0.3 * y + sun, 0.3 + 0.2 * x + sun, 0.6 + sun * 0.8]
        })
        .collect()
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn every_golden_blob_shades_on_the_gpu_as_on_the_cpu() {
    let Some(gpu) = gpu_check::gpu() else { return };
    eprintln!("GPU: {}", gpu.adapter);
    let blobs = gpu_check::golden_blobs();
    assert!(blobs.len() >= 6, "the golden blobs: {blobs:?}");
    for (name, path) in blobs {
        let bytes = AlignedBytes::read(&path).unwrap();
        let model = Model::parse(&bytes).unwrap();
        let n = model.blob().metadata().resolution;
        let light = model.encode_light(&sky(n)).unwrap();
        let mut cpu = vec![[0.0f32; 3]; model.vertex_count() as usize];
        model.shade(&light, 0, [0.8, 0.7, 0.6], &mut cpu).unwrap();
        let on_gpu = GpuModel::new(&gpu, &model).unwrap();
        let radiance = gpu.shade(&on_gpu, &model.gpu_light(&light).unwrap(), 0, model.vertex_count(), [0.8, 0.7, 0.6]);
        gpu_check::assert_gpu_agrees(&name, &radiance.unwrap(), &cpu);
        // A range in the middle: the same values.
        if model.vertex_count() >= 3 {
            let part = gpu.shade(&on_gpu, &model.gpu_light(&light).unwrap(), 1, 2, [0.8, 0.7, 0.6]).unwrap();
            gpu_check::assert_gpu_agrees(&format!("{name}, vertices 1..3"), &part, &cpu[1..3]);
        }
    }
}

#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn a_light_of_another_model_and_a_range_past_the_end_are_errors() {
    let Some(gpu) = gpu_check::gpu() else { return };
    let root = nbf_tests::workspace_root().join("tests/golden");
    let a = AlignedBytes::read(root.join("v1.2/coded_dot_only_f16.nbf")).unwrap();
    let b = AlignedBytes::read(root.join("v1.0/separate_f32.nbf")).unwrap();
    let (a, b) = (Model::parse(&a).unwrap(), Model::parse(&b).unwrap());
    let light = b.encode_light(&sky(b.blob().metadata().resolution)).unwrap();
    assert!(a.gpu_light(&light).is_err(), "another model's light");
    let on_gpu = GpuModel::new(&gpu, &b).unwrap();
    let block = b.gpu_light(&light).unwrap();
    assert!(gpu.shade(&on_gpu, &block, b.vertex_count(), 1, [1.0; 3]).is_err(), "past the end");
    // Latents from outside the blob: only int8 or coded ones, of the blob's length.
    assert!(GpuModel::with_latents(&gpu, &b, &[0; 64]).is_err(), "float latents");
    assert!(GpuModel::with_latents(&gpu, &a, &[0; 1]).is_err(), "too short");
}
