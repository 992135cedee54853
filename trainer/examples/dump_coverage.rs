//! Writes which vertices each pixel of `nbf eval`'s picture blends (the default
//! camera), so that the research prototypes in `docs/research/` score methods with
//! the 8-bit image RMSE of `nbf eval` without rendering.
//!
//! `cargo run --release -p nbf-trainer --example dump_coverage -- SCENE.bake OUT.cov SIZE`
//!
//! Output, little endian: u32 width, u32 height, then per pixel three u32 vertex
//! indices (u32::MAX: background) and three f32 barycentric weights.
use std::io::Write;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() == 4, "usage: dump_coverage SCENE.bake OUT.cov SIZE");
    let bake = nbf_trainer::scene::bake::Bake::open(std::path::Path::new(&args[1]))?;
    let size: u32 = args[3].parse()?;
    let mesh = bake.mesh()?;
    let object = bake.info().floor_first_vertex.map_or(mesh.positions.len(), |f| f as usize);
    let cam = nbf_trainer::eval::render::CameraSettings { width: size, height: size, ..Default::default() };
    let cov = nbf_trainer::eval::render::Coverage::new(&mesh, object, &cam);
    let mut out = std::io::BufWriter::new(std::fs::File::create(&args[2])?);
    out.write_all(&size.to_le_bytes())?;
    out.write_all(&size.to_le_bytes())?;
    for p in &cov.pixels {
        match p {
            Some(h) => {
                let t = mesh.triangles[h.triangle as usize];
                for v in t {
                    out.write_all(&v.to_le_bytes())?;
                }
                for w in h.weights {
                    out.write_all(&w.to_le_bytes())?;
                }
            }
            None => {
                for _ in 0..3 {
                    out.write_all(&u32::MAX.to_le_bytes())?;
                }
                for _ in 0..3 {
                    out.write_all(&0f32.to_le_bytes())?;
                }
            }
        }
    }
    Ok(())
}
