//! An `.envs` environment set: opened, its maps read.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::environment_set(data));
