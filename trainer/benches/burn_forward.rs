//! The DPI network of a blob run by burn (flex backend) on a batch of 4096 vertices
//! x 3 channels, against nbf-runtime's `shade` on the same blob: how much the
//! runtime gains over the framework a user would otherwise reach for. Both on one
//! thread (burn inside a 1-thread rayon pool), plus burn on all cores for reference.
//!
//! `cargo bench -p nbf-trainer --bench burn_forward`

use std::hint::black_box;

use burn::tensor::{Device, Tensor, TensorData, activation};
use criterion::{Criterion, Throughput};
use nbf_format::{Activation, Blob};
use nbf_runtime::kernel::{fma_probe, fma_probe_flops};
use nbf_runtime::{Kernel, Model, Scratch};
use nbf_tests::reference::test_environment;
use nbf_tests::samples::{SampleModel, WeightStorage};

const BATCH: usize = 4096;
const WIDTHS: [u32; 2] = [64, 128];

fn recipe(width: u32) -> SampleModel {
    SampleModel {
        resolution: 16,
        latent_dim: 64,
        vertices: BATCH as u32,
        encoder_hidden: vec![128],
        dpi_hidden: vec![width; 3],
        weights: WeightStorage::F32,
        latents: WeightStorage::I8,
        seed: 3,
        ..SampleModel::default()
    }
}

/// The DPI layers as burn tensors: weights transposed to `[inputs, outputs]`.
struct BurnDpi {
    layers: Vec<(Tensor<2>, Tensor<2>, Activation)>,
}

impl BurnDpi {
    fn new(blob: &Blob<'_>, device: &Device) -> Self {
        let layers = blob
            .dpi()
            .iter()
            .map(|l| {
                let (rows, cols) = (l.weight.rows, l.weight.cols);
                let mut w = vec![0.0f32; rows * cols];
                for (r, row) in w.chunks_exact_mut(cols).enumerate() {
                    l.weight.row_into(r, row).unwrap();
                }
                let weight = Tensor::<2>::from_data(TensorData::new(w, [rows, cols]), device).transpose();
                let bias = Tensor::<2>::from_data(TensorData::new(l.bias.to_vec(), [1, rows]), device);
                (weight, bias, l.desc.activation)
            })
            .collect();
        Self { layers }
    }

    fn forward(&self, input: Tensor<2>) -> Vec<f32> {
        let mut x = input;
        for (w, b, a) in &self.layers {
            x = x.matmul(w.clone()) + b.clone();
            x = match a {
                Activation::LeakyRelu(s) => activation::leaky_relu(x, f64::from(*s)),
                Activation::Sigmoid => activation::sigmoid(x),
                Activation::Relu => activation::relu(x),
                Activation::Identity => x,
                other => panic!("activation {other:?} not in this benchmark"),
            };
        }
        x.into_data().try_to_vec::<f32>().unwrap()
    }
}

/// `[z_L,c; z_T,v]` for every (channel, vertex): the batch burn evaluates.
fn inputs(model: &Model<'_>, blob: &Blob<'_>, device: &Device) -> Tensor<2> {
    let light = model.encode_light(&test_environment(16, 1)).unwrap();
    let d = blob.latents().cols();
    let mut z = vec![0.0f32; d];
    let mut data = Vec::with_capacity(3 * BATCH * 2 * d);
    for c in 0..3 {
        for v in 0..BATCH {
            blob.latents().row_into(v, &mut z).unwrap();
            data.extend_from_slice(light.latent(c));
            data.extend_from_slice(&z);
        }
    }
    Tensor::<2>::from_data(TensorData::new(data, [3 * BATCH, 2 * d]), device)
}

fn main() {
    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(4))
        .configure_from_args();
    let device = Device::flex();
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let best = Kernel::best();
    const PROBE: u64 = 1 << 20;
    let mut peak = c.benchmark_group("burn_peak");
    peak.throughput(Throughput::Elements(fma_probe_flops(best, PROBE) as u64));
    peak.bench_function(best.name(), |b| b.iter(|| fma_probe(best, black_box(PROBE), black_box(1.0))));
    peak.finish();
    for width in WIDTHS {
        let bytes = recipe(width).build().write().unwrap();
        let blob = Blob::parse(&bytes).unwrap();
        let model = Model::parse(&bytes).unwrap();
        let burn = BurnDpi::new(&blob, &device);
        let input = inputs(&model, &blob, &device);
        let light = model.encode_light(&test_environment(16, 1)).unwrap();
        // The two agree: same network, same inputs.
        let y = burn.forward(input.clone());
        let mut radiance = vec![[0.0f32; 3]; BATCH];
        model.shade(&light, 0, [std::f32::consts::PI; 3], &mut radiance).unwrap();
        let e = light.energy();
        for v in (0..BATCH).step_by(97) {
            for ch in 0..3 {
                let runtime_y = radiance[v][ch] / e[ch];
                assert!((runtime_y - y[ch * BATCH + v]).abs() < 1e-4, "burn and nbf-runtime disagree");
            }
        }
        let mut group = c.benchmark_group(format!("dpi_d64_w{width}"));
        group.throughput(Throughput::Elements(BATCH as u64));
        group.bench_function("burn_flex_1_thread", |b| {
            b.iter(|| one_thread.install(|| black_box(burn.forward(black_box(input.clone())))))
        });
        group.bench_function("burn_flex_all_threads", |b| b.iter(|| black_box(burn.forward(black_box(input.clone())))));
        let mut scratch = Box::new(Scratch::with_kernel(best).unwrap());
        group.bench_function(format!("nbf_runtime_{}", best.name()), |b| {
            b.iter(|| model.shade_with(&mut scratch, black_box(&light), 0, [0.8; 3], &mut radiance).unwrap())
        });
        group.finish();
    }
    c.final_summary();
    let peak = nbf_tests::criterion_mean_seconds("burn_peak", best.name()).map(|t| fma_probe_flops(best, PROBE) / t);
    for width in WIDTHS {
        let group = format!("dpi_d64_w{width}");
        let runtime = nbf_tests::criterion_mean_seconds(&group, &format!("nbf_runtime_{}", best.name()));
        let (Some(one), Some(all), Some(runtime)) = (
            nbf_tests::criterion_mean_seconds(&group, "burn_flex_1_thread"),
            nbf_tests::criterion_mean_seconds(&group, "burn_flex_all_threads"),
            runtime,
        ) else {
            continue;
        };
        let bytes = recipe(width).build().write().unwrap();
        let blob = Blob::parse(&bytes).unwrap();
        let d = blob.latents().cols();
        let flops = 2.0
            * (blob.dpi()[0].weight.rows * d
                + 3 * blob.dpi().iter().skip(1).map(|l| l.weight.rows * l.weight.cols).sum::<usize>())
                as f64;
        let of_peak = peak.map_or(String::new(), |p| {
            format!(", {:.0}% of the core's FMA peak", 100.0 * flops * BATCH as f64 / runtime / p)
        });
        println!(
            "D = 64, hidden {width} x 3, {BATCH} vertices: nbf-runtime ({}) {:.0} vertices/s{of_peak}; {:.1}x burn flex on 1 thread, {:.1}x burn flex on all {} threads",
            best.name(),
            BATCH as f64 / runtime,
            one / runtime,
            all / runtime,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
    }
}
