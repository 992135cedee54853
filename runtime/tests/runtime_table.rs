//! Coded latents shaded by table lookup (`Model::light_table`, `Model::shade_table`)
//! give `Model::shade`'s radiance up to f32 rounding, for every cluster count and
//! record length the format allows, and refuse tables that belong elsewhere; shading
//! on many threads (`Model::shade_parallel`) equals one thread bit for bit.

use nbf_runtime::{Error, Lighting, Model, TableEntry};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

const VERTICES: u32 = 3000;

fn coded(clusters: u32, record_len: u32, seed: u64) -> SampleModel {
    SampleModel {
        resolution: 8,
        latent_dim: 96,
        vertices: VERTICES,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        dot_product: true,
        weights: WeightStorage::F16,
        coded: Some((clusters, record_len)),
        seed,
        ..SampleModel::default()
    }
}

/// Largest difference against the largest value, over every channel.
fn relative_difference(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    let peak = a.iter().flatten().fold(0.0f32, |m, x| m.max(x.abs()));
    let worst = a.iter().flatten().zip(b.iter().flatten()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    worst / peak
}

#[test]
fn tables_give_the_decoded_radiance() {
    // 64 bytes is the recipe's record (the fast path); 3, 17 and 100 bytes take the
    // padded path short of 64 and the checked path past it.
    for (seed, (clusters, record_len)) in
        [(1, 3), (1, 64), (2, 17), (4, 64), (8, 64), (16, 64), (2, 100), (4, 100)].into_iter().enumerate()
    {
        let bytes = coded(clusters, record_len, seed as u64).build().write().unwrap();
        let model = Model::parse(&bytes).unwrap();
        let light = model.encode_light(&test_environment(8, seed as u64)).unwrap();
        let mut entries = vec![TableEntry::default(); model.light_table_len()];
        assert!(!entries.is_empty());
        let table = model.light_table(&light, &mut entries).unwrap();
        assert_eq!(table.energy(), light.energy());
        let mut decoded = vec![[0.0f32; 3]; VERTICES as usize];
        model.shade(&light, 0, [0.8, 0.5, 0.3], &mut decoded).unwrap();
        let mut looked_up = vec![[0.0f32; 3]; VERTICES as usize];
        model.shade_table(&table, 0, [0.8, 0.5, 0.3], &mut looked_up).unwrap();
        let difference = relative_difference(&decoded, &looked_up);
        assert!(difference < 1e-5, "{clusters} clusters, {record_len}-byte records: {difference:e}");
        // A range that starts mid-way shades the same vertices.
        let mut part = vec![[0.0f32; 3]; 101];
        model.shade_table(&table, 1234, [0.8, 0.5, 0.3], &mut part).unwrap();
        assert_eq!(part, looked_up[1234..1335]);
    }
}

#[test]
fn tables_that_belong_elsewhere_are_refused() {
    let bytes = coded(4, 64, 7).build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(8, 1)).unwrap();
    let len = model.light_table_len();
    let mut short = vec![TableEntry::default(); len - 1];
    assert_eq!(
        model.light_table(&light, &mut short).unwrap_err(),
        Error::WrongLength { expected: len, actual: len - 1 }
    );

    let mut entries = vec![TableEntry::default(); len];
    let table = model.light_table(&light, &mut entries).unwrap();
    let mut out = vec![[0.0f32; 3]; 10];
    // Another parse of the same bytes: its lights and tables are its own.
    let again = Model::parse(&bytes).unwrap();
    assert_eq!(again.shade_table(&table, 0, [0.8; 3], &mut out).unwrap_err(), Error::LightMismatch);
    let mut other = vec![TableEntry::default(); len];
    assert_eq!(again.light_table(&light, &mut other).unwrap_err(), Error::LightMismatch);
    assert!(matches!(model.shade_table(&table, VERTICES - 5, [0.8; 3], &mut out), Err(Error::VertexRange { .. })));
    assert!(matches!(model.shade_table(&table, 0, [f32::NAN; 3], &mut out), Err(Error::OutOfRange { .. })));

    // A model without coded latents has no table.
    let int8 = SampleModel { coded: None, latents: WeightStorage::I8, ..coded(1, 64, 3) }.build().write().unwrap();
    let int8 = Model::parse(&int8).unwrap();
    assert_eq!(int8.light_table_len(), 0);
    let int8_light = int8.encode_light(&test_environment(8, 1)).unwrap();
    assert!(matches!(int8.light_table(&int8_light, &mut []), Err(Error::Unsupported { .. })));
}

#[test]
fn many_threads_shade_as_one() {
    let bytes = coded(4, 64, 11).build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(8, 2)).unwrap();
    let mut entries = vec![TableEntry::default(); model.light_table_len()];
    let table = model.light_table(&light, &mut entries).unwrap();
    for lighting in [Lighting::Table(&table), Lighting::Light(&light)] {
        let mut one = vec![[0.0f32; 3]; 2900];
        model.shade_lit(lighting, 17, [0.8; 3], &mut one).unwrap();
        for threads in [2, 3, 7] {
            let mut many = vec![[1.0f32; 3]; 2900];
            model.shade_parallel(lighting, 17, [0.8; 3], &mut many, threads).unwrap();
            assert_eq!(one, many, "{threads} threads, {lighting:?}");
        }
    }
    let mut out = vec![[0.0f32; 3]; 2900];
    let past_the_end = model.shade_parallel(Lighting::Table(&table), 200, [0.8; 3], &mut out, 2);
    assert!(matches!(past_the_end, Err(Error::VertexRange { .. })));
}
