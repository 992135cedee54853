//! `nbf demo`: the whole pipeline on data built into the binary (`trainer/demo/`):
//! bake a small dragon on a floor (at N = 128, and at 32 for "the truth at N = 32"),
//! prepare four training environment maps, fit nbf's recipe (a clustered
//! light-weighted basis, coded latents), export its blob, and compare it with SH, PCA
//! and the truth at 32 under a sunset it never saw, then under a sun that rises (a
//! time-of-day strip of `nbf sky`'s skies).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use nbf_runtime::sky::{Sky, SkyParams};

use crate::config::CodedRecipe;
use crate::eval::Row;
use crate::eval::baselines::Baselines;
use crate::eval::blob::BlobMethod;
use crate::eval::environment::Environment;
use crate::eval::exact::OtherBake;
use crate::eval::render::{CameraSettings, Frame};
use crate::eval::{EvalSettings, budget, evaluate};
use crate::export::float_model::FloatModel;
use crate::export::{ExportSettings, export, write_gltf};
use crate::io::mesh::{self, UpAxis};
use crate::light::envs::{EnvSettings, prepare};
use crate::light::sky::{Sweep, write_sweep_set};
use crate::scene::bake::rays::bake_to_file;
use crate::scene::bake::{Bake, BakeSettings};
use crate::train::TrainConfig;
use crate::train::recipe::Recipe;
use crate::train::{Run, model_path};

const MESH: (&str, &[u8]) = ("dragon_vrip_res4.ply.gz", include_bytes!("../../demo/dragon_vrip_res4.ply.gz"));
const TRAIN_MAPS: [(&str, &[u8]); 4] = [
    ("pmndrs_apartment.exr", include_bytes!("../../demo/pmndrs_apartment.exr")),
    ("pmndrs_sky.exr", include_bytes!("../../demo/pmndrs_sky.exr")),
    ("pmndrs_studio.exr", include_bytes!("../../demo/pmndrs_studio.exr")),
    ("pmndrs_city.exr", include_bytes!("../../demo/pmndrs_city.exr")),
];
const TEST_MAP: (&str, &[u8]) = ("blender_sunset.exr", include_bytes!("../../demo/blender_sunset.exr"));
/// The demo's resolution unless `--res` says otherwise: a texel 1.6 degrees wide,
/// where a low sun's shadow has an edge (at N = 32 a texel is 6.4 degrees wide).
pub const DEFAULT_RESOLUTION: u32 = 128;
/// The resolution of the demo's "truth at N = 32" row.
const LOW_RESOLUTION: u32 = 32;
/// The demo's exposure (`nbf eval --highlight`): the brightest percent of the
/// reference a little under white, so that a sunlit floor stays grey and the dragon's
/// shadow reads.
const HIGHLIGHT: f32 = 0.6;

fn unpack(dir: &Path, (name, bytes): (&str, &[u8])) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    crate::io::output::write_atomically(&path, bytes)?;
    Ok(path)
}

/// The demo's training configuration: nbf's recipe (the defaults), 32 bytes per
/// vertex in 2 clusters, fitted on the demo dragon's own bake (a fine-tuned model, as
/// `nbf export` makes by default) in seconds, its light metric from `envs` (with the
/// skies of `training_skies`: the smallest worst ratio to PCA on held-out maps,
/// docs/research/timeofday/README.md).
pub fn config(bake: &Path, envs: &[PathBuf]) -> TrainConfig {
    let recipe = CodedRecipe { directions: 160, bits_per_vertex: 256, clusters: 2, ..CodedRecipe::default() };
    TrainConfig {
        transfer: vec![bake.to_path_buf()],
        envs: envs.to_vec(),
        recipe: Recipe::Coded(recipe),
        ..TrainConfig::default()
    }
}

/// Runs the demo into `out`; returns the table rows.
pub fn demo(out: &Path, n: u32) -> anyhow::Result<Vec<Row>> {
    let start = Instant::now();
    let data = out.join("data");
    std::fs::create_dir_all(&data).with_context(|| format!("cannot create {}", data.display()))?;
    let step = |k: u32, what: &str| eprintln!("[{k}/6 at {:.0} s] {what}", start.elapsed().as_secs_f64());

    step(1, &format!("baking the dragon (5,205 vertices) and its floor at N = {n}, {}", rays_of(&bake_settings(n))));
    let (bake_path, low_path) = bake_scene(&data, out, n)?;

    step(2, "resampling 4 training maps, 32 rotations each, and 256 skies with a sun (nbf sky)");
    let maps: Vec<PathBuf> = TRAIN_MAPS.iter().map(|&f| unpack(&data, f)).collect::<anyhow::Result<_>>()?;
    let envs_path = out.join("train.envs");
    prepare(
        &maps,
        &EnvSettings { resolution: n, rotations: 32, max_tilt_degrees: 5.0, seed: 1, sun_fraction: 0.0 },
        &envs_path,
    )?;
    let skies_path = out.join("skies.envs");
    write_sweep_set(&training_skies(), n, &skies_path)?;

    step(3, "fitting nbf's recipe: 2 clusters, each a light-weighted basis coded in 32 bytes per vertex");
    let run_dir = out.join("run");
    let model = Run::new(config(&bake_path, &[envs_path, skies_path]), &run_dir)?.train(None)?;

    step(4, "exporting the blob");
    let float = FloatModel::new(&model)?;
    let bake = Bake::open(&bake_path)?;
    let test_path = unpack(&data, TEST_MAP)?;
    let test = Environment::load(&test_path, n)?;
    let blob_path = out.join("dragon.nbf");
    // Fitted to this one object: at most 1 MiB shared, like every method of the table.
    let settings = ExportSettings { shared_budget: Some(budget::FITTED_TO_OBJECT), ..ExportSettings::default() };
    let report = export(&float, &bake, &settings, &test.texels, &blob_path)?;
    eprintln!(
        "  {} bytes, {} vertices; quantization adds {:.2e} relative RMSE",
        report.bytes, report.vertices, report.quantization_relative_rmse
    );
    // The scene for an engine (examples/engine): the mesh, its latents, the blob.
    let glb_path = out.join("dragon.glb");
    write_gltf(&bake, &std::fs::read(&blob_path)?, &glb_path)?;

    step(5, "rendering under blender_sunset (never trained on): reference, methods, errors x5");
    let mut methods = sunset_baselines().methods(&bake)?;
    methods.push(Box::new(BlobMethod::from_file("nbf", std::fs::read(&blob_path)?, &blob_path)));
    if let Some(low) = &low_path {
        methods.push(low_bake(low, vec![Environment::load(&test_path, LOW_RESOLUTION)?])?);
    }
    let eval_dir = out.join("eval");
    let settings = EvalSettings {
        camera: CameraSettings { frame: Frame::Shadow, ..CameraSettings::default() },
        albedo: [0.8; 3],
        highlight: HIGHLIGHT,
        out: eval_dir.clone(),
        pictures: true,
        folder_per_environment: true,
    };
    let rows = evaluate(&bake, &[test], &methods, &settings)?;
    println!("\n{}", std::fs::read_to_string(eval_dir.join("results.md"))?);

    let beside = if low_path.is_some() { "nbf, PCA and the truth at N = 32" } else { "nbf and PCA" };
    step(6, &format!("time of day: the dragon under a rising sun (nbf sky), {beside} beside the reference"));
    let strip = time_of_day_strip(&bake, std::fs::read(&blob_path)?, low_path.as_deref(), &out.join("time_of_day"))?;
    println!("done in {:.0} s.", start.elapsed().as_secs_f64());
    println!(
        "images: {}/blender_sunset/ (reference.png, <method>.png, <method>_error_x5.png, sheet.png)",
        eval_dir.display()
    );
    println!("time of day: {} (one column per sun elevation)", strip.display());
    println!(
        "blob: {}   model: {}   glTF: {}",
        blob_path.display(),
        model_path(&run_dir).display(),
        glb_path.display()
    );
    Ok(rows)
}

/// At the blob's 32 bytes per vertex, PCA with 32 int8 coefficients, also within the
/// budget; PCA with 32 f32 ones (4x the bytes) and SH order 8 (8x) for scale. All
/// fitted on the scene.
fn sunset_baselines() -> Baselines {
    Baselines {
        sh_orders: vec![4, 8],
        pca_k: vec![32],
        pca_int8_k: vec![32],
        within_budget: true,
        ..Baselines::default()
    }
}

/// Bakes the demo's scene at side `n` into `out/dragon.bake`, and above N = 32 also
/// at 32 (what a perfect code at N = 32 would reach): the two paths.
fn bake_scene(data: &Path, out: &Path, n: u32) -> anyhow::Result<(PathBuf, Option<PathBuf>)> {
    let mesh_path = unpack(data, MESH)?;
    let (mut m, _) = mesh::load(&mesh_path, UpAxis::Y)?;
    let floor = m.add_floor(3.0, 64);
    let bake_path = out.join("dragon.bake");
    bake_to_file(&m, Some(floor), MESH.0, &bake_settings(n), None, &bake_path)?;
    let low_path = (n > LOW_RESOLUTION).then(|| out.join(format!("dragon_{LOW_RESOLUTION}.bake")));
    if let Some(low) = &low_path {
        let settings = bake_settings(LOW_RESOLUTION);
        eprintln!("  and at N = {LOW_RESOLUTION}, {}, for the row \"{}\"", rays_of(&settings), low_label());
        bake_to_file(&m, Some(floor), MESH.0, &settings, None, low)?;
    }
    Ok((bake_path, low_path))
}

/// The skies the demo's light metric learns besides its 4 maps, which hold no low
/// sun: a game's time of day lights with such skies all day. 8 sun elevations, 16
/// azimuths, 2 turbidities, none of them the strip's or the reference sweep's
/// (chosen on held-out skies and maps: docs/research/timeofday/demo.sh).
fn training_skies() -> Sweep {
    Sweep {
        elevations: vec![1.0, 2.5, 5.0, 8.0, 13.0, 20.0, 35.0, 60.0],
        azimuths: (0..16).map(|k| (k as f32 + 0.5) * 22.5).collect(),
        turbidities: vec![2.5, 4.0],
        ground_albedo: SkyParams::default().ground_albedo,
    }
}

/// Sun elevations of the demo's time-of-day strip, degrees.
const SUN_ELEVATIONS: [f32; 4] = [3.0, 10.0, 25.0, 60.0];

/// The scene under [`SUN_ELEVATIONS`] skies (sun at azimuth 120, turbidity 3),
/// evaluated like the sunset (nbf against PCA-32 int8) with the dragon framed into
/// `dir`, and the contact sheets side by side in `dir` with `.png` added (the
/// strip). Returns the strip's path.
fn time_of_day_strip(bake: &Bake, blob: Vec<u8>, low: Option<&Path>, dir: &Path) -> anyhow::Result<PathBuf> {
    let n = bake.info().settings.resolution;
    let skies_at = |n: u32| SUN_ELEVATIONS.iter().map(|&e| sky(e, n)).collect::<anyhow::Result<Vec<_>>>();
    let envs = skies_at(n)?;
    let settings = EvalSettings {
        camera: CameraSettings { frame: Frame::Shadow, width: 256, height: 256, ..CameraSettings::default() },
        albedo: [0.8; 3],
        highlight: HIGHLIGHT,
        out: dir.to_path_buf(),
        pictures: false,
        folder_per_environment: true,
    };
    // PCA with 32 int8 coefficients: the blob's bytes.
    let baselines = Baselines { sh_orders: vec![], pca_k: vec![], pca_int8_k: vec![32], ..Baselines::default() };
    let mut methods = baselines.methods(bake)?;
    methods.push(Box::new(BlobMethod::new("nbf", blob)));
    if let Some(low) = low {
        methods.push(low_bake(low, skies_at(LOW_RESOLUTION)?)?);
    }
    evaluate(bake, &envs, &methods, &settings)?;
    let sheets = envs
        .iter()
        .map(|env| {
            let path = dir.join(&env.name).join("sheet.png");
            image::open(&path).with_context(|| format!("cannot read {}", path.display())).map(|i| i.into_rgb8())
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (w, h) = (sheets.iter().map(|s| s.width()).sum::<u32>(), sheets.iter().map(|s| s.height()).max().unwrap_or(1));
    let mut strip = image::RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
    let mut x = 0;
    for sheet in &sheets {
        image::imageops::replace(&mut strip, sheet, i64::from(x), 0);
        x += sheet.width();
    }
    let path = dir.with_extension("png");
    let mut png = Vec::new();
    strip
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .with_context(|| format!("cannot encode {}", path.display()))?;
    crate::io::output::write_atomically(&path, &png)?;
    Ok(path)
}

/// The sky of the strip with the sun at `elevation_degrees`, at side `n`.
fn sky(elevation_degrees: f32, n: u32) -> anyhow::Result<Environment> {
    let params = SkyParams { elevation_degrees, azimuth_degrees: 120.0, ..SkyParams::default() };
    let sky = Sky::new(params).map_err(|e| anyhow::anyhow!("sky at {elevation_degrees} degrees: {e}"))?;
    let mut texels = vec![[0.0f32; 3]; (n * n) as usize];
    sky.octahedral_into(n, crate::light::sky::OCTAHEDRAL_SAMPLES, &mut texels)
        .map_err(|e| anyhow::anyhow!("sky at {elevation_degrees} degrees: {e}"))?;
    Ok(Environment::from_texels(format!("sun_{elevation_degrees}_degrees"), texels, n))
}

/// How the demo bakes at side `n`: at N = 32 two jittered rays per texel; above,
/// one ray per texel and more on shadow edges and the horizon, where one ray cannot
/// say how much of a texel is lit (docs/results/data-path-128.md, "The truth at 128").
fn bake_settings(n: u32) -> BakeSettings {
    match n {
        ..=LOW_RESOLUTION => BakeSettings { resolution: n, rays_per_texel: 2, ..BakeSettings::default() },
        _ => BakeSettings { resolution: n, rays_per_texel: 1, edge_rays: EDGE_RAYS, ..BakeSettings::default() },
    }
}

/// Rays added to each edge texel of the demo's bake above N = 32.
const EDGE_RAYS: u32 = 8;

fn rays_of(settings: &BakeSettings) -> String {
    match settings.edge_rays {
        0 => format!("{} rays per texel", settings.rays_per_texel),
        e => format!("{} ray per texel, {e} more on edges", settings.rays_per_texel),
    }
}

fn low_label() -> String {
    format!("the truth at N = {LOW_RESOLUTION}")
}

/// The scene's bake at N = 32 as a row, integrated exactly under `environments`
/// (the maps at its own resolution).
fn low_bake(path: &Path, environments: Vec<Environment>) -> anyhow::Result<Box<dyn crate::eval::method::Method>> {
    Ok(Box::new(OtherBake { name: low_label(), bake: Box::new(Bake::open(path)?), environments }))
}

#[derive(clap::Args)]
pub(super) struct Args {
    /// Output folder.
    #[arg(long, default_value = "nbf-demo")]
    out: PathBuf,
    /// Octahedral map side N of the bake, the maps and the model: 128 sees a low
    /// sun's shadow edge; 32 is the earlier demo's resolution, four times faster.
    #[arg(long = "res", default_value_t = DEFAULT_RESOLUTION, value_parser = clap::value_parser!(u32).range(8..=128))]
    resolution: u32,
}

pub(super) fn run(Args { out, resolution }: Args) -> anyhow::Result<()> {
    demo(&out, resolution)?;
    Ok(())
}
