//! The generic layer of a blob: fixed header, checksum, section table and bounds.
//!
//! It knows nothing about networks; [`crate::Blob`] builds the model on top of it.
//! Everything here is checked before a single section byte is handed out.

use crate::error::FormatError;
use crate::layout::{self, U16Le, U32Le, U64Le};
pub use crate::section::Values;
use crate::section::{Dtype, ENTRY_LEN, MAX_RANK, SECTION_ALIGN, SectionInfo, SectionKey};

/// The first 8 bytes of every blob. Like PNG's: a non-ASCII first byte, CR LF and
/// SUB (0x1a) catch text-mode transfers and `type` on DOS.
pub const MAGIC: [u8; 8] = *b"\x89NBF\r\n\x1a\n";
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 64;
/// The major version this crate reads and writes.
pub const MAJOR_VERSION: u16 = 1;
/// The newest minor version this crate writes (1.1: [`FLAG_DOT_PRODUCT`]; 1.2:
/// [`FLAG_CODED_LATENTS`] and a DPI network of no layers; 1.3: [`FLAG_FEATURE_HEAD`];
/// 1.4: [`FLAG_WAVELET_LIGHT`]).
/// A writer stamps the lowest minor whose features the blob uses, so 1.0 blobs stay 1.0.
pub const MINOR_VERSION: u16 = 4;
/// The most sections one blob may hold.
pub const MAX_SECTIONS: u32 = 256;
/// The largest metadata record, in bytes.
pub const MAX_METADATA_LEN: u32 = 4096;
/// Alignment the reader needs of the caller's buffer: that of the widest dtype (f32).
/// 64 is better (see [`crate::AlignedBytes`]); 4 is what correctness needs.
pub const BUFFER_ALIGN: usize = 4;
/// Flag bits 0..16 must be understood by a reader; bits 16..32 may be ignored.
pub const REQUIRED_FLAGS_MASK: u32 = 0x0000_ffff;
/// Must-understand flag (1.1): the DPI network's output is `y = MLP([z_L; z_T]) +
/// z_L . z_T`. A reader that ignored it would shade wrongly, so it is required.
pub const FLAG_DOT_PRODUCT: u32 = 1;
/// Must-understand flag (1.2): the transfer latents are bit-packed codes, one
/// codebook per dimension (FORMAT.md, "Coded latents"), not a matrix.
pub const FLAG_CODED_LATENTS: u32 = 2;
/// Must-understand flag (1.3): the DPI network reads the transfer latent alone and
/// outputs `H` features `f`; the light encoder outputs `D + H + 1` values and
/// `y = z_L[..D] . z_T + z_L[D..D + H] . f + z_L[D + H]` (FORMAT.md, "The networks").
/// The light's part of the integral stays linear, its network runs once per vertex
/// for all three channels.
pub const FLAG_FEATURE_HEAD: u32 = 4;
/// Must-understand flag (1.4): the light encoder's first layer reads the light's
/// tiled Haar coefficients at a support, one per block of its outputs, not its
/// texels (FORMAT.md, "Wavelet light encoder"): a compact light side at large N.
pub const FLAG_WAVELET_LIGHT: u32 = 8;
/// Required flags this version knows.
pub const KNOWN_REQUIRED_FLAGS: u32 = FLAG_DOT_PRODUCT | FLAG_CODED_LATENTS | FLAG_FEATURE_HEAD | FLAG_WAVELET_LIGHT;

/// The fixed header as stored (FORMAT.md, "Fixed header"), read and written whole by
/// the reader and the writer.
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct RawHeader {
    pub(crate) magic: [u8; 8],
    pub(crate) major: U16Le,
    pub(crate) minor: U16Le,
    pub(crate) flags: U32Le,
    pub(crate) total_len: U64Le,
    pub(crate) checksum: U32Le,
    pub(crate) metadata_len: U32Le,
    pub(crate) section_count: U32Le,
    /// Zero (a later version may use them).
    pub(crate) reserved: [u8; 28],
}

/// A section table entry as stored (FORMAT.md, "Section table").
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct RawEntry {
    pub(crate) kind: U16Le,
    pub(crate) index: U16Le,
    pub(crate) role: u8,
    pub(crate) dtype: u8,
    pub(crate) rank: u8,
    /// Zero.
    pub(crate) reserved_byte: u8,
    pub(crate) offset: U64Le,
    pub(crate) len: U64Le,
    /// Dimensions past the rank are 0.
    pub(crate) shape: [U32Le; MAX_RANK],
    /// Zero.
    pub(crate) reserved: [u8; 8],
}

const _: () = assert!(core::mem::size_of::<RawHeader>() == HEADER_LEN);
const _: () = assert!(core::mem::size_of::<RawEntry>() == ENTRY_LEN);

/// Byte offset of the checksum field; the checksum covers everything but these 4 bytes.
pub(crate) const CHECKSUM_OFFSET: usize = core::mem::offset_of!(RawHeader, checksum);
const CHECKSUM: core::ops::Range<usize> = CHECKSUM_OFFSET..CHECKSUM_OFFSET + 4;

/// The decoded fixed header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Major version (1).
    pub major: u16,
    /// Minor version; a reader accepts any minor of its major.
    pub minor: u16,
    /// Flags; see FORMAT.md.
    pub flags: u32,
    /// Length of the whole blob in bytes.
    pub total_len: u64,
    /// CRC-32 of the blob without the checksum field.
    pub checksum: u32,
    /// Length of the postcard metadata record.
    pub metadata_len: u32,
    /// Entries in the section table.
    pub section_count: u32,
}

/// A blob whose header, checksum and section table have been validated.
#[derive(Debug, Clone, Copy)]
pub struct Container<'a> {
    bytes: &'a [u8],
    header: Header,
}

/// One validated section and its bytes, borrowed from the blob.
#[derive(Debug, Clone, Copy)]
pub struct Section<'a> {
    /// Position in the section table.
    pub position: u32,
    /// The table entry.
    pub info: SectionInfo,
    /// Exactly `info.len` bytes.
    pub bytes: &'a [u8],
}

impl<'a> Section<'a> {
    /// The elements, typed by the section's dtype.
    ///
    /// Infallible in practice: `Container::parse` checked the alignment and length;
    /// `None` would mean a bug in that check, never a panic.
    pub fn values(&self) -> Option<Values<'a>> {
        Values::cast(self.info.dtype, self.bytes)
    }
}

/// CRC-32 (IEEE) of `bytes` without the checksum field itself.
pub(crate) fn compute_checksum(bytes: &[u8]) -> u32 {
    layout::crc32_without(bytes, CHECKSUM)
}

/// Rounds `value` up to a multiple of [`SECTION_ALIGN`], `None` on overflow.
pub(crate) fn align_up(value: u64) -> Option<u64> {
    layout::align_up(value, SECTION_ALIGN as u64)
}

/// Where the section data area starts for this table and metadata size.
pub(crate) fn data_start(section_count: u32, metadata_len: u32) -> Option<u64> {
    let table = u64::from(section_count).checked_mul(ENTRY_LEN as u64)?;
    align_up((HEADER_LEN as u64).checked_add(table)?.checked_add(u64::from(metadata_len))?)
}

fn decode_header(bytes: &[u8]) -> Option<Header> {
    let raw: RawHeader = layout::read(bytes, 0)?;
    Some(Header {
        major: raw.major.get(),
        minor: raw.minor.get(),
        flags: raw.flags.get(),
        total_len: raw.total_len.get(),
        checksum: raw.checksum.get(),
        metadata_len: raw.metadata_len.get(),
        section_count: raw.section_count.get(),
    })
}

/// `ReservedNotZero` at the first non-zero byte of `bytes[range]`, `offset` bytes into
/// the blob.
fn check_zero(bytes: &[u8], range: core::ops::Range<usize>, offset: usize) -> Result<(), FormatError> {
    match layout::first_nonzero(bytes, range) {
        Some(at) => Err(FormatError::ReservedNotZero { offset: offset.saturating_add(at) }),
        None => Ok(()),
    }
}

/// Checks that `bytes[from..to]` is zero; `to` past the end is cut to the end (the
/// bounds were checked already, section by section).
fn check_padding(bytes: &[u8], from: u64, to: u64) -> Result<(), FormatError> {
    let end = usize::try_from(to).unwrap_or(usize::MAX).min(bytes.len());
    let start = usize::try_from(from).unwrap_or(usize::MAX).min(end);
    match bytes.get(start..end).and_then(|gap| gap.iter().position(|&b| b != 0)) {
        Some(i) => Err(FormatError::PaddingNotZero { offset: (start + i) as u64 }),
        None => Ok(()),
    }
}

impl<'a> Container<'a> {
    /// Validates the header, the checksum and every section table entry.
    ///
    /// # Errors
    ///
    /// The first [`FormatError`] found: too short for a header, another magic, major
    /// version or required flag, a buffer not 64-byte aligned, a length or checksum
    /// that does not match, metadata or a section table out of bounds, too many,
    /// duplicate or overlapping sections.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FormatError> {
        if bytes.len() < HEADER_LEN {
            return Err(FormatError::TooShortForHeader { len: bytes.len() });
        }
        if bytes.get(..MAGIC.len()) != Some(&MAGIC[..]) {
            return Err(FormatError::BadMagic);
        }
        let header = decode_header(bytes).ok_or(FormatError::TooShortForHeader { len: bytes.len() })?;
        if header.major != MAJOR_VERSION {
            return Err(FormatError::UnsupportedMajorVersion { found: header.major, supported: MAJOR_VERSION });
        }
        let remainder = bytes.as_ptr() as usize % BUFFER_ALIGN;
        if remainder != 0 {
            return Err(FormatError::MisalignedBuffer { required: BUFFER_ALIGN, remainder });
        }
        if u64::try_from(bytes.len()).ok() != Some(header.total_len) {
            return Err(FormatError::LengthMismatch { declared: header.total_len, actual: bytes.len() });
        }
        let computed = compute_checksum(bytes);
        if computed != header.checksum {
            return Err(FormatError::ChecksumMismatch { stored: header.checksum, computed });
        }
        let unknown = header.flags & REQUIRED_FLAGS_MASK & !KNOWN_REQUIRED_FLAGS;
        if unknown != 0 {
            return Err(FormatError::UnknownRequiredFlags { flags: unknown });
        }
        check_zero(bytes, core::mem::offset_of!(RawHeader, reserved)..HEADER_LEN, 0)?;
        if header.section_count > MAX_SECTIONS {
            return Err(FormatError::TooManySections { count: header.section_count, max: MAX_SECTIONS });
        }
        if header.metadata_len > MAX_METADATA_LEN {
            return Err(FormatError::MetadataTooLarge { len: header.metadata_len, max: MAX_METADATA_LEN });
        }
        let container = Self { bytes, header };
        container.metadata_range().ok_or(FormatError::TableOutOfBounds)?;
        let data_start = data_start(header.section_count, header.metadata_len).ok_or(FormatError::TableOutOfBounds)?;
        let metadata_end = container.metadata_range().map_or(0, |r| r.end as u64);
        // Every byte not in the header, table, metadata or a section is padding, and zero.
        let mut unchecked_from = metadata_end;
        let mut previous_end: Option<(u32, u64)> = None;
        for position in 0..header.section_count {
            let section = container.decode_entry(position, data_start)?;
            if let Some((previous, end)) = previous_end
                && section.info.offset < end
            {
                return Err(FormatError::SectionsOverlap { previous, section: position });
            }
            check_padding(bytes, unchecked_from, section.info.offset)?;
            unchecked_from = section.info.offset.saturating_add(section.info.len);
            previous_end = Some((position, section.info.offset.saturating_add(section.info.len)));
            for earlier in 0..position {
                if container.entry_key(earlier) == Some(section.info.key) {
                    return Err(FormatError::DuplicateSection { key: section.info.key });
                }
            }
        }
        check_padding(bytes, unchecked_from, header.total_len)?;
        Ok(container)
    }

    /// The decoded header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The whole blob.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The raw postcard metadata record.
    pub fn metadata_bytes(&self) -> &'a [u8] {
        self.metadata_range().and_then(|r| self.bytes.get(r)).unwrap_or(&[])
    }

    /// Number of sections.
    pub fn section_count(&self) -> u32 {
        self.header.section_count
    }

    /// The section at `position` in the table.
    pub fn section(&self, position: u32) -> Option<Section<'a>> {
        let start = data_start(self.header.section_count, self.header.metadata_len)?;
        self.decode_entry(position, start).ok()
    }

    /// All sections in table order.
    pub fn sections(&self) -> impl Iterator<Item = Section<'a>> + '_ {
        (0..self.header.section_count).filter_map(|p| self.section(p))
    }

    /// The section with this key, if present.
    pub fn find(&self, key: SectionKey) -> Option<Section<'a>> {
        (0..self.header.section_count).find(|&p| self.entry_key(p) == Some(key)).and_then(|p| self.section(p))
    }

    fn metadata_range(&self) -> Option<core::ops::Range<usize>> {
        let table = usize::try_from(self.header.section_count).ok()?.checked_mul(ENTRY_LEN)?;
        let start = HEADER_LEN.checked_add(table)?;
        let end = start.checked_add(usize::try_from(self.header.metadata_len).ok()?)?;
        (end <= self.bytes.len()).then_some(start..end)
    }

    /// The bytes of entry `position` and where they start in the blob.
    fn entry_bytes(&self, position: u32) -> Option<(&'a [u8], usize)> {
        let start = usize::try_from(position).ok()?.checked_mul(ENTRY_LEN)?.checked_add(HEADER_LEN)?;
        Some((self.bytes.get(start..start.checked_add(ENTRY_LEN)?)?, start))
    }

    fn entry_key(&self, position: u32) -> Option<SectionKey> {
        let raw: RawEntry = layout::read(self.entry_bytes(position)?.0, 0)?;
        Some(SectionKey { kind: raw.kind.get(), index: raw.index.get(), role: raw.role })
    }

    fn decode_entry(&self, position: u32, data_start: u64) -> Result<Section<'a>, FormatError> {
        let short = FormatError::TableOutOfBounds;
        let (entry, entry_start) = self.entry_bytes(position).ok_or(short)?;
        let raw: RawEntry = layout::read(entry, 0).ok_or(short)?;
        let reserved_byte = core::mem::offset_of!(RawEntry, reserved_byte);
        check_zero(entry, reserved_byte..reserved_byte + 1, entry_start)?;
        check_zero(entry, core::mem::offset_of!(RawEntry, reserved)..ENTRY_LEN, entry_start)?;
        let key = SectionKey { kind: raw.kind.get(), index: raw.index.get(), role: raw.role };
        let code = raw.dtype;
        let dtype = Dtype::from_code(code).filter(|d| Dtype::IN_BLOBS.contains(d));
        let dtype = dtype.ok_or(FormatError::UnknownDtype { section: position, code })?;
        let rank = raw.rank;
        let shape = raw.shape.map(U32Le::get);
        let rank_ok = (1..=MAX_RANK).contains(&usize::from(rank));
        let dims_ok = shape.iter().enumerate().all(|(d, &n)| (d < usize::from(rank)) == (n != 0));
        if !rank_ok || !dims_ok {
            return Err(FormatError::BadShape { section: position });
        }
        let (offset, len) = (raw.offset.get(), raw.len.get());
        let info = SectionInfo { key, dtype, shape, rank, offset, len };
        let expected =
            shape.iter().take(usize::from(rank)).try_fold(dtype.size() as u64, |acc, &d| acc.checked_mul(u64::from(d)));
        if expected != Some(len) {
            return Err(FormatError::SectionLengthMismatch {
                section: position,
                expected: expected.unwrap_or(u64::MAX),
                declared: len,
            });
        }
        if offset % SECTION_ALIGN as u64 != 0 {
            return Err(FormatError::SectionMisaligned { section: position, offset });
        }
        let end = offset.checked_add(len).filter(|&end| offset >= data_start && end <= self.header.total_len);
        let out_of_bounds = FormatError::SectionOutOfBounds { section: position };
        let end = end.ok_or(out_of_bounds)?;
        let range =
            usize::try_from(offset).map_err(|_| out_of_bounds)?..usize::try_from(end).map_err(|_| out_of_bounds)?;
        let bytes = self.bytes.get(range).ok_or(out_of_bounds)?;
        Ok(Section { position, info, bytes })
    }
}
