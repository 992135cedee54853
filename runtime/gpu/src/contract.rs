//! What the host and `shade.wgsl` must agree on, written once: the codes of the latent
//! kinds and activations, the `layers` record, the runtime's limits and the `Params`
//! block. [`shader_source`] emits them as WGSL ahead of the shader's body, so the
//! shader names them and cannot hold other values; a test checks that WGSL's layout
//! of `Params` is the Rust struct's.

use nbf_runtime::format::Activation;

/// Codes as `u32` constants here and as `const NAME: u32` in the WGSL.
macro_rules! codes {
    ($($(#[$doc:meta])* $name:ident = $value:literal),* $(,)?) => {
        $($(#[$doc])* pub const $name: u32 = $value;)*
        /// The codes as WGSL.
        const CODES_WGSL: &str = concat!($("const ", stringify!($name), ": u32 = ", stringify!($value), "u;\n"),*);
    };
}

codes! {
    /// `latents` holds f32 rows of `dim` words.
    LATENT_F32 = 0,
    /// `latents` holds int8 codes, 4 to a word, rows of `row_words` words.
    LATENT_INT8 = 1,
    /// `latents` holds coded records of `row_words` words (FORMAT.md, "Coded latents").
    LATENT_CODED = 2,
    /// `x`.
    ACTIVATION_IDENTITY = 0,
    /// `max(0, x)`.
    ACTIVATION_RELU = 1,
    /// `x` above 0, `slope x` below.
    ACTIVATION_LEAKY_RELU = 2,
    /// `1 / (1 + e^-x)`.
    ACTIVATION_SIGMOID = 3,
    /// `tanh x`.
    ACTIVATION_TANH = 4,
    /// `ln(1 + e^x)`.
    ACTIVATION_SOFTPLUS = 5,
    /// Words per layer in `layers`: inputs, outputs, weight offset, bias offset (or
    /// [`NO_BIAS`]), activation code, leaky slope as f32 bits.
    LAYER_WORDS = 6,
    /// A layer without a bias.
    NO_BIAS = 0xffffffff,
}

/// The activation's code in `layers` and its slope (0 but for leaky ReLU).
pub fn activation_code(activation: Activation) -> (u32, f32) {
    match activation {
        Activation::Identity => (ACTIVATION_IDENTITY, 0.0),
        Activation::Relu => (ACTIVATION_RELU, 0.0),
        Activation::LeakyRelu(slope) => (ACTIVATION_LEAKY_RELU, slope),
        Activation::Sigmoid => (ACTIVATION_SIGMOID, 0.0),
        Activation::Tanh => (ACTIVATION_TANH, 0.0),
        Activation::Softplus => (ACTIVATION_SOFTPLUS, 0.0),
    }
}

/// A struct in Rust (`repr(C)`, Pod) and the same struct as WGSL text.
macro_rules! host_struct {
    ($(#[$doc:meta])* struct $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:tt),* $(,)? }) => {
        $(#[$doc])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name { $($(#[$fdoc])* pub $field: host_struct!(@rust $ty),)* }

        impl $name {
            /// The struct as WGSL.
            pub const WGSL: &str =
                concat!("struct ", stringify!($name), " {\n", $("    ", stringify!($field), ": ", host_struct!(@wgsl $ty), ",\n",)* "}\n");
            /// Each field's name and byte offset, in order.
            pub const FIELDS: &[(&str, usize)] = &[$((stringify!($field), core::mem::offset_of!($name, $field)),)*];
        }
    };
    (@rust u32) => { u32 };
    (@rust vec4f) => { [f32; 4] };
    (@rust pad2) => { [u32; 2] };
    (@wgsl u32) => { "u32" };
    (@wgsl vec4f) => { "vec4<f32>" };
    (@wgsl pad2) => { "vec2<u32>" };
}

host_struct! {
    /// Per dispatch: which vertices, how the latents are stored, and the network's
    /// shape. 64 bytes.
    struct Params {
        /// RGB albedo, then 0.
        albedo: vec4f,
        /// The dispatch's first vertex.
        first_vertex: u32,
        /// Vertices of the dispatch.
        vertex_count: u32,
        /// `LATENT_F32`, `LATENT_INT8` or `LATENT_CODED`.
        kind: u32,
        /// Latent size D.
        dim: u32,
        /// Words per vertex of int8 or coded latents.
        row_words: u32,
        /// Bits of a coded record's cluster index.
        cluster_bits: u32,
        /// Coefficients per cluster of coded latents.
        block: u32,
        /// Layers in `layers` (0: the dot product alone).
        layer_count: u32,
        /// 1 where `y` adds `z_L . z_T` to the network's output.
        dot_product: u32,
        /// 1 for a feature head (format 1.3).
        feature_head: u32,
        /// To 16 bytes.
        pad: pad2,
    }
}

/// The shader as the device compiles it: the contract, then `shade.wgsl`.
pub fn shader_source() -> String {
    format!(
        "// The contract (runtime/gpu/src/contract.rs).\nconst MAX_LATENT: u32 = {}u;\nconst MAX_HIDDEN: u32 = {}u;\nconst MAX_DPI_LATENT: u32 = {}u;\n{CODES_WGSL}{}\n{}",
        nbf_runtime::MAX_LATENT,
        nbf_runtime::MAX_HIDDEN,
        nbf_runtime::MAX_DPI_LATENT,
        Params::WGSL,
        include_str!("../shade.wgsl")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shader parses and validates (without a device), and WGSL lays `Params` out
    /// as Rust does: a field added, moved or retyped on one side only fails here.
    #[test]
    fn the_shader_validates_and_agrees_with_the_host_on_params() {
        let module = naga::front::wgsl::parse_str(&shader_source()).unwrap_or_else(|e| panic!("{e}"));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{e:?}"));
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (handle, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Params")).unwrap();
        let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("Params is not a struct") };
        assert_eq!(*span as usize, size_of::<Params>());
        assert_eq!(layouter[handle].size as usize, size_of::<Params>());
        let wgsl: Vec<(&str, usize)> =
            members.iter().map(|m| (m.name.as_deref().unwrap_or(""), m.offset as usize)).collect();
        assert_eq!(wgsl, Params::FIELDS);
        assert_eq!(size_of::<Params>(), 64);
    }

    /// Every activation of the format has its own code, within what the shader's
    /// `activate` handles.
    #[test]
    fn activations_have_distinct_codes() {
        let all = [
            Activation::Identity,
            Activation::Relu,
            Activation::LeakyRelu(0.01),
            Activation::Sigmoid,
            Activation::Tanh,
            Activation::Softplus,
        ];
        let mut codes: Vec<u32> = all.iter().map(|&a| activation_code(a).0).collect();
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes, (0..all.len() as u32).collect::<Vec<_>>());
        assert_eq!(activation_code(Activation::LeakyRelu(0.25)), (ACTIVATION_LEAKY_RELU, 0.25));
    }
}
