//! `nbf inspect` reads every file nbf writes, as text and as JSON (on the small valid
//! files committed as fuzz seeds), and names a file it cannot read.

use std::path::{Path, PathBuf};
use std::process::Command;

fn seed(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds").join(path)
}

fn inspect(file: &Path, json: bool) -> (bool, String) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_nbf"));
    command.arg("inspect").arg(file);
    if json {
        command.arg("--json");
    }
    let out = command.output().unwrap();
    let text = String::from_utf8_lossy(if out.status.success() { &out.stdout } else { &out.stderr }).into_owned();
    (out.status.success(), text)
}

#[test]
fn every_kind_of_file_is_described_as_text_and_json() {
    let cases = [
        ("parse_bytes/separate_i8_full.nbf", "blob", "nbf blob 1."),
        ("load_bake/tetra.bake", "bake", "nbf bake file"),
        ("load_envs/sky.envs", "environment set", "nbf environment set file"),
        ("load_ckpt/run.ckpt", "checkpoint", "nbf checkpoint file"),
    ];
    for (file, kind, first_line) in cases {
        let (ok, text) = inspect(&seed(file), false);
        assert!(ok && text.starts_with(first_line), "{file}: {text}");
        let (ok, text) = inspect(&seed(file), true);
        assert!(ok, "{file}: {text}");
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(value["kind"], kind, "{file}");
        let parts = if kind == "blob" { "sections" } else { "arrays" };
        let parts = value[parts].as_array().unwrap();
        assert!(!parts.is_empty(), "{file}: no {parts:?}");
        assert!(parts.iter().all(|p| p["bytes"].as_u64().is_some() && p["offset"].as_u64().is_some()), "{file}");
        assert!(value["metadata"].is_object(), "{file}: metadata");
    }
    // What each kind's text says besides its arrays.
    let (_, bake) = inspect(&seed("load_bake/tetra.bake"), false);
    assert!(bake.contains("vertices 0..") && bake.contains("octahedral 4x4"), "{bake}");
    assert!(bake.contains("stores visibility bits") && bake.contains(": 4 bytes per vertex"), "{bake}");
    let (_, v2) = inspect(&seed("load_bake/v2_tetra.bake"), false);
    assert!(v2.contains("stores transfer images (f16): 32 bytes per vertex"), "{v2}");
    let (_, envs) = inspect(&seed("load_envs/sky.envs"), false);
    assert!(envs.contains("2 maps at 4x4 from 1 file"), "{envs}");
    let (_, ckpt) = inspect(&seed("load_ckpt/run.ckpt"), false);
    assert!(ckpt.contains("dpi: 8 -> 6") && ckpt.contains("stage 1, 0 epochs done"), "{ckpt}");
}

#[test]
fn a_file_nbf_does_not_write_is_named() {
    let (ok, text) = inspect(&seed("load_obj/tetrahedron.obj"), false);
    assert!(!ok && text.contains("tetrahedron.obj is not a file nbf writes"), "{text}");
}
