//! A gzip-compressed PLY mesh: the inflater and the 4 GiB cap.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| nbf_trainer::fuzz_harness::mesh("ply.gz", data));
