//! Parse a blob (raw or near-valid) and, when it is a model, encode lights and shade
//! every vertex: the runtime's SIMD kernels under AddressSanitizer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_tests::fuzz_harness::shade(data));
