//! A Radiance .hdr environment map, as `nbf envs` and `render --env` read it.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::environment_map("hdr", data));
