//! `nbf sky`'s maps keep the sun's energy from the model through the .hdr file and
//! the resampler to the environment set, the engine's direct path agrees, and a map
//! too bright for f32 is refused.

use std::path::PathBuf;

use nbf_runtime::resample::energy;
use nbf_runtime::sky::{Sky, SkyParams};
use nbf_trainer::io::image::{EquirectImage, load_equirect, write_hdr};
use nbf_trainer::light::envs::{EnvSet, EnvSettings, prepare};
use nbf_trainer::light::sky::render_equirect;

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("sky-{name}"))
}

fn within(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance * b.abs()
}

/// Runs the `nbf` command, which must succeed; its stderr.
fn nbf(args: &[&str]) -> String {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nbf")).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "nbf {args:?}: {stderr}");
    stderr
}

/// Bakes the demo's small dragon on a floor at one ray per texel, at each side of
/// `sides`, into `n{side}.bake` of `dir`.
fn bake_demo_mesh(dir: &std::path::Path, sides: &[&str]) {
    let mesh = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("demo/dragon_vrip_res4.ply.gz");
    for n in sides {
        let out = dir.join(format!("n{n}.bake"));
        let (mesh, out) = (mesh.to_str().unwrap(), out.to_str().unwrap());
        nbf(&["bake", "--mesh", mesh, "--floor", "--res", n, "--rays-per-texel", "1", "--out", out]);
    }
}

/// The rows of `nbf eval`'s `results.json` in `dir`.
fn eval_rows(dir: &std::path::Path) -> Vec<serde_json::Value> {
    serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap()
}

/// Field `name` of the row of `method`.
fn field(rows: &[serde_json::Value], method: &str, name: &str) -> f64 {
    rows.iter().find(|r| r["method"] == method).unwrap_or_else(|| panic!("no row {method}"))[name].as_f64().unwrap()
}

fn settings(resolution: u32) -> EnvSettings {
    EnvSettings { resolution, rotations: 1, max_tilt_degrees: 0.0, seed: 0, sun_fraction: 0.0 }
}

#[test]
fn a_sun_smaller_than_a_texel_keeps_its_energy_into_the_environment_set() {
    let dir = scratch("energy");
    // At width 256 a pixel spans 1.4 degrees and the disc 0.53; at 1024, 0.35.
    for (elevation, width) in [(3.0, 256), (30.0, 256), (12.0, 1024), (75.0, 128)] {
        let params = SkyParams { elevation_degrees: elevation, azimuth_degrees: 37.0, ..SkyParams::default() };
        let sky = Sky::new(params).unwrap();
        let image = render_equirect(&sky, width).unwrap();
        let (total, sky_only) = (image.energy(), render_equirect(&sky.without_sun(), width).unwrap().energy());
        let sun = sky.sun().energy();
        let path = dir.join(format!("sky-{elevation}-{width}.hdr"));
        write_hdr(&image, &path).unwrap();
        let file = load_equirect(&path).unwrap().energy();
        let out = dir.join("set.envs");
        prepare(std::slice::from_ref(&path), &settings(32), &out).unwrap();
        let set = EnvSet::open(&out).unwrap().energy(0).unwrap();
        let mut direct = vec![[0.0f32; 3]; 32 * 32];
        sky.octahedral_into(32, 1, &mut direct).unwrap();
        let direct = energy(&direct, 32);
        for c in 0..3 {
            let at = format!("{} channel {c}", path.display());
            assert!(
                within(total[c] - sky_only[c], sun[c], 1e-4),
                "{at}: the disc adds {} of {}",
                total[c] - sky_only[c],
                sun[c]
            );
            assert!(within(file[c], total[c], 0.01), "{at}: the file holds {} of {}", file[c], total[c]);
            assert!(within(f64::from(set[c]), total[c], 0.01), "{at}: the set holds {} of {}", set[c], total[c]);
            assert!(within(direct[c], total[c], 0.01), "{at}: the direct map holds {} of {}", direct[c], total[c]);
        }
    }
}

/// What an engine calls every frame, one point per texel, against a 2048-wide
/// rendering resampled: the texels on the horizon take half sky and half ground.
#[test]
fn the_direct_octahedral_map_keeps_the_energy_of_a_fine_rendering() {
    for elevation in [3.0, 12.0, 30.0] {
        let sky = Sky::new(SkyParams { elevation_degrees: elevation, azimuth_degrees: 37.0, ..SkyParams::default() })
            .unwrap();
        let fine = render_equirect(&sky, 2048).unwrap().energy();
        let mut direct = vec![[0.0f32; 3]; 32 * 32];
        sky.octahedral_into(32, 1, &mut direct).unwrap();
        let direct = energy(&direct, 32);
        for c in 0..3 {
            assert!(
                within(direct[c], fine[c], 0.002),
                "elevation {elevation} channel {c}: {} of {}",
                direct[c],
                fine[c]
            );
        }
    }
}

#[test]
fn the_sun_is_where_the_parameters_put_it() {
    let sky = Sky::new(SkyParams { elevation_degrees: 20.0, azimuth_degrees: 90.0, ..SkyParams::default() }).unwrap();
    let image = render_equirect(&sky, 512).unwrap();
    let brightest = (0..image.pixels.len()).max_by(|&a, &b| image.pixels[a][1].total_cmp(&image.pixels[b][1])).unwrap();
    let (x, y) = (brightest as u32 % image.width, brightest as u32 / image.width);
    // Azimuth 90 is +Z: phi = 90 degrees, a quarter of the width; elevation 20 is
    // polar angle 70 degrees, 70/180 of the height.
    assert!(x.abs_diff(128) <= 1 && y.abs_diff(99) <= 1, "sun at pixel ({x}, {y})");
    let pixel = image.pixels[brightest];
    let sun = sky.sun().radiance;
    assert!(pixel[1] > 0.1 * sun[1], "the disc's pixel {pixel:?} against the sun's radiance {sun:?}");
}

#[test]
fn an_environment_too_bright_for_f32_is_refused_naming_the_file() {
    let dir = scratch("overflow");
    // Every pixel near RGBE's largest value: each fits in f32, the integral does not.
    let image = EquirectImage { width: 16, height: 8, pixels: vec![[1.0e38, 1.0e38, 1.0e38]; 128] };
    let path = dir.join("blinding.hdr");
    write_hdr(&image, &path).unwrap();
    let out = dir.join("set.envs");
    let error = format!("{:#}", prepare(std::slice::from_ref(&path), &settings(8), &out).unwrap_err());
    assert!(error.contains("blinding.hdr") && error.contains("energy"), "{error}");
    assert!(!out.exists(), "an environment set was written");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_nbf"))
        .args(["envs", "--res", "8", "--in"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && stderr.contains("blinding.hdr"), "{stderr}");
    assert!(!out.exists());
}

#[test]
fn a_sweep_is_a_folder_of_maps_and_one_sky_a_file() {
    let dir = scratch("sweep");
    let nbf = || std::process::Command::new(env!("CARGO_BIN_EXE_nbf"));
    let run = nbf()
        .args(["sky", "--elevations", "2,40", "--azimuths", "0,90,180", "--width", "64", "--out"])
        .arg(dir.join("sweep"))
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let mut names: Vec<String> = std::fs::read_dir(dir.join("sweep"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names.len(), 6, "{names:?}");
    assert!(names.contains(&"sky-e2-a90-t3.hdr".to_string()), "{names:?}");
    let two_into_one = nbf().args(["sky", "--elevations", "2,40", "--out"]).arg(dir.join("one.hdr")).output().unwrap();
    assert!(!two_into_one.status.success());
    assert!(String::from_utf8_lossy(&two_into_one.stderr).contains("give a folder"));
    let one =
        nbf().args(["sky", "--elevation", "5", "--width", "64", "--out"]).arg(dir.join("one.hdr")).output().unwrap();
    assert!(one.status.success(), "{}", String::from_utf8_lossy(&one.stderr));
    assert_eq!(load_equirect(&dir.join("one.hdr")).unwrap().width, 64);
    // A sweep straight into an environment set: the skies' energies, no image.
    let set = nbf()
        .args(["sky", "--elevations", "2,40", "--azimuths", "0,90,180", "--res", "16", "--out"])
        .arg(dir.join("sweep.envs"))
        .output()
        .unwrap();
    assert!(set.status.success(), "{}", String::from_utf8_lossy(&set.stderr));
    let set = EnvSet::open(&dir.join("sweep.envs")).unwrap();
    assert_eq!((set.len(), set.texels()), (6, 256));
    assert_eq!(set.info().maps[1].source, "sky-e2-a90-t3.hdr");
    for (m, elevation) in [(0, 2.0), (5, 40.0)] {
        let azimuth = [0.0, 90.0, 180.0][m % 3];
        let params = SkyParams { elevation_degrees: elevation, azimuth_degrees: azimuth, ..SkyParams::default() };
        let mut texels = vec![[0.0f32; 3]; 256];
        Sky::new(params).unwrap().octahedral_into(16, 2, &mut texels).unwrap();
        let (expected, stored) = (energy(&texels, 16), set.energy(m).unwrap());
        for c in 0..3 {
            assert!(within(f64::from(stored[c]), expected[c], 1e-5), "map {m}: {stored:?} against {expected:?}");
        }
    }
}

#[test]
fn eval_scores_a_coarser_bake_and_the_prepared_resampler_against_a_finer_bake_and_frames_the_shadow() {
    let dir = scratch("resolutions");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    bake_demo_mesh(&dir, &["8", "16"]);
    nbf(&["sky", "--elevation", "20", "--azimuth", "60", "--out", &path("sky.hdr")]);
    let n8 = format!("n8={}", path("n8.bake"));
    let other = format!("other={}", path("n16.bake"));
    nbf(&[
        "eval",
        "--scene",
        &path("n16.bake"),
        "--maps",
        &path("sky.hdr"),
        "--sh-orders",
        "--pca-k",
        "--pca-int8-k",
        "--wavelet-bytes",
        "14,2000",
        "--bake",
        &n8,
        &other,
        "--prepared-truth",
        "--frame",
        "shadow",
        "--highlight",
        "0.6",
        "--width",
        "64",
        "--height",
        "64",
        "--out",
        &path("eval"),
    ]);
    let rows = eval_rows(&dir.join("eval"));
    let rmse = |method: &str| field(&rows, method, "rmse");
    // The scene's own bake is its reference exactly; the coarser one is not, but close.
    assert_eq!(rmse("other"), 0.0);
    assert!(rmse("n8") > 0.1 && rmse("n8") < 20.0, "N = 8 against N = 16: {}", rmse("n8"));
    // The map turned by the prepared resampler: not the exact one's, and nearer it
    // than the coarser bake is to the finer.
    let prepared = rmse("the truth, maps by the prepared resampler");
    assert!(prepared > 0.0 && prepared < rmse("n8"), "prepared resampler: {prepared}, N = 8: {}", rmse("n8"));
    assert!(dir.join("eval/sky/reference.png").is_file());
    // Per-vertex wavelets: every one of the 256 coefficients kept is the truth but for
    // int8 rounding; 4 of them are far from it.
    let (whole, few) = (rmse("wavelet PRT, 256 Haar coeff. per vertex"), rmse("wavelet PRT, 4 Haar coeff. per vertex"));
    assert!(whole < 1.0 && few > 4.0 * whole, "all coefficients {whole}, 4 of them {few}");
}

#[test]
fn wavelet_prt_is_left_out_with_a_reason_where_the_side_is_not_a_power_of_two() {
    let dir = scratch("wavelet-side");
    let mesh = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("demo/dragon_vrip_res4.ply.gz");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    nbf(&[
        "bake",
        "--mesh",
        mesh.to_str().unwrap(),
        "--res",
        "12",
        "--rays-per-texel",
        "1",
        "--out",
        &path("n12.bake"),
    ]);
    nbf(&["sky", "--elevation", "20", "--out", &path("sky.hdr")]);
    let stderr = nbf(&[
        "eval",
        "--scene",
        &path("n12.bake"),
        "--maps",
        &path("sky.hdr"),
        "--sh-orders",
        "2",
        "--pca-k",
        "--pca-int8-k",
        "--width",
        "32",
        "--height",
        "32",
        "--sheet-only",
        "--out",
        &path("eval"),
    ]);
    assert!(stderr.contains("wavelet PRT left out") && stderr.contains("N = 12"), "{stderr}");
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(dir.join("eval/results.json")).unwrap()).unwrap();
    assert!(rows.iter().any(|r| r["method"] == "SH order 2 (4 coeff.)"), "{rows:?}");
    assert!(!rows.iter().any(|r| r["method"].as_str().is_some_and(|m| m.starts_with("wavelet"))), "{rows:?}");
}

#[test]
fn kept_fits_give_the_same_rows_and_are_refitted_when_the_scene_changes() {
    let dir = scratch("fits");
    let mesh = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("demo/dragon_vrip_res4.ply.gz");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let bake = |seed: &str| {
        let mesh = mesh.to_str().unwrap();
        nbf(&["bake", "--mesh", mesh, "--floor", "--res", "8", "--seed", seed, "--out", &path("scene.bake")]);
    };
    bake("0");
    nbf(&["sky", "--elevation", "30", "--azimuth", "10", "--out", &path("sky.hdr")]);
    let (scene, maps, fits) = (path("scene.bake"), path("sky.hdr"), path("fits"));
    let eval = |out: &str| {
        let stderr = nbf(&[
            "eval",
            "--scene",
            &scene,
            "--maps",
            &maps,
            "--sh-orders",
            "--pca-k",
            "3,6",
            "--pca-int8-k",
            "6",
            "--cpca",
            "2x4",
            "--scene-cpca",
            "2x3",
            "--wavelet-bytes",
            "--fits",
            &fits,
            "--width",
            "48",
            "--height",
            "48",
            "--sheet-only",
            "--out",
            &path(out),
        ]);
        let rows: Vec<serde_json::Value> =
            serde_json::from_slice(&std::fs::read(dir.join(out).join("results.json")).unwrap()).unwrap();
        let rmse: Vec<(String, f64)> =
            rows.iter().map(|r| (r["method"].to_string(), r["rmse"].as_f64().unwrap())).collect();
        (stderr.matches("the fit is kept").count(), rmse)
    };
    let (kept, first) = eval("first");
    assert_eq!(kept, 0);
    assert_eq!(first.len(), 5, "{first:?}");
    let (kept, again) = eval("again");
    assert_eq!(kept, 5, "every fit is taken from the folder");
    assert_eq!(again, first);
    // Another bake of the scene: every fit is made again.
    bake("1");
    assert_eq!(eval("rebaked").0, 0);
}

#[test]
fn the_sun_term_shades_the_sun_split_off_by_the_bakes_visibility_or_a_code() {
    let dir = scratch("sun-term");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    bake_demo_mesh(&dir, &["16", "64"]);
    nbf(&["sky", "--elevation", "20", "--azimuth", "60", "--out", &path("sky.hdr")]);
    let n16 = format!("n16={}", path("n16.bake"));
    nbf(&[
        "eval",
        "--scene",
        &path("n64.bake"),
        "--maps",
        &path("sky.hdr"),
        "--sh-orders",
        "--pca-k",
        "--pca-int8-k",
        "--wavelet-bytes",
        "--bake",
        &n16,
        "--sun-term",
        "exact,world-bands",
        "--frame",
        "shadow",
        "--width",
        "64",
        "--height",
        "64",
        "--sheet-only",
        "--out",
        &path("eval"),
    ]);
    let rows = eval_rows(&dir.join("eval"));
    let rmse = |method: &str| field(&rows, method, "rmse");
    // The bake's own texel at the sun is the truth but for the sun taken as a point at
    // the centre of what the rule split off: nearer than a 16-byte code, and than the
    // truth at a quarter of the resolution.
    let exact = rmse("the truth + sun term (the bake's visibility)");
    let code = rmse("the truth + sun term (8 bands, world)");
    assert!(exact > 0.0 && exact < 0.7 * code && exact < 0.7 * rmse("n16"), "by the bake {exact}, by a code {code}");
    assert_eq!(field(&rows, "the truth + sun term (8 bands, world)", "bytes_per_vertex"), 2.0 * 64.0 * 64.0 + 16.0);
}
