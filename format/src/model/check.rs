//! The checks a blob's model passes before any of it is handed out: no stray
//! section, metadata within the limits, every network's shape, and each tensor found,
//! shaped, typed and finite as the metadata says.

use half::f16;

use super::{
    Codes, DenseLayer, Latents, MAX_CLUSTERS, MAX_SUPPORT_BLOCKS, Matrix, MatrixData, Network, QuantAxis, Quantized,
    WaveletSupport,
};
use crate::container::{Container, Section, Values};
use crate::error::FormatError;
use crate::metadata::{Activation, MAX_LATENT_DIM, MAX_RESOLUTION, MAX_WIDTH, Metadata, ModelKind, NetworkDesc};
use crate::quant::MAX_CODE_BITS;
use crate::section::{Dtype, Role, SectionKey, SectionKind};
/// Rejects sections of a known kind that the metadata has no place for (its
/// networks' layers, the latents and their companions, the positions).
pub(super) fn check_no_stray_sections(
    container: &Container<'_>,
    metadata: &Metadata,
    wavelet: bool,
) -> Result<(), FormatError> {
    for section in container.sections() {
        let key = section.info.key;
        let Some(kind) = SectionKind::from_code(key.kind) else { continue };
        let Some(role) = Role::from_code(key.role) else {
            return Err(FormatError::UnexpectedSection { key });
        };
        let index = usize::from(key.index);
        let layers = |net: &NetworkDesc| index < net.len();
        let (present, quantizable) = match kind {
            SectionKind::LightEncoderWeight => (layers(&metadata.light_encoder), true),
            SectionKind::DpiWeight => (layers(&metadata.dpi), true),
            SectionKind::TransferEncoderWeight => (metadata.transfer_encoder.as_ref().is_some_and(layers), true),
            SectionKind::LightEncoderBias => (layers(&metadata.light_encoder), false),
            SectionKind::DpiBias => (layers(&metadata.dpi), false),
            SectionKind::TransferEncoderBias => (metadata.transfer_encoder.as_ref().is_some_and(layers), false),
            SectionKind::TransferLatents => (index == 0, true),
            SectionKind::VertexPositions => (index == 0, false),
        };
        let data_dtype = || container.find(SectionKey { role: Role::Data as u8, ..key }).map(|d| d.info.dtype);
        let companion = match role {
            Role::Data => true,
            Role::Scale | Role::ZeroPoint => quantizable && data_dtype() == Some(Dtype::I8),
            Role::CodeWidths | Role::Codebook => {
                kind == SectionKind::TransferLatents && data_dtype() == Some(Dtype::U8)
            }
            Role::Support => wavelet && kind == SectionKind::LightEncoderWeight && index == 0,
        };
        let expected = present && companion;
        if !expected {
            return Err(FormatError::UnexpectedSection { key });
        }
    }
    Ok(())
}

pub(super) fn check_metadata(m: &Metadata, flags: u32) -> Result<(), FormatError> {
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
    if flags & crate::container::FLAG_FEATURE_HEAD != 0 {
        // 1.3: the DPI maps z_T to H features; the light's latent weighs z_T, the
        // features and a constant: D + H + 1 values.
        if flags & crate::container::FLAG_DOT_PRODUCT != 0 {
            return bad("the feature head holds the dot product: DOT_PRODUCT must not be set with it");
        }
        let features = m.dpi.last().map_or(0, |l| l.outputs);
        check_network(&m.dpi, m.latent_dim, features, "dpi")?;
        check_network(&m.light_encoder, texels, m.latent_dim + features + 1, "light encoder")?;
    } else {
        check_network(&m.light_encoder, texels, m.latent_dim, "light encoder")?;
        // 1.2: with the dot-product head, no DPI layers at all means y = z_L . z_T.
        if !(m.dpi.is_empty() && flags & crate::container::FLAG_DOT_PRODUCT != 0) {
            check_network(&m.dpi, 2 * m.latent_dim, 1, "dpi")?;
        }
    }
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
        return fail(
            "its first layer's inputs differ from what feeds it (N*N for encoders, 2*latent_dim for dpi, latent_dim for a feature head)",
        );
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

/// Validates the layers `desc` describes and appends them to `layers` (empty); the
/// first layer's weight has `first_cols` columns where given (a wavelet support's),
/// else its `inputs`.
pub(super) fn fill_network<'a>(
    c: &Container<'a>,
    desc: &NetworkDesc,
    (weight, bias): (SectionKind, SectionKind),
    first_cols: Option<u32>,
    layers: &mut Network<'a>,
) -> Result<(), FormatError> {
    for (index, layer) in desc.iter().enumerate() {
        let cols = first_cols.filter(|_| index == 0).unwrap_or(layer.inputs);
        let index = index as u16; // < MAX_LAYERS
        let weight_matrix = matrix(c, weight, index, layer.outputs, cols, QuantAxis::Rows)?;
        let bias_key = SectionKey::new(bias, index, Role::Data);
        let bias_section = c.find(bias_key).ok_or(FormatError::MissingSection { key: bias_key })?;
        let bias = f32_vector(&bias_section, bias_key, &[layer.outputs])?;
        layers
            .push(DenseLayer { desc: *layer, weight: weight_matrix, bias })
            .map_err(|_| FormatError::InconsistentMetadata { what: "too many layers" })?;
    }
    Ok(())
}

/// The optional vertex positions, `[vertex_count, 3]` f32.
pub(super) fn vertex_positions<'a>(
    c: &Container<'a>,
    vertex_count: u32,
) -> Result<Option<&'a [[f32; 3]]>, FormatError> {
    let key = SectionKey::new(SectionKind::VertexPositions, 0, Role::Data);
    let Some(section) = c.find(key) else { return Ok(None) };
    let flat = f32_vector(&section, key, &[vertex_count, 3])?;
    let wrong = FormatError::WrongShape { key, expected: [vertex_count, 3, 0, 0], found: section.info.shape };
    Ok(Some(bytemuck::try_cast_slice(flat).map_err(|_| wrong)?))
}

/// The support of a wavelet light encoder: u16 `[blocks, K]` (or `[K]` for one
/// block), `blocks` dividing the first layer's outputs, each row strictly
/// increasing and below `N^2`, N a power of two.
pub(super) fn wavelet_support<'a>(c: &Container<'a>, metadata: &Metadata) -> Result<WaveletSupport<'a>, FormatError> {
    let key = SectionKey::new(SectionKind::LightEncoderWeight, 0, Role::Support);
    let bad = |problem| FormatError::BadSupport { problem };
    let section = c.find(key).ok_or(FormatError::MissingSection { key })?;
    let Some(Values::U16(indices)) = section.values() else { return Err(FormatError::WrongDtype { key }) };
    let [a, b, ..] = section.info.shape;
    let (blocks, per_block) = match section.info.rank {
        1 => (1, a),
        2 => (a, b),
        _ => return Err(FormatError::WrongShape { key, expected: shape_of(&[1, a]), found: section.info.shape }),
    };
    let (blocks, per_block) = (blocks as usize, per_block as usize);
    if !metadata.resolution.is_power_of_two() {
        return Err(bad("the Haar transform needs N to be a power of two"));
    }
    let outputs = metadata.light_encoder.first().map_or(0, |l| l.outputs as usize);
    if blocks == 0 || blocks > MAX_SUPPORT_BLOCKS || !outputs.is_multiple_of(blocks) {
        return Err(bad("the support's blocks (at most 16) must divide the first layer's outputs"));
    }
    let texels = (metadata.resolution as usize).pow(2);
    if per_block == 0 || per_block > texels {
        return Err(bad("a block reads no coefficients or more than the map has"));
    }
    for block in indices.chunks_exact(per_block) {
        if block.windows(2).any(|w| matches!(w, [a, b] if a >= b)) {
            return Err(bad("a block's coefficient indices are not strictly increasing"));
        }
        if block.last().is_some_and(|&i| usize::from(i) >= texels) {
            return Err(bad("a coefficient index is not below N * N"));
        }
    }
    Ok(WaveletSupport { indices, blocks, per_block })
}

/// Coded latents: u8 records `[rows, record_len]`, code widths `[cols]` (each
/// 0..=8, their sum at most `8 * record_len`), codebook `[sum 2^width]`, finite.
pub(super) fn coded_latents<'a>(c: &Container<'a>, rows: u32, cols: u32) -> Result<Latents<'a>, FormatError> {
    let kind = SectionKind::TransferLatents;
    let find = |role| {
        let key = SectionKey::new(kind, 0, role);
        c.find(key).map(|s| (key, s)).ok_or(FormatError::MissingSection { key })
    };
    let bad = |problem| FormatError::BadCodes { problem };
    let (key, data) = find(Role::Data)?;
    let Some(Values::U8(records)) = data.values() else { return Err(FormatError::WrongDtype { key }) };
    let [shape_rows, record_len, ..] = data.info.shape;
    if data.info.rank != 2 || shape_rows != rows {
        return Err(FormatError::WrongShape { key, expected: shape_of(&[rows, record_len]), found: data.info.shape });
    }
    let record_len = record_len as usize;
    let (key, widths_section) = find(Role::CodeWidths)?;
    // [clusters, block], or [block] for one cluster.
    let [a, b, ..] = widths_section.info.shape;
    let (clusters, block) = match widths_section.info.rank {
        1 => (1, a),
        _ => (a, b),
    };
    if widths_section.info.rank > 2 || u64::from(clusters) * u64::from(block) != u64::from(cols) {
        return Err(FormatError::WrongShape { key, expected: shape_of(&[cols]), found: widths_section.info.shape });
    }
    let (clusters, block) = (clusters as usize, block as usize);
    if !clusters.is_power_of_two() || clusters > MAX_CLUSTERS {
        return Err(bad("the cluster count must be 1, 2, 4, 8 or 16"));
    }
    let Some(Values::U8(widths)) = widths_section.values() else { return Err(FormatError::WrongDtype { key }) };
    if widths.iter().any(|&w| w > MAX_CODE_BITS) {
        return Err(bad("a code is wider than 8 bits"));
    }
    let cluster_bits = u64::from(clusters.trailing_zeros());
    let mut cluster_base = [0usize; MAX_CLUSTERS];
    let mut entries = 0u64;
    for (c, cluster) in widths.chunks(block.max(1)).enumerate() {
        let bits: u64 = cluster.iter().map(|&w| u64::from(w)).sum();
        if cluster_bits + bits > (record_len as u64).saturating_mul(8) {
            return Err(bad("the codes of a row need more bits than its record holds"));
        }
        if let Some(slot) = cluster_base.get_mut(c) {
            *slot = usize::try_from(entries).map_err(|_| bad("the codebook is too large"))?;
        }
        entries += cluster.iter().map(|&w| 1u64 << w).sum::<u64>();
    }
    let (key, book_section) = find(Role::Codebook)?;
    let expected = u32::try_from(entries).map_err(|_| bad("the codebook is too large"))?;
    let codebook = f32_vector(&book_section, key, &[expected])?;
    let codes = Codes { records, record_len, widths, codebook, clusters, block, cluster_base };
    Ok(Latents::Coded { rows: rows as usize, cols: cols as usize, codes })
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

pub(super) fn matrix<'a>(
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
        Values::U8(_) | Values::U16(_) | Values::U32(_) => return Err(FormatError::WrongDtype { key }),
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
