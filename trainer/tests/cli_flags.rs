//! Every numeric flag of `nbf` has a documented range; a value outside it (NaN and
//! infinity included) is refused before any work, with the flag's name; so is a
//! `nbf train` flag that the configuration's recipe has no setting for.

use std::process::Command;

fn refused(args: &[&str], flag: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_nbf")).args(args).output().expect("nbf runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "nbf {args:?} succeeded");
    assert!(stderr.contains(flag), "nbf {args:?}: the error does not name {flag}:\n{stderr}");
    assert!(!stderr.contains("panicked"), "nbf {args:?} panicked:\n{stderr}");
}

#[test]
fn numeric_flags_out_of_range_are_refused_with_their_name() {
    let bake = ["bake", "--mesh", "absent.ply", "--out", "never.bake"];
    for (flag, value) in [
        ("--floor-size", "NaN"),
        ("--floor-size", "inf"),
        ("--floor-size", "0"),
        ("--floor-resolution", "0"),
        ("--floor-resolution", "100000"),
        ("--rays-per-texel", "1000000"),
        ("--res", "0"),
    ] {
        refused(&[&bake[..], &[flag, value]].concat(), flag);
    }
    let envs = ["envs", "--in", "absent.hdr", "--out", "never.envs"];
    for (flag, value) in
        [("--rotations", "1000000"), ("--max-tilt", "NaN"), ("--sun-fraction", "2"), ("--sun-fraction", "-1")]
    {
        refused(&[&envs[..], &[flag, value]].concat(), flag);
    }
    let sky = ["sky", "--out", "never.hdr"];
    for (flag, value) in [
        ("--elevation", "91"),
        ("--elevation", "5,NaN"),
        ("--azimuth", "400"),
        ("--turbidity", "1"),
        ("--ground-albedo", "-0.5"),
        ("--width", "1"),
        ("--width", "333"),
    ] {
        refused(&[&sky[..], &[flag, value]].concat(), flag);
    }
    let eval = ["eval", "--scene", "absent.bake", "--maps", "absent.hdr", "--out", "never"];
    for (flag, value) in [
        ("--sh-orders", "100"),
        ("--sh-orders", "0"),
        ("--wavelet-bytes", "4"),
        ("--wavelet-bytes", "64,x"),
        ("--fov", "0"),
        ("--fov", "-30"),
        ("--elevation", "NaN"),
        ("--albedo", "-1"),
        ("--width", "100000"),
    ] {
        refused(&[&eval[..], &[flag, value]].concat(), flag);
    }
}

#[test]
fn each_range_is_in_the_help() {
    let out = Command::new(env!("CARGO_BIN_EXE_nbf")).args(["bake", "--help"]).output().expect("nbf runs");
    let help = String::from_utf8_lossy(&out.stdout);
    for range in ["in (0, 100]", "2 to 1024", "1 to 4096"] {
        assert!(help.contains(range), "bake --help lacks {range}:\n{help}");
    }
}

/// A flag that sets what the configuration's recipe does not have is refused, with the
/// flag and the recipe named (a config file's stray keys are refused by the TOML
/// reader: `config`'s tests).
#[test]
fn train_flags_of_another_recipe_are_refused() {
    let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let coded = format!("{configs}/coded.toml");
    let neural = format!("{configs}/neural.toml");
    for (config, flag, value, says) in [
        (&coded, "--epochs", "3", "the coded recipe solves stage 1"),
        (&coded, "--dpi-epochs", "3", "the coded recipe has no DPI network"),
        (&coded, "--mode", "shared", "the coded recipe's basis is separate"),
        (&neural, "--epochs", "3", "the neural recipe solves stage 1"),
    ] {
        let args = ["train", "--config", config.as_str(), "--out", "never", flag, value];
        refused(&args, flag);
        let out = Command::new(env!("CARGO_BIN_EXE_nbf")).args(args).output().expect("nbf runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "nbf {args:?}:\n{stderr}");
        assert!(!std::path::Path::new("never").exists(), "nbf {args:?} made its run folder");
    }
}
