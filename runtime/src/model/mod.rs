//! The API engines call: parse a blob once, encode a light per lighting change, shade
//! vertex ranges (from any number of threads) with caller-owned buffers.
//!
//! This module holds the model and its limits and the working memory both steps use;
//! `light` encodes a light, `shade` shades vertices under it.

mod light;
mod shade;

pub use light::{Light, light_encoder_input};
pub(crate) use shade::check_radiance;
pub use shade::radiance_scale;

use nbf_format::{Blob, DpiHead, ModelKind};

use crate::error::Error;
use crate::kernel::{BLOCK3, Kernel};
use crate::limits::{MAX_DPI_LATENT, MAX_ENCODER_WIDTH, MAX_HIDDEN, MAX_LATENT};
use crate::network::PANEL_ROWS;

/// A validated model, borrowing its tensors from the blob's bytes.
#[derive(Debug, Clone)]
pub struct Model<'a> {
    blob: Blob<'a>,
    id: u32,
}

/// The model id of a light no model encoded.
const NO_MODEL: u32 = 0;

/// A new id for every parsed model, so that a light is bound to the parse that
/// encoded it (not merely to blob bytes with the same checksum).
#[cfg(target_has_atomic = "32")]
fn model_id(_checksum: u32) -> u32 {
    use core::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(1);
    // 0 is NO_MODEL; after 2^32 parses ids repeat, which only weakens the check.
    loop {
        let id = NEXT.fetch_add(1, Ordering::Relaxed);
        if id != NO_MODEL {
            return id;
        }
    }
}

/// Targets without 32-bit atomics bind lights to the blob's checksum instead.
#[cfg(not(target_has_atomic = "32"))]
fn model_id(checksum: u32) -> u32 {
    checksum.max(1) // 0 is NO_MODEL
}

/// Working memory of `encode_light_into` and `shade_with`: activations of one block
/// of vertices (or of the light encoder) and a weight panel. About 110 KB: engines
/// with small stacks keep it on the heap or in a static, one per thread.
/// [`Model::shade`] and [`Model::encode_light`] make their own on the stack.
#[derive(Clone)]
pub struct Scratch {
    kernel: Kernel,
    a: [f32; MAX_HIDDEN * BLOCK3],
    b: [f32; MAX_HIDDEN * BLOCK3],
    panel: [f32; PANEL_ROWS * MAX_HIDDEN],
    row: [f32; MAX_LATENT],
    /// The N whose solid angles' table `b` holds after the light encoder's
    /// activations, 0 for none: a light update per frame makes it once, shading
    /// overwrites it.
    solid_angles_of: u32,
}

impl Scratch {
    /// Scratch that runs the fastest kernel this CPU supports.
    pub fn new() -> Self {
        Self::for_kernel(Kernel::best())
    }

    /// Scratch that runs `kernel`, if this CPU supports it.
    ///
    /// # Errors
    ///
    /// [`Error::KernelUnavailable`] when this CPU lacks the features `kernel` needs.
    pub fn with_kernel(kernel: Kernel) -> Result<Self, Error> {
        if kernel.is_available() { Ok(Self::for_kernel(kernel)) } else { Err(Error::KernelUnavailable) }
    }

    /// Bytes of one scratch, for callers that size their own memory.
    pub const SIZE: usize = core::mem::size_of::<Self>();

    #[inline]
    fn for_kernel(kernel: Kernel) -> Self {
        Self {
            kernel,
            a: [0.0; MAX_HIDDEN * BLOCK3],
            b: [0.0; MAX_HIDDEN * BLOCK3],
            panel: [0.0; PANEL_ROWS * MAX_HIDDEN],
            row: [0.0; MAX_LATENT],
            solid_angles_of: 0,
        }
    }

    /// Runs `kernel` from now on, if this CPU supports it (for a scratch made by
    /// `bytemuck::Zeroable`, which runs the portable kernel).
    ///
    /// # Errors
    ///
    /// [`Error::KernelUnavailable`] when this CPU lacks the features `kernel` needs;
    /// the scratch keeps its kernel.
    pub fn use_kernel(&mut self, kernel: Kernel) -> Result<(), Error> {
        if !kernel.is_available() {
            return Err(Error::KernelUnavailable);
        }
        self.kernel = kernel;
        Ok(())
    }

    /// The kernel it runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Scratch").field("kernel", &self.kernel).finish_non_exhaustive()
    }
}

// SAFETY: f32 arrays, a u32 and a Kernel, which is repr(u8) with Portable = 0: all
// zero is a valid Scratch that runs the portable kernel (`use_kernel` picks another)
// and holds no table.
#[allow(unsafe_code)]
unsafe impl bytemuck::Zeroable for Scratch {}

fn unsupported(what: &'static str) -> Error {
    Error::Unsupported { what }
}

impl<'a> Model<'a> {
    /// Validates the blob (see `nbf_format::Blob::parse`) and this runtime's limits.
    ///
    /// # Errors
    ///
    /// [`Error::Format`] when the blob is invalid; [`Error::Unsupported`] when it is
    /// valid but beyond this runtime's fixed capacities (latent or layer widths;
    /// runtime/README.md lists them).
    pub fn parse(bytes: &'a [u8]) -> Result<Self, Error> {
        let blob = Blob::parse(bytes)?;
        let m = blob.metadata();
        if m.latent_dim as usize > MAX_LATENT {
            return Err(unsupported("latent_dim above 1024"));
        }
        if !m.dpi.is_empty() && m.latent_dim as usize > MAX_DPI_LATENT {
            return Err(unsupported("latent_dim above 256 with a DPI network"));
        }
        if m.dpi.iter().any(|l| l.outputs as usize > MAX_HIDDEN) {
            return Err(unsupported("a DPI layer wider than 256"));
        }
        if m.light_encoder.iter().any(|l| l.outputs as usize > MAX_ENCODER_WIDTH) {
            return Err(unsupported("a light encoder layer wider than 1024"));
        }
        if blob.light_latent_dim() > MAX_LATENT {
            return Err(unsupported("a light latent of more than 1024 values"));
        }
        let id = model_id(blob.container().header().checksum);
        Ok(Self { blob, id })
    }

    /// The validated blob underneath.
    pub fn blob(&self) -> &Blob<'a> {
        &self.blob
    }

    /// Vertices the model shades.
    pub fn vertex_count(&self) -> u32 {
        self.blob.metadata().vertex_count
    }

    /// Side N of the octahedral environment map `encode_light` takes.
    pub fn resolution(&self) -> u32 {
        self.blob.metadata().resolution
    }

    /// Latent size D.
    pub fn latent_dim(&self) -> usize {
        self.blob.metadata().latent_dim as usize
    }

    /// Separate or shared representation networks.
    pub fn kind(&self) -> ModelKind {
        self.blob.metadata().model_kind
    }

    /// How `y` is made: the dot product alone (a dot product per vertex and channel,
    /// nothing else to evaluate), a DPI network with or without the dot product, or a
    /// feature head (its network evaluated once per vertex for the three channels).
    pub fn head(&self) -> DpiHead<()> {
        self.blob.dpi_head().kind()
    }

    /// Width of the light half of the first DPI layer that a [`Light`] holds: 0 without
    /// DPI layers and for a feature head, whose network never sees the light.
    fn first_layer_width(&self) -> usize {
        match self.blob.dpi_head() {
            DpiHead::DotProduct | DpiHead::FeatureHead(_) => 0,
            DpiHead::Network(dpi) | DpiHead::NetworkPlusDotProduct(dpi) => dpi.first().map_or(0, |l| l.weight.rows),
        }
    }

    fn first_dpi_layer(&self) -> Result<&nbf_format::DenseLayer<'a>, Error> {
        self.blob.dpi().first().ok_or(unsupported("empty DPI network"))
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums: vectorizes, and is the same on every machine.
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}
