//! Scenes shared by the trainer's tests.

use glam::Vec3;
use nbf_trainer::io::mesh::{Mesh, area_weighted_normals};

/// A `side x side` grid over [-0.5, 0.5]^2 at height `y = lift + amplitude *
/// sin(fx x) cos(fz z)`: a surface whose bumps shadow each other.
pub(crate) fn bumpy_grid(side: u32, lift: f32, amplitude: f32, fx: f32, fz: f32) -> Mesh {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for j in 0..side {
        for i in 0..side {
            let (x, z) = (i as f32 / (side - 1) as f32 - 0.5, j as f32 / (side - 1) as f32 - 0.5);
            positions.push(Vec3::new(x, lift + amplitude * (x * fx).sin() * (z * fz).cos(), z));
            if i + 1 < side && j + 1 < side {
                let a = j * side + i;
                triangles.push([a, a + side, a + 1]);
                triangles.push([a + 1, a + side, a + side + 1]);
            }
        }
    }
    let normals = area_weighted_normals(&positions, &triangles);
    Mesh { positions, normals, triangles }
}

/// Writes `mesh` as a Wavefront OBJ file (positions and triangles; nbf recomputes the
/// normals when it loads it).
#[allow(dead_code)]
pub(crate) fn write_obj(mesh: &Mesh, path: &std::path::Path) {
    use std::fmt::Write as _;
    let mut text = String::new();
    for p in &mesh.positions {
        let _ = writeln!(text, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    std::fs::write(path, text).unwrap();
}
