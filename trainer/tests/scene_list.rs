//! Scene lists (docs/SCENES.md) through `nbf bake`, `nbf export` and `nbf eval`: a
//! one-object list is the single bake bit for bit, objects shadow each other and
//! stand where the list puts them, per-object exports are the local ones and within
//! one object's budget, the pretrained scene blob stores its model once, and eval
//! reads both kinds of output.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use nbf_runtime::Model;
use nbf_trainer::config::CodedRecipe;
use nbf_trainer::eval::blob::network_bytes;
use nbf_trainer::io::mesh::{self, UpAxis};
use nbf_trainer::light::envs::{EnvSettings, prepare};
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::scene::bake::{Bake, BakeSettings};
use nbf_trainer::train::Run;
use nbf_trainer::train::TrainConfig;
use nbf_trainer::train::recipe::Recipe;

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("scene-list-{name}"))
}

/// Runs `nbf`; its stdout and stderr, or a panic with them when it fails.
fn nbf(args: &[&str]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_nbf")).args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "nbf {}:\n{text}", args.join(" "));
    text
}

/// Runs `nbf`, expecting it to fail; its stderr.
fn nbf_fails(args: &[&str]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_nbf")).args(args).output().unwrap();
    assert!(!output.status.success(), "nbf {} succeeded", args.join(" "));
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A blob's sections but the per-vertex ones (latent records, positions): its model.
fn model_sections(model: &Model<'_>) -> Vec<(nbf_format::SectionKey, Vec<u8>)> {
    let per_vertex = |k: nbf_format::SectionKey| k.kind == 8 || (k.kind == 5 && k.role == 0);
    let sections = model.blob().container().sections().filter(|s| !per_vertex(s.info.key));
    sections.map(|s| (s.info.key, s.bytes.to_vec())).collect()
}

const BAKE: [&str; 4] = ["--res", "8", "--rays-per-texel", "2"];

/// Two bumpy grids as OBJ files in `dir`: "grid" and "other".
fn meshes(dir: &Path) {
    common::write_obj(&common::bumpy_grid(12, 0.0, 0.15, 11.0, 5.0), &dir.join("grid.obj"));
    common::write_obj(&common::bumpy_grid(10, 0.0, 0.25, 7.0, 3.0), &dir.join("other.obj"));
}

#[test]
fn a_one_object_scene_list_is_the_single_bake() {
    let dir = scratch("one");
    meshes(&dir);
    let list = dir.join("level.toml");
    std::fs::write(&list, "[floor]\nsize = 2.0\nresolution = 6\n\n[[object]]\nname = \"grid\"\nmesh = \"grid.obj\"\n")
        .unwrap();
    let out = dir.join("bakes");
    nbf(&[&["bake", "--scene-list", s(&list), "--out", s(&out)][..], &BAKE].concat());

    let (mut mesh, _) = mesh::load(&dir.join("grid.obj"), UpAxis::Y).unwrap();
    let object_vertices = mesh.positions.len();
    let floor = mesh.add_floor(2.0, 6);
    let single = dir.join("single.bake");
    let settings = BakeSettings { resolution: 8, rays_per_texel: 2, ..BakeSettings::default() };
    bake_to_file(&mesh, Some(floor), "grid", &settings, None, &single).unwrap();
    let single = Bake::open(&single).unwrap();
    let (grid, floor) = (Bake::open(&out.join("grid.bake")).unwrap(), Bake::open(&out.join("floor.bake")).unwrap());
    let split = single.texels() * object_vertices;
    let all = |b: &Bake| b.rows().unwrap().all();
    assert!(all(&grid) == all(&single)[..split], "the object's transfer differs");
    assert!(all(&floor) == all(&single)[split..], "the floor's transfer differs");
    assert_eq!(grid.mesh().unwrap().positions, mesh.positions[..object_vertices]);
    assert_eq!((grid.info().floor_first_vertex, floor.info().floor_first_vertex), (None, Some(0)));
    assert_eq!(floor.info().vertex_count, 36);

    // One object of the list, and a shard of it, are the same rows.
    let one = dir.join("one");
    nbf(&[&["bake", "--scene-list", s(&list), "--object", "floor", "--shard", "1/2", "--out", s(&one)][..], &BAKE]
        .concat());
    assert!(!one.join("grid.bake").exists());
    let shard = Bake::open(&one.join("floor.bake")).unwrap();
    assert_eq!((shard.info().first_vertex, shard.info().vertex_count), (18, 18));
    assert!(all(&shard) == all(&floor)[18 * floor.texels()..]);
}

#[test]
fn objects_shadow_each_other_and_stand_where_the_list_puts_them() {
    let dir = scratch("two");
    meshes(&dir);
    let other = "[[object]]\nname = \"above\"\nmesh = \"other.obj\"\ntranslation = [0.2, 0.4, 0.0]\nrotation = [0.0, 90.0, 0.0]\nscale = 0.5\n";
    let grid = "[[object]]\nname = \"grid\"\nmesh = \"grid.obj\"\n";
    let (alone, together) = (dir.join("alone.toml"), dir.join("together.toml"));
    std::fs::write(&alone, grid).unwrap();
    std::fs::write(&together, format!("{grid}\n{other}")).unwrap();
    for (list, out) in [(&alone, "alone"), (&together, "together")] {
        nbf(&[&["bake", "--scene-list", s(list), "--out", s(&dir.join(out))][..], &BAKE].concat());
    }
    let sum =
        |path: PathBuf| -> f64 { Bake::open(&path).unwrap().rows().unwrap().all().iter().map(|&v| f64::from(v)).sum() };
    let (lit, shadowed) = (sum(dir.join("alone/grid.bake")), sum(dir.join("together/grid.bake")));
    assert!(shadowed < 0.97 * lit, "the object above casts no shadow: {shadowed} against {lit}");

    let (raw, _) = mesh::load(&dir.join("other.obj"), UpAxis::Y).unwrap();
    let placed = Bake::open(&dir.join("together/above.bake")).unwrap().mesh().unwrap();
    for (p, q) in raw.positions.iter().zip(&placed.positions) {
        // Scale 0.5, a quarter turn about Y ((x, y, z) -> (z, y, -x)), then the translation.
        let expected = glam::Vec3::new(0.2 + 0.5 * p.z, 0.4 + 0.5 * p.y, -0.5 * p.x);
        assert!((expected - *q).length() < 1e-5, "{q} should be {expected}");
    }
    let normal = raw.normals[40];
    let turned = placed.normals[40];
    assert!((glam::Vec3::new(normal.z, normal.y, -normal.x) - turned).length() < 1e-5);
}

#[test]
fn a_scene_list_exports_and_evaluates_object_by_object_or_as_one_blob() {
    let dir = scratch("export");
    meshes(&dir);
    let list = dir.join("level.toml");
    std::fs::write(
        &list,
        "[floor]\nsize = 2.0\nresolution = 6\n\n[[object]]\nname = \"grid\"\nmesh = \"grid.obj\"\n\n[[object]]\nname = \"other\"\nmesh = \"other.obj\"\ntranslation = [1.5, 0.0, 0.0]\n",
    )
    .unwrap();
    let bakes = dir.join("bakes");
    nbf(&[&["bake", "--scene-list", s(&list), "--out", s(&bakes)][..], &BAKE].concat());

    // A coded model trained on the first object.
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let maps = ["pmndrs_sky.exr", "pmndrs_city.exr", "blender_sunset.exr"].map(|m| demo.join(m));
    let envs = dir.join("train.envs");
    let env_settings = EnvSettings { resolution: 8, rotations: 2, max_tilt_degrees: 5.0, seed: 3, sun_fraction: 0.0 };
    prepare(&maps, &env_settings, &envs).unwrap();
    let recipe =
        CodedRecipe { directions: 16, clusters: 2, bits_per_vertex: 64, samples: 200, ..CodedRecipe::default() };
    let mut config =
        TrainConfig { seed: 9, val_fraction: 0.1, recipe: Recipe::Coded(recipe), ..TrainConfig::default() };
    config.transfer = vec![bakes.join("grid.bake")];
    config.envs = vec![envs];
    Run::new(config, &dir.join("run")).unwrap().train(None).unwrap();
    let model = dir.join("run/model.ckpt");

    let parts = ["grid", "other", "floor"];
    let tuned = dir.join("tuned");
    let said = nbf(&[
        "export",
        "--model",
        s(&model),
        "--scene-list",
        s(&list),
        "--bakes",
        s(&bakes),
        "--out",
        s(&tuned),
        "--directions",
        "12",
    ]);
    let pretrained = dir.join("pretrained");
    let args = ["--model", s(&model), "--scene-list", s(&list), "--bakes", s(&bakes), "--out", s(&pretrained)];
    nbf(&[&["export", "--pretrained"][..], &args].concat());
    let scene_blob = std::fs::read(pretrained.join("scene.nbf")).unwrap();
    let scene_model = Model::parse(&scene_blob).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pretrained.join("scene.json")).unwrap()).unwrap();
    let mut next = 0;
    for (k, part) in parts.iter().enumerate() {
        let bake = bakes.join(format!("{part}.bake"));
        // Fine-tuned: what a local export of the object's own bake writes, within budget.
        let local = dir.join(format!("{part}.nbf"));
        let one = ["export", "--model", s(&model), "--scene", s(&bake), "--directions", "12", "--out", s(&local)];
        nbf(&one);
        let blob = std::fs::read(tuned.join(format!("{part}.nbf"))).unwrap();
        assert!(blob == std::fs::read(&local).unwrap(), "{part}: the scene list's blob differs from the local export");
        assert!(network_bytes(&Model::parse(&blob).unwrap()) <= 1 << 20, "{part}: over the budget");
        assert!(said.contains(&format!("{part}: its fitted model takes")), "{said}");

        // Pretrained: one blob, the part's vertices where scene.json says, its model once.
        let entry = &manifest["parts"][k];
        let vertices = Bake::open(&bake).unwrap().info().vertex_count;
        assert_eq!(entry["name"], *part);
        assert_eq!(
            (entry["first_vertex"].as_u64(), entry["vertex_count"].as_u64()),
            (Some(next), Some(vertices.into()))
        );
        next += u64::from(vertices);
        let alone = dir.join(format!("{part}_pretrained.nbf"));
        nbf(&["export", "--pretrained", "--model", s(&model), "--scene", s(&bake), "--out", s(&alone)]);
        let alone = std::fs::read(&alone).unwrap();
        assert!(model_sections(&Model::parse(&alone).unwrap()) == model_sections(&scene_model), "{part}");
    }
    assert_eq!(u64::from(scene_model.vertex_count()), next);

    // eval reads both folders; a part's row of the one blob is its own blob's.
    let eval = |blobs: &Path, out: &str| -> String {
        let out = dir.join(out);
        nbf(&[
            "eval",
            "--scene-list",
            s(&list),
            "--bakes",
            s(&bakes),
            "--blobs",
            s(blobs),
            "--maps",
            s(&demo.join("pmndrs_studio.exr")),
            "--sh-orders",
            "2",
            "--pca-k",
            "--pca-int8-k",
            "--width",
            "48",
            "--height",
            "48",
            "--sheet-only",
            "--out",
            s(&out),
        ]);
        std::fs::read_to_string(out.join("scene.md")).unwrap()
    };
    let table = eval(&pretrained, "eval_pretrained");
    for part in parts {
        assert!(table.contains(&format!("| {part} (")), "{table}");
    }
    let nbf_row = |table: &str| table.lines().find(|l| l.starts_with("| nbf |")).map(str::to_string);
    let shared = nbf_row(&table).expect("an nbf row");
    std::fs::create_dir_all(dir.join("alone")).unwrap();
    for part in parts {
        std::fs::copy(dir.join(format!("{part}_pretrained.nbf")), dir.join(format!("alone/{part}.nbf"))).unwrap();
    }
    assert_eq!(nbf_row(&eval(&dir.join("alone"), "eval_alone")), Some(shared));
    assert!(eval(&tuned, "eval_tuned").contains("| nbf |"));
}

#[test]
fn bad_scene_list_runs_say_what_is_wrong() {
    let dir = scratch("errors");
    meshes(&dir);
    let list = dir.join("level.toml");
    std::fs::write(
        &list,
        "[[object]]\nname = \"grid\"\nmesh = \"grid.obj\"\n\n[[object]]\nname = \"gone\"\nmesh = \"gone.obj\"\n",
    )
    .unwrap();
    let out = dir.join("bakes");
    let e = nbf_fails(&["bake", "--scene-list", s(&list), "--out", s(&out)]);
    assert!(e.contains("object gone") && e.contains("gone.obj"), "{e}");
    let e = nbf_fails(&["bake", "--scene-list", s(&list), "--object", "bush", "--out", s(&out)]);
    assert!(e.contains("no object is named \"bush\"") && e.contains("grid, gone"), "{e}");
    let e = nbf_fails(&["bake", "--scene-list", s(&list), "--shard", "0/2", "--out", s(&out)]);
    assert!(e.contains("name it with --object"), "{e}");
    let e = nbf_fails(&["bake", "--scene-list", s(&list), "--floor", "--out", s(&out)]);
    assert!(e.contains("cannot be used with"), "{e}");
    std::fs::write(dir.join("bad.toml"), "[[object]]\nname = \"a\"\n").unwrap();
    let e = nbf_fails(&["bake", "--scene-list", s(&dir.join("bad.toml")), "--out", s(&out)]);
    assert!(e.contains("bad.toml is not a valid scene list") && e.contains("missing field `mesh`"), "{e}");
    let e = nbf_fails(&["export", "--model", "m.ckpt", "--scene-list", s(&list), "--bakes", s(&out), "--out", s(&out)]);
    assert!(e.contains("m.ckpt"), "{e}");
    let text = nbf(&["inspect", s(&list)]);
    let parts: Vec<&str> = text.lines().filter(|l| l.starts_with("part ")).collect();
    assert_eq!(parts.len(), 2, "{text}");
    assert!(parts[1].starts_with("part 1 gone:"), "{text}");
}
