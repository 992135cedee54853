//! The trainer's fuzz targets (`fuzz/`, `nbf_trainer::fuzz_harness`): every committed
//! seed and saved crash input replays through its target's harness, so a regression in
//! a loader fails `cargo test`. `NBF_BLESS_FUZZ_SEEDS=1` rewrites the seeds from the
//! small valid files this test makes.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use glam::Vec3;
use nbf_format::Activation;
use nbf_trainer::config::{NeuralRecipe, Stage};
use nbf_trainer::fit::mlp::Mlp;
use nbf_trainer::fit::rng::SplitMix;
use nbf_trainer::fuzz_harness;
use nbf_trainer::io::mesh::Mesh;
use nbf_trainer::light::envs::{EnvSettings, prepare};
use nbf_trainer::scene::bake::BakeSettings;
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::train::NetId;
use nbf_trainer::train::TrainConfig;
use nbf_trainer::train::checkpoint::{Checkpoint, Progress, Solved};
use nbf_trainer::train::recipe::Recipe;

/// A target's body: the input's bytes in, nothing out but a panic.
type Harness = fn(&[u8]);

/// Each target and the harness it runs.
const TARGETS: [(&str, Harness); 10] = [
    ("load_ply", |d| fuzz_harness::mesh("ply", d)),
    ("load_ply_gz", |d| fuzz_harness::mesh("ply.gz", d)),
    ("load_obj", |d| fuzz_harness::mesh("obj", d)),
    ("load_off", |d| fuzz_harness::mesh("off", d)),
    ("load_glb", |d| fuzz_harness::mesh("glb", d)),
    ("load_hdr", |d| fuzz_harness::environment_map("hdr", d)),
    ("load_exr", |d| fuzz_harness::environment_map("exr", d)),
    ("load_bake", fuzz_harness::bake),
    ("load_envs", fuzz_harness::environment_set),
    ("load_ckpt", fuzz_harness::checkpoint),
];

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

/// A folder of this process for `test`: the tests run at once.
fn scratch(test: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("fuzz-seeds-{test}"))
}

fn tetrahedron() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
    (p, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
}

fn ascii_ply() -> Vec<u8> {
    let (p, t) = tetrahedron();
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        p.len(),
        t.len()
    );
    p.iter().for_each(|v| s += &format!("{} {} {}\n", v.x, v.y, v.z));
    t.iter().for_each(|f| s += &format!("3 {} {} {}\n", f[0], f[1], f[2]));
    s.into_bytes()
}

fn binary_ply() -> Vec<u8> {
    let (p, t) = tetrahedron();
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
         element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        p.len(),
        t.len()
    )
    .into_bytes();
    for v in &p {
        for x in [v.x, v.y, v.z, 0.0, 1.0, 0.0] {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    for f in &t {
        b.push(3);
        f.iter().for_each(|i| b.extend_from_slice(&i.to_le_bytes()));
    }
    b
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn sky(w: usize, h: usize) -> Vec<[f32; 3]> {
    (0..w * h).map(|i| [1.0 + (i % w) as f32, 0.5, 2.0 * (i / w) as f32]).collect()
}

/// The seeds of every target: small valid files of each kind.
fn seeds(test: &str) -> BTreeMap<&'static str, Vec<(&'static str, Vec<u8>)>> {
    let d = scratch(test);
    let (w, h) = (8, 4);
    let hdr = d.join("sky.hdr");
    let rgb: Vec<image::Rgb<f32>> = sky(w, h).into_iter().map(image::Rgb).collect();
    image::codecs::hdr::HdrEncoder::new(std::fs::File::create(&hdr).unwrap()).encode(&rgb, w, h).unwrap();
    let exr = d.join("sky.exr");
    let px = sky(w, h);
    exr::prelude::write_rgb_file(&exr, w, h, |x, y| (px[y * w + x][0], px[y * w + x][1], px[y * w + x][2])).unwrap();

    let (positions, triangles) = tetrahedron();
    let normals = nbf_trainer::io::mesh::area_weighted_normals(&positions, &triangles);
    let mut mesh = Mesh { positions, normals, triangles };
    let floor = mesh.add_floor(3.0, 2);
    let bake = d.join("tetra.bake");
    let settings = BakeSettings { resolution: 4, rays_per_texel: 1, ..BakeSettings::default() };
    bake_to_file(&mesh, Some(floor), "tetra", &settings, None, &bake).unwrap();
    // The same rays averaged down (`nbf downsample`): images with `downsampled_from`.
    let downsampled = d.join("tetra_downsampled.bake");
    nbf_trainer::scene::downsample::downsample(&bake, 2, &downsampled).unwrap();
    let envs = d.join("sky.envs");
    let env_settings = EnvSettings { resolution: 4, rotations: 2, max_tilt_degrees: 10.0, seed: 1, sun_fraction: 0.5 };
    prepare(std::slice::from_ref(&hdr), &env_settings, &envs).unwrap();
    let ckpt = d.join("run.ckpt");
    let rng = &mut SplitMix::new(3);
    let networks = BTreeMap::from([
        (NetId::LightEncoder, Mlp::new(&[48, 8, 4], Activation::Relu, Activation::Identity, rng)),
        (NetId::Dpi, Mlp::new(&[8, 6, 1], Activation::Relu, Activation::Identity, rng)),
    ]);
    let checkpoint = Checkpoint {
        config: TrainConfig::default(),
        resolution: 4,
        progress: Progress { stage: Stage::Representation, epochs_done: 0 },
        networks,
        optimizers: BTreeMap::new(),
        history: Vec::new(),
        solved: None,
    };
    checkpoint.save(&ckpt).unwrap();
    // A finished neural-recipe model (format 1.3's feature head): its basis arrays too.
    let neural_ckpt = d.join("neural.ckpt");
    let (t, k) = (16usize, 3usize);
    let basis = nbf_trainer::fit::basis::LinearBasis {
        mean: vec![0.25; t],
        encoder: (0..k * t).map(|i| (i % 5) as f32 * 0.1).collect(),
        decoder: (0..k * t).map(|i| (i % 3) as f32 * 0.2).collect(),
        variances: vec![1.0, 0.5, 0.25],
        texels: t,
    };
    let neural = nbf_trainer::fit::neural::NeuralBasis {
        basis,
        scale: vec![1.0, 0.7, 0.5],
        metric: nbf_trainer::fit::metric::LightMetric {
            directions: (0..t * t).map(|i| if i / t == i % t { 1.0 } else { 0.0 }).collect(),
            values: vec![1.0; t],
            texels: t,
        },
    };
    let neural_networks = BTreeMap::from([
        (NetId::LightEncoder, Mlp::new(&[t, 2 + 4 + 1], Activation::Identity, Activation::Identity, rng)),
        (NetId::TransferEncoder, Mlp::new(&[t, 2], Activation::Identity, Activation::Identity, rng)),
        (NetId::Dpi, Mlp::new(&[2, 4], Activation::Relu, Activation::Relu, rng)),
        (NetId::TransferDecoder, Mlp::new(&[6, k], Activation::Identity, Activation::Identity, rng)),
    ]);
    let recipe = NeuralRecipe { latent_dim: 2, directions: k, features: 4, ..Default::default() };
    Checkpoint {
        config: TrainConfig { recipe: Recipe::Neural(recipe), ..TrainConfig::default() },
        networks: neural_networks,
        progress: Progress { stage: Stage::Finished, epochs_done: 0 },
        solved: Some(Solved::Neural(neural)),
        ..checkpoint
    }
    .save(&neural_ckpt)
    .unwrap();

    let read = |p: &Path| std::fs::read(p).unwrap();
    let glb = nbf_trainer::io::mesh::gltf::write(&mesh, &[], &[0; 8], serde_json::json!({})).unwrap();
    let obj = b"# a tetrahedron\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 1 0\nf 1//1 3//1 2//1\nf 1 2 4\nf -4 -1 -2\nf 2 3 4\n";
    let off = b"OFF\n4 4 6\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n4 1 2 3 1\n";
    // Colour and normals per vertex (the variants of meshes/extra/dino.off.gz and others).
    let cnoff = b"CNOFF\n4 4 6\n0 0 0 0 1 0 1 1 1 1\n1 0 0 0 1 0 1 1 1 1\n0 1 0 0 1 0 1 1 1 1\n0 0 1 0 1 0 1 1 1 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
    BTreeMap::from([
        ("load_ply", vec![("ascii.ply", ascii_ply()), ("binary_normals.ply", binary_ply())]),
        ("load_ply_gz", vec![("ascii.ply.gz", gzip(&ascii_ply())), ("binary.ply.gz", gzip(&binary_ply()))]),
        ("load_obj", vec![("tetrahedron.obj", obj.to_vec())]),
        ("load_off", vec![("tetrahedron.off", off.to_vec()), ("tetrahedron_cnoff.off", cnoff.to_vec())]),
        ("load_glb", vec![("tetrahedron_on_floor.glb", glb)]),
        ("load_hdr", vec![("sky.hdr", read(&hdr))]),
        ("load_exr", vec![("sky.exr", read(&exr))]),
        ("load_bake", vec![("tetra.bake", read(&bake)), ("tetra_downsampled.bake", read(&downsampled))]),
        ("load_envs", vec![("sky.envs", read(&envs))]),
        ("load_ckpt", vec![("run.ckpt", read(&ckpt)), ("neural.ckpt", read(&neural_ckpt))]),
    ])
}

fn committed(target: &str) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for folder in ["seeds", "regressions"] {
        let Ok(entries) = std::fs::read_dir(fuzz_dir().join(folder).join(target)) else { continue };
        files.extend(entries.map(|e| e.unwrap().path()).filter(|p| p.is_file() && !p.ends_with("README.md")));
    }
    files.sort();
    files
}

#[test]
fn loader_seeds_and_crashes_replay() {
    let seeds = seeds("replay");
    if std::env::var_os("NBF_BLESS_FUZZ_SEEDS").is_some() {
        for (target, files) in &seeds {
            let dir = fuzz_dir().join("seeds").join(target);
            std::fs::create_dir_all(&dir).unwrap();
            for (name, bytes) in files {
                std::fs::write(dir.join(name), bytes).unwrap();
            }
        }
    }
    for (target, harness) in TARGETS {
        let files = committed(target);
        assert!(
            files.len() >= seeds[target].len(),
            "fuzz/seeds/{target} lacks its seeds: run this test with NBF_BLESS_FUZZ_SEEDS=1"
        );
        for path in files {
            harness(&std::fs::read(&path).unwrap());
        }
    }
}

/// Checkpoints of before the recipe was a type (their configuration flat) still load,
/// as the recipe they trained: the seeds committed then, kept as `flat_*.ckpt`.
#[test]
fn checkpoints_of_the_flat_configuration_still_load() {
    let dir = fuzz_dir().join("seeds/load_ckpt");
    let run = Checkpoint::load(&dir.join("flat_run.ckpt")).unwrap();
    assert_eq!(run.config.recipe, Recipe::default(), "the defaults of then are nbf's coded recipe");
    assert_eq!(run.progress.stage, Stage::Representation);
    let neural = Checkpoint::load(&dir.join("flat_neural.ckpt")).unwrap();
    let Recipe::Neural(recipe) = &neural.config.recipe else { panic!("{:?}", neural.config.recipe) };
    assert_eq!((recipe.latent_dim, recipe.directions, recipe.features), (2, 3, 4));
    assert!(neural.progress.is_finished() && neural.neural().is_some());
    // The header of before recipes were modules: a field per recipe's solved part.
    let old = Checkpoint::load(&dir.join("fields_per_recipe_neural.ckpt")).unwrap();
    assert_eq!(old.neural().map(|b| b.directions()), Some(3), "the neural basis of an older header");
}

/// Checkpoints of before the light metric was kept low-rank (its dense N^4 moment,
/// `neural.light_moment`) still load: the seed committed then, kept as
/// `dense_metric_neural.ckpt`, its identity moment now a metric of full rank.
#[test]
fn checkpoints_with_a_dense_light_moment_still_load() {
    let dir = fuzz_dir().join("seeds/load_ckpt");
    let old = Checkpoint::load(&dir.join("dense_metric_neural.ckpt")).unwrap();
    let metric = &old.neural().expect("a neural basis").metric;
    assert_eq!((metric.rank(), metric.texels), (16, 16));
    assert!(metric.values.iter().all(|&e| (e - 1.0).abs() < 1e-6), "the identity's eigenvalues: {:?}", metric.values);
}

/// Data files of versions 1 (u32 arrays under code 3) and 2, the seeds committed then
/// as `v1_*` and `v2_*`, read as the same arrays and metadata as the files written
/// today; the bakes of one ray per texel then stored images, nonzero exactly where
/// today's visibility bits of the same rays are set.
#[test]
fn data_files_of_versions_1_and_2_read_as_today() {
    use nbf_trainer::io::datafile::{DataFile, Dtype, MAJOR};
    use nbf_trainer::scene::bake::{Bake, BakeStorage};
    let d = scratch("v1-read");
    let today = seeds("v1");
    let seed = |target: &str, name: &str| fuzz_dir().join("seeds").join(target).join(name);
    for (target, name) in [("load_bake", "tetra.bake"), ("load_envs", "sky.envs"), ("load_ckpt", "run.ckpt")] {
        let (_, bytes) = today[target].iter().find(|(n, _)| *n == name).unwrap();
        let path = d.join(name);
        std::fs::write(&path, bytes).unwrap();
        let new = DataFile::open(&path).unwrap();
        let v2 = DataFile::open(&seed(target, &format!("v2_{name}"))).unwrap();
        let old = DataFile::open(&seed(target, &format!("v1_{name}"))).unwrap();
        assert_eq!((old.major(), v2.major(), new.major()), (1, 2, MAJOR), "{name}");
        // The metadata as today's reader takes it (a checkpoint's header brought to
        // today's layout first: `config::migrate`).
        let metadata = |f: &DataFile| without_scratch(&nbf_trainer::config::migrate::checkpoint_header(f.metadata()));
        assert_eq!(metadata(&old), metadata(&new), "{name}");
        assert_eq!(metadata(&v2), metadata(&new), "{name}");
        let specs = |f: &DataFile| f.arrays().map(|(s, _)| s.clone()).collect::<Vec<_>>();
        assert_eq!(specs(&old), specs(&v2), "{name}");
        if target != "load_bake" {
            assert_eq!(specs(&old), specs(&new), "{name}");
        }
        let mut u32_arrays = 0;
        for (spec, _) in v2.arrays() {
            let (n, c) = (spec.name.as_str(), spec.cols);
            match spec.dtype {
                Dtype::F32 => assert_eq!(old.f32(n, c).unwrap(), v2.f32(n, c).unwrap(), "{name}: {n}"),
                Dtype::F16 => assert_eq!(old.f16(n, c).unwrap(), v2.f16(n, c).unwrap(), "{name}: {n}"),
                Dtype::U32 => {
                    assert_eq!(old.u32(n, c).unwrap(), v2.u32(n, c).unwrap(), "{name}: {n}");
                    u32_arrays += 1;
                }
                other => panic!("{name}: array {n} of {other:?}"),
            }
        }
        assert!(target != "load_bake" || u32_arrays == 1, "the bake's triangles are its u32 array");
    }
    let (v2, new) =
        (Bake::open(&seed("load_bake", "v2_tetra.bake")).unwrap(), Bake::open(&d.join("tetra.bake")).unwrap());
    assert_eq!((v2.storage(), new.storage()), (BakeStorage::Images, BakeStorage::Visibility));
    let images = v2.rows().unwrap().all();
    assert!(images.iter().any(|&t| t > 0.0) && images.contains(&0.0));
    let (bits, _) = new.stored_bytes().unwrap();
    let bits: &[u32] = bytemuck::cast_slice(bits);
    for (i, &image) in images.iter().enumerate() {
        // N = 4: 16 texels, one word per vertex.
        let (vertex, texel) = (i / 16, i % 16);
        assert_eq!(image > 0.0, bits[vertex] >> texel & 1 == 1, "vertex {vertex}, texel {texel}");
    }
}

/// `metadata` with the scratch folders of the runs that wrote it left out of its paths.
fn without_scratch(metadata: &serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match metadata {
        Value::String(s) if s.contains("nbf-fuzz-seeds-") => Value::String(s.rsplit('/').next().unwrap_or("").into()),
        Value::Array(a) => Value::Array(a.iter().map(without_scratch).collect()),
        Value::Object(o) => Value::Object(o.iter().map(|(k, v)| (k.clone(), without_scratch(v))).collect()),
        other => other.clone(),
    }
}

/// The seeds are valid files: each loads (a fuzzer starting from errors only would
/// spend its time in the first check).
#[test]
fn loader_seeds_load() {
    let d = scratch("load");
    for (target, files) in seeds("seeds") {
        for (name, bytes) in files {
            let path = d.join(name);
            std::fs::write(&path, &bytes).unwrap();
            let loaded = match target {
                "load_ply" | "load_ply_gz" | "load_obj" | "load_off" | "load_glb" => {
                    nbf_trainer::io::mesh::load(&path, Default::default()).map(drop)
                }
                "load_hdr" | "load_exr" => nbf_trainer::io::image::load_equirect(&path).map(drop),
                "load_bake" => nbf_trainer::scene::bake::Bake::open(&path).map(drop),
                "load_envs" => nbf_trainer::light::envs::EnvSet::open(&path).map(drop),
                "load_ckpt" => Checkpoint::load(&path).map(drop),
                other => panic!("no loader for {other}"),
            };
            loaded.unwrap_or_else(|e| panic!("seed {target}/{name} does not load: {e:#}"));
        }
    }
}
