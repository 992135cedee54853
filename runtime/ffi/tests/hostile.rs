//! The C ABI under a hostile caller: lengths no slice can have and preparing that
//! fails midway give a status, never an abort or a stale map.
#![allow(unsafe_code)]

use std::ffi::c_char;

use nbf_ffi::*;

/// A length past `isize::MAX` is refused before any slice is made of it (a debug
/// build's `slice::from_raw_parts` aborts on one, where nbf.h promises no abort).
#[test]
fn a_length_no_slice_can_have_is_wrong_length() {
    let bytes = [0u8; 64];
    let mut message = [0 as c_char; 128];
    for len in [usize::MAX, isize::MAX as usize + 1] {
        // SAFETY: the pointers are valid; the length is the hostile part.
        let status = unsafe { nbf_blob_check(bytes.as_ptr(), len, message.as_mut_ptr(), message.len()) };
        assert_eq!(status, NbfStatus::WrongLength);
        // SAFETY: nbf_blob_check wrote a NUL-terminated message.
        let text = unsafe { std::ffi::CStr::from_ptr(message.as_ptr()) }.to_string_lossy().into_owned();
        assert!(text.contains("isize::MAX"), "{text}");
        let mut model = std::ptr::dangling_mut::<NbfModel>();
        // SAFETY: as above; out_model is writable.
        let status = unsafe { nbf_model_parse(bytes.as_ptr(), len, &mut model) };
        assert_eq!(status, NbfStatus::WrongLength);
        assert!(model.is_null(), "a failed parse leaves NULL");
    }
}

/// A prepare that fails on a NaN pixel leaves the caller's storage without a map, so
/// that nbf_resample_prepared refuses it instead of mixing the old image and the new.
#[test]
fn a_failed_prepare_leaves_no_map_for_resample_prepared() {
    let (w, h, n) = (64u32, 32u32, 8u32);
    let len = nbf_prepared_equirect_len(w, h, n);
    let mut storage = vec![0.0f32; len];
    let mut pixels = vec![1.0f32; (w * h * 3) as usize];
    let mut out = vec![0.0f32; (n * n * 3) as usize];
    // SAFETY: every pointer is to as many floats as its length says.
    unsafe {
        assert_eq!(nbf_prepare_equirect(pixels.as_ptr(), w, h, n, storage.as_mut_ptr(), len), NbfStatus::Ok);
        let ok = nbf_resample_prepared(storage.as_ptr(), len, std::ptr::null(), out.as_mut_ptr(), (n * n) as usize);
        assert_eq!(ok, NbfStatus::Ok);
        pixels[3 * 1000] = f32::NAN;
        let failed = nbf_prepare_equirect(pixels.as_ptr(), w, h, n, storage.as_mut_ptr(), len);
        assert_eq!(failed, NbfStatus::NonFiniteTexel);
        let stale = nbf_resample_prepared(storage.as_ptr(), len, std::ptr::null(), out.as_mut_ptr(), (n * n) as usize);
        assert_ne!(stale, NbfStatus::Ok, "the storage of a failed prepare was read as a map");
    }
}
