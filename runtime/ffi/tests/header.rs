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
