//! A binary glTF mesh, loaded and measured as `nbf bake` would.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::mesh("glb", data));
