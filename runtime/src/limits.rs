//! The runtime's limits: what its fixed-capacity memory holds. The trainer checks a
//! configuration against them, the GPU block (`gpu.rs`) and the shader are sized by
//! them.

/// The widest DPI layer this runtime evaluates (fixed-capacity scratch).
pub const MAX_HIDDEN: usize = 256;
/// The largest latent size D of a model without DPI layers (`y = z_L . z_T`).
pub const MAX_LATENT: usize = 1024;
/// The largest latent size D of a model with a DPI network.
pub const MAX_DPI_LATENT: usize = 256;
/// The widest hidden layer of the light encoder.
pub const MAX_ENCODER_WIDTH: usize = 1024;
