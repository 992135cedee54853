//! The section table: what each stored tensor is, its dtype and its shape.

use core::fmt;

/// Bytes of one section table entry.
pub const ENTRY_LEN: usize = 48;
/// Every section starts at a multiple of this many bytes from the start of the blob,
/// so that a 64-byte aligned buffer gives cache-line and SIMD aligned tensors.
pub const SECTION_ALIGN: usize = 64;
/// The largest rank of a section.
pub const MAX_RANK: usize = 4;

/// The dtype table: one line per element type, from which [`Dtype`] (a code table, see
/// `code_table!`, with each element's size) and [`Values`] (a section's elements,
/// typed) are made. A new dtype is a
/// new line here, a `MatrixData` variant if weights may use it (`model.rs`), a kernel
/// arm in the runtime and a `TensorBuf::weights` arm in the writer; FORMAT.md's
/// "Compatibility" says which version and flag it needs.
macro_rules! dtypes {
    ($($(#[$doc:meta])* $variant:ident = $code:literal, $ty:ty, $name:literal;)+) => {
        crate::code_table! {
            /// Element type of a section (or of a data file's array).
            pub enum Dtype: u8 {
                $($(#[$doc])* $variant = $code, $name;)+
            }
        }

        impl Dtype {
            /// Bytes per element.
            pub const fn size(self) -> usize {
                match self {
                    $(Self::$variant => core::mem::size_of::<$ty>(),)+
                }
            }
        }

        /// A section's elements, typed by its dtype.
        #[derive(Debug, Clone, Copy)]
        pub enum Values<'a> {
            $($(#[$doc])* $variant(&'a [$ty]),)+
        }

        impl<'a> Values<'a> {
            /// `bytes` as elements of `dtype`; `None` when misaligned or of a length
            /// that is not a whole number of elements.
            pub fn cast(dtype: Dtype, bytes: &'a [u8]) -> Option<Self> {
                Some(match dtype {
                    $(Dtype::$variant => Self::$variant(bytemuck::try_cast_slice(bytes).ok()?),)+
                })
            }

            /// The dtype of these elements.
            pub const fn dtype(&self) -> Dtype {
                match self {
                    $(Self::$variant(_) => Dtype::$variant,)+
                }
            }
        }
    };
}

dtypes! {
    /// IEEE 754 binary32, little endian.
    F32 = 1, f32, "f32";
    /// IEEE 754 binary16, little endian.
    F16 = 2, half::f16, "f16";
    /// Two's complement signed byte; real values come from the companion scale and zero point.
    I8 = 3, i8, "i8";
    /// Unsigned byte (1.2): bit-packed codes, decoded through the companion code
    /// widths and codebook (FORMAT.md, "Coded latents").
    U8 = 4, u8, "u8";
    /// Unsigned 32-bit integer, little endian: the trainer's data files (triangles,
    /// cluster indices); no section of a blob holds it.
    U32 = 5, u32, "u32";
    /// Unsigned 16-bit integer, little endian (1.4): the coefficient indices of a
    /// wavelet light encoder's support.
    U16 = 6, u16, "u16";
}

impl Dtype {
    /// The dtypes a network's weights may be stored in.
    pub const WEIGHTS: &[Dtype] = &[Dtype::F32, Dtype::F16, Dtype::I8];

    /// The dtypes a blob's sections may hold; u32 is the trainer's data files' alone.
    pub const IN_BLOBS: &[Dtype] = &[Dtype::F32, Dtype::F16, Dtype::I8, Dtype::U8, Dtype::U16];

    /// The dtype of this name (`"f16"`), as in FORMAT.md.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|d| d.name() == name)
    }
}

crate::code_table! {
    /// What a section holds. Codes not listed are unknown kinds, which readers skip
    /// (a newer minor version may add optional sections).
    pub enum SectionKind: u16 {
        /// Weight matrix `[outputs, inputs]` of light (environment) encoder layer `index`.
        LightEncoderWeight = 1, "light_encoder.weight";
        /// Bias `[outputs]` of light encoder layer `index`.
        LightEncoderBias = 2, "light_encoder.bias";
        /// Weight matrix `[outputs, inputs]` of DPI layer `index`.
        DpiWeight = 3, "dpi.weight";
        /// Bias `[outputs]` of DPI layer `index`.
        DpiBias = 4, "dpi.bias";
        /// Per-vertex transfer latents `[vertex_count, latent_dim]`.
        TransferLatents = 5, "transfer_latents";
        /// Weight matrix of transfer encoder layer `index` (optional, separate models only).
        TransferEncoderWeight = 6, "transfer_encoder.weight";
        /// Bias of transfer encoder layer `index`.
        TransferEncoderBias = 7, "transfer_encoder.bias";
        /// Vertex positions `[vertex_count, 3]`, f32 (optional).
        VertexPositions = 8, "vertex_positions";
    }
}

crate::code_table! {
    /// Which part of a tensor a section holds: the values, or the quantization
    /// parameters of an int8 tensor with the same kind and index.
    pub enum Role: u8 {
        /// The tensor's values.
        Data = 0, "data";
        /// f32 scales, one per channel of the quantization axis.
        Scale = 1, "scale";
        /// i8 zero points, one per channel of the quantization axis.
        ZeroPoint = 2, "zero point";
        /// u8 code widths in bits, one per latent dimension, of coded (u8) latents (1.2).
        CodeWidths = 3, "code widths";
        /// f32 codebook of coded latents: dimension k's `2^width_k` values, in order (1.2).
        Codebook = 4, "codebook";
        /// u16 `[blocks, K]` Haar coefficient indices the first light encoder layer
        /// reads, one row per block of its outputs (1.4).
        Support = 5, "support";
    }
}

/// Identifies a section: (kind, index, role). Unique within a blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SectionKey {
    /// Kind code (see [`SectionKind`]).
    pub kind: u16,
    /// Layer index for network tensors, 0 otherwise.
    pub index: u16,
    /// Role code (see [`Role`]).
    pub role: u8,
}

impl SectionKey {
    /// The key of a known kind.
    pub const fn new(kind: SectionKind, index: u16, role: Role) -> Self {
        Self { kind: kind as u16, index, role: role as u8 }
    }
}

impl fmt::Display for SectionKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match SectionKind::from_code(self.kind) {
            Some(kind) => f.write_str(kind.name())?,
            None => write!(f, "kind#{}", self.kind)?,
        }
        write!(f, "[{}]", self.index)?;
        match Role::from_code(self.role) {
            Some(Role::Data) => Ok(()),
            Some(role) => write!(f, " {}", role.name()),
            None => write!(f, " role#{}", self.role),
        }
    }
}

/// One decoded, validated section table entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SectionInfo {
    /// Its key.
    pub key: SectionKey,
    /// Element type.
    pub dtype: Dtype,
    /// Shape; dimensions past `rank` are 0.
    pub shape: [u32; MAX_RANK],
    /// Number of used dimensions, 1..=4.
    pub rank: u8,
    /// Byte offset from the start of the blob (multiple of 64).
    pub offset: u64,
    /// Byte length.
    pub len: u64,
}

impl SectionInfo {
    /// Number of elements.
    pub fn element_count(&self) -> u64 {
        self.shape.iter().take(usize::from(self.rank)).map(|&d| u64::from(d)).product()
    }
}
