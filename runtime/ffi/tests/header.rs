//! The committed C header is what cbindgen generates from the current source.
//! `NBF_BLESS_HEADER=1 cargo test -p nbf-ffi --test header` rewrites it.

use std::path::PathBuf;

#[test]
fn committed_header_is_fresh() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen runs")
        .write(&mut generated);
    let path = crate_dir.join("include/nbf.h");
    if std::env::var_os("NBF_BLESS_HEADER").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is stale: run NBF_BLESS_HEADER=1 cargo test -p nbf-ffi --test header and commit it",
        path.display()
    );
}

/// Every status the header declares has its own message: the list that looks codes
/// up (`NbfStatus::ALL`) cannot fall behind the enum unnoticed.
#[test]
fn every_status_in_the_header_has_a_message() {
    let header = std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("include/nbf.h")).unwrap();
    let codes: Vec<i32> = header
        .lines()
        .filter_map(|l| l.trim().strip_prefix("NBF_STATUS_"))
        .filter_map(|l| l.split_once(" = ")?.1.trim_end_matches(',').parse().ok())
        .collect();
    assert!(codes.len() >= 12, "the header's statuses were not found: {codes:?}");
    let message = |code| {
        // SAFETY: nbf_status_message returns a static NUL-terminated string.
        #[allow(unsafe_code)]
        let text = unsafe { std::ffi::CStr::from_ptr(nbf_ffi::nbf_status_message(code)) };
        text.to_str().unwrap()
    };
    for &code in &codes {
        assert_ne!(message(code), "unknown status", "status {code} has no message");
    }
    assert_eq!(message(codes.iter().max().unwrap() + 1), "unknown status");
}
