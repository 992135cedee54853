//! Every way a blob can be wrong, each with its own variant and a message a person can act on.

use core::fmt;

use crate::section::SectionKey;

/// Why a blob was rejected (reader) or could not be written (writer).
///
/// Section positions are indices into the section table; `SectionKey`s name the
/// tensor a model expected (for example `dpi.weight[1]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FormatError {
    /// The buffer is shorter than the 64-byte fixed header.
    TooShortForHeader {
        /// Bytes available.
        len: usize,
    },
    /// The buffer does not start at an address aligned as the reader needs.
    MisalignedBuffer {
        /// Alignment required, in bytes.
        required: usize,
        /// The buffer's address modulo `required`.
        remainder: usize,
    },
    /// The first 8 bytes are not the nbf magic: this is not an nbf blob.
    BadMagic,
    /// The major version is one this reader does not know.
    UnsupportedMajorVersion {
        /// Major version found.
        found: u16,
        /// Major version this reader implements.
        supported: u16,
    },
    /// The header's total length differs from the buffer's length.
    LengthMismatch {
        /// Length the header declares.
        declared: u64,
        /// Length of the buffer given to the reader.
        actual: usize,
    },
    /// The stored CRC-32 differs from the one computed over the blob: corrupted bytes.
    ChecksumMismatch {
        /// Checksum in the header.
        stored: u32,
        /// Checksum of the bytes.
        computed: u32,
    },
    /// A must-understand flag (bits 0..16) that this reader does not know is set.
    UnknownRequiredFlags {
        /// The unknown bits.
        flags: u32,
    },
    /// A reserved byte of the header or of a section entry is not zero.
    ReservedNotZero {
        /// Offset of the byte from the start of the blob.
        offset: usize,
    },
    /// More sections than the format allows.
    TooManySections {
        /// Section count in the header.
        count: u32,
        /// The limit.
        max: u32,
    },
    /// The metadata record is larger than the format allows.
    MetadataTooLarge {
        /// Declared metadata length.
        len: u32,
        /// The limit.
        max: u32,
    },
    /// The section table and metadata do not fit in the blob.
    TableOutOfBounds,
    /// A section's dtype code is not one of the format's dtypes.
    UnknownDtype {
        /// Position in the section table.
        section: u32,
        /// The code found.
        code: u8,
    },
    /// A section's rank is 0 or above the limit, or a dimension is 0 (or unused dimensions are not 0).
    BadShape {
        /// Position in the section table.
        section: u32,
    },
    /// A section's byte length is not `product(shape) * dtype size`.
    SectionLengthMismatch {
        /// Position in the section table.
        section: u32,
        /// Bytes the shape needs.
        expected: u64,
        /// Bytes the table declares.
        declared: u64,
    },
    /// A section's offset is not a multiple of the section alignment.
    SectionMisaligned {
        /// Position in the section table.
        section: u32,
        /// Its offset.
        offset: u64,
    },
    /// A section starts before the end of the table and metadata, or ends past the blob.
    SectionOutOfBounds {
        /// Position in the section table.
        section: u32,
    },
    /// A section starts before the previous one ends (sections are stored in increasing offset order).
    SectionsOverlap {
        /// Position of the earlier section in the table.
        previous: u32,
        /// Position of the section that overlaps it.
        section: u32,
    },
    /// Two sections carry the same (kind, index, role).
    DuplicateSection {
        /// The repeated key.
        key: SectionKey,
    },
    /// A byte outside the header, table, metadata and sections is not zero: the
    /// padding FORMAT.md requires to be zero, so that a gap carries no hidden bytes.
    PaddingNotZero {
        /// Offset of the byte from the start of the blob.
        offset: u64,
    },
    /// A floating point value (weight, bias, scale, position) is NaN or infinite.
    NonFiniteValue {
        /// Position in the section table.
        section: u32,
        /// Element index within the section.
        element: u64,
    },
    /// The metadata record is not valid postcard for this version's `Metadata`.
    MetadataInvalid,
    /// The metadata record decodes but leaves bytes unread.
    MetadataTrailingBytes {
        /// Bytes left over.
        unused: usize,
    },
    /// The metadata contradicts itself or the format's limits.
    InconsistentMetadata {
        /// What is wrong.
        what: &'static str,
    },
    /// A network's layer widths do not fit together.
    BadNetwork {
        /// Which network: "light encoder", "dpi" or "transfer encoder".
        network: &'static str,
        /// What is wrong.
        problem: &'static str,
    },
    /// A section the model needs is absent.
    MissingSection {
        /// The tensor expected.
        key: SectionKey,
    },
    /// A section of a known kind that this model has no place for.
    UnexpectedSection {
        /// The tensor found.
        key: SectionKey,
    },
    /// A section's dtype is not allowed for its kind.
    WrongDtype {
        /// The tensor.
        key: SectionKey,
    },
    /// A section's shape differs from the one the metadata implies.
    WrongShape {
        /// The tensor.
        key: SectionKey,
        /// Shape the metadata implies (unused dimensions 0).
        expected: [u32; 4],
        /// Shape found.
        found: [u32; 4],
    },
    /// A quantization scale is not finite and positive.
    BadScale {
        /// The scale tensor.
        key: SectionKey,
        /// Channel whose scale is bad.
        channel: u32,
    },
    /// Coded latents (1.2) whose code widths, codebook or flag do not fit together.
    BadCodes {
        /// What is wrong.
        problem: &'static str,
    },
    /// A wavelet light encoder's support (1.4) that does not fit its flag, its layer
    /// or the map.
    BadSupport {
        /// What is wrong.
        problem: &'static str,
    },
    /// The writer was asked for something the format cannot hold.
    Unrepresentable {
        /// What.
        what: &'static str,
    },
}

impl fmt::Display for FormatError {
    // Over 80 lines: one arm per error, in the enum's order, so that the messages stay
    // in one place, where they are read against the variants they explain.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use FormatError::*;
        match *self {
            TooShortForHeader { len } => {
                write!(f, "{len} bytes is too short for the 64-byte nbf header (truncated file?)")
            }
            MisalignedBuffer { required, remainder } => write!(
                f,
                "the buffer's address is {remainder} bytes past a {required}-byte boundary; \
                 load the blob into an aligned buffer (nbf_format::AlignedBytes)"
            ),
            BadMagic => write!(f, "not an nbf blob: the file does not start with the nbf magic"),
            UnsupportedMajorVersion { found, supported } => write!(
                f,
                "blob format major version {found} is not supported by this reader (it reads version {supported}.x)"
            ),
            LengthMismatch { declared, actual } => write!(
                f,
                "the header declares {declared} bytes but {actual} bytes were given (truncated or padded file)"
            ),
            ChecksumMismatch { stored, computed } => {
                write!(f, "checksum mismatch: stored {stored:#010x}, computed {computed:#010x}; the file is corrupted")
            }
            UnknownRequiredFlags { flags } => {
                write!(f, "the blob needs features this reader does not have (flags {flags:#06x})")
            }
            ReservedNotZero { offset } => write!(f, "reserved byte at offset {offset} is not zero"),
            TooManySections { count, max } => {
                write!(f, "{count} sections exceed the limit of {max}")
            }
            MetadataTooLarge { len, max } => {
                write!(f, "metadata of {len} bytes exceeds the limit of {max}")
            }
            TableOutOfBounds => write!(f, "the section table and metadata run past the end of the blob"),
            UnknownDtype { section, code } => {
                write!(f, "section #{section} has unknown dtype code {code}")
            }
            BadShape { section } => write!(
                f,
                "section #{section} has a bad shape (rank must be 1..=4, used dimensions non-zero, unused ones zero)"
            ),
            SectionLengthMismatch { section, expected, declared } => {
                write!(f, "section #{section} declares {declared} bytes but its shape and dtype need {expected}")
            }
            SectionMisaligned { section, offset } => {
                write!(f, "section #{section} starts at offset {offset}, which is not a multiple of 64")
            }
            SectionOutOfBounds { section } => write!(
                f,
                "section #{section} lies outside the data area (before the end of the metadata or past the end of the blob)"
            ),
            SectionsOverlap { previous, section } => write!(
                f,
                "section #{section} starts before section #{previous} ends (sections must be in increasing offset order without overlap)"
            ),
            DuplicateSection { key } => write!(f, "section {key} appears more than once"),
            PaddingNotZero { offset } => write!(f, "padding byte at offset {offset} is not zero"),
            NonFiniteValue { section, element } => {
                write!(f, "section #{section} element {element} is NaN or infinite")
            }
            MetadataInvalid => write!(f, "the metadata record is not valid (postcard decode failed)"),
            MetadataTrailingBytes { unused } => {
                write!(f, "the metadata record has {unused} unread bytes after it")
            }
            InconsistentMetadata { what } => write!(f, "inconsistent metadata: {what}"),
            BadNetwork { network, problem } => write!(f, "bad {network} network in the metadata: {problem}"),
            MissingSection { key } => write!(f, "required section {key} is missing"),
            UnexpectedSection { key } => {
                write!(f, "section {key} does not belong to this model")
            }
            WrongDtype { key } => write!(f, "section {key} has a dtype not allowed for it"),
            WrongShape { key, expected, found } => {
                write!(f, "section {key} has shape {} but the metadata implies {}", Shape(found), Shape(expected))
            }
            BadScale { key, channel } => {
                write!(f, "quantization scale {key} of channel {channel} is not finite and positive")
            }
            BadCodes { problem } => write!(f, "bad coded transfer latents: {problem}"),
            BadSupport { problem } => write!(f, "bad wavelet light encoder: {problem}"),
            Unrepresentable { what } => write!(f, "cannot write blob: {what}"),
        }
    }
}

impl core::error::Error for FormatError {}

/// Prints a shape as `[a, b]`, leaving out unused (zero) dimensions.
struct Shape([u32; 4]);

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, d) in self.0.iter().take_while(|&&d| d != 0).enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{d}")?;
        }
        f.write_str("]")
    }
}
