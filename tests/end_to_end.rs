//! End to end, on a scene small enough to train in seconds: bake, prepare
//! environments from real .hdr files, train (both modes), export, and hold the
//! runtime's `shade` on the blob to the trainer's f32 model within the tolerance the
//! runtime states for its quantized path (runtime/README.md: int8 latents and f16 or
//! f32 weights stay within 2% of the scene's peak radiance, 1% relative RMSE).
//! Also: a run interrupted and resumed equals an uninterrupted one, bit for bit; a
//! run with nothing held out for validation resumes and exports.

use std::path::{Path, PathBuf};

use glam::Vec3;
use nbf_format::Dtype;
use nbf_runtime::Model;
use nbf_trainer::config::{
    AutoencoderTraining, CodedRecipe, DpiConfig, DpiTraining, LightInputName, LinearRecipe, MlpConfig, Mode,
    NetworksRecipe, NeuralRecipe, Stage,
};
use nbf_trainer::export::float_model::FloatModel;
use nbf_trainer::export::{
    ExportSettings, FineTune, LightSide, build_blob, fine_tune, scene_latents, shade_all, write_gltf,
};
use nbf_trainer::fit::coded::decode;
use nbf_trainer::io::mesh::{Mesh, UpAxis, area_weighted_normals};
use nbf_trainer::light::envs::{EnvSet, EnvSettings, prepare};
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::scene::bake::{Bake, BakeSettings};
use nbf_trainer::train::TrainConfig;
use nbf_trainer::train::checkpoint::Checkpoint;
use nbf_trainer::train::recipe::Recipe;
use nbf_trainer::train::{NetId, Run, checkpoint_path};

#[path = "gpu_check.rs"]
mod gpu_check;

const N: u32 = 8;

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("e2e-{name}"))
}

/// A UV sphere resting on a floor: it shadows the floor and itself.
fn sphere_on_floor() -> (Mesh, u32) {
    let (rings, segments) = (8u32, 12u32);
    let mut positions = vec![Vec3::new(0.0, 1.0, 0.0)];
    for r in 1..rings {
        let theta = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..segments {
            let phi = std::f32::consts::TAU * s as f32 / segments as f32;
            positions
                .push(Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin()) * 0.5 + Vec3::Y * 0.5);
        }
    }
    positions[0] = Vec3::new(0.0, 1.0, 0.0);
    positions.push(Vec3::ZERO);
    let bottom = positions.len() as u32 - 1;
    let ring = |r: u32, s: u32| 1 + (r - 1) * segments + s % segments;
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, ring(1, s + 1), ring(1, s)]);
        triangles.push([bottom, ring(rings - 1, s), ring(rings - 1, s + 1)]);
        for r in 1..rings - 1 {
            triangles.push([ring(r, s), ring(r, s + 1), ring(r + 1, s)]);
            triangles.push([ring(r, s + 1), ring(r + 1, s + 1), ring(r + 1, s)]);
        }
    }
    let normals = area_weighted_normals(&positions, &triangles);
    let mut mesh = Mesh { positions, normals, triangles };
    let floor = mesh.add_floor(3.0, 8);
    (mesh, floor)
}

/// Radiance .hdr files: a sky gradient with a sun at a different place in each.
fn write_maps(dir: &Path) -> Vec<PathBuf> {
    (0..3)
        .map(|k| {
            let (w, h) = (64u32, 32u32);
            let sun = (10 + 17 * k, 6 + 3 * k);
            let pixels: Vec<image::Rgb<f32>> = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let sky = 0.2 + 0.8 * (1.0 - y as f32 / h as f32);
                    let near = x.abs_diff(sun.0) <= 1 && y.abs_diff(sun.1) <= 1;
                    let s = if near { 40.0 } else { 0.0 };
                    image::Rgb([sky * 0.6 + s, sky * 0.8 + s, sky + s * 0.9])
                })
                .collect();
            let path = dir.join(format!("map{k}.hdr"));
            let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
            image::codecs::hdr::HdrEncoder::new(file).encode(&pixels, w as usize, h as usize).unwrap();
            path
        })
        .collect()
}

struct Data {
    bake: PathBuf,
    envs: PathBuf,
}

fn data(dir: &Path) -> Data {
    let (mesh, floor) = sphere_on_floor();
    let bake = dir.join("scene.bake");
    let settings = BakeSettings { resolution: N, rays_per_texel: 2, ..BakeSettings::default() };
    bake_to_file(&mesh, Some(floor), "sphere on floor", &settings, None, &bake).unwrap();
    let envs = dir.join("train.envs");
    let maps = write_maps(dir);
    prepare(
        &maps,
        &EnvSettings { resolution: N, rotations: 4, max_tilt_degrees: 5.0, seed: 3, sun_fraction: 0.0 },
        &envs,
    )
    .unwrap();
    Data { bake, envs }
}

/// The paper's networks in small: MLP autoencoders trained by Adam, an MLP DPI.
fn config(d: &Data, mode: Mode) -> TrainConfig {
    let recipe = NetworksRecipe {
        mode,
        latent_dim: 8,
        light_input: LightInputName::Log1p,
        sun_probability: None,
        encoder: MlpConfig { hidden: vec![32], ..MlpConfig::default() },
        encoder_training: AutoencoderTraining {
            epochs: 3,
            batch_size: 32,
            env_batch_size: 8,
            env_passes_per_epoch: 4,
            ..AutoencoderTraining::default()
        },
        dpi: DpiConfig { hidden: vec![32, 32], dot_product: false, ..DpiConfig::default() },
        dpi_training: small_dpi_training(),
    };
    TrainConfig { recipe: Recipe::Networks(recipe), ..data_config(d) }
}

fn small_dpi_training() -> DpiTraining {
    DpiTraining {
        epochs: 3,
        steps_per_epoch: 40,
        vertices_per_step: 32,
        channels_per_step: 8,
        ..DpiTraining::default()
    }
}

/// Seed 9 and a tenth held out, on the test's data; nbf's recipe by default.
fn data_config(d: &Data) -> TrainConfig {
    TrainConfig {
        seed: 9,
        transfer: vec![d.bake.clone()],
        envs: vec![d.envs.clone()],
        val_fraction: 0.1,
        ..TrainConfig::default()
    }
}

/// `configs/linear.toml` in small: linear encoders solved in closed form and the
/// dot-product head with an MLP's correction.
fn principal_config(d: &Data, mode: Mode, latent_dim: usize) -> TrainConfig {
    let recipe = LinearRecipe {
        mode,
        latent_dim,
        sun_probability: Some(0.5),
        dpi: MlpConfig { hidden: vec![32, 32], ..MlpConfig::default() },
        dpi_training: small_dpi_training(),
    };
    TrainConfig { recipe: Recipe::Linear(recipe), ..data_config(d) }
}

/// The runtime on the blob against the f32 model, with its float latents (for coded
/// latents: with what their codes stand for, decoded by the trainer).
fn assert_parity(model: &Checkpoint, bake: &Bake, env: &[[f32; 3]], weights: Dtype) {
    let float = FloatModel::new(model).unwrap();
    let latents = scene_latents(&float, bake).unwrap();
    let settings = ExportSettings { weights, include_transfer_encoder: true, ..ExportSettings::default() };
    let blob = build_blob(&float, bake, &latents, &settings, "parity test").unwrap();
    let runtime = Model::parse(&blob).unwrap();
    assert_eq!(runtime.vertex_count(), bake.info().vertex_count);
    let latents = match model.codes() {
        Some(code) => {
            let coded = code.codes_of_latents(&latents, N).unwrap();
            let (widths, levels) = code.tables(N);
            decode(&coded, code.block(), &widths, &levels, code.clusters.len())
        }
        None => latents,
    };
    let expected = float.radiance(env, &latents, [0.8; 3]).unwrap();
    let actual = shade_all(&runtime, env, [0.8; 3]).unwrap();
    let peak = expected.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(peak > 0.0, "the trained model shades everything black");
    let (mut err, mut norm, mut worst) = (0.0f64, 0.0f64, 0.0f32);
    for (e, a) in expected.iter().zip(&actual) {
        for c in 0..3 {
            worst = worst.max((e[c] - a[c]).abs());
            err += f64::from(e[c] - a[c]).powi(2);
            norm += f64::from(e[c]).powi(2);
        }
    }
    let relative = (err / norm).sqrt();
    eprintln!(
        "{:?} {weights:?}: worst {:.2e} of peak, relative RMSE {relative:.2e}",
        model.config.recipe.mode(),
        worst / peak
    );
    assert!(worst <= 0.02 * peak, "{weights:?}: runtime differs by {worst} (peak {peak})");
    assert!(relative <= 0.01, "{weights:?}: relative RMSE {relative}");
}

#[test]
fn trained_models_export_to_blobs_the_runtime_shades_like_the_trainer() {
    let dir = scratch("parity");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(5).unwrap();
    for mode in [Mode::Separate, Mode::Shared] {
        let model = Run::new(config(&d, mode), &dir.join(format!("{mode:?}"))).unwrap().train(None).unwrap();
        assert_eq!(model.progress.stage, Stage::Finished);
        assert_eq!(model.history.len(), 6, "3 + 3 epochs reported");
        let first = &model.history[0];
        let last = model.history.iter().rfind(|r| r.stage == Stage::Representation).unwrap();
        assert!(last.train_loss < first.train_loss, "stage 1 does not learn: {first:?} -> {last:?}");
        for weights in [Dtype::F32, Dtype::F16] {
            assert_parity(&model, &bake, &env, weights);
        }
    }
}

#[test]
fn principal_encoders_and_the_dot_product_head_are_exact_in_a_full_basis_and_export() {
    let dir = scratch("principal");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(5).unwrap();
    for mode in [Mode::Separate, Mode::Shared] {
        // D = N^2: the basis holds every image, so before any DPI step y = z_L . z_T,
        // exactly (up to f32), on held-out vertices under held-out maps.
        let mut c = principal_config(&d, mode, (N * N) as usize);
        let Recipe::Linear(recipe) = &mut c.recipe else { unreachable!() };
        (recipe.dpi_training.epochs, recipe.dpi_training.steps_per_epoch) = (1, 0);
        let model = Run::new(c, &dir.join(format!("{mode:?}-full"))).unwrap().train(None).unwrap();
        let solved = &model.history[0];
        assert!(solved.train_loss < 1e-9 && solved.val_loss < 1e-9, "a full basis reconstructs: {solved:?}");
        let report = model.history.last().unwrap();
        assert!(report.val_secondary < 1e-4, "{mode:?}: y relative error {}", report.val_secondary);
        // D = 8 of 64, trained: it exports, and the runtime shades like the trainer.
        let model =
            Run::new(principal_config(&d, mode, 8), &dir.join(format!("{mode:?}"))).unwrap().train(None).unwrap();
        assert!(model.history[0].val_loss > 0.0, "D = 8 cannot reconstruct everything");
        for weights in [Dtype::F32, Dtype::F16] {
            assert_parity(&model, &bake, &env, weights);
        }
    }
}

/// nbf's recipe in small: a clustered light-weighted basis coded in 16 bytes per
/// vertex. It exports to a 1.2 blob without DPI layers that the runtime shades like
/// the trainer decodes it; with every direction and 8 bits each it is near exact;
/// fine-tuning (`nbf export`'s default) refits it to the scene and exports too.
#[test]
fn the_coded_recipe_exports_shades_like_the_trainer_and_fine_tunes() {
    let dir = scratch("coded");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(5).unwrap();
    let coded = |directions: usize, clusters: u32, bits_per_vertex: u32| {
        let recipe = CodedRecipe { directions, clusters, bits_per_vertex, samples: 400, ..CodedRecipe::default() };
        TrainConfig { recipe: Recipe::Coded(recipe), ..data_config(&d) }
    };
    // Every direction of N^2 = 64 (63 and the mean) at up to 8 bits: uncoded, the basis
    // is complete and y exact on held-out vertices under held-out maps; coded, close.
    let full = Run::new(coded(63, 1, 64 * 8), &dir.join("full")).unwrap().train(None).unwrap();
    let report = &full.history[0];
    assert!(report.val_secondary < 1e-4, "a complete basis: held-out y error {}", report.val_secondary);
    assert!(report.val_loss < 0.05, "64 directions at 8 bits: held-out y error {}", report.val_loss);
    // 24 directions, 2 clusters, 16 bytes: worse, and it still exports.
    let model = Run::new(coded(24, 2, 128), &dir.join("small")).unwrap().train(None).unwrap();
    assert_eq!(model.progress.stage, Stage::Finished);
    assert!(!model.networks.contains_key(&NetId::Dpi), "the recipe has no DPI network");
    let small = &model.history[0];
    assert!(small.val_loss > report.val_loss, "16 bytes code as well as 64: {small:?} vs {report:?}");
    for weights in [Dtype::F32, Dtype::F16] {
        assert_parity(&model, &bake, &env, weights);
    }
    let float = FloatModel::new(&model).unwrap();
    let blob =
        build_blob(&float, &bake, &scene_latents(&float, &bake).unwrap(), &ExportSettings::default(), "t").unwrap();
    let runtime = Model::parse(&blob).unwrap();
    assert_eq!(runtime.head(), nbf_format::DpiHead::DotProduct);
    assert_eq!(blob[10], 2, "format 1.2");
    assert_budgets_hold(&float, &bake, &blob, &env);
    // Fine-tuned on the scene: one cluster of 16 directions, refitted.
    let tuned = fine_tune(&model, &bake, FineTune { clusters: 1, directions: 16, decoder_steps: None }).unwrap();
    assert_eq!(tuned.codes().unwrap().clusters.len(), 1);
    assert!(tuned.codes() != model.codes(), "fine-tuning changed nothing");
    assert_parity(&tuned, &bake, &env, Dtype::F16);
    // Saved and loaded, the coded basis is the same.
    let path = dir.join("tuned.ckpt");
    tuned.save(&path).unwrap();
    assert!(Checkpoint::load(&path).unwrap().codes() == tuned.codes(), "the coded basis changed on disk");
}

/// Held to a shared budget under its dense light projection, an export writes a
/// light side within it that shades close to the dense blob, closer the more it
/// keeps: factored into int8 images and their mix (two encoder layers, `auto`'s
/// choice where they lose little), or on a wavelet support (format 1.4).
/// A budget the rest of the model alone exceeds is an error that says so.
fn assert_budgets_hold(float: &FloatModel, bake: &Bake, dense: &[u8], env: &[[f32; 3]]) {
    use nbf_trainer::eval::blob::network_bytes;
    let latents = scene_latents(float, bake).unwrap();
    let dense_shared = network_bytes(&Model::parse(dense).unwrap());
    let reference = shade_all(&Model::parse(dense).unwrap(), env, [0.8; 3]).unwrap();
    let error_within = |budget: usize, light_side: LightSide| {
        let settings = ExportSettings { shared_budget: Some(budget), light_side, ..ExportSettings::default() };
        let blob = build_blob(float, bake, &latents, &settings, "budget").unwrap();
        let runtime = Model::parse(&blob).unwrap();
        let layers = runtime.blob().light_encoder().len();
        match light_side {
            LightSide::Support => {
                assert_eq!(blob[10], 4, "format 1.4");
                assert!(runtime.blob().light_support().is_some());
            }
            LightSide::Factored => assert!(runtime.blob().light_support().is_none() && layers == 2, "{layers} layers"),
            LightSide::Auto => {}
        }
        assert!(network_bytes(&runtime) <= budget, "{} shared bytes over {budget}", network_bytes(&runtime));
        let shaded = shade_all(&runtime, env, [0.8; 3]).unwrap();
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (r, s) in reference.iter().zip(&shaded) {
            for c in 0..3 {
                err += f64::from(r[c] - s[c]).powi(2);
                norm += f64::from(r[c]).powi(2);
            }
        }
        (err / norm).sqrt()
    };
    let mut errors = Vec::new();
    for side in [LightSide::Support, LightSide::Factored, LightSide::Auto] {
        let (roomy, tight) = (error_within(dense_shared - 1, side), error_within(dense_shared * 3 / 4, side));
        eprintln!(
            "{side:?} light side against the dense one: relative RMSE {roomy:.2e}, {tight:.2e} in 3/4 of the bytes"
        );
        assert!(roomy < 0.02, "{side:?}: nearly all of the projection kept: relative RMSE {roomy}");
        assert!(tight >= roomy, "{side:?}: fewer bytes shade closer: {tight} < {roomy}");
        errors.push([roomy, tight]);
    }
    // Auto writes one of the two blobs: the factored one where it loses little (all
    // but 0.26% of the projection here, roomy; 7.9% in 3/4 of the bytes).
    let [support, factored, auto] = errors[..] else { unreachable!() };
    assert_eq!(auto[0], factored[0], "the factored side loses little: auto factors");
    assert!(auto[1] == support[1] || auto[1] == factored[1]);
    let settings = ExportSettings { shared_budget: Some(1000), ..ExportSettings::default() };
    let err = build_blob(float, bake, &latents, &settings, "budget").unwrap_err();
    assert!(format!("{err:#}").contains("over the 1000-byte budget"), "{err:#}");
}

/// nbf's neural recipe in small (`configs/neural.toml`): a light-weighted basis, int8
/// latents and a nonlinear decoder whose feature layer is the blob's DPI network
/// (format 1.3, the feature head). Training improves on the linear model it starts
/// from; the runtime shades the blob like the trainer; fine-tuning refits it to the
/// scene; an interrupted run resumes to the same model.
#[test]
fn the_neural_recipe_learns_exports_as_a_feature_head_fine_tunes_and_resumes() {
    let dir = scratch("neural");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(5).unwrap();
    let recipe = NeuralRecipe {
        latent_dim: 8,
        directions: 32,
        features: 16,
        epochs: 8,
        fine_tune_steps: 40,
        batch_size: 64,
        ..NeuralRecipe::default()
    };
    let c = TrainConfig { recipe: Recipe::Neural(recipe.clone()), ..data_config(&d) };
    // Shared mode (Xu et al.): one basis for both kinds, the light through its encoder.
    let shared = TrainConfig { recipe: Recipe::Neural(NeuralRecipe { mode: Mode::Shared, ..recipe }), ..c.clone() };
    let shared = Run::new(shared, &dir.join("shared")).unwrap().train(None);
    let shared = shared.unwrap();
    assert_parity(&shared, &bake, &env, Dtype::F16);
    let model = Run::new(c.clone(), &dir.join("whole")).unwrap().train(None).unwrap();
    for m in [&model, &shared] {
        assert_eq!(m.progress.stage, Stage::Finished);
        assert_eq!(m.history.len(), 9, "the basis, then 8 decoder epochs");
        let linear = &m.history[0];
        let trained = m.history.last().unwrap();
        assert!(linear.val_loss > 0.0, "8 latents cannot hold everything");
        assert!(
            trained.train_loss < linear.train_loss && trained.val_secondary < 1.0,
            "{:?}: the decoder does not improve on the linear model: {linear:?} -> {trained:?}",
            m.config.recipe.mode()
        );
    }
    for weights in [Dtype::F32, Dtype::F16] {
        assert_parity(&model, &bake, &env, weights);
    }
    let float = FloatModel::new(&model).unwrap();
    assert_eq!(float.head(), nbf_format::DpiHead::FeatureHead(()));
    let blob =
        build_blob(&float, &bake, &scene_latents(&float, &bake).unwrap(), &ExportSettings::default(), "t").unwrap();
    assert_eq!(blob[10], 3, "format 1.3");
    let runtime = Model::parse(&blob).unwrap();
    assert!(runtime.head() == nbf_format::DpiHead::FeatureHead(()) && runtime.latent_dim() == 8);
    assert_eq!(runtime.blob().light_latent_dim(), 8 + 16 + 1);
    // Fine-tuned on the scene: its own basis and decoder.
    let tuned = fine_tune(&model, &bake, FineTune::default()).unwrap();
    assert!(
        tuned.neural() != model.neural() && tuned.networks[&NetId::Dpi] != model.networks[&NetId::Dpi],
        "fine-tuning changed nothing"
    );
    assert_parity(&tuned, &bake, &env, Dtype::F16);
    let path = dir.join("tuned.ckpt");
    tuned.save(&path).unwrap();
    let loaded = Checkpoint::load(&path).unwrap();
    assert!(loaded.neural() == tuned.neural() && loaded.networks == tuned.networks, "the model changed on disk");
    // Stopped inside stage 2 and resumed: the same model, bit for bit.
    let parts = dir.join("parts");
    let stopped = Run::new(c, &parts).unwrap().train(Some(4)).unwrap();
    assert_eq!((stopped.progress.stage, stopped.progress.epochs_done), (Stage::Dpi, 3));
    let resumed = Run::resume(&parts).unwrap().train(None).unwrap();
    assert_eq!(resumed.networks, model.networks, "resumed weights differ from the uninterrupted run");
    assert!(resumed.neural() == model.neural());
}

#[test]
fn an_interrupted_run_resumes_to_the_same_model() {
    let dir = scratch("resume");
    let d = data(&dir);
    // With lights made on the fly too: they come from the same per-epoch generator.
    let mut c = config(&d, Mode::Separate);
    let Recipe::Networks(recipe) = &mut c.recipe else { unreachable!() };
    recipe.sun_probability = Some(0.5);
    let whole = Run::new(c.clone(), &dir.join("whole")).unwrap().train(None).unwrap();
    // Stop after 2 epochs (inside stage 1), then after 2 more (inside stage 2).
    let parts = dir.join("parts");
    let stopped = Run::new(c, &parts).unwrap().train(Some(2)).unwrap();
    assert_eq!((stopped.progress.stage, stopped.progress.epochs_done), (Stage::Representation, 2));
    assert!(checkpoint_path(&parts).exists());
    let stopped = Run::resume(&parts).unwrap().train(Some(2)).unwrap();
    assert_eq!((stopped.progress.stage, stopped.progress.epochs_done), (Stage::Dpi, 1));
    let resumed = Run::resume(&parts).unwrap().train(None).unwrap();
    assert_eq!(resumed.networks, whole.networks, "resumed weights differ from the uninterrupted run");
    let losses = |c: &Checkpoint| c.history.iter().map(|r| (r.train_loss, r.val_loss)).collect::<Vec<_>>();
    assert_eq!(losses(&resumed), losses(&whole));
    // A corrupt checkpoint is refused with its name.
    let path = checkpoint_path(&parts);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&path, bytes).unwrap();
    let error = Run::resume(&parts).err().expect("a corrupt checkpoint must not resume").to_string();
    assert!(error.contains("checkpoint.ckpt"), "{error}");
}

/// With nothing held out the validation measures are missing (NaN, null on disk): the
/// run still resumes from its checkpoint and exports a blob that shades.
#[test]
fn a_run_with_nothing_held_out_resumes_and_exports() {
    let dir = scratch("no-validation");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(2).unwrap();
    for (name, config) in [("mlp", config(&d, Mode::Separate)), ("principal", principal_config(&d, Mode::Separate, 8))]
    {
        let c = TrainConfig { val_fraction: 0.0, ..config };
        let out = dir.join(name);
        Run::new(c, &out).unwrap().train(Some(1)).unwrap();
        let model = Run::resume(&out).unwrap().train(None).unwrap();
        assert_eq!(model.progress.stage, Stage::Finished, "{name}: training finishes");
        assert!(model.history.iter().all(|r| r.val_loss.is_nan()), "{name}: nothing was held out to validate on");
        let saved = Checkpoint::load(&checkpoint_path(&out)).unwrap();
        assert_eq!(saved.networks, model.networks, "{name}: the saved checkpoint is the model");
        let float = FloatModel::new(&saved).unwrap();
        let latents = scene_latents(&float, &bake).unwrap();
        let blob = build_blob(&float, &bake, &latents, &ExportSettings::default(), "no validation").unwrap();
        let radiance = shade_all(&Model::parse(&blob).unwrap(), &env, [0.8; 3]).unwrap();
        assert!(radiance.iter().flatten().all(|v| v.is_finite()), "{name}: the exported blob shades");
        assert!(radiance.iter().flatten().any(|&v| v > 0.0), "{name}: the exported blob shades something");
    }
}

/// The JSON and binary chunks of a `.glb`.
fn glb_chunks(glb: &[u8]) -> (serde_json::Value, &[u8]) {
    assert_eq!(&glb[..4], b"glTF");
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let json = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
    (json, &glb[20 + json_len + 8..])
}

/// The bytes of buffer view `view`.
fn view_bytes<'a>(json: &serde_json::Value, bin: &'a [u8], view: &serde_json::Value) -> &'a [u8] {
    let v = &json["bufferViews"][view.as_u64().unwrap() as usize];
    let offset = v["byteOffset"].as_u64().unwrap_or(0) as usize;
    &bin[offset..offset + v["byteLength"].as_u64().unwrap() as usize]
}

#[test]
fn exported_scenes_become_gltf_that_carries_the_latents() {
    let dir = scratch("gltf");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    for (name, model, prefix) in gltf_models(&d, &dir) {
        let path = dir.join(format!("{name}.glb"));
        let blob = export_gltf(&model, &bake, &path);
        // nbf's own loader reads the baked mesh back.
        let (mesh, report) = nbf_trainer::io::mesh::load(&path, UpAxis::Y).unwrap();
        let baked = bake.mesh().unwrap();
        assert_eq!((&mesh.positions, &mesh.triangles), (&baked.positions, &baked.triangles), "{name}");
        assert!(report.normals_from_file, "{name}: {report}");
        // The attributes hold the stored latents byte for byte; the blob is in the
        // binary chunk, named by extras.nbf.
        let glb = std::fs::read(&path).unwrap();
        let (json, bin) = glb_chunks(&glb);
        let parsed = nbf_format::Blob::parse(&blob).unwrap();
        let (row_len, stored): (usize, Vec<u8>) = match parsed.latents() {
            nbf_format::Latents::Matrix(m) => match m.data {
                nbf_format::MatrixData::I8(q) => (m.cols, q.values.iter().map(|&v| v as u8).collect()),
                _ => panic!("{name}: latents are int8"),
            },
            nbf_format::Latents::Coded { codes, .. } => (codes.record_len, codes.records.to_vec()),
        };
        let vertices = baked.positions.len();
        let groups = row_len.div_ceil(4);
        let words = attribute_words(&glb, prefix, vertices);
        assert_eq!(words.len(), vertices * groups, "{name}: {groups} attributes of {vertices} vertices");
        for v in 0..vertices {
            for k in 0..groups {
                let bytes = words[v * groups + k].to_le_bytes();
                for b in 0..4.min(row_len - 4 * k) {
                    assert_eq!(bytes[b], stored[v * row_len + 4 * k + b], "{name}: vertex {v}, byte {}", 4 * k + b);
                }
            }
        }
        assert_eq!(view_bytes(&json, bin, &json["extras"]["nbf"]["blob"]["bufferView"]), &blob[..], "{name}: the blob");
    }
}

/// The two small models whose scenes `exported_scenes_...` writes as glTF: int8
/// latents (a principal basis) and coded ones, with the attribute names of each.
fn gltf_models(d: &Data, dir: &Path) -> [(&'static str, Checkpoint, &'static str); 2] {
    let principal =
        Run::new(principal_config(d, Mode::Separate, 8), &dir.join("principal")).unwrap().train(None).unwrap();
    let recipe =
        CodedRecipe { directions: 24, clusters: 2, bits_per_vertex: 128, samples: 400, ..CodedRecipe::default() };
    let c = TrainConfig { recipe: Recipe::Coded(recipe), val_fraction: 0.05, ..data_config(d) };
    let coded = Run::new(c, &dir.join("coded")).unwrap().train(None).unwrap();
    [("int8", principal, "_NBF_LATENT_"), ("coded", coded, "_NBF_RECORD_")]
}

/// The blob of `model` on `bake` and the `.glb` of both at `path`.
fn export_gltf(model: &Checkpoint, bake: &Bake, path: &Path) -> Vec<u8> {
    let float = FloatModel::new(model).unwrap();
    let latents = scene_latents(&float, bake).unwrap();
    let blob = build_blob(&float, bake, &latents, &ExportSettings::default(), "gltf").unwrap();
    write_gltf(bake, &blob, path).unwrap();
    blob
}

/// The `.glb`'s latent attributes `PREFIX0`, `PREFIX1`, ... read back as words, a row
/// of one word per attribute for each vertex: the shader's latents (docs/GLTF.md).
fn attribute_words(glb: &[u8], prefix: &str, vertices: usize) -> Vec<u32> {
    let (json, bin) = glb_chunks(glb);
    let attributes = &json["meshes"][0]["primitives"][0]["attributes"];
    let groups = attributes.as_object().unwrap().keys().filter(|k| k.starts_with(prefix)).count();
    let mut words = vec![0u32; vertices * groups];
    for k in 0..groups {
        let accessor = &json["accessors"][attributes[format!("{prefix}{k}")].as_u64().unwrap() as usize];
        assert_eq!(accessor["count"], vertices);
        let column = view_bytes(&json, bin, &accessor["bufferView"]);
        for v in 0..vertices {
            words[v * groups + k] = u32::from_le_bytes(column[4 * v..4 * v + 4].try_into().unwrap());
        }
    }
    words
}

/// The GPU shader (`shade.wgsl`) against the CPU runtime, within 1e-3, on a blob of
/// every kind, in both modes: DPI networks, the dot-product head, the feature head,
/// and coded latents, with f32 and f16 weights; and from the latents of a `.glb`'s
/// attributes, as an engine uploads them.
#[test]
#[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
fn the_gpu_shades_every_kind_of_blob_like_the_cpu_runtime() {
    let Some(gpu) = gpu_check::gpu() else { return };
    let dir = scratch("gpu");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    let env = EnvSet::open(&d.envs).unwrap().radiance_rgb(5).unwrap();
    let neural = |mode| {
        let recipe =
            NeuralRecipe { mode, latent_dim: 8, directions: 32, features: 16, epochs: 2, ..Default::default() };
        TrainConfig { recipe: Recipe::Neural(recipe), ..data_config(&d) }
    };
    let configs = [
        ("networks, separate", config(&d, Mode::Separate)),
        ("networks, shared", config(&d, Mode::Shared)),
        ("dot-product head, separate", principal_config(&d, Mode::Separate, 8)),
        ("dot-product head, shared", principal_config(&d, Mode::Shared, 8)),
        ("neural, feature head, separate", neural(Mode::Separate)),
        ("neural, feature head, shared", neural(Mode::Shared)),
    ];
    let mut models: Vec<(String, Checkpoint)> = configs
        .into_iter()
        .map(|(name, c)| (name.to_string(), Run::new(c, &dir.join(name)).unwrap().train(None).unwrap()))
        .collect();
    let shade_on_gpu = |runtime: &Model, on_gpu: &nbf_gpu::GpuModel| {
        let block = runtime.gpu_light(&runtime.encode_light(&env).unwrap()).unwrap();
        gpu.shade(on_gpu, &block, 0, runtime.vertex_count(), [0.8; 3]).unwrap()
    };
    for (name, model, prefix) in gltf_models(&d, &dir) {
        // A vertex's attributes, a word per VEC4, are its row of the shader's latents.
        let path = dir.join(format!("{name}.glb"));
        let blob = export_gltf(&model, &bake, &path);
        let runtime = Model::parse(&blob).unwrap();
        let words = attribute_words(&std::fs::read(&path).unwrap(), prefix, runtime.vertex_count() as usize);
        let on_gpu = nbf_gpu::GpuModel::with_latents(&gpu, &runtime, &words).unwrap();
        let cpu = shade_all(&runtime, &env, [0.8; 3]).unwrap();
        gpu_check::assert_gpu_agrees(
            &format!("{name}: latents from the glTF attributes"),
            &shade_on_gpu(&runtime, &on_gpu),
            &cpu,
        );
        models.push((format!("{name} (glTF's model)"), model));
    }
    for (name, model) in &models {
        let float = FloatModel::new(model).unwrap();
        let latents = scene_latents(&float, &bake).unwrap();
        for weights in [Dtype::F32, Dtype::F16] {
            let settings = ExportSettings { weights, include_transfer_encoder: true, ..ExportSettings::default() };
            let blob = build_blob(&float, &bake, &latents, &settings, "gpu test").unwrap();
            let runtime = Model::parse(&blob).unwrap();
            let on_gpu = nbf_gpu::GpuModel::new(&gpu, &runtime).unwrap();
            let cpu = shade_all(&runtime, &env, [0.8; 3]).unwrap();
            gpu_check::assert_gpu_agrees(
                &format!("{name}, {weights:?} weights"),
                &shade_on_gpu(&runtime, &on_gpu),
                &cpu,
            );
        }
    }
}

/// The Khronos glTF validator finds no error in the `.glb` of either kind of latents.
#[test]
#[cfg_attr(nbf_no_gltf_validator, ignore = "needs node and `npm ci` in tests/gltf_validator")]
fn exported_gltf_passes_the_khronos_validator() {
    let dir = scratch("gltf-validator");
    let d = data(&dir);
    let bake = Bake::open(&d.bake).unwrap();
    for (name, model, _) in gltf_models(&d, &dir) {
        let path = dir.join(format!("{name}.glb"));
        export_gltf(&model, &bake, &path);
        let Some(report) = nbf_tests::gltf_validator_report(&path) else { return };
        assert_eq!(report["issues"]["numErrors"], 0, "{name}: {report:#}");
        eprintln!(
            "{name}: the glTF validator: {} warnings, {} infos",
            report["issues"]["numWarnings"], report["issues"]["numInfos"]
        );
    }
}
