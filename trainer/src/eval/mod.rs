//! `nbf eval` and `nbf render`: every method shades the same baked scene under the
//! same environments; each is rendered with the reference's exposure and scored with
//! `metrics`. Methods (`method::Method`): SH PRT of several orders (`sh`), PCA and
//! clustered PCA fitted here (`pca`, `cpca`), other bakes (`exact`) and blobs (`blob`).

pub mod blob;
pub mod budget;
pub mod cpca;
pub mod exact;
pub mod method;
pub mod metrics;
pub mod pca;
pub mod render;
pub mod saved;
pub mod sh;
pub mod worst;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use glam::Quat;
use nbf_runtime::resample::{Equirect, PreparedMap, energy, resample_equirect};
use serde::Serialize;

use self::budget::BasisPrecision;
use self::cpca::CpcaBaseline;
use self::exact::reference_radiance;
use self::method::Method;
use self::metrics::{image_rmse, psnr, relative_rmse};
use self::pca::{Pca, PcaBaseline};
use self::render::{Camera, CameraSettings, Coverage, Frame, Picture, exposure};
use self::saved::SavedFits;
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
        Self::load_by(path, n, |source, texels| resample_equirect(source, Quat::IDENTITY, n, texels))
    }

    /// [`Self::load`] by the runtime's prepared resampler, which turns a map every
    /// frame (`PreparedMap`): what an engine that rotates the map sees, to score
    /// against the exact resampling.
    pub fn load_prepared(path: &Path, n: u32) -> anyhow::Result<Self> {
        Self::load_by(path, n, |source, texels| {
            // Over the limits there is no length; preparing into no storage says why.
            let len = PreparedMap::equirect_storage_len(source.width, source.height, n).unwrap_or(0);
            PreparedMap::from_equirect(source, n, &mut vec![0.0f32; len])?.resample_into(Quat::IDENTITY, texels)
        })
    }

    /// The map at `path` resampled to side `n` by `resample`.
    fn load_by(
        path: &Path,
        n: u32,
        resample: impl FnOnce(&Equirect<'_>, &mut [[f32; 3]]) -> Result<(), nbf_runtime::Error>,
    ) -> anyhow::Result<Self> {
        let source = load_equirect(path)?;
        let mut texels = vec![[0.0f32; 3]; (n * n) as usize];
        resample(&source.view(), &mut texels).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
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
    /// A folder where the PCA and CPCA fits are kept (`saved`), and found again by a
    /// later run on the same inputs.
    pub fits: Option<PathBuf>,
    /// Beside every int8 PCA and CPCA row over its shared budget (`budget`), the
    /// largest of its kind within it.
    pub within_budget: bool,
}

/// A PCA row: `(k, int8 coefficients, basis)`.
type PcaRow = (usize, bool, BasisPrecision);

/// A CPCA row: `(clusters, k, basis)`.
type CpcaRow = (usize, usize, BasisPrecision);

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
            let saved = self.fits.as_deref().map(|dir| SavedFits::new(dir, scene, &bakes)).transpose()?;
            let mut set = FitSet { scene, bakes: &bakes, fitted_on: pca::fitted_on(&bakes), samples: None, saved };
            let (pcas, cpcas) = self.stores(&set.fitted_on, scene.texels(), (&pca_k, &pca_int8_k), &cpca);
            set.pca_baselines(&pcas, &mut methods)?;
            for (clusters, k, basis) in cpcas {
                methods.push(Box::new(set.cpca_baseline((clusters, k), basis)?));
            }
        }
        Ok(methods)
    }

    /// The PCA and CPCA rows of one fit set: f32 rows in f32, int8 ones on f16
    /// bases, and with `within_budget` beside each one over its budget the largest
    /// within it (`budget::largest_within`).
    fn stores(
        &self,
        fitted_on: &str,
        texels: usize,
        (pca_k, pca_int8_k): (&[usize], &[usize]),
        cpca: &[(usize, usize)],
    ) -> (Vec<PcaRow>, Vec<CpcaRow>) {
        let limit = budget::shared_budget(fitted_on);
        let within = |clusters: usize, k: usize| {
            let over = clusters * BasisPrecision::F16.shared_bytes(k, texels) > limit;
            (self.within_budget && over).then(|| budget::largest_within(limit, clusters, k, texels)).flatten()
        };
        fn add<T: PartialEq>(rows: &mut Vec<T>, row: T) {
            if !rows.contains(&row) {
                rows.push(row);
            }
        }
        let mut pcas = Vec::new();
        pca_k.iter().for_each(|&k| add(&mut pcas, (k, false, BasisPrecision::F32)));
        for &k in pca_int8_k {
            add(&mut pcas, (k, true, BasisPrecision::F16));
            within(1, k).into_iter().for_each(|(_, k, basis)| add(&mut pcas, (k, true, basis)));
        }
        let mut cpcas = Vec::new();
        for &(clusters, k) in cpca {
            add(&mut cpcas, (clusters, k, BasisPrecision::F16));
            within(clusters, k).into_iter().for_each(|row| add(&mut cpcas, row));
        }
        (pcas, cpcas)
    }
}

/// The PCA and CPCA baselines fitted on one set of bakes: their samples are read
/// once, when a fit needs them (not when every fit is saved).
struct FitSet<'a> {
    scene: &'a Bake,
    bakes: &'a [PathBuf],
    fitted_on: String,
    samples: Option<Vec<f32>>,
    saved: Option<SavedFits>,
}

impl FitSet<'_> {
    fn samples(&mut self) -> anyhow::Result<&mut Vec<f32>> {
        if self.samples.is_none() {
            self.samples = Some(pca::samples(self.scene, self.bakes, FIT_SAMPLES)?);
        }
        self.samples.as_mut().ok_or_else(|| anyhow::anyhow!("no samples"))
    }

    /// PCA of every `(k, int8, basis)`, from one fit of the largest k: every smaller
    /// k is its leading directions.
    fn pca_baselines(&mut self, wanted: &[PcaRow], methods: &mut Vec<Box<dyn Method>>) -> anyhow::Result<()> {
        let Some(largest) = wanted.iter().map(|w| w.0).max() else { return Ok(()) };
        let texels = self.scene.texels();
        let mut fit = None;
        for &(k, int8, basis) in wanted {
            let int8_name = if int8 { "_int8" } else { "" };
            let name = format!("pca{k}{int8_name}{}{}", basis.slug(), fit_suffix(&self.fitted_on));
            let settings =
                format!("PCA k = {k} of {largest}, int8 {int8}{}, {FIT_SAMPLES} samples, seed 7", basis.label());
            let kept = self.saved.as_ref().and_then(|s| s.load(&name, &settings));
            if let Some(b) = kept.and_then(|a| PcaBaseline::from_saved(a, k, texels, &self.fitted_on, (int8, basis))) {
                methods.push(Box::new(b));
                continue;
            }
            if fit.is_none() {
                let progress =
                    crate::io::progress::spinner(&format!("fitting PCA k = {largest} on {}", self.fitted_on));
                fit = Some(Pca::fit(self.samples()?, texels, largest, 7)?);
                progress.finish_and_clear();
            }
            let directions = fit.as_ref().map(|f| f.leading(k)).ok_or_else(|| anyhow::anyhow!("no PCA fit"))?;
            let baseline = PcaBaseline::new(self.scene, directions, &self.fitted_on, int8, basis)?;
            if let Some(saved) = &self.saved {
                saved.save(&name, &settings, &baseline.saved_arrays())?;
            }
            methods.push(Box::new(baseline));
        }
        Ok(())
    }

    fn cpca_baseline(&mut self, (clusters, k): (usize, usize), basis: BasisPrecision) -> anyhow::Result<CpcaBaseline> {
        let name = format!("cpca{clusters}x{k}{}{}", basis.slug(), fit_suffix(&self.fitted_on));
        let settings = format!("CPCA {clusters} x {k}{}, {FIT_SAMPLES} samples, seed 11", basis.label());
        let texels = self.scene.texels();
        let kept = self.saved.as_ref().and_then(|s| s.load(&name, &settings));
        if let Some(b) = kept.and_then(|a| CpcaBaseline::from_saved(a, (clusters, k), texels, &self.fitted_on, basis)) {
            return Ok(b);
        }
        let (scene, fitted_on) = (self.scene, self.fitted_on.clone());
        let baseline = CpcaBaseline::fit(scene, self.samples()?, &fitted_on, (clusters, k), basis)?;
        if let Some(saved) = &self.saved {
            let arrays = baseline.saved_arrays();
            saved.save(&name, &settings, &arrays.iter().map(Vec::as_slice).collect::<Vec<_>>())?;
        }
        Ok(baseline)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_over_their_budget_get_a_twin_within_it() {
        let texels = 128 * 128;
        let held = Baselines { within_budget: true, ..Baselines::default() };
        let (pcas, cpcas) = held.stores(SCENE_ITSELF, texels, (&[16], &[64, 16]), &[(8, 63)]);
        // PCA-16 int8 on f16 (557,056 bytes) fits 1 MiB: no twin.
        let expected = [
            (16, false, BasisPrecision::F32),
            (64, true, BasisPrecision::F16),
            (61, true, BasisPrecision::Int8),
            (16, true, BasisPrecision::F16),
        ];
        assert_eq!(pcas, expected);
        assert_eq!(cpcas, [(8, 63, BasisPrecision::F16), (1, 61, BasisPrecision::Int8)]);
        let (_, cpcas) = held.stores("30 training bakes", texels, (&[], &[]), &[(16, 63), (3, 63)]);
        // 3 clusters on f16 bases are over too; their twin is already there.
        assert_eq!(cpcas, [(16, 63, BasisPrecision::F16), (3, 63, BasisPrecision::Int8), (3, 63, BasisPrecision::F16)]);
        let unheld = Baselines::default();
        let (pcas, cpcas) = unheld.stores(SCENE_ITSELF, texels, (&[], &[64]), &[(8, 63)]);
        assert_eq!((pcas.len(), cpcas.len()), (1, 1));
    }
}
