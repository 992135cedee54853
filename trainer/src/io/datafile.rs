//! The trainer's data files (bakes, environment sets, checkpoints): named arrays at 64-byte
//! aligned offsets behind a small header, written as a stream (never held in memory
//! whole), atomically (temporary file, then rename), and read memory-mapped.
//! `trainer/DATASET.md` is the specification. The header, the table entries, the
//! element types and the checksum are the blob's layout kit (`nbf_format::layout`,
//! `nbf_format::Dtype`).

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail, ensure};
use nbf_format::layout::{self, U16Le, U32Le, U64Le};

/// First 8 bytes of every data file.
pub const MAGIC: [u8; 8] = *b"NBFDATA\0";
/// Version written: 3, whose bakes may store visibility bits (`trainer/DATASET.md`);
/// 2 and 3 share the blob's dtype codes.
pub const MAJOR: u16 = 3;
/// The oldest version read: 1, whose code 3 is u32 (the blob's i8).
pub const OLDEST_MAJOR: u16 = 1;
const HEADER_LEN: usize = 64;
const ENTRY_LEN: usize = 64;
const NAME_LEN: usize = 32;
const MAX_ARRAYS: u32 = 64;
const MAX_METADATA: u32 = 1 << 20;

/// The header as stored (`DATASET.md`, "Container"), of the blob's field types.
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct Header {
    magic: [u8; 8],
    major: U16Le,
    /// Zero.
    minor: U16Le,
    kind: U32Le,
    total_len: U64Le,
    /// CRC-32 of everything after the header.
    checksum: U32Le,
    array_count: U32Le,
    metadata_len: U32Le,
    reserved: [u8; 28],
}

/// An array's table entry as stored.
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct Entry {
    /// UTF-8, NUL-padded.
    name: [u8; NAME_LEN],
    dtype: U32Le,
    reserved: [u8; 4],
    rows: U64Le,
    cols: U64Le,
    offset: U64Le,
}

const _: () = assert!(std::mem::size_of::<Header>() == HEADER_LEN && std::mem::size_of::<Entry>() == ENTRY_LEN);
/// Byte offset of the checksum, stored when the file is complete.
const CHECKSUM_OFFSET: usize = std::mem::offset_of!(Header, checksum);

/// Element type of an array: the blob's dtype table, one for both kinds of file.
pub use nbf_format::Dtype;

/// The element types data files hold.
const DATA_FILE_DTYPES: &[Dtype] = &[Dtype::F32, Dtype::F16, Dtype::U32];

/// The element type of a stored code, in a file of version `major`.
fn dtype_of_code(major: u16, code: u32) -> Option<Dtype> {
    let dtype = match (major, code) {
        (1, 3) => Dtype::U32,
        (1, 1 | 2) | (2 | 3, _) => Dtype::from_code(u8::try_from(code).ok()?)?,
        _ => return None,
    };
    DATA_FILE_DTYPES.contains(&dtype).then_some(dtype)
}

nbf_format::code_table! {
    /// Which schema a file follows.
    pub enum Kind: u32 {
        /// A bake: mesh and transfer images.
        Bake = 1, "bake";
        /// A set of environment maps.
        Envs = 2, "environment set";
        /// A training checkpoint.
        Checkpoint = 3, "checkpoint";
    }
}

/// One array: name, element type and shape (`rows x cols`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArraySpec {
    /// At most 31 bytes of UTF-8.
    pub name: String,
    /// Element type.
    pub dtype: Dtype,
    /// Rows.
    pub rows: u64,
    /// Columns.
    pub cols: u64,
}

impl ArraySpec {
    /// A spec.
    pub fn new(name: &str, dtype: Dtype, rows: u64, cols: u64) -> Self {
        Self { name: name.into(), dtype, rows, cols }
    }

    /// Its bytes; an error when they overflow u64.
    pub fn byte_len(&self) -> anyhow::Result<u64> {
        self.rows
            .checked_mul(self.cols)
            .and_then(|n| n.checked_mul(self.dtype.size() as u64))
            .with_context(|| format!("array {} is too large", self.name))
    }
}

fn align64(x: u64) -> u64 {
    layout::align_up(x, 64).unwrap_or(u64::MAX)
}

/// Writes a data file array by array, in the order of the specs given to `create`.
pub struct DataFileWriter {
    file: BufWriter<File>,
    /// Removed if the writer is dropped before `finish` (an error, Ctrl-C).
    temporary: crate::io::output::Temporary,
    target: PathBuf,
    specs: Vec<ArraySpec>,
    offsets: Vec<u64>,
    current: usize,
    written_in_current: u64,
    position: u64,
    crc: crc32fast::Hasher,
}

impl DataFileWriter {
    /// Starts `path` (as a temporary beside it until `finish`) with these arrays and
    /// metadata.
    pub fn create(
        path: &Path,
        kind: Kind,
        metadata: &serde_json::Value,
        specs: Vec<ArraySpec>,
    ) -> anyhow::Result<Self> {
        let metadata = serde_json::to_vec(metadata)?;
        ensure!(
            specs.len() as u32 <= MAX_ARRAYS && metadata.len() as u32 <= MAX_METADATA,
            "too many arrays or metadata"
        );
        let mut offsets = Vec::new();
        let mut at = align64((HEADER_LEN + ENTRY_LEN * specs.len() + metadata.len()) as u64);
        for spec in &specs {
            ensure!(spec.name.len() < NAME_LEN, "array name {} is longer than 31 bytes", spec.name);
            ensure!(
                DATA_FILE_DTYPES.contains(&spec.dtype),
                "array {} of {}: data files hold f32, f16 and u32",
                spec.name,
                spec.dtype.name()
            );
            offsets.push(at);
            at = align64(at + spec.byte_len()?);
        }
        let header = Header {
            magic: MAGIC,
            major: MAJOR.into(),
            minor: 0.into(),
            kind: kind.code().into(),
            total_len: at.into(),
            checksum: 0.into(),
            array_count: (specs.len() as u32).into(),
            metadata_len: (metadata.len() as u32).into(),
            reserved: [0; 28],
        };
        let header = bytemuck::bytes_of(&header).to_vec();
        let mut rest = Vec::new();
        for (spec, &offset) in specs.iter().zip(&offsets) {
            let mut name = [0u8; NAME_LEN];
            name[..spec.name.len()].copy_from_slice(spec.name.as_bytes());
            let entry = Entry {
                name,
                dtype: u32::from(spec.dtype.code()).into(),
                reserved: [0; 4],
                rows: spec.rows.into(),
                cols: spec.cols.into(),
                offset: offset.into(),
            };
            rest.extend_from_slice(bytemuck::bytes_of(&entry));
        }
        rest.extend_from_slice(&metadata);
        crate::io::output::check_output_file(path)?;
        let (temporary, file) = crate::io::output::Temporary::create(path)?;
        let mut writer = Self {
            file: BufWriter::with_capacity(1 << 20, file),
            temporary,
            target: path.to_path_buf(),
            specs,
            offsets,
            current: 0,
            written_in_current: 0,
            position: 0,
            crc: crc32fast::Hasher::new(),
        };
        writer.raw(&header)?;
        writer.raw(&rest)?;
        Ok(writer)
    }

    fn raw(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        if self.position >= HEADER_LEN as u64 {
            self.crc.update(bytes);
        } else {
            // The header is outside the checksum; everything after it is covered.
            let header_part = (HEADER_LEN as u64 - self.position).min(bytes.len() as u64) as usize;
            self.crc.update(&bytes[header_part..]);
        }
        self.file.write_all(bytes).with_context(|| format!("cannot write {}", self.temporary.path().display()))?;
        self.position += bytes.len() as u64;
        Ok(())
    }

    fn pad_to(&mut self, offset: u64) -> anyhow::Result<()> {
        let zeros = vec![0u8; (offset - self.position) as usize];
        self.raw(&zeros)
    }

    /// Appends the next bytes of the current array (moving to the next array when
    /// the current one is complete).
    pub fn write(&mut self, mut bytes: &[u8]) -> anyhow::Result<()> {
        while !bytes.is_empty() {
            let spec = self.specs.get(self.current).context("more data than the arrays hold")?;
            let len = spec.byte_len()?;
            if self.written_in_current == 0 {
                self.pad_to(self.offsets[self.current])?;
            }
            let take = (len - self.written_in_current).min(bytes.len() as u64) as usize;
            let (now, later) = bytes.split_at(take);
            self.raw(now)?;
            self.written_in_current += take as u64;
            bytes = later;
            if self.written_in_current == len {
                self.current += 1;
                self.written_in_current = 0;
            }
        }
        Ok(())
    }

    /// Pads, stores the checksum, syncs and renames the file into place.
    pub fn finish(mut self) -> anyhow::Result<PathBuf> {
        // Arrays of zero length still count as written.
        while self.current < self.specs.len() && self.specs[self.current].byte_len()? == 0 {
            self.current += 1;
        }
        ensure!(self.current == self.specs.len(), "array {} was not fully written", self.specs[self.current].name);
        let total = self
            .offsets
            .last()
            .zip(self.specs.last())
            .map_or(self.position, |(o, s)| align64(o + s.byte_len().unwrap_or(0)));
        self.pad_to(total)?;
        let crc = self.crc.clone().finalize();
        let mut file = self.file.into_inner().map_err(|e| e.into_error())?;
        file.seek(SeekFrom::Start(CHECKSUM_OFFSET as u64))?;
        file.write_all(&crc.to_le_bytes())?;
        file.sync_all()?;
        drop(file);
        self.temporary.persist(&self.target)?;
        Ok(self.target)
    }
}

/// Stores the checksum `bytes` should have (for tests and fuzzing of what lies behind
/// the checksum); shorter than a header, they are left as they are.
pub fn seal(bytes: &mut [u8]) {
    if bytes.len() >= HEADER_LEN {
        let crc = layout::crc32_without(bytes, 0..HEADER_LEN);
        bytes[CHECKSUM_OFFSET..CHECKSUM_OFFSET + 4].copy_from_slice(&crc.to_le_bytes());
    }
}

/// Checks the octahedral side N a data file declares: 1 to the largest a blob holds,
/// so that `N * N` and the arrays sized by it cannot overflow.
pub fn check_resolution(path: &Path, resolution: u32) -> anyhow::Result<()> {
    let max = nbf_format::metadata::MAX_RESOLUTION;
    ensure!((1..=max).contains(&resolution), "{}: resolution {resolution} is outside 1..={max}", path.display());
    Ok(())
}

/// Bytes of a data file hashed between releases of its pages.
const CHECKSUM_CHUNK: usize = 64 << 20;

/// Drops the pages of `range` of `map` from the process's memory (see
/// [`DataFile::release`]); off Unix, nothing.
fn release(map: &memmap2::Mmap, range: Range<usize>) {
    if range.is_empty() || range.end > map.len() {
        return;
    }
    #[cfg(unix)]
    {
        // SAFETY: the map is read-only and its file is never written while mapped
        // (writers rename complete files into place): dropping its pages only makes
        // the next read fault them back from the file, with the same bytes.
        #[allow(unsafe_code)]
        let _ = unsafe { map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, range.start, range.len()) };
    }
}

/// A validated data file, memory-mapped.
pub struct DataFile {
    map: memmap2::Mmap,
    path: PathBuf,
    kind: u32,
    major: u16,
    metadata: serde_json::Value,
    arrays: Vec<(ArraySpec, u64)>,
}

impl DataFile {
    /// Lets the system take the pages under `bytes` (a slice of this file) out of the
    /// process's memory: they stay in the page cache and fault back in if read again.
    /// A pass over a bake of the dragon at N = 128 (3.4 GB of images) then holds a
    /// chunk of it resident, not all of it. No effect outside the map.
    pub fn release(&self, bytes: &[u8]) {
        let base = self.map.as_ptr() as usize;
        let start = bytes.as_ptr() as usize;
        if start >= base && start + bytes.len() <= base + self.map.len() {
            release(&self.map, start - base..start - base + bytes.len());
        }
    }

    /// Maps and validates `path`: header, table, bounds and checksum.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let name = path.display();
        ensure!(!path.is_dir(), "{name} is a directory, not an nbf data file (.bake, .envs, .ckpt)");
        let file = File::open(path).with_context(|| format!("cannot open {name}"))?;
        // SAFETY: the map is read-only; nbf never writes a file it has open, and the
        // writer renames complete files into place instead of changing them.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::Mmap::map(&file) }.with_context(|| format!("cannot map {name}"))?;
        let b = &map[..];
        let header = layout::read::<Header>(b, 0).filter(|h| h.magic == MAGIC);
        let header = header.with_context(|| format!("{name} is not an nbf data file"))?;
        let major = header.major.get();
        ensure!(
            (OLDEST_MAJOR..=MAJOR).contains(&major),
            "{name}: data file version {major} is not supported (this build reads {OLDEST_MAJOR} to {MAJOR})"
        );
        let total_len = header.total_len.get();
        ensure!(
            total_len == b.len() as u64,
            "{name}: truncated or padded ({} bytes, header says {total_len})",
            b.len()
        );
        let (count, metadata_len) = (header.array_count.get(), header.metadata_len.get());
        ensure!(count <= MAX_ARRAYS && metadata_len <= MAX_METADATA, "{name}: corrupt header");
        let table_end = HEADER_LEN + ENTRY_LEN * count as usize;
        let metadata_end = table_end + metadata_len as usize;
        ensure!(metadata_end <= b.len(), "{name}: corrupt header");
        // The checksum covers everything after the header, read a chunk at a time and
        // released: opening a file larger than memory does not make it resident.
        let mut crc = crc32fast::Hasher::new();
        for at in (HEADER_LEN..b.len()).step_by(CHECKSUM_CHUNK) {
            let end = (at + CHECKSUM_CHUNK).min(b.len());
            crc.update(&b[at..end]);
            release(&map, at..end);
        }
        ensure!(crc.finalize() == header.checksum.get(), "{name}: checksum mismatch, the file is corrupted");
        let mut arrays = Vec::new();
        let mut previous_end = align64(metadata_end as u64);
        for i in 0..count as usize {
            let e: Entry =
                layout::read(b, HEADER_LEN + i * ENTRY_LEN).with_context(|| format!("{name}: corrupt table"))?;
            let end = e.name.iter().position(|&c| c == 0).unwrap_or(NAME_LEN);
            let array_name = std::str::from_utf8(&e.name[..end]).with_context(|| format!("{name}: bad array name"))?;
            let dtype = dtype_of_code(major, e.dtype.get())
                .with_context(|| format!("{name}: array {array_name} has an unknown dtype"))?;
            let spec = ArraySpec::new(array_name, dtype, e.rows.get(), e.cols.get());
            let offset = e.offset.get();
            let len = spec.byte_len()?;
            ensure!(
                offset.is_multiple_of(64)
                    && offset >= previous_end
                    && offset.checked_add(len).is_some_and(|e| e <= b.len() as u64),
                "{name}: array {array_name} lies outside the file"
            );
            previous_end = offset + len;
            arrays.push((spec, offset));
        }
        let metadata =
            serde_json::from_slice(&b[table_end..metadata_end]).with_context(|| format!("{name}: bad metadata"))?;
        Ok(Self { kind: header.kind.get(), major, map, path: path.to_path_buf(), metadata, arrays })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The kind its header names, when this build knows it.
    pub fn kind(&self) -> Option<Kind> {
        Kind::from_code(self.kind)
    }

    /// The version it was written in (`OLDEST_MAJOR..=MAJOR`).
    pub fn major(&self) -> u16 {
        self.major
    }

    /// Checks the file's kind.
    pub fn expect_kind(&self, kind: Kind) -> anyhow::Result<()> {
        if self.kind() != Some(kind) {
            let held = self.kind().map_or("unknown", Kind::name);
            bail!("{} holds {held} data, not {kind:?}", self.path.display());
        }
        Ok(())
    }

    /// Every array, in file order, with its byte offset.
    pub fn arrays(&self) -> impl Iterator<Item = (&ArraySpec, u64)> {
        self.arrays.iter().map(|(spec, offset)| (spec, *offset))
    }

    /// The file's length in bytes.
    pub fn len(&self) -> u64 {
        self.map.len() as u64
    }

    /// Whether the file is empty (never, for a file that opened).
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// The JSON metadata.
    pub fn metadata(&self) -> &serde_json::Value {
        &self.metadata
    }

    fn bytes(&self, name: &str, dtype: Dtype, cols: Option<u64>) -> anyhow::Result<(&[u8], u64)> {
        let (spec, offset) = self
            .arrays
            .iter()
            .find(|(s, _)| s.name == name)
            .with_context(|| format!("{}: no array {name}", self.path.display()))?;
        ensure!(spec.dtype == dtype, "{}: array {name} is {:?}, expected {dtype:?}", self.path.display(), spec.dtype);
        if let Some(cols) = cols {
            ensure!(
                spec.cols == cols,
                "{}: array {name} has {} columns, expected {cols}",
                self.path.display(),
                spec.cols
            );
        }
        let start = *offset as usize;
        Ok((&self.map[start..start + spec.byte_len()? as usize], spec.rows))
    }

    /// An f32 array with `cols` columns, and its rows.
    pub fn f32(&self, name: &str, cols: u64) -> anyhow::Result<(&[f32], u64)> {
        let (b, rows) = self.bytes(name, Dtype::F32, Some(cols))?;
        Ok((bytemuck::try_cast_slice(b).map_err(|e| anyhow::anyhow!("{e:?}"))?, rows))
    }

    /// An f16 array with `cols` columns, and its rows.
    pub fn f16(&self, name: &str, cols: u64) -> anyhow::Result<(&[half::f16], u64)> {
        let (b, rows) = self.bytes(name, Dtype::F16, Some(cols))?;
        Ok((bytemuck::try_cast_slice(b).map_err(|e| anyhow::anyhow!("{e:?}"))?, rows))
    }

    /// A u32 array with `cols` columns, and its rows.
    pub fn u32(&self, name: &str, cols: u64) -> anyhow::Result<(&[u32], u64)> {
        let (b, rows) = self.bytes(name, Dtype::U32, Some(cols))?;
        Ok((bytemuck::try_cast_slice(b).map_err(|e| anyhow::anyhow!("{e:?}"))?, rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blob's i8 and u8 are in the shared dtype table, but no data file holds them:
    /// the writer refuses them, and so does the reader (version 2's code 3 is i8).
    #[test]
    fn data_files_hold_only_their_own_element_types() {
        let dir = std::env::temp_dir().join(format!("nbf-datafile-dtypes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let i8_array = vec![ArraySpec::new("codes", Dtype::I8, 1, 4)];
        let refused = DataFileWriter::create(&dir.join("i8.bake"), Kind::Bake, &serde_json::json!({}), i8_array);
        assert!(refused.err().unwrap().to_string().contains("data files hold f32, f16 and u32"));

        let path = dir.join("f32.bake");
        let spec = vec![ArraySpec::new("values", Dtype::F32, 1, 1)];
        let mut writer = DataFileWriter::create(&path, Kind::Bake, &serde_json::json!({}), spec).unwrap();
        writer.write(&1.0f32.to_le_bytes()).unwrap();
        writer.finish().unwrap();
        assert_eq!(DataFile::open(&path).unwrap().arrays().next().unwrap().0.dtype, Dtype::F32);
        let mut bytes = std::fs::read(&path).unwrap();
        let dtype_at = HEADER_LEN + std::mem::offset_of!(Entry, dtype);
        bytes[dtype_at] = Dtype::I8.code();
        seal(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        let error = DataFile::open(&path).err().unwrap().to_string();
        assert!(error.contains("array values has an unknown dtype"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
