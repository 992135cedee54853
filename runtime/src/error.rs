//! Runtime errors: wrong arguments and unsupported models, never panics.

use core::fmt;

use nbf_format::FormatError;

/// Why a runtime call failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Error {
    /// The blob is invalid.
    Format(FormatError),
    /// The model is valid but beyond this runtime's fixed capacities.
    Unsupported {
        /// What exceeds which limit.
        what: &'static str,
    },
    /// A buffer has the wrong number of elements.
    WrongLength {
        /// Elements expected.
        expected: usize,
        /// Elements given.
        actual: usize,
    },
    /// The vertex range runs past the model's vertices.
    VertexRange {
        /// First vertex asked for.
        first: u32,
        /// Vertices asked for.
        count: usize,
        /// Vertices in the model.
        vertex_count: u32,
    },
    /// An environment texel is NaN or infinite.
    NonFiniteTexel {
        /// Its index.
        index: usize,
    },
    /// A light encoded by another model (or another parse of the same blob) was passed in.
    LightMismatch,
    /// An argument is outside its documented range.
    OutOfRange {
        /// Which argument and its range.
        what: &'static str,
    },
    /// Finite inputs whose result would not be finite in f32 (an environment too
    /// bright, or weights too large): refused rather than returned as NaN or infinity.
    Overflow {
        /// What would overflow.
        what: &'static str,
    },
    /// The requested kernel needs CPU features this machine lacks.
    KernelUnavailable,
}

impl From<FormatError> for Error {
    fn from(e: FormatError) -> Self {
        Self::Format(e)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Format(e) => write!(f, "invalid blob: {e}"),
            Error::Unsupported { what } => write!(f, "model not supported by this runtime: {what}"),
            Error::WrongLength { expected, actual } => {
                write!(f, "buffer has {actual} elements where {expected} are needed")
            }
            Error::VertexRange { first, count, vertex_count } => {
                write!(f, "vertices {first}..{first}+{count} run past the model's {vertex_count} vertices")
            }
            Error::NonFiniteTexel { index } => write!(f, "environment texel {index} is NaN or infinite"),
            Error::LightMismatch => write!(f, "the light was encoded by a different model"),
            Error::OutOfRange { what } => write!(f, "argument out of range: {what}"),
            Error::Overflow { what } => write!(f, "the result would overflow f32: {what}"),
            Error::KernelUnavailable => write!(f, "the requested kernel needs CPU features this machine lacks"),
        }
    }
}

impl core::error::Error for Error {}
