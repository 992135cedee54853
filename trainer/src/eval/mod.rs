//! `nbf eval` and `nbf render`: every method shades the same baked scene under the
//! same environments; each is rendered with the reference's exposure and scored with
//! `metrics`. Methods: SH PRT of several orders, PCA with k components, and blobs.

pub mod pca;
pub mod sh;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use glam::Quat;
use nbf_runtime::resample::{energy, resample_equirect};
use nbf_runtime::{Model, Scratch};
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
    /// PCA with `k` coefficients per vertex (f32).
    Pca {
        /// The basis.
        pca: Box<pca::Pca>,
        /// `[V, k]`.
        coefficients: Vec<f32>,
        /// Where the basis was fitted.
        fitted_on: String,
    },
    /// A blob, shaded by the runtime.
    Blob {
        /// Name in tables and file names.
        name: String,
        /// Its bytes.
        bytes: Vec<u8>,
    },
}

impl Method {
    /// Name in tables.
    pub fn label(&self) -> String {
        match self {
            Method::Sh { order } => format!("SH order {order} ({} coeff.)", order * order),
            Method::Pca { pca, fitted_on, .. } => format!("PCA k = {} (fit on {fitted_on})", pca.k),
            Method::Blob { name, .. } => name.clone(),
        }
    }

    /// Name in file names.
    pub fn slug(&self) -> String {
        match self {
            Method::Sh { order } => format!("sh{order}"),
            Method::Pca { pca, .. } => format!("pca{}", pca.k),
            Method::Blob { name, .. } => {
                name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect()
            }
        }
    }

    /// Bytes stored per vertex, and how.
    pub fn storage(&self) -> (f64, String) {
        match self {
            Method::Sh { order } => ((4 * order * order) as f64, format!("{} x f32", order * order)),
            Method::Pca { pca, .. } => ((4 * pca.k) as f64, format!("{} x f32", pca.k)),
            Method::Blob { bytes, .. } => match Model::parse(bytes) {
                Ok(m) => (
                    m.latent_dim() as f64,
                    format!("{} x int8 (+{} KB network)", m.latent_dim(), network_bytes(&m) / 1024),
                ),
                Err(_) => (f64::NAN, "invalid".into()),
            },
        }
    }
}

fn network_bytes(model: &Model<'_>) -> usize {
    let latents = model.vertex_count() as usize * model.latent_dim();
    let positions = model.blob().positions().map_or(0, |p| p.len() * 12);
    model.blob().container().bytes().len().saturating_sub(latents + positions)
}

/// The shared per-scene state methods read from.
pub struct SceneData {
    /// SH coefficients `[V, max_order^2]` of every vertex, when SH rows are asked for.
    pub sh: Option<(usize, Vec<f32>, Vec<f64>)>,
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
        Ok(Self { sh: Some((max_order, coefficients, projection)) })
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
    let scale: [f32; 3] = std::array::from_fn(|c| albedo[c] * std::f32::consts::FRAC_1_PI * env.energy[c]);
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
            let (max_order, coefficients, projection) =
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
        Method::Blob { name, bytes } => {
            let model = Model::parse(bytes).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
            anyhow::ensure!(
                model.vertex_count() as usize == vertices,
                "blob {name} holds {} vertices, the scene {vertices}: export it for this scene",
                model.vertex_count()
            );
            let light = model.encode_light(&env.texels).map_err(|e| anyhow::anyhow!("blob {name}: {e}"))?;
            let mut out = vec![[0.0f32; 3]; vertices];
            let mut scratch = Scratch::new();
            let start = Instant::now();
            for (i, chunk) in out.chunks_mut(4096).enumerate() {
                model
                    .shade_with(&mut scratch, &light, (i * 4096) as u32, albedo, chunk)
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

/// Renders the reference and every method under every environment, writes the
/// pictures, a contact sheet per environment, `results.md` and `results.json`.
pub fn evaluate(
    scene: &Bake,
    envs: &[Environment],
    methods: &[Method],
    settings: &EvalSettings,
) -> anyhow::Result<Vec<Row>> {
    let mesh = scene.mesh()?;
    let object = scene.info().floor_first_vertex.map_or(mesh.positions.len(), |f| f as usize);
    let coverage = Coverage::new(&mesh, object, &settings.camera);
    let max_order = methods.iter().filter_map(|m| if let Method::Sh { order } = m { Some(*order) } else { None }).max();
    let data = SceneData::new(scene, max_order.unwrap_or(0))?;
    let vertices = mesh.positions.len();
    let (w, h) = (coverage.width, coverage.height);
    let mut rows = Vec::new();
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
            let (radiance, ns) = method_radiance(method, &data, env, vertices, settings.albedo)?;
            let picture = Picture::tone_map(&coverage.shade(&radiance), exposure, w, h);
            let error = picture.error_x5(&reference_picture);
            if settings.pictures {
                picture.save_png(&dir.join(format!("{}.png", method.slug())))?;
                error.save_png(&dir.join(format!("{}_error_x5.png", method.slug())))?;
            }
            let rmse = image_rmse(&picture, &reference_picture);
            let (bytes_per_vertex, storage) = method.storage();
            rows.push(Row {
                env: env.name.clone(),
                method: method.label(),
                bytes_per_vertex,
                storage,
                rmse,
                psnr: psnr(rmse),
                relative_rmse: relative_rmse(&radiance, &reference),
                ns_per_vertex: ns,
            });
            sheet_rows.push((picture, error));
        }
        let blank = Picture::tone_map(&vec![None; (w * h) as usize], 1.0, w, h);
        let mut sheet: Vec<Vec<&Picture>> = vec![vec![&reference_picture, &blank]];
        sheet.extend(sheet_rows.iter().map(|(p, e)| vec![p, e]));
        Picture::sheet(&sheet).save_png(&dir.join("sheet.png"))?;
        eprintln!("{}: {} methods rendered into {}", env.name, methods.len(), dir.display());
    }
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
    let header = "| method | bytes/vertex | stored as | RMSE (8-bit) | PSNR (dB) | relative RMSE | ns/vertex |\n|---|---|---|---|---|---|---|\n";
    let _ = write!(s, "## Mean over environments\n\n{header}");
    for m in methods {
        let of: Vec<&Row> = rows.iter().filter(|r| r.method == m.label()).collect();
        let mean = |f: fn(&Row) -> f64| of.iter().map(|r| f(r)).sum::<f64>() / of.len().max(1) as f64;
        if let Some(first) = of.first() {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.2} | {:.2} | {:.4} | {:.0} |",
                first.method,
                first.bytes_per_vertex,
                first.storage,
                mean(|r| r.rmse),
                mean(|r| r.psnr),
                mean(|r| r.relative_rmse),
                mean(|r| r.ns_per_vertex)
            );
        }
    }
    let mut envs: Vec<&str> = rows.iter().map(|r| r.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let _ = write!(
            s,
            "\n## {env}\n\nSheet: `{env}/sheet.png` (rows: reference, then the methods in this order; columns: image, error x5).\n\n{header}"
        );
        for r in rows.iter().filter(|r| r.env == env) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.2} | {:.2} | {:.4} | {:.0} |",
                r.method, r.bytes_per_vertex, r.storage, r.rmse, r.psnr, r.relative_rmse, r.ns_per_vertex
            );
        }
    }
    s
}
