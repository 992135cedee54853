//! `nbf eval`: SH, PCA, CPCA and blobs compared on a baked scene, or on every part of a scene list.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;

use super::{ViewArgs, name_and_path, print_rows, read_blob};
use crate::eval::Row;
use crate::eval::baselines::Baselines;
use crate::eval::blob::BlobMethod;
use crate::eval::environment::Environment;
use crate::eval::evaluate;
use crate::eval::exact::OtherBake;
use crate::eval::method::Method;
use crate::eval::sun_term::{SunCodes, SunTerm};
use crate::eval::visibility::{Profile, ProfileFrame, VisibilityLayout};
use crate::io::image::collect_files;
use crate::scene::bake::Bake;
use crate::scene::list::{SceneBlobManifest, SceneList};

#[derive(clap::Args)]
pub(super) struct Args {
    /// Bake of the scene.
    #[arg(long, required_unless_present = "scene_list")]
    scene: Option<PathBuf>,
    /// A level instead of one bake: every object of this scene list (docs/SCENES.md)
    /// from its bake in --bakes, with its blob from --blobs, each into --out/NAME/,
    /// and --out/scene.md, the table of every object.
    #[arg(long, conflicts_with_all = ["scene", "blob", "bake"], requires = "bakes")]
    scene_list: Option<PathBuf>,
    /// With --scene-list: the folder of its bakes (`nbf bake --scene-list`'s --out).
    #[arg(long, requires = "scene_list")]
    bakes: Option<PathBuf>,
    /// With --scene-list: the folder `nbf export --scene-list` wrote (NAME.nbf per
    /// object, or scene.nbf with scene.json); its blobs are the rows "nbf".
    #[arg(long, requires = "scene_list")]
    blobs: Option<PathBuf>,
    /// Environment maps: equirectangular .hdr or .exr files, or folders of them
    /// (not .envs sets, which `train` and `export` take as --envs).
    #[arg(long, required = true, num_args = 1..)]
    maps: Vec<PathBuf>,
    /// Blobs exported for this scene, as NAME=FILE.
    #[arg(long, num_args = 1..)]
    blob: Vec<String>,
    /// SH orders, 1 to 32 (order n stores n^2 coefficients, at most the map's
    /// N^2 texels); the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "2,3,4,5,6,7,8",
          value_parser = parse_sh_order)]
    sh_orders: Vec<usize>,
    /// PCA component counts, f32 coefficients; the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "16,32,64")]
    pca_k: Vec<usize>,
    /// PCA component counts, int8 coefficients quantized as nbf quantizes latents
    /// (k bytes per vertex, f16 basis); the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "64")]
    pca_int8_k: Vec<usize>,
    /// Clustered PCA (Sloan et al. 2003) as CLUSTERSxK: a cluster index byte and K
    /// int8 coefficients per vertex, f16 bases.
    #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
    cpca: Vec<(usize, usize)>,
    /// Per-vertex wavelet PRT (Ng et al. 2003) at these bytes per vertex, at least 5:
    /// each vertex's largest Haar coefficients, an f16 scale and (u16 index, int8)
    /// pairs; the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "64",
          value_parser = parse_wavelet_bytes)]
    wavelet_bytes: Vec<usize>,
    /// Bakes PCA and CPCA are fitted on (the training objects); default: the scene.
    #[arg(long, num_args = 1..)]
    pca_train: Vec<PathBuf>,
    /// PCA component counts, int8, fitted on the scene itself (beside --pca-train).
    #[arg(long, value_delimiter = ',')]
    scene_pca_int8_k: Vec<usize>,
    /// CPCA as CLUSTERSxK fitted on the scene itself (beside --pca-train).
    #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
    scene_cpca: Vec<(usize, usize)>,
    /// Other bakes of the scene's mesh as NAME=FILE, shaded exactly: how far the
    /// reference is from converged (another seed, more rays, a finer resolution) or
    /// what a cheaper bake loses. One at another resolution sees the maps resampled
    /// to its own.
    #[arg(long, num_args = 1..)]
    bake: Vec<String>,
    /// Keep the PCA and CPCA fits in this folder, and take them from it when a
    /// later run has the same scene, training bakes and settings (at N = 128 the
    /// fits are minutes, an evaluation under other maps or from another view seconds).
    #[arg(long)]
    fits: Option<PathBuf>,
    /// Beside every int8 PCA and CPCA row whose shared bytes are over its budget
    /// (4 MiB fitted on training bakes, 1 MiB on the scene; such rows end in "no
    /// budget"), the largest of its kind that fits: fewer clusters, int8 bases,
    /// then fewer directions.
    #[arg(long)]
    within_budget: bool,
    /// Also the row "the truth, maps by the prepared resampler": the scene's bake
    /// shaded exactly under the maps as the runtime's `PreparedMap` resamples
    /// them (the resampler an engine turns a map with every frame), against the
    /// exact resampling: what the faster resampler costs.
    #[arg(long, conflicts_with = "scene_list")]
    prepared_truth: bool,
    #[command(flatten)]
    sun: SunTermArgs,
    #[command(flatten)]
    view: ViewArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// The row of `--prepared-truth`.
const PREPARED_TRUTH: &str = "the truth, maps by the prepared resampler";

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        scene,
        scene_list,
        bakes,
        blobs,
        maps,
        blob,
        sh_orders,
        pca_k,
        pca_int8_k,
        cpca,
        wavelet_bytes,
        pca_train,
        scene_pca_int8_k,
        scene_cpca,
        bake,
        fits,
        within_budget,
        prepared_truth,
        sun,
        view,
        out,
    } = args;
    let baselines = Baselines {
        sh_orders,
        pca_k,
        pca_int8_k,
        cpca,
        wavelet_bytes,
        train: pca_train,
        scene_pca_int8_k,
        scene_cpca,
        fits,
        within_budget,
    };
    let files = collect_files(&maps)?;
    let Some(scene) = scene else {
        let list = SceneList::load(scene_list.as_deref().context("--scene or --scene-list is required")?)?;
        let bakes = bakes.context("--scene-list needs --bakes")?;
        return eval_scene_list(&list, &bakes, blobs.as_deref(), &files, &baselines, &view, &out);
    };
    let scene_bake = Bake::open(&scene)?;
    let n = scene_bake.info().settings.resolution;
    let environments: Vec<Environment> =
        files.iter().map(|f| Environment::load(f, n)).collect::<anyhow::Result<_>>()?;
    // Every input is read before anything is fitted: a bad one fails at once.
    let mut inputs: Vec<Box<dyn Method>> = Vec::new();
    for value in &blob {
        let (name, path) = name_and_path(value, "--blob")?;
        inputs.push(Box::new(BlobMethod::from_file(name, read_blob(&path)?.0, &path)));
    }
    for value in &bake {
        let (name, path) = name_and_path(value, "--bake")?;
        let other = Bake::open(&path)?;
        let own_n = other.info().settings.resolution;
        let environments = if own_n == n {
            Vec::new()
        } else {
            files.iter().map(|f| Environment::load(f, own_n)).collect::<anyhow::Result<_>>()?
        };
        inputs.push(Box::new(OtherBake { name: name.to_string(), bake: Box::new(other), environments }));
    }
    if prepared_truth {
        let environments = files.iter().map(|f| Environment::load_prepared(f, n)).collect::<anyhow::Result<_>>()?;
        let name = PREPARED_TRUTH.to_string();
        inputs.push(Box::new(OtherBake { name, bake: Box::new(Bake::open(&scene)?), environments }));
    }
    inputs.extend(sun_term_methods(&scene, &scene_bake, &blob, &sun)?);
    let mut methods = baselines.methods(&scene_bake)?;
    methods.extend(inputs);
    let rows = evaluate(&scene_bake, &environments, &methods, &view.settings(&out))?;
    print_rows(&rows);
    print_worst_maps(&rows, &methods);
    eprintln!("table: {}", out.join("results.md").display());
    Ok(())
}

/// Each blob's worst map against each baseline of at most its bytes, on stderr.
fn print_worst_maps(rows: &[Row], methods: &[Box<dyn Method>]) {
    for w in crate::eval::worst::worst_maps(rows, methods) {
        eprintln!(
            "worst map: {} / {}: {:.2} on {} (loses on {} of {} maps)",
            w.method, w.baseline, w.ratio, w.map, w.lost, w.maps
        );
    }
}

/// `--sun-term`'s rows: for each visibility, every blob of `blobs` and the truth with
/// the sun term.
fn sun_term_methods(
    scene: &Path,
    scene_bake: &Bake,
    blobs: &[String],
    args: &SunTermArgs,
) -> anyhow::Result<Vec<Box<dyn Method>>> {
    let mut out: Vec<Box<dyn Method>> = Vec::new();
    for sun in &args.sun_term {
        let codes = Arc::new(match sun.layout() {
            Some(layout) => SunCodes::fit(scene_bake, layout, args.sun_softness)?,
            None => SunCodes::exact(scene_bake)?,
        });
        for value in blobs {
            let (name, path) = name_and_path(value, "--blob")?;
            let inner = Box::new(BlobMethod::from_file(name, read_blob(&path)?.0, &path));
            out.push(Box::new(SunTerm { inner, codes: codes.clone() }));
        }
        let truth =
            OtherBake { name: "the truth".into(), bake: Box::new(Bake::open(scene)?), environments: Vec::new() };
        out.push(Box::new(SunTerm { inner: Box::new(truth), codes }));
    }
    Ok(out)
}

/// `nbf eval --scene-list`: each part as `nbf eval --scene` would, into `out`/NAME/,
/// then `out`/scene.md, every method's mean over the maps for every part.
fn eval_scene_list(
    list: &SceneList,
    bakes: &Path,
    blobs: Option<&Path>,
    files: &[PathBuf],
    baselines: &Baselines,
    view: &ViewArgs,
    out: &Path,
) -> anyhow::Result<()> {
    let names = list.part_names();
    let bake_of = |name: &str| Bake::open(&bakes.join(format!("{name}.bake")));
    // Checked first, then opened again in turn: a part's pages leave memory with it.
    for name in &names {
        bake_of(name)?;
    }
    let blobs = blobs.map(|dir| SceneBlobs::open(dir, &names)).transpose()?;
    let mut table = SceneTable::default();
    // The maps resampled once per resolution, not once per part.
    let mut environments: Option<(u32, Vec<Environment>)> = None;
    for name in &names {
        let scene = &bake_of(name)?;
        let n = scene.info().settings.resolution;
        if environments.as_ref().is_none_or(|(at, _)| *at != n) {
            let loaded = files.iter().map(|f| Environment::load(f, n)).collect::<anyhow::Result<_>>()?;
            environments = Some((n, loaded));
        }
        let environments = &environments.as_ref().context("the maps were not loaded")?.1;
        // Each part's fits in a folder of its own.
        let part_baselines = Baselines { fits: baselines.fits.as_ref().map(|dir| dir.join(name)), ..baselines.clone() };
        let mut methods = part_baselines.methods(scene)?;
        if let Some(blobs) = &blobs {
            methods.push(blobs.method(name)?);
        }
        let mut settings = view.settings(&out.join(name));
        if scene.info().floor_first_vertex == Some(0) {
            // The floor alone: there is no object to frame.
            settings.camera.frame = crate::eval::render::Frame::Scene;
        }
        eprintln!("{name}:");
        let rows = evaluate(scene, environments, &methods, &settings)?;
        print_rows(&rows);
        table.add(name, scene.info().vertex_count, &rows);
    }
    let path = out.join("scene.md");
    crate::io::output::write_atomically(&path, table.markdown(list).as_bytes())?;
    eprintln!("table: {}", path.display());
    Ok(())
}

/// The blobs `nbf export --scene-list` wrote: one per part, or one for the scene.
enum SceneBlobs {
    PerPart(PathBuf),
    Shared { bytes: Vec<u8>, manifest: SceneBlobManifest, file: PathBuf },
}

impl SceneBlobs {
    fn open(dir: &Path, names: &[&str]) -> anyhow::Result<Self> {
        if !dir.join(SceneBlobManifest::FILE).exists() {
            for name in names {
                let path = dir.join(format!("{name}.nbf"));
                anyhow::ensure!(
                    path.is_file(),
                    "{} is missing: --blobs has neither it nor {}",
                    path.display(),
                    SceneBlobManifest::FILE
                );
            }
            return Ok(Self::PerPart(dir.to_path_buf()));
        }
        let manifest = SceneBlobManifest::load(dir)?;
        let file = dir.join(&manifest.blob);
        Ok(Self::Shared { bytes: read_blob(&file)?.0, manifest, file })
    }

    fn method(&self, name: &str) -> anyhow::Result<Box<dyn Method>> {
        Ok(match self {
            Self::PerPart(dir) => {
                let file = dir.join(format!("{name}.nbf"));
                Box::new(BlobMethod::from_file("nbf", read_blob(&file)?.0, &file))
            }
            Self::Shared { bytes, manifest, file } => Box::new(BlobMethod {
                first_vertex: Some(manifest.part(name)?.first_vertex),
                ..BlobMethod::from_file("nbf", bytes.clone(), file)
            }),
        })
    }
}

/// A method's means over the maps on one part: (8-bit RMSE, relative RMSE).
type PartMeans = Option<(f64, f64)>;

/// Every part's mean over the maps, by method.
#[derive(Default)]
struct SceneTable {
    parts: Vec<(String, u32)>,
    /// Method label, then its means on every part. Each part has its own methods,
    /// fitted on it: a label names the same method across parts.
    methods: Vec<(String, Vec<PartMeans>)>,
}

impl SceneTable {
    fn add(&mut self, part: &str, vertices: u32, rows: &[Row]) {
        let k = self.parts.len();
        self.parts.push((part.into(), vertices));
        for row in rows {
            if !self.methods.iter().any(|(m, _)| *m == row.method) {
                self.methods.push((row.method.clone(), Vec::new()));
            }
        }
        for (method, means) in &mut self.methods {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.method == *method).collect();
            means.resize(k, None);
            means.push((!mine.is_empty()).then(|| {
                let n = mine.len() as f64;
                (mine.iter().map(|r| r.rmse).sum::<f64>() / n, mine.iter().map(|r| r.relative_rmse).sum::<f64>() / n)
            }));
        }
    }

    fn markdown(&self, list: &SceneList) -> String {
        let mut s = format!(
            "# {}\n\nEvery part's mean over the maps: 8-bit RMSE / relative RMSE of per-vertex radiance; \"scene\": their means weighted by vertices. Per map: NAME/results.md.\n\n| method |",
            list.path.display()
        );
        for (name, vertices) in &self.parts {
            s += &format!(" {name} ({vertices} vertices) |");
        }
        s += " scene |\n|---|";
        s += &"---|".repeat(self.parts.len() + 1);
        s += "\n";
        for (method, means) in &self.methods {
            s += &format!("| {method} |");
            let (mut weight, mut rmse, mut relative) = (0.0, 0.0, 0.0);
            for (k, (_, vertices)) in self.parts.iter().enumerate() {
                match means.get(k).copied().flatten() {
                    Some((a, b)) => {
                        s += &format!(" {a:.2} / {b:.4} |");
                        let w = f64::from(*vertices);
                        (weight, rmse, relative) = (weight + w, rmse + w * a, relative + w * b);
                    }
                    None => s += " |",
                }
            }
            s += &format!(" {:.2} / {:.4} |\n", rmse / weight.max(1.0), relative / weight.max(1.0));
        }
        s
    }
}

/// `nbf eval`'s sun term (issue 49).
#[derive(clap::Args)]
struct SunTermArgs {
    /// The sun term (issue 49) with each of these visibilities (a code of 16 bytes per
    /// vertex fitted here on the scene's bake, or the bake's own): beside every blob,
    /// the row "BLOB + sun term", which shades each map's sun (`nbf_runtime::sun`'s
    /// rule) by the visibility and the rest by the blob; and "the truth + sun term",
    /// the rest exact, what the visibility alone costs.
    #[arg(long, value_delimiter = ',', value_enum)]
    sun_term: Vec<SunVisibilityArg>,
    /// With --sun-term: each edge of the visibility code a ramp this many texel
    /// widths wide.
    #[arg(long, default_value_t = 1.0, requires = "sun_term")]
    sun_softness: f32,
}

/// `--sun-term`'s visibility: a layout of `eval::visibility`, or the bake's own.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SunVisibilityArg {
    /// 16 azimuths, a horizon each, in the world's frame.
    WorldHorizon,
    /// 8 azimuths, an occluded band of elevations each, in the world's frame.
    WorldBands,
    /// 16 horizons in the vertex normal's frame.
    NormalHorizon,
    /// 8 bands in the vertex normal's frame.
    NormalBands,
    /// The bake's texel at the sun: what a perfect code would give (a reference).
    Exact,
}

impl SunVisibilityArg {
    /// Its layout, none for the bake's own.
    fn layout(self) -> Option<VisibilityLayout> {
        let (profile, frame) = match self {
            Self::WorldHorizon => (Profile::Horizon, ProfileFrame::World),
            Self::WorldBands => (Profile::Bands, ProfileFrame::World),
            Self::NormalHorizon => (Profile::Horizon, ProfileFrame::Normal),
            Self::NormalBands => (Profile::Bands, ProfileFrame::Normal),
            Self::Exact => return None,
        };
        Some(VisibilityLayout { profile, frame })
    }
}

fn parse_sh_order(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=32).contains(&n) => Ok(n),
        _ => Err("an SH order is a whole number from 1 to 32".into()),
    }
}

fn parse_wavelet_bytes(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(b) if (crate::eval::wavelet::MIN_BYTES..=65536).contains(&b) => Ok(b),
        _ => Err(format!(
            "wavelet bytes per vertex are a whole number from {} to 65536",
            crate::eval::wavelet::MIN_BYTES
        )),
    }
}

fn parse_cpca(s: &str) -> Result<(usize, usize), String> {
    let (c, k) = s.split_once('x').ok_or("expected CLUSTERSxK, e.g. 16x63")?;
    let (c, k) = (c.parse::<usize>().map_err(|e| e.to_string())?, k.parse::<usize>().map_err(|e| e.to_string())?);
    if (1..=256).contains(&c) && k >= 1 {
        Ok((c, k))
    } else {
        Err(format!("{c} clusters of k = {k}: clusters must be 1..=256, k >= 1"))
    }
}
