//! A `.bake` file: opened, its mesh and transfer rows read.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::bake(data));
