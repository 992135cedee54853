//! Shared pieces of the integration tests: deterministic sample models, and the fuzz
//! harnesses, which live here so that `cargo test` replays the fuzz seeds and crash
//! inputs through exactly the code the fuzzers run.

pub mod fuzz_harness;
pub mod reference;
pub mod samples;

use std::path::PathBuf;

/// The workspace root (the folder holding `format/`, `runtime/`, `tests/`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().map(PathBuf::from).unwrap_or_default()
}

/// `../shared/assets` beside the checkout, if present. Tests that need it print why
/// they skip when it is absent (a user's fresh clone has no `shared/`).
pub fn shared_assets() -> Option<PathBuf> {
    let dir = workspace_root().join("../shared/assets");
    if dir.is_dir() {
        Some(dir)
    } else {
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
