//! The model layer of a blob: metadata decoded, every tensor the model needs found,
//! shaped and typed as the metadata says.

use half::f16;

use crate::container::{Container, Section, Values};
use crate::error::FormatError;
use crate::metadata::{
    Activation, LayerDesc, MAX_LATENT_DIM, MAX_LAYERS, MAX_RESOLUTION, MAX_WIDTH, Metadata, ModelKind, NetworkDesc,
};
use crate::quant::QuantParams;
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
    transfer_encoder: Option<Network<'a>>,
    latents: Matrix<'a>,
    positions: Option<&'a [[f32; 3]]>,
}

impl<'a> Blob<'a> {
    /// Validates `bytes` completely (FORMAT.md, "Validation") and borrows from them.
    /// Never panics and never allocates, whatever the bytes.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FormatError> {
        let container = Container::parse(bytes)?;
        let (metadata, rest) = postcard::take_from_bytes::<Metadata>(container.metadata_bytes())
            .map_err(|_| FormatError::MetadataInvalid)?;
        if !rest.is_empty() {
            return Err(FormatError::MetadataTrailingBytes { unused: rest.len() });
        }
        check_metadata(&metadata)?;
        let light_encoder = network(
            &container,
            &metadata.light_encoder,
            SectionKind::LightEncoderWeight,
            SectionKind::LightEncoderBias,
        )?;
        let dpi = network(&container, &metadata.dpi, SectionKind::DpiWeight, SectionKind::DpiBias)?;
        let transfer_encoder = match &metadata.transfer_encoder {
            Some(desc) => {
                Some(network(&container, desc, SectionKind::TransferEncoderWeight, SectionKind::TransferEncoderBias)?)
            }
            None => None,
        };
        let latents = matrix(
            &container,
            SectionKind::TransferLatents,
            0,
            metadata.vertex_count,
            metadata.latent_dim,
            QuantAxis::Cols,
        )?;
        let positions_key = SectionKey::new(SectionKind::VertexPositions, 0, Role::Data);
        let positions = match container.find(positions_key) {
            None => None,
            Some(section) => {
                let flat = f32_vector(&section, positions_key, &[metadata.vertex_count, 3])?;
                Some(bytemuck::try_cast_slice(flat).map_err(|_| FormatError::WrongShape {
                    key: positions_key,
                    expected: [metadata.vertex_count, 3, 0, 0],
                    found: section.info.shape,
                })?)
            }
        };
        let blob = Self { container, metadata, light_encoder, dpi, transfer_encoder, latents, positions };
        blob.check_no_stray_sections()?;
        Ok(blob)
    }

    /// Whether the DPI's output adds the dot product of the two latents (flag
    /// [`crate::container::FLAG_DOT_PRODUCT`]): `y = MLP([z_L; z_T]) + z_L . z_T`.
    pub fn dpi_adds_dot_product(&self) -> bool {
        self.container.header().flags & crate::container::FLAG_DOT_PRODUCT != 0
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

    /// The DPI network, input `[z_L; z_T]`.
    pub fn dpi(&self) -> &Network<'a> {
        &self.dpi
    }

    /// The transfer encoder when the blob ships one.
    pub fn transfer_encoder(&self) -> Option<&Network<'a>> {
        self.transfer_encoder.as_ref()
    }

    /// Transfer latents `[vertex_count, latent_dim]`.
    pub fn latents(&self) -> &Matrix<'a> {
        &self.latents
    }

    /// Vertex positions when stored.
    pub fn positions(&self) -> Option<&'a [[f32; 3]]> {
        self.positions
    }

    /// Rejects sections of a known kind that the metadata has no place for.
    fn check_no_stray_sections(&self) -> Result<(), FormatError> {
        for section in self.container.sections() {
            let key = section.info.key;
            let Some(kind) = SectionKind::from_code(key.kind) else { continue };
            let Some(role) = Role::from_code(key.role) else {
                return Err(FormatError::UnexpectedSection { key });
            };
            let index = usize::from(key.index);
            let layers = |net: &Network<'_>| index < net.len();
            let (present, quantizable) = match kind {
                SectionKind::LightEncoderWeight => (layers(&self.light_encoder), true),
                SectionKind::DpiWeight => (layers(&self.dpi), true),
                SectionKind::TransferEncoderWeight => (self.transfer_encoder.as_ref().is_some_and(layers), true),
                SectionKind::LightEncoderBias => (layers(&self.light_encoder), false),
                SectionKind::DpiBias => (layers(&self.dpi), false),
                SectionKind::TransferEncoderBias => (self.transfer_encoder.as_ref().is_some_and(layers), false),
                SectionKind::TransferLatents => (index == 0, true),
                SectionKind::VertexPositions => (index == 0, false),
            };
            let data_is_i8 = || {
                self.container
                    .find(SectionKey { role: Role::Data as u8, ..key })
                    .is_some_and(|data| data.info.dtype == Dtype::I8)
            };
            let expected = present && (role == Role::Data || (quantizable && data_is_i8()));
            if !expected {
                return Err(FormatError::UnexpectedSection { key });
            }
        }
        Ok(())
    }
}

fn check_metadata(m: &Metadata) -> Result<(), FormatError> {
    let bad = |what| Err(FormatError::InconsistentMetadata { what });
    if !(1..=MAX_RESOLUTION).contains(&m.resolution) {
        return bad("resolution must be 1..=1024");
    }
    if !(1..=MAX_LATENT_DIM).contains(&m.latent_dim) {
        return bad("latent_dim must be 1..=1024");
    }
    if m.vertex_count == 0 {
        return bad("vertex_count must be at least 1");
    }
    let texels = m.resolution * m.resolution;
    check_network(&m.light_encoder, texels, m.latent_dim, "light encoder")?;
    check_network(&m.dpi, 2 * m.latent_dim, 1, "dpi")?;
    match (&m.transfer_encoder, m.model_kind) {
        (Some(_), ModelKind::Shared) => bad("a shared model's transfer encoder is its light encoder; store none"),
        (Some(net), ModelKind::Separate) => check_network(net, texels, m.latent_dim, "transfer encoder"),
        (None, _) => Ok(()),
    }
}

fn check_network(net: &NetworkDesc, inputs: u32, outputs: u32, network: &'static str) -> Result<(), FormatError> {
    let fail = |problem| Err(FormatError::BadNetwork { network, problem });
    let (Some(first), Some(last)) = (net.first(), net.last()) else { return fail("it has no layers") };
    if first.inputs != inputs {
        return fail("its first layer's inputs differ from what feeds it (N*N for encoders, 2*latent_dim for dpi)");
    }
    if net.windows(2).any(|pair| matches!(pair, [a, b] if a.outputs != b.inputs)) {
        return fail("a layer's outputs differ from the next layer's inputs");
    }
    if last.outputs != outputs {
        return fail("its last layer's outputs differ from what it must produce (latent_dim for encoders, 1 for dpi)");
    }
    if net.iter().any(|l| l.outputs > MAX_WIDTH) {
        return fail("a layer is wider than 4096");
    }
    if net.iter().any(|l| matches!(l.activation, Activation::LeakyRelu(s) if !s.is_finite())) {
        return fail("a leaky relu slope is not finite");
    }
    Ok(())
}

fn network<'a>(
    c: &Container<'a>,
    desc: &NetworkDesc,
    weight: SectionKind,
    bias: SectionKind,
) -> Result<Network<'a>, FormatError> {
    let mut layers = Network::new();
    for (index, layer) in desc.iter().enumerate() {
        let index = index as u16; // < MAX_LAYERS
        let weight_matrix = matrix(c, weight, index, layer.outputs, layer.inputs, QuantAxis::Rows)?;
        let bias_key = SectionKey::new(bias, index, Role::Data);
        let bias_section = c.find(bias_key).ok_or(FormatError::MissingSection { key: bias_key })?;
        let bias = f32_vector(&bias_section, bias_key, &[layer.outputs])?;
        layers
            .push(DenseLayer { desc: *layer, weight: weight_matrix, bias })
            .map_err(|_| FormatError::InconsistentMetadata { what: "too many layers" })?;
    }
    Ok(layers)
}

fn shape_of(dims: &[u32]) -> [u32; 4] {
    let mut shape = [0; 4];
    for (slot, &d) in shape.iter_mut().zip(dims) {
        *slot = d;
    }
    shape
}

fn check_shape(section: &Section<'_>, key: SectionKey, dims: &[u32]) -> Result<(), FormatError> {
    let expected = shape_of(dims);
    if section.info.shape != expected {
        return Err(FormatError::WrongShape { key, expected, found: section.info.shape });
    }
    Ok(())
}

fn check_finite<T: Copy>(values: &[T], section: &Section<'_>, to_f32: impl Fn(T) -> f32) -> Result<(), FormatError> {
    match values.iter().position(|&v| !to_f32(v).is_finite()) {
        Some(element) => Err(FormatError::NonFiniteValue { section: section.position, element: element as u64 }),
        None => Ok(()),
    }
}

/// An f32 section of exactly `dims`, every value finite.
fn f32_vector<'a>(section: &Section<'a>, key: SectionKey, dims: &[u32]) -> Result<&'a [f32], FormatError> {
    check_shape(section, key, dims)?;
    let Some(Values::F32(values)) = section.values() else { return Err(FormatError::WrongDtype { key }) };
    check_finite(values, section, |v| v)?;
    Ok(values)
}

fn matrix<'a>(
    c: &Container<'a>,
    kind: SectionKind,
    index: u16,
    rows: u32,
    cols: u32,
    axis: QuantAxis,
) -> Result<Matrix<'a>, FormatError> {
    let key = SectionKey::new(kind, index, Role::Data);
    let section = c.find(key).ok_or(FormatError::MissingSection { key })?;
    let dims = [rows, cols];
    check_shape(&section, key, &dims)?;
    let data = match section.values().ok_or(FormatError::WrongDtype { key })? {
        Values::F32(v) => {
            check_finite(v, &section, |x| x)?;
            MatrixData::F32(v)
        }
        Values::F16(v) => {
            check_finite(v, &section, f16::to_f32)?;
            MatrixData::F16(v)
        }
        Values::I8(values) => {
            let channels = match axis {
                QuantAxis::Rows => dims[0],
                QuantAxis::Cols => dims[1],
            };
            let scale_key = SectionKey::new(kind, index, Role::Scale);
            let scale_section = c.find(scale_key).ok_or(FormatError::MissingSection { key: scale_key })?;
            check_shape(&scale_section, scale_key, &[channels])?;
            let Some(Values::F32(scale)) = scale_section.values() else {
                return Err(FormatError::WrongDtype { key: scale_key });
            };
            if let Some(channel) = scale.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(FormatError::BadScale { key: scale_key, channel: channel as u32 });
            }
            let zero_key = SectionKey::new(kind, index, Role::ZeroPoint);
            let zero_section = c.find(zero_key).ok_or(FormatError::MissingSection { key: zero_key })?;
            check_shape(&zero_section, zero_key, &[channels])?;
            let Some(Values::I8(zero_point)) = zero_section.values() else {
                return Err(FormatError::WrongDtype { key: zero_key });
            };
            MatrixData::I8(Quantized { values, scale, zero_point, axis })
        }
    };
    Ok(Matrix { rows: rows as usize, cols: cols as usize, data })
}
