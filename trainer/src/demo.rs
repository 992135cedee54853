//! `nbf demo`: the whole pipeline on data built into the binary (`trainer/demo/`):
//! bake a small dragon on a floor, prepare four training environment maps, fit nbf's
//! recipe (a clustered light-weighted basis, coded latents), export its blob, and
//! compare it with SH and PCA under a sunset it never saw.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;

use crate::bake::{Bake, BakeSettings, bake_to_file};
use crate::envmap::{EnvSettings, prepare};
use crate::eval::{Baselines, Environment, EvalSettings, Method, Row, evaluate};
use crate::export::{ExportSettings, export, write_gltf};
use crate::float_model::FloatModel;
use crate::mesh::{self, UpAxis};
use crate::render::CameraSettings;
use crate::train::config::{Mode, TrainConfig};
use crate::train::{Run, model_path};

const MESH: (&str, &[u8]) = ("dragon_vrip_res4.ply.gz", include_bytes!("../demo/dragon_vrip_res4.ply.gz"));
const TRAIN_MAPS: [(&str, &[u8]); 4] = [
    ("pmndrs_apartment.exr", include_bytes!("../demo/pmndrs_apartment.exr")),
    ("pmndrs_sky.exr", include_bytes!("../demo/pmndrs_sky.exr")),
    ("pmndrs_studio.exr", include_bytes!("../demo/pmndrs_studio.exr")),
    ("pmndrs_city.exr", include_bytes!("../demo/pmndrs_city.exr")),
];
const TEST_MAP: (&str, &[u8]) = ("blender_sunset.exr", include_bytes!("../demo/blender_sunset.exr"));
const N: u32 = 32;

fn unpack(dir: &Path, (name, bytes): (&str, &[u8])) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    crate::output::write_atomically(&path, bytes)?;
    Ok(path)
}

/// The demo's training configuration: nbf's recipe (the defaults), 32 bytes per
/// vertex in 2 clusters, fitted on the demo dragon's own bake (a fine-tuned model, as
/// `nbf export` makes by default) in seconds.
pub fn config(bake: &Path, envs: &Path) -> TrainConfig {
    let mut c = TrainConfig { mode: Mode::Separate, latent_dim: 160, ..TrainConfig::default() };
    c.transfer = vec![bake.to_path_buf()];
    c.envs = vec![envs.to_path_buf()];
    c.codes.bits_per_vertex = 256;
    c.codes.clusters = 2;
    c
}

/// Runs the demo into `out`; returns the table rows.
pub fn run(out: &Path) -> anyhow::Result<Vec<Row>> {
    let start = Instant::now();
    let data = out.join("data");
    std::fs::create_dir_all(&data).with_context(|| format!("cannot create {}", data.display()))?;
    let step = |k: u32, what: &str| eprintln!("[{k}/5 at {:.0} s] {what}", start.elapsed().as_secs_f64());

    step(1, "baking the dragon (5,205 vertices) and its floor at N = 32, 2 rays per texel");
    let mesh_path = unpack(&data, MESH)?;
    let (mut m, _) = mesh::load(&mesh_path, UpAxis::Y)?;
    let floor = m.add_floor(3.0, 64);
    let bake_path = out.join("dragon.bake");
    let settings = BakeSettings { resolution: N, rays_per_texel: 2, ..BakeSettings::default() };
    bake_to_file(&m, Some(floor), MESH.0, &settings, None, &bake_path)?;

    step(2, "resampling 4 training maps, 32 rotations each");
    let maps: Vec<PathBuf> = TRAIN_MAPS.iter().map(|&f| unpack(&data, f)).collect::<anyhow::Result<_>>()?;
    let envs_path = out.join("train.envs");
    prepare(
        &maps,
        &EnvSettings { resolution: N, rotations: 32, max_tilt_degrees: 5.0, seed: 1, sun_fraction: 0.0 },
        &envs_path,
    )?;

    step(3, "fitting nbf's recipe: 2 clusters, each a light-weighted basis coded in 32 bytes per vertex");
    let run_dir = out.join("run");
    let model = Run::new(config(&bake_path, &envs_path), &run_dir)?.train(None)?;

    step(4, "exporting the blob");
    let float = FloatModel::new(&model)?;
    let bake = Bake::open(&bake_path)?;
    let test_path = unpack(&data, TEST_MAP)?;
    let test = Environment::load(&test_path, N)?;
    let blob_path = out.join("dragon.nbf");
    let report = export(&float, &bake, &ExportSettings::default(), &test.texels, &blob_path)?;
    eprintln!(
        "  {} bytes, {} vertices; quantization adds {:.2e} relative RMSE",
        report.bytes, report.vertices, report.quantization_relative_rmse
    );
    // The scene for an engine (examples/engine): the mesh, its latents, the blob.
    let glb_path = out.join("dragon.glb");
    write_gltf(&bake, &std::fs::read(&blob_path)?, &glb_path)?;

    step(5, "rendering under blender_sunset (never trained on): reference, methods, errors x5");
    // At the blob's 32 bytes per vertex: PCA with 32 int8 coefficients; PCA with 32
    // f32 ones (4x the bytes) and SH order 8 (8x) for scale. All fitted on the scene.
    let baselines = Baselines { sh_orders: vec![4, 8], pca_k: vec![32], pca_int8_k: vec![32], ..Baselines::default() };
    let mut methods = baselines.methods(&bake)?;
    methods.push(Method::Blob { name: "nbf".into(), bytes: std::fs::read(&blob_path)? });
    let eval_dir = out.join("eval");
    let settings = EvalSettings {
        camera: CameraSettings::default(),
        albedo: [0.8; 3],
        out: eval_dir.clone(),
        pictures: true,
        folder_per_environment: true,
    };
    let rows = evaluate(&bake, &[test], &methods, &settings)?;
    println!("\n{}", std::fs::read_to_string(eval_dir.join("results.md"))?);
    println!("done in {:.0} s.", start.elapsed().as_secs_f64());
    println!(
        "images: {}/blender_sunset/ (reference.png, <method>.png, <method>_error_x5.png, sheet.png)",
        eval_dir.display()
    );
    println!(
        "blob: {}   model: {}   glTF: {}",
        blob_path.display(),
        model_path(&run_dir).display(),
        glb_path.display()
    );
    Ok(rows)
}
