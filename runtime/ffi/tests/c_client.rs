//! A C program (`examples/client.c`), compiled with the system C compiler and linked
//! against the staticlib, shades a blob; its output equals the Rust API's bit for bit,
//! on the main thread and on a thread with a 32 KB stack.

use std::path::{Path, PathBuf};
use std::process::Command;

use nbf_runtime::{Model, TableEntry};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

/// The staticlib cargo built for this test run, beside this test's executable.
fn staticlib() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    [deps.join("libnbf_ffi.a"), deps.parent().unwrap().join("libnbf_ffi.a")]
        .into_iter()
        .find(|p| p.exists())
        .expect("libnbf_ffi.a is built with the nbf-ffi crate")
}

fn compile(dir: &Path) -> PathBuf {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let exe = dir.join("client");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let output = Command::new(&cc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-I"])
        .arg(crate_dir.join("include"))
        .arg(crate_dir.join("examples/client.c"))
        .arg(staticlib())
        .args(["-lpthread", "-ldl", "-lm", "-o"])
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C compiler {cc}: {e}"));
    assert!(output.status.success(), "C compile failed:\n{}", String::from_utf8_lossy(&output.stderr));
    exe
}

#[test]
fn c_client_matches_the_rust_api_bit_for_bit() {
    let dir = nbf_tests::ScratchDir::new("c-client");
    let exe = compile(&dir);
    // The neural recipe's feature head (format 1.3), its light D + H + 1 wide; last,
    // nbf's recipe: coded latents, which nbf_shade shades by the light's table.
    let cases = [
        (WeightStorage::F32, "separate", None, false),
        (WeightStorage::I8, "separate", None, false),
        (WeightStorage::F16, "shared", None, false),
        (WeightStorage::F16, "separate", Some(96), false),
        (WeightStorage::F16, "separate", None, true),
    ];
    for (weights, kind, feature_head, coded) in cases {
        let recipe = SampleModel {
            resolution: 8,
            latent_dim: 32,
            vertices: 203,
            dpi_hidden: if feature_head.is_some() || coded { vec![] } else { vec![64, 64] },
            dot_product: coded,
            coded: coded.then_some((4, 64)),
            feature_head,
            weights,
            kind: if kind == "shared" { nbf_format::ModelKind::Shared } else { nbf_format::ModelKind::Separate },
            ..SampleModel::default()
        };
        let blob = recipe.build().write().unwrap();
        let env = test_environment(8, 7);
        let (blob_path, env_path, out_path) = (dir.join("model.nbf"), dir.join("env.bin"), dir.join("out.bin"));
        std::fs::write(&blob_path, &*blob).unwrap();
        std::fs::write(&env_path, env.iter().flatten().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
        let run = Command::new(&exe).args([&blob_path, &env_path, &out_path]).output().unwrap();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(run.status.success(), "client failed:\n{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
        assert!(stdout.contains(&format!("203 vertices, 8x8 octahedral map, D = 32, {kind}")), "{stdout}");
        assert!(stdout.contains("corrupted blob: invalid blob: checksum mismatch"), "{stdout}");
        assert!(stdout.contains("the same on a 32 KB stack"), "{stdout}");

        let model = Model::parse(&blob).unwrap();
        let light = model.encode_light(&env).unwrap();
        let mut expected = vec![[0.0f32; 3]; 203];
        let mut entries = vec![TableEntry::default(); model.light_table_len()];
        if coded {
            let table = model.light_table(&light, &mut entries).unwrap();
            model.shade_table(&table, 0, [0.8; 3], &mut expected).unwrap();
        } else {
            model.shade(&light, 0, [0.8; 3], &mut expected).unwrap();
        }
        let got: Vec<u32> = std::fs::read(&out_path)
            .unwrap()
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        let want: Vec<u32> = expected.iter().flatten().map(|x| x.to_bits()).collect();
        assert_eq!(got, want, "{weights:?}: C output differs from the Rust API");
    }
    std::fs::remove_dir_all(&dir).ok();
}
