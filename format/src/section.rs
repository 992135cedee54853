//! The section table: what each stored tensor is, its dtype and its shape.

use core::fmt;

/// Bytes of one section table entry.
pub const ENTRY_LEN: usize = 48;
/// Every section starts at a multiple of this many bytes from the start of the blob,
/// so that a 64-byte aligned buffer gives cache-line and SIMD aligned tensors.
pub const SECTION_ALIGN: usize = 64;
/// The largest rank of a section.
pub const MAX_RANK: usize = 4;

/// The dtype table: one line per element type, from which [`Dtype`] (its code, size
/// and name) and [`Values`] (a section's elements, typed) are made. A new dtype is a
/// new line here, a `MatrixData` variant if weights may use it (`model.rs`), a kernel
/// arm in the runtime and a `TensorBuf::weights` arm in the writer; FORMAT.md's
/// "Compatibility" says which version and flag it needs.
macro_rules! dtypes {
    ($($(#[$doc:meta])* $variant:ident = $code:literal, $ty:ty, $name:literal;)+) => {
        /// Element type of a section.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum Dtype {
            $($(#[$doc])* $variant = $code,)+
        }

        impl Dtype {
            /// Every dtype, in code order.
            pub const ALL: &[Dtype] = &[$(Self::$variant),+];

            /// Decodes a dtype code.
            pub const fn from_code(code: u8) -> Option<Self> {
                match code {
                    $($code => Some(Self::$variant),)+
                    _ => None,
                }
            }

            /// Bytes per element.
            pub const fn size(self) -> usize {
                match self {
                    $(Self::$variant => core::mem::size_of::<$ty>(),)+
                }
            }

            /// Lower-case name, as in FORMAT.md.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)+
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
}

impl Dtype {
    /// The dtypes a network's weights may be stored in.
    pub const WEIGHTS: &[Dtype] = &[Dtype::F32, Dtype::F16, Dtype::I8];

    /// The dtype of this name (`"f16"`), as in FORMAT.md.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|d| d.name() == name)
    }
}

/// What a section holds. Codes not listed are unknown kinds, which readers skip
/// (a newer minor version may add optional sections).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum SectionKind {
    /// Weight matrix `[outputs, inputs]` of light (environment) encoder layer `index`.
    LightEncoderWeight = 1,
    /// Bias `[outputs]` of light encoder layer `index`.
    LightEncoderBias = 2,
    /// Weight matrix `[outputs, inputs]` of DPI layer `index`.
    DpiWeight = 3,
    /// Bias `[outputs]` of DPI layer `index`.
    DpiBias = 4,
    /// Per-vertex transfer latents `[vertex_count, latent_dim]`.
    TransferLatents = 5,
    /// Weight matrix of transfer encoder layer `index` (optional, separate models only).
    TransferEncoderWeight = 6,
    /// Bias of transfer encoder layer `index`.
    TransferEncoderBias = 7,
    /// Vertex positions `[vertex_count, 3]`, f32 (optional).
    VertexPositions = 8,
}

impl SectionKind {
    /// Decodes a kind code; `None` for kinds this version does not know.
    pub const fn from_code(code: u16) -> Option<Self> {
        Some(match code {
            1 => Self::LightEncoderWeight,
            2 => Self::LightEncoderBias,
            3 => Self::DpiWeight,
            4 => Self::DpiBias,
            5 => Self::TransferLatents,
            6 => Self::TransferEncoderWeight,
            7 => Self::TransferEncoderBias,
            8 => Self::VertexPositions,
            _ => return None,
        })
    }

    /// Name used in messages and FORMAT.md.
    pub const fn name(self) -> &'static str {
        match self {
            Self::LightEncoderWeight => "light_encoder.weight",
            Self::LightEncoderBias => "light_encoder.bias",
            Self::DpiWeight => "dpi.weight",
            Self::DpiBias => "dpi.bias",
            Self::TransferLatents => "transfer_latents",
            Self::TransferEncoderWeight => "transfer_encoder.weight",
            Self::TransferEncoderBias => "transfer_encoder.bias",
            Self::VertexPositions => "vertex_positions",
        }
    }
}

/// Which part of a tensor a section holds: the values, or the quantization
/// parameters of an int8 tensor with the same kind and index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Role {
    /// The tensor's values.
    Data = 0,
    /// f32 scales, one per channel of the quantization axis.
    Scale = 1,
    /// i8 zero points, one per channel of the quantization axis.
    ZeroPoint = 2,
    /// u8 code widths in bits, one per latent dimension, of coded (u8) latents (1.2).
    CodeWidths = 3,
    /// f32 codebook of coded latents: dimension k's `2^width_k` values, in order (1.2).
    Codebook = 4,
}

impl Role {
    /// Decodes a role code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Data),
            1 => Some(Self::Scale),
            2 => Some(Self::ZeroPoint),
            3 => Some(Self::CodeWidths),
            4 => Some(Self::Codebook),
            _ => None,
        }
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
            Some(Role::Scale) => f.write_str(" scale"),
            Some(Role::ZeroPoint) => f.write_str(" zero point"),
            Some(Role::CodeWidths) => f.write_str(" code widths"),
            Some(Role::Codebook) => f.write_str(" codebook"),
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
