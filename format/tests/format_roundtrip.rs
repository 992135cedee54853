//! Writer -> reader round trips over random shapes and dtypes, at both layers.

use nbf_format::writer::container::write_container;
use nbf_format::{
    Blob, Container, Dtype, Latents, MatrixData, ModelKind, QuantParams, RawSection, SectionKey, TensorBuf,
};
use nbf_tests::samples::{SampleModel, WeightStorage};
use proptest::prelude::*;

fn dtype() -> impl Strategy<Value = Dtype> {
    prop_oneof![Just(Dtype::F32), Just(Dtype::F16), Just(Dtype::I8)]
}

/// (dtype, shape, bytes) of one random section.
fn section() -> impl Strategy<Value = (Dtype, Vec<u32>, Vec<u8>)> {
    (dtype(), prop::collection::vec(1u32..6, 1..=4)).prop_flat_map(|(dtype, shape)| {
        let len = shape.iter().product::<u32>() as usize * dtype.size();
        (Just(dtype), Just(shape), prop::collection::vec(any::<u8>(), len))
    })
}

proptest! {
    #[test]
    fn container_round_trips(
        metadata in prop::collection::vec(any::<u8>(), 0..200),
        sections in prop::collection::vec(section(), 0..12),
        optional_flags in any::<u16>(),
    ) {
        // Kinds from 1000 up are unknown to the model layer: pure container content.
        let keys: Vec<SectionKey> = (0..sections.len()).map(|i| SectionKey { kind: 1000 + i as u16, index: 0, role: 0 }).collect();
        let raw: Vec<RawSection<'_>> = sections
            .iter()
            .zip(&keys)
            .map(|((dtype, shape, bytes), &key)| RawSection { key, dtype: *dtype, shape, bytes })
            .collect();
        let flags = u32::from(optional_flags) << 16;
        let blob = write_container(&metadata, &raw, flags).unwrap();
        let parsed = Container::parse(&blob).unwrap();
        prop_assert_eq!(parsed.header().flags, flags);
        prop_assert_eq!(parsed.metadata_bytes(), &metadata[..]);
        prop_assert_eq!(parsed.section_count() as usize, sections.len());
        for (section, ((dtype, shape, bytes), key)) in parsed.sections().zip(sections.iter().zip(&keys)) {
            prop_assert_eq!(section.info.key, *key);
            prop_assert_eq!(section.info.dtype, *dtype);
            prop_assert_eq!(&section.info.shape[..shape.len()], &shape[..]);
            prop_assert_eq!(section.bytes, &bytes[..]);
            prop_assert_eq!(section.info.offset % 64, 0);
            prop_assert!(section.values().is_some());
        }
    }

    #[test]
    fn model_round_trips(
        shared in any::<bool>(),
        resolution in 1u32..6,
        latent_dim in 1u32..10,
        vertices in 1u32..20,
        encoder_hidden in prop::collection::vec(1u32..12, 0..3),
        dpi_hidden in prop::collection::vec(1u32..12, 0..4),
        weights in 0usize..3,
        latents in 0usize..3,
        transfer_encoder in any::<bool>(),
        positions in any::<bool>(),
        dot_product in any::<bool>(),
        feature_head in prop::option::of(1u32..9),
        seed in any::<u64>(),
    ) {
        // The feature head (1.3) holds the dot product: the two exclude each other.
        let dot_product = dot_product && feature_head.is_none();
        let recipe = SampleModel {
            kind: if shared { ModelKind::Shared } else { ModelKind::Separate },
            resolution, latent_dim, vertices, encoder_hidden, dpi_hidden,
            weights: WeightStorage::ALL[weights], latents: WeightStorage::ALL[latents],
            transfer_encoder, positions, dot_product, seed, hidden_activation: nbf_format::Activation::Relu,
            coded: None, feature_head, wavelet: None,
        };
        // No DPI layers with the dot product is y = z_L . z_T, a 1.2 feature.
        let dot_only = dot_product && recipe.dpi_hidden.is_empty();
        let model = recipe.build();
        let blob = model.write().unwrap();
        let parsed = Blob::parse(&blob).unwrap();
        prop_assert_eq!(parsed.metadata(), &model.metadata().unwrap());
        prop_assert_eq!(parsed.transfer_encoder().is_some(), model.transfer_encoder.is_some());
        prop_assert_eq!(parsed.dpi_head().adds_dot_product(), dot_product);
        prop_assert_eq!(parsed.dpi_head().kind(), model.dpi.kind());
        prop_assert_eq!(parsed.shape(), model.shape());
        let minor = if feature_head.is_some() { 3 } else if dot_only { 2 } else { u16::from(dot_product) };
        prop_assert_eq!(parsed.container().header().minor, minor);
        prop_assert_eq!(matches!(parsed.dpi_head(), nbf_format::DpiHead::FeatureHead(_)), feature_head.is_some());
        prop_assert_eq!(parsed.light_latent_dim() as u32, latent_dim + feature_head.map_or(0, |h| h + 1));
        prop_assert_eq!(parsed.dpi().is_empty(), dot_only);
        prop_assert_eq!(parsed.positions().map(<[_]>::to_vec), model.positions.clone());
        let pairs = parsed.dpi().iter().zip(model.dpi_layers()).chain(parsed.light_encoder().iter().zip(&model.light_encoder));
        for (layer, written) in pairs {
            prop_assert_eq!(layer.bias, &written.bias[..]);
            prop_assert_eq!((layer.weight.rows, layer.weight.cols), (written.outputs as usize, written.inputs as usize));
            match (&layer.weight.data, &written.weight) {
                (MatrixData::F32(a), TensorBuf::F32(b)) => prop_assert_eq!(*a, &b[..]),
                (MatrixData::F16(a), TensorBuf::F16(b)) => prop_assert_eq!(*a, &b[..]),
                (MatrixData::I8(a), TensorBuf::I8 { values, scale, zero_point }) => {
                    prop_assert_eq!(a.values, &values[..]);
                    prop_assert_eq!(a.scale, &scale[..]);
                    prop_assert_eq!(a.zero_point, &zero_point[..]);
                }
                _ => prop_assert!(false, "dtype changed in the round trip"),
            }
        }
    }

    /// The quantization bound FORMAT.md states: half a step inside the covered range.
    #[test]
    fn quantization_error_is_at_most_half_a_step(values in prop::collection::vec(-1.0e3f32..1.0e3, 1..64)) {
        let lo = values.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let abs = values.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for params in [QuantParams::asymmetric(lo, hi), QuantParams::symmetric(abs)] {
            for &v in &values {
                let err = (params.dequantize(params.quantize(v)) - v).abs();
                prop_assert!(err <= params.scale * 0.5 + abs * 1e-6, "{v} -> err {err}, scale {}", params.scale);
            }
            prop_assert_eq!(params.dequantize(params.quantize(0.0)), 0.0);
        }
    }
}

#[test]
fn dequantized_rows_match_the_written_values() {
    let model = SampleModel {
        weights: WeightStorage::I8,
        latents: WeightStorage::I8,
        vertices: 17,
        latent_dim: 7,
        ..SampleModel::default()
    }
    .build();
    let blob = model.write().unwrap();
    let parsed = Blob::parse(&blob).unwrap();
    let Latents::Matrix(m) = parsed.latents() else { panic!("int8 latents are a matrix") };
    let TensorBuf::I8 { values, scale, zero_point } = &model.latents else { unreachable!() };
    let mut row = vec![0.0; m.cols];
    for r in 0..m.rows {
        m.row_into(r, &mut row).unwrap();
        for c in 0..m.cols {
            let expected = scale[c] * (f32::from(values[r * m.cols + c]) - f32::from(zero_point[c]));
            assert_eq!(row[c], expected);
        }
    }
    assert!(m.row_into(m.rows, &mut row).is_none(), "a row past the end is refused");
}

/// Coded latents (1.2): every row reads back as the codebook entries of the codes
/// that went in, decoded here independently of the reader (bit `i` of a record is
/// bit `i % 8` of byte `i / 8`; the cluster index first).
#[test]
fn coded_latents_round_trip() {
    let mut rng = nbf_tests::samples::Rng::new(77);
    for (clusters, block, record_len) in [(1u32, 5usize, 4u32), (2, 30, 32), (4, 60, 64), (16, 9, 9)] {
        let cluster_bits = clusters.trailing_zeros() as usize;
        let mut widths = Vec::new();
        for _ in 0..clusters {
            let mut w: Vec<u8> = (0..block).map(|_| (rng.next_u64() % 9) as u8).collect();
            while w.iter().map(|&b| usize::from(b)).sum::<usize>() + cluster_bits > record_len as usize * 8 {
                let i = (rng.next_u64() % block as u64) as usize;
                w[i] = w[i].saturating_sub(1);
            }
            widths.extend(w);
        }
        let codebook: Vec<f32> = widths.iter().flat_map(|&w| rng.values(1 << w, 3.0)).collect();
        let vertices = 23;
        let cluster_of: Vec<u32> = (0..vertices).map(|_| (rng.next_u64() % u64::from(clusters)) as u32).collect();
        let codes: Vec<u32> = cluster_of
            .iter()
            .flat_map(|&c| {
                widths[c as usize * block..][..block]
                    .iter()
                    .map(|&b| (rng.next_u64() % (1 << b)) as u32)
                    .collect::<Vec<_>>()
            })
            .collect();
        let latents =
            TensorBuf::coded(&cluster_of, &codes, clusters, widths.clone(), codebook.clone(), record_len).unwrap();
        let TensorBuf::Coded { records, .. } = &latents else { unreachable!() };
        let mut buf = SampleModel {
            latent_dim: clusters * block as u32,
            vertices,
            dpi_hidden: vec![],
            dot_product: true,
            ..SampleModel::default()
        }
        .build();
        buf.latents = latents.clone();
        let bytes = buf.write().unwrap();
        let blob = Blob::parse(&bytes).unwrap();
        let m = blob.latents();
        assert!(matches!(m, Latents::Coded { .. }));
        let bit = |record: &[u8], i: usize| (record[i / 8] >> (i % 8)) & 1;
        let mut row = vec![0.0f32; m.cols()];
        for (r, &c) in cluster_of.iter().enumerate() {
            let record = &records[r * record_len as usize..][..record_len as usize];
            let index: usize = (0..cluster_bits).map(|i| usize::from(bit(record, i)) << i).sum();
            assert_eq!(index, c as usize, "row {r}: cluster index");
            m.row_into(r, &mut row).unwrap();
            let base: usize = widths[..c as usize * block].iter().map(|&w| 1usize << w).sum();
            let (mut at, mut entry) = (cluster_bits, base);
            for (k, &value) in row.iter().enumerate() {
                let in_block = k / block == c as usize;
                if !in_block {
                    assert_eq!(value, 0.0, "row {r} column {k}: outside its cluster's block");
                    continue;
                }
                let w = usize::from(widths[k]);
                let code: usize = (0..w).map(|i| usize::from(bit(record, at + i)) << i).sum();
                assert_eq!(code as u32, codes[r * block + k % block], "row {r} column {k}: code");
                assert_eq!(value, codebook[entry + code], "row {r} column {k}: value");
                at += w;
                entry += 1 << w;
            }
        }
    }
}
