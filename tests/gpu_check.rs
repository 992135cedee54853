//! The GPU checks that `tests/end_to_end.rs` and `runtime/gpu/tests/shade.rs` share
//! (included by path, so that `nbf-tests`, which the fuzz targets build, does not
//! depend on wgpu).
#![allow(dead_code)]

/// The GPU, or `None` (with a message) where wgpu finds no adapter; with
/// `NBF_REQUIRE_GPU` set (CI, which installs Mesa's software Vulkan driver) a missing
/// adapter is a failure, not a skip.
pub(crate) fn gpu() -> Option<nbf_gpu::Gpu> {
    match nbf_gpu::Gpu::new() {
        Ok(gpu) => Some(gpu),
        Err(e) => {
            assert!(std::env::var_os("NBF_REQUIRE_GPU").is_none(), "a GPU is required here: {e}");
            eprintln!("skipping the GPU checks: {e} (mesa-vulkan-drivers gives a software Vulkan device)");
            None
        }
    }
}

/// `gpu` within 1e-3 of `cpu`, relative to each value (and to a thousandth of the
/// peak for values near 0, where a relative error means nothing).
pub(crate) fn assert_gpu_agrees(what: &str, gpu: &[[f32; 3]], cpu: &[[f32; 3]]) {
    assert_eq!(gpu.len(), cpu.len(), "{what}");
    let peak = cpu.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(peak > 0.0, "{what}: everything is black");
    let mut worst = 0.0f32;
    for (v, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        for ch in 0..3 {
            let error = (g[ch] - c[ch]).abs() / c[ch].abs().max(1e-3 * peak);
            worst = worst.max(error);
            assert!(error <= 1e-3, "{what}: vertex {v} channel {ch}: GPU {} against CPU {}", g[ch], c[ch]);
        }
    }
    eprintln!("{what}: {} vertices, largest relative difference {worst:.1e}", gpu.len());
}

/// Every golden blob (`tests/golden/v*/*.nbf`), sorted, with its path under that
/// folder.
pub(crate) fn golden_blobs() -> Vec<(String, std::path::PathBuf)> {
    let root = nbf_tests::workspace_root().join("tests/golden");
    let mut blobs: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .flat_map(|version| std::fs::read_dir(version.unwrap().path()).unwrap())
        .map(|f| f.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "nbf"))
        .collect();
    blobs.sort();
    blobs.into_iter().map(|p| (p.strip_prefix(&root).unwrap().display().to_string(), p)).collect()
}
