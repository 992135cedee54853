//! Every truncation and every single-byte change of valid blobs is rejected.

use nbf_format::{AlignedBytes, Blob};
use nbf_tests::samples::{SampleModel, WeightStorage};

fn samples() -> Vec<AlignedBytes> {
    WeightStorage::ALL
        .iter()
        .map(|&weights| {
            SampleModel { weights, transfer_encoder: true, positions: true, ..SampleModel::default() }
                .build()
                .write()
                .unwrap()
        })
        .collect()
}

#[test]
fn every_truncation_is_an_error() {
    for blob in samples() {
        for len in 0..blob.len() {
            let cut = AlignedBytes::from_slice(&blob[..len]);
            assert!(Blob::parse(&cut).is_err(), "a blob cut to {len} of {} bytes parsed", blob.len());
        }
    }
}

#[test]
fn every_single_byte_change_is_detected() {
    for blob in samples() {
        let mut bytes = blob.clone();
        for at in 0..bytes.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                bytes[at] ^= flip;
                assert!(Blob::parse(&bytes).is_err(), "changing byte {at} by {flip:#x} went unnoticed");
                bytes[at] ^= flip;
            }
        }
        assert!(Blob::parse(&bytes).is_ok());
    }
}
