//! Bake files and environment sets: round trips, shards and merge, corruption, and
//! energy kept from HDR and EXR files.

mod common;

use nbf_trainer::io::image::load_equirect;
use nbf_trainer::io::mesh::Mesh;
use nbf_trainer::light::envs::{EnvSet, EnvSettings, prepare};
use nbf_trainer::scene::bake::merge::merge;
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::scene::bake::{Bake, BakeSettings, BakeStorage, visibility_words};

/// A test's own scratch folder, removed when the test ends, passed or failed.
fn dir(test: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("data-{test}"))
}

fn bumpy() -> Mesh {
    common::bumpy_grid(10, 0.0, 0.15, 11.0, 7.0)
}

/// Shards merge into what one bake of the whole mesh writes, byte for byte in its
/// rows: with images (2 rays per texel) and with visibility bits (one ray).
#[test]
fn shards_merge_into_the_full_bake() {
    for rays_per_texel in [2, 1] {
        shards_merge(&BakeSettings { resolution: 8, rays_per_texel, ..BakeSettings::default() });
    }
}

fn shards_merge(settings: &BakeSettings) {
    let d = dir(&format!("merge{}", settings.rays_per_texel));
    let settings = *settings;
    let mut mesh = bumpy();
    let floor = mesh.add_floor(2.0, 4);
    let total = mesh.positions.len() as u32;
    bake_to_file(&mesh, Some(floor), "bumpy", &settings, None, &d.join("full.bake")).unwrap();
    bake_to_file(&mesh, Some(floor), "bumpy", &settings, Some(40..total), &d.join("b.bake")).unwrap();
    bake_to_file(&mesh, Some(floor), "bumpy", &settings, Some(0..40), &d.join("a.bake")).unwrap();
    merge(&[d.join("b.bake"), d.join("a.bake")], &d.join("merged.bake")).unwrap();
    let (full, merged) = (Bake::open(&d.join("full.bake")).unwrap(), Bake::open(&d.join("merged.bake")).unwrap());
    assert_eq!(full.info(), merged.info());
    assert_eq!(full.stored_bytes().unwrap(), merged.stored_bytes().unwrap());
    assert_eq!(full.rows().unwrap().all(), merged.rows().unwrap().all());
    let storage = if settings.rays_per_texel == 1 { BakeStorage::Visibility } else { BakeStorage::Images };
    assert_eq!(merged.storage(), storage);
    assert_eq!(full.mesh().unwrap(), mesh);
    assert_eq!(full.info().floor_first_vertex, Some(100));
    // A missing shard, first or last, and a repeated one are refused by name.
    let err = merge(&[d.join("b.bake")], &d.join("bad.bake")).unwrap_err().to_string();
    assert!(err.contains("vertices 0..40 are in no shard") && err.contains("b.bake"), "{err}");
    let err = merge(&[d.join("a.bake")], &d.join("bad.bake")).unwrap_err().to_string();
    assert!(err.contains(&format!("vertices 40..{total} of the mesh are in no shard")), "{err}");
    std::fs::copy(d.join("a.bake"), d.join("a-again.bake")).unwrap();
    let shards = [d.join("a.bake"), d.join("b.bake"), d.join("a-again.bake")];
    let err = merge(&shards, &d.join("bad.bake")).unwrap_err().to_string();
    assert!(err.contains("duplicates") && err.contains("a-again.bake") && err.contains("vertices 0..40"), "{err}");
    let overlapping = d.join("overlap.bake");
    bake_to_file(&mesh, Some(floor), "bumpy", &settings, Some(30..total), &overlapping).unwrap();
    let err = merge(&[d.join("a.bake"), overlapping], &d.join("bad.bake")).unwrap_err().to_string();
    assert!(err.contains("overlap.bake (vertices 30..") && err.contains("overlaps"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(!d.join("bad.bake").exists() && left.iter().all(|n| !n.to_string_lossy().ends_with(".tmp")), "{left:?}");
}

#[test]
fn corrupted_and_truncated_files_are_rejected() {
    let d = dir("corrupted");
    let mesh = bumpy();
    let path = d.join("c.bake");
    bake_to_file(
        &mesh,
        None,
        "bumpy",
        &BakeSettings { resolution: 4, rays_per_texel: 1, ..Default::default() },
        None,
        &path,
    )
    .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut flipped = bytes.clone();
    let at = bytes.len() - 10;
    flipped[at] ^= 1;
    std::fs::write(d.join("flipped.bake"), &flipped).unwrap();
    let err = Bake::open(&d.join("flipped.bake")).err().unwrap().to_string();
    assert!(err.contains("checksum") && err.contains("flipped.bake"), "{err}");
    std::fs::write(d.join("cut.bake"), &bytes[..bytes.len() - 64]).unwrap();
    let err = Bake::open(&d.join("cut.bake")).err().unwrap().to_string();
    assert!(err.contains("truncated"), "{err}");
    std::fs::write(d.join("junk.bake"), b"hello").unwrap();
    assert!(Bake::open(&d.join("junk.bake")).err().unwrap().to_string().contains("not an nbf data file"));
    assert!(EnvSet::open(&path).err().unwrap().to_string().contains("not Envs"));
}

/// A bake written as `bake` holds it, with `info` and `mesh` edited: what a file
/// that passes its checksum may still say.
fn rewrite_bake(bake: &Bake, path: &std::path::Path, edit: impl FnOnce(&mut serde_json::Value, &mut Mesh)) -> String {
    use nbf_trainer::io::datafile::{ArraySpec, DataFileWriter, Dtype, Kind};
    let mut info = serde_json::to_value(bake.info()).unwrap();
    let mut mesh = bake.mesh().unwrap();
    edit(&mut info, &mut mesh);
    let (stored, rows) = bake.stored_bytes().unwrap();
    let (dtype, cols) = match bake.storage() {
        BakeStorage::Images => (Dtype::F16, bake.texels() as u64),
        BakeStorage::Visibility => (Dtype::U32, visibility_words(bake.info().settings.resolution) as u64),
    };
    let specs = vec![
        ArraySpec::new("positions", Dtype::F32, mesh.positions.len() as u64, 3),
        ArraySpec::new("normals", Dtype::F32, mesh.normals.len() as u64, 3),
        ArraySpec::new("triangles", Dtype::U32, mesh.triangles.len() as u64, 3),
        ArraySpec::new(bake.storage().array(), dtype, rows, cols),
    ];
    let mut writer = DataFileWriter::create(path, Kind::Bake, &info, specs).unwrap();
    writer.write(bytemuck::cast_slice(&mesh.positions)).unwrap();
    writer.write(bytemuck::cast_slice(&mesh.normals)).unwrap();
    writer.write(bytemuck::cast_slice(&mesh.triangles)).unwrap();
    writer.write(stored).unwrap();
    writer.finish().unwrap();
    Bake::open(path).err().map(|e| e.to_string()).unwrap_or_default()
}

/// A bake whose checksum holds but whose content contradicts itself is refused with
/// its name and the reason, before anything indexes by it.
#[test]
fn inconsistent_bakes_are_refused() {
    let d = dir("inconsistent");
    let path = d.join("consistent.bake");
    let settings = BakeSettings { resolution: 4, rays_per_texel: 1, ..Default::default() };
    bake_to_file(&bumpy(), None, "bumpy", &settings, None, &path).unwrap();
    let bake = Bake::open(&path).unwrap();
    let bad = d.join("inconsistent.bake");
    type Edit = Box<dyn FnOnce(&mut serde_json::Value, &mut Mesh)>;
    let cases: [(&str, Edit); 6] = [
        ("resolution 0 is outside 1..=1024", Box::new(|i, _| i["settings"]["resolution"] = 0.into())),
        ("visibility bits of a bake of 2 rays per texel", Box::new(|i, _| i["settings"]["rays_per_texel"] = 2.into())),
        ("resolution 70000 is outside 1..=1024", Box::new(|i, _| i["settings"]["resolution"] = 70000.into())),
        ("vertex ranges of the metadata lie outside", Box::new(|i, _| i["first_vertex"] = u32::MAX.into())),
        ("names vertex 100, of 100 vertices", Box::new(|_, m| m.triangles[3][1] = 100)),
        (
            "99 normals for 100 positions",
            Box::new(|_, m| {
                m.normals.pop();
            }),
        ),
    ];
    for (expected, edit) in cases {
        let error = rewrite_bake(&bake, &bad, edit);
        assert!(
            error.contains(expected) && error.contains("inconsistent.bake"),
            "expected {expected:?}, got {error:?}"
        );
    }
}

/// A sky with a small sun, as a 2:1 equirectangular image.
fn sky(w: u32, h: u32) -> Vec<[f32; 3]> {
    let mut px = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let v = y as f32 / h as f32;
            let sun = (x, y) == (w / 3, h / 4);
            px.push(if sun { [5000.0, 4000.0, 3000.0] } else { [1.0 - 0.5 * v, 0.8, 0.3 + v] });
        }
    }
    px
}

#[test]
fn hdr_and_exr_keep_their_energy() {
    let d = dir("hdr");
    let (w, h) = (256u32, 128u32);
    let px = sky(w, h);
    let hdr_path = d.join("sky.hdr");
    let file = std::io::BufWriter::new(std::fs::File::create(&hdr_path).unwrap());
    let rgb: Vec<image::Rgb<f32>> = px.iter().map(|p| image::Rgb(*p)).collect();
    image::codecs::hdr::HdrEncoder::new(file).encode(&rgb, w as usize, h as usize).unwrap();
    let exr_path = d.join("sky.exr");
    exr::prelude::write_rgb_file(&exr_path, w as usize, h as usize, |x, y| {
        let p = px[y * w as usize + x];
        (p[0], p[1], p[2])
    })
    .unwrap();
    for path in [hdr_path, exr_path] {
        let source = load_equirect(&path).unwrap();
        assert_eq!((source.width, source.height), (w, h));
        let out = d.join("sky.envs");
        let settings = EnvSettings { resolution: 16, rotations: 3, max_tilt_degrees: 5.0, seed: 1, sun_fraction: 0.0 };
        prepare(std::slice::from_ref(&path), &settings, &out).unwrap();
        let set = EnvSet::open(&out).unwrap();
        assert_eq!(set.len(), 3);
        let exact = source.energy();
        for m in 0..3 {
            let e = set.energy(m).unwrap();
            for c in 0..3 {
                assert!(
                    (f64::from(e[c]) - exact[c]).abs() < 0.01 * exact[c],
                    "{}: map {m}: {e:?} vs {exact:?}",
                    path.display()
                );
                let w = nbf_trainer::scene::truth::solid_angles(16);
                let sum: f64 = set.radiance_hat(m, c).unwrap().iter().zip(&w).map(|(&l, &w)| f64::from(l * w)).sum();
                assert!((sum - 1.0).abs() < 1e-4, "normalized image sums to {sum}");
            }
        }
    }
}

#[test]
#[cfg_attr(nbf_no_assets, ignore = "needs ../shared/assets, which a fresh clone lacks")]
fn real_environment_maps_keep_their_energy() {
    let Some(assets) = nbf_tests::shared_assets() else { return };
    let files = nbf_trainer::io::image::collect_files(&[assets.join("env/train"), assets.join("env/test")]).unwrap();
    assert_eq!(files.len(), 21);
    let d = dir("real-envs");
    let out = d.join("real.envs");
    let settings = EnvSettings { resolution: 32, rotations: 1, max_tilt_degrees: 0.0, seed: 0, sun_fraction: 0.0 };
    prepare(&files, &settings, &out).unwrap();
    let set = EnvSet::open(&out).unwrap();
    for (m, file) in files.iter().enumerate() {
        let exact = load_equirect(file).unwrap().energy();
        let e = set.energy(m).unwrap();
        for c in 0..3 {
            assert!((f64::from(e[c]) - exact[c]).abs() < 0.01 * exact[c], "{}: {e:?} vs {exact:?}", file.display());
        }
    }
}

#[test]
fn bad_environment_files_are_clear_errors_before_any_allocation() {
    let d = dir("bad");
    let write = |name: &str, bytes: &[u8]| {
        let path = d.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    };
    let cases = [
        (write("empty.hdr", b""), "is empty"),
        (write("empty.exr", b""), "is empty"),
        // A 25-byte header that claims 200000 x 100000 pixels (80 GB as f32 RGB).
        (write("huge.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 200000\n"), "200000x100000 pixels"),
        (write("garbage.exr", b"not an exr file at all"), "cannot read the header of OpenEXR"),
    ];
    for (path, expected) in cases {
        let message = format!("{:#}", load_equirect(&path).unwrap_err());
        assert!(message.contains(expected) && message.contains(&*path.to_string_lossy()), "{message}");
    }
    let message = format!("{:#}", load_equirect(&d).unwrap_err());
    assert!(message.contains("is a directory"), "{message}");
    // And a directory given as a bake (`--scene`): said so, not "No such device".
    let message = format!("{:#}", Bake::open(&d).err().expect("a directory is no bake"));
    assert!(message.contains("is a directory"), "{message}");
}

#[test]
fn a_blob_of_another_scene_is_refused_before_any_picture() {
    let d = dir("fingerprint");
    let mesh = bumpy();
    let settings = BakeSettings { resolution: 8, rays_per_texel: 1, ..BakeSettings::default() };
    bake_to_file(&mesh, None, "bumpy", &settings, None, &d.join("scene.bake")).unwrap();
    let scene = Bake::open(&d.join("scene.bake")).unwrap();
    // As many vertices as the scene, at other positions: another scene's blob.
    let recipe = nbf_tests::samples::SampleModel {
        resolution: 8,
        vertices: mesh.positions.len() as u32,
        positions: true,
        ..nbf_tests::samples::SampleModel::default()
    };
    let bytes = recipe.build().write().unwrap().to_vec();
    let file = d.join("other-scene.nbf");
    let methods: Vec<Box<dyn nbf_trainer::eval::method::Method>> =
        vec![Box::new(nbf_trainer::eval::blob::BlobMethod::from_file("nbf", bytes, &file))];
    let out = d.join("eval");
    let eval_settings = nbf_trainer::eval::EvalSettings {
        camera: Default::default(),
        albedo: [0.8; 3],
        highlight: 1.0,
        out: out.clone(),
        pictures: true,
        folder_per_environment: true,
    };
    let env = nbf_trainer::eval::environment::Environment::from_texels("white".into(), vec![[1.0; 3]; 64], 8);
    let err = nbf_trainer::eval::evaluate(&scene, &[env], &methods, &eval_settings).unwrap_err().to_string();
    assert!(err.contains("exported for another scene"), "{err}");
    assert!(err.contains(&*file.to_string_lossy()), "the error names the table's name, not the blob's file: {err}");
    assert!(!out.exists(), "pictures were written before the blob was refused");
}
