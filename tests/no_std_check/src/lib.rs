//! A `#![no_std]` library on top of the nbf crates with their default features off.
#![no_std]

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}

/// Vertices in a blob, 0 when it does not parse.
pub fn vertex_count(bytes: &[u8]) -> u32 {
    nbf_format::Blob::parse(bytes).map_or(0, |blob| blob.metadata().vertex_count)
}
