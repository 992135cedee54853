//! Shading throughput: vertices per second for D = 64 and hidden widths 64 and 128,
//! for a naive f32 forward pass, every kernel and weight dtype, and this core's FMA
//! peak; then nbf's recipe (coded latents, no DPI layers, blob format 1.2), decoded
//! and by the light's lookup table, on one thread and on two, and a
//! dot-product-only blob of 64 int8 latents against the SH order-8 dot product (64
//! f32 coefficients) measured beside them; then a table
//! of ratios from this one run (this machine is noisy: compare ratios, not absolute
//! times).
//!
//! `cargo bench -p nbf-runtime --bench shade`

use std::hint::black_box;

use criterion::{Criterion, Throughput};
use nbf_format::{Activation, Blob, Network};
use nbf_runtime::kernel::{fma_probe, fma_probe_flops};
use nbf_runtime::{Kernel, Lighting, Model, Scratch, TableEntry};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

const BATCH: usize = 4096;
const LATENT: u32 = 64;
const WIDTHS: [u32; 2] = [64, 128];
const PROBE_ITERATIONS: u64 = 1 << 20;
/// Vertices of the threads comparison.
const PARALLEL_BATCH: usize = 65536;
const THREADS_GROUP: &str = "shade_threads";

fn recipe(width: u32, weights: WeightStorage) -> SampleModel {
    SampleModel {
        resolution: 16,
        latent_dim: LATENT,
        vertices: BATCH as u32,
        encoder_hidden: vec![128],
        dpi_hidden: vec![width; 3],
        weights,
        latents: WeightStorage::I8,
        hidden_activation: Activation::LeakyRelu(0.01),
        seed: 3,
        ..SampleModel::default()
    }
}

/// The DPI network as a user would first write it: f32 matrices, one vertex and
/// channel at a time, the whole `[z_L; z_T]` input through every layer.
struct Naive {
    layers: Vec<(Vec<f32>, Vec<f32>, usize, Activation)>,
    latents: Vec<f32>,
    d: usize,
}

impl Naive {
    fn new(blob: &Blob<'_>) -> Self {
        let matrix = |net: &Network<'_>| -> Vec<(Vec<f32>, Vec<f32>, usize, Activation)> {
            net.iter()
                .map(|l| {
                    let mut w = vec![0.0; l.weight.rows * l.weight.cols];
                    for (r, row) in w.chunks_exact_mut(l.weight.cols).enumerate() {
                        l.weight.row_into(r, row).unwrap();
                    }
                    (w, l.bias.to_vec(), l.weight.cols, l.desc.activation)
                })
                .collect()
        };
        let m = blob.latents();
        let mut latents = vec![0.0; m.rows() * m.cols()];
        for (r, row) in latents.chunks_exact_mut(m.cols()).enumerate() {
            m.row_into(r, row).unwrap();
        }
        Self { layers: matrix(blob.dpi()), latents, d: m.cols() }
    }

    fn shade(&self, light: &[Vec<f32>; 3], out: &mut [[f32; 3]]) {
        let mut input = vec![0.0; 2 * self.d];
        for (v, radiance) in out.iter_mut().enumerate() {
            for c in 0..3 {
                input[..self.d].copy_from_slice(&light[c]);
                input[self.d..].copy_from_slice(&self.latents[v * self.d..(v + 1) * self.d]);
                let mut x = input.clone();
                for (w, b, cols, activation) in &self.layers {
                    x = w
                        .chunks_exact(*cols)
                        .zip(b)
                        .map(|(row, b)| {
                            nbf_runtime::network::activate(
                                *activation,
                                row.iter().zip(&x).map(|(a, b)| a * b).sum::<f32>() + b,
                            )
                        })
                        .collect();
                }
                radiance[c] = x[0];
            }
        }
    }
}

/// Floating point operations of shading one vertex with the split first layer.
fn flops_per_vertex(blob: &Blob<'_>) -> f64 {
    let dpi = blob.dpi();
    let first = dpi[0].weight.rows * blob.latents().cols();
    let rest: usize = dpi.iter().skip(1).map(|l| l.weight.rows * l.weight.cols).sum();
    2.0 * (first + 3 * rest) as f64
}

/// A blob shaped like nbf's reference model: 4 clusters of 235 directions, the bit
/// allocation of a trained model (2.1 bits per direction on average, 1 to 8), records
/// of 64 bytes, f16 light projection, no DPI layers.
fn coded_blob(vertices: usize) -> Vec<u8> {
    let mut recipe = SampleModel {
        resolution: 16,
        latent_dim: 4 * 236,
        vertices: vertices as u32,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        dot_product: true,
        weights: WeightStorage::F16,
        coded: Some((4, 64)),
        seed: 5,
        ..SampleModel::default()
    }
    .build();
    let counts = [(8u8, 4usize), (7, 4), (6, 6), (5, 6), (4, 14), (3, 30), (2, 60), (1, 111), (0, 1)];
    let block: Vec<u8> = counts.iter().flat_map(|&(bits, n)| std::iter::repeat_n(bits, n)).collect();
    let widths: Vec<u8> = (0..4).flat_map(|_| block.iter().copied()).collect();
    let codebook: Vec<f32> = widths.iter().flat_map(|&w| (0..1u32 << w).map(|i| i as f32 * 0.01 - 0.5)).collect();
    let mut rng = nbf_tests::samples::Rng::new(9);
    let clusters: Vec<u32> = (0..vertices).map(|_| (rng.next_u64() % 4) as u32).collect();
    let codes: Vec<u32> = (0..vertices)
        .flat_map(|_| block.iter().map(|&w| (rng.next_u64() % (1 << w)) as u32).collect::<Vec<_>>())
        .collect();
    recipe.latents = nbf_format::TensorBuf::coded(&clusters, &codes, 4, widths, codebook, 64).unwrap();
    recipe.write().unwrap().to_vec()
}

/// A linear model with nothing beyond the dot product: D = 64 int8 latents (per-
/// dimension scale and zero point), no DPI layers (format 1.2).
fn dot_i8_blob() -> Vec<u8> {
    SampleModel {
        resolution: 16,
        latent_dim: LATENT,
        vertices: BATCH as u32,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        dot_product: true,
        weights: WeightStorage::F16,
        latents: WeightStorage::I8,
        seed: 7,
        ..SampleModel::default()
    }
    .build()
    .write()
    .unwrap()
    .to_vec()
}

/// The neural recipe's shape (`configs/neural.toml`, format 1.3): D = 64 int8
/// latents, a feature head of `features` leaky-ReLU units (f16 weights) whose outputs
/// the light weighs with z_T.
fn feature_head_blob(features: u32) -> Vec<u8> {
    SampleModel {
        resolution: 16,
        latent_dim: LATENT,
        vertices: BATCH as u32,
        encoder_hidden: vec![],
        dpi_hidden: vec![],
        feature_head: Some(features),
        weights: WeightStorage::F16,
        latents: WeightStorage::I8,
        seed: 8,
        ..SampleModel::default()
    }
    .build()
    .write()
    .unwrap()
    .to_vec()
}

/// Feature widths of the neural recipe benchmarked (its default, 256, and half).
const FEATURE_WIDTHS: [u32; 2] = [128, 256];

/// SH order 8 as `nbf eval` shades it: 64 f32 coefficients per vertex, a dot product
/// per channel with the light's projection.
fn sh8(coefficients: &[f32], light: &[[f32; 64]; 3], out: &mut [[f32; 3]]) {
    for (row, radiance) in coefficients.chunks_exact(64).zip(out.iter_mut()) {
        *radiance = std::array::from_fn(|c| row.iter().zip(&light[c]).map(|(a, b)| a * b).sum::<f32>());
    }
}

fn kernels() -> Vec<Kernel> {
    Kernel::ALL.into_iter().filter(|k| k.is_available()).collect()
}

fn main() {
    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(3))
        .configure_from_args();
    let mut peak = c.benchmark_group("peak");
    for kernel in kernels() {
        peak.throughput(Throughput::Elements(fma_probe_flops(kernel, PROBE_ITERATIONS) as u64));
        peak.bench_function(kernel.name(), |b| {
            b.iter(|| fma_probe(kernel, black_box(PROBE_ITERATIONS), black_box(1.0)))
        });
    }
    peak.finish();
    for width in WIDTHS {
        let mut group = c.benchmark_group(format!("shade_d64_w{width}"));
        group.throughput(Throughput::Elements(BATCH as u64));
        let env = test_environment(16, 1);
        let f32_bytes = recipe(width, WeightStorage::F32).build().write().unwrap();
        let naive = Naive::new(&Blob::parse(&f32_bytes).unwrap());
        let model = Model::parse(&f32_bytes).unwrap();
        let light = model.encode_light(&env).unwrap();
        let light_latents: [Vec<f32>; 3] = std::array::from_fn(|c| light.latent(c).to_vec());
        let mut out = vec![[0.0f32; 3]; BATCH];
        group.bench_function("naive_f32", |b| b.iter(|| naive.shade(black_box(&light_latents), &mut out)));
        for weights in WeightStorage::ALL {
            let bytes = recipe(width, weights).build().write().unwrap();
            let model = Model::parse(&bytes).unwrap();
            let light = model.encode_light(&env).unwrap();
            for kernel in kernels() {
                let mut scratch = Box::new(Scratch::with_kernel(kernel).unwrap());
                let name = format!("{}_{}", kernel.name(), format!("{weights:?}").to_lowercase());
                group.bench_function(name, |b| {
                    b.iter(|| model.shade_with(&mut scratch, black_box(&light), 0, [0.8; 3], &mut out).unwrap())
                });
            }
        }
        group.finish();
    }
    let mut group = c.benchmark_group("shade_coded");
    group.throughput(Throughput::Elements(BATCH as u64));
    let bytes = nbf_format::AlignedBytes::from_slice(&coded_blob(BATCH));
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(16, 1)).unwrap();
    let mut out = vec![[0.0f32; 3]; BATCH];
    let mut scratch = Box::new(Scratch::new());
    group.bench_function("nbf_coded", |b| {
        b.iter(|| model.shade_with(&mut scratch, black_box(&light), 0, [0.8; 3], &mut out).unwrap())
    });
    let mut entries = vec![TableEntry::default(); model.light_table_len()];
    let table = model.light_table(&light, &mut entries).unwrap();
    group.bench_function("nbf_coded_table", |b| {
        b.iter(|| model.shade_table(black_box(&table), 0, [0.8; 3], &mut out).unwrap())
    });
    group.bench_function("nbf_coded_table_build", |b| {
        b.iter(|| model.light_table(black_box(&light), &mut entries).map(|t| t.energy()).unwrap())
    });
    let bytes = nbf_format::AlignedBytes::from_slice(&dot_i8_blob());
    let dot_model = Model::parse(&bytes).unwrap();
    let dot_light = dot_model.encode_light(&test_environment(16, 1)).unwrap();
    group.bench_function("nbf_dot_i8", |b| {
        b.iter(|| dot_model.shade_with(&mut scratch, black_box(&dot_light), 0, [0.8; 3], &mut out).unwrap())
    });
    for features in FEATURE_WIDTHS {
        let bytes = nbf_format::AlignedBytes::from_slice(&feature_head_blob(features));
        let model = Model::parse(&bytes).unwrap();
        let light = model.encode_light(&test_environment(16, 1)).unwrap();
        for kernel in kernels() {
            let mut scratch = Box::new(Scratch::with_kernel(kernel).unwrap());
            group.bench_function(format!("nbf_features{features}_{}", kernel.name()), |b| {
                b.iter(|| model.shade_with(&mut scratch, black_box(&light), 0, [0.8; 3], &mut out).unwrap())
            });
        }
    }
    let mut rng = nbf_tests::samples::Rng::new(3);
    let coefficients = rng.values(64 * BATCH, 1.0);
    let sh_light: [[f32; 64]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| rng.signed()));
    group.bench_function("sh8_f32", |b| b.iter(|| sh8(black_box(&coefficients), black_box(&sh_light), &mut out)));
    group.finish();
    threads(&mut c);
    c.final_summary();
    report();
}

/// The coded table path on 1 and 2 threads (`Model::shade_parallel`), over a range
/// long enough that starting a thread is noise.
fn threads(c: &mut Criterion) {
    let mut group = c.benchmark_group(THREADS_GROUP);
    group.throughput(Throughput::Elements(PARALLEL_BATCH as u64));
    let bytes = nbf_format::AlignedBytes::from_slice(&coded_blob(PARALLEL_BATCH));
    let model = Model::parse(&bytes).unwrap();
    let light = model.encode_light(&test_environment(16, 1)).unwrap();
    let mut entries = vec![TableEntry::default(); model.light_table_len()];
    let table = model.light_table(&light, &mut entries).unwrap();
    let mut out = vec![[0.0f32; 3]; PARALLEL_BATCH];
    for threads in [1, 2] {
        group.bench_function(format!("nbf_coded_table_{threads}_threads"), |b| {
            b.iter(|| model.shade_parallel(Lighting::Table(black_box(&table)), 0, [0.8; 3], &mut out, threads).unwrap())
        });
    }
    group.finish();
}

fn report() {
    if let (Some(coded), Some(sh)) = (
        nbf_tests::criterion_mean_seconds("shade_coded", "nbf_coded"),
        nbf_tests::criterion_mean_seconds("shade_coded", "sh8_f32"),
    ) {
        println!("\nnbf's recipe (coded, 4 x 235 directions, 64-byte records), one thread, three channels:");
        println!("  nbf coded   {:>8.0} ns per vertex, decoded (Model::shade)", coded / BATCH as f64 * 1e9);
        if let Some(table) = nbf_tests::criterion_mean_seconds("shade_coded", "nbf_coded_table") {
            println!(
                "  nbf coded   {:>8.0} ns per vertex, by the light's table (Model::shade_table): {:.2} x decoded, {:.2} x SH order 8",
                table / BATCH as f64 * 1e9,
                table / coded,
                table / sh
            );
        }
        if let Some(build) = nbf_tests::criterion_mean_seconds("shade_coded", "nbf_coded_table_build") {
            println!(
                "  the table    {:>8.1} us per light (Model::light_table), the time of {:.0} vertices decoded",
                build * 1e6,
                build / (coded / BATCH as f64)
            );
        }
        println!("  SH order 8  {:>8.0} ns per vertex (64 f32 dot products)", sh / BATCH as f64 * 1e9);
        println!("  ratio       {:>8.2} x SH order 8", coded / sh);
        if let Some(dot) = nbf_tests::criterion_mean_seconds("shade_coded", "nbf_dot_i8") {
            println!(
                "  D = 64 int8 latents, no DPI layers: {:.0} ns per vertex, {:.2} x SH order 8",
                dot / BATCH as f64 * 1e9,
                dot / sh
            );
        }
        println!("\nthe neural recipe's feature head (D = 64 int8, f16 weights), one thread, three channels:");
        for features in FEATURE_WIDTHS {
            for kernel in kernels() {
                let name = format!("nbf_features{features}_{}", kernel.name());
                if let Some(t) = nbf_tests::criterion_mean_seconds("shade_coded", &name) {
                    let ns = t / BATCH as f64 * 1e9;
                    println!(
                        "  {features:>3} features, {:<8} {ns:>8.0} ns per vertex, {:.2} x SH order 8",
                        kernel.name(),
                        t / sh
                    );
                }
            }
        }
    }
    if let (Some(one), Some(two)) = (
        nbf_tests::criterion_mean_seconds(THREADS_GROUP, "nbf_coded_table_1_threads"),
        nbf_tests::criterion_mean_seconds(THREADS_GROUP, "nbf_coded_table_2_threads"),
    ) {
        println!("\nnbf coded by table, {PARALLEL_BATCH} vertices, Model::shade_parallel:");
        println!("  1 thread    {:>8.0} ns per vertex", one / PARALLEL_BATCH as f64 * 1e9);
        println!(
            "  2 threads   {:>8.0} ns per vertex, {:.2}x the speed of one",
            two / PARALLEL_BATCH as f64 * 1e9,
            one / two
        );
    }
    let best = *kernels().last().unwrap();
    let Some(peak_time) = nbf_tests::criterion_mean_seconds("peak", best.name()) else { return };
    let peak = fma_probe_flops(best, PROBE_ITERATIONS) / peak_time;
    println!("\nsingle-core f32 FMA peak ({}): {:.1} GFLOP/s", best.name(), peak * 1e-9);
    for width in WIDTHS {
        let group = format!("shade_d64_w{width}");
        let flops =
            flops_per_vertex(&Blob::parse(&recipe(width, WeightStorage::F32).build().write().unwrap()).unwrap());
        let Some(naive) = nbf_tests::criterion_mean_seconds(&group, "naive_f32") else { continue };
        println!("\nD = 64, hidden {width} x 3, {BATCH} vertices, {:.0} kFLOP per vertex", flops / 1e3);
        println!("{:<18} {:>14} {:>10} {:>10}", "path", "vertices/s", "x naive", "of peak");
        println!(
            "{:<18} {:>14.0} {:>10.2} {:>9.1}%",
            "naive_f32",
            BATCH as f64 / naive,
            1.0,
            100.0 * BATCH as f64 / naive * flops / peak
        );
        for weights in WeightStorage::ALL {
            for kernel in kernels() {
                let name = format!("{}_{}", kernel.name(), format!("{weights:?}").to_lowercase());
                if let Some(t) = nbf_tests::criterion_mean_seconds(&group, &name) {
                    let rate = BATCH as f64 / t;
                    println!("{name:<18} {rate:>14.0} {:>10.2} {:>9.1}%", naive / t, 100.0 * rate * flops / peak);
                }
            }
        }
    }
}
