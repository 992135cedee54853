//! Arbitrary bytes as a blob: parse, and touch every section that comes back.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_tests::fuzz_harness::parse_bytes(data));
