//! `nbf eval` and `nbf render`: every method shades the same baked scene under the
//! same environments; each is rendered with the reference's exposure and scored with
//! `metrics`. Methods: SH PRT of several orders, PCA with k components, and blobs.

pub mod cpca;
pub mod pca;
pub mod sh;
pub mod worst;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use glam::Quat;
use nbf_runtime::resample::{energy, resample_equirect};
use nbf_runtime::{Model, Scratch, TableEntry};
use rayon::prelude::*;
use serde::Serialize;

use crate::bake::Bake;
use crate::envmap::load_equirect;
use crate::metrics::{image_rmse, psnr, relative_rmse};
use crate::output::write_atomically;
use crate::render::{CameraSettings, Coverage, Picture, exposure};
use crate::truth::{radiance, solid_angles, y};

/// An environment at the scene's resolution.
pub struct Environment {
    /// File stem, used for folder names.
    pub name: String,
    /// Octahedral RGB radiance.
    pub texels: Vec<[f32; 3]>,
    /// `E_c`.
    pub energy: [f32; 3],
    /// `Lhat_c,t dw_t` per channel.
    pub weights: [Vec<f32>; 3],
}

impl Environment {
    /// Loads an equirectangular .hdr or .exr and resamples it to side `n`, unrotated.
    pub fn load(path: &Path, n: u32) -> anyhow::Result<Self> {
        let source = load_equirect(path)?;
        let mut texels = vec![[0.0f32; 3]; (n * n) as usize];
        resample_equirect(&source.view(), Quat::IDENTITY, n, &mut texels)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let name = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        Ok(Self::from_texels(name, texels, n))
    }

    /// An environment from octahedral texels.
    pub fn from_texels(name: String, texels: Vec<[f32; 3]>, n: u32) -> Self {
        let e = energy(&texels, n);
        let dw = solid_angles(n);
        let weights = std::array::from_fn(|c| {
            let scale = if e[c] > 0.0 { 1.0 / e[c] } else { 0.0 };
            texels.iter().zip(&dw).map(|(t, &w)| (f64::from(t[c].max(0.0)) * scale) as f32 * w).collect()
        });
        Self { name, texels, energy: e.map(|x| x as f32), weights }
    }

    /// The normalized channel `Lhat_c` (what `truth::y` integrates with).
    fn lhat(&self, c: usize, dw: &[f32]) -> Vec<f32> {
        self.weights[c].iter().zip(dw).map(|(w, d)| w / d).collect()
    }
}

/// The exact radiance of every vertex of `scene` under `env` (the reference).
pub fn reference_radiance(scene: &Bake, env: &Environment, albedo: [f32; 3]) -> anyhow::Result<Vec<[f32; 3]>> {
    let n = scene.info().settings.resolution;
    let dw = solid_angles(n);
    let lhat: [Vec<f32>; 3] = std::array::from_fn(|c| env.lhat(c, &dw));
    let transfer = scene.transfer()?;
    let texels = scene.texels();
    Ok(transfer
        .par_chunks_exact(texels)
        .map(|t| {
            let yv = std::array::from_fn(|c| y(&lhat[c], t, &dw));
            radiance(albedo, env.energy, yv).map(|b| b as f32)
        })
        .collect())
}

/// A way of shading the scene.
pub enum Method {
    /// SH PRT with `order^2` coefficients per vertex (f32).
    Sh {
        /// Bands 0..order.
        order: usize,
    },
    /// PCA with `k` coefficients per vertex: f32, or int8 quantized as nbf quantizes
    /// latents (per dimension, `nbf_format::quant`) with the basis in f16.
    Pca {
        /// The basis.
        pca: Box<pca::Pca>,
        /// `[V, k]`, dequantized when int8.
        coefficients: Vec<f32>,
        /// Where the basis was fitted.
        fitted_on: String,
        /// Int8 coefficients and an f16 basis.
        int8: bool,
    },
    /// Clustered PCA: a cluster index (one byte) and `k` int8 coefficients per vertex,
    /// f16 bases.
    Cpca {
        /// The clusters.
        cpca: Box<cpca::Cpca>,
        /// `[V]`.
        assignment: Vec<usize>,
        /// `[V, k]`, dequantized.
        coefficients: Vec<f32>,
        /// Where the bases were fitted.
        fitted_on: String,
    },
    /// The exact integral of another bake of the same mesh (another seed or ray
    /// count): how far the reference itself is from converged.
    Bake {
        /// Name in tables and file names.
        name: String,
        /// The bake.
        bake: Box<Bake>,
    },
    /// A blob, shaded by the runtime.
    Blob {
        /// Name in tables and file names.
        name: String,
        /// Its bytes.
        bytes: Vec<u8>,
        /// None for a blob of the scene alone; for a scene list's one blob
        /// (`scene.json`), the blob's vertex that is the scene's vertex 0.
        first_vertex: Option<u32>,
    },
}

impl Method {
    /// Name in tables.
    pub fn label(&self) -> String {
        match self {
            Method::Sh { order } => format!("SH order {order} ({} coeff.)", order * order),
            Method::Pca { pca, fitted_on, int8: false, .. } => format!("PCA k = {} (fit on {fitted_on})", pca.k),
            Method::Pca { pca, fitted_on, int8: true, .. } => format!("PCA k = {} int8 (fit on {fitted_on})", pca.k),
            Method::Cpca { cpca, fitted_on, .. } => {
                format!("CPCA {} clusters, k = {} int8 (fit on {fitted_on})", cpca.clusters.len(), cpca.k)
            }
            Method::Blob { name, .. } | Method::Bake { name, .. } => name.clone(),
        }
    }

    /// Name in file names.
    pub fn slug(&self) -> String {
        match self {
            Method::Sh { order } => format!("sh{order}"),
            Method::Pca { pca, int8, fitted_on, .. } => {
                format!("pca{}{}{}", pca.k, if *int8 { "_int8" } else { "" }, fit_suffix(fitted_on))
            }
            Method::Cpca { cpca, fitted_on, .. } => {
                format!("cpca{}x{}{}", cpca.clusters.len(), cpca.k, fit_suffix(fitted_on))
            }
            Method::Blob { name, .. } | Method::Bake { name, .. } => {
                name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect()
            }
        }
    }

    /// Bytes stored per vertex, how, and the bytes beside them that every vertex
    /// shares (bases, means, network weights), at their stored precision.
    pub fn storage(&self) -> (f64, String, usize) {
        match self {
            // SH bases are analytic: nothing stored.
            Method::Sh { order } => ((4 * order * order) as f64, format!("{} x f32", order * order), 0),
            Method::Pca { pca, int8: false, .. } => {
                ((4 * pca.k) as f64, format!("{} x f32", pca.k), 4 * pca.shared_values())
            }
            Method::Pca { pca, int8: true, .. } => (pca.k as f64, format!("{} x int8", pca.k), 2 * pca.shared_values()),
            Method::Cpca { cpca, .. } => (
                (cpca.k + 1) as f64,
                format!("index + {} x int8", cpca.k),
                2 * cpca.clusters.iter().map(pca::Pca::shared_values).sum::<usize>(),
            ),
            Method::Bake { bake, .. } => {
                let texels = bake.texels();
                ((2 * texels) as f64, format!("{texels} x f16 (the bake)"), 0)
            }
            Method::Blob { bytes, .. } => match Model::parse(bytes) {
                Ok(m) => {
                    let per_vertex = latent_bytes(&m);
                    let kind = match m.blob().latents() {
                        nbf_format::Latents::Coded { .. } => "coded".to_string(),
                        nbf_format::Latents::Matrix(_) => {
                            format!("{} x {}", m.latent_dim(), m.blob().latents().dtype().name())
                        }
                    };
                    (per_vertex as f64, kind, network_bytes(&m))
                }
                Err(_) => (f64::NAN, "invalid".into(), 0),
            },
        }
    }
}

fn fit_suffix(fitted_on: &str) -> &'static str {
    if fitted_on == SCENE_ITSELF { "_scene" } else { "" }
}

/// What `Method::Pca` and `Method::Cpca` say when fitted on the scene they shade.
pub const SCENE_ITSELF: &str = "the scene itself";

/// Bytes of one vertex's latent as stored.
fn latent_bytes(model: &Model<'_>) -> usize {
    match model.blob().latents() {
        nbf_format::Latents::Coded { codes, .. } => codes.record_len,
        nbf_format::Latents::Matrix(_) => model.latent_dim() * model.blob().latents().dtype().size(),
    }
}

/// Everything in a blob but its per-vertex latents and positions: the model that
/// its vertices share (what issue 11's budgets bound).
pub fn network_bytes(model: &Model<'_>) -> usize {
    let latents = model.vertex_count() as usize * latent_bytes(model);
    let positions = model.blob().positions().map_or(0, |p| p.len() * 12);
    model.blob().container().bytes().len().saturating_sub(latents + positions)
}

/// Which linear baselines `nbf eval` fits, and on what.
#[derive(Debug, Clone, Default)]
pub struct Baselines {
    /// SH orders.
    pub sh_orders: Vec<usize>,
    /// PCA component counts, f32 coefficients.
    pub pca_k: Vec<usize>,
    /// PCA component counts, int8 coefficients.
    pub pca_int8_k: Vec<usize>,
    /// CPCA as (clusters, k), int8 coefficients.
    pub cpca: Vec<(usize, usize)>,
    /// Bakes the PCA and CPCA bases are fitted on (empty: the scene).
    pub train: Vec<PathBuf>,
    /// PCA component counts, int8, fitted on the scene itself (beside `train`).
    pub scene_pca_int8_k: Vec<usize>,
    /// CPCA as (clusters, k), fitted on the scene itself (beside `train`).
    pub scene_cpca: Vec<(usize, usize)>,
}

/// Images a PCA or CPCA basis is fitted on, at most.
const FIT_SAMPLES: usize = 32_768;

impl Baselines {
    /// The methods, fitted: PCA and CPCA on the training bakes (on the scene when
    /// there are none), and the scene-fitted rows on the scene.
    pub fn methods(&self, scene: &Bake) -> anyhow::Result<Vec<Method>> {
        let mut methods: Vec<Method> = self.sh_orders.iter().map(|&order| Method::Sh { order }).collect();
        let fits = [
            (self.train.clone(), self.pca_k.clone(), self.pca_int8_k.clone(), self.cpca.clone()),
            (Vec::new(), Vec::new(), self.scene_pca_int8_k.clone(), self.scene_cpca.clone()),
        ];
        for (bakes, pca_k, pca_int8_k, cpca) in fits {
            if pca_k.is_empty() && pca_int8_k.is_empty() && cpca.is_empty() {
                continue;
            }
            let (samples, fitted_on) = pca::samples(scene, &bakes, FIT_SAMPLES)?;
            let texels = scene.texels();
            for (&k, int8) in pca_k.iter().map(|k| (k, false)).chain(pca_int8_k.iter().map(|k| (k, true))) {
                let progress = crate::progress::spinner(&format!("fitting PCA k = {k} on {fitted_on}"));
                let mut pca = pca::Pca::fit(&samples, texels, k, 7)?;
                if int8 {
                    pca.round_to_f16();
                }
                let mut coefficients = Vec::new();
                each_rows_chunk(scene, |rows| {
                    coefficients.extend(pca.project(rows)?);
                    Ok(())
                })?;
                if int8 {
                    coefficients = as_stored_int8(&coefficients, k);
                }
                progress.finish_and_clear();
                methods.push(Method::Pca { pca: Box::new(pca), coefficients, fitted_on: fitted_on.clone(), int8 });
            }
            for (clusters, k) in cpca {
                let what = format!("fitting CPCA, {clusters} clusters of k = {k}, on {fitted_on}");
                let progress = crate::progress::spinner(&what);
                let mut cpca = cpca::Cpca::fit(&samples, texels, clusters, k, 11)?;
                cpca.clusters.iter_mut().for_each(pca::Pca::round_to_f16);
                let (mut assignment, mut coefficients) = (Vec::new(), Vec::new());
                each_rows_chunk(scene, |rows| {
                    let (a, c) = cpca.encode(rows)?;
                    assignment.extend(a);
                    coefficients.extend(c);
                    Ok(())
                })?;
                progress.finish_and_clear();
                methods.push(Method::Cpca {
                    cpca: Box::new(cpca),
                    assignment,
                    coefficients: as_stored_int8(&coefficients, k),
                    fitted_on: fitted_on.clone(),
                });
            }
        }
        Ok(methods)
    }
}

/// The scene's transfer images as f32, 4096 rows at a time: a whole scene in f32 is
/// twice its bake (1.8 GB for the full dragon).
fn each_rows_chunk(scene: &Bake, mut f: impl FnMut(&[f32]) -> anyhow::Result<()>) -> anyhow::Result<()> {
    for chunk in scene.transfer()?.chunks(4096 * scene.texels()) {
        let rows: Vec<f32> = chunk.iter().map(|t| t.to_f32()).collect();
        f(&rows)?;
    }
    Ok(())
}

/// `[rows, k]` values quantized to int8 per column and back, exactly as nbf stores
/// transfer latents (`nbf_format::quant::quantize_cols`).
fn as_stored_int8(values: &[f32], k: usize) -> Vec<f32> {
    let (codes, scale, zero_point) = nbf_format::quant::quantize_cols(values, k);
    codes
        .chunks_exact(k)
        .flat_map(|row| {
            row.iter()
                .enumerate()
                .map(|(j, &q)| nbf_format::QuantParams { scale: scale[j], zero_point: zero_point[j] }.dequantize(q))
        })
        .collect()
}

/// The shared per-scene state methods read from.
pub struct SceneData {
    /// SH coefficients of every vertex, when SH rows are asked for.
    pub sh: Option<ShData>,
}

/// Every vertex's transfer projected on SH up to the largest order asked for; lower
/// orders read the first `order^2` coefficients of each row.
pub struct ShData {
    /// Bands 0..max_order.
    pub max_order: usize,
    /// `[V, max_order^2]`, row-major.
    pub coefficients: Vec<f32>,
    /// The projection of an octahedral map on those SH functions (`sh::projection_matrix`).
    pub projection: Vec<f64>,
}

impl SceneData {
    /// Projects the scene's transfer onto SH up to `max_order` (0: none).
    pub fn new(scene: &Bake, max_order: usize) -> anyhow::Result<Self> {
        if max_order == 0 {
            return Ok(Self { sh: None });
        }
        let n = scene.info().settings.resolution;
        let k = max_order * max_order;
        let projection = sh::projection_matrix(n, max_order);
        let coefficients: Vec<f32> = scene
            .transfer()?
            .par_chunks_exact(scene.texels())
            .flat_map_iter(|t| sh::project(t.iter().map(|v| v.to_f32()), &projection, k).into_iter().map(|c| c as f32))
            .collect();
        Ok(Self { sh: Some(ShData { max_order, coefficients, projection }) })
    }
}

/// Radiance of every vertex by `method`, and the single-thread shading time per
/// vertex in nanoseconds (the light's own projection or encoding excluded).
pub fn method_radiance(
    method: &Method,
    data: &SceneData,
    env: &Environment,
    vertices: usize,
    albedo: [f32; 3],
) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
    let scale = nbf_runtime::radiance_scale(albedo, env.energy);
    let dot_rows = |coefficients: &[f32], k: usize, stride: usize, light: &[Vec<f32>; 3], offset: [f32; 3]| {
        let start = Instant::now();
        let out: Vec<[f32; 3]> = coefficients
            .chunks_exact(stride)
            .map(|row| {
                std::array::from_fn(|c| {
                    scale[c] * (offset[c] + row[..k].iter().zip(&light[c]).map(|(a, b)| a * b).sum::<f32>())
                })
            })
            .collect();
        let ns = start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64;
        (out, ns)
    };
    match method {
        Method::Sh { order } => {
            let ShData { max_order, coefficients, projection } =
                data.sh.as_ref().context("SH coefficients were not computed")?;
            let stride = max_order * max_order;
            let dw = solid_angles((env.texels.len() as f64).sqrt() as u32);
            let light: [Vec<f32>; 3] = std::array::from_fn(|c| {
                sh::project(env.lhat(c, &dw).into_iter(), projection, stride).into_iter().map(|v| v as f32).collect()
            });
            Ok(dot_rows(coefficients, order * order, stride, &light, [0.0; 3]))
        }
        Method::Pca { pca, coefficients, .. } => {
            let mut offset = [0.0; 3];
            let light: [Vec<f32>; 3] = std::array::from_fn(|c| {
                let (o, l) = pca.light(&env.weights[c]);
                offset[c] = o;
                l
            });
            Ok(dot_rows(coefficients, pca.k, pca.k, &light, offset))
        }
        Method::Cpca { cpca, assignment, coefficients, .. } => {
            // Once per lighting change: the light on every cluster's mean and basis.
            let lights: [Vec<(f32, Vec<f32>)>; 3] = std::array::from_fn(|c| cpca.light(&env.weights[c]));
            let k = cpca.k;
            let start = Instant::now();
            let out: Vec<[f32; 3]> = coefficients
                .chunks_exact(k)
                .zip(assignment)
                .map(|(row, &a)| {
                    std::array::from_fn(|c| {
                        let (offset, l) = &lights[c][a];
                        scale[c] * (offset + row.iter().zip(l).map(|(x, y)| x * y).sum::<f32>())
                    })
                })
                .collect();
            Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
        }
        Method::Bake { name, bake } => {
            anyhow::ensure!(
                bake.info().vertex_count as usize == vertices && bake.texels() == env.texels.len(),
                "bake {name} is not of the scene's mesh and resolution"
            );
            let start = Instant::now();
            let out = reference_radiance(bake, env, albedo)?;
            Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
        }
        Method::Blob { name, bytes, first_vertex } => {
            let model = blob_of_scene(name, bytes, *first_vertex, vertices)?;
            let light = model.encode_light(&env.texels).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
            // Coded latents by the light's table, built once per light (outside the
            // time per vertex, as the light's encoding is).
            let mut entries = vec![TableEntry::default(); model.light_table_len()];
            let table = match entries.is_empty() {
                true => None,
                false => {
                    Some(model.light_table(&light, &mut entries).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?)
                }
            };
            let mut out = vec![[0.0f32; 3]; vertices];
            let mut scratch = Scratch::new();
            let start = Instant::now();
            for (i, chunk) in out.chunks_mut(4096).enumerate() {
                let first = first_vertex.unwrap_or(0) + (i * 4096) as u32;
                match &table {
                    Some(table) => model.shade_table(table, first, albedo, chunk),
                    None => model.shade_with(&mut scratch, &light, first, albedo, chunk),
                }
                .map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
            }
            Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Environment.
    pub env: String,
    /// Method label.
    pub method: String,
    /// Bytes per vertex as stored.
    pub bytes_per_vertex: f64,
    /// How they are stored.
    pub storage: String,
    /// Bytes shared by every vertex (bases, means, network weights), as stored.
    pub shared_bytes: usize,
    /// 8-bit RMSE over covered pixels.
    pub rmse: f64,
    /// PSNR of it, dB.
    pub psnr: f64,
    /// Per-vertex relative RMSE of linear radiance.
    pub relative_rmse: f64,
    /// Single-thread shading time per vertex, ns (all three channels).
    pub ns_per_vertex: f64,
}

/// What `evaluate` needs besides the scene and environments.
pub struct EvalSettings {
    /// Camera.
    pub camera: CameraSettings,
    /// Diffuse albedo.
    pub albedo: [f32; 3],
    /// Where images and tables go.
    pub out: PathBuf,
    /// Write every method's image and error image, not only the contact sheets.
    pub pictures: bool,
    /// Pictures of each environment in `out/<environment>/` (else straight in `out`).
    pub folder_per_environment: bool,
}

/// The model of blob `name`, if it holds the scene's `vertices` vertices from `first`.
fn blob_of_scene<'a>(name: &str, bytes: &'a [u8], first: Option<u32>, vertices: usize) -> anyhow::Result<Model<'a>> {
    let model = Model::parse(bytes).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
    let holds = model.vertex_count() as usize;
    match first {
        None => anyhow::ensure!(
            holds == vertices,
            "blob {name} holds {holds} vertices, the scene {vertices}: export it for this scene"
        ),
        Some(first) => anyhow::ensure!(
            first as usize + vertices <= holds,
            "blob {name} holds {holds} vertices, not the scene's {vertices} from vertex {first}"
        ),
    }
    Ok(model)
}

/// Every blob and bake is of this scene, checked before any work or picture: the
/// vertex count, and a blob's stored positions (its fingerprint of the scene) equal to
/// the bake's; a blob of another scene with as many vertices would shade silently wrong.
fn check_methods(scene: &Bake, positions: &[glam::Vec3], methods: &[Method]) -> anyhow::Result<()> {
    let vertices = positions.len();
    for method in methods {
        match method {
            Method::Bake { name, bake } => anyhow::ensure!(
                bake.info().vertex_count as usize == vertices && bake.texels() == scene.texels(),
                "bake {name} is not of the scene's mesh and resolution"
            ),
            Method::Blob { name, bytes, first_vertex } => {
                let model = blob_of_scene(name, bytes, *first_vertex, vertices)?;
                if let Some(stored) = model.blob().positions() {
                    let stored = &stored[first_vertex.unwrap_or(0) as usize..];
                    let scale = positions.iter().map(|p| p.abs().max_element()).fold(1e-30f32, f32::max);
                    if let Some(v) = stored
                        .iter()
                        .zip(positions)
                        .position(|(a, b)| (glam::Vec3::from(*a) - *b).abs().max_element() > 1e-5 * scale)
                    {
                        anyhow::bail!(
                            "blob {name} was exported for another scene: its vertex {v} is at {:?}, the scene's at {}",
                            stored[v],
                            positions[v]
                        );
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// Renders the reference and every method under every environment, writes the
/// pictures, a contact sheet per environment, `results.md` and `results.json`.
pub fn evaluate(
    scene: &Bake,
    envs: &[Environment],
    methods: &[Method],
    settings: &EvalSettings,
) -> anyhow::Result<Vec<Row>> {
    let mesh = scene.mesh()?;
    check_methods(scene, &mesh.positions, methods)?;
    let object = scene.info().floor_first_vertex.map_or(mesh.positions.len(), |f| f as usize);
    let coverage = Coverage::new(&mesh, object, &settings.camera);
    let max_order = methods.iter().filter_map(|m| if let Method::Sh { order } = m { Some(*order) } else { None }).max();
    let data = SceneData::new(scene, max_order.unwrap_or(0))?;
    let vertices = mesh.positions.len();
    let (w, h) = (coverage.width, coverage.height);
    let mut rows = Vec::new();
    let progress = crate::progress::bar((envs.len() * methods.len()) as u64, "shading");
    for env in envs {
        let dir = if settings.folder_per_environment { settings.out.join(&env.name) } else { settings.out.clone() };
        let reference = reference_radiance(scene, env, settings.albedo)?;
        let reference_pixels = coverage.shade(&reference);
        let exposure = exposure(&reference_pixels);
        let reference_picture = Picture::tone_map(&reference_pixels, exposure, w, h);
        if settings.pictures {
            reference_picture.save_png(&dir.join("reference.png"))?;
        }
        let mut sheet_rows = Vec::new();
        for method in methods {
            progress.set_message(format!("{}: {}", env.name, method.label()));
            let (radiance, ns) = method_radiance(method, &data, env, vertices, settings.albedo)?;
            let picture = Picture::tone_map(&coverage.shade(&radiance), exposure, w, h);
            let error = picture.error_x5(&reference_picture);
            if settings.pictures {
                picture.save_png(&dir.join(format!("{}.png", method.slug())))?;
                error.save_png(&dir.join(format!("{}_error_x5.png", method.slug())))?;
            }
            let rmse = image_rmse(&picture, &reference_picture);
            let (bytes_per_vertex, storage, shared_bytes) = method.storage();
            rows.push(Row {
                env: env.name.clone(),
                method: method.label(),
                bytes_per_vertex,
                storage,
                shared_bytes,
                rmse,
                psnr: psnr(rmse),
                relative_rmse: relative_rmse(&radiance, &reference),
                ns_per_vertex: ns,
            });
            let caption = format!("{}: RMSE {:.2}, PSNR {:.1} dB", method.label(), rmse, psnr(rmse));
            sheet_rows.push((caption, picture, error));
            progress.inc(1);
        }
        let blank = Picture::tone_map(&vec![None; (w * h) as usize], 1.0, w, h);
        let mut sheet = vec![(format!("{}: reference (the bake, exact)", env.name), vec![&reference_picture, &blank])];
        sheet.extend(sheet_rows.iter().map(|(caption, p, e)| (caption.clone(), vec![p, e])));
        Picture::labelled_sheet(&sheet).save_png(&dir.join("sheet.png"))?;
        progress.suspend(|| {
            eprintln!(
                "{}: {} rendered into {}",
                env.name,
                crate::progress::count(methods.len(), "method", "methods"),
                dir.display()
            )
        });
    }
    progress.finish_and_clear();
    write_atomically(&settings.out.join("results.json"), serde_json::to_string_pretty(&rows)?.as_bytes())?;
    write_atomically(&settings.out.join("results.md"), markdown(&rows, methods, scene).as_bytes())?;
    Ok(rows)
}

/// The table: mean over environments per method, then every environment.
pub fn markdown(rows: &[Row], methods: &[Method], scene: &Bake) -> String {
    let mut s = String::new();
    let info = scene.info();
    let _ = writeln!(
        s,
        "Scene: {} ({} vertices, N = {}). RMSE and PSNR: 8-bit sRGB over the pixels that see the scene \
         (background excluded); relative RMSE: per-vertex linear radiance; time: one thread, per vertex, \
         three channels, the light's projection excluded.\n",
        info.source, info.total_vertices, info.settings.resolution
    );
    let header = "| method | bytes/vertex | stored as | shared (KB) | RMSE (8-bit) | PSNR (dB) | relative RMSE | ns/vertex |\n|---|---|---|---|---|---|---|---|\n";
    let _ = write!(s, "## Mean over environments\n\n{header}");
    for m in methods {
        let of: Vec<&Row> = rows.iter().filter(|r| r.method == m.label()).collect();
        let mean = |f: fn(&Row) -> f64| of.iter().map(|r| f(r)).sum::<f64>() / of.len().max(1) as f64;
        if let Some(first) = of.first() {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.2} | {:.2} | {:.4} | {:.0} |",
                first.method,
                first.bytes_per_vertex,
                first.storage,
                first.shared_bytes.div_ceil(1024),
                mean(|r| r.rmse),
                mean(|r| r.psnr),
                mean(|r| r.relative_rmse),
                mean(|r| r.ns_per_vertex)
            );
        }
    }
    s.push_str(&worst::markdown(&worst::worst_maps(rows, methods)));
    let mut envs: Vec<&str> = rows.iter().map(|r| r.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let _ = write!(
            s,
            "\n## {env}\n\nSheet: `{env}/sheet.png` (rows: reference, then the methods in this order, each under its name and RMSE; columns: image, error x5).\n\n{header}"
        );
        for r in rows.iter().filter(|r| r.env == env) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.2} | {:.2} | {:.4} | {:.0} |",
                r.method,
                r.bytes_per_vertex,
                r.storage,
                r.shared_bytes.div_ceil(1024),
                r.rmse,
                r.psnr,
                r.relative_rmse,
                r.ns_per_vertex
            );
        }
    }
    s
}
