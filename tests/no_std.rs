//! Builds `tests/no_std_check`, a `#![no_std]` library with its own panic handler, on
//! the nbf crates with default features off: a dependency that brings in std makes
//! that build fail (duplicate `panic_impl` lang item).

use std::process::Command;

use nbf_tests::workspace_root;

#[test]
fn the_format_and_runtime_crates_build_without_std() {
    let root = workspace_root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(cargo)
        .args(["build", "--quiet", "--manifest-path"])
        .arg(root.join("tests/no_std_check/Cargo.toml"))
        .arg("--target-dir")
        .arg(root.join("target/no_std_check"))
        .output()
        .expect("cargo runs");
    assert!(output.status.success(), "the no_std check failed to build:\n{}", String::from_utf8_lossy(&output.stderr));
}
