//! What the host and `shade.wgsl` must agree on, written once: the codes of the latent
//! kinds and activations, the `layers` record, the runtime's limits and the `Params`
//! block. [`shader_source`] emits them as WGSL ahead of the shader's body, so the
//! shader names them and cannot hold other values; a test checks that WGSL's layout
//! of `Params` is the Rust struct's.

use nbf_runtime::format::{Activation, LightInput};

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
    /// The light encoder reads each texel's share of the energy as it is.
    LIGHT_INPUT_LINEAR = 0,
    /// The light encoder reads `ln(1 + share)`.
    LIGHT_INPUT_LOG1P = 1,
    /// Invocations per workgroup of `light.wgsl`'s passes.
    WORKGROUP = 256,
}

/// The light input's code in [`LightParams`].
pub fn light_input_code(input: LightInput) -> u32 {
    match input {
        LightInput::Linear => LIGHT_INPUT_LINEAR,
        LightInput::Log1p => LIGHT_INPUT_LOG1P,
    }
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

host_struct! {
    /// The light update's parameters (`light.wgsl`): the map, the encoder's shape and
    /// the rotation of a turned map. 112 bytes.
    struct LightParams {
        /// The rotation's first column (world = rotation * source), then 0.
        rotation_x: vec4f,
        /// Its second column.
        rotation_y: vec4f,
        /// Its third column.
        rotation_z: vec4f,
        /// The octahedral map's side N.
        n: u32,
        /// N^2.
        texels: u32,
        /// The Haar transform's tile side (`haar::tile_side(N)`); the inputs pass
        /// works tile by tile for a dense encoder too.
        tile_side: u32,
        /// 1 for a wavelet encoder (format 1.4).
        wavelet: u32,
        /// Outputs of the encoder's first layer.
        first_rows: u32,
        /// Its inputs: N^2, or a wavelet block's coefficients.
        first_cols: u32,
        /// Outputs per wavelet block (`first_rows` for a dense encoder).
        rows_per_block: u32,
        /// Where the wavelet support starts in `words`.
        index_offset: u32,
        /// `LIGHT_INPUT_LINEAR` or `LIGHT_INPUT_LOG1P`.
        light_input: u32,
        /// The encoder's layers.
        layer_count: u32,
        /// Values of the light latent: D, or D + H + 1 for a feature head.
        latent_dim: u32,
        /// Outputs of the light half of the first DPI layer (0: none).
        dpi_width: u32,
        /// The prepared map's pixels (0: none set).
        pixel_count: u32,
        /// Inputs of the first layer that one invocation sums.
        chunk: u32,
        /// Chunks of its inputs: `first_cols / chunk`, rounded up.
        chunks: u32,
        /// A wavelet encoder's blocks (1 for a dense one).
        blocks: u32,
    }
}

/// The limits both shaders are sized by, as WGSL.
fn limits_wgsl() -> String {
    format!(
        "// The contract (runtime/gpu/src/contract.rs).\nconst MAX_LATENT: u32 = {}u;\nconst MAX_HIDDEN: u32 = {}u;\nconst MAX_DPI_LATENT: u32 = {}u;\nconst MAX_ENCODER_WIDTH: u32 = {}u;\n{CODES_WGSL}",
        nbf_runtime::MAX_LATENT,
        nbf_runtime::MAX_HIDDEN,
        nbf_runtime::MAX_DPI_LATENT,
        nbf_runtime::MAX_ENCODER_WIDTH,
    )
}

/// What both shaders share after the contract: `common.wgsl`.
const COMMON_WGSL: &str = include_str!("../common.wgsl");

/// The shader as the device compiles it: the contract, `common.wgsl`, then
/// `shade.wgsl`.
pub fn shader_source() -> String {
    format!("{}{}\n{COMMON_WGSL}\n{}", limits_wgsl(), Params::WGSL, include_str!("../shade.wgsl"))
}

/// The light update's shader as the device compiles it: the contract,
/// `common.wgsl`, then `light.wgsl`.
pub fn light_shader_source() -> String {
    format!("{}{}\n{COMMON_WGSL}\n{}", limits_wgsl(), LightParams::WGSL, include_str!("../light.wgsl"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `source` parsed and validated (without a device), with its layouter.
    fn validated(source: &str) -> (naga::Module, naga::proc::Layouter) {
        let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{e}"));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{e:?}"));
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        (module, layouter)
    }

    /// The WGSL struct `name`'s size and its fields' names and offsets.
    fn layout(module: &naga::Module, layouter: &naga::proc::Layouter, name: &str) -> (usize, Vec<(String, usize)>) {
        let (handle, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap();
        let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
        assert_eq!(*span, layouter[handle].size, "{name}");
        let fields = members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize)).collect();
        (*span as usize, fields)
    }

    fn named(fields: &[(&str, usize)]) -> Vec<(String, usize)> {
        fields.iter().map(|&(name, offset)| (name.to_string(), offset)).collect()
    }

    /// The shaders parse and validate (without a device), and WGSL lays `Params` and
    /// `LightParams` out as Rust does: a field added, moved or retyped on one side
    /// only fails here.
    #[test]
    fn the_shaders_validate_and_agree_with_the_host_on_params() {
        let (module, layouter) = validated(&shader_source());
        assert_eq!(layout(&module, &layouter, "Params"), (size_of::<Params>(), named(Params::FIELDS)));
        assert_eq!(size_of::<Params>(), 64);
        let (module, layouter) = validated(&light_shader_source());
        assert_eq!(layout(&module, &layouter, "LightParams"), (size_of::<LightParams>(), named(LightParams::FIELDS)));
        assert_eq!(size_of::<LightParams>(), 112);
    }

    /// The blocks the runtime fills on the CPU have the layout the shaders read:
    /// `GpuLight` as `shade.wgsl`'s `Light`, `GpuSky` as `light.wgsl`'s `Sky`.
    #[test]
    fn the_runtime_blocks_are_the_shaders_structs() {
        use nbf_runtime::{GpuLight, GpuSky};
        let (module, layouter) = validated(&shader_source());
        let light = named(&[
            ("energy_over_pi", 0),
            ("latent", core::mem::offset_of!(GpuLight, latent)),
            ("first_layer", core::mem::offset_of!(GpuLight, first_layer)),
        ]);
        assert_eq!(layout(&module, &layouter, "Light"), (GpuLight::SIZE, light));
        let (module, layouter) = validated(&light_shader_source());
        let sky = named(&[
            ("channels", 0),
            ("sun_direction", core::mem::offset_of!(GpuSky, sun_direction)),
            ("ground", core::mem::offset_of!(GpuSky, ground)),
            ("sun_texel", core::mem::offset_of!(GpuSky, sun_texel)),
        ]);
        assert_eq!(layout(&module, &layouter, "Sky"), (GpuSky::SIZE, sky));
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
