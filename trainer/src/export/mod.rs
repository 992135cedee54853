//! `nbf export`: a trained model and a baked scene (seen in training or not) become a
//! blob. Each vertex's latent is what its recipe makes of the vertex's transfer
//! image (the transfer encoder's output, or the projection onto the recipe's basis)
//! stored as the recipe stores it: D int8 values per vertex, or the coded recipe's
//! cluster and codebook indices (no transfer encoder there). The light side and the
//! DPI network are stored as asked.

pub mod float_model;
pub mod light_basis;
pub mod wavelet;

use std::path::Path;

use anyhow::Context as _;
use nbf_format::writer::{LayerBuf, ModelBuf, TensorBuf};
use nbf_format::{Dtype, ModelKind};
use nbf_runtime::{Lighting, Model, TableEntry};

use crate::export::float_model::{FloatModel, HostNetworks};
use crate::io::output::write_atomically;
use crate::scene::bake::Bake;
use crate::train::checkpoint::Checkpoint;
pub use crate::train::recipe::FineTune;

/// How to store the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExportSettings {
    /// Environment encoder and DPI weights: one of [`Dtype::WEIGHTS`].
    pub weights: Dtype,
    /// Ship the transfer encoder too (separate models), so the blob can encode new
    /// vertices later.
    pub include_transfer_encoder: bool,
    /// The most bytes the vertices may share (everything but their latents and
    /// positions): a blob over it gets a light side that fits ([`LightSide`]), one
    /// that cannot fit is an error. `None`: as the model is.
    pub shared_budget: Option<usize>,
    /// How a light projection over the budget is made to fit.
    pub light_side: LightSide,
}

impl Default for ExportSettings {
    fn default() -> Self {
        Self { weights: Dtype::F16, include_transfer_encoder: false, shared_budget: None, light_side: LightSide::Auto }
    }
}

/// How a light projection over the shared budget is made to fit
/// (docs/research/lights/README.md, "A light side for any light", measures both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LightSide {
    /// Factored where the whole images that fit lose at most [`AUTO_MAX_LOSS`] of
    /// the projection, else the support.
    #[default]
    Auto,
    /// Through the int8 images of [`light_basis`], as many as fit whole: an error
    /// bounded for any light. Dot-product models (the coded recipe) only.
    Factored,
    /// Each block's tiled Haar coefficients where its rows have the most energy
    /// ([`wavelet::sparse_first_layer`], format 1.4): closer under lights like the
    /// training's where few coefficients fit, blind to what a light puts elsewhere.
    Support,
}

/// [`LightSide::Auto`]'s threshold on the factored side's relative loss
/// ([`light_basis::LightBasis::relative_loss`]), from four exports at N = 128: on lion
/// under 29 held-out lights, at losses of 2.8e-3 (pretrained within 4 MiB, 230
/// images of a rank of 741) and 7.4e-4 (fine-tuned within 4 MiB, 242 of 377) the
/// factored side was within 1.04 and 1.08 of the dense one on every light, at 1.8e-2
/// (fine-tuned within 1 MiB, 59 of 377) it lost to the support on the mean (3.68
/// against 2.51), and so did the demo's blob at 9.5e-3 (61 of 202: 4.74 against 4.02
/// on the time-of-day strip).
pub const AUTO_MAX_LOSS: f64 = 5e-3;

/// What an export made and what its quantization costs.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    /// Blob size.
    pub bytes: usize,
    /// Vertices stored.
    pub vertices: u32,
    /// Bytes of one vertex's latent (D int8 codes).
    pub latent_bytes_per_vertex: usize,
    /// Relative RMSE of the blob's radiance (runtime, int8 latents, stored weights)
    /// against the f32 model with float latents, over every vertex and channel.
    pub quantization_relative_rmse: f64,
    /// Largest absolute difference, relative to the largest float radiance.
    pub quantization_max_relative: f64,
}

/// The model of `checkpoint` refitted to `scene`'s own transfer images, in the light
/// metric of its training lights (the paper's future work: fine-tuning on the
/// target): each recipe's [`RecipeSteps::fine_tune`](crate::train::recipe::RecipeSteps::fine_tune).
/// nbf's coded recipe and its neural recipe can be refitted; the paper's and the
/// linear recipe's networks cannot.
pub fn fine_tune(checkpoint: &Checkpoint, scene: &Bake, settings: FineTune) -> anyhow::Result<Checkpoint> {
    checkpoint.config.recipe.steps().fine_tune(checkpoint, scene, settings)
}

/// The float transfer latents `[V, D]` of every vertex of `scene`.
pub fn scene_latents(model: &FloatModel, scene: &Bake) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!(
        scene.texels() == (model.resolution * model.resolution) as usize,
        "{} was baked at another resolution than the model's N = {}",
        scene.info().source,
        model.resolution
    );
    anyhow::ensure!(
        scene.info().vertex_count == scene.info().total_vertices,
        "the scene bake is a shard; merge it first"
    );
    model.encode_transfer(&scene.rows()?)
}

/// The blob of `model` for `scene`.
pub fn build_blob(
    model: &FloatModel,
    scene: &Bake,
    latents: &[f32],
    settings: &ExportSettings,
    description: &str,
) -> anyhow::Result<Vec<u8>> {
    let positions: Vec<[f32; 3]> = scene.mesh()?.positions.iter().map(|p| p.to_array()).collect();
    blob_of(model, positions, latents, settings, description)
}

/// The blob of `model` for vertices at `positions` whose float latents are `latents`
/// (`[V, D]`): one object's, or several objects' one after another.
pub fn blob_of(
    model: &FloatModel,
    positions: Vec<[f32; 3]>,
    latents: &[f32],
    settings: &ExportSettings,
    description: &str,
) -> anyhow::Result<Vec<u8>> {
    anyhow::ensure!(
        latents.len() == positions.len() * model.latent_dim,
        "{} latent values for {} vertices of D = {}",
        latents.len(),
        positions.len(),
        model.latent_dim
    );
    let vertex_count = u32::try_from(positions.len()).context("more than 2^32 vertices in one blob")?;
    let HostNetworks { light_encoder: light, transfer_encoder: transfer, dpi } = &model.networks;
    let buf = ModelBuf {
        model_kind: model.kind,
        resolution: model.resolution,
        latent_dim: model.latent_dim as u32,
        vertex_count,
        light_input: model.light_input,
        light_encoder: light.to_layer_bufs(settings.weights)?,
        dpi: dpi.as_ref().try_map(|dpi| dpi.to_layer_bufs(settings.weights))?,
        // A coded model has no transfer encoder network: its clusters encode.
        transfer_encoder: (settings.include_transfer_encoder
            && model.kind == ModelKind::Separate
            && !transfer.layers.is_empty())
        .then(|| transfer.to_layer_bufs(Dtype::F16))
        .transpose()?,
        latents: match &model.codes {
            Some(code) => {
                let coded = code.codes_of_latents(latents, model.resolution)?;
                let (widths, levels) = code.tables(model.resolution);
                TensorBuf::coded(
                    &coded.clusters,
                    &coded.codes,
                    code.clusters.len() as u32,
                    widths,
                    levels,
                    code.record_len,
                )
                .context("coding the latents")?
            }
            None => TensorBuf::quantize_latents(latents, model.latent_dim),
        },
        positions: Some(positions),
        light_support: None,
        producer: concat!("nbf-trainer ", env!("CARGO_PKG_VERSION")).into(),
        description: description.chars().take(256).collect(),
    };
    let blob = buf.write().context("encoding the blob")?;
    match settings.shared_budget {
        Some(budget) => within_budget(model, buf, blob.to_vec(), budget, settings),
        None => Ok(blob.to_vec()),
    }
}

/// Bytes of one vertex's latent as stored.
pub fn latent_bytes(model: &Model<'_>) -> usize {
    match model.blob().latents() {
        nbf_format::Latents::Coded { codes, .. } => codes.record_len,
        nbf_format::Latents::Matrix(_) => model.latent_dim() * model.blob().latents().dtype().size(),
    }
}

/// Everything in a blob but its per-vertex latents and positions: the model that
/// its vertices share (what the shared-bytes budgets bound).
pub fn network_bytes(model: &Model<'_>) -> usize {
    let latents = model.vertex_count() as usize * latent_bytes(model);
    let positions = model.blob().positions().map_or(0, |p| p.len() * 12);
    model.blob().container().bytes().len().saturating_sub(latents + positions)
}

/// `blob` (written from `buf`) if its shared bytes are within `budget`, else the
/// blob with a light side that fits, as `settings.light_side` says.
fn within_budget(
    model: &FloatModel,
    mut buf: ModelBuf,
    blob: Vec<u8>,
    budget: usize,
    settings: &ExportSettings,
) -> anyhow::Result<Vec<u8>> {
    let dense = shared_bytes(&blob)?;
    if dense <= budget {
        return Ok(blob);
    }
    let first = model.networks.light_encoder.to_layer_bufs(Dtype::F32)?.swap_remove(0);
    let stored = buf.light_encoder[0].weight.len_bytes();
    let factored = match (settings.light_side, model.codes.as_ref()) {
        (LightSide::Support, _) => None,
        (side, Some(code)) if matches!(model.networks.dpi, nbf_format::DpiHead::DotProduct) => {
            let rest = dense - stored;
            let layers = factored_layers(&first, code.latent_scales(model.resolution), rest, budget, settings)?;
            anyhow::ensure!(
                side != LightSide::Factored || layers.is_some(),
                "the model shares {rest} bytes besides its light projection: not one image of a factored light side fits beside them in the {budget}-byte budget"
            );
            layers.filter(|f| side == LightSide::Factored || f.loss <= AUTO_MAX_LOSS)
        }
        (LightSide::Factored, _) => {
            anyhow::bail!("a factored light side is for dot-product models (the coded recipe) only")
        }
        (LightSide::Auto, _) => None,
    };
    let how = match factored {
        Some(f) => {
            let how = format!(
                "factored through {} int8 images of the {} it has ({:.2e} of its energy lost)",
                f.rank, f.full_rank, f.loss
            );
            buf.light_encoder = f.layers;
            how
        }
        None => {
            // The rest of the shared bytes stay; the layer's int8 scales and zero
            // points, and the new sections' table entries and padding (3 x (48 + 64))
            // come out too.
            let rest = dense - stored + 5 * first.outputs as usize + 3 * (48 + 64);
            let blocks = model.codes.as_ref().map_or(1, |c| c.clusters.len());
            let Some(room) = budget.checked_sub(rest).filter(|&r| r > 0) else {
                anyhow::bail!(
                    "the model shares {rest} bytes besides its light projection: over the {budget}-byte budget"
                )
            };
            let (layer, support) = wavelet::sparse_first_layer(
                &first,
                model.resolution,
                blocks,
                room,
                settings.weights,
            )?
            .context(
                "the light encoder's first layer cannot be stored on wavelets (f32 over N^2 texels, N a power of two)",
            )?;
            let how = format!(
                "kept {} tiled Haar coefficients of {} per block",
                support.per_block(),
                model.resolution.pow(2)
            );
            buf.light_encoder[0] = layer;
            buf.light_support = Some(support);
            how
        }
    };
    eprintln!("light projection: {dense} shared bytes over the {budget}-byte budget; {how}");
    let blob = buf.write().context("encoding the blob")?.to_vec();
    let shared = shared_bytes(&blob)?;
    anyhow::ensure!(shared <= budget, "the light side left {shared} shared bytes, over {budget}");
    Ok(blob)
}

/// The bytes `blob`'s vertices share.
fn shared_bytes(blob: &[u8]) -> anyhow::Result<usize> {
    Model::parse(blob)
        .map(|m| network_bytes(&m))
        .map_err(|e| anyhow::anyhow!("the blob just written does not parse: {e}"))
}

/// A light projection factored into two layers ([`factored_layers`]).
struct Factored {
    layers: Vec<LayerBuf>,
    rank: usize,
    full_rank: usize,
    loss: f64,
}

/// The light projection `first` as the two layers of [`light_basis::factor`] (int8
/// images, then their mix as `settings.weights` with `first`'s bias and activation),
/// at the largest rank whose whole images fit in `budget` beside the `rest` of the
/// shared bytes; `None` when not one fits.
fn factored_layers(
    first: &LayerBuf,
    scales: Vec<f32>,
    rest: usize,
    budget: usize,
    settings: &ExportSettings,
) -> anyhow::Result<Option<Factored>> {
    let (texels, outputs) = (first.inputs as usize, first.outputs as usize);
    let TensorBuf::F32(weight) = &first.weight else { anyhow::bail!("the light projection is not f32") };
    // An image costs its int8 texels, scale and zero point, a zero bias, and a column
    // of the mix; the mix's own int8 scales, and two layers' table entries and padding.
    let per_image = texels + 5 + 4 + outputs * settings.weights.size();
    let room = budget.saturating_sub(rest + 5 * outputs + 4 * (48 + 64));
    let rank = room / per_image;
    if rank == 0 {
        return Ok(None);
    }
    let basis = light_basis::factor(weight, texels, &scales, rank)?;
    let rank = basis.rank();
    let (images, mix) = basis.truncated(rank);
    let layers = vec![
        LayerBuf {
            inputs: first.inputs,
            outputs: rank as u32,
            activation: nbf_format::Activation::Identity,
            weight: TensorBuf::weights(Dtype::I8, &images, texels)?,
            bias: vec![0.0; rank],
        },
        LayerBuf {
            inputs: rank as u32,
            outputs: first.outputs,
            activation: first.activation,
            weight: TensorBuf::weights(settings.weights, &mix, rank)?,
            bias: first.bias.clone(),
        },
    ];
    Ok(Some(Factored { layers, rank, full_rank: basis.full_rank(), loss: basis.relative_loss(rank) }))
}

/// Writes the blob of `model` for `scene` to `out` (atomically) and measures what
/// quantization adds under the environment `check_env` (octahedral RGB at the
/// model's resolution).
pub fn export(
    model: &FloatModel,
    scene: &Bake,
    settings: &ExportSettings,
    check_env: &[[f32; 3]],
    out: &Path,
) -> anyhow::Result<ExportReport> {
    let latents = scene_latents(model, scene)?;
    let description = format!("scene {}", scene.info().source);
    let blob = build_blob(model, scene, &latents, settings, &description)?;
    write_and_check(model, &blob, &latents, check_env, out)
}

/// Writes `blob` (of `model`, with float latents `latents`) to `out` atomically and
/// measures what quantization adds under `check_env`.
pub fn write_and_check(
    model: &FloatModel,
    blob: &[u8],
    latents: &[f32],
    check_env: &[[f32; 3]],
    out: &Path,
) -> anyhow::Result<ExportReport> {
    write_atomically(out, blob)?;
    let runtime = Model::parse(blob).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    let float = model.radiance(check_env, latents, [1.0; 3])?;
    let quantized = shade_all(&runtime, check_env, [1.0; 3])?;
    let (mut err, mut reference, mut max_diff, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (f, q) in float.iter().zip(&quantized) {
        for c in 0..3 {
            let diff = f64::from(f[c] - q[c]);
            err += diff * diff;
            reference += f64::from(f[c]).powi(2);
            max_diff = max_diff.max(diff.abs());
            peak = peak.max(f64::from(f[c]).abs());
        }
    }
    Ok(ExportReport {
        bytes: blob.len(),
        vertices: runtime.vertex_count(),
        latent_bytes_per_vertex: model.codes.as_ref().map_or(model.latent_dim, |c| c.record_len as usize),
        quantization_relative_rmse: (err / reference.max(f64::MIN_POSITIVE)).sqrt(),
        quantization_max_relative: max_diff / peak.max(f64::MIN_POSITIVE),
    })
}

/// The `.glb` of the scene (`nbf export --gltf`): the bake's mesh, each vertex's
/// latents as the blob stores them (int8 codes as BYTE VEC4s `_NBF_LATENT_k`,
/// coded records as UNSIGNED_BYTE VEC4s `_NBF_RECORD_k`) and the blob itself, written
/// atomically. The layout is in docs/GLTF.md.
pub fn write_gltf(scene: &Bake, blob: &[u8], out: &Path) -> anyhow::Result<()> {
    use nbf_format::{Latents, Matrix, MatrixData, QuantAxis};
    let mesh = scene.mesh()?;
    let parsed = nbf_format::Blob::parse(blob).map_err(|e| anyhow::anyhow!("the blob for {}: {e}", out.display()))?;
    let vertices = mesh.positions.len();
    anyhow::ensure!(
        parsed.latents().rows() == vertices,
        "the blob for {} has latents for {} vertices, the scene {vertices}",
        out.display(),
        parsed.latents().rows()
    );
    let (name, stride, signed, bytes, nbf) = match parsed.latents() {
        Latents::Matrix(Matrix { cols, data: MatrixData::I8(q), .. }) if q.axis == QuantAxis::Cols => {
            let stride = cols.div_ceil(4) * 4;
            let mut bytes = vec![0u8; stride * vertices];
            for (row, stored) in bytes.chunks_exact_mut(stride).zip(q.values.chunks_exact((*cols).max(1))) {
                row[..*cols].copy_from_slice(bytemuck::cast_slice(stored));
            }
            let nbf = serde_json::json!({
                "latents": "int8", "dimensions": cols, "scale": q.scale, "zero_point": q.zero_point,
            });
            ("LATENT", stride, true, bytes, nbf)
        }
        Latents::Coded { cols, codes, .. } => {
            let stride = codes.record_len.div_ceil(4) * 4;
            let mut bytes = vec![0u8; stride * vertices];
            for (v, row) in bytes.chunks_exact_mut(stride).enumerate() {
                row[..codes.record_len].copy_from_slice(codes.record(v).context("a record past the latents")?);
            }
            let nbf = serde_json::json!({ "latents": "coded", "dimensions": cols, "record_bytes": codes.record_len });
            ("RECORD", stride, false, bytes, nbf)
        }
        _ => anyhow::bail!("--gltf: the blob's latents are not int8 or coded; glTF carries only those"),
    };
    let attribute = crate::io::mesh::gltf::VertexBytes { name, stride, bytes: &bytes, signed };
    let glb = crate::io::mesh::gltf::write(&mesh, &[attribute], blob, nbf)?;
    write_atomically(out, &glb)
}

/// The runtime's radiance of every vertex of `model` under `env`, in parallel blocks
/// (coded latents by the light's lookup table, as an engine shades them).
pub fn shade_all(model: &Model<'_>, env: &[[f32; 3]], albedo: [f32; 3]) -> anyhow::Result<Vec<[f32; 3]>> {
    use rayon::prelude::*;
    let light = model.encode_light(env).map_err(|e| anyhow::anyhow!("encoding the light: {e}"))?;
    let mut entries = vec![TableEntry::default(); model.light_table_len()];
    let table = match entries.is_empty() {
        true => None,
        false => Some(model.light_table(&light, &mut entries).map_err(|e| anyhow::anyhow!("the light's table: {e}"))?),
    };
    let lighting = table.as_ref().map_or(Lighting::Light(&light), Lighting::Table);
    let mut out = vec![[0.0f32; 3]; model.vertex_count() as usize];
    out.par_chunks_mut(4096).enumerate().try_for_each(|(i, chunk)| {
        model.shade_lit(lighting, (i * 4096) as u32, albedo, chunk).map_err(|e| anyhow::anyhow!("shading: {e}"))
    })?;
    Ok(out)
}
