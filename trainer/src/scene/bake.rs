//! Baking transfer functions: for every vertex, `T'_t = V(w) max(0, n.w)` averaged
//! over K directions spread evenly inside each texel `t` of the shared octahedral map.
//!
//! Deterministic: each sample's jitter comes from a hash of (seed, vertex, texel,
//! sample), so a bake is bit-identical across runs, thread counts and shards.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail, ensure};
use glam::{Vec2, Vec3};
use half::f16;
use nbf_runtime::octahedral::Octahedral;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::fit::rng::mix;
use crate::io::datafile::{ArraySpec, DataFile, DataFileWriter, Dtype, Kind, check_resolution};
use crate::io::mesh::Mesh;
use crate::scene::list::{Assembled, Part};
use crate::scene::raycast::Scene;

/// How to bake.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BakeSettings {
    /// Octahedral map side N.
    pub resolution: u32,
    /// Jittered rays per texel K.
    pub rays_per_texel: u32,
    /// Ray origins are offset along the normal by this times the scene's bounding
    /// box diagonal, so that a surface does not shadow itself.
    pub epsilon: f32,
    /// Seed of the jitter.
    pub seed: u64,
}

impl Default for BakeSettings {
    fn default() -> Self {
        Self { resolution: 32, rays_per_texel: 4, epsilon: 1e-4, seed: 0 }
    }
}

/// What a bake did.
#[derive(Debug, Clone, Copy, Default)]
pub struct BakeStats {
    /// Vertices baked.
    pub vertices: usize,
    /// Shadow rays traced (directions below the horizon need none).
    pub rays: u64,
    /// Wall time in seconds.
    pub seconds: f64,
}

/// Where sample `sample` of `k` falls inside its texel, in [0, 1)^2: a Fibonacci
/// lattice of k points (evenly spread for any k, unlike independent draws), shifted
/// by a hash of (seed, vertex, texel) (a Cranley-Patterson rotation, so that every
/// texel's estimate stays unbiased). A shadow edge across a texel then converges
/// about as k^-3/4 instead of k^-1/2.
fn jitter(seed: u64, vertex: u32, texel: u32, sample: u32, k: u32) -> Vec2 {
    /// 1 / golden ratio.
    const PHI_INV: f64 = 0.618_033_988_749_894_9;
    let h = mix(seed ^ mix(u64::from(vertex) << 32 | u64::from(texel)));
    let shift = ((h >> 40) as f64 / (1u64 << 24) as f64, ((h >> 16) & 0xff_ffff) as f64 / (1u64 << 24) as f64);
    let lattice = ((f64::from(sample) + 0.5) / f64::from(k), f64::from(sample) * PHI_INV);
    Vec2::new((lattice.0 + shift.0).fract() as f32, (lattice.1 + shift.1).fract() as f32)
}

/// Bakes one vertex into `out` (N * N values); returns the rays traced.
pub fn bake_vertex(
    scene: &Scene,
    settings: &BakeSettings,
    vertex: u32,
    position: Vec3,
    normal: Vec3,
    offset: f32,
    out: &mut [f16],
) -> u64 {
    let n = settings.resolution;
    let k = settings.rays_per_texel.max(1);
    let origin = position + normal * offset;
    let mut rays = 0;
    for (t, value) in out.iter_mut().enumerate() {
        let (i, j) = (t as u32 % n, t as u32 / n);
        let mut sum = 0.0f32;
        for s in 0..k {
            let xi = jitter(settings.seed, vertex, t as u32, s, k);
            let p = Vec2::new((i as f32 + xi.x) / n as f32, (j as f32 + xi.y) / n as f32) * 2.0 - 1.0;
            let dir = Octahedral::decode(p);
            let cosine = normal.dot(dir);
            if cosine > 0.0 {
                rays += 1;
                if scene.unoccluded(origin, dir) {
                    sum += cosine;
                }
            }
        }
        *value = f16::from_f32(sum / k as f32);
    }
    rays
}

/// Vertices per parallel work item, and work items per batch kept in memory.
const CHUNK: usize = 128;
const BATCH: usize = 64;

/// Bakes `range` of the mesh's vertices, handing each vertex's N * N values to
/// `sink` in vertex order.
pub fn bake_range(
    mesh: &Mesh,
    scene: &Scene,
    settings: &BakeSettings,
    range: Range<u32>,
    progress: &indicatif::ProgressBar,
    mut sink: impl FnMut(&[f16]) -> anyhow::Result<()>,
) -> anyhow::Result<BakeStats> {
    let start = Instant::now();
    let texels = (settings.resolution * settings.resolution) as usize;
    let offset = settings.epsilon * mesh.scale();
    let vertices: Vec<u32> = range.collect();
    let mut stats = BakeStats::default();
    for batch in vertices.chunks(CHUNK * BATCH) {
        let results: Vec<(Vec<f16>, u64)> = batch
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut values = vec![f16::ZERO; chunk.len() * texels];
                let mut rays = 0;
                for (&v, out) in chunk.iter().zip(values.chunks_exact_mut(texels)) {
                    let (p, n) = (mesh.positions[v as usize], mesh.normals[v as usize]);
                    rays += bake_vertex(scene, settings, v, p, n, offset, out);
                }
                progress.inc(chunk.len() as u64);
                (values, rays)
            })
            .collect();
        for (values, rays) in results {
            sink(&values)?;
            stats.rays += rays;
        }
        stats.vertices += batch.len();
    }
    stats.seconds = start.elapsed().as_secs_f64();
    Ok(stats)
}

/// The metadata of a bake file (`trainer/DATASET.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BakeInfo {
    /// How it was baked.
    pub settings: BakeSettings,
    /// Vertices of the whole mesh (object and floor).
    pub total_vertices: u32,
    /// First vertex whose transfer this file holds.
    pub first_vertex: u32,
    /// Vertices whose transfer this file holds.
    pub vertex_count: u32,
    /// First floor vertex, when the scene has a floor (floor vertices come last).
    pub floor_first_vertex: Option<u32>,
    /// The mesh file it came from.
    pub source: String,
    /// CRC-32 of positions and triangles: shards of one mesh agree on it.
    pub mesh_crc: u32,
}

fn mesh_crc(mesh: &Mesh) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytemuck::cast_slice(&mesh.positions));
    h.update(bytemuck::cast_slice(&mesh.triangles));
    h.finalize()
}

fn specs(mesh: &Mesh, rows: u32, texels: u64) -> Vec<ArraySpec> {
    vec![
        ArraySpec::new("positions", Dtype::F32, mesh.positions.len() as u64, 3),
        ArraySpec::new("normals", Dtype::F32, mesh.normals.len() as u64, 3),
        ArraySpec::new("triangles", Dtype::U32, mesh.triangles.len() as u64, 3),
        ArraySpec::new("transfer", Dtype::F16, u64::from(rows), texels),
    ]
}

fn write_mesh(writer: &mut DataFileWriter, mesh: &Mesh) -> anyhow::Result<()> {
    writer.write(bytemuck::cast_slice(&mesh.positions))?;
    writer.write(bytemuck::cast_slice(&mesh.normals))?;
    writer.write(bytemuck::cast_slice(&mesh.triangles))
}

/// Bakes `range` (all vertices when `None`) of `mesh` into the bake file `out`,
/// streaming the transfer images to disk; the file appears only when complete.
pub fn bake_to_file(
    mesh: &Mesh,
    floor_first_vertex: Option<u32>,
    source: &str,
    settings: &BakeSettings,
    range: Option<Range<u32>>,
    out: &Path,
) -> anyhow::Result<BakeStats> {
    let scene = Scene::new(&mesh.positions, &mesh.triangles);
    let whole = Placed { world: mesh, scene: &scene, stored: mesh, first: 0 };
    bake_placed(&whole, floor_first_vertex, source, settings, range, out)
}

/// One part of a scene list (`Assembled::parts`) baked against the whole scene into
/// the bake file `out`: the part's own mesh, `range` of its vertices (all of them
/// when `None`). `scene` is the ray caster over `assembled.mesh`, shared by the parts.
pub fn bake_part_to_file(
    assembled: &Assembled,
    scene: &Scene,
    part: &Part,
    settings: &BakeSettings,
    range: Option<Range<u32>>,
    out: &Path,
) -> anyhow::Result<BakeStats> {
    let stored = assembled.part_mesh(part);
    let placed = Placed { world: &assembled.mesh, scene, stored: &stored, first: part.vertices.start };
    bake_placed(&placed, part.floor.then_some(0), &part.source, settings, range, out)
}

/// A mesh whose vertex `i` is vertex `first + i` of the `world` the rays see.
struct Placed<'a> {
    world: &'a Mesh,
    scene: &'a Scene,
    stored: &'a Mesh,
    first: u32,
}

fn bake_placed(
    placed: &Placed<'_>,
    floor_first_vertex: Option<u32>,
    source: &str,
    settings: &BakeSettings,
    range: Option<Range<u32>>,
    out: &Path,
) -> anyhow::Result<BakeStats> {
    ensure!((1..=256).contains(&settings.resolution), "--res must be 1..=256");
    ensure!(settings.rays_per_texel >= 1, "--rays-per-texel must be at least 1");
    let mesh = placed.stored;
    let total = mesh.positions.len() as u32;
    let range = range.unwrap_or(0..total);
    ensure!(range.start < range.end && range.end <= total, "--vertices {range:?} is outside the mesh's 0..{total}");
    let texels = u64::from(settings.resolution * settings.resolution);
    let info = BakeInfo {
        settings: *settings,
        total_vertices: total,
        first_vertex: range.start,
        vertex_count: range.end - range.start,
        floor_first_vertex,
        source: source.into(),
        mesh_crc: mesh_crc(mesh),
    };
    let mut writer =
        DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&info)?, specs(mesh, info.vertex_count, texels))?;
    write_mesh(&mut writer, mesh)?;
    let progress = crate::io::progress::bar(u64::from(info.vertex_count), "baking");
    let world_range = placed.first + range.start..placed.first + range.end;
    let stats = bake_range(placed.world, placed.scene, settings, world_range, &progress, |values| {
        writer.write(bytemuck::cast_slice(values))
    })?;
    progress.finish_and_clear();
    writer.finish()?;
    Ok(stats)
}

/// A bake file, memory-mapped.
pub struct Bake {
    file: DataFile,
    info: BakeInfo,
}

impl Bake {
    /// Opens and validates a bake file.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let file = DataFile::open(path)?;
        file.expect_kind(Kind::Bake)?;
        let info: BakeInfo = serde_json::from_value(file.metadata().clone())
            .with_context(|| format!("{}: bad bake metadata", path.display()))?;
        check_resolution(path, info.settings.resolution)?;
        let name = path.display();
        let end = info.first_vertex.checked_add(info.vertex_count);
        ensure!(
            end.is_some_and(|end| end <= info.total_vertices)
                && info.floor_first_vertex.is_none_or(|f| f <= info.total_vertices),
            "{name}: the vertex ranges of the metadata lie outside the mesh's {} vertices",
            info.total_vertices
        );
        let bake = Self { file, info };
        let (_, rows) = bake.file.f16("transfer", bake.texels() as u64)?;
        ensure!(
            rows == u64::from(bake.info.vertex_count),
            "{}: transfer rows differ from the metadata",
            path.display()
        );
        let (_, positions) = bake.file.f32("positions", 3)?;
        ensure!(
            positions == u64::from(bake.info.total_vertices),
            "{}: vertex count differs from the metadata",
            path.display()
        );
        let (_, normals) = bake.file.f32("normals", 3)?;
        ensure!(normals == positions, "{name}: {normals} normals for {positions} positions");
        let (triangles, _) = bake.file.u32("triangles", 3)?;
        if let Some(i) = triangles.iter().position(|&i| i >= bake.info.total_vertices) {
            bail!("{name}: triangle {} names vertex {}, of {} vertices", i / 3, triangles[i], bake.info.total_vertices);
        }
        Ok(bake)
    }

    /// Its metadata.
    pub fn info(&self) -> &BakeInfo {
        &self.info
    }

    /// N * N.
    pub fn texels(&self) -> usize {
        (self.info.settings.resolution * self.info.settings.resolution) as usize
    }

    /// The whole mesh (object and floor).
    pub fn mesh(&self) -> anyhow::Result<Mesh> {
        let (p, _) = self.file.f32("positions", 3)?;
        let (n, _) = self.file.f32("normals", 3)?;
        let (t, _) = self.file.u32("triangles", 3)?;
        Ok(Mesh {
            positions: p.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect(),
            normals: n.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect(),
            triangles: t.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        })
    }

    /// Transfer images of the file's vertices, row after row (N * N values each).
    pub fn transfer(&self) -> anyhow::Result<&[f16]> {
        Ok(self.file.f16("transfer", self.texels() as u64)?.0)
    }

    /// The transfer image of vertex `v` (a vertex of the whole mesh).
    pub fn transfer_of(&self, v: u32) -> anyhow::Result<&[f16]> {
        let row = v.checked_sub(self.info.first_vertex).filter(|&r| r < self.info.vertex_count);
        let row = row.with_context(|| format!("vertex {v} is not in this bake's range"))? as usize;
        Ok(&self.transfer()?[row * self.texels()..(row + 1) * self.texels()])
    }
}

/// Joins shards of one mesh, baked with the same settings, into one file.
pub fn merge(shards: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let mut bakes: Vec<Bake> = shards.iter().map(|p| Bake::open(p)).collect::<anyhow::Result<_>>()?;
    bakes.sort_by_key(|b| b.info.first_vertex);
    let Some(first) = bakes.first() else { bail!("no shards to merge") };
    // Each shard must start where the one before it ends: a farm's lost or repeated
    // task shows here, named by its file and vertex range.
    let mut expected = 0;
    let mut previous: Option<&Bake> = None;
    for b in &bakes {
        let name = b.file.path().display();
        ensure!(b.info.mesh_crc == first.info.mesh_crc, "{name} is a bake of a different mesh");
        ensure!(b.info.settings == first.info.settings, "{name} was baked with different settings");
        let (start, end) = (b.info.first_vertex, b.info.first_vertex + b.info.vertex_count);
        match previous {
            Some(p) if start < expected => {
                let (p_start, p_end) = (p.info.first_vertex, p.info.first_vertex + p.info.vertex_count);
                let what = if (p_start, p_end) == (start, end) { "duplicates" } else { "overlaps" };
                bail!(
                    "shard {name} (vertices {start}..{end}) {what} {} (vertices {p_start}..{p_end})",
                    p.file.path().display()
                )
            }
            _ => ensure!(
                start == expected,
                "vertices {expected}..{start} are in no shard: a shard is missing before {name} (vertices {start}..{end})"
            ),
        }
        expected = end;
        previous = Some(b);
    }
    ensure!(
        expected == first.info.total_vertices,
        "vertices {expected}..{} of the mesh are in no shard: the last shard is missing",
        first.info.total_vertices
    );
    let mesh = first.mesh()?;
    let info = BakeInfo { first_vertex: 0, vertex_count: expected, ..first.info.clone() };
    let texels = first.texels() as u64;
    let mut writer =
        DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&info)?, specs(&mesh, expected, texels))?;
    write_mesh(&mut writer, &mesh)?;
    for b in &bakes {
        writer.write(bytemuck::cast_slice(b.transfer()?))?;
    }
    writer.finish()?;
    Ok(())
}
