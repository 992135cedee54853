//! Deterministic sample models of any shape and dtype, for tests, golden blobs and fuzzing.

use nbf_format::{Activation, DpiHead, LayerBuf, LightInput, ModelBuf, ModelKind, TensorBuf};

/// splitmix64: tiny, seedable, the same on every platform.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    pub fn signed(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }

    /// `n` uniform values in [-scale, scale).
    pub fn values(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.signed() * scale).collect()
    }
}

/// How weights (or latents) are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightStorage {
    /// f32.
    F32,
    /// f16.
    F16,
    /// int8 with per-channel scales.
    I8,
}

impl WeightStorage {
    /// All three.
    pub const ALL: [WeightStorage; 3] = [WeightStorage::F32, WeightStorage::F16, WeightStorage::I8];

    fn weights(self, values: Vec<f32>, cols: usize) -> TensorBuf {
        match self {
            WeightStorage::F32 => TensorBuf::F32(values),
            WeightStorage::F16 => TensorBuf::f16(&values),
            WeightStorage::I8 => TensorBuf::quantize_weights(&values, cols),
        }
    }

    fn latents(self, values: Vec<f32>, cols: usize) -> TensorBuf {
        match self {
            WeightStorage::F32 => TensorBuf::F32(values),
            WeightStorage::F16 => TensorBuf::f16(&values),
            WeightStorage::I8 => TensorBuf::quantize_latents(&values, cols),
        }
    }
}

/// The shape and storage of a sample model.
#[derive(Debug, Clone)]
pub struct SampleModel {
    /// Separate or shared.
    pub kind: ModelKind,
    /// Octahedral side N.
    pub resolution: u32,
    /// Latent size D.
    pub latent_dim: u32,
    /// Vertices.
    pub vertices: u32,
    /// Hidden widths of the light encoder.
    pub encoder_hidden: Vec<u32>,
    /// Hidden widths of the DPI network.
    pub dpi_hidden: Vec<u32>,
    /// WeightStorage of every weight matrix.
    pub weights: WeightStorage,
    /// WeightStorage of the transfer latents.
    pub latents: WeightStorage,
    /// Ship a transfer encoder (separate models only).
    pub transfer_encoder: bool,
    /// Store vertex positions.
    pub positions: bool,
    /// Activation of every hidden layer.
    pub hidden_activation: Activation,
    /// The DPI's output adds `z_L . z_T` (format 1.1); with no `dpi_hidden`, the DPI
    /// has no layers at all and `y = z_L . z_T` (format 1.2).
    pub dot_product: bool,
    /// Coded latents (format 1.2) of this many clusters and record bytes, in place
    /// of `latents`: random code widths (0..=8 bits) and codebooks.
    pub coded: Option<(u32, u32)>,
    /// The DPI is a feature head (format 1.3) of this many features: `dpi_hidden`
    /// then H outputs from `z_T` alone, and a light encoder of `D + H + 1` outputs.
    /// Excludes `dot_product`.
    pub feature_head: Option<u32>,
    /// A wavelet light encoder (format 1.4) of this many blocks and coefficients per
    /// block: random strictly increasing indices, the first layer's weight
    /// `[outputs, per_block]`. `blocks` divides the first layer's outputs.
    pub wavelet: Option<(u32, u32)>,
    /// Seed of the values.
    pub seed: u64,
}

impl Default for SampleModel {
    fn default() -> Self {
        Self {
            kind: ModelKind::Separate,
            resolution: 4,
            latent_dim: 4,
            vertices: 3,
            encoder_hidden: vec![8],
            dpi_hidden: vec![8, 8],
            weights: WeightStorage::F32,
            latents: WeightStorage::I8,
            transfer_encoder: false,
            positions: false,
            hidden_activation: Activation::LeakyRelu(0.01),
            dot_product: false,
            coded: None,
            feature_head: None,
            wavelet: None,
            seed: 1,
        }
    }
}

fn network(
    rng: &mut Rng,
    widths: &[u32],
    storage: WeightStorage,
    hidden: Activation,
    last: Activation,
) -> Vec<LayerBuf> {
    widths
        .windows(2)
        .enumerate()
        .map(|(i, pair)| {
            let (inputs, outputs) = (pair[0], pair[1]);
            let scale = 1.0 / (inputs as f32).sqrt();
            let weight = rng.values((inputs * outputs) as usize, scale);
            LayerBuf {
                inputs,
                outputs,
                activation: if i + 2 == widths.len() { last } else { hidden },
                weight: storage.weights(weight, inputs as usize),
                bias: rng.values(outputs as usize, 0.1),
            }
        })
        .collect()
}

/// Random coded latents: `clusters` blocks of `d / clusters` columns whose widths fit a
/// record of `record_len` bytes after the cluster index.
fn coded_latents(rng: &mut Rng, vertices: u32, d: u32, clusters: u32, record_len: u32) -> TensorBuf {
    let block = (d / clusters) as usize;
    let budget = record_len as usize * 8 - clusters.trailing_zeros() as usize;
    let mut widths = Vec::new();
    for _ in 0..clusters {
        let mut w: Vec<u8> = (0..block).map(|_| (rng.next_u64() % 9) as u8).collect();
        while w.iter().map(|&b| usize::from(b)).sum::<usize>() > budget {
            let i = (rng.next_u64() % block as u64) as usize;
            w[i] = w[i].saturating_sub(1);
        }
        widths.extend(w);
    }
    let codebook: Vec<f32> = widths.iter().flat_map(|&w| rng.values(1 << w, 1.0)).collect();
    let cluster_of: Vec<u32> = (0..vertices).map(|_| (rng.next_u64() % u64::from(clusters)) as u32).collect();
    let codes: Vec<u32> = cluster_of
        .iter()
        .flat_map(|&c| {
            let w = &widths[c as usize * block..(c as usize + 1) * block];
            w.iter().map(|&b| (rng.next_u64() % (1u64 << b)) as u32).collect::<Vec<_>>()
        })
        .collect();
    TensorBuf::coded(&cluster_of, &codes, clusters, widths, codebook, record_len).expect("sample codes fit")
}

impl SampleModel {
    /// A model shaped like the reference one, for the light update's benches: 2
    /// clusters of 183 coded directions and a 1024 -> 366 f16 light projection,
    /// dense, or with `wavelet` on each cluster's tiled Haar support (format 1.4) of
    /// as many f16 coefficients as 4 MiB holds (at most N^2), what `nbf export` writes
    /// when the dense one is over the budget.
    pub fn reference_shaped(n: u32, wavelet: bool) -> Self {
        let per_block = ((4 << 20) / (2 * 2 + 366 * 2)).min(n * n);
        SampleModel {
            wavelet: wavelet.then_some((2, per_block)),
            resolution: n,
            latent_dim: 366,
            vertices: 1024,
            encoder_hidden: vec![],
            dpi_hidden: vec![],
            dot_product: true,
            weights: WeightStorage::F16,
            coded: Some((2, 64)),
            seed: 11,
            ..SampleModel::default()
        }
    }

    /// [`SampleModel::reference_shaped`] with its projection factored within 4 MiB,
    /// shaped as `nbf export --light-side factored` writes it: int8 images (as many
    /// as fit beside an int8 mix, at most the 366 rows), then their mix. The export's
    /// mix is f16; this one is int8, a layer of 366 x rank that the timing barely sees.
    pub fn reference_shaped_factored(n: u32) -> Self {
        let rank = ((4 << 20) / (n * n + 9 + 366)).min(366);
        SampleModel {
            encoder_hidden: vec![rank],
            hidden_activation: Activation::Identity,
            weights: WeightStorage::I8,
            ..Self::reference_shaped(n, false)
        }
    }

    /// The model this recipe describes, values drawn from `seed`.
    pub fn build(&self) -> ModelBuf {
        let mut rng = Rng::new(self.seed);
        let texels = self.resolution * self.resolution;
        let d = self.latent_dim;
        let widths = |first: u32, hidden: &[u32], last: u32| {
            let mut w = vec![first];
            w.extend_from_slice(hidden);
            w.push(last);
            w
        };
        let hidden = self.hidden_activation;
        let light_width = self.feature_head.map_or(d, |h| d + h + 1);
        let mut light_encoder = network(
            &mut rng,
            &widths(texels, &self.encoder_hidden, light_width),
            self.weights,
            hidden,
            Activation::Identity,
        );
        let light_support = self.wavelet.map(|(blocks, per_block)| {
            let first = &mut light_encoder[0];
            let values = rng.values((first.outputs * per_block) as usize, 1.0 / (per_block as f32).sqrt());
            first.weight = self.weights.weights(values, per_block as usize);
            let mut indices = Vec::new();
            for _ in 0..blocks {
                // per_block of the texels' indices, in order, drawn without repeats.
                let mut chosen: Vec<u16> = (0..texels as u16).collect();
                for i in 0..per_block as usize {
                    let j = i + (rng.next_u64() % (u64::from(texels) - i as u64)) as usize;
                    chosen.swap(i, j);
                }
                let mut block = chosen[..per_block as usize].to_vec();
                block.sort_unstable();
                indices.extend(block);
            }
            nbf_format::SupportBuf { blocks, indices }
        });
        let encoder_widths = widths(texels, &self.encoder_hidden, d);
        let mlp = |rng: &mut Rng| {
            network(rng, &widths(2 * d, &self.dpi_hidden, 1), self.weights, hidden, Activation::Sigmoid)
        };
        let dpi = match (self.feature_head, self.dot_product) {
            (Some(h), _) => {
                DpiHead::FeatureHead(network(&mut rng, &widths(d, &self.dpi_hidden, h), self.weights, hidden, hidden))
            }
            (None, true) if self.dpi_hidden.is_empty() => DpiHead::DotProduct,
            (None, true) => DpiHead::NetworkPlusDotProduct(mlp(&mut rng)),
            (None, false) => DpiHead::Network(mlp(&mut rng)),
        };
        let transfer_encoder = (self.transfer_encoder && self.kind == ModelKind::Separate)
            .then(|| network(&mut rng, &encoder_widths, self.weights, hidden, Activation::Identity));
        let latents = match self.coded {
            Some((clusters, record_len)) => coded_latents(&mut rng, self.vertices, d, clusters, record_len),
            None => self.latents.latents(rng.values((self.vertices * d) as usize, 2.0), d as usize),
        };
        let positions =
            self.positions.then(|| (0..self.vertices).map(|_| [rng.signed(), rng.signed(), rng.signed()]).collect());
        ModelBuf {
            model_kind: self.kind,
            resolution: self.resolution,
            latent_dim: d,
            vertex_count: self.vertices,
            light_input: if self.seed.is_multiple_of(2) { LightInput::Log1p } else { LightInput::Linear },
            light_encoder,
            dpi,
            transfer_encoder,
            latents,
            positions,
            light_support,
            producer: "nbf-tests".into(),
            description: format!("sample model, seed {}", self.seed),
        }
    }
}

/// A blob taken apart into metadata and owned sections, to edit and write back with
/// the container writer: how the tests build blobs the model writer would refuse.
#[derive(Debug, Clone)]
pub struct Parts {
    /// The decoded metadata record.
    pub metadata: nbf_format::Metadata,
    /// Sections in table order.
    pub sections: Vec<OwnedSection>,
    /// Header flags.
    pub flags: u32,
}

/// One section, owned.
#[derive(Debug, Clone)]
pub struct OwnedSection {
    /// Key.
    pub key: nbf_format::SectionKey,
    /// Dtype.
    pub dtype: nbf_format::Dtype,
    /// Used dimensions.
    pub shape: Vec<u32>,
    /// Little-endian bytes.
    pub bytes: Vec<u8>,
}

impl Parts {
    /// Takes a valid blob apart.
    pub fn of(blob: &[u8]) -> Self {
        let parsed = nbf_format::Blob::parse(blob).expect("Parts::of needs a valid blob");
        let sections = parsed
            .container()
            .sections()
            .map(|s| OwnedSection {
                key: s.info.key,
                dtype: s.info.dtype,
                shape: s.info.shape[..usize::from(s.info.rank)].to_vec(),
                bytes: s.bytes.to_vec(),
            })
            .collect();
        Self { metadata: parsed.metadata().clone(), sections, flags: parsed.container().header().flags }
    }

    /// The section with this key.
    pub fn section_mut(&mut self, key: nbf_format::SectionKey) -> &mut OwnedSection {
        self.sections.iter_mut().find(|s| s.key == key).expect("no such section")
    }

    /// Writes the parts back with the container writer (same flags), no model validation.
    pub fn write(&self) -> nbf_format::AlignedBytes {
        let metadata = postcard::to_allocvec(&self.metadata).expect("metadata encodes");
        self.write_with_metadata(&metadata)
    }

    /// Like `write`, with raw metadata bytes.
    pub fn write_with_metadata(&self, metadata: &[u8]) -> nbf_format::AlignedBytes {
        let raw: Vec<nbf_format::RawSection<'_>> = self
            .sections
            .iter()
            .map(|s| nbf_format::RawSection { key: s.key, dtype: s.dtype, shape: &s.shape, bytes: &s.bytes })
            .collect();
        nbf_format::writer::container::write_container(metadata, &raw, self.flags).expect("container writes")
    }
}
