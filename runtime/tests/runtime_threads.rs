//! `Model` and `Light` are `Sync`: shading disjoint ranges on many threads gives
//! exactly the single-threaded result.

use nbf_runtime::{Light, Model};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

fn assert_sync<T: Sync>() {}

#[test]
fn many_threads_equal_one() {
    assert_sync::<Model<'_>>();
    assert_sync::<Light>();
    let recipe = SampleModel {
        resolution: 8,
        latent_dim: 32,
        vertices: 1000,
        dpi_hidden: vec![64, 64],
        weights: WeightStorage::F16,
        ..SampleModel::default()
    };
    let bytes = recipe.build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(8, 4)).unwrap();
    let mut single = vec![[0.0f32; 3]; 1000];
    model.shade(&light, 0, [0.8; 3], &mut single).unwrap();
    let mut parallel = vec![[0.0f32; 3]; 1000];
    std::thread::scope(|scope| {
        // Uneven ranges, so blocks start at vertices that are not multiples of 16.
        let mut rest = &mut parallel[..];
        let mut first = 0u32;
        for len in [1usize, 77, 250, 300, 372] {
            let (range, tail) = rest.split_at_mut(len);
            rest = tail;
            let (model, light) = (&model, &light);
            scope.spawn(move || model.shade(light, first, [0.8; 3], range).unwrap());
            first += len as u32;
        }
    });
    assert_eq!(single, parallel);
}
