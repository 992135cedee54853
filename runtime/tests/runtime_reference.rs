//! The runtime's optimized paths (every kernel this CPU has, every weight dtype) agree
//! with the plain reference forward pass on random networks of many shapes.
//!
//! Tolerance, on y (radiance divided by albedo / pi * E): relative 1e-3 against the
//! reference run on the same stored weights, for every dtype (the kernels compute in
//! f32; f16 and i8 weights are dequantized exactly as the format defines).
//! Int8 weights against the f32 network they were quantized from: see
//! `int8_weights_stay_within_the_stated_bound`.

use nbf_format::{Activation, Blob};
use nbf_runtime::{Error, Kernel, Model, Scratch};
use nbf_tests::reference;
use nbf_tests::samples::{SampleModel, WeightStorage};

const ALBEDO: [f32; 3] = [0.8, 0.7, 0.6];

fn relative_error(got: [f32; 3], want: [f64; 3], scale: [f64; 3]) -> f64 {
    (0..3).map(|c| (f64::from(got[c]) - want[c]).abs() / scale[c].max(1e-12)).fold(0.0, f64::max)
}

/// Max relative error on y between each available kernel and the reference.
fn check(recipe: &SampleModel, tolerance: f64) {
    let bytes = recipe.build().write().unwrap();
    let blob = Blob::parse(&bytes).unwrap();
    let model = Model::parse(&bytes).unwrap();
    let env = reference::test_environment(recipe.resolution, recipe.seed);
    let (energy, _) = reference::encode_light(&blob, &env);
    let want = reference::shade(&blob, &env, ALBEDO);
    let light = model.encode_light(&env).unwrap();
    // y scale: radiance of y = 1, so errors read as relative errors of y in [0, 1].
    let scale: [f64; 3] = std::array::from_fn(|c| f64::from(ALBEDO[c]) / std::f64::consts::PI * energy[c]);
    for kernel in Kernel::ALL.into_iter().filter(|k| k.is_available()) {
        let mut scratch = Scratch::with_kernel(kernel).unwrap();
        let mut got = vec![[0.0f32; 3]; recipe.vertices as usize];
        model.shade_with(&mut scratch, &light, 0, ALBEDO, &mut got).unwrap();
        for (v, (&g, &w)) in got.iter().zip(&want).enumerate() {
            let y_error = relative_error(g, w, scale);
            let relative = relative_error(g, w, w.map(|x| x.abs()));
            assert!(
                y_error < tolerance && (relative < tolerance || y_error < tolerance * 0.1),
                "{kernel:?} {recipe:?}: vertex {v}: {g:?} vs {w:?} (y error {y_error:e}, relative {relative:e})"
            );
        }
    }
}

#[test]
fn every_kernel_and_dtype_matches_the_reference_on_many_shapes() {
    let mut seed = 0;
    for d in [16u32, 32, 64, 128] {
        for (widths, activation) in [
            (vec![32], Activation::LeakyRelu(0.01)),
            (vec![64, 64], Activation::Relu),
            (vec![128, 96, 64], Activation::Tanh),
            (vec![256, 128, 256, 33], Activation::Softplus),
        ] {
            for weights in WeightStorage::ALL {
                seed += 1;
                let recipe = SampleModel {
                    resolution: 8,
                    latent_dim: d,
                    vertices: 37,
                    encoder_hidden: vec![48],
                    dpi_hidden: widths.clone(),
                    weights,
                    latents: WeightStorage::ALL[seed as usize % 3],
                    hidden_activation: activation,
                    seed,
                    ..SampleModel::default()
                };
                check(&recipe, 1e-3);
            }
        }
    }
}

#[test]
fn the_dot_product_head_matches_the_reference() {
    for (seed, weights) in (40..).zip(WeightStorage::ALL) {
        for d in [3u32, 16, 64] {
            let recipe = SampleModel {
                resolution: 8,
                latent_dim: d,
                vertices: 21,
                encoder_hidden: vec![],
                dpi_hidden: vec![32],
                weights,
                dot_product: true,
                seed,
                ..SampleModel::default()
            };
            let bytes = recipe.build().write().unwrap();
            assert_eq!(bytes[10], 1, "a blob with the dot product is format 1.1");
            check(&recipe, 1e-3);
        }
    }
}

/// Format 1.3: the feature head, with int8, f16 and coded latents, one and two layers,
/// every weight dtype: the network of z_T once per vertex, weighed by the light.
#[test]
fn the_feature_head_matches_the_reference() {
    for (seed, weights) in (80..).zip(WeightStorage::ALL) {
        for (d, dpi_hidden, features, coded) in [
            (4u32, vec![], 5u32, None),
            (64, vec![], 256, None),
            (64, vec![96], 128, None),
            (32, vec![], 48, Some((2, 24))),
        ] {
            let recipe = SampleModel {
                resolution: 8,
                latent_dim: d,
                vertices: 37,
                encoder_hidden: vec![],
                dpi_hidden,
                weights,
                latents: WeightStorage::ALL[seed as usize % 3],
                feature_head: Some(features),
                coded,
                seed,
                ..SampleModel::default()
            };
            let bytes = recipe.build().write().unwrap();
            assert_eq!(bytes[10], 3, "a feature head is format 1.3");
            assert_eq!(Model::parse(&bytes).unwrap().head(), nbf_runtime::format::DpiHead::FeatureHead(()));
            check(&recipe, 1e-3);
        }
    }
}

/// Format 1.2: coded latents (1, 2 and 4 clusters, records of 8 to 64 bytes), with no
/// DPI layers (y = z_L . z_T, the fast path) and with a DPI network (decoded rows).
#[test]
fn coded_latents_match_the_reference_with_and_without_a_dpi() {
    for (seed, (clusters, record_len, d)) in (60..).zip([(1, 8, 12), (2, 64, 96), (4, 64, 240), (4, 20, 64)]) {
        for dpi_hidden in [vec![], vec![16]] {
            let recipe = SampleModel {
                resolution: 8,
                latent_dim: d,
                vertices: 41,
                encoder_hidden: vec![],
                dpi_hidden,
                dot_product: true,
                coded: Some((clusters, record_len)),
                seed,
                ..SampleModel::default()
            };
            let bytes = recipe.build().write().unwrap();
            assert_eq!(bytes[10], 2, "coded latents are format 1.2");
            assert_eq!(
                Model::parse(&bytes).unwrap().head() == nbf_runtime::format::DpiHead::DotProduct,
                recipe.dpi_hidden.is_empty()
            );
            check(&recipe, 1e-3);
        }
    }
}

#[test]
fn a_single_layer_dpi_and_odd_sizes_work() {
    for (vertices, dpi_hidden) in [(1, vec![]), (16, vec![5]), (17, vec![7, 3]), (100, vec![])] {
        let recipe =
            SampleModel { resolution: 5, latent_dim: 3, vertices, dpi_hidden, seed: 99, ..SampleModel::default() };
        check(&recipe, 1e-3);
    }
}

/// Int8 weights (per output channel, symmetric) against the f32 network they come
/// from: the stated bound is 2% of the y scale on these random networks (D = 64,
/// widths 128): each weight moves by at most half a step, scale/254 of its row's
/// largest weight, and errors add up over layers.
#[test]
fn int8_weights_stay_within_the_stated_bound() {
    let base = SampleModel {
        resolution: 8,
        latent_dim: 64,
        vertices: 64,
        encoder_hidden: vec![64],
        dpi_hidden: vec![128, 128],
        latents: WeightStorage::F32,
        seed: 5,
        ..SampleModel::default()
    };
    let shade = |weights| {
        let bytes = SampleModel { weights, ..base.clone() }.build().write().unwrap();
        let model = Model::parse(&bytes).unwrap();
        let env = reference::test_environment(8, 5);
        let light = model.encode_light(&env).unwrap();
        let mut out = vec![[0.0f32; 3]; 64];
        model.shade(&light, 0, [1.0; 3], &mut out).unwrap();
        (out, light.energy())
    };
    let (exact, energy) = shade(WeightStorage::F32);
    let (quantized, _) = shade(WeightStorage::I8);
    let mut worst = 0.0f64;
    for (a, b) in exact.iter().zip(&quantized) {
        for c in 0..3 {
            let scale = f64::from(energy[c]) / std::f64::consts::PI;
            worst = worst.max(f64::from((a[c] - b[c]).abs()) / scale);
        }
    }
    assert!(worst < 0.02, "int8 weights moved y by {worst}");
    assert!(worst > 0.0, "int8 weights changed nothing: the test would not notice a broken quantizer");
}

#[test]
fn bad_arguments_are_errors() {
    let bytes = SampleModel { vertices: 10, ..SampleModel::default() }.build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let env = reference::test_environment(4, 1);
    assert_eq!(model.encode_light(&env[..15]).unwrap_err(), Error::WrongLength { expected: 16, actual: 15 });
    let mut nan = env.clone();
    nan[3][1] = f32::NAN;
    assert_eq!(model.encode_light(&nan).unwrap_err(), Error::NonFiniteTexel { index: 3 });
    let light = model.encode_light(&env).unwrap();
    let mut out = vec![[0.0f32; 3]; 4];
    assert!(model.shade(&light, 6, [1.0; 3], &mut out).is_ok());
    assert!(matches!(model.shade(&light, 7, [1.0; 3], &mut out), Err(Error::VertexRange { first: 7, count: 4, .. })));
    assert!(matches!(model.shade(&light, u32::MAX, [1.0; 3], &mut out), Err(Error::VertexRange { .. })));
    let other = SampleModel { vertices: 10, seed: 2, ..SampleModel::default() }.build().write().unwrap();
    let other = Model::parse(&other).unwrap();
    assert_eq!(other.shade(&light, 0, [1.0; 3], &mut out).unwrap_err(), Error::LightMismatch);
    let wide = SampleModel { dpi_hidden: vec![300], ..SampleModel::default() }.build().write().unwrap();
    assert!(matches!(Model::parse(&wide), Err(Error::Unsupported { .. })));
    assert!(matches!(Model::parse(&bytes[..100]), Err(Error::Format(_))));
}

#[test]
fn negative_radiance_counts_as_zero() {
    let bytes = SampleModel::default().build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let env = reference::test_environment(4, 3);
    let mut negative = env.clone();
    negative[0] = [-1.0, -2.0, -3.0];
    let mut zero = env.clone();
    zero[0] = [0.0; 3];
    assert_eq!(model.encode_light(&negative).unwrap().energy(), model.encode_light(&zero).unwrap().energy());
}

/// Format 1.4: a wavelet light encoder (tiled Haar coefficients at each block's
/// support) against the reference, for maps of one tile and of many, one block and
/// several, a hidden layer after it or none, every weight dtype.
#[test]
fn the_wavelet_light_encoder_matches_the_reference() {
    for (seed, weights) in (120..).zip(WeightStorage::ALL) {
        for (resolution, latent_dim, encoder_hidden, blocks, per_block, coded) in [
            (4u32, 4u32, vec![], 1u32, 16u32, None),
            (8, 8, vec![], 2, 20, None),
            (64, 16, vec![], 4, 300, Some((4, 8))),
            (64, 8, vec![16], 16, 40, None),
        ] {
            let recipe = SampleModel {
                resolution,
                latent_dim,
                vertices: 19,
                encoder_hidden,
                dpi_hidden: vec![],
                dot_product: true,
                weights,
                coded,
                wavelet: Some((blocks, per_block)),
                seed,
                ..SampleModel::default()
            };
            let bytes = recipe.build().write().unwrap();
            assert_eq!(bytes[10], 4, "a blob with a wavelet light encoder is format 1.4");
            check(&recipe, 1e-3);
        }
    }
}

/// FORMAT.md's worked example of the wavelet light encoder: the golden 1.4 blob lit
/// at one texel gives the light latent the document derives by hand.
#[test]
fn the_wavelet_example_of_format_md_holds() {
    let path = nbf_tests::workspace_root().join("tests/golden/v1.4/wavelet_i8_f32.nbf");
    let bytes = nbf_format::AlignedBytes::read(&path).unwrap();
    let model = Model::parse(&bytes).unwrap();
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [1.0; 3];
    let light = model.encode_light(&env).unwrap();
    for (got, want) in light.latent(0).iter().zip([-3.127503f32, -1.302447, 0.176277, 1.225741]) {
        assert!((got - want).abs() < 1e-5, "{:?}", light.latent(0));
    }
}
