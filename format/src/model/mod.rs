//! The model layer of a blob: metadata decoded, every tensor the model needs found,
//! shaped and typed as the metadata says.
mod check;

use half::f16;

use self::check::{
    check_metadata, check_no_stray_sections, coded_latents, fill_network, matrix, vertex_positions, wavelet_support,
};
use crate::container::Container;
use crate::error::FormatError;
use crate::kind::{DpiHead, LatentStorage, LightEncoding, ModelShape};
use crate::metadata::{LayerDesc, MAX_LATENT_DIM, MAX_LAYERS, Metadata};
use crate::quant::{QuantParams, code_at};
use crate::section::{Dtype, Role, SectionKey, SectionKind};

/// Which axis an int8 tensor's scales run along.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuantAxis {
    /// One scale per row: per output channel of a weight matrix.
    Rows,
    /// One scale per column: per dimension of the transfer latents.
    Cols,
}

/// Int8 codes with their per-channel parameters.
#[derive(Debug, Clone, Copy)]
pub struct Quantized<'a> {
    /// Row-major codes.
    pub values: &'a [i8],
    /// One scale per channel, finite and positive.
    pub scale: &'a [f32],
    /// One zero point per channel.
    pub zero_point: &'a [i8],
    /// The channel axis.
    pub axis: QuantAxis,
}

/// The most clusters (blocks) coded latents may have.
pub const MAX_CLUSTERS: usize = 16;
/// Records of at most this many bytes (a power of two) decode on the fast path.
const FAST_RECORD: usize = 64;

/// Coded latents (1.2): the columns fall into `clusters` blocks of `block` columns;
/// each row belongs to one cluster and stores codes for its block only, the other
/// blocks being 0. A row's record starts with its cluster index (`log2(clusters)`
/// bits; `clusters` is a power of two), then column `k` of its block as a
/// `widths[c][k]`-bit code (bit `i` of the record is bit `i % 8` of byte `i / 8`),
/// standing for `codebook[base_c,k + code]`: the codebook holds every column's
/// `2^width` values, cluster-major. A 0-bit column is the constant of its one entry.
#[derive(Debug, Clone, Copy)]
pub struct Codes<'a> {
    /// `[rows, record_len]` bytes.
    pub records: &'a [u8],
    /// Bytes of one row's record.
    pub record_len: usize,
    /// `[clusters, block]` code widths in bits, 0..=8.
    pub widths: &'a [u8],
    /// Every column's `2^width` values, cluster-major.
    pub codebook: &'a [f32],
    /// Blocks: 1, 2, 4, 8 or 16.
    pub clusters: usize,
    /// Columns per block.
    pub block: usize,
    /// Where each cluster's codebook entries start.
    pub cluster_base: [usize; MAX_CLUSTERS],
}

impl<'a> Codes<'a> {
    /// The record of row `row`.
    #[inline]
    pub fn record(&self, row: usize) -> Option<&'a [u8]> {
        let start = row.checked_mul(self.record_len)?;
        self.records.get(start..start.checked_add(self.record_len)?)
    }

    /// Bits of the cluster index at the start of a record.
    #[inline]
    pub fn cluster_bits(&self) -> u8 {
        self.clusters.trailing_zeros() as u8
    }

    /// Decodes row `row` into `out[..block]`, the columns of the block of its
    /// cluster `c` (columns `c * block ..` of the row; its other columns are 0), and
    /// returns `c`. The hot loop of shading a coded model: the record is read as
    /// 64-bit words, each code is one shift and mask.
    #[inline]
    pub fn decode_block_into(&self, row: usize, out: &mut [f32]) -> Option<usize> {
        let record = self.record(row)?;
        let cluster_bits = self.cluster_bits();
        let c = code_at(record, 0, cluster_bits)? as usize;
        let widths = self.widths.get(c.checked_mul(self.block)?..c.checked_add(1)?.checked_mul(self.block)?)?;
        let out = out.get_mut(..self.block)?;
        let (book, mut base) = (self.codebook, *self.cluster_base.get(c)?);
        let mut bit = usize::from(cluster_bits);
        if record.len() <= FAST_RECORD {
            // Each code: an 8-byte little-endian window at its byte (the record copied
            // into a zero-padded buffer, so every window is in bounds), a shift, a mask.
            let mut padded = [0u8; FAST_RECORD + 8];
            match <&[u8; FAST_RECORD]>::try_from(record) {
                Ok(full) => padded[..FAST_RECORD].copy_from_slice(full),
                Err(_) => padded.get_mut(..record.len())?.copy_from_slice(record),
            }
            for (o, &width) in out.iter_mut().zip(widths) {
                let byte = (bit / 8) & (FAST_RECORD - 1);
                let window =
                    padded.get(byte..byte + 8).and_then(|w| <[u8; 8]>::try_from(w).ok()).map_or(0, u64::from_le_bytes);
                let code = (window >> (bit % 8)) as usize & ((1usize << width) - 1);
                // In range for a parsed blob (validation summed every cluster's codebook).
                *o = book.get(base + code).copied().unwrap_or(0.0);
                base += 1usize << width;
                bit += usize::from(width);
            }
        } else {
            for (o, &width) in out.iter_mut().zip(widths) {
                let code = code_at(record, bit, width)? as usize;
                *o = *book.get(base.checked_add(code)?)?;
                base = base.checked_add(1usize << width)?;
                bit += usize::from(width);
            }
        }
        Some(c)
    }
}

/// The most blocks a wavelet light encoder's support may have (as many as clusters).
pub const MAX_SUPPORT_BLOCKS: usize = MAX_CLUSTERS;

/// A wavelet light encoder's support (1.4): the first light encoder layer's outputs
/// fall into `blocks` equal blocks, and block `b` reads the light's tiled Haar
/// coefficients `indices[b * per_block ..][..per_block]` (strictly increasing, each
/// below `N^2`) through its rows of the weight, `[outputs, per_block]`.
#[derive(Debug, Clone, Copy)]
pub struct WaveletSupport<'a> {
    /// `[blocks, per_block]` coefficient indices, row-major.
    pub indices: &'a [u16],
    /// Blocks of outputs: 1..=16, dividing the layer's outputs.
    pub blocks: usize,
    /// Coefficients each block reads: the weight's columns.
    pub per_block: usize,
}

impl<'a> WaveletSupport<'a> {
    /// The coefficient indices block `b` reads, increasing.
    pub fn block(&self, b: usize) -> &'a [u16] {
        let start = b.saturating_mul(self.per_block);
        self.indices.get(start..start.saturating_add(self.per_block)).unwrap_or_default()
    }
}

/// A matrix's elements in the dtype they are stored in.
#[derive(Debug, Clone, Copy)]
pub enum MatrixData<'a> {
    /// f32, row-major.
    F32(&'a [f32]),
    /// f16, row-major.
    F16(&'a [f16]),
    /// int8 with scales.
    I8(Quantized<'a>),
}

/// A validated row-major matrix borrowed from the blob.
#[derive(Debug, Clone, Copy)]
pub struct Matrix<'a> {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Elements: exactly `rows * cols`, scales as long as their axis.
    pub data: MatrixData<'a>,
}

impl Matrix<'_> {
    /// The stored dtype.
    pub fn dtype(&self) -> Dtype {
        match self.data {
            MatrixData::F32(_) => Dtype::F32,
            MatrixData::F16(_) => Dtype::F16,
            MatrixData::I8(_) => Dtype::I8,
        }
    }

    /// Dequantizes row `row` into `out` (`out.len() == cols`). `None` when out of range.
    pub fn row_into(&self, row: usize, out: &mut [f32]) -> Option<()> {
        if out.len() != self.cols {
            return None;
        }
        self.row_segment_into(row, 0, out)
    }

    /// Dequantizes columns `start..start + out.len()` of row `row` into `out`.
    /// `None` (writing nothing) when that runs out of the matrix.
    pub fn row_segment_into(&self, row: usize, start: usize, out: &mut [f32]) -> Option<()> {
        let end = start.checked_add(out.len()).filter(|&end| end <= self.cols && row < self.rows)?;
        let base = row.checked_mul(self.cols)?;
        let range = base.checked_add(start)?..base.checked_add(end)?;
        match self.data {
            MatrixData::F32(v) => out.copy_from_slice(v.get(range)?),
            MatrixData::F16(v) => {
                for (o, x) in out.iter_mut().zip(v.get(range)?) {
                    *o = x.to_f32();
                }
            }
            MatrixData::I8(q) => {
                let codes = q.values.get(range)?;
                match q.axis {
                    QuantAxis::Rows => {
                        let p = QuantParams { scale: *q.scale.get(row)?, zero_point: *q.zero_point.get(row)? };
                        for (o, &c) in out.iter_mut().zip(codes) {
                            *o = p.dequantize(c);
                        }
                    }
                    QuantAxis::Cols => {
                        let scales = q.scale.get(start..end)?.iter().zip(q.zero_point.get(start..end)?);
                        for ((o, &c), (&scale, &zero_point)) in out.iter_mut().zip(codes).zip(scales) {
                            *o = QuantParams { scale, zero_point }.dequantize(c);
                        }
                    }
                }
            }
        }
        Some(())
    }
}

/// The transfer latents, one row per vertex: a matrix, or bit-packed codes (1.2).
///
/// Apart from [`Matrix`] because network weights are never coded, and a layer that
/// could hold a codes descriptor (200 bytes) would make a [`Blob`] three times larger
/// for engines that parse on small stacks.
#[derive(Debug, Clone, Copy)]
pub enum Latents<'a> {
    /// f32, f16, or int8 with one scale per column.
    Matrix(Matrix<'a>),
    /// Coded latents (FORMAT.md, "Coded latents").
    Coded {
        /// Rows: one per vertex.
        rows: usize,
        /// Columns: the latent dimension.
        cols: usize,
        /// The records, widths and codebook.
        codes: Codes<'a>,
    },
}

impl Latents<'_> {
    /// Rows: one per vertex.
    pub fn rows(&self) -> usize {
        match self {
            Latents::Matrix(m) => m.rows,
            Latents::Coded { rows, .. } => *rows,
        }
    }

    /// Columns: the latent dimension.
    pub fn cols(&self) -> usize {
        match self {
            Latents::Matrix(m) => m.cols,
            Latents::Coded { cols, .. } => *cols,
        }
    }

    /// The stored dtype (u8 for codes).
    pub fn dtype(&self) -> Dtype {
        match self {
            Latents::Matrix(m) => m.dtype(),
            Latents::Coded { .. } => Dtype::U8,
        }
    }

    /// Decodes row `row` into `out` (`out.len() == cols`). `None` when out of range.
    pub fn row_into(&self, row: usize, out: &mut [f32]) -> Option<()> {
        if out.len() != self.cols() {
            return None;
        }
        match self {
            Latents::Matrix(m) => m.row_segment_into(row, 0, out),
            Latents::Coded { rows, codes, .. } => {
                if row >= *rows {
                    return None;
                }
                out.fill(0.0);
                // Decode the row's block into its place; the other blocks stay 0.
                let mut values = [0.0f32; MAX_LATENT_DIM as usize];
                let c = codes.decode_block_into(row, values.get_mut(..codes.block)?)?;
                let first = c.checked_mul(codes.block)?;
                out.get_mut(first..first.checked_add(codes.block)?)?.copy_from_slice(values.get(..codes.block)?);
                Some(())
            }
        }
    }
}

/// One dense layer of a network: `activation(weight * x + bias)`.
#[derive(Debug, Clone, Copy)]
pub struct DenseLayer<'a> {
    /// Widths and activation.
    pub desc: LayerDesc,
    /// `[outputs, inputs]`, quantized per output channel when int8.
    pub weight: Matrix<'a>,
    /// `[outputs]`.
    pub bias: &'a [f32],
}

/// A validated network: each layer's outputs feed the next one's inputs.
pub type Network<'a> = heapless::Vec<DenseLayer<'a>, MAX_LAYERS>;

/// A validated nbf model blob, borrowing every tensor from the caller's bytes.
#[derive(Debug, Clone)]
pub struct Blob<'a> {
    container: Container<'a>,
    metadata: Metadata,
    light_encoder: Network<'a>,
    dpi: Network<'a>,
    /// What `dpi` is (the flags and its layers, checked).
    head: DpiHead<()>,
    transfer_encoder: Option<Network<'a>>,
    latents: Latents<'a>,
    positions: Option<&'a [[f32; 3]]>,
    light_support: Option<WaveletSupport<'a>>,
}

impl<'a> Blob<'a> {
    /// Validates `bytes` completely (FORMAT.md, "Validation") and borrows from them.
    /// Never panics and never allocates, whatever the bytes.
    ///
    /// # Errors
    ///
    /// The first [`FormatError`] found: a container
    /// [`Container::parse`](crate::Container::parse) refuses, metadata that does not
    /// decode, or sections whose kinds, dtypes or shapes disagree with the metadata.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FormatError> {
        let container = Container::parse(bytes)?;
        let (metadata, rest) = postcard::take_from_bytes::<Metadata>(container.metadata_bytes())
            .map_err(|_| FormatError::MetadataInvalid)?;
        if !rest.is_empty() {
            return Err(FormatError::MetadataTrailingBytes { unused: rest.len() });
        }
        let flags = container.header().flags;
        check_metadata(&metadata, flags)?;
        let head = DpiHead::from_flags(flags, metadata.dpi.len())
            .ok_or(FormatError::InconsistentMetadata { what: "the flags and the DPI layers say no DPI head" })?;
        // Filled in place, layer by layer: a Blob is about 3.5 KB and engines parse on
        // small stacks, so no network is built apart and moved in.
        let mut blob = Self {
            container,
            metadata,
            light_encoder: Network::new(),
            dpi: Network::new(),
            head,
            transfer_encoder: None,
            latents: Latents::Matrix(Matrix { rows: 0, cols: 0, data: MatrixData::F32(&[]) }),
            positions: None,
            light_support: None,
        };
        let (container, metadata) = (&blob.container, &blob.metadata);
        let light_support = if flags & crate::container::FLAG_WAVELET_LIGHT != 0 {
            Some(wavelet_support(container, metadata)?)
        } else {
            None
        };
        fill_network(
            container,
            &metadata.light_encoder,
            (SectionKind::LightEncoderWeight, SectionKind::LightEncoderBias),
            light_support.map(|s| s.per_block as u32),
            &mut blob.light_encoder,
        )?;
        fill_network(container, &metadata.dpi, (SectionKind::DpiWeight, SectionKind::DpiBias), None, &mut blob.dpi)?;
        if let Some(desc) = &metadata.transfer_encoder {
            let network = blob.transfer_encoder.insert(Network::new());
            let kinds = (SectionKind::TransferEncoderWeight, SectionKind::TransferEncoderBias);
            fill_network(container, desc, kinds, None, network)?;
        }
        let latents_key = SectionKey::new(SectionKind::TransferLatents, 0, Role::Data);
        let coded_data = container.find(latents_key).map(|s| s.info.dtype == Dtype::U8);
        let coded_flag = flags & crate::container::FLAG_CODED_LATENTS != 0;
        if coded_data == Some(!coded_flag) {
            return Err(FormatError::BadCodes {
                problem: if coded_flag {
                    "the coded-latents flag is set but the latents are not u8 codes"
                } else {
                    "u8 (coded) latents without the coded-latents flag"
                },
            });
        }
        let latents = if coded_flag {
            coded_latents(container, metadata.vertex_count, metadata.latent_dim)?
        } else {
            Latents::Matrix(matrix(
                container,
                SectionKind::TransferLatents,
                0,
                metadata.vertex_count,
                metadata.latent_dim,
                QuantAxis::Cols,
            )?)
        };
        let positions = vertex_positions(container, metadata.vertex_count)?;
        check_no_stray_sections(container, metadata, light_support.is_some())?;
        blob.latents = latents;
        blob.positions = positions;
        blob.light_support = light_support;
        Ok(blob)
    }

    /// How `y` is made, with the DPI network where there is one: for a feature head
    /// (1.3) the network maps `z_T` to `H` features and the light latent has `D + H +
    /// 1` values.
    pub fn dpi_head(&self) -> DpiHead<&Network<'a>> {
        self.head.map(|()| &self.dpi)
    }

    /// The blob's kind whole: its head, latents and light encoder.
    pub fn shape(&self) -> ModelShape {
        let latents = match self.latents {
            Latents::Matrix(_) => LatentStorage::Matrix,
            Latents::Coded { .. } => LatentStorage::Coded,
        };
        let light = if self.light_support.is_some() { LightEncoding::Wavelet } else { LightEncoding::Dense };
        ModelShape { head: self.head, latents, light }
    }

    /// Values of one channel's light latent: `latent_dim`, or `latent_dim + H + 1`
    /// with the feature head.
    pub fn light_latent_dim(&self) -> usize {
        self.light_encoder.last().map_or(0, |l| l.desc.outputs as usize)
    }

    /// The metadata record.
    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }

    /// The container underneath: header and raw sections, unknown kinds included.
    pub fn container(&self) -> &Container<'a> {
        &self.container
    }

    /// The environment encoder (also the transfer encoder of a shared model).
    pub fn light_encoder(&self) -> &Network<'a> {
        &self.light_encoder
    }

    /// The support of a wavelet light encoder (flag
    /// [`crate::container::FLAG_WAVELET_LIGHT`], 1.4): its first layer reads these
    /// tiled Haar coefficients of the light (`weight.cols` of them per block), not
    /// its `N^2` texels.
    pub fn light_support(&self) -> Option<&WaveletSupport<'a>> {
        self.light_support.as_ref()
    }

    /// The DPI network, input `[z_L; z_T]`.
    pub fn dpi(&self) -> &Network<'a> {
        &self.dpi
    }

    /// The transfer encoder when the blob ships one.
    pub fn transfer_encoder(&self) -> Option<&Network<'a>> {
        self.transfer_encoder.as_ref()
    }

    /// Transfer latents `[vertex_count, latent_dim]`.
    pub fn latents(&self) -> &Latents<'a> {
        &self.latents
    }

    /// Vertex positions when stored.
    pub fn positions(&self) -> Option<&'a [[f32; 3]]> {
        self.positions
    }
}
