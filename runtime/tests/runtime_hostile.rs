//! The runtime under hostile but valid input and engine threads: parsing, encoding
//! and shading run on a 32 KB stack (optimized; 256 KB unoptimized), and no call returns Ok with NaN or infinity in
//! its output.

use nbf_runtime::format::DpiHead;
use nbf_runtime::resample::{Equirect, resample_equirect};
use nbf_runtime::{Error, Light, Model, Scratch, TableEntry};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

/// Engines' smallest worker stacks (Rust's own default is 2 MB): the bound of
/// optimized builds, which engines ship. An unoptimized build (the fast tier's
/// `cargo test -p nbf-runtime`) keeps every temporary in its own stack slot and gets
/// 8 times as much.
const SMALL_STACK: usize = if cfg!(debug_assertions) { 256 * 1024 } else { 32 * 1024 };

fn dpi_recipe() -> SampleModel {
    SampleModel {
        resolution: 8,
        latent_dim: 32,
        vertices: 203,
        dpi_hidden: vec![64, 64],
        weights: WeightStorage::F16,
        ..SampleModel::default()
    }
}

fn dot_product_recipe() -> SampleModel {
    SampleModel {
        resolution: 8,
        latent_dim: 64,
        vertices: 203,
        dpi_hidden: vec![],
        coded: Some((4, 64)),
        ..SampleModel::default()
    }
}

/// The neural recipe's shape (1.3): int8 latents, a feature head of the widest layer.
fn feature_head_recipe() -> SampleModel {
    SampleModel {
        resolution: 8,
        latent_dim: 64,
        vertices: 203,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        feature_head: Some(256),
        weights: WeightStorage::F16,
        ..SampleModel::default()
    }
}

/// nbf's coded recipe at 128 within its budget (1.4): the light's projection on a
/// tiled Haar support per cluster.
fn wavelet_recipe() -> SampleModel {
    SampleModel { wavelet: Some((4, 40)), weights: WeightStorage::F16, ..dot_product_recipe() }
}

fn on_small_stack<T: Send>(body: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| std::thread::Builder::new().stack_size(SMALL_STACK).spawn_scoped(s, body).unwrap().join())
        .expect("the call overflowed a small stack")
}

#[test]
fn parse_encode_and_shade_run_on_a_32_kb_stack() {
    for recipe in [dpi_recipe(), dot_product_recipe(), feature_head_recipe(), wavelet_recipe()] {
        let blob = recipe.build().write().unwrap();
        let env = test_environment(8, 3);
        // The reference, on this thread's large stack.
        let model = Model::parse(&blob).unwrap();
        let mut expected = vec![[0.0f32; 3]; 203];
        model.shade(&model.encode_light(&env).unwrap(), 0, [0.8; 3], &mut expected).unwrap();

        let mut scratch = Box::new(Scratch::new());
        let mut light = Box::new(Light::new());
        let got = on_small_stack(|| {
            let model = Model::parse(&blob).unwrap();
            model.encode_light_into(&env, &mut scratch, &mut light).unwrap();
            let mut out = vec![[0.0f32; 3]; 203];
            model.shade_with(&mut scratch, &light, 0, [0.8; 3], &mut out).unwrap();
            if model.head() == DpiHead::DotProduct {
                let mut again = vec![[0.0f32; 3]; 203];
                model.shade(&light, 0, [0.8; 3], &mut again).unwrap();
                assert_eq!(again, out, "Model::shade without a DPI network needs no scratch");
                let mut entries = vec![TableEntry::default(); model.light_table_len()];
                let table = model.light_table(&light, &mut entries).unwrap();
                model.shade_table(&table, 0, [0.8; 3], &mut again).unwrap();
                let peak = out.iter().flatten().fold(0.0f32, |m, x| m.max(x.abs()));
                assert!(again.iter().flatten().zip(out.iter().flatten()).all(|(a, b)| (a - b).abs() <= 1e-5 * peak));
            }
            out
        });
        assert_eq!(got, expected);
    }
}

#[test]
fn an_environment_whose_energy_overflows_is_refused() {
    let blob = dpi_recipe().build().write().unwrap();
    let model = Model::parse(&blob).unwrap();
    for env in [vec![[f32::MAX / 2.0; 3]; 64], {
        let mut one = vec![[0.0f32; 3]; 64];
        one[5] = [f32::MAX, 0.0, 0.0];
        one
    }] {
        // The texel 5's solid angle is below 1, so one texel at FLT_MAX may still fit.
        match model.encode_light(&env) {
            Err(Error::Overflow { .. }) => {}
            Ok(light) => assert!(light.energy().iter().all(|e| e.is_finite())),
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    assert!(matches!(model.encode_light(&vec![[f32::MAX / 2.0; 3]; 64]), Err(Error::Overflow { .. })));
    // Resampling an image at FLT_MAX refuses it, instead of writing infinite texels.
    let pixels = vec![[f32::MAX; 3]; 32 * 16];
    let mut out = vec![[0.0f32; 3]; 64];
    let e = resample_equirect(&Equirect { width: 32, height: 16, pixels: &pixels }, glam::Quat::IDENTITY, 8, &mut out);
    assert!(matches!(e, Err(Error::Overflow { .. })), "{e:?}");
}

#[test]
fn albedo_must_be_finite_and_not_negative() {
    let blob = dpi_recipe().build().write().unwrap();
    let model = Model::parse(&blob).unwrap();
    let light = model.encode_light(&test_environment(8, 1)).unwrap();
    let mut out = [[0.0f32; 3]; 4];
    for albedo in [[f32::NAN, 0.5, 0.5], [0.5, f32::INFINITY, 0.5], [0.5, 0.5, -1.0]] {
        assert!(matches!(model.shade(&light, 0, albedo, &mut out), Err(Error::OutOfRange { .. })), "{albedo:?}");
    }
    model.shade(&light, 0, [0.0, 0.5, 1e30], &mut out).unwrap();
}

#[test]
fn weights_that_overflow_give_an_error_not_nan_or_infinity() {
    // A bias the reader accepts (finite) but that overflows the next layer's sums.
    for at in [0, 1] {
        let mut buf = dpi_recipe().build();
        let DpiHead::Network(layers) = &mut buf.dpi else { panic!("the recipe has a DPI network") };
        layers[at].bias.iter_mut().for_each(|b| *b = 3.4e38);
        let blob = buf.write().unwrap();
        let model = Model::parse(&blob).unwrap();
        let mut out = vec![[0.0f32; 3]; 203];
        let result = model.encode_light(&test_environment(8, 2)).and_then(|l| model.shade(&l, 0, [0.8; 3], &mut out));
        match result {
            Err(Error::Overflow { .. }) => {}
            // Later sums may cancel to a finite result: then it is a correct one.
            Ok(()) if at > 0 => assert!(out.iter().flatten().all(|v| v.is_finite()), "Ok with a non-finite radiance"),
            other => panic!("layer {at}: {other:?}"),
        }
    }
}

#[test]
fn a_light_is_bound_to_its_parse_not_to_equal_bytes() {
    let blob = dpi_recipe().build().write().unwrap();
    let (first, second) = (Model::parse(&blob).unwrap(), Model::parse(&blob).unwrap());
    let light = first.encode_light(&test_environment(8, 1)).unwrap();
    let mut out = [[0.0f32; 3]; 4];
    first.shade(&light, 0, [0.8; 3], &mut out).unwrap();
    assert_eq!(second.shade(&light, 0, [0.8; 3], &mut out), Err(Error::LightMismatch));
    assert_eq!(first.clone().shade(&light, 0, [0.8; 3], &mut out), Ok(()), "a clone is the same parse");
    assert_eq!(first.shade(&Light::new(), 0, [0.8; 3], &mut out), Err(Error::LightMismatch), "an empty light");
}

/// One scratch through models of other resolutions, with shading between: every
/// light is the one a fresh scratch gives, bit for bit (the solid angles' table the
/// scratch keeps is made again whenever it no longer holds).
#[test]
fn a_scratch_kept_across_models_and_shading_gives_what_a_fresh_one_gives() {
    let blobs: Vec<_> = [
        dpi_recipe(),
        SampleModel { resolution: 16, ..wavelet_recipe() },
        wavelet_recipe(),
        SampleModel { resolution: 16, ..dot_product_recipe() },
    ]
    .iter()
    .map(|r| r.build().write().unwrap())
    .collect();
    let models: Vec<Model<'_>> = blobs.iter().map(|b| Model::parse(b).unwrap()).collect();
    let mut scratch = Box::new(Scratch::new());
    let mut light = Box::new(Light::new());
    let mut out = vec![[0.0f32; 3]; 203];
    for step in [1, 1, 2, 0, 2, 3, 3, 0, 1] {
        let model = &models[step];
        let env = test_environment(model.resolution(), step as u64);
        model.encode_light_into(&env, &mut scratch, &mut light).unwrap();
        let fresh = model.encode_light(&env).unwrap();
        let bytes = |l: &Light| bytemuck::bytes_of(&model.gpu_light(l).unwrap()).to_vec();
        assert_eq!(bytes(&light), bytes(&fresh), "step with model {step}");
        assert_eq!(light.energy(), fresh.energy());
        if model.head() != DpiHead::DotProduct {
            model.shade_with(&mut scratch, &light, 0, [0.8; 3], &mut out).unwrap();
        }
    }
}

/// The sizes the docs give for the working memory and the light (about 110 KB and
/// 15 KB, in nbf.h too) are the types' own, in KB of 1,000 bytes.
#[test]
fn the_scratch_and_the_light_are_the_sizes_the_docs_give() {
    let kb = |bytes: usize| bytes / 1000;
    assert_eq!(kb(std::mem::size_of::<Scratch>()), 110, "{} bytes", std::mem::size_of::<Scratch>());
    assert_eq!(kb(std::mem::size_of::<Light>()), 15, "{} bytes", std::mem::size_of::<Light>());
}
