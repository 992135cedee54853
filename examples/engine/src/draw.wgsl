// The draw an engine already has, plus one vertex attribute: the radiance that
// nbf-gpu's shade pass left in its radiance buffer (RGB f32 per vertex), interpolated
// across each triangle, exposed, and encoded with the sRGB curve, as nbf's CPU
// renderer does (trainer/src/render.rs), into an Rgba8Unorm target.

struct View {
    view_projection: mat4x4<f32>,
    // x: exposure; yzw: 0.
    exposure: vec4<f32>,
}

@group(0) @binding(0) var<uniform> view: View;

struct Varyings {
    @builtin(position) clip: vec4<f32>,
    @location(0) radiance: vec3<f32>,
}

@vertex
fn vertex(@location(0) position: vec3<f32>, @location(1) radiance: vec3<f32>) -> Varyings {
    return Varyings(view.view_projection * vec4<f32>(position, 1.0), radiance);
}

fn srgb(x: vec3<f32>) -> vec3<f32> {
    return select(1.055 * pow(x, vec3<f32>(1.0 / 2.4)) - 0.055, 12.92 * x, x <= vec3<f32>(0.0031308));
}

@fragment
fn fragment(in: Varyings) -> @location(0) vec4<f32> {
    return vec4<f32>(srgb(clamp(in.radiance * view.exposure.x, vec3<f32>(0.0), vec3<f32>(1.0))), 1.0);
}
