//! One test per `FormatError` variant: each malformed blob is rejected with its own error.

use nbf_format::writer::container::seal;
use nbf_format::{
    AlignedBytes, Blob, Container, Dtype, FormatError, ModelKind, Role, SectionKey, SectionKind, TensorBuf,
};
use nbf_tests::samples::{Parts, SampleModel, WeightStorage};

fn valid() -> AlignedBytes {
    SampleModel { weights: WeightStorage::I8, positions: true, ..SampleModel::default() }.build().write().unwrap()
}

/// Parses `bytes` after `edit` and a fresh checksum.
fn parse_edited(edit: impl FnOnce(&mut Vec<u8>)) -> FormatError {
    let mut bytes = valid().to_vec();
    edit(&mut bytes);
    seal(&mut bytes);
    Blob::parse(&AlignedBytes::from_slice(&bytes)).unwrap_err()
}

fn parse_parts(edit: impl FnOnce(&mut Parts)) -> FormatError {
    let mut parts = Parts::of(&valid());
    edit(&mut parts);
    Blob::parse(&parts.write()).unwrap_err()
}

fn entry(i: usize) -> usize {
    64 + 48 * i
}

fn key(kind: SectionKind, index: u16, role: Role) -> SectionKey {
    SectionKey::new(kind, index, role)
}

#[test]
fn too_short_for_header() {
    assert_eq!(Blob::parse(&valid()[..63]).unwrap_err(), FormatError::TooShortForHeader { len: 63 });
}

#[test]
fn misaligned_buffer() {
    let blob = valid();
    let mut shifted = AlignedBytes::zeroed(blob.len() + 1);
    shifted[1..].copy_from_slice(&blob);
    assert!(matches!(Blob::parse(&shifted[1..]), Err(FormatError::MisalignedBuffer { required: 4, remainder: 1 })));
}

#[test]
fn bad_magic() {
    let mut bytes = valid();
    bytes[0] = b'P';
    assert!(matches!(Blob::parse(&bytes), Err(FormatError::BadMagic)));
}

#[test]
fn unsupported_major_version() {
    let e = parse_edited(|b| b[8..10].copy_from_slice(&2u16.to_le_bytes()));
    assert_eq!(e, FormatError::UnsupportedMajorVersion { found: 2, supported: 1 });
}

#[test]
fn length_mismatch_truncated_and_padded() {
    let blob = valid();
    let cut = AlignedBytes::from_slice(&blob[..blob.len() - 1]);
    assert!(matches!(Blob::parse(&cut), Err(FormatError::LengthMismatch { .. })));
    let mut longer = blob.to_vec();
    longer.push(0);
    assert!(matches!(Blob::parse(&AlignedBytes::from_slice(&longer)), Err(FormatError::LengthMismatch { .. })));
}

#[test]
fn checksum_mismatch() {
    let mut bytes = valid();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    assert!(matches!(Blob::parse(&bytes), Err(FormatError::ChecksumMismatch { .. })));
}

#[test]
fn unknown_required_flags() {
    // Bit 4: the first must-understand flag after WAVELET_LIGHT (1.4); bit 16 is optional.
    let e = parse_edited(|b| b[12..16].copy_from_slice(&0x0001_0010u32.to_le_bytes()));
    assert_eq!(e, FormatError::UnknownRequiredFlags { flags: 0x10 });
}

#[test]
fn reserved_not_zero_in_header_and_entry() {
    assert_eq!(parse_edited(|b| b[40] = 1), FormatError::ReservedNotZero { offset: 40 });
    assert_eq!(parse_edited(|b| b[entry(1) + 7] = 1), FormatError::ReservedNotZero { offset: entry(1) + 7 });
    assert_eq!(parse_edited(|b| b[entry(2) + 45] = 1), FormatError::ReservedNotZero { offset: entry(2) + 45 });
}

#[test]
fn too_many_sections() {
    let e = parse_edited(|b| b[32..36].copy_from_slice(&257u32.to_le_bytes()));
    assert_eq!(e, FormatError::TooManySections { count: 257, max: 256 });
}

#[test]
fn metadata_too_large() {
    let e = parse_edited(|b| b[28..32].copy_from_slice(&5000u32.to_le_bytes()));
    assert_eq!(e, FormatError::MetadataTooLarge { len: 5000, max: 4096 });
}

#[test]
fn table_out_of_bounds() {
    // 200 entries of table do not fit in this small blob.
    let e = parse_edited(|b| b[32..36].copy_from_slice(&200u32.to_le_bytes()));
    assert_eq!(e, FormatError::TableOutOfBounds);
}

#[test]
fn unknown_dtype() {
    assert_eq!(parse_edited(|b| b[entry(0) + 5] = 9), FormatError::UnknownDtype { section: 0, code: 9 });
}

#[test]
fn bad_shape() {
    assert_eq!(parse_edited(|b| b[entry(0) + 6] = 0), FormatError::BadShape { section: 0 });
    assert_eq!(parse_edited(|b| b[entry(0) + 6] = 5), FormatError::BadShape { section: 0 });
    // A used dimension of 0.
    assert_eq!(parse_edited(|b| b[entry(0) + 24..entry(0) + 28].fill(0)), FormatError::BadShape { section: 0 });
    // An unused dimension that is not 0.
    assert_eq!(parse_edited(|b| b[entry(0) + 36] = 1), FormatError::BadShape { section: 0 });
}

#[test]
fn section_length_mismatch() {
    let e = parse_edited(|b| {
        let len = u64::from_le_bytes(b[entry(0) + 16..entry(0) + 24].try_into().unwrap());
        b[entry(0) + 16..entry(0) + 24].copy_from_slice(&(len + 1).to_le_bytes());
    });
    assert!(matches!(e, FormatError::SectionLengthMismatch { section: 0, .. }));
}

#[test]
fn section_misaligned() {
    let e = parse_edited(|b| {
        let off = u64::from_le_bytes(b[entry(0) + 8..entry(0) + 16].try_into().unwrap());
        b[entry(0) + 8..entry(0) + 16].copy_from_slice(&(off + 4).to_le_bytes());
    });
    assert!(matches!(e, FormatError::SectionMisaligned { section: 0, .. }));
}

#[test]
fn section_out_of_bounds_past_end_before_data_and_overflowing() {
    let set_offset =
        |b: &mut Vec<u8>, i: usize, off: u64| b[entry(i) + 8..entry(i) + 16].copy_from_slice(&off.to_le_bytes());
    let e = parse_edited(|b| {
        let last = u32::from_le_bytes(b[32..36].try_into().unwrap()) as usize - 1;
        let past = (b.len() as u64).div_ceil(64) * 64;
        set_offset(b, last, past);
    });
    assert!(matches!(e, FormatError::SectionOutOfBounds { .. }));
    assert_eq!(parse_edited(|b| set_offset(b, 0, 0)), FormatError::SectionOutOfBounds { section: 0 });
    let e = parse_edited(|b| set_offset(b, 0, u64::MAX - 63));
    assert_eq!(e, FormatError::SectionOutOfBounds { section: 0 });
}

#[test]
fn sections_overlap() {
    let e = parse_edited(|b| {
        let first = b[entry(0) + 8..entry(0) + 16].to_vec();
        b[entry(1) + 8..entry(1) + 16].copy_from_slice(&first);
    });
    assert_eq!(e, FormatError::SectionsOverlap { previous: 0, section: 1 });
}

#[test]
fn duplicate_section() {
    let e = parse_parts(|p| {
        let copy = p.sections[0].clone();
        p.sections.push(copy);
    });
    assert!(matches!(e, FormatError::DuplicateSection { .. }));
}

/// Every gap a reader allows (after the metadata, between sections, after the last)
/// must be zero, so no byte of an accepted blob is free to change.
#[test]
fn padding_not_zero() {
    let blob = valid();
    let container = Container::parse(&blob).unwrap();
    let header = container.header();
    let metadata_end = 64 + 48 * header.section_count as usize + header.metadata_len as usize;
    let sections: Vec<_> = container.sections().map(|s| (s.info.offset as usize, s.info.len as usize)).collect();
    let after_metadata = std::iter::once(metadata_end..sections[0].0);
    let between = sections.windows(2).map(|w| w[0].0 + w[0].1..w[1].0);
    let gaps: Vec<_> = after_metadata.chain(between).filter(|g| !g.is_empty()).collect();
    assert!(gaps.len() >= 2, "the sample blob has padding after its metadata and between sections");
    for gap in gaps {
        for at in [gap.start, gap.end - 1] {
            assert_eq!(parse_edited(|b| b[at] = 0x80), FormatError::PaddingNotZero { offset: at as u64 });
        }
    }
    // A tail after the last section is a gap too: allowed when zero, refused when not.
    let with_tail = |byte: u8| {
        let mut bytes = blob.to_vec();
        bytes.extend_from_slice(&[0; 64]);
        *bytes.last_mut().unwrap() = byte;
        let len = bytes.len() as u64;
        bytes[16..24].copy_from_slice(&len.to_le_bytes());
        seal(&mut bytes);
        Blob::parse(&AlignedBytes::from_slice(&bytes)).map(|_| ()).map_err(|e| (e, len))
    };
    assert_eq!(with_tail(0), Ok(()));
    let (error, len) = with_tail(1).unwrap_err();
    assert_eq!(error, FormatError::PaddingNotZero { offset: len - 1 });
}

#[test]
fn non_finite_value() {
    let bias = key(SectionKind::DpiBias, 0, Role::Data);
    let e = parse_parts(|p| p.section_mut(bias).bytes[..4].copy_from_slice(&f32::NAN.to_le_bytes()));
    assert!(matches!(e, FormatError::NonFiniteValue { element: 0, .. }));
    let mut model = SampleModel::default().build();
    let nbf_format::DpiHead::Network(layers) = &mut model.dpi else { panic!("the sample model has a DPI network") };
    layers[0].bias[0] = f32::INFINITY;
    assert!(matches!(model.write(), Err(FormatError::NonFiniteValue { .. })), "the writer refuses it too");
}

#[test]
fn metadata_invalid_and_trailing_bytes() {
    let parts = Parts::of(&valid());
    assert_eq!(Blob::parse(&parts.write_with_metadata(&[0xff; 16])).unwrap_err(), FormatError::MetadataInvalid);
    let mut metadata = postcard::to_allocvec(&parts.metadata).unwrap();
    metadata.extend([0, 0]);
    assert_eq!(
        Blob::parse(&parts.write_with_metadata(&metadata)).unwrap_err(),
        FormatError::MetadataTrailingBytes { unused: 2 }
    );
}

#[test]
fn inconsistent_metadata() {
    let e = parse_parts(|p| p.metadata.vertex_count = 0);
    assert!(matches!(e, FormatError::InconsistentMetadata { .. }));
    let e = parse_parts(|p| p.metadata.resolution = 0);
    assert!(matches!(e, FormatError::InconsistentMetadata { .. }));
    let e = parse_parts(|p| {
        p.metadata.model_kind = ModelKind::Shared;
        p.metadata.transfer_encoder = Some(p.metadata.light_encoder.clone());
    });
    assert!(matches!(e, FormatError::InconsistentMetadata { .. }));
}

/// The feature head (1.3): the dot-product flag beside it, a light encoder that does
/// not output D + H + 1, a DPI that does not read D.
#[test]
fn feature_head_shapes() {
    let features =
        SampleModel { feature_head: Some(5), dpi_hidden: vec![], ..SampleModel::default() }.build().write().unwrap();
    let edited = |edit: &dyn Fn(&mut Parts)| {
        let mut parts = Parts::of(&features);
        edit(&mut parts);
        Blob::parse(&parts.write()).unwrap_err()
    };
    let e = edited(&|p| p.flags |= nbf_format::container::FLAG_DOT_PRODUCT);
    assert!(matches!(e, FormatError::InconsistentMetadata { what } if what.contains("feature head")), "{e:?}");
    let e = edited(&|p| p.metadata.light_encoder[0].outputs -= 1);
    assert!(matches!(e, FormatError::BadNetwork { network: "light encoder", .. }), "{e:?}");
    let e = edited(&|p| p.metadata.dpi[0].inputs += 1);
    assert!(matches!(e, FormatError::BadNetwork { network: "dpi", .. }), "{e:?}");
    // Without the flag the same metadata is a DPI of the wrong shape.
    let e = edited(&|p| p.flags &= !nbf_format::container::FLAG_FEATURE_HEAD);
    assert!(matches!(e, FormatError::BadNetwork { .. }), "{e:?}");
}

#[test]
fn bad_network() {
    let e = parse_parts(|p| p.metadata.dpi[0].inputs += 1);
    assert!(matches!(e, FormatError::BadNetwork { network: "dpi", .. }));
    let e = parse_parts(|p| p.metadata.light_encoder.clear());
    assert!(matches!(e, FormatError::BadNetwork { network: "light encoder", .. }));
}

#[test]
fn missing_section() {
    let scale = key(SectionKind::DpiWeight, 1, Role::Scale);
    let e = parse_parts(|p| p.sections.retain(|s| s.key != scale));
    assert_eq!(e, FormatError::MissingSection { key: scale });
}

#[test]
fn unexpected_section() {
    // A fourth DPI layer the metadata does not describe.
    let extra = key(SectionKind::DpiBias, 7, Role::Data);
    let e = parse_parts(|p| {
        let mut s = p.sections[1].clone();
        s.key = extra;
        p.sections.push(s);
    });
    assert_eq!(e, FormatError::UnexpectedSection { key: extra });
    // Scales next to a float tensor.
    let mut parts = Parts::of(&SampleModel::default().build().write().unwrap());
    let weight = key(SectionKind::DpiWeight, 0, Role::Data);
    let rows = parts.section_mut(weight).shape[0];
    let scale = key(SectionKind::DpiWeight, 0, Role::Scale);
    parts.sections.push(nbf_tests::samples::OwnedSection {
        key: scale,
        dtype: Dtype::F32,
        shape: vec![rows],
        bytes: bytemuck_f32(&vec![1.0; rows as usize]),
    });
    assert_eq!(Blob::parse(&parts.write()).unwrap_err(), FormatError::UnexpectedSection { key: scale });
}

fn bytemuck_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn wrong_dtype() {
    let bias = key(SectionKind::DpiBias, 0, Role::Data);
    let e = parse_parts(|p| {
        let s = p.section_mut(bias);
        s.dtype = Dtype::I8;
        s.bytes.truncate(s.bytes.len() / 4);
    });
    assert_eq!(e, FormatError::WrongDtype { key: bias });
}

#[test]
fn wrong_shape() {
    let latents = key(SectionKind::TransferLatents, 0, Role::Data);
    let e = parse_parts(|p| {
        let s = p.section_mut(latents);
        s.shape = vec![s.shape[1], s.shape[0]];
    });
    let FormatError::WrongShape { key: k, expected, found } = e else { panic!("{e:?}") };
    assert_eq!((k, expected, found), (latents, [3, 4, 0, 0], [4, 3, 0, 0]));
}

#[test]
fn bad_scale() {
    let scale = key(SectionKind::TransferLatents, 0, Role::Scale);
    for bad in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
        let e = parse_parts(|p| p.section_mut(scale).bytes[4..8].copy_from_slice(&bad.to_le_bytes()));
        assert_eq!(e, FormatError::BadScale { key: scale, channel: 1 });
    }
}

#[test]
fn unrepresentable() {
    let mut model = SampleModel::default().build();
    model.producer = "x".repeat(65);
    assert!(matches!(model.write(), Err(FormatError::Unrepresentable { .. })));
    let mut model = SampleModel::default().build();
    model.latents = TensorBuf::F32(vec![0.0; 5]);
    assert!(model.write().is_err(), "a latent matrix of the wrong size is refused");
}

#[test]
fn every_error_has_a_message() {
    let errors = [
        parse_edited(|b| b[entry(0) + 5] = 9),
        FormatError::BadMagic,
        FormatError::ChecksumMismatch { stored: 1, computed: 2 },
        FormatError::WrongShape {
            key: key(SectionKind::DpiWeight, 0, Role::Data),
            expected: [4, 8, 0, 0],
            found: [8, 4, 0, 0],
        },
    ];
    let messages: Vec<String> = errors.iter().map(ToString::to_string).collect();
    assert!(messages[0].contains("unknown dtype code 9"), "{}", messages[0]);
    assert!(messages[2].contains("0x00000001") && messages[2].contains("corrupted"));
    assert_eq!(messages[3], "section dpi.weight[0] has shape [8, 4] but the metadata implies [4, 8]");
}

#[test]
fn newer_minor_with_unknown_optional_section_and_flag_parses() {
    let mut parts = Parts::of(&valid());
    parts.sections.push(nbf_tests::samples::OwnedSection {
        key: SectionKey { kind: 0x7777, index: 3, role: 9 },
        dtype: Dtype::F32,
        shape: vec![2],
        bytes: bytemuck_f32(&[f32::NAN, 1.0]),
    });
    let mut bytes = parts.write().to_vec();
    bytes[10..12].copy_from_slice(&9u16.to_le_bytes());
    bytes[12..16].copy_from_slice(&0x8000_0000u32.to_le_bytes());
    seal(&mut bytes);
    let bytes = AlignedBytes::from_slice(&bytes);
    let blob = Blob::parse(&bytes).expect("a newer minor with unknown optional parts is readable");
    assert_eq!(blob.container().header().minor, 9);
    assert_eq!(blob.metadata().vertex_count, 3);
    assert_eq!(Container::parse(&bytes).unwrap().section_count() as usize, parts.sections.len());
}

/// Coded latents (1.2) whose widths, codebook, cluster count or flag do not fit.
#[test]
fn bad_codes() {
    let coded = || {
        let recipe = SampleModel {
            latent_dim: 6,
            dpi_hidden: vec![],
            dot_product: true,
            coded: Some((2, 2)),
            ..SampleModel::default()
        };
        Parts::of(&recipe.build().write().unwrap())
    };
    let widths = key(SectionKind::TransferLatents, 0, Role::CodeWidths);
    let parse = |parts: &Parts| Blob::parse(&parts.write()).unwrap_err();
    let mut p = coded();
    p.section_mut(widths).bytes[0] = 9;
    assert_eq!(parse(&p), FormatError::BadCodes { problem: "a code is wider than 8 bits" });
    let mut p = coded();
    p.section_mut(widths).bytes.iter_mut().for_each(|w| *w = 8);
    assert_eq!(parse(&p), FormatError::BadCodes { problem: "the codes of a row need more bits than its record holds" });
    let mut p = coded();
    p.section_mut(widths).shape = vec![3, 2];
    assert_eq!(parse(&p), FormatError::BadCodes { problem: "the cluster count must be 1, 2, 4, 8 or 16" });
    // The must-understand flag and u8 latents go together.
    let mut p = coded();
    p.flags &= !nbf_format::FLAG_CODED_LATENTS;
    assert_eq!(parse(&p), FormatError::BadCodes { problem: "u8 (coded) latents without the coded-latents flag" });
    let mut p = Parts::of(&SampleModel { dot_product: true, ..SampleModel::default() }.build().write().unwrap());
    p.flags |= nbf_format::FLAG_CODED_LATENTS;
    assert_eq!(
        parse(&p),
        FormatError::BadCodes { problem: "the coded-latents flag is set but the latents are not u8 codes" }
    );
}

/// A wavelet light encoder (1.4) whose support does not fit its flag, its layer or
/// the map.
#[test]
fn bad_support() {
    let wavelet = |resolution, blocks, per_block| {
        let recipe = SampleModel {
            resolution,
            latent_dim: 4,
            encoder_hidden: vec![],
            dpi_hidden: vec![],
            dot_product: true,
            wavelet: Some((blocks, per_block)),
            ..SampleModel::default()
        };
        Parts::of(&recipe.build().write().unwrap())
    };
    let support = key(SectionKind::LightEncoderWeight, 0, Role::Support);
    let parse = |parts: &Parts| Blob::parse(&parts.write()).unwrap_err();
    let bad = |problem| FormatError::BadSupport { problem };
    let index = |p: &mut Parts, i: usize, v: u16| {
        p.section_mut(support).bytes[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes())
    };
    // Indices out of order, repeated, or past the map's 16 texels.
    let mut p = wavelet(4, 2, 3);
    index(&mut p, 1, 0);
    assert_eq!(parse(&p), bad("a block's coefficient indices are not strictly increasing"));
    let mut p = wavelet(4, 2, 3);
    let first = u16::from_le_bytes([p.section_mut(support).bytes[0], p.section_mut(support).bytes[1]]);
    index(&mut p, 1, first);
    assert_eq!(parse(&p), bad("a block's coefficient indices are not strictly increasing"));
    let mut p = wavelet(4, 2, 3);
    index(&mut p, 5, 16);
    assert_eq!(parse(&p), bad("a coefficient index is not below N * N"));
    // Blocks that do not divide the layer's 4 outputs.
    let mut p = wavelet(4, 2, 3);
    p.section_mut(support).shape = vec![3, 2];
    assert_eq!(parse(&p), bad("the support's blocks (at most 16) must divide the first layer's outputs"));
    // A support without the flag, and the flag without a support.
    let mut p = wavelet(4, 1, 5);
    p.flags &= !nbf_format::FLAG_WAVELET_LIGHT;
    assert!(matches!(parse(&p), FormatError::UnexpectedSection { .. } | FormatError::WrongShape { .. }));
    let mut p = Parts::of(&SampleModel { dot_product: true, ..SampleModel::default() }.build().write().unwrap());
    p.flags |= nbf_format::FLAG_WAVELET_LIGHT;
    assert_eq!(parse(&p), FormatError::MissingSection { key: support });
    // The weight must have the support's columns.
    let mut p = wavelet(4, 1, 5);
    p.section_mut(support).shape = vec![1, 4];
    p.section_mut(support).bytes.truncate(8);
    assert!(matches!(parse(&p), FormatError::WrongShape { .. }), "{:?}", parse(&p));
    // u16 where it belongs only.
    let mut p = wavelet(4, 1, 4);
    p.section_mut(support).dtype = nbf_format::Dtype::F16;
    assert_eq!(parse(&p), FormatError::WrongDtype { key: support });
}
