//! The writer the trainer uses, laid out as the reader is: the model (this module:
//! `ModelBuf` and its tensors, the model layer of `crate::model`) over the container
//! (`container`, the layer of `crate::container`). It derives the metadata from the
//! tensors it is given, so the two cannot disagree, and it parses its own output
//! before returning it: it never hands out a blob the reader would reject.

pub mod container;

use alloc::string::String;
use alloc::vec::Vec;

use half::f16;

use self::container::{RawSection, write_container_minor};
use crate::aligned::AlignedBytes;
use crate::error::FormatError;
use crate::kind::{DpiHead, LatentStorage, LightEncoding, ModelShape};
use crate::metadata::{Activation, LayerDesc, LightInput, Metadata, ModelKind, NetworkDesc};
use crate::model::Blob;
use crate::quant::{pack_codes, quantize_cols, quantize_rows};
use crate::section::{Dtype, Role, SectionKey, SectionKind};

/// An owned tensor to store.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorBuf {
    /// f32 values.
    F32(Vec<f32>),
    /// f16 values.
    F16(Vec<f16>),
    /// int8 codes with one scale and zero point per channel.
    I8 {
        /// Codes, row-major.
        values: Vec<i8>,
        /// Scales.
        scale: Vec<f32>,
        /// Zero points.
        zero_point: Vec<i8>,
    },
    /// Coded latents (1.2): bit-packed records and per-dimension codebooks.
    Coded {
        /// `rows * record_len` bytes.
        records: Vec<u8>,
        /// Bytes per row.
        record_len: u32,
        /// Blocks (a power of two).
        clusters: u32,
        /// `[clusters, block]` code widths, bits.
        widths: Vec<u8>,
        /// Each dimension's `2^width` values, cluster-major.
        codebook: Vec<f32>,
    },
}

impl TensorBuf {
    /// Bytes of its sections' elements (int8 scales and zero points, coded latents'
    /// widths and codebook included), without table entries or padding.
    pub fn len_bytes(&self) -> usize {
        match self {
            Self::F32(v) => 4 * v.len(),
            Self::F16(v) => 2 * v.len(),
            Self::I8 { values, scale, zero_point } => values.len() + 4 * scale.len() + zero_point.len(),
            Self::Coded { records, widths, codebook, .. } => records.len() + widths.len() + 4 * codebook.len(),
        }
    }

    /// f16 copy of `values` (round to nearest even).
    pub fn f16(values: &[f32]) -> Self {
        Self::F16(values.iter().map(|&v| f16::from_f32(v)).collect())
    }

    /// A weight matrix `[rows, cols]` stored as `dtype` (one of [`Dtype::WEIGHTS`]):
    /// the one place that says how each dtype stores weights.
    ///
    /// # Errors
    ///
    /// [`FormatError::Unrepresentable`] for `Dtype::U8`, `Dtype::U16` and `Dtype::U32`,
    /// which hold codes, indices and words, not weights.
    pub fn weights(dtype: Dtype, values: &[f32], cols: usize) -> Result<Self, FormatError> {
        match dtype {
            Dtype::F32 => Ok(Self::F32(values.to_vec())),
            Dtype::F16 => Ok(Self::f16(values)),
            Dtype::I8 => Ok(Self::quantize_weights(values, cols)),
            Dtype::U8 => Err(FormatError::Unrepresentable { what: "weights cannot be stored as u8 codes" }),
            Dtype::U16 | Dtype::U32 => {
                Err(FormatError::Unrepresentable { what: "weights cannot be stored as integers" })
            }
        }
    }

    /// A weight matrix `[rows, cols]` quantized per output channel (row), symmetric.
    pub fn quantize_weights(values: &[f32], cols: usize) -> Self {
        let (values, scale, zero_point) = quantize_rows(values, cols);
        Self::I8 { values, scale, zero_point }
    }

    /// Latents `[vertices, cols]` quantized per dimension (column), asymmetric.
    pub fn quantize_latents(values: &[f32], cols: usize) -> Self {
        let (values, scale, zero_point) = quantize_cols(values, cols);
        Self::I8 { values, scale, zero_point }
    }

    /// Coded latents (FORMAT.md, "Coded latents"): row `r` belongs to cluster
    /// `clusters_of[r]` and has the codes `codes[r * block ..][..block]` of its block,
    /// `block = widths.len() / clusters`; packed into records of `record_len` bytes.
    ///
    /// # Errors
    ///
    /// [`FormatError::Unrepresentable`] when the inputs disagree: `clusters_of`,
    /// `codes` and `widths` of other lengths than the clusters and rows imply, a code
    /// wider than its width, or a block of codes that does not fit `record_len` bytes.
    pub fn coded(
        clusters_of: &[u32],
        codes: &[u32],
        clusters: u32,
        widths: Vec<u8>,
        codebook: Vec<f32>,
        record_len: u32,
    ) -> Result<Self, FormatError> {
        let bad = FormatError::Unrepresentable { what: "codes do not fit their widths or records" };
        if !clusters.is_power_of_two() || !widths.len().is_multiple_of(clusters as usize) {
            return Err(FormatError::Unrepresentable {
                what: "the cluster count must be a power of two dividing the widths",
            });
        }
        let block = (widths.len() / clusters as usize).max(1);
        let cluster_bits = clusters.trailing_zeros() as u8;
        let mut records = alloc::vec![0u8; clusters_of.len() * record_len as usize];
        for ((&c, codes), record) in
            clusters_of.iter().zip(codes.chunks_exact(block)).zip(records.chunks_exact_mut(record_len as usize))
        {
            let block_widths = widths.get(c as usize * block..(c as usize + 1) * block).ok_or(bad)?;
            let mut all = alloc::vec![c];
            all.extend_from_slice(codes);
            let mut all_widths = alloc::vec![cluster_bits];
            all_widths.extend_from_slice(block_widths);
            pack_codes(&all, &all_widths, record).ok_or(bad)?;
        }
        Ok(Self::Coded { records, record_len, clusters, widths, codebook })
    }

    fn push_sections<'b>(
        &'b self,
        kind: SectionKind,
        index: u16,
        shape: &'b [u32],
        channels: &'b [u32; 1],
        out: &mut Vec<RawSection<'b>>,
    ) {
        let key = |role| SectionKey::new(kind, index, role);
        match self {
            Self::F32(v) => {
                out.push(RawSection { key: key(Role::Data), dtype: Dtype::F32, shape, bytes: bytemuck::cast_slice(v) })
            }
            Self::F16(v) => {
                out.push(RawSection { key: key(Role::Data), dtype: Dtype::F16, shape, bytes: bytemuck::cast_slice(v) })
            }
            Self::I8 { values, scale, zero_point } => {
                out.push(RawSection {
                    key: key(Role::Data),
                    dtype: Dtype::I8,
                    shape,
                    bytes: bytemuck::cast_slice(values),
                });
                out.push(RawSection {
                    key: key(Role::Scale),
                    dtype: Dtype::F32,
                    shape: channels,
                    bytes: bytemuck::cast_slice(scale),
                });
                out.push(RawSection {
                    key: key(Role::ZeroPoint),
                    dtype: Dtype::I8,
                    shape: channels,
                    bytes: bytemuck::cast_slice(zero_point),
                });
            }
            Self::Coded { .. } => {}
        }
    }
}

/// One dense layer to store.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerBuf {
    /// Input width.
    pub inputs: u32,
    /// Output width.
    pub outputs: u32,
    /// Applied after the affine map.
    pub activation: Activation,
    /// `[outputs, inputs]`, row-major.
    pub weight: TensorBuf,
    /// `[outputs]`.
    pub bias: Vec<f32>,
}

/// The support of a wavelet light encoder (FORMAT.md, "Wavelet light encoder"):
/// `blocks` rows of tiled Haar coefficient indices, each strictly increasing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SupportBuf {
    /// Blocks of the first layer's outputs, each reading its own row.
    pub blocks: u32,
    /// `[blocks, per_block]`, row-major.
    pub indices: Vec<u16>,
}

impl SupportBuf {
    /// Coefficients per block: the first layer's weight columns.
    pub fn per_block(&self) -> u32 {
        (self.indices.len() / self.blocks.max(1) as usize) as u32
    }
}

/// Everything a model blob holds, owned; [`ModelBuf::write`] makes the blob.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelBuf {
    /// Separate or shared.
    pub model_kind: ModelKind,
    /// Octahedral map side N.
    pub resolution: u32,
    /// Latent size D.
    pub latent_dim: u32,
    /// Rows of `latents`.
    pub vertex_count: u32,
    /// What the light encoder reads.
    pub light_input: LightInput,
    /// Environment encoder.
    pub light_encoder: Vec<LayerBuf>,
    /// How `y` is made, with the DPI network where there is one: a feature head's maps
    /// D to H and `light_encoder` then to D + H + 1 (its kind sets the flags and the
    /// minor, [`DpiHead::flags`], [`DpiHead::minor`]).
    pub dpi: DpiHead<Vec<LayerBuf>>,
    /// Optional transfer encoder (separate models).
    pub transfer_encoder: Option<Vec<LayerBuf>>,
    /// `[vertex_count, latent_dim]`.
    pub latents: TensorBuf,
    /// Optional vertex positions.
    pub positions: Option<Vec<[f32; 3]>>,
    /// A wavelet light encoder's support (sets [`FLAG_WAVELET_LIGHT`](crate::container::FLAG_WAVELET_LIGHT), minor 4): the
    /// first light encoder layer's weight is then `[outputs, per_block]`.
    pub light_support: Option<SupportBuf>,
    /// Software that wrote it (at most 64 bytes).
    pub producer: String,
    /// Free text (at most 256 bytes).
    pub description: String,
}

fn describe(layers: &[LayerBuf]) -> Result<NetworkDesc, FormatError> {
    let mut desc = NetworkDesc::new();
    for l in layers {
        desc.push(LayerDesc { inputs: l.inputs, outputs: l.outputs, activation: l.activation })
            .map_err(|_| FormatError::Unrepresentable { what: "more than 8 layers in a network" })?;
    }
    Ok(desc)
}

impl ModelBuf {
    /// The DPI network's layers (none for the dot product alone).
    pub fn dpi_layers(&self) -> &[LayerBuf] {
        self.dpi.network().map_or(&[], |layers| layers.as_slice())
    }

    /// The blob's kind: its head, latents and light encoder.
    pub fn shape(&self) -> ModelShape {
        let latents = match self.latents {
            TensorBuf::Coded { .. } => LatentStorage::Coded,
            _ => LatentStorage::Matrix,
        };
        let light = if self.light_support.is_some() { LightEncoding::Wavelet } else { LightEncoding::Dense };
        ModelShape { head: self.dpi.kind(), latents, light }
    }

    /// The metadata record this model is stored with.
    ///
    /// # Errors
    ///
    /// [`FormatError::Unrepresentable`] when a field does not fit its fixed capacity:
    /// more than 8 layers in a network, a producer over 64 bytes, a description over
    /// 256.
    pub fn metadata(&self) -> Result<Metadata, FormatError> {
        Ok(Metadata {
            model_kind: self.model_kind,
            resolution: self.resolution,
            latent_dim: self.latent_dim,
            vertex_count: self.vertex_count,
            light_input: self.light_input,
            light_encoder: describe(&self.light_encoder)?,
            dpi: describe(self.dpi_layers())?,
            transfer_encoder: self.transfer_encoder.as_deref().map(describe).transpose()?,
            producer: heapless::String::try_from(self.producer.as_str())
                .map_err(|_| FormatError::Unrepresentable { what: "producer longer than 64 bytes" })?,
            description: heapless::String::try_from(self.description.as_str())
                .map_err(|_| FormatError::Unrepresentable { what: "description longer than 256 bytes" })?,
        })
    }

    /// Encodes the blob and checks it with the reader.
    ///
    /// # Errors
    ///
    /// [`FormatError::Unrepresentable`] when [`ModelBuf::metadata`] or the container
    /// cannot hold the model; any error the reader (`Blob::parse`) finds in what was
    /// written.
    // Over 80 lines: one list of sections that borrow the shapes declared beside them
    // (each must outlive the list), in table order.
    pub fn write(&self) -> Result<AlignedBytes, FormatError> {
        let metadata = postcard::to_allocvec(&self.metadata()?)
            .map_err(|_| FormatError::Unrepresentable { what: "metadata does not encode" })?;
        let networks = [
            (Some(&self.light_encoder), SectionKind::LightEncoderWeight, SectionKind::LightEncoderBias),
            (self.dpi.network(), SectionKind::DpiWeight, SectionKind::DpiBias),
            (self.transfer_encoder.as_ref(), SectionKind::TransferEncoderWeight, SectionKind::TransferEncoderBias),
        ];
        let mut shapes: Vec<Vec<([u32; 2], [u32; 1])>> = networks
            .iter()
            .map(|(layers, _, _)| {
                layers.map_or(Vec::new(), |ls| ls.iter().map(|l| ([l.outputs, l.inputs], [l.outputs])).collect())
            })
            .collect();
        // A wavelet light encoder's first layer reads its support's coefficients.
        if let (Some(support), Some((first, _))) = (&self.light_support, shapes[0].first_mut()) {
            first[1] = support.per_block();
        }
        let mut sections = Vec::new();
        for ((layers, weight_kind, bias_kind), shapes) in networks.iter().zip(&shapes) {
            for (index, (layer, (weight_shape, bias_shape))) in
                layers.iter().flat_map(|l| l.iter()).zip(shapes).enumerate()
            {
                let index =
                    u16::try_from(index).map_err(|_| FormatError::Unrepresentable { what: "too many layers" })?;
                layer.weight.push_sections(*weight_kind, index, weight_shape, bias_shape, &mut sections);
                sections.push(RawSection {
                    key: SectionKey::new(*bias_kind, index, Role::Data),
                    dtype: Dtype::F32,
                    shape: bias_shape,
                    bytes: bytemuck::cast_slice(&layer.bias),
                });
            }
        }
        let latent_shape = [self.vertex_count, self.latent_dim];
        let latent_channels = [self.latent_dim];
        let record_shape;
        let codebook_shape;
        let widths_shape;
        if let TensorBuf::Coded { records, record_len, clusters, widths, codebook } = &self.latents {
            let key = |role| SectionKey::new(SectionKind::TransferLatents, 0, role);
            record_shape = [self.vertex_count, *record_len];
            widths_shape = [*clusters, self.latent_dim / (*clusters).max(1)];
            let entries = u32::try_from(codebook.len())
                .map_err(|_| FormatError::Unrepresentable { what: "codebook too large" })?;
            codebook_shape = [entries];
            sections.push(RawSection { key: key(Role::Data), dtype: Dtype::U8, shape: &record_shape, bytes: records });
            sections.push(RawSection {
                key: key(Role::CodeWidths),
                dtype: Dtype::U8,
                shape: &widths_shape,
                bytes: widths,
            });
            sections.push(RawSection {
                key: key(Role::Codebook),
                dtype: Dtype::F32,
                shape: &codebook_shape,
                bytes: bytemuck::cast_slice(codebook),
            });
        } else {
            self.latents.push_sections(SectionKind::TransferLatents, 0, &latent_shape, &latent_channels, &mut sections);
        }
        let support_shape;
        if let Some(support) = &self.light_support {
            support_shape = [support.blocks, support.per_block()];
            sections.push(RawSection {
                key: SectionKey::new(SectionKind::LightEncoderWeight, 0, Role::Support),
                dtype: Dtype::U16,
                shape: &support_shape,
                bytes: bytemuck::cast_slice(&support.indices),
            });
        }
        let position_shape = [self.vertex_count, 3];
        if let Some(positions) = &self.positions {
            sections.push(RawSection {
                key: SectionKey::new(SectionKind::VertexPositions, 0, Role::Data),
                dtype: Dtype::F32,
                shape: &position_shape,
                bytes: bytemuck::cast_slice(positions),
            });
        }
        let shape = self.shape();
        let blob = write_container_minor(&metadata, &sections, shape.flags(), shape.minor())?;
        Blob::parse(&blob)?;
        Ok(blob)
    }
}
