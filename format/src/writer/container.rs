//! The container writer: header, section table, metadata, each section at the next
//! 64-byte boundary, then the checksum; the minor version the flags need.

use alloc::vec::Vec;

use crate::aligned::AlignedBytes;
use crate::container::{
    CHECKSUM_OFFSET, FLAG_CODED_LATENTS, FLAG_DOT_PRODUCT, FLAG_FEATURE_HEAD, FLAG_WAVELET_LIGHT, HEADER_LEN, MAGIC,
    MAJOR_VERSION, MAX_METADATA_LEN, MAX_SECTIONS, RawEntry, RawHeader, align_up, compute_checksum, data_start,
};
use crate::error::FormatError;
use crate::layout::U32Le;
use crate::section::{Dtype, ENTRY_LEN, MAX_RANK, SectionKey};

/// One section to write: its key, dtype, shape and little-endian bytes.
#[derive(Debug, Clone, Copy)]
pub struct RawSection<'b> {
    /// Its key; unique within the blob.
    pub key: SectionKey,
    /// Element type.
    pub dtype: Dtype,
    /// 1 to 4 non-zero dimensions.
    pub shape: &'b [u32],
    /// `product(shape) * dtype.size()` bytes.
    pub bytes: &'b [u8],
}

/// The lowest minor version that holds `flags`: 4 for [`FLAG_WAVELET_LIGHT`], 3 for
/// [`FLAG_FEATURE_HEAD`], 2 for [`FLAG_CODED_LATENTS`], 1 for [`FLAG_DOT_PRODUCT`],
/// else 0.
pub fn minor_for_flags(flags: u32) -> u16 {
    if flags & FLAG_WAVELET_LIGHT != 0 {
        4
    } else if flags & FLAG_FEATURE_HEAD != 0 {
        3
    } else if flags & FLAG_CODED_LATENTS != 0 {
        2
    } else if flags & FLAG_DOT_PRODUCT != 0 {
        1
    } else {
        0
    }
}

/// Writes a container: header, table, metadata, then each section at the next
/// 64-byte boundary, in the order given; then the checksum. The minor version is the
/// lowest that holds `flags` ([`minor_for_flags`]).
///
/// # Errors
///
/// [`FormatError::Unrepresentable`] when the container cannot hold them: more than
/// 256 sections, metadata over 4096 bytes, a section whose rank, dtype or byte count
/// disagrees with its shape, or a blob larger than the address space.
pub fn write_container(metadata: &[u8], sections: &[RawSection<'_>], flags: u32) -> Result<AlignedBytes, FormatError> {
    write_container_minor(metadata, sections, flags, minor_for_flags(flags))
}

pub(super) fn write_container_minor(
    metadata: &[u8],
    sections: &[RawSection<'_>],
    flags: u32,
    minor: u16,
) -> Result<AlignedBytes, FormatError> {
    let count = u32::try_from(sections.len()).ok().filter(|&c| c <= MAX_SECTIONS);
    let count = count.ok_or(FormatError::Unrepresentable { what: "more than 256 sections" })?;
    let metadata_len = u32::try_from(metadata.len()).ok().filter(|&l| l <= MAX_METADATA_LEN);
    let metadata_len = metadata_len.ok_or(FormatError::Unrepresentable { what: "metadata over 4096 bytes" })?;
    let overflow = FormatError::Unrepresentable { what: "blob larger than the address space" };
    let mut offsets = Vec::with_capacity(sections.len());
    let mut end = data_start(count, metadata_len).ok_or(overflow)?;
    for s in sections {
        if s.shape.is_empty() || s.shape.len() > MAX_RANK || s.shape.contains(&0) {
            return Err(FormatError::Unrepresentable { what: "section rank must be 1..=4 with non-zero dimensions" });
        }
        if !Dtype::IN_BLOBS.contains(&s.dtype) {
            return Err(FormatError::Unrepresentable { what: "a section of a dtype blobs do not hold (u32)" });
        }
        let expected = s.shape.iter().try_fold(s.dtype.size() as u64, |a, &d| a.checked_mul(u64::from(d)));
        if expected != Some(s.bytes.len() as u64) {
            return Err(FormatError::Unrepresentable { what: "section bytes do not match its shape and dtype" });
        }
        let offset = align_up(end).ok_or(overflow)?;
        offsets.push(offset);
        end = offset.checked_add(s.bytes.len() as u64).ok_or(overflow)?;
    }
    let total = if sections.is_empty() { (HEADER_LEN + metadata.len()) as u64 } else { end };
    let mut out = AlignedBytes::zeroed(usize::try_from(total).map_err(|_| overflow)?);
    let header = RawHeader {
        magic: MAGIC,
        major: MAJOR_VERSION.into(),
        minor: minor.into(),
        flags: flags.into(),
        total_len: total.into(),
        checksum: 0.into(),
        metadata_len: metadata_len.into(),
        section_count: count.into(),
        reserved: [0; 28],
    };
    out[..HEADER_LEN].copy_from_slice(bytemuck::bytes_of(&header));
    for (i, (s, &offset)) in sections.iter().zip(&offsets).enumerate() {
        let mut shape = [U32Le::new(0); MAX_RANK];
        for (slot, &dim) in shape.iter_mut().zip(s.shape) {
            *slot = dim.into();
        }
        let entry = RawEntry {
            kind: s.key.kind.into(),
            index: s.key.index.into(),
            role: s.key.role,
            dtype: s.dtype.code(),
            rank: s.shape.len() as u8,
            reserved_byte: 0,
            offset: offset.into(),
            len: (s.bytes.len() as u64).into(),
            shape,
            reserved: [0; 8],
        };
        let e = HEADER_LEN + i * ENTRY_LEN;
        out[e..e + ENTRY_LEN].copy_from_slice(bytemuck::bytes_of(&entry));
        let start = offset as usize;
        out[start..start + s.bytes.len()].copy_from_slice(s.bytes);
    }
    let meta_start = HEADER_LEN + sections.len() * ENTRY_LEN;
    out[meta_start..meta_start + metadata.len()].copy_from_slice(metadata);
    seal(&mut out);
    Ok(out)
}

/// Recomputes and stores the checksum of a blob whose bytes were edited (for tools and
/// for fuzzing past the checksum). Does nothing to buffers shorter than the header.
pub fn seal(bytes: &mut [u8]) {
    if bytes.len() >= HEADER_LEN {
        let checksum = compute_checksum(bytes);
        bytes[CHECKSUM_OFFSET..CHECKSUM_OFFSET + 4].copy_from_slice(&checksum.to_le_bytes());
    }
}
