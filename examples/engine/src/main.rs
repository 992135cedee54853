//! `nbf-engine-example scene.glb sky.exr` (or `scene.glb --time-of-day`): relights an
//! `nbf export --gltf` scene every frame on the GPU, headless, and prints what each
//! stage took.

use clap::Parser;

/// Relights an nbf scene on the GPU, the environment turning a full circle over the
/// frames or, with --time-of-day, a sun crossing a clear sky; writes each frame as a
/// PNG and prints each stage's time.
#[derive(Parser)]
struct Args {
    /// The `.glb` that `nbf export --gltf` wrote.
    scene: std::path::PathBuf,
    /// An equirectangular `.hdr` or `.exr`.
    #[arg(required_unless_present = "time_of_day", conflicts_with = "time_of_day")]
    environment: Option<std::path::PathBuf>,
    /// Light by a clear sky whose sun rises, crosses and sets over the frames,
    /// evaluated into the light every frame (no map, no resample).
    #[arg(long)]
    time_of_day: bool,
    /// The sky's turbidity with --time-of-day, 1.7 to 10.
    #[arg(long, default_value_t = 3.0)]
    turbidity: f32,
    /// Frames to draw.
    #[arg(long, default_value_t = 8)]
    frames: u32,
    /// Picture width and height.
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Where the PNGs go.
    #[arg(long, default_value = "frames")]
    out: std::path::PathBuf,
    /// Make each frame's light on the GPU (the sky or the turned map, and the light
    /// encoder, as compute passes) instead of on one CPU thread.
    #[arg(long)]
    light_on_gpu: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let settings = nbf_engine_example::Settings {
        scene: args.scene,
        lighting: match args.environment {
            Some(path) => nbf_engine_example::FrameLight::Map(path),
            None => nbf_engine_example::FrameLight::TimeOfDay { turbidity: args.turbidity },
        },
        frames: args.frames.max(1),
        width: args.size,
        height: args.size,
        albedo: [0.8; 3],
        out: args.out,
        light_on_gpu: args.light_on_gpu,
    };
    println!(
        "frame | {} (CPU) | encode_light (CPU) | gpu_light (CPU) | light update ({}) | shade (GPU) | draw (GPU) | read back + PNG | for scale: shade on 1 CPU thread",
        if args.time_of_day { "sky" } else { "resample" },
        if args.light_on_gpu { "GPU" } else { "CPU" }
    );
    println!("---|---|---|---|---|---|---|---|---");
    let times = nbf_engine_example::run(&settings, |frame, t| {
        println!(
            "{frame} | {:.3} ms | {:.3} ms | {:.3} ms | {:.3} ms | {:.2} ms | {:.2} ms | {:.1} ms | {:.2} ms",
            t.environment,
            t.encode_light,
            t.gpu_light,
            t.light_update(),
            t.shade,
            t.draw,
            t.read_back,
            t.cpu_shade
        );
    })?;
    // Medians: the first frame also builds pipelines.
    let median = |f: fn(&nbf_engine_example::FrameTimes) -> f64| {
        let mut v: Vec<f64> = times.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "median | {:.3} ms | {:.3} ms | {:.3} ms | {:.3} ms | {:.2} ms | {:.2} ms | {:.1} ms | {:.2} ms",
        median(|t| t.environment),
        median(|t| t.encode_light),
        median(|t| t.gpu_light),
        median(|t| t.light_update()),
        median(|t| t.shade),
        median(|t| t.draw),
        median(|t| t.read_back),
        median(|t| t.cpu_shade)
    );
    if !args.light_on_gpu {
        println!(
            "shade on the GPU: {:.2}x the time on one CPU thread (the median frame)",
            median(|t| t.shade) / median(|t| t.cpu_shade)
        );
    }
    println!("{} frames in {}", times.len(), settings.out.display());
    Ok(())
}
