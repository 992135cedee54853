//! The runtime never touches the heap: a counting global allocator sees no
//! allocation during `Model::parse`, `encode_light` or `shade`, nor in preparing and
//! turning a map (`PreparedMap`).
//!
//! Only the calling thread's allocations count: the test harness's own threads may
//! allocate at any moment (seen once in CI: 4 allocations from elsewhere).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nbf_runtime::{Model, Scratch, TableEntry};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // Const thread-locals without destructors: reading them never allocates.
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn parse_encode_and_shade_do_not_allocate() {
    for weights in WeightStorage::ALL {
        let recipe = SampleModel {
            resolution: 8,
            latent_dim: 64,
            vertices: 100,
            dpi_hidden: vec![128, 128],
            weights,
            ..SampleModel::default()
        };
        let bytes = recipe.build().write().unwrap();
        let env = test_environment(8, 1);
        let mut out = vec![[0.0f32; 3]; 100];
        let mut scratch = Box::new(Scratch::new());
        COUNTING.with(|c| c.set(true));
        let before = ALLOCATIONS.with(Cell::get);
        let model = Model::parse(&bytes).unwrap();
        let light = model.encode_light(&env).unwrap();
        model.shade(&light, 0, [0.8; 3], &mut out).unwrap();
        model.shade_with(&mut scratch, &light, 3, [0.8; 3], &mut out[..97]).unwrap();
        let after = ALLOCATIONS.with(Cell::get);
        COUNTING.with(|c| c.set(false));
        assert_eq!(after, before, "{weights:?}: the runtime allocated {} times", after - before);
        assert!(out.iter().all(|b| b.iter().all(|c| c.is_finite() && *c > 0.0)));
    }
}

#[test]
fn light_tables_do_not_allocate() {
    let recipe = SampleModel {
        resolution: 8,
        latent_dim: 64,
        vertices: 100,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        dot_product: true,
        coded: Some((4, 64)),
        ..SampleModel::default()
    };
    let bytes = recipe.build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(8, 1)).unwrap();
    let mut entries = vec![TableEntry::default(); model.light_table_len()];
    let mut out = vec![[0.0f32; 3]; 100];
    COUNTING.with(|c| c.set(true));
    let before = ALLOCATIONS.with(Cell::get);
    let table = model.light_table(&light, &mut entries).unwrap();
    model.shade_table(&table, 0, [0.8; 3], &mut out).unwrap();
    let after = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after, before, "light_table and shade_table allocated {} times", after - before);
    assert!(out.iter().flatten().any(|c| *c != 0.0));
}

#[test]
fn preparing_and_turning_a_map_do_not_allocate() {
    use nbf_runtime::resample::{Equirect, PreparedMap};
    let pixels = vec![[1.0f32, 0.5, 0.25]; 128 * 64];
    let src = Equirect { width: 128, height: 64, pixels: &pixels };
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(128, 64, 16).unwrap()];
    let mut out = vec![[0.0f32; 3]; 16 * 16];
    COUNTING.with(|c| c.set(true));
    let before = ALLOCATIONS.with(Cell::get);
    let prepared = PreparedMap::from_equirect(&src, 16, &mut storage).unwrap();
    prepared.resample_into(glam::Quat::from_rotation_y(0.4), &mut out).unwrap();
    let after = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after, before, "the prepared resampler allocated {} times", after - before);
    let (low, high) = out.iter().fold((f32::MAX, 0.0f32), |(l, h), t| (l.min(t[0]), h.max(t[0])));
    // Within the aliasing where texels are smallest (0.86 to 1.12 when written).
    assert!(low > 0.8 && high < 1.2, "a constant map turned to {low} .. {high}");
}
