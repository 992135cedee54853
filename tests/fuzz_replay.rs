//! Runs every committed fuzz seed and every saved crash input through the harness of
//! its target, as the fuzzer would: a regression in the parser fails `cargo test`.

use std::path::Path;

use nbf_tests::fuzz_harness::{near_valid_bytes, parse_bytes, prepared_map, shade};
use nbf_tests::workspace_root;

fn replay(target: &str, harness: fn(&[u8])) -> usize {
    let mut count = 0;
    for folder in ["fuzz/seeds", "fuzz/regressions"] {
        let dir = workspace_root().join(folder).join(target);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries {
            let path = entry.unwrap().path();
            if is_input(&path) {
                let data = std::fs::read(&path).unwrap();
                harness(&data);
                count += 1;
            }
        }
    }
    count
}

fn is_input(path: &Path) -> bool {
    path.is_file() && path.extension().is_none_or(|e| e != "md")
}

#[test]
fn parse_bytes_seeds_and_crashes_replay() {
    assert!(replay("parse_bytes", parse_bytes) >= 4, "the parse_bytes seeds are committed under fuzz/seeds");
}

#[test]
fn near_valid_seeds_and_crashes_replay() {
    assert!(replay("near_valid", near_valid_bytes) >= 4, "the near_valid seeds are committed under fuzz/seeds");
}

#[test]
fn shade_seeds_and_crashes_replay() {
    assert!(replay("shade", shade) >= 4, "the shade seeds are committed under fuzz/seeds");
}

#[test]
fn prepared_map_seeds_and_crashes_replay() {
    assert!(replay("prepared_map", prepared_map) >= 4, "the prepared_map seeds are committed under fuzz/seeds");
}
