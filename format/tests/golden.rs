//! Golden blobs: files written by format versions 1.0 to 1.3, committed under
//! `tests/golden/`, with their decoded content beside them. Every later version of the reader must
//! decode them to exactly that content.
//!
//! To add goldens for a new format version, add recipes under a new folder and run
//! `NBF_BLESS_GOLDEN=1 cargo test -p nbf-tests --test golden`: missing files are
//! written, existing ones are never overwritten.

use std::fmt::Write as _;
use std::path::PathBuf;

use nbf_format::{AlignedBytes, Blob, ModelKind, Values};
use nbf_tests::samples::{SampleModel, WeightStorage};
use nbf_tests::workspace_root;

fn recipes_v1_0() -> Vec<(&'static str, SampleModel)> {
    let small = SampleModel {
        resolution: 2,
        latent_dim: 2,
        vertices: 3,
        encoder_hidden: vec![3],
        dpi_hidden: vec![3],
        ..SampleModel::default()
    };
    vec![
        (
            "separate_f32",
            SampleModel { weights: WeightStorage::F32, latents: WeightStorage::I8, seed: 10, ..small.clone() },
        ),
        (
            "shared_f16",
            SampleModel {
                kind: ModelKind::Shared,
                weights: WeightStorage::F16,
                latents: WeightStorage::F16,
                seed: 11,
                ..small.clone()
            },
        ),
        (
            "separate_i8_full",
            SampleModel {
                weights: WeightStorage::I8,
                latents: WeightStorage::I8,
                transfer_encoder: true,
                positions: true,
                seed: 12,
                ..small
            },
        ),
    ]
}

/// 1.1 adds the dot-product head (flag bit 0).
fn recipes_v1_1() -> Vec<(&'static str, SampleModel)> {
    let small = SampleModel {
        resolution: 2,
        latent_dim: 2,
        vertices: 3,
        encoder_hidden: vec![],
        dpi_hidden: vec![3],
        dot_product: true,
        ..SampleModel::default()
    };
    vec![(
        "separate_dot_f16",
        SampleModel { weights: WeightStorage::F16, latents: WeightStorage::I8, seed: 13, ..small },
    )]
}

/// 1.2 adds coded latents (flag bit 1, dtype u8, code widths and codebook) and a DPI
/// of no layers under the dot-product head.
fn recipes_v1_2() -> Vec<(&'static str, SampleModel)> {
    let small = SampleModel {
        resolution: 2,
        latent_dim: 6,
        vertices: 3,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        dot_product: true,
        coded: Some((2, 2)),
        ..SampleModel::default()
    };
    vec![
        ("coded_dot_only_f16", SampleModel { weights: WeightStorage::F16, seed: 14, ..small.clone() }),
        (
            "coded_dpi_f32",
            SampleModel { weights: WeightStorage::F32, dpi_hidden: vec![3], coded: Some((1, 3)), seed: 15, ..small },
        ),
    ]
}

/// 1.3 adds the feature head (flag bit 2): the DPI reads `z_T` alone, the light
/// latent weighs its features.
fn recipes_v1_3() -> Vec<(&'static str, SampleModel)> {
    let small = SampleModel {
        resolution: 2,
        latent_dim: 3,
        vertices: 3,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        feature_head: Some(4),
        ..SampleModel::default()
    };
    vec![
        (
            "features_i8_f16",
            SampleModel { weights: WeightStorage::F16, latents: WeightStorage::I8, seed: 16, ..small.clone() },
        ),
        (
            "features_coded_f32",
            SampleModel {
                weights: WeightStorage::F32,
                dpi_hidden: vec![3],
                latent_dim: 4,
                coded: Some((2, 2)),
                seed: 17,
                ..small
            },
        ),
    ]
}

/// 1.4 adds the wavelet light encoder (flag bit 3): the first light encoder layer
/// reads tiled Haar coefficients at a support of 2 blocks.
fn recipes_v1_4() -> Vec<(&'static str, SampleModel)> {
    vec![(
        "wavelet_i8_f32",
        SampleModel {
            resolution: 4,
            latent_dim: 4,
            vertices: 3,
            encoder_hidden: vec![],
            dpi_hidden: vec![],
            dot_product: true,
            weights: WeightStorage::I8,
            latents: WeightStorage::F32,
            wavelet: Some((2, 5)),
            seed: 19,
            ..SampleModel::default()
        },
    )]
}

/// The decoded content of a blob, as text: header, metadata, every section and value.
/// One line: every row of a matrix as the reader decodes it.
fn dump_rows(
    out: &mut String,
    name: &str,
    rows: usize,
    cols: usize,
    row_into: impl Fn(usize, &mut [f32]) -> Option<()>,
) {
    let mut row = vec![0.0; cols];
    write!(out, "dequantized {name}:").unwrap();
    for r in 0..rows {
        row_into(r, &mut row).unwrap();
        row.iter().for_each(|x| write!(out, " {x:?}").unwrap());
    }
    writeln!(out).unwrap();
}

fn describe(blob: &Blob<'_>) -> String {
    let mut out = String::new();
    let h = blob.container().header();
    writeln!(out, "version {}.{} flags {:#x} length {}", h.major, h.minor, h.flags, h.total_len).unwrap();
    writeln!(out, "metadata {:?}", blob.metadata()).unwrap();
    for s in blob.container().sections() {
        let i = &s.info;
        write!(
            out,
            "section {} {} shape {:?} offset {}:",
            i.key,
            i.dtype.name(),
            &i.shape[..usize::from(i.rank)],
            i.offset
        )
        .unwrap();
        match s.values().unwrap() {
            Values::F32(v) => v.iter().for_each(|x| write!(out, " {x:?}").unwrap()),
            Values::F16(v) => v.iter().for_each(|x| write!(out, " {:?}", x.to_f32()).unwrap()),
            Values::I8(v) => v.iter().for_each(|x| write!(out, " {x}").unwrap()),
            Values::U8(v) => v.iter().for_each(|x| write!(out, " {x}").unwrap()),
            Values::U16(v) => v.iter().for_each(|x| write!(out, " {x}").unwrap()),
            Values::U32(v) => v.iter().for_each(|x| write!(out, " {x}").unwrap()),
        }
        writeln!(out).unwrap();
    }
    let latents = blob.latents();
    dump_rows(&mut out, "latents", latents.rows(), latents.cols(), |r, row| latents.row_into(r, row));
    if let Some(l) = blob.dpi().first() {
        dump_rows(&mut out, "dpi.weight[0]", l.weight.rows, l.weight.cols, |r, row| l.weight.row_into(r, row));
    }
    out
}

fn golden_dir(version: &str) -> PathBuf {
    workspace_root().join("tests/golden").join(version)
}

#[test]
fn golden_blobs_decode_to_their_committed_content() {
    let bless = std::env::var_os("NBF_BLESS_GOLDEN").is_some();
    let versions = [
        ("v1.0", recipes_v1_0()),
        ("v1.1", recipes_v1_1()),
        ("v1.2", recipes_v1_2()),
        ("v1.3", recipes_v1_3()),
        ("v1.4", recipes_v1_4()),
    ];
    for (version, recipes) in versions {
        let dir = golden_dir(version);
        for (name, recipe) in recipes {
            let blob_path = dir.join(format!("{name}.nbf"));
            let expected_path = dir.join(format!("{name}.expected.txt"));
            if bless && !blob_path.exists() {
                std::fs::create_dir_all(&dir).unwrap();
                let bytes = recipe.build().write().unwrap();
                std::fs::write(&blob_path, &*bytes).unwrap();
                std::fs::write(&expected_path, describe(&Blob::parse(&bytes).unwrap())).unwrap();
            }
            let bytes = AlignedBytes::read(&blob_path).unwrap_or_else(|e| {
                panic!("{}: {e} (golden blobs are committed; see this file's doc)", blob_path.display())
            });
            let blob = Blob::parse(&bytes).unwrap_or_else(|e| panic!("{}: {e}", blob_path.display()));
            let expected = std::fs::read_to_string(&expected_path).unwrap();
            assert_eq!(describe(&blob), expected, "{} decodes differently", blob_path.display());
            assert_eq!(
                blob.dpi_head().adds_dot_product(),
                matches!(version, "v1.1" | "v1.2" | "v1.4"),
                "{name}: the dot-product flag"
            );
            let feature_head = matches!(blob.dpi_head(), nbf_format::DpiHead::FeatureHead(_));
            assert_eq!(feature_head, version == "v1.3", "{name}: the feature-head flag");
            assert_eq!(blob.shape().minor().to_string(), version[3..], "{name}: the shape's minor");
            assert_eq!(blob.light_support().is_some(), version == "v1.4", "{name}: the wavelet flag");
            assert_eq!(
                blob.container().header().minor.to_string(),
                version[3..],
                "{name}: the lowest minor that holds it"
            );
            // Not a compatibility rule (a later minor may write differently) but, while
            // the writer stays at 1.4, a change in its output is a format change to
            // look at: a blob without newer features is still written as before, byte for byte.
            assert_eq!(&*recipe.build().write().unwrap(), &*bytes, "the writer's output for {name} changed");
        }
    }
}
