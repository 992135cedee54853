//! `nbf eval` and `nbf render`: every method shades the same baked scene under the
//! same environments; each is rendered with the reference's exposure and scored with
//! `metrics`. Methods (`method::Method`): SH PRT of several orders (`sh`), PCA and
//! clustered PCA fitted here (`pca`, `cpca`), other bakes (`exact`) and blobs (`blob`).

pub mod blob;
pub mod cpca;
pub mod exact;
pub mod method;
pub mod metrics;
pub mod pca;
pub mod render;
pub mod sh;
pub mod worst;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use glam::Quat;
use nbf_runtime::resample::{energy, resample_equirect};
use serde::Serialize;

use self::cpca::CpcaBaseline;
use self::exact::reference_radiance;
use self::method::Method;
use self::metrics::{image_rmse, psnr, relative_rmse};
use self::pca::PcaBaseline;
use self::render::{Camera, CameraSettings, Coverage, Frame, Picture, exposure};
use self::sh::{Sh, ShData};
use crate::io::image::load_equirect;
use crate::io::output::write_atomically;
use crate::scene::bake::Bake;
use crate::scene::truth::solid_angles;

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

/// What a PCA or CPCA baseline says when fitted on the scene it shades.
pub const SCENE_ITSELF: &str = "the scene itself";

/// The slug's mark of a baseline fitted on the scene (beside one from training bakes).
fn fit_suffix(fitted_on: &str) -> &'static str {
    if fitted_on == SCENE_ITSELF { "_scene" } else { "" }
}

/// A name as a file name: ASCII letters and digits, the rest `_`.
fn slug_of(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect()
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
    /// The methods, fitted: SH on the scene, PCA and CPCA on the training bakes (on
    /// the scene when there are none), and the scene-fitted rows on the scene.
    pub fn methods(&self, scene: &Bake) -> anyhow::Result<Vec<Box<dyn Method>>> {
        let mut methods: Vec<Box<dyn Method>> = Vec::new();
        if let Some(&max_order) = self.sh_orders.iter().max() {
            let data = Arc::new(ShData::new(scene, max_order)?);
            for &order in &self.sh_orders {
                methods.push(Box::new(Sh { order, data: data.clone() }));
            }
        }
        let fits = [
            (self.train.clone(), self.pca_k.clone(), self.pca_int8_k.clone(), self.cpca.clone()),
            (Vec::new(), Vec::new(), self.scene_pca_int8_k.clone(), self.scene_cpca.clone()),
        ];
        for (bakes, pca_k, pca_int8_k, cpca) in fits {
            if pca_k.is_empty() && pca_int8_k.is_empty() && cpca.is_empty() {
                continue;
            }
            let (samples, fitted_on) = pca::samples(scene, &bakes, FIT_SAMPLES)?;
            for (&k, int8) in pca_k.iter().map(|k| (k, false)).chain(pca_int8_k.iter().map(|k| (k, true))) {
                methods.push(Box::new(PcaBaseline::fit(scene, &samples, &fitted_on, k, int8)?));
            }
            for (clusters, k) in cpca {
                methods.push(Box::new(CpcaBaseline::fit(scene, &samples, &fitted_on, clusters, k)?));
            }
        }
        Ok(methods)
    }
}

/// The scene's transfer images as f32, 4096 rows at a time: a whole scene in f32 is
/// twice its bake (1.8 GB for the full dragon).
fn each_rows_chunk(scene: &Bake, mut f: impl FnMut(&[f32]) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let transfer = scene.rows()?;
    for at in (0..transfer.len()).step_by(4096) {
        let rows = at..(at + 4096).min(transfer.len());
        f(&transfer.rows_f32(rows.clone()))?;
        scene.release(rows);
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

/// `scale_c (offset_c + row[..k] . light_c)` for every row of `coefficients` (rows
/// of `stride` values), and the time per vertex: the shading of the linear baselines.
fn dot_rows(
    coefficients: &[f32],
    k: usize,
    stride: usize,
    light: &[Vec<f32>; 3],
    offset: [f32; 3],
    scale: [f32; 3],
    vertices: usize,
) -> (Vec<[f32; 3]>, f64) {
    let start = Instant::now();
    let out: Vec<[f32; 3]> = coefficients
        .chunks_exact(stride)
        .map(|row| {
            std::array::from_fn(|c| {
                scale[c] * (offset[c] + row[..k].iter().zip(&light[c]).map(|(a, b)| a * b).sum::<f32>())
            })
        })
        .collect();
    (out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64)
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Environment.
    pub env: String,
    /// Which method: its place in the list `evaluate` was given. Rows are joined to
    /// methods by it, not by the label (two methods may share one).
    #[serde(skip)]
    pub method_index: usize,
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
    /// The linear value the reference's 99th-percentile luminance maps to before the
    /// sRGB curve, for every method alike: 1.0 (white) is the exposure of every table
    /// in docs/; less leaves a sunlit floor grey, so that a shadow on it reads.
    pub highlight: f32,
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
    methods: &[Box<dyn Method>],
    settings: &EvalSettings,
) -> anyhow::Result<Vec<Row>> {
    let mesh = scene.mesh()?;
    for method in methods {
        method.check_scene(scene, &mesh.positions)?;
    }
    let object = scene.info().floor_first_vertex.map_or(mesh.positions.len(), |f| f as usize);
    // One view for every environment, unless it frames each one's shadow.
    let shared_coverage =
        (settings.camera.frame != Frame::Shadow).then(|| Coverage::new(&mesh, object, &settings.camera));
    let vertices = mesh.positions.len();
    let (w, h) = (settings.camera.width, settings.camera.height);
    let mut rows = Vec::new();
    let progress = crate::io::progress::bar((envs.len() * methods.len()) as u64, "shading");
    for env in envs {
        let dir = if settings.folder_per_environment { settings.out.join(&env.name) } else { settings.out.clone() };
        let reference = reference_radiance(scene, env, settings.albedo)?;
        let own_coverage;
        let coverage = match &shared_coverage {
            Some(c) => c,
            None => {
                own_coverage = Coverage::from_camera(&mesh, &Camera::lit(&mesh, object, &reference, &settings.camera));
                &own_coverage
            }
        };
        let reference_pixels = coverage.shade(&reference);
        let exposure = exposure(&reference_pixels) * settings.highlight;
        let reference_picture = Picture::tone_map(&reference_pixels, exposure, w, h);
        if settings.pictures {
            reference_picture.save_png(&dir.join("reference.png"))?;
        }
        let mut sheet_rows = Vec::new();
        for (method_index, method) in methods.iter().enumerate() {
            progress.set_message(format!("{}: {}", env.name, method.label()));
            let (radiance, ns) = method.radiance(env, vertices, settings.albedo)?;
            let picture = Picture::tone_map(&coverage.shade(&radiance), exposure, w, h);
            let error = picture.error_x5(&reference_picture);
            if settings.pictures {
                picture.save_png(&dir.join(format!("{}.png", method.slug())))?;
                error.save_png(&dir.join(format!("{}_error_x5.png", method.slug())))?;
            }
            let rmse = image_rmse(&picture, &reference_picture);
            let storage = method.storage();
            rows.push(Row {
                env: env.name.clone(),
                method_index,
                method: method.label(),
                bytes_per_vertex: storage.bytes_per_vertex,
                storage: storage.stored_as,
                shared_bytes: storage.shared_bytes,
                rmse,
                psnr: psnr(rmse),
                relative_rmse: relative_rmse(&radiance, &reference),
                ns_per_vertex: ns,
            });
            let caption = format!("{}: RMSE {:.2}, PSNR {:.1} dB", method.label(), rmse, psnr(rmse));
            sheet_rows.push((caption, picture, error));
            progress.inc(1);
        }
        write_sheet(&env.name, &reference_picture, &sheet_rows, &dir.join("sheet.png"))?;
        progress.suspend(|| {
            eprintln!(
                "{}: {} rendered into {}",
                env.name,
                crate::io::progress::count(methods.len(), "method", "methods"),
                dir.display()
            )
        });
    }
    progress.finish_and_clear();
    write_atomically(&settings.out.join("results.json"), serde_json::to_string_pretty(&rows)?.as_bytes())?;
    write_atomically(&settings.out.join("results.md"), markdown(&rows, methods, scene).as_bytes())?;
    Ok(rows)
}

/// The contact sheet of one environment: the reference, then each method's picture
/// and error under its caption.
fn write_sheet(
    env: &str,
    reference: &Picture,
    rows: &[(String, Picture, Picture)],
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let blank = Picture::tone_map(&vec![None; reference.rgb.len()], 1.0, reference.width, reference.height);
    let mut sheet = vec![(format!("{env}: reference (the bake, exact)"), vec![reference, &blank])];
    sheet.extend(rows.iter().map(|(caption, p, e)| (caption.clone(), vec![p, e])));
    Picture::labelled_sheet(&sheet).save_png(path)
}

/// The table: mean over environments per method, then every environment.
pub fn markdown(rows: &[Row], methods: &[Box<dyn Method>], scene: &Bake) -> String {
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
    for index in 0..methods.len() {
        let of: Vec<&Row> = rows.iter().filter(|r| r.method_index == index).collect();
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
