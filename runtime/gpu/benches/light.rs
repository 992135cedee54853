//! The light update on the GPU (`LightUpdate`) at the reference resolution (N = 128,
//! or `NBF_LIGHT_RES`), each stage recorded, submitted and waited for: the sky and
//! the encoder (time of day), a prepared 1024 x 512 map turned and the encoder, each
//! of the three alone; beside them, in the same run, an empty submit (the adapter's floor)
//! and the same light update on one CPU thread with its upload (`Gpu::set_light`),
//! for the ratios. A reference-shaped coded model with the wavelet light projection
//! (`SampleModel::reference_shaped`), what `nbf export` writes at 128.
//!
//! `[NBF_LIGHT_RES=32] cargo bench -p nbf-gpu --bench light`. On Mesa's lavapipe (a
//! GPU emulated on the CPU's cores) the GPU's times are an emulator's.

use std::hint::black_box;

use criterion::Criterion;
use glam::Quat;
use nbf_gpu::{Gpu, GpuModel, LightUpdate};
use nbf_runtime::resample::{Equirect, PreparedMap, equirect_direction};
use nbf_runtime::sky::{Sky, SkyParams};
use nbf_runtime::{Light, Model, Scratch};
use nbf_tests::samples::SampleModel;

const GROUP: &str = "gpu_light_update";

fn resolution() -> u32 {
    std::env::var("NBF_LIGHT_RES").ok().and_then(|v| v.parse().ok()).unwrap_or(128)
}

fn sun(frame: u32) -> SkyParams {
    SkyParams {
        elevation_degrees: 5.0 + (frame % 60) as f32,
        azimuth_degrees: (frame % 360) as f32,
        ..SkyParams::default()
    }
}

/// Records with `record`, submits and waits.
fn submit(gpu: &Gpu, record: impl FnOnce(&mut wgpu::CommandEncoder)) {
    let mut encoder = gpu.device().create_command_encoder(&Default::default());
    record(&mut encoder);
    gpu.queue().submit([encoder.finish()]);
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).unwrap();
}

/// A clear sky as a 1024 x 512 equirect.
fn equirect_sky(w: u32, h: u32) -> Vec<[f32; 3]> {
    let sky = Sky::new(sun(1)).unwrap();
    (0..w * h)
        .map(|i| {
            let (x, y) = (f64::from(i % w) + 0.5, f64::from(i / w) + 0.5);
            let d =
                equirect_direction(std::f64::consts::PI * y / f64::from(h), std::f64::consts::TAU * x / f64::from(w));
            sky.radiance(d.as_vec3())
        })
        .collect()
}

fn main() {
    let Ok(gpu) = Gpu::new() else {
        eprintln!("no GPU adapter: nothing to measure");
        return;
    };
    println!("GPU: {}", gpu.adapter);
    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(3))
        .configure_from_args();
    let n = resolution();
    let bytes = SampleModel::reference_shaped(n, true).build().write().unwrap();
    let model = Model::parse(&bytes).unwrap();
    let on_gpu = GpuModel::new(&gpu, &model).unwrap();
    let mut update = LightUpdate::new(&gpu, &model).unwrap();
    let (w, h) = (1024u32, 512u32);
    let pixels = equirect_sky(w, h);
    let image = Equirect { width: w, height: h, pixels: &pixels };
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(w, h, n).unwrap()];
    PreparedMap::from_equirect(&image, n, &mut storage).unwrap();
    update.set_prepared_map(&gpu, &storage).unwrap();

    let mut group = c.benchmark_group(GROUP);
    group.bench_function("empty_submit", |b| b.iter(|| submit(&gpu, |_| {})));
    let mut frame = 0u32;
    group.bench_function("time_of_day", |b| {
        b.iter(|| {
            frame = frame.wrapping_add(1);
            let sky = Sky::new(black_box(sun(frame))).unwrap();
            submit(&gpu, |encoder| {
                update.encode_sky(&gpu, &sky, encoder).unwrap();
                update.encode_light(&on_gpu, encoder);
            })
        })
    });
    let mut angle = 0.0f32;
    group.bench_function("turned_map", |b| {
        b.iter(|| {
            angle += 0.01;
            submit(&gpu, |encoder| {
                update.encode_turned_map(&gpu, Quat::from_rotation_y(black_box(angle)), encoder).unwrap();
                update.encode_light(&on_gpu, encoder);
            })
        })
    });
    group.bench_function("sky_alone", |b| {
        b.iter(|| {
            frame = frame.wrapping_add(1);
            let sky = Sky::new(black_box(sun(frame))).unwrap();
            submit(&gpu, |encoder| update.encode_sky(&gpu, &sky, encoder).unwrap())
        })
    });
    group.bench_function("turned_map_alone", |b| {
        b.iter(|| {
            angle += 0.01;
            submit(&gpu, |encoder| {
                update.encode_turned_map(&gpu, Quat::from_rotation_y(black_box(angle)), encoder).unwrap()
            })
        })
    });
    group.bench_function("encoder", |b| b.iter(|| submit(&gpu, |encoder| update.encode_light(&on_gpu, encoder))));
    let mut octahedral = vec![[0.0f32; 3]; (n * n) as usize];
    let (mut light, mut scratch) = (Box::new(Light::new()), Box::new(Scratch::new()));
    group.bench_function("cpu_time_of_day", |b| {
        b.iter(|| {
            frame = frame.wrapping_add(1);
            Sky::new(black_box(sun(frame))).unwrap().octahedral_into(n, 1, &mut octahedral).unwrap();
            model.encode_light_into(&octahedral, &mut scratch, &mut light).unwrap();
            gpu.set_light(&on_gpu, &model.gpu_light(&light).unwrap());
            submit(&gpu, |_| {});
        })
    });
    group.finish();
    c.final_summary();
    report(n, &gpu.adapter);
}

fn report(n: u32, adapter: &str) {
    let ms = |name: &str| nbf_tests::criterion_mean_seconds(GROUP, name).map_or(f64::NAN, |s| s * 1e3);
    let floor = ms("empty_submit");
    let cpu = ms("cpu_time_of_day");
    println!("\nlight update at N = {n} on {adapter}, each submitted and waited for:");
    println!("  an empty submit                     {floor:>8.3} ms");
    for (name, what) in [
        ("time_of_day", "time of day, on the GPU"),
        ("turned_map", "a map turned, on the GPU"),
        ("sky_alone", "the sky alone, on the GPU"),
        ("turned_map_alone", "the map turned alone, on the GPU"),
        ("encoder", "the encoder alone, on the GPU"),
    ] {
        let t = ms(name);
        println!("  {what:<35} {t:>8.3} ms ({:.3} ms past the empty submit)", t - floor);
    }
    println!("  time of day on one CPU thread, uploaded {cpu:>8.3} ms ({:.3} ms past the empty submit)", cpu - floor);
    println!("  the GPU's time of day over the CPU's: {:.2}x", ms("time_of_day") / cpu);
}
