//! Triangle meshes: loading PLY, OBJ, OFF and glTF (optionally gzip-compressed), cleaning
//! them, vertex normals, the up axis, and the floor that receives the shadow.

pub mod gltf;
mod obj;
mod off;
mod ply;

use std::fmt;
use std::io::Read;
use std::path::Path;

use anyhow::{Context as _, bail};
use glam::Vec3;

/// An indexed triangle mesh in nbf's world frame (Y up).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit vertex normals, one per position.
    pub normals: Vec<Vec3>,
    /// Counter-clockwise triangles (seen from outside).
    pub triangles: Vec<[u32; 3]>,
}

/// What loading had to repair, for the user to see.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Polygons with more than 3 vertices, split into fans.
    pub polygons_triangulated: usize,
    /// Triangles dropped for repeated indices or zero area.
    pub degenerate_triangles_skipped: usize,
    /// Vertices that no triangle uses (kept; their normal is +Y).
    pub unreferenced_vertices: usize,
    /// Whether the normals came from the file (else area-weighted from the triangles).
    pub normals_from_file: bool,
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} polygons triangulated, {} degenerate triangles skipped, {} unreferenced vertices, normals {}",
            self.polygons_triangulated,
            self.degenerate_triangles_skipped,
            self.unreferenced_vertices,
            if self.normals_from_file { "from the file" } else { "area-weighted" }
        )
    }
}

/// Which axis of the file points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// +Y up (the Stanford dragon, glTF): unchanged.
    #[default]
    Y,
    /// +Z up (many CAD and scan files): rotated so that +Z becomes +Y.
    Z,
}

impl UpAxis {
    /// The point in nbf's Y-up frame.
    pub fn to_world(self, p: Vec3) -> Vec3 {
        match self {
            UpAxis::Y => p,
            UpAxis::Z => Vec3::new(p.x, p.z, -p.y),
        }
    }
}

/// What a format parser returns before cleaning: polygons and optional normals.
#[derive(Debug, Default)]
pub(crate) struct RawMesh {
    pub(crate) positions: Vec<Vec3>,
    pub(crate) normals: Option<Vec<Vec3>>,
    pub(crate) polygons: Vec<Vec<u32>>,
}

/// Loads a mesh by extension (`.ply`, `.obj`, `.off`, `.gltf`, `.glb`, each optionally `.gz`), in
/// nbf's frame for the given up axis. Errors name the file and what is wrong.
pub fn load(path: &Path, up: UpAxis) -> anyhow::Result<(Mesh, LoadReport)> {
    let name = path.to_string_lossy();
    let lower = name.to_ascii_lowercase();
    let (stem, gz) = match lower.strip_suffix(".gz") {
        Some(stem) => (stem.to_string(), true),
        None => (lower.clone(), false),
    };
    anyhow::ensure!(!path.is_dir(), "{name} is a directory, not a mesh file");
    let file = std::fs::File::open(path).with_context(|| format!("cannot open mesh {name}"))?;
    let mut reader: Box<dyn Read> = if gz {
        Box::new(flate2::read::MultiGzDecoder::new(std::io::BufReader::new(file)))
    } else {
        Box::new(std::io::BufReader::new(file))
    };
    let failed = || if gz { format!("{name}: not a valid gzip file") } else { format!("cannot read {name}") };
    // The magic first, so that a compressed bomb of zeros is refused after 4 KB, not 4 GB.
    let mut bytes = Vec::new();
    reader.by_ref().take(4096).read_to_end(&mut bytes).with_context(failed)?;
    if stem.ends_with(".ply") {
        let start = bytes.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(bytes.len());
        anyhow::ensure!(bytes[start..].starts_with(b"ply"), "{name}: not a PLY file (it does not start with \"ply\")");
    }
    reader.take(MAX_MESH_BYTES).read_to_end(&mut bytes).with_context(failed)?;
    anyhow::ensure!(
        (bytes.len() as u64) < MAX_MESH_BYTES,
        "{name}: more than {} GiB{}; nbf reads meshes whole",
        MAX_MESH_BYTES >> 30,
        if gz { " once decompressed" } else { "" }
    );
    let raw = if stem.ends_with(".ply") {
        ply::parse(&bytes)
    } else if stem.ends_with(".obj") {
        obj::parse(&bytes)
    } else if stem.ends_with(".off") {
        off::parse(&bytes)
    } else if stem.ends_with(".gltf") || stem.ends_with(".glb") {
        self::gltf::parse(path, &bytes)
    } else {
        bail!("{name}: unknown mesh format (expected .ply, .obj, .off, .gltf or .glb, optionally .gz)")
    }
    .with_context(|| format!("cannot parse mesh {name}"))?;
    build(raw, up).with_context(|| format!("bad mesh {name}"))
}

/// The largest mesh file nbf reads (decompressed).
const MAX_MESH_BYTES: u64 = 4 << 30;

/// The largest coordinate magnitude accepted: far below where the ray caster's
/// squared distances and bounds overflow f32.
const MAX_COORDINATE: f32 = 1e15;

/// Validates and triangulates a parsed mesh, and computes normals where it has none.
pub(crate) fn build(raw: RawMesh, up: UpAxis) -> anyhow::Result<(Mesh, LoadReport)> {
    let mut report = LoadReport::default();
    if raw.positions.is_empty() {
        bail!("the mesh has no vertices");
    }
    if let Some(i) = raw.positions.iter().position(|p| !p.is_finite()) {
        bail!("vertex {i} has a NaN or infinite coordinate: {}", raw.positions[i]);
    }
    if let Some(i) = raw.positions.iter().position(|p| p.abs().max_element() > MAX_COORDINATE) {
        bail!("vertex {i} has a coordinate beyond {MAX_COORDINATE:e}: {} (rescale the mesh)", raw.positions[i]);
    }
    let positions: Vec<Vec3> = raw.positions.iter().map(|&p| up.to_world(p)).collect();
    let count = positions.len() as u32;
    let mut triangles = Vec::with_capacity(raw.polygons.len());
    for (f, polygon) in raw.polygons.iter().enumerate() {
        if polygon.len() < 3 {
            bail!("face {f} has {} vertices; a face needs at least 3", polygon.len());
        }
        if let Some(&bad) = polygon.iter().find(|&&i| i >= count) {
            bail!("face {f} uses vertex {bad}, but the mesh has only {count} vertices");
        }
        if polygon.len() > 3 {
            report.polygons_triangulated += 1;
        }
        for k in 1..polygon.len() - 1 {
            let t = [polygon[0], polygon[k], polygon[k + 1]];
            let [a, b, c] = t.map(|i| positions[i as usize]);
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || (b - a).cross(c - a).length_squared() == 0.0 {
                report.degenerate_triangles_skipped += 1;
            } else {
                triangles.push(t);
            }
        }
    }
    if triangles.is_empty() {
        bail!("the mesh has no non-degenerate triangles");
    }
    let mut used = vec![false; positions.len()];
    for t in &triangles {
        for &i in t {
            used[i as usize] = true;
        }
    }
    report.unreferenced_vertices = used.iter().filter(|&&u| !u).count();
    let file_normals = raw
        .normals
        .filter(|n| n.len() == positions.len() && n.iter().all(|v| v.is_finite() && v.length_squared() > 0.0));
    let normals = match file_normals {
        Some(normals) => {
            report.normals_from_file = true;
            normals.iter().map(|&n| up.to_world(n).normalize()).collect()
        }
        None => area_weighted_normals(&positions, &triangles),
    };
    Ok((Mesh { positions, normals, triangles }, report))
}

/// Each vertex's normal: the sum of its triangles' (unnormalized) normals, which
/// weights them by area; +Y for a vertex that no triangle touches.
pub fn area_weighted_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut sums = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            sums[i as usize] += n;
        }
    }
    sums.into_iter().map(|n| n.try_normalize().unwrap_or(Vec3::Y)).collect()
}

impl Mesh {
    /// The surface each vertex stands for: a third of the area of every triangle it
    /// is a corner of. What a camera sees of a vertex grows with it, so fitting errors
    /// are weighted by it.
    pub fn vertex_areas(&self) -> Vec<f32> {
        let mut areas = vec![0.0f64; self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
            let third = (b - a).cross(c - a).length() / 6.0;
            for &i in t {
                areas[i as usize] += third;
            }
        }
        areas.into_iter().map(|a| a as f32).collect()
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions
            .iter()
            .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), &p| (lo.min(p), hi.max(p)))
    }

    /// Length of the bounding box diagonal: the scale every epsilon is relative to.
    pub fn scale(&self) -> f32 {
        let (lo, hi) = self.bounds();
        (hi - lo).length()
    }

    /// Appends a floor: a square of `resolution x resolution` vertices (normal +Y)
    /// just under the lowest point, centred under the object, `size` times the
    /// object's larger horizontal extent. Returns the floor's first vertex index.
    pub fn add_floor(&mut self, size: f32, resolution: u32) -> u32 {
        let (lo, hi) = self.bounds();
        let extent = (hi.x - lo.x).max(hi.z - lo.z) * size;
        let centre = (lo + hi) * 0.5;
        let y = lo.y - 1e-4 * (hi - lo).length();
        let first = self.positions.len() as u32;
        let r = resolution.max(2);
        for j in 0..r {
            for i in 0..r {
                let (u, v) = (i as f32 / (r - 1) as f32 - 0.5, j as f32 / (r - 1) as f32 - 0.5);
                self.positions.push(Vec3::new(centre.x + u * extent, y, centre.z + v * extent));
                self.normals.push(Vec3::Y);
            }
        }
        for j in 0..r - 1 {
            for i in 0..r - 1 {
                let at = |i: u32, j: u32| first + j * r + i;
                // Counter-clockwise seen from +Y: (i, j) -> (i, j+1) -> (i+1, j).
                self.triangles.push([at(i, j), at(i, j + 1), at(i + 1, j)]);
                self.triangles.push([at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)]);
            }
        }
        first
    }
}
