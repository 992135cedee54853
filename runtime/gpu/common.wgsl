// nbf: what both shaders compute alike, after the contract's constants and before
// each shader's body (runtime/gpu/src/contract.rs, `shader_source` and
// `light_shader_source`).

// A layer's activation, by its code in the `layers` record.
fn activate(x: f32, activation: u32, slope: f32) -> f32 {
    switch activation {
        case ACTIVATION_RELU: { return select(x, 0.0, x < 0.0); }        // NaN passes
        case ACTIVATION_LEAKY_RELU: { return select(x, slope * x, x < 0.0); }
        case ACTIVATION_SIGMOID: { return 1.0 / (1.0 + exp(-x)); }
        case ACTIVATION_TANH: { return tanh(x); }
        case ACTIVATION_SOFTPLUS: { return max(x, 0.0) + log(1.0 + exp(-abs(x))); }
        default: { return x; }                                         // ACTIVATION_IDENTITY
    }
}

