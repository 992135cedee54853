//! Shared pieces of the integration tests: deterministic sample models, and the fuzz
//! harnesses, which live here so that `cargo test` replays the fuzz seeds and crash
//! inputs through exactly the code the fuzzers run.

pub mod fuzz_harness;
pub mod reference;
pub mod samples;

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding `format/`, `runtime/`, `tests/`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().map(PathBuf::from).unwrap_or_default()
}

/// `../shared/assets` beside the checkout, if present. The tests that need it are
/// ignored where it is absent (`tests/skips.rs`: a user's fresh clone has no
/// `shared/`), and say why if run anyway; with `NBF_REQUIRE_ASSETS` set (CI) its
/// absence fails them.
pub fn shared_assets() -> Option<PathBuf> {
    let dir = workspace_root().join("../shared/assets");
    if dir.is_dir() {
        Some(dir)
    } else {
        assert!(
            std::env::var_os("NBF_REQUIRE_ASSETS").is_none(),
            "NBF_REQUIRE_ASSETS is set but {} is absent",
            dir.display()
        );
        eprintln!("skipping: ../shared/assets is absent (only the project's CI and developers have it)");
        None
    }
}

/// Mean time in seconds of a finished criterion benchmark `group/bench`, read from
/// criterion's estimates in the workspace's target folder: how the bench binaries
/// print ratios between benchmarks of one run.
pub fn criterion_mean_seconds(group: &str, bench: &str) -> Option<f64> {
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| workspace_root().join("target"));
    let path = target.join("criterion").join(group).join(bench).join("new/estimates.json");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    Some(json["mean"]["point_estimate"].as_f64()? * 1e-9)
}

/// The Khronos glTF validator's report on `file`, when node and the validator
/// (`npm ci` in `tests/gltf_validator/`, what `.ci/run` does) are installed; `None`,
/// with a message, when they are not. With `NBF_REQUIRE_GLTF_VALIDATOR` set (CI) a
/// missing validator is a failure, not a skip.
pub fn gltf_validator_report(file: &std::path::Path) -> Option<serde_json::Value> {
    let dir = workspace_root().join("tests/gltf_validator");
    let installed = dir.join("node_modules/gltf-validator").is_dir();
    let node = std::process::Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(installed && node) {
        let why = if node { "run `npm ci` in tests/gltf_validator" } else { "node is not installed" };
        assert!(std::env::var_os("NBF_REQUIRE_GLTF_VALIDATOR").is_none(), "the glTF validator is required: {why}");
        eprintln!("skipping the Khronos glTF validator: {why}");
        return None;
    }
    let output = std::process::Command::new("node").arg(dir.join("validate.js")).arg(file).output().ok()?;
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!("the validator printed no report ({e}): {}", String::from_utf8_lossy(&output.stderr))
    });
    Some(report)
}

/// A test's scratch folder under the system's temporary folder, named by `what` and
/// the process, emptied on creation and removed when dropped: when the test passes
/// and when it fails (a panic unwinds through the drop).
pub struct ScratchDir(PathBuf);

impl ScratchDir {
    /// A fresh folder `nbf-WHAT-PID`.
    pub fn new(what: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("nbf-{what}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        Self(dir)
    }
}

impl std::ops::Deref for ScratchDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for ScratchDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
