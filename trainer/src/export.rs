//! `nbf export`: a trained model and a baked scene (seen in training or not) become a
//! blob. Every vertex is encoded by the transfer encoder, its latent quantized to int8
//! per dimension; the environment encoder and the DPI network are stored as asked.

use std::path::Path;

use anyhow::Context as _;
use nbf_format::ModelKind;
use nbf_format::writer::{ModelBuf, TensorBuf};
use nbf_runtime::Model;

use crate::bake::Bake;
use crate::float_model::FloatModel;
use crate::output::write_atomically;
use crate::train::nets::Precision;

/// How to store the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExportSettings {
    /// Environment encoder and DPI weights.
    pub weights: Precision,
    /// Ship the transfer encoder too (separate models), so the blob can encode new
    /// vertices later.
    pub include_transfer_encoder: bool,
}

impl Default for ExportSettings {
    fn default() -> Self {
        Self { weights: Precision::F16, include_transfer_encoder: false }
    }
}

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
    model.encode_transfer(scene.transfer()?)
}

/// The blob of `model` for `scene`.
pub fn build_blob(
    model: &FloatModel,
    scene: &Bake,
    latents: &[f32],
    settings: &ExportSettings,
    description: &str,
) -> anyhow::Result<Vec<u8>> {
    let (light, transfer, dpi) = &model.networks;
    let mesh = scene.mesh()?;
    let buf = ModelBuf {
        model_kind: model.kind,
        resolution: model.resolution,
        latent_dim: model.latent_dim as u32,
        vertex_count: scene.info().vertex_count,
        light_input: model.light_input,
        light_encoder: light.to_layer_bufs(settings.weights),
        dpi: dpi.to_layer_bufs(settings.weights),
        dot_product: model.dot_product,
        transfer_encoder: (settings.include_transfer_encoder && model.kind == ModelKind::Separate)
            .then(|| transfer.to_layer_bufs(Precision::F16)),
        latents: TensorBuf::quantize_latents(latents, model.latent_dim),
        positions: Some(mesh.positions.iter().map(|p| p.to_array()).collect()),
        producer: concat!("nbf-trainer ", env!("CARGO_PKG_VERSION")).into(),
        description: description.chars().take(256).collect(),
    };
    Ok(buf.write().context("encoding the blob")?.to_vec())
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
    write_atomically(out, &blob)?;
    let runtime = Model::parse(&blob).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    let float = model.radiance(check_env, &latents, [1.0; 3])?;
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
        vertices: scene.info().vertex_count,
        latent_bytes_per_vertex: model.latent_dim,
        quantization_relative_rmse: (err / reference.max(f64::MIN_POSITIVE)).sqrt(),
        quantization_max_relative: max_diff / peak.max(f64::MIN_POSITIVE),
    })
}

/// The runtime's radiance of every vertex of `model` under `env`, in parallel blocks.
pub fn shade_all(model: &Model<'_>, env: &[[f32; 3]], albedo: [f32; 3]) -> anyhow::Result<Vec<[f32; 3]>> {
    use rayon::prelude::*;
    let light = model.encode_light(env).map_err(|e| anyhow::anyhow!("encoding the light: {e}"))?;
    let mut out = vec![[0.0f32; 3]; model.vertex_count() as usize];
    out.par_chunks_mut(4096).enumerate().try_for_each(|(i, chunk)| {
        model.shade(&light, (i * 4096) as u32, albedo, chunk).map_err(|e| anyhow::anyhow!("shading: {e}"))
    })?;
    Ok(out)
}
