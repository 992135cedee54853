//! Shared by the build scripts of the crates whose tests need what a fresh clone may
//! lack: sets `nbf_no_assets`, `nbf_no_vulkan`, `nbf_no_slurm` or
//! `nbf_no_gltf_validator` when it is absent,
//! so that those tests are `#[cfg_attr(nbf_no_X, ignore = "why")]`: reported as
//! ignored, with the reason, in the test runner's summary instead of passing
//! empty. Where `NBF_REQUIRE_ASSETS`, `NBF_REQUIRE_GPU`, `NBF_REQUIRE_SLURM` or
//! `NBF_REQUIRE_GLTF_VALIDATOR` is set (CI) nothing is ignored and a missing piece fails its test. Decided when the
//! crate builds: after installing one, `cargo clean -p CRATE` (or touch its
//! build.rs) to run its tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// What a test may need.
#[derive(Clone, Copy)]
pub(crate) enum Need {
    /// `../shared/assets` beside the checkout.
    Assets,
    /// A Vulkan driver (an ICD manifest), for wgpu.
    Vulkan,
    /// Slurm's `sinfo`.
    Slurm,
    /// node and the Khronos glTF validator (`npm ci` in `tests/gltf_validator`).
    GltfValidator,
}

fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    manifest.ancestors().find(|d| d.join("format").is_dir() && d.join("runtime").is_dir()).unwrap_or(&manifest).into()
}

fn vulkan_driver() -> bool {
    std::env::var_os("VK_ICD_FILENAMES").is_some()
        || std::env::var_os("VK_DRIVER_FILES").is_some()
        || ["/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d"]
            .iter()
            .any(|d| std::fs::read_dir(d).is_ok_and(|mut entries| entries.next().is_some()))
}

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|path| std::env::split_paths(&path).any(|d| Path::new(&d).join(program).is_file()))
}

/// Emits the cfg of every need in `needs` that this machine lacks.
pub(crate) fn probe(needs: &[Need]) {
    println!("cargo::rustc-check-cfg=cfg(nbf_no_assets, nbf_no_vulkan, nbf_no_slurm, nbf_no_gltf_validator)");
    for &need in needs {
        let (cfg, required, present) = match need {
            Need::Assets => ("nbf_no_assets", "NBF_REQUIRE_ASSETS", workspace_root().join("../shared/assets").is_dir()),
            Need::Vulkan => ("nbf_no_vulkan", "NBF_REQUIRE_GPU", vulkan_driver()),
            Need::Slurm => ("nbf_no_slurm", "NBF_REQUIRE_SLURM", on_path("sinfo")),
            Need::GltfValidator => {
                // The folder (committed) rather than node_modules, which a fresh clone lacks:
                // a path that does not exist would rerun the build script every time.
                let folder = workspace_root().join("tests/gltf_validator");
                println!("cargo::rerun-if-changed={}", folder.display());
                let installed = folder.join("node_modules/gltf-validator").is_dir();
                ("nbf_no_gltf_validator", "NBF_REQUIRE_GLTF_VALIDATOR", on_path("node") && installed)
            }
        };
        println!("cargo::rerun-if-env-changed={required}");
        if !present && std::env::var_os(required).is_none() {
            println!("cargo::rustc-cfg={cfg}");
        }
    }
}
