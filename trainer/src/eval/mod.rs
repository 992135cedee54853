//! `nbf eval` and `nbf render`: every method shades the same baked scene under the
//! same environments; each is rendered with the reference's exposure and scored with
//! `metrics`. Methods (`method::Method`): SH PRT of several orders (`sh`), PCA and
//! clustered PCA fitted here (`pca`, `cpca`; which of them, on what: `baselines`),
//! per-vertex wavelets (`wavelet`),
//! other bakes (`exact`) and blobs (`blob`). The maps are `environment`'s, the table
//! `report`'s; this module is the loop.

pub mod baselines;
pub mod blob;
pub mod budget;
pub mod cpca;
pub mod environment;
pub mod exact;
pub mod method;
pub mod metrics;
pub mod pca;
pub mod render;
pub mod report;
pub mod rows;
pub mod saved;
pub mod sh;
pub mod sun_term;
pub mod visibility;
pub mod wavelet;
pub mod worst;

use std::path::PathBuf;

use serde::Serialize;

use self::environment::Environment;
use self::exact::reference_radiance;
use self::method::Method;
use self::metrics::{image_rmse, psnr, relative_rmse};
use self::render::{Camera, CameraSettings, Coverage, Frame, Picture, exposure};
use self::report::markdown;
use crate::io::output::write_atomically;
use crate::scene::bake::Bake;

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

#[cfg(test)]
mod tests {
    use super::baselines::Baselines;
    use super::budget::BasisPrecision;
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
