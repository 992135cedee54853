//! The prepared resampler on storage a caller keeps: raw storage read back and turned,
//! or a small map prepared, turned (its energy kept), corrupted and turned again.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_tests::fuzz_harness::prepared_map(data));
