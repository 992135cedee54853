//! The fuzz targets' bodies. `fuzz/fuzz_targets/*.rs` call these, and
//! `tests/fuzz_replay.rs` runs every committed seed and crash input through them.
//! A panic here is a bug: in the parser, or a writer/reader disagreement.

use arbitrary::{Arbitrary, Unstructured};
use nbf_format::writer::container::seal;
use nbf_format::{AlignedBytes, Blob, Container, ModelKind, Values};

use crate::samples::{SampleModel, WeightStorage};

/// Reads every element of every section, and every row of every matrix through the
/// dequantizing accessor, so that an out-of-bounds view would be hit.
pub fn touch(blob: &Blob<'_>) -> f64 {
    let mut sum = 0.0f64;
    for section in blob.container().sections() {
        match section.values().expect("a validated section must cast to its dtype") {
            Values::F32(v) => sum += v.iter().map(|&x| f64::from(x)).sum::<f64>(),
            Values::F16(v) => sum += v.iter().map(|&x| f64::from(x.to_f32())).sum::<f64>(),
            Values::I8(v) => sum += v.iter().map(|&x| f64::from(x)).sum::<f64>(),
            Values::U8(v) => sum += v.iter().map(|&x| f64::from(x)).sum::<f64>(),
            Values::U16(v) => sum += v.iter().map(|&x| f64::from(x)).sum::<f64>(),
            Values::U32(v) => sum += v.iter().map(|&x| f64::from(x)).sum::<f64>(),
        }
    }
    let networks = [Some(blob.light_encoder()), Some(blob.dpi()), blob.transfer_encoder()];
    let matrices = networks.into_iter().flatten().flat_map(|n| n.iter().map(|l| l.weight));
    for m in matrices {
        let mut row = vec![0.0f32; m.cols];
        for r in 0..m.rows {
            m.row_into(r, &mut row).expect("every row of a validated matrix is readable");
            sum += row.iter().map(|&x| f64::from(x)).sum::<f64>();
        }
    }
    let latents = blob.latents();
    let mut row = vec![0.0f32; latents.cols()];
    for r in 0..latents.rows() {
        latents.row_into(r, &mut row).expect("every row of validated latents is readable");
        sum += row.iter().map(|&x| f64::from(x)).sum::<f64>();
    }
    for p in blob.positions().unwrap_or_default() {
        sum += p.iter().map(|&x| f64::from(x)).sum::<f64>();
    }
    sum
}

/// Target `parse_bytes`: arbitrary bytes, as a file would deliver them.
pub fn parse_bytes(data: &[u8]) {
    let buffer = AlignedBytes::from_slice(data);
    let _ = Container::parse(&buffer);
    if let Ok(blob) = Blob::parse(&buffer) {
        std::hint::black_box(touch(&blob));
    }
}

/// A sample model's shape, from fuzzer bytes.
#[derive(Debug, Arbitrary)]
pub struct FuzzRecipe {
    shared: bool,
    resolution: u8,
    latent_dim: u8,
    vertices: u8,
    encoder_hidden: Vec<u8>,
    dpi_hidden: Vec<u8>,
    weights: u8,
    latents: u8,
    transfer_encoder: bool,
    positions: bool,
    dot_product: bool,
    coded: u8,
    seed: u64,
}

impl FuzzRecipe {
    fn recipe(&self) -> SampleModel {
        let width = |w: &u8| u32::from(w % 8) + 1;
        let storage = |s: u8| WeightStorage::ALL[usize::from(s % 3)];
        // Coded latents (1.2) in a quarter of the recipes: 1, 2 or 4 clusters.
        let coded =
            self.coded.is_multiple_of(4).then(|| (1u32 << (self.coded % 3), u32::from(self.coded / 4 % 16) + 1));
        let clusters = coded.map_or(1, |(c, _)| c);
        // A feature head (1.3) in a fifth of the rest, with 1..=8 features.
        let feature_head = (coded.is_none() && self.seed % 5 == 1).then(|| (self.seed >> 8) as u32 % 8 + 1);
        let resolution = u32::from(self.resolution % 4) + 1;
        // A wavelet light encoder (1.4) in a seventh, where N is a power of two: one
        // block of 1..=N^2 coefficients.
        let texels = u64::from(resolution * resolution);
        let wavelet =
            (resolution.is_power_of_two() && self.seed % 7 == 3).then(|| (1, ((self.seed >> 16) % texels) as u32 + 1));
        SampleModel {
            kind: if self.shared { ModelKind::Shared } else { ModelKind::Separate },
            resolution,
            latent_dim: clusters * (u32::from(self.latent_dim % 8) + 1),
            vertices: u32::from(self.vertices % 8) + 1,
            encoder_hidden: self.encoder_hidden.iter().take(3).map(width).collect(),
            dpi_hidden: self.dpi_hidden.iter().take(3).map(width).collect(),
            weights: storage(self.weights),
            latents: storage(self.latents),
            transfer_encoder: self.transfer_encoder,
            positions: self.positions,
            dot_product: feature_head.is_none() && (self.dot_product || coded.is_some()),
            coded,
            feature_head,
            wavelet,
            hidden_activation: nbf_format::Activation::LeakyRelu(0.01),
            seed: self.seed,
        }
    }
}

/// A field of a section table entry, at its byte offset within the entry.
#[derive(Debug, Clone, Copy, Arbitrary)]
pub enum EntryField {
    /// u16 at 0.
    Kind,
    /// u16 at 2.
    Index,
    /// u8 at 4.
    Role,
    /// u8 at 5.
    Dtype,
    /// u8 at 6.
    Rank,
    /// u64 at 8.
    Offset,
    /// u64 at 16.
    Length,
    /// u32 at 24 + 4 * (d % 4).
    Dim(u8),
}

/// One corruption of a valid blob.
#[derive(Debug, Clone, Copy, Arbitrary)]
pub enum Edit {
    /// Flip one bit anywhere.
    FlipBit {
        /// Position, modulo the length.
        at: u32,
        /// Bit, modulo 8.
        bit: u8,
    },
    /// Overwrite a little-endian u32 in the header (offset modulo 64).
    HeaderU32 {
        /// Offset.
        at: u8,
        /// Value.
        value: u32,
    },
    /// Overwrite a field of one section entry (section modulo the count).
    Entry {
        /// Section.
        section: u8,
        /// Field.
        field: EntryField,
        /// Value, truncated to the field's width.
        value: u64,
    },
    /// Overwrite one byte of the metadata record (offset modulo its length).
    Metadata {
        /// Offset.
        at: u16,
        /// Value.
        value: u8,
    },
    /// Cut the blob to `len` bytes (modulo the length).
    Truncate {
        /// New length.
        len: u32,
    },
    /// Append zero bytes.
    Append {
        /// How many.
        count: u8,
    },
}

/// Input of target `near_valid`: a valid blob, then corruptions, then (usually) a new
/// checksum so that the corruption reaches the validation behind it.
#[derive(Debug, Arbitrary)]
pub struct NearValid {
    recipe: FuzzRecipe,
    edits: Vec<Edit>,
    keep_checksum: bool,
}

fn put(bytes: &mut [u8], at: usize, value: &[u8]) {
    if let Some(slot) = bytes.get_mut(at..at + value.len()) {
        slot.copy_from_slice(value);
    }
}

fn apply(bytes: &mut Vec<u8>, edit: Edit) {
    let len = bytes.len().max(1);
    let count = u32::from_le_bytes(bytes[32..36].try_into().unwrap()) as usize;
    let metadata_len = u32::from_le_bytes(bytes[28..32].try_into().unwrap()) as usize;
    match edit {
        Edit::FlipBit { at, bit } => {
            let at = at as usize % len;
            bytes[at] ^= 1 << (bit % 8);
        }
        Edit::HeaderU32 { at, value } => put(bytes, usize::from(at % 61), &value.to_le_bytes()),
        Edit::Entry { section, field, value } => {
            let entry = 64 + 48 * (usize::from(section) % count.max(1));
            let v = value.to_le_bytes();
            match field {
                EntryField::Kind => put(bytes, entry, &v[..2]),
                EntryField::Index => put(bytes, entry + 2, &v[..2]),
                EntryField::Role => put(bytes, entry + 4, &v[..1]),
                EntryField::Dtype => put(bytes, entry + 5, &v[..1]),
                EntryField::Rank => put(bytes, entry + 6, &v[..1]),
                EntryField::Offset => put(bytes, entry + 8, &v),
                EntryField::Length => put(bytes, entry + 16, &v),
                EntryField::Dim(d) => put(bytes, entry + 24 + 4 * usize::from(d % 4), &v[..4]),
            }
        }
        Edit::Metadata { at, value } => {
            let at = 64 + 48 * count + usize::from(at) % metadata_len.max(1);
            put(bytes, at, &[value]);
        }
        Edit::Truncate { len: new_len } => bytes.truncate(new_len as usize % len),
        Edit::Append { count } => bytes.extend(std::iter::repeat_n(0, usize::from(count))),
    }
}

impl NearValid {
    /// The recipe's blob (which must parse: the writer and the reader agree),
    /// corrupted by the edits and, unless `keep_checksum`, sealed again.
    fn corrupted_blob(&self) -> Vec<u8> {
        let model = self.recipe.recipe().build();
        let blob = model.write().expect("the writer accepts every sample recipe");
        let parsed = Blob::parse(&blob).expect("a blob fresh from the writer parses");
        assert_eq!(parsed.metadata(), &model.metadata().unwrap());
        let mut bytes = blob.to_vec();
        for &edit in self.edits.iter().take(8) {
            if bytes.len() < 64 {
                break;
            }
            apply(&mut bytes, edit);
        }
        if !self.keep_checksum {
            seal(&mut bytes);
        }
        bytes
    }
}

/// Target `near_valid`: a corrupted near-valid blob through the parser.
pub fn near_valid(input: &NearValid) {
    parse_bytes(&input.corrupted_blob());
}

/// `near_valid` on raw fuzzer bytes, decoded exactly as libfuzzer-sys decodes them.
pub fn near_valid_bytes(data: &[u8]) {
    if let Ok(input) = NearValid::arbitrary_take_rest(Unstructured::new(data)) {
        near_valid(&input);
    }
}

/// Target `shade`: input byte 0 picks raw bytes (even) or a near-valid recipe (odd)
/// for the rest; a blob that parses as a model is lit by a constant and a random
/// environment, and every vertex is shaded. Nothing may panic, and a call that
/// returns Ok gives finite radiance: a valid blob may hold weights near f32::MAX whose
/// products overflow, which is `Error::Overflow`, never NaN or infinity.
pub fn shade(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else { return };
    let bytes = if mode & 1 == 0 {
        rest.to_vec()
    } else {
        let Ok(input) = NearValid::arbitrary_take_rest(Unstructured::new(rest)) else { return };
        input.corrupted_blob()
    };
    shade_blob(&AlignedBytes::from_slice(&bytes), mode);
}

fn shade_blob(bytes: &[u8], mode: u8) {
    let Ok(model) = nbf_runtime::Model::parse(bytes) else { return };
    let texels = model.resolution() as usize * model.resolution() as usize;
    let scale = f32::from(mode >> 1) * 100.0;
    let envs =
        [vec![[1.0f32; 3]; texels], (0..texels).map(|t| [(t % 7) as f32 * scale, 0.0, (t % 3) as f32]).collect()];
    let mut out = vec![[0.0f32; 3]; model.vertex_count() as usize];
    for env in &envs {
        let overflow = |e: &nbf_runtime::Error| matches!(e, nbf_runtime::Error::Overflow { .. });
        let light = match model.encode_light(env) {
            Ok(light) => light,
            Err(e) if overflow(&e) => continue,
            Err(e) => panic!("a finite environment of the right size encodes: {e}"),
        };
        match model.shade(&light, 0, [0.8; 3], &mut out) {
            Ok(()) => assert!(out.iter().flatten().all(|v| v.is_finite()), "Ok with a non-finite radiance"),
            Err(e) if overflow(&e) => {}
            Err(e) => panic!("every vertex of the model shades: {e}"),
        }
        std::hint::black_box(&out);
        // Coded latents by the light's lookup table too (its unchecked reads).
        if model.light_table_len() > 0 {
            let mut entries = vec![nbf_runtime::TableEntry::default(); model.light_table_len()];
            let table = model.light_table(&light, &mut entries).expect("a coded model's light has a table");
            match model.shade_table(&table, 0, [0.8; 3], &mut out) {
                Ok(()) => assert!(out.iter().flatten().all(|v| v.is_finite()), "Ok with a non-finite radiance"),
                Err(e) if overflow(&e) => {}
                Err(e) => panic!("every vertex of the model shades by table: {e}"),
            }
            std::hint::black_box(&out);
        }
    }
}

/// Target `prepared_map`: the prepared resampler (`resample::PreparedMap`) on storage
/// a caller keeps, which the C ABI takes back as bytes. Input byte 0 even: the rest
/// is the storage itself (little-endian f32s), read back and turned. Odd: the next
/// bytes choose an equirect or a cubemap of at most 16 pixels a side (small, so that
/// the exact resampler that checks the energy is fast), N at most 16 and the pixels; the map is prepared, turned, and its energy must be the source's;
/// then the rest of the input overwrites floats of the storage, which is read back
/// and turned again. Nothing may panic, and a turn that returns Ok gives finite
/// texels.
pub fn prepared_map(data: &[u8]) {
    use nbf_runtime::resample::{Cubemap, Equirect, PreparedMap, energy};
    let Some((&mode, rest)) = data.split_first() else { return };
    let turn = glam::Quat::from_euler(glam::EulerRot::YXZ, f32::from(mode) * 0.1, 0.3, -0.2);
    let turned = |storage: &[f32]| {
        let Ok(map) = PreparedMap::from_storage(storage) else { return None };
        let mut out = vec![[0.0f32; 3]; (map.n() * map.n()) as usize];
        let ok = map.resample_into(turn, &mut out).is_ok();
        assert!(!ok || out.iter().flatten().all(|v| v.is_finite()), "Ok with a non-finite texel");
        ok.then_some((map.n(), out))
    };
    if mode & 1 == 0 {
        let floats: Vec<f32> = rest.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        turned(&floats);
        return;
    }
    let [shape, side, n, rest @ ..] = rest else { return };
    let (side, n) = (u32::from(side % 16) + 1, u32::from(n % 16) + 1);
    let (pixel_count, cube) = if shape & 1 == 0 { (2 * side * side, false) } else { (6 * side * side, true) };
    let mut bytes = rest.iter().copied().cycle();
    let pixels: Vec<[f32; 3]> =
        (0..pixel_count).map(|_| std::array::from_fn(|_| f32::from(bytes.next().unwrap_or(1)) * 0.25)).collect();
    let mut storage;
    let source_energy = if cube {
        let src = Cubemap { size: side, pixels: &pixels };
        storage = vec![0.0f32; PreparedMap::cubemap_storage_len(side, n).expect("within the limits")];
        PreparedMap::from_cubemap(&src, n, &mut storage).expect("a finite cubemap prepares");
        let mut exact = vec![[0.0f32; 3]; (n * n) as usize];
        nbf_runtime::resample::resample_cubemap(&src, glam::Quat::IDENTITY, n, &mut exact).unwrap();
        energy(&exact, n)
    } else {
        let src = Equirect { width: 2 * side, height: side, pixels: &pixels };
        storage = vec![0.0f32; PreparedMap::equirect_storage_len(2 * side, side, n).expect("within the limits")];
        PreparedMap::from_equirect(&src, n, &mut storage).expect("a finite equirect prepares");
        let mut exact = vec![[0.0f32; 3]; (n * n) as usize];
        nbf_runtime::resample::resample_equirect(&src, glam::Quat::IDENTITY, n, &mut exact).unwrap();
        energy(&exact, n)
    };
    let (n, out) = turned(&storage).expect("a prepared map turns");
    let e = energy(&out, n);
    for c in 0..3 {
        assert!(
            (e[c] - source_energy[c]).abs() <= 1e-3 * source_energy[c].max(1e-3),
            "energy {e:?} vs {source_energy:?}"
        );
    }
    // The rest as (index, value) overwrites: a storage corrupted after preparing.
    for chunk in rest.chunks_exact(6) {
        let index = u16::from_le_bytes([chunk[0], chunk[1]]) as usize % storage.len();
        storage[index] = f32::from_le_bytes([chunk[2], chunk[3], chunk[4], chunk[5]]);
    }
    turned(&storage);
}
