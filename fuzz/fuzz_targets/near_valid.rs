//! Valid blobs built from the input, then corrupted field by field and re-sealed, so
//! that the fuzzer gets past the checksum into the validation behind it.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_tests::fuzz_harness::near_valid_bytes(data));
