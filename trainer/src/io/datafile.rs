//! The trainer's data files (bakes and environment sets): named arrays at 64-byte
//! aligned offsets behind a small header, written as a stream (never held in memory
//! whole), atomically (temporary file, then rename), and read memory-mapped.
//! `trainer/DATASET.md` is the specification.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail, ensure};

/// First 8 bytes of every data file.
pub const MAGIC: [u8; 8] = *b"NBFDATA\0";
/// Major version written and read.
pub const MAJOR: u16 = 1;
const HEADER_LEN: usize = 64;
/// Byte offset of the CRC-32 of everything after the header.
const CHECKSUM_OFFSET: usize = 24;
const ENTRY_LEN: usize = 64;
const NAME_LEN: usize = 32;
const MAX_ARRAYS: u32 = 64;
const MAX_METADATA: u32 = 1 << 20;

/// Element type of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// f32.
    F32 = 1,
    /// f16.
    F16 = 2,
    /// u32.
    U32 = 3,
}

impl Dtype {
    /// Its name in tables: `f32`, `f16`, `u32`.
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "f32",
            Dtype::F16 => "f16",
            Dtype::U32 => "u32",
        }
    }

    fn size(self) -> u64 {
        match self {
            Dtype::F32 | Dtype::U32 => 4,
            Dtype::F16 => 2,
        }
    }

    fn from_code(code: u32) -> Option<Self> {
        match code {
            1 => Some(Dtype::F32),
            2 => Some(Dtype::F16),
            3 => Some(Dtype::U32),
            _ => None,
        }
    }
}

/// Which schema a file follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A bake: mesh and transfer images.
    Bake = 1,
    /// A set of environment maps.
    Envs = 2,
    /// A training checkpoint.
    Checkpoint = 3,
}

impl Kind {
    /// What files of this kind hold, in words.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Bake => "bake",
            Kind::Envs => "environment set",
            Kind::Checkpoint => "checkpoint",
        }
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
            .and_then(|n| n.checked_mul(self.dtype.size()))
            .with_context(|| format!("array {} is too large", self.name))
    }
}

fn align64(x: u64) -> u64 {
    x.div_ceil(64) * 64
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
    /// Starts `path` (as `path.tmp` until `finish`) with these arrays and metadata.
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
            offsets.push(at);
            at = align64(at + spec.byte_len()?);
        }
        let total = at;
        let mut header = vec![0u8; HEADER_LEN];
        header[..8].copy_from_slice(&MAGIC);
        header[8..10].copy_from_slice(&MAJOR.to_le_bytes());
        header[12..16].copy_from_slice(&(kind as u32).to_le_bytes());
        header[16..24].copy_from_slice(&total.to_le_bytes());
        header[28..32].copy_from_slice(&(specs.len() as u32).to_le_bytes());
        header[32..36].copy_from_slice(&(metadata.len() as u32).to_le_bytes());
        let mut rest = Vec::new();
        for (spec, &offset) in specs.iter().zip(&offsets) {
            let mut entry = [0u8; ENTRY_LEN];
            entry[..spec.name.len()].copy_from_slice(spec.name.as_bytes());
            entry[32..36].copy_from_slice(&(spec.dtype as u32).to_le_bytes());
            entry[40..48].copy_from_slice(&spec.rows.to_le_bytes());
            entry[48..56].copy_from_slice(&spec.cols.to_le_bytes());
            entry[56..64].copy_from_slice(&offset.to_le_bytes());
            rest.extend_from_slice(&entry);
        }
        rest.extend_from_slice(&metadata);
        crate::io::output::check_output_file(path)?;
        let temporary = crate::io::output::Temporary::for_target(path);
        let file =
            File::create(temporary.path()).with_context(|| format!("cannot create {}", temporary.path().display()))?;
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
        let crc = crc32fast::hash(&bytes[HEADER_LEN..]);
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

/// A validated data file, memory-mapped.
pub struct DataFile {
    map: memmap2::Mmap,
    path: PathBuf,
    kind: u32,
    metadata: serde_json::Value,
    arrays: Vec<(ArraySpec, u64)>,
}

impl DataFile {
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
        ensure!(b.len() >= HEADER_LEN && b[..8] == MAGIC, "{name} is not an nbf data file");
        let u32_at = |at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap_or_default());
        let u64_at = |at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap_or_default());
        let major = u16::from_le_bytes([b[8], b[9]]);
        ensure!(major == MAJOR, "{name}: data file version {major} is not supported (this build reads {MAJOR})");
        ensure!(
            u64_at(16) == b.len() as u64,
            "{name}: truncated or padded ({} bytes, header says {})",
            b.len(),
            u64_at(16)
        );
        let count = u32_at(28);
        let metadata_len = u32_at(32);
        ensure!(count <= MAX_ARRAYS && metadata_len <= MAX_METADATA, "{name}: corrupt header");
        let table_end = HEADER_LEN + ENTRY_LEN * count as usize;
        let metadata_end = table_end + metadata_len as usize;
        ensure!(metadata_end <= b.len(), "{name}: corrupt header");
        let computed = crc32fast::hash(&b[HEADER_LEN..]);
        ensure!(computed == u32_at(CHECKSUM_OFFSET), "{name}: checksum mismatch, the file is corrupted");
        let mut arrays = Vec::new();
        let mut previous_end = align64(metadata_end as u64);
        for i in 0..count as usize {
            let e = &b[HEADER_LEN + i * ENTRY_LEN..HEADER_LEN + (i + 1) * ENTRY_LEN];
            let name_bytes = &e[..NAME_LEN];
            let end = name_bytes.iter().position(|&c| c == 0).unwrap_or(NAME_LEN);
            let array_name =
                std::str::from_utf8(&name_bytes[..end]).with_context(|| format!("{name}: bad array name"))?;
            let dtype = Dtype::from_code(u32::from_le_bytes(e[32..36].try_into()?))
                .with_context(|| format!("{name}: array {array_name} has an unknown dtype"))?;
            let spec = ArraySpec::new(
                array_name,
                dtype,
                u64::from_le_bytes(e[40..48].try_into()?),
                u64::from_le_bytes(e[48..56].try_into()?),
            );
            let offset = u64::from_le_bytes(e[56..64].try_into()?);
            let len = spec.byte_len()?;
            ensure!(
                offset % 64 == 0
                    && offset >= previous_end
                    && offset.checked_add(len).is_some_and(|e| e <= b.len() as u64),
                "{name}: array {array_name} lies outside the file"
            );
            previous_end = offset + len;
            arrays.push((spec, offset));
        }
        let metadata =
            serde_json::from_slice(&b[table_end..metadata_end]).with_context(|| format!("{name}: bad metadata"))?;
        Ok(Self { kind: u32_at(12), map, path: path.to_path_buf(), metadata, arrays })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The kind its header names, when this build knows it.
    pub fn kind(&self) -> Option<Kind> {
        [Kind::Bake, Kind::Envs, Kind::Checkpoint].into_iter().find(|&k| k as u32 == self.kind)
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
