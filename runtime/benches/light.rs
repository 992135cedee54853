//! The light update of time of day, sky to light, at the reference resolution
//! (N = 32, or `NBF_LIGHT_RES`) on one thread: the Preetham sky evaluated into the octahedral map,
//! `encode_light_into` and `gpu_light` of a blob shaped like the reference model (2
//! clusters of 183 coded directions, a 1024 -> 366 f16 light projection, and the same
//! on the projection's tiled Haar support within 4 MiB, format 1.4, and factored
//! into int8 images and their mix within 4 MiB, `nbf export --light-side factored`); beside it,
//! in the same run, the path of a map, `resample_equirect` of a 1024 x 512 sky, the
//! same map prepared once (`PreparedMap::from_equirect`) and turned every frame
//! (`resample_into`), and `encode_light_into` on the portable kernel, the fused f16
//! kernel's baseline. Then the totals against the 2 ms budget of a frame, and their
//! ratio; and `split_sun`, the sun found and split off the sky's map (issue 49's sun
//! term), with the time of day it gives.
//!
//! `[NBF_LIGHT_RES=128] cargo bench -p nbf-runtime --bench light`

use std::hint::black_box;

use criterion::Criterion;
use glam::Quat;
use nbf_runtime::octahedral::{Octahedral, SolidAngles};
use nbf_runtime::resample::{Equirect, PreparedMap, equirect_direction, resample_equirect};
use nbf_runtime::sky::{Sky, SkyParams};
use nbf_runtime::sun::split_sun;
use nbf_runtime::{Light, Model, Scratch};
use nbf_tests::samples::SampleModel;

/// The resolution: 32 unless `NBF_LIGHT_RES` says otherwise.
fn resolution() -> u32 {
    std::env::var("NBF_LIGHT_RES").ok().and_then(|v| v.parse().ok()).unwrap_or(32)
}
const GROUP: &str = "light_update";

fn reference_shaped_blob(n: u32, wavelet: bool) -> nbf_format::AlignedBytes {
    SampleModel::reference_shaped(n, wavelet).build().write().unwrap()
}

fn sun(frame: u32) -> SkyParams {
    SkyParams {
        elevation_degrees: 5.0 + (frame % 60) as f32,
        azimuth_degrees: (frame % 360) as f32,
        ..SkyParams::default()
    }
}

fn main() {
    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(3))
        .configure_from_args();
    let n = resolution();
    let bytes = reference_shaped_blob(n, false);
    let model = Model::parse(&bytes).unwrap();
    let wavelet_bytes = reference_shaped_blob(n, true);
    let wavelet = Model::parse(&wavelet_bytes).unwrap();
    let factored_bytes = SampleModel::reference_shaped_factored(n).build().write().unwrap();
    let factored = Model::parse(&factored_bytes).unwrap();
    let mut octahedral = vec![[0.0f32; 3]; (n * n) as usize];
    let mut light = Box::new(Light::new());
    let mut scratch = Box::new(Scratch::new());
    let mut frame = 0u32;
    let mut group = c.benchmark_group(GROUP);
    group.bench_function("sky_into_octahedral", |b| {
        b.iter(|| {
            frame = frame.wrapping_add(1);
            let sky = Sky::new(black_box(sun(frame))).unwrap();
            sky.octahedral_into(n, 1, &mut octahedral).unwrap();
        })
    });
    Sky::new(sun(1)).unwrap().octahedral_into(n, 1, &mut octahedral).unwrap();
    group.bench_function("encode_light_into", |b| {
        b.iter(|| model.encode_light_into(black_box(&octahedral), &mut scratch, &mut light).unwrap())
    });
    group.bench_function("encode_light_into_wavelet", |b| {
        b.iter(|| wavelet.encode_light_into(black_box(&octahedral), &mut scratch, &mut light).unwrap())
    });
    group.bench_function("encode_light_into_factored", |b| {
        b.iter(|| factored.encode_light_into(black_box(&octahedral), &mut scratch, &mut light).unwrap())
    });
    // The same encode on the portable kernel (no F16C, no FMA): the baseline of the
    // fused f16 kernel, in the same run.
    let mut portable = Box::new(Scratch::new());
    portable.use_kernel(nbf_runtime::Kernel::Portable).unwrap();
    group.bench_function("encode_light_into_portable", |b| {
        b.iter(|| model.encode_light_into(black_box(&octahedral), &mut portable, &mut light).unwrap())
    });
    group.bench_function("gpu_light", |b| b.iter(|| model.gpu_light(black_box(&light)).unwrap()));
    // The sun found and split off the sky's map (`nbf_runtime::sun`), on a copy.
    let mut table = vec![0.0f32; (n as usize).div_ceil(2).pow(2)];
    let angles = SolidAngles::new(Octahedral::new(n), &mut table);
    let mut split = octahedral.clone();
    group.bench_function("split_sun", |b| {
        b.iter(|| {
            split.copy_from_slice(&octahedral);
            split_sun(black_box(&mut split), &angles).unwrap()
        })
    });
    // The map path's first stage, from the same sky as an image.
    let sky = Sky::new(sun(1)).unwrap();
    let (w, h) = (1024u32, 512u32);
    let pixels: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            let (x, y) = (f64::from(i % w) + 0.5, f64::from(i / w) + 0.5);
            let d =
                equirect_direction(std::f64::consts::PI * y / f64::from(h), std::f64::consts::TAU * x / f64::from(w));
            sky.radiance(d.as_vec3())
        })
        .collect();
    let image = Equirect { width: w, height: h, pixels: &pixels };
    group.bench_function("resample_equirect_1024x512", |b| {
        b.iter(|| resample_equirect(black_box(&image), Quat::from_rotation_y(0.3), n, &mut octahedral).unwrap())
    });
    let mut storage = vec![0.0f32; PreparedMap::equirect_storage_len(w, h, n).unwrap()];
    group.bench_function("prepare_equirect_1024x512", |b| {
        b.iter(|| {
            PreparedMap::from_equirect(black_box(&image), n, &mut storage).unwrap();
        })
    });
    let prepared = PreparedMap::from_equirect(&image, n, &mut storage).unwrap();
    let mut angle = 0.0f32;
    group.bench_function("prepared_resample_into", |b| {
        b.iter(|| {
            angle += 0.01;
            prepared.resample_into(Quat::from_rotation_y(black_box(angle)), &mut octahedral).unwrap()
        })
    });
    group.finish();
    c.final_summary();
    report(n);
}

fn report(n: u32) {
    let ms = |name: &str| nbf_tests::criterion_mean_seconds(GROUP, name).map(|s| s * 1e3);
    let (Some(sky), Some(encode), Some(gpu), Some(resample)) =
        (ms("sky_into_octahedral"), ms("encode_light_into"), ms("gpu_light"), ms("resample_equirect_1024x512"))
    else {
        return;
    };
    let portable = ms("encode_light_into_portable").unwrap_or(f64::NAN);
    let prepare = ms("prepare_equirect_1024x512").unwrap_or(f64::NAN);
    let turned = ms("prepared_resample_into").unwrap_or(f64::NAN);
    let wavelet = ms("encode_light_into_wavelet").unwrap_or(f64::NAN);
    let factored = ms("encode_light_into_factored").unwrap_or(f64::NAN);
    let split = ms("split_sun").unwrap_or(f64::NAN);
    let time_of_day = sky + encode + gpu;
    let map = resample + encode + gpu;
    println!("\nlight update at N = {n}, one thread (reference-shaped coded model):");
    println!("  sky into the octahedral map  {sky:>8.3} ms");
    println!(
        "  encode_light_into            {encode:>8.3} ms ({:.2}x the portable kernel's {portable:.3} ms)",
        portable / encode
    );
    println!("  encode_light_into, wavelet   {wavelet:>8.3} ms ({:.2}x the dense projection's time)", wavelet / encode);
    println!(
        "  encode_light_into, factored  {factored:>8.3} ms ({:.2}x the dense projection's time)",
        factored / encode
    );
    println!("  gpu_light                    {gpu:>8.3} ms");
    println!("  time of day, sky to light    {time_of_day:>8.3} ms ({:.2} of the 2 ms budget)", time_of_day / 2.0);
    println!("  a map, resampled to light    {map:>8.3} ms ({:.1}x the sky's)", map / time_of_day);
    let wavelet_day = sky + wavelet + gpu;
    println!("  time of day, wavelet light   {wavelet_day:>8.3} ms ({:.2} of the 2 ms budget)", wavelet_day / 2.0);
    let factored_day = sky + factored + gpu;
    println!("  time of day, factored light  {factored_day:>8.3} ms ({:.2} of the 2 ms budget)", factored_day / 2.0);
    let sun_day = sky + split + factored + gpu;
    println!("  split_sun                    {split:>8.3} ms ({:.2}x the factored encode's)", split / factored);
    println!("  time of day, sun split off   {sun_day:>8.3} ms ({:.2} of the 2 ms budget)", sun_day / 2.0);
    println!("  a map prepared once          {prepare:>8.3} ms");
    println!("  the prepared map turned      {turned:>8.3} ms ({:.3}x resample_equirect's)", turned / resample);
    let turned_light = turned + wavelet + gpu;
    println!("  a map turned, wavelet light  {turned_light:>8.3} ms ({:.2} of the 2 ms budget)", turned_light / 2.0);
    let turned_dense = turned + encode + gpu;
    println!("  a map turned, dense light    {turned_dense:>8.3} ms ({:.2} of the 2 ms budget)", turned_dense / 2.0);
}
