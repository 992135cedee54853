//! The farm (`scripts/slurm/`, docs/FARM.md) on a one-node Slurm cluster: the dragon
//! baked as an array job of 4 shards and merged is the single-process bake bit for
//! bit, with one shard failing once and retried by Slurm; 3 objects exported as an
//! array job (fine-tuned, each on its own bake) are the blobs a local `nbf export`
//! writes; a level (a scene list of 3 objects and a floor) submitted once is baked and
//! exported as `nbf bake --scene-list` and `nbf export --scene-list` do here. Needs a running cluster (`scripts/slurm/cluster.sh`, which `.ci/run`
//! starts): skipped with a message without one, an error with NBF_REQUIRE_SLURM=1.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use nbf_trainer::config::CodedRecipe;
use nbf_trainer::light::envs::{EnvSettings, prepare};
use nbf_trainer::scene::bake::BakeSettings;
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::train::Run;
use nbf_trainer::train::TrainConfig;
use nbf_trainer::train::recipe::Recipe;

const NBF: &str = env!("CARGO_BIN_EXE_nbf");

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("farm-{name}"))
}

/// Whether a Slurm cluster answers with a usable node.
fn slurm_ready() -> bool {
    let up = Command::new("sinfo").args(["-h", "-o", "%T"]).output().is_ok_and(|o| {
        o.status.success() && ["idle", "mix", "alloc"].iter().any(|s| o.stdout.starts_with(s.as_bytes()))
    });
    if !up {
        assert!(
            std::env::var_os("NBF_REQUIRE_SLURM").is_none(),
            "NBF_REQUIRE_SLURM is set but no Slurm node answers: run scripts/slurm/cluster.sh (as root)"
        );
        eprintln!("skipping: no Slurm cluster answers `sinfo` (scripts/slurm/cluster.sh starts one here, as root)");
    }
    up
}

/// Runs a farm script with the test's `nbf` on the nodes, checking its success.
fn farm(script: &str, args: &[&str], fail_task: Option<u32>) -> String {
    let mut command = Command::new(repository().join("scripts/slurm").join(script));
    command.args(args).env("NBF", NBF);
    match fail_task {
        Some(task) => command.env("NBF_FARM_FAIL_TASK", task.to_string()),
        None => command.env_remove("NBF_FARM_FAIL_TASK"),
    };
    let output = command.output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{script} failed:\n{text}");
    text
}

fn nbf(args: &[&str]) {
    let output = Command::new(NBF).args(args).output().unwrap();
    assert!(output.status.success(), "nbf {args:?}:\n{}", String::from_utf8_lossy(&output.stderr));
}

/// The log of task `task` of the array job whose logs are in `logs`.
fn task_log(logs: &Path, prefix: &str, task: u32) -> String {
    let suffix = format!("_{task}.out");
    let entry = std::fs::read_dir(logs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name().unwrap().to_string_lossy().starts_with(prefix) && p.to_string_lossy().ends_with(&suffix)
        })
        .unwrap_or_else(|| panic!("no log of task {task} in {}", logs.display()));
    std::fs::read_to_string(entry).unwrap()
}

/// A small coded model trained on `bake` (N = 8), in `dir`/run.
fn coded_model(dir: &Path, bake: &Path) -> PathBuf {
    let demo = repository().join("trainer/demo");
    let maps = ["pmndrs_sky.exr", "pmndrs_city.exr", "blender_sunset.exr"].map(|m| demo.join(m));
    let envs = dir.join("train.envs");
    let env_settings = EnvSettings { resolution: 8, rotations: 2, max_tilt_degrees: 5.0, seed: 3, sun_fraction: 0.0 };
    prepare(&maps, &env_settings, &envs).unwrap();
    let recipe =
        CodedRecipe { directions: 16, clusters: 2, bits_per_vertex: 64, samples: 200, ..CodedRecipe::default() };
    let mut config =
        TrainConfig { seed: 9, val_fraction: 0.1, recipe: Recipe::Coded(recipe), ..TrainConfig::default() };
    config.transfer = vec![bake.to_path_buf()];
    config.envs = vec![envs];
    Run::new(config, &dir.join("run")).unwrap().train(None).unwrap();
    dir.join("run/model.ckpt")
}

#[test]
#[cfg_attr(nbf_no_slurm, ignore = "needs Slurm (scripts/slurm/cluster.sh starts a one-node cluster, as root)")]
fn the_dragon_baked_in_shards_on_slurm_is_the_single_bake() {
    if !slurm_ready() {
        return;
    }
    let dir = scratch("bake");
    // The reference dragon where the shared assets are, else the built-in one.
    let mesh = nbf_tests::shared_assets()
        .map(|a| a.join("meshes/dragon_vrip_res2.ply.gz"))
        .unwrap_or_else(|| repository().join("trainer/demo/dragon_vrip_res4.ply.gz"));
    let mesh = mesh.to_str().unwrap();
    let options = ["--mesh", mesh, "--floor", "--res", "8", "--rays-per-texel", "2"];
    let single = dir.join("single.bake");
    nbf(&[&["bake"][..], &options, &["--out", single.to_str().unwrap()]].concat());
    let merged = dir.join("farm.bake");
    let out = merged.to_str().unwrap();
    let args = [&["--shards", "4", "--out", out, "--"][..], &options[..]].concat();
    farm("bake.sh", &args, Some(2));
    assert!(std::fs::read(&single).unwrap() == std::fs::read(&merged).unwrap(), "the merged bake differs");
    let logs = dir.join("farm.bake.shards/logs");
    let retried = task_log(&logs, "bake-", 2);
    assert!(retried.contains("fault injected") && retried.contains("run 2"), "shard 2 was not retried:\n{retried}");
    assert!(!task_log(&logs, "bake-", 1).contains("run 2"), "a shard that succeeded ran twice");
}

#[test]
#[cfg_attr(nbf_no_slurm, ignore = "needs Slurm (scripts/slurm/cluster.sh starts a one-node cluster, as root)")]
fn objects_exported_on_slurm_are_the_local_exports() {
    if !slurm_ready() {
        return;
    }
    let dir = scratch("export");
    // Three small objects, each on its floor, and a coded model trained on the first.
    let settings = BakeSettings { resolution: 8, rays_per_texel: 2, ..BakeSettings::default() };
    let mut bakes = Vec::new();
    for (k, (amplitude, fx)) in [(0.15, 11.0), (0.25, 7.0), (0.1, 17.0)].into_iter().enumerate() {
        let mut mesh = common::bumpy_grid(12, 0.0, amplitude, fx, 5.0);
        let floor = mesh.add_floor(2.0, 6);
        let bake = dir.join(format!("object{k}.bake"));
        bake_to_file(&mesh, Some(floor), &format!("object {k}"), &settings, None, &bake).unwrap();
        bakes.push(bake);
    }
    let model = coded_model(&dir, &bakes[0]);
    let model = model.to_str().unwrap();

    let list = dir.join("objects.txt");
    let lines: Vec<String> = bakes.iter().map(|b| b.display().to_string()).collect();
    std::fs::write(&list, format!("# the level's objects\n{}\n", lines.join("\n"))).unwrap();
    let blobs = dir.join("blobs");
    let tuning = ["--directions", "12"];
    let args = [
        &["--list", list.to_str().unwrap(), "--out-dir", blobs.to_str().unwrap(), "--", "--model", model][..],
        &tuning,
    ]
    .concat();
    farm("export.sh", &args, Some(1));
    for (k, bake) in bakes.iter().enumerate() {
        let local = dir.join(format!("local{k}.nbf"));
        nbf(&[
            &["export", "--model", model, "--scene", bake.to_str().unwrap(), "--out", local.to_str().unwrap()][..],
            &tuning,
        ]
        .concat());
        let farmed = std::fs::read(blobs.join(format!("object{k}.nbf"))).unwrap();
        assert!(farmed == std::fs::read(&local).unwrap(), "object {k}: the farm's blob differs from the local export");
    }
    let retried = task_log(&blobs.join("logs"), "export-", 1);
    assert!(retried.contains("fault injected") && retried.contains("run 2"), "object 1 was not retried:\n{retried}");
}

#[test]
#[cfg_attr(nbf_no_slurm, ignore = "needs Slurm (scripts/slurm/cluster.sh starts a one-node cluster, as root)")]
fn a_level_submitted_once_is_the_local_bake_and_export() {
    if !slurm_ready() {
        return;
    }
    let dir = scratch("level");
    let mut list = String::from("[floor]\nsize = 2.0\nresolution = 6\n");
    for (k, (amplitude, fx)) in [(0.15, 11.0), (0.25, 7.0), (0.1, 17.0)].into_iter().enumerate() {
        common::write_obj(&common::bumpy_grid(12, 0.0, amplitude, fx, 5.0), &dir.join(format!("object{k}.obj")));
        list += &format!(
            "\n[[object]]\nname = \"object{k}\"\nmesh = \"object{k}.obj\"\ntranslation = [{}, 0.0, 0.0]\n",
            1.2 * k as f32
        );
    }
    let list_path = dir.join("level.toml");
    std::fs::write(&list_path, list).unwrap();
    let list = list_path.to_str().unwrap();
    let bake = ["--res", "8", "--rays-per-texel", "2"];
    let local = dir.join("local");
    let local_bakes = local.join("bakes");
    nbf(&[&["bake", "--scene-list", list, "--out", local_bakes.to_str().unwrap()][..], &bake].concat());
    let model = coded_model(&dir, &local_bakes.join("object0.bake"));
    let export = ["--model", model.to_str().unwrap(), "--directions", "12"];
    let (bakes, blobs) = (local_bakes.to_str().unwrap(), local.join("blobs"));
    nbf(&[&["export", "--scene-list", list, "--bakes", bakes, "--out", blobs.to_str().unwrap()][..], &export].concat());

    let farmed = dir.join("farm");
    let bake_options = bake.join(" ");
    let args =
        [&["--scene-list", list, "--out-dir", farmed.to_str().unwrap(), "--bake", &bake_options, "--"][..], &export]
            .concat();
    farm("level.sh", &args, Some(2));
    for part in ["object0", "object1", "object2", "floor"] {
        for file in [format!("bakes/{part}.bake"), format!("blobs/{part}.nbf")] {
            let same = std::fs::read(local.join(&file)).unwrap() == std::fs::read(farmed.join(&file)).unwrap();
            assert!(same, "{file}: the farm's differs from the local one");
        }
    }
    let logs = farmed.join("logs");
    for step in ["bake-", "export-"] {
        let retried = task_log(&logs, step, 2);
        assert!(
            retried.contains("fault injected") && retried.contains("run 2"),
            "{step}task 2 was not retried:\n{retried}"
        );
    }
}
