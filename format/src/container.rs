//! The generic layer of a blob: fixed header, checksum, section table and bounds.
//!
//! It knows nothing about networks; [`crate::Blob`] builds the model on top of it.
//! Everything here is checked before a single section byte is handed out.

use crate::error::FormatError;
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
/// [`FLAG_CODED_LATENTS`] and a DPI network of no layers; 1.3: [`FLAG_FEATURE_HEAD`]).
/// A writer stamps the lowest minor whose features the blob uses, so 1.0 blobs stay 1.0.
pub const MINOR_VERSION: u16 = 3;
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
/// Required flags this version knows.
pub const KNOWN_REQUIRED_FLAGS: u32 = FLAG_DOT_PRODUCT | FLAG_CODED_LATENTS | FLAG_FEATURE_HEAD;

/// Where each header field lies (FORMAT.md, "Fixed header"): shared by the reader and
/// the writer.
pub(crate) mod header_field {
    /// u16 major version.
    pub(crate) const MAJOR: usize = 8;
    /// u16 minor version.
    pub(crate) const MINOR: usize = 10;
    /// u32 flags.
    pub(crate) const FLAGS: usize = 12;
    /// u64 length of the whole blob.
    pub(crate) const TOTAL_LEN: usize = 16;
    /// u32 metadata length.
    pub(crate) const METADATA_LEN: usize = 28;
    /// u32 section count.
    pub(crate) const SECTION_COUNT: usize = 32;
    /// The reserved bytes, to the end of the header.
    pub(crate) const RESERVED: usize = 36;
}

/// Where each field of a section table entry lies (FORMAT.md, "Section table").
pub(crate) mod entry_field {
    /// u16 kind.
    pub(crate) const KIND: usize = 0;
    /// u16 index.
    pub(crate) const INDEX: usize = 2;
    /// u8 role.
    pub(crate) const ROLE: usize = 4;
    /// u8 dtype code.
    pub(crate) const DTYPE: usize = 5;
    /// u8 rank.
    pub(crate) const RANK: usize = 6;
    /// u8 reserved.
    pub(crate) const RESERVED_BYTE: usize = 7;
    /// u64 offset of the data.
    pub(crate) const OFFSET: usize = 8;
    /// u64 length of the data.
    pub(crate) const LEN: usize = 16;
    /// `u32 x 4` dimensions.
    pub(crate) const SHAPE: usize = 24;
    /// The reserved bytes, to the end of the entry.
    pub(crate) const RESERVED: usize = 40;
}

/// Byte offset of the checksum field; the checksum covers everything but these 4 bytes.
pub(crate) const CHECKSUM_OFFSET: usize = 24;
const RESERVED_HEADER: core::ops::Range<usize> = header_field::RESERVED..HEADER_LEN;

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

pub(crate) fn read_u16(bytes: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(bytes.get(at..at.checked_add(2)?)?.try_into().ok()?))
}

pub(crate) fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at.checked_add(4)?)?.try_into().ok()?))
}

pub(crate) fn read_u64(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

/// CRC-32 (IEEE) of `bytes` without the checksum field itself.
pub(crate) fn compute_checksum(bytes: &[u8]) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytes.get(..CHECKSUM_OFFSET).unwrap_or(&[]));
    hasher.update(bytes.get(CHECKSUM_OFFSET + 4..).unwrap_or(&[]));
    hasher.finalize()
}

/// Rounds `value` up to a multiple of [`SECTION_ALIGN`], `None` on overflow.
pub(crate) fn align_up(value: u64) -> Option<u64> {
    let align = SECTION_ALIGN as u64;
    value.checked_add(align - 1).map(|v| v / align * align)
}

/// Where the section data area starts for this table and metadata size.
pub(crate) fn data_start(section_count: u32, metadata_len: u32) -> Option<u64> {
    let table = u64::from(section_count).checked_mul(ENTRY_LEN as u64)?;
    align_up((HEADER_LEN as u64).checked_add(table)?.checked_add(u64::from(metadata_len))?)
}

fn decode_header(bytes: &[u8]) -> Option<Header> {
    Some(Header {
        major: read_u16(bytes, header_field::MAJOR)?,
        minor: read_u16(bytes, header_field::MINOR)?,
        flags: read_u32(bytes, header_field::FLAGS)?,
        total_len: read_u64(bytes, header_field::TOTAL_LEN)?,
        checksum: read_u32(bytes, CHECKSUM_OFFSET)?,
        metadata_len: read_u32(bytes, header_field::METADATA_LEN)?,
        section_count: read_u32(bytes, header_field::SECTION_COUNT)?,
    })
}

fn check_zero(bytes: &[u8], range: core::ops::Range<usize>) -> Result<(), FormatError> {
    let start = range.start;
    let slice = bytes.get(range).ok_or(FormatError::TableOutOfBounds)?;
    match slice.iter().position(|&b| b != 0) {
        Some(i) => Err(FormatError::ReservedNotZero { offset: start.saturating_add(i) }),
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
        check_zero(bytes, RESERVED_HEADER)?;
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

    fn entry_bytes(&self, position: u32) -> Option<&'a [u8]> {
        let start = usize::try_from(position).ok()?.checked_mul(ENTRY_LEN)?.checked_add(HEADER_LEN)?;
        self.bytes.get(start..start.checked_add(ENTRY_LEN)?)
    }

    fn entry_key(&self, position: u32) -> Option<SectionKey> {
        let entry = self.entry_bytes(position)?;
        Some(SectionKey {
            kind: read_u16(entry, entry_field::KIND)?,
            index: read_u16(entry, entry_field::INDEX)?,
            role: *entry.get(entry_field::ROLE)?,
        })
    }

    fn decode_entry(&self, position: u32, data_start: u64) -> Result<Section<'a>, FormatError> {
        let entry = self.entry_bytes(position).ok_or(FormatError::TableOutOfBounds)?;
        let entry_start = (position as usize).saturating_mul(ENTRY_LEN).saturating_add(HEADER_LEN);
        let short = FormatError::TableOutOfBounds;
        if *entry.get(entry_field::RESERVED_BYTE).ok_or(short)? != 0 {
            return Err(FormatError::ReservedNotZero {
                offset: entry_start.saturating_add(entry_field::RESERVED_BYTE),
            });
        }
        check_zero(entry, entry_field::RESERVED..ENTRY_LEN).map_err(|e| match e {
            FormatError::ReservedNotZero { offset } => {
                FormatError::ReservedNotZero { offset: entry_start.saturating_add(offset) }
            }
            other => other,
        })?;
        let key = self.entry_key(position).ok_or(short)?;
        let code = *entry.get(entry_field::DTYPE).ok_or(short)?;
        let dtype = Dtype::from_code(code).ok_or(FormatError::UnknownDtype { section: position, code })?;
        let rank = *entry.get(entry_field::RANK).ok_or(short)?;
        let mut shape = [0u32; MAX_RANK];
        for (d, slot) in shape.iter_mut().enumerate() {
            *slot = read_u32(entry, entry_field::SHAPE + 4 * d).ok_or(short)?;
        }
        let rank_ok = (1..=MAX_RANK).contains(&usize::from(rank));
        let dims_ok = shape.iter().enumerate().all(|(d, &n)| (d < usize::from(rank)) == (n != 0));
        if !rank_ok || !dims_ok {
            return Err(FormatError::BadShape { section: position });
        }
        let offset = read_u64(entry, entry_field::OFFSET).ok_or(short)?;
        let len = read_u64(entry, entry_field::LEN).ok_or(short)?;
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
