//! A training checkpoint (`.ckpt`), loaded with its networks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::checkpoint(data));
