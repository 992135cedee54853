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

/// Radiance of vertex 0 under a constant white environment, 0 on any error.
pub fn first_vertex_red(bytes: &[u8], env: &[[f32; 3]]) -> f32 {
    let Ok(model) = nbf_runtime::Model::parse(bytes) else { return 0.0 };
    let Ok(light) = model.encode_light(env) else { return 0.0 };
    let mut out = [[0.0f32; 3]; 1];
    match model.shade(&light, 0, [0.8; 3], &mut out) {
        Ok(()) => out[0][0],
        Err(_) => 0.0,
    }
}
