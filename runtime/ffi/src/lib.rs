#![doc = include_str!("../README.md")]
// The C boundary: every unsafe block says why it is sound.
#![allow(unsafe_code)]
// Every public item documented.
#![deny(missing_docs)]

use std::ffi::{c_char, c_int};
use std::panic::{AssertUnwindSafe, catch_unwind};

use glam::Quat;
use nbf_runtime::format::{DpiHead, FormatError, ModelKind};
use nbf_runtime::octahedral::Octahedral;
use nbf_runtime::resample::{Cubemap, Equirect, PreparedMap, resample_cubemap, resample_equirect};
use nbf_runtime::sky::{Sky, SkyParams};
use nbf_runtime::{Error, Light, LightTable, Model, Scratch, TableEntry};

/// Result of every fallible function.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NbfStatus {
    /// Success.
    Ok = 0,
    /// A required pointer was NULL.
    NullPointer = 1,
    /// A float array is not 4-byte aligned, or the blob is not.
    Misaligned = 2,
    /// The blob is not a valid nbf blob (nbf_blob_check says why).
    InvalidBlob = 3,
    /// The blob is valid but exceeds this runtime's limits.
    Unsupported = 4,
    /// An array has the wrong number of elements.
    WrongLength = 5,
    /// The vertex range runs past the model's vertices.
    VertexRange = 6,
    /// An environment value is NaN or infinite.
    NonFiniteTexel = 7,
    /// The light was encoded by another model.
    LightMismatch = 8,
    /// A bug in nbf: an internal panic was caught. Please report it.
    Internal = 9,
    /// An argument is outside its documented range (an albedo below 0, say).
    OutOfRange = 10,
    /// Finite inputs whose result would not be finite in f32 (an environment too
    /// bright, or a model's weights too large): refused, never returned as NaN or
    /// infinity.
    Overflow = 11,
}

/// What a model holds, for sizing the caller's arrays.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct NbfModelInfo {
    /// Vertices nbf_shade can shade: out arrays hold 3 floats per vertex.
    pub vertex_count: u32,
    /// Side N of the octahedral environment map.
    pub resolution: u32,
    /// N * N: the number of RGB texels nbf_light_encode reads.
    pub texel_count: u32,
    /// Latent size D.
    pub latent_dim: u32,
    /// 0: separate networks (the paper), 1: one shared network (Xu et al.).
    pub shared: u32,
}

/// A parsed model (opaque). It borrows the blob bytes given to nbf_model_parse.
pub struct NbfModel(Model<'static>);

/// An encoded environment (opaque), for the model that encoded it. For a model with
/// coded latents it holds the light's lookup table too, which nbf_shade reads.
pub struct NbfLight {
    light: Box<Light>,
    /// Entries leaked from a `Box<[TableEntry]>`, given back in `drop`.
    table: Option<LightTable<'static>>,
}

impl Drop for NbfLight {
    fn drop(&mut self) {
        if let Some(table) = self.table.take() {
            let entries = std::ptr::from_ref(table.entries()).cast_mut();
            // SAFETY: the entries came from Box::leak in nbf_light_encode, and the
            // table, dropped here, was their only borrower.
            drop(unsafe { Box::from_raw(entries) });
        }
    }
}

/// Working memory for nbf_shade_with_scratch (opaque, about 110 KB on the heap):
/// one per thread that shades.
pub struct NbfScratch(Box<Scratch>);

impl From<Error> for NbfStatus {
    fn from(e: Error) -> Self {
        match e {
            Error::Format(FormatError::MisalignedBuffer { .. }) => NbfStatus::Misaligned,
            Error::Format(_) => NbfStatus::InvalidBlob,
            Error::Unsupported { .. } | Error::KernelUnavailable => NbfStatus::Unsupported,
            Error::WrongLength { .. } => NbfStatus::WrongLength,
            Error::VertexRange { .. } => NbfStatus::VertexRange,
            Error::NonFiniteTexel { .. } => NbfStatus::NonFiniteTexel,
            Error::LightMismatch => NbfStatus::LightMismatch,
            Error::OutOfRange { .. } => NbfStatus::OutOfRange,
            Error::Overflow { .. } => NbfStatus::Overflow,
            _ => NbfStatus::Internal,
        }
    }
}

/// Runs `body`, turning a panic into `Internal`.
fn guard(body: impl FnOnce() -> Result<(), NbfStatus>) -> NbfStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => NbfStatus::Ok,
        Ok(Err(status)) => status,
        Err(_) => NbfStatus::Internal,
    }
}

/// `len` bytes at `ptr`, checked for NULL and for a length a slice can have (at most
/// `isize::MAX` bytes: past it `slice::from_raw_parts` is undefined, and a debug build
/// aborts, where nbf.h promises that no function aborts).
///
/// SAFETY: the caller promises `ptr` points to `len` readable bytes.
unsafe fn bytes<'a>(ptr: *const u8, len: usize) -> Result<&'a [u8], NbfStatus> {
    if ptr.is_null() {
        return Err(NbfStatus::NullPointer);
    }
    if len > isize::MAX as usize {
        return Err(NbfStatus::WrongLength);
    }
    // SAFETY: non-null, a slice's length, and the caller promises len bytes.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// `len` floats at `ptr`, checked for NULL, alignment and size.
///
/// SAFETY: the caller promises `ptr` points to `len` readable floats.
unsafe fn floats<'a>(ptr: *const f32, len: usize) -> Result<&'a [f32], NbfStatus> {
    if ptr.is_null() {
        return Err(NbfStatus::NullPointer);
    }
    if !ptr.is_aligned() {
        return Err(NbfStatus::Misaligned);
    }
    len.checked_mul(4).filter(|&b| b <= isize::MAX as usize).ok_or(NbfStatus::WrongLength)?;
    // SAFETY: non-null, aligned, and the caller promises len floats.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// Mutable version of [`floats`].
///
/// SAFETY: the caller promises `ptr` points to `len` writable floats.
unsafe fn floats_mut<'a>(ptr: *mut f32, len: usize) -> Result<&'a mut [f32], NbfStatus> {
    if ptr.is_null() {
        return Err(NbfStatus::NullPointer);
    }
    if !ptr.is_aligned() {
        return Err(NbfStatus::Misaligned);
    }
    len.checked_mul(4).filter(|&b| b <= isize::MAX as usize).ok_or(NbfStatus::WrongLength)?;
    // SAFETY: non-null, aligned, and the caller promises len writable floats.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
}

/// `len` RGB triples at `ptr`: [`floats`] of `3 * len` (a triple's alignment is a
/// float's).
///
/// SAFETY: the caller promises `ptr` points to `len * 3` readable floats.
unsafe fn rgb<'a>(ptr: *const f32, len: usize) -> Result<&'a [[f32; 3]], NbfStatus> {
    let len = len.checked_mul(3).ok_or(NbfStatus::WrongLength)?;
    // SAFETY: the caller's promise, as floats.
    Ok(bytemuck::cast_slice(unsafe { floats(ptr, len)? }))
}

/// Mutable version of [`rgb`].
///
/// SAFETY: the caller promises `ptr` points to `len * 3` writable floats.
unsafe fn rgb_mut<'a>(ptr: *mut f32, len: usize) -> Result<&'a mut [[f32; 3]], NbfStatus> {
    let len = len.checked_mul(3).ok_or(NbfStatus::WrongLength)?;
    // SAFETY: the caller's promise, as floats.
    Ok(bytemuck::cast_slice_mut(unsafe { floats_mut(ptr, len)? }))
}

/// SAFETY: `ptr` is NULL or points to 3 readable floats.
unsafe fn triple(ptr: *const f32) -> Result<[f32; 3], NbfStatus> {
    if ptr.is_null() {
        return Err(NbfStatus::NullPointer);
    }
    // SAFETY: non-null; read_unaligned needs no alignment.
    Ok(unsafe { [ptr.read_unaligned(), ptr.add(1).read_unaligned(), ptr.add(2).read_unaligned()] })
}

/// SAFETY: `ptr` is NULL (no rotation) or points to 4 readable floats x, y, z, w.
unsafe fn rotation(ptr: *const f32) -> Result<Quat, NbfStatus> {
    if ptr.is_null() {
        return Ok(Quat::IDENTITY);
    }
    // SAFETY: non-null, caller promises 4 floats; read_unaligned needs no alignment.
    let q = unsafe { std::array::from_fn::<f32, 4, _>(|i| ptr.add(i).read_unaligned()) };
    // Scaled by its largest component first: any finite non-zero quaternion is a
    // rotation, however small or large (1e-7 or 1e20) its length.
    if !q.iter().all(|c| c.is_finite()) {
        return Err(NbfStatus::NonFiniteTexel);
    }
    let largest = q.iter().fold(0.0f32, |m, c| m.max(c.abs()));
    if largest == 0.0 {
        return Err(NbfStatus::OutOfRange);
    }
    Ok(Quat::from_array(q.map(|c| c / largest)).normalize())
}

/// Scratch built on the heap (zeroed there, never copied through the stack, which
/// it would overflow on small worker stacks), running the best kernel.
fn boxed_scratch() -> Box<Scratch> {
    let mut scratch: Box<Scratch> = bytemuck::zeroed_box();
    // Kernel::best() is available by definition; the portable kernel stays otherwise.
    let _ = scratch.use_kernel(nbf_runtime::Kernel::best());
    scratch
}

/// The version of this C API: 1. Changes only when a function changes meaning.
#[unsafe(no_mangle)]
pub extern "C" fn nbf_abi_version() -> u32 {
    1
}

/// A static, NUL-terminated English description of a status code (any integer;
/// unknown codes get "unknown status"). Never NULL; do not free.
#[unsafe(no_mangle)]
pub extern "C" fn nbf_status_message(status: c_int) -> *const c_char {
    let text =
        NbfStatus::ALL.iter().find(|&&known| known as c_int == status).map_or(c"unknown status", |s| s.message());
    text.as_ptr()
}

impl NbfStatus {
    /// Every status, for looking one up by its code.
    const ALL: [NbfStatus; 12] = [
        NbfStatus::Ok,
        NbfStatus::NullPointer,
        NbfStatus::Misaligned,
        NbfStatus::InvalidBlob,
        NbfStatus::Unsupported,
        NbfStatus::WrongLength,
        NbfStatus::VertexRange,
        NbfStatus::NonFiniteTexel,
        NbfStatus::LightMismatch,
        NbfStatus::Internal,
        NbfStatus::OutOfRange,
        NbfStatus::Overflow,
    ];

    /// What nbf_status_message says: the match is exhaustive, so a new status
    /// cannot be added without its message.
    fn message(self) -> &'static std::ffi::CStr {
        match self {
            NbfStatus::Ok => c"ok",
            NbfStatus::NullPointer => c"a required pointer was NULL",
            NbfStatus::Misaligned => c"an array or the blob is not 4-byte aligned",
            NbfStatus::InvalidBlob => c"the blob is not a valid nbf blob (nbf_blob_check gives details)",
            NbfStatus::Unsupported => c"the model exceeds this runtime's limits",
            NbfStatus::WrongLength => c"an array has the wrong number of elements",
            NbfStatus::VertexRange => c"the vertex range runs past the model's vertices",
            NbfStatus::NonFiniteTexel => c"an environment value (or rotation) is NaN or infinite",
            NbfStatus::LightMismatch => c"the light was encoded by a different model",
            NbfStatus::Internal => c"internal error in nbf (a bug; please report it)",
            NbfStatus::OutOfRange => c"an argument is outside its documented range",
            NbfStatus::Overflow => c"the result would overflow (an environment too bright, or weights too large)",
        }
    }
}

/// Validates a blob and writes a NUL-terminated explanation of the first problem
/// found ("ok" when valid) into `message` (`capacity` bytes; truncated to fit;
/// `message` may be NULL when `capacity` is 0). Returns NBF_STATUS_OK for a blob
/// nbf_model_parse accepts; NBF_STATUS_WRONG_LENGTH for a `len` over PTRDIFF_MAX.
///
/// # Safety
/// `bytes` points to `len` readable bytes; `message` to `capacity` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_blob_check(
    bytes: *const u8,
    len: usize,
    message: *mut c_char,
    capacity: usize,
) -> NbfStatus {
    guard(|| {
        if message.is_null() && capacity > 0 {
            return Err(NbfStatus::NullPointer);
        }
        // SAFETY: the caller promises len readable bytes.
        let (status, text) = match unsafe { self::bytes(bytes, len) } {
            Err(NbfStatus::NullPointer) => (NbfStatus::NullPointer, "bytes is NULL".to_string()),
            Err(status) => (status, format!("len {len} is over isize::MAX, the most bytes a blob can have")),
            Ok(data) => match Model::parse(data) {
                Ok(_) => (NbfStatus::Ok, "ok".to_string()),
                Err(e) => (NbfStatus::from(e), e.to_string()),
            },
        };
        if capacity > 0 {
            let n = text.len().min(capacity - 1);
            // SAFETY: message has capacity writable bytes; we write n + 1 <= capacity.
            unsafe {
                std::ptr::copy_nonoverlapping(text.as_ptr(), message.cast::<u8>(), n);
                *message.add(n) = 0;
            }
        }
        if status == NbfStatus::Ok { Ok(()) } else { Err(status) }
    })
}

/// Parses and validates a blob. On success `*out_model` receives a model that
/// borrows `bytes`: keep them alive and unchanged until nbf_model_free; on failure
/// it receives NULL (freeing it is then harmless). `bytes` must be 4-byte aligned
/// (64 is best); a `len` over PTRDIFF_MAX is NBF_STATUS_WRONG_LENGTH. Runs on a 32 KB
/// stack. Thread safety: a model may be used from any
/// number of threads at once.
///
/// # Safety
/// `bytes` points to `len` readable bytes that outlive the model; `out_model` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_model_parse(bytes: *const u8, len: usize, out_model: *mut *mut NbfModel) -> NbfStatus {
    if !out_model.is_null() {
        // SAFETY: non-null and writable, as the caller promises.
        unsafe { *out_model = std::ptr::null_mut() };
    }
    guard(|| {
        if out_model.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        // SAFETY: the caller promises len bytes that outlive the model ('static here
        // stands for "until nbf_model_free", which the caller guarantees).
        let data: &'static [u8] = unsafe { self::bytes(bytes, len)? };
        let model = Model::parse(data)?;
        // SAFETY: out_model is non-null and writable.
        unsafe { *out_model = Box::into_raw(Box::new(NbfModel(model))) };
        Ok(())
    })
}

/// Releases a model from nbf_model_parse. NULL is ignored.
///
/// # Safety
/// `model` is NULL or a model from nbf_model_parse not yet freed, used by no thread.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_model_free(model: *mut NbfModel) {
    if !model.is_null() {
        // SAFETY: it came from Box::into_raw in nbf_model_parse.
        drop(unsafe { Box::from_raw(model) });
    }
}

/// Fills `*out_info` with the model's sizes.
///
/// # Safety
/// `model` is a live model; `out_info` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_model_info(model: *const NbfModel, out_info: *mut NbfModelInfo) -> NbfStatus {
    guard(|| {
        // SAFETY: the caller promises a live model or NULL.
        let model = unsafe { model.as_ref() }.ok_or(NbfStatus::NullPointer)?;
        if out_info.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        let m = &model.0;
        let info = NbfModelInfo {
            vertex_count: m.vertex_count(),
            resolution: m.resolution(),
            texel_count: m.resolution() * m.resolution(),
            latent_dim: m.latent_dim() as u32,
            shared: u32::from(m.kind() == ModelKind::Shared),
        };
        // SAFETY: non-null, writable.
        unsafe { out_info.write(info) };
        Ok(())
    })
}

/// Encodes an environment for `model`: `env_rgb` holds `texel_count` (= N * N) RGB
/// linear radiance triples in octahedral order (see nbf_resample_equirect). Negative
/// values count as 0. On success `*out_light` receives a light to pass to nbf_shade
/// and to free with nbf_light_free; on failure NULL. The light is bound to this
/// `model` (not to another parse of the same bytes). Cost: once per lighting change
/// (docs/results/runtime.md, "Time of day: sky to light"); two heap allocations (the light
/// and 110 KB of working memory, which nbf_light_encode_with_scratch takes from its
/// caller), and for a model with coded latents a third, the light's lookup table (16 bytes per
/// entry; nbf inspect prints its size), which makes nbf_shade several times faster
/// (docs/results/runtime.md, "Coded latents by the light's table"); under 32 KB of stack;
/// thread-safe.
///
/// # Safety
/// `model` is live; `env_rgb` points to `texel_count * 3` floats; `out_light` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_light_encode(
    model: *const NbfModel,
    env_rgb: *const f32,
    texel_count: usize,
    out_light: *mut *mut NbfLight,
) -> NbfStatus {
    // SAFETY: as the caller promises.
    unsafe { nbf_light_encode_with_scratch(model, env_rgb, texel_count, std::ptr::null_mut(), out_light) }
}

/// nbf_light_encode with the caller's working memory (from nbf_scratch_new): one
/// heap allocation fewer, and the scratch keeps what depends on the resolution alone
/// (the texels' solid angles, a third of an encode at N = 128) from one light to the
/// next, until it shades a model with a DPI network. One scratch serves one thread
/// at a time. A NULL `scratch` is nbf_light_encode.
///
/// # Safety
/// As nbf_light_encode; `scratch` is NULL or live and used by no other thread during
/// the call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_light_encode_with_scratch(
    model: *const NbfModel,
    env_rgb: *const f32,
    texel_count: usize,
    scratch: *mut NbfScratch,
    out_light: *mut *mut NbfLight,
) -> NbfStatus {
    if !out_light.is_null() {
        // SAFETY: non-null and writable, as the caller promises.
        unsafe { *out_light = std::ptr::null_mut() };
    }
    guard(|| {
        // SAFETY: the caller promises a live model and scratch or NULL, the scratch used
        // by no other thread.
        let (model, scratch) = unsafe { (model.as_ref(), scratch.as_mut()) };
        let model = model.ok_or(NbfStatus::NullPointer)?;
        if out_light.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        // SAFETY: the caller promises texel_count triples.
        let env = unsafe { rgb(env_rgb, texel_count) }?;
        // Zeroed on the heap: a Light is 15 KB, too much to pass through a small stack.
        let mut light: Box<Light> = bytemuck::zeroed_box();
        match scratch {
            Some(scratch) => model.0.encode_light_into(env, &mut scratch.0, &mut light)?,
            None => model.0.encode_light_into(env, &mut boxed_scratch(), &mut light)?,
        }
        let table = match model.0.light_table_len() {
            0 => None,
            len => {
                let entries = Box::into_raw(vec![TableEntry::default(); len].into_boxed_slice());
                // SAFETY: from Box::into_raw just above; given back in NbfLight's drop.
                match model.0.light_table(&light, unsafe { &mut *entries }) {
                    Ok(table) => Some(table),
                    Err(e) => {
                        // SAFETY: from Box::into_raw, and the failed call kept no borrow.
                        drop(unsafe { Box::from_raw(entries) });
                        return Err(e.into());
                    }
                }
            }
        };
        // SAFETY: non-null, writable.
        unsafe { *out_light = Box::into_raw(Box::new(NbfLight { light, table })) };
        Ok(())
    })
}

/// Releases a light from nbf_light_encode or nbf_light_encode_with_scratch. NULL is
/// ignored.
///
/// # Safety
/// `light` is NULL or a light from either encode not yet freed, used by no thread.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_light_free(light: *mut NbfLight) {
    if !light.is_null() {
        // SAFETY: it came from Box::into_raw in nbf_light_encode.
        drop(unsafe { Box::from_raw(light) });
    }
}

/// Writes the light's per-channel energy `E_c = sum_t L_c,t dw_t` (radiance x sr).
///
/// # Safety
/// `light` is live; `out_rgb` points to 3 writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_light_energy(light: *const NbfLight, out_rgb: *mut f32) -> NbfStatus {
    guard(|| {
        // SAFETY: the caller promises a live light or NULL.
        let light = unsafe { light.as_ref() }.ok_or(NbfStatus::NullPointer)?;
        if out_rgb.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        for (c, e) in light.light.energy().into_iter().enumerate() {
            // SAFETY: 3 writable floats; write_unaligned needs no alignment.
            unsafe { out_rgb.add(c).write_unaligned(e) };
        }
        Ok(())
    })
}

/// Shades vertices `first_vertex .. first_vertex + vertex_count`: writes their
/// radiance `albedo_c / pi * E_c * y_c` (linear RGB, 3 floats per vertex) to
/// `out_rgb`. `albedo_rgb` is finite and at least 0 (else NBF_STATUS_OUT_OF_RANGE);
/// a result that would not be finite gives NBF_STATUS_OVERFLOW. Uses under 32 KB of
/// stack; a model with a DPI network allocates 110 KB of working memory per call
/// (nbf_shade_with_scratch reuses the caller's); one with coded latents (nbf's
/// recipe) reads the light's lookup table and allocates nothing. Thread-safe: shade
/// disjoint ranges from many threads with one model and one light (one contiguous
/// range per thread; the result is the same bit for bit as one call's).
///
/// # Safety
/// `model`, `light` are live; `albedo_rgb` points to 3 floats; `out_rgb` to
/// `vertex_count * 3` writable floats (4-byte aligned).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_shade(
    model: *const NbfModel,
    light: *const NbfLight,
    first_vertex: u32,
    vertex_count: usize,
    albedo_rgb: *const f32,
    out_rgb: *mut f32,
) -> NbfStatus {
    // SAFETY: the caller promises what nbf_shade_with_scratch needs; no scratch.
    unsafe {
        nbf_shade_with_scratch(model, light, std::ptr::null_mut(), first_vertex, vertex_count, albedo_rgb, out_rgb)
    }
}

/// Allocates working memory for nbf_shade_with_scratch (about 110 KB; the size is
/// in `*out_bytes` when it is not NULL). `*out_scratch` receives it, or NULL on
/// failure. Free it with nbf_scratch_free.
///
/// # Safety
/// `out_scratch` is writable; `out_bytes` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_scratch_new(out_scratch: *mut *mut NbfScratch, out_bytes: *mut usize) -> NbfStatus {
    guard(|| {
        if out_scratch.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        if !out_bytes.is_null() {
            // SAFETY: non-null, writable.
            unsafe { out_bytes.write_unaligned(Scratch::SIZE) };
        }
        let scratch = Box::new(NbfScratch(boxed_scratch()));
        // SAFETY: non-null, writable.
        unsafe { *out_scratch = Box::into_raw(scratch) };
        Ok(())
    })
}

/// Releases scratch from nbf_scratch_new. NULL is ignored.
///
/// # Safety
/// `scratch` is NULL or from nbf_scratch_new, not yet freed, used by no thread.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_scratch_free(scratch: *mut NbfScratch) {
    if !scratch.is_null() {
        // SAFETY: it came from Box::into_raw in nbf_scratch_new.
        drop(unsafe { Box::from_raw(scratch) });
    }
}

/// nbf_shade with the caller's working memory: no heap, under 32 KB of stack. One
/// scratch serves one thread at a time. A NULL `scratch` is nbf_shade: working
/// memory is allocated for the call when the model has a DPI network.
///
/// # Safety
/// As nbf_shade; `scratch` is NULL or live and used by no other thread during the call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_shade_with_scratch(
    model: *const NbfModel,
    light: *const NbfLight,
    scratch: *mut NbfScratch,
    first_vertex: u32,
    vertex_count: usize,
    albedo_rgb: *const f32,
    out_rgb: *mut f32,
) -> NbfStatus {
    guard(|| {
        // SAFETY: the caller promises live handles or NULL, the scratch used by no other thread.
        let (model, light, scratch) = unsafe { (model.as_ref(), light.as_ref(), scratch.as_mut()) };
        let (model, light) = (model.ok_or(NbfStatus::NullPointer)?, light.ok_or(NbfStatus::NullPointer)?);
        // SAFETY: the caller promises 3 albedo floats and vertex_count output triples.
        let (albedo, out) = unsafe { (triple(albedo_rgb)?, rgb_mut(out_rgb, vertex_count)?) };
        match (&light.table, scratch) {
            (Some(table), _) => model.0.shade_table(table, first_vertex, albedo, out)?,
            (None, Some(scratch)) => model.0.shade_with(&mut scratch.0, &light.light, first_vertex, albedo, out)?,
            (None, None) if model.0.head() == DpiHead::DotProduct => {
                model.0.shade(&light.light, first_vertex, albedo, out)?
            }
            (None, None) => model.0.shade_with(&mut boxed_scratch(), &light.light, first_vertex, albedo, out)?,
        }
        Ok(())
    })
}

/// Resamples an equirectangular image (`width * height` RGB triples, row 0 at +Y,
/// column x at azimuth 2 pi (x + 0.5) / width, see nbf-runtime's `resample`) into the
/// `n * n` octahedral map `out_rgb`, keeping each channel's energy exactly.
/// `rotation_xyzw` is NULL or a quaternion applied to the environment.
///
/// # Safety
/// `rgb_in` points to `width * height * 3` floats; `rotation_xyzw` is NULL or 4 floats;
/// `out_rgb` points to `out_texel_count * 3` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_resample_equirect(
    rgb_in: *const f32,
    width: u32,
    height: u32,
    rotation_xyzw: *const f32,
    n: u32,
    out_rgb: *mut f32,
    out_texel_count: usize,
) -> NbfStatus {
    guard(|| {
        let pixels = (width as usize).checked_mul(height as usize).ok_or(NbfStatus::WrongLength)?;
        // SAFETY: the caller promises the documented sizes.
        let (pixels, rotation, out) =
            unsafe { (rgb(rgb_in, pixels)?, rotation(rotation_xyzw)?, rgb_mut(out_rgb, out_texel_count)?) };
        resample_equirect(&Equirect { width, height, pixels }, rotation, n, out)?;
        Ok(())
    })
}

/// The floats of storage that nbf_prepare_equirect needs for a `width * height` map
/// resampled into `n * n` octahedral maps: 0 when a side is 0 or over 65,536, or `n`
/// is 0 or over 8,192 (no storage prepares those).
#[unsafe(no_mangle)]
pub extern "C" fn nbf_prepared_equirect_len(width: u32, height: u32, n: u32) -> usize {
    PreparedMap::equirect_storage_len(width, height, n).unwrap_or(0)
}

/// The floats of storage that nbf_prepare_cubemap needs for faces of `face_size *
/// face_size` resampled into `n * n` octahedral maps: 0 when `face_size` is 0 or over
/// 65,536, or `n` is 0 or over 8,192.
#[unsafe(no_mangle)]
pub extern "C" fn nbf_prepared_cubemap_len(face_size: u32, n: u32) -> usize {
    PreparedMap::cubemap_storage_len(face_size, n).unwrap_or(0)
}

/// Prepares an equirectangular image (as nbf_resample_equirect reads it) once, in the
/// caller's `storage` (`storage_len` floats, at least nbf_prepared_equirect_len), so
/// that nbf_resample_prepared can turn it into `n * n` octahedral maps every frame
/// (nbf-runtime's `PreparedMap`: energy exact, a sun where it is, a blur of under a
/// texel; within the light update's budget at N = 128 where nbf_resample_equirect
/// takes hundreds of milliseconds: docs/results/runtime.md, "A map turned every frame: the prepared resampler"). The storage is all the
/// prepared map is: keep it while it is used.
///
/// # Safety
/// `rgb_in` points to `width * height * 3` floats; `storage` to `storage_len`
/// writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_prepare_equirect(
    rgb_in: *const f32,
    width: u32,
    height: u32,
    n: u32,
    storage: *mut f32,
    storage_len: usize,
) -> NbfStatus {
    guard(|| {
        let pixels = (width as usize).checked_mul(height as usize).ok_or(NbfStatus::WrongLength)?;
        // SAFETY: the caller promises the documented sizes.
        let (pixels, storage) = unsafe { (rgb(rgb_in, pixels)?, floats_mut(storage, storage_len)?) };
        PreparedMap::from_equirect(&Equirect { width, height, pixels }, n, storage)?;
        Ok(())
    })
}

/// Prepares a cubemap (as nbf_resample_cubemap reads it) once, in the caller's
/// `storage` (at least nbf_prepared_cubemap_len floats), like nbf_prepare_equirect.
///
/// # Safety
/// `rgb_in` points to `6 * face_size * face_size * 3` floats; `storage` to
/// `storage_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_prepare_cubemap(
    rgb_in: *const f32,
    face_size: u32,
    n: u32,
    storage: *mut f32,
    storage_len: usize,
) -> NbfStatus {
    guard(|| {
        let face = (face_size as usize).checked_mul(face_size as usize);
        let pixels = face.and_then(|f| f.checked_mul(6)).ok_or(NbfStatus::WrongLength)?;
        // SAFETY: the caller promises the documented sizes.
        let (pixels, storage) = unsafe { (rgb(rgb_in, pixels)?, floats_mut(storage, storage_len)?) };
        PreparedMap::from_cubemap(&Cubemap { size: face_size, pixels }, n, storage)?;
        Ok(())
    })
}

/// Resamples the map that nbf_prepare_equirect or nbf_prepare_cubemap prepared in
/// `storage` (which records its `n`) into the `n * n` octahedral map `out_rgb`,
/// turned by `rotation_xyzw` (NULL or a quaternion applied to the environment). Any
/// floats in `storage` are safe; only a prepared one gives the map.
///
/// # Safety
/// `storage` points to `storage_len` floats; `rotation_xyzw` is NULL or 4 floats;
/// `out_rgb` points to `out_texel_count * 3` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_resample_prepared(
    storage: *const f32,
    storage_len: usize,
    rotation_xyzw: *const f32,
    out_rgb: *mut f32,
    out_texel_count: usize,
) -> NbfStatus {
    guard(|| {
        // SAFETY: the caller promises the documented sizes.
        let (storage, rotation, out) =
            unsafe { (floats(storage, storage_len)?, rotation(rotation_xyzw)?, rgb_mut(out_rgb, out_texel_count)?) };
        PreparedMap::from_storage(storage)?.resample_into(rotation, out)?;
        Ok(())
    })
}

/// Resamples a cubemap (6 faces of `face_size * face_size` RGB triples, order +X, -X,
/// +Y, -Y, +Z, -Z, orientation as OpenGL) into the `n * n` octahedral map, like
/// nbf_resample_equirect.
///
/// # Safety
/// `rgb_in` points to `6 * face_size * face_size * 3` floats; `rotation_xyzw` is NULL
/// or 4 floats; `out_rgb` points to `out_texel_count * 3` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_resample_cubemap(
    rgb_in: *const f32,
    face_size: u32,
    rotation_xyzw: *const f32,
    n: u32,
    out_rgb: *mut f32,
    out_texel_count: usize,
) -> NbfStatus {
    guard(|| {
        let face = (face_size as usize).checked_mul(face_size as usize);
        let pixels = face.and_then(|f| f.checked_mul(6)).ok_or(NbfStatus::WrongLength)?;
        // SAFETY: the caller promises the documented sizes.
        let (pixels, rotation, out) =
            unsafe { (rgb(rgb_in, pixels)?, rotation(rotation_xyzw)?, rgb_mut(out_rgb, out_texel_count)?) };
        resample_cubemap(&Cubemap { size: face_size, pixels }, rotation, n, out)?;
        Ok(())
    })
}

/// Evaluates a clear sky with its sun straight into the `n * n` octahedral map
/// `out_rgb`, for time of day without an image or a resample (nbf-runtime's `sky`:
/// Preetham et al. 1999, kcd/m², linear sRGB; the sun a 0.53-degree disc whose energy
/// lands exactly in its texel; the ground below the horizon of albedo
/// `ground_albedo`). The sun lies towards (cos e cos a, sin e, cos e sin a) for
/// elevation e in [0, 90] and azimuth a in [-360, 360] degrees; turbidity is 1.7 to
/// 10. Then nbf_light_encode the map as any other.
///
/// # Safety
/// `out_rgb` points to `out_texel_count * 3` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_sky_octahedral(
    elevation_degrees: f32,
    azimuth_degrees: f32,
    turbidity: f32,
    ground_albedo: f32,
    n: u32,
    out_rgb: *mut f32,
    out_texel_count: usize,
) -> NbfStatus {
    guard(|| {
        // SAFETY: the caller promises the documented size.
        let out = unsafe { rgb_mut(out_rgb, out_texel_count)? };
        let params = SkyParams { elevation_degrees, azimuth_degrees, turbidity, ground_albedo };
        Sky::new(params)?.octahedral_into(n, 1, out)?;
        Ok(())
    })
}

/// Writes the unit direction (x, y, z; Y up) through the centre of texel (i, j) of
/// an n x n octahedral map, for callers that fill the map themselves.
///
/// # Safety
/// `out_xyz` points to 3 writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn nbf_octahedral_direction(n: u32, i: u32, j: u32, out_xyz: *mut f32) -> NbfStatus {
    guard(|| {
        if out_xyz.is_null() {
            return Err(NbfStatus::NullPointer);
        }
        if n == 0 || i >= n || j >= n {
            return Err(NbfStatus::WrongLength);
        }
        let d = Octahedral::new(n).texel_direction(i, j);
        for (k, v) in d.to_array().into_iter().enumerate() {
            // SAFETY: 3 writable floats; write_unaligned needs no alignment.
            unsafe { out_xyz.add(k).write_unaligned(v) };
        }
        Ok(())
    })
}
