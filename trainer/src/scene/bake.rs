//! Baking transfer functions: for every vertex, `T'_t = V(w) max(0, n.w)` averaged
//! over K directions spread evenly inside each texel `t` of the shared octahedral map.
//!
//! Deterministic: each sample's jitter comes from a hash of (seed, vertex, texel,
//! sample), so a bake is bit-identical across runs, thread counts and shards.
//!
//! What a file stores is what its rays measured, without waste ([`BakeStorage`]): with
//! one ray per texel a texel's visibility is one bit, and its cosine follows from the
//! vertex normal and the texel's mean direction ([`TransferRows`]); with more rays,
//! the averages as f16.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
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
use crate::scene::raycast::RayScene;
use crate::scene::truth::mean_directions;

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
    /// Rays added to each texel on a shadow edge or the horizon (0: none): where the
    /// first rays of the texel or of a neighbouring texel disagree, or the texel
    /// straddles the normal's horizon. Every other texel is whole above the horizon
    /// and wholly seen or wholly blocked by its rays and its neighbours', and takes
    /// its exact mean cosine times that visibility ([`bake_vertex_adaptive`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub edge_rays: u32,
}

/// Bakes without edge rays keep the metadata they had before edge rays existed.
fn is_zero(rays: &u32) -> bool {
    *rays == 0
}

impl Default for BakeSettings {
    fn default() -> Self {
        Self { resolution: 32, rays_per_texel: 4, epsilon: 1e-4, seed: 0, edge_rays: 0 }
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

/// The direction of sample `sample` of `k` in texel `t` of vertex `vertex`.
#[inline]
fn sample_direction(settings: &BakeSettings, vertex: u32, t: u32, sample: u32, k: u32) -> Vec3 {
    let n = settings.resolution;
    let (i, j) = (t % n, t / n);
    let xi = jitter(settings.seed, vertex, t, sample, k);
    let p = Vec2::new((i as f32 + xi.x) / n as f32, (j as f32 + xi.y) / n as f32) * 2.0 - 1.0;
    Octahedral::decode(p)
}

/// Bakes one vertex into `out` (N * N values); returns the rays traced.
pub fn bake_vertex(
    scene: &RayScene,
    settings: &BakeSettings,
    vertex: u32,
    position: Vec3,
    normal: Vec3,
    offset: f32,
    out: &mut [f16],
) -> u64 {
    let k = settings.rays_per_texel.max(1);
    let origin = position + normal * offset;
    let mut rays = 0;
    for (t, value) in out.iter_mut().enumerate() {
        let mut sum = 0.0f32;
        for s in 0..k {
            let dir = sample_direction(settings, vertex, t as u32, s, k);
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

/// What the adaptive bake knows of every texel of side N: its mean direction and its
/// corners' directions, by which it tells a texel whole above a normal's horizon.
pub struct TexelTables {
    n: u32,
    mean: Vec<Vec3>,
    /// `(N + 1)^2` corner directions, row-major.
    corners: Vec<Vec3>,
}

impl TexelTables {
    /// The tables of side `n`.
    pub fn new(n: u32) -> Self {
        let corners = (0..(n + 1) * (n + 1))
            .map(|c| {
                let (i, j) = (c % (n + 1), c / (n + 1));
                Octahedral::decode(Vec2::new(i as f32, j as f32) / n as f32 * 2.0 - 1.0)
            })
            .collect();
        Self { n, mean: mean_directions(n), corners }
    }

    /// Whether texel `(i, j)` lies whole above the horizon of `normal` (its corners
    /// do: a texel of the map is small and convex enough that the horizon cannot cut
    /// it without separating two of them).
    fn above_horizon(&self, normal: Vec3, i: u32, j: u32) -> bool {
        let row = self.n + 1;
        [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)]
            .iter()
            .all(|&(a, b)| normal.dot(self.corners[(b * row + a) as usize]) > 0.0)
    }
}

/// The texel across from `(i, j)` by `(di, dj)`, with the octahedral map's folds: past
/// the square's edge the map continues mirrored (texel `(-1, j)` is `(0, N - 1 - j)`).
fn neighbour(n: u32, i: u32, j: u32, di: i32, dj: i32) -> (u32, u32) {
    let (n, mut i, mut j) = (n as i64, i as i64 + di as i64, j as i64 + dj as i64);
    if i < 0 || i >= n {
        (i, j) = (i.clamp(0, n - 1), n - 1 - j);
    }
    if j < 0 || j >= n {
        (i, j) = (n - 1 - i, j.clamp(0, n - 1));
    }
    (i.clamp(0, n - 1) as u32, j.clamp(0, n - 1) as u32)
}

/// A texel's first rays above the horizon: some escaped.
const SEEN: u8 = 1;
/// Some were blocked.
const BLOCKED: u8 = 2;

/// Bakes one vertex into `out` (N * N values) adaptively; returns the rays traced.
/// First `rays_per_texel` rays per texel; then `edge_rays` more in each texel on a
/// shadow edge (its first rays, or those of one of its 8 neighbours, disagree) or on
/// the horizon, which averages all its rays. Every other texel is whole above the
/// horizon and wholly seen or wholly blocked: `T'` is its visibility times its exact
/// mean cosine, with no noise from where the rays fell.
#[allow(clippy::too_many_arguments)]
pub fn bake_vertex_adaptive(
    scene: &RayScene,
    settings: &BakeSettings,
    tables: &TexelTables,
    vertex: u32,
    position: Vec3,
    normal: Vec3,
    offset: f32,
    out: &mut [f16],
) -> u64 {
    let (n, k, extra) = (settings.resolution, settings.rays_per_texel.max(1), settings.edge_rays);
    let origin = position + normal * offset;
    let mut rays = 0;
    let mut trace = |t: u32, sample: u32, count: u32, salt: u64, state: &mut u8| -> f32 {
        let dir = sample_direction(&BakeSettings { seed: settings.seed ^ salt, ..*settings }, vertex, t, sample, count);
        let cosine = normal.dot(dir);
        if cosine <= 0.0 {
            return 0.0;
        }
        rays += 1;
        if scene.unoccluded(origin, dir) {
            *state |= SEEN;
            cosine
        } else {
            *state |= BLOCKED;
            0.0
        }
    };
    let texels = (n * n) as usize;
    let mut sums = vec![0.0f32; texels];
    let mut states = vec![0u8; texels];
    for t in 0..n * n {
        let (sum, state) = (&mut sums[t as usize], &mut states[t as usize]);
        *sum = (0..k).map(|s| trace(t, s, k, 0, state)).sum();
    }
    /// Salt of the edge rays' jitter: a lattice of their own in each texel.
    const EDGE_SALT: u64 = 0xed9e_5a17;
    for t in 0..n * n {
        let (i, j) = (t % n, t / n);
        let mut around = 0;
        for (di, dj) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (0, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
            let (a, b) = neighbour(n, i, j, di, dj);
            around |= states[(b * n + a) as usize];
        }
        let whole = tables.above_horizon(normal, i, j);
        let value = if whole && around != SEEN | BLOCKED {
            if states[t as usize] & SEEN != 0 { normal.dot(tables.mean[t as usize]).max(0.0) } else { 0.0 }
        } else if !whole && around == 0 && normal.dot(tables.mean[t as usize]) <= 0.0 {
            // Below the horizon, and no ray of the texel or around it rose above it.
            0.0
        } else {
            let mut state = 0;
            let more: f32 = (0..extra).map(|s| trace(t, s, extra, EDGE_SALT, &mut state)).sum();
            (sums[t as usize] + more) / (k + extra) as f32
        };
        out[t as usize] = f16::from_f32(value);
    }
    rays
}

/// Bakes one vertex's visibility at one ray per texel into `out` (a bit per texel,
/// texel `t` at bit `t % 32` of word `t / 32`; [`visibility_words`] words), set where
/// the texel's ray is above the horizon and escapes. Returns the rays traced.
pub fn bake_visibility(
    scene: &RayScene,
    settings: &BakeSettings,
    vertex: u32,
    position: Vec3,
    normal: Vec3,
    offset: f32,
    out: &mut [u32],
) -> u64 {
    let origin = position + normal * offset;
    let mut rays = 0;
    out.fill(0);
    for t in 0..settings.resolution * settings.resolution {
        let dir = sample_direction(settings, vertex, t, 0, 1);
        if normal.dot(dir) > 0.0 {
            rays += 1;
            if scene.unoccluded(origin, dir) {
                out[(t / 32) as usize] |= 1 << (t % 32);
            }
        }
    }
    rays
}

/// u32 words of one vertex's visibility bits at side `n`.
pub fn visibility_words(n: u32) -> usize {
    (n as usize * n as usize).div_ceil(32)
}

/// Vertices per parallel work item, and at most work items per batch kept in memory.
const CHUNK: usize = 128;
const BATCH: usize = 64;
/// Bytes of values a batch holds at most: at N = 128 a batch of 64 chunks of transfer
/// images is 256 MiB; at N = 1024 a batch is only a few chunks.
const BATCH_BYTES: usize = 256 << 20;

/// Runs `per_vertex` (vertex, its `width` values; returns its rays) over `vertices`
/// in parallel, handing the values to `sink` in vertex order, a batch at a time.
fn bake_batches<T: Copy + Default + Send>(
    vertices: Range<u32>,
    width: usize,
    progress: &indicatif::ProgressBar,
    per_vertex: impl Fn(u32, &mut [T]) -> u64 + Sync,
    mut sink: impl FnMut(&[T]) -> anyhow::Result<()>,
) -> anyhow::Result<BakeStats> {
    let start = Instant::now();
    let vertices: Vec<u32> = vertices.collect();
    let mut stats = BakeStats::default();
    let row_bytes = (width * std::mem::size_of::<T>()).max(1);
    let per_batch = (BATCH_BYTES / row_bytes / CHUNK).clamp(1, BATCH) * CHUNK;
    for batch in vertices.chunks(per_batch) {
        let results: Vec<(Vec<T>, u64)> = batch
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut values = vec![T::default(); chunk.len() * width];
                let rays = chunk.iter().zip(values.chunks_exact_mut(width)).map(|(&v, out)| per_vertex(v, out)).sum();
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

/// Bakes `range` of the mesh's vertices, handing each vertex's N * N values to
/// `sink` in vertex order.
pub fn bake_range(
    mesh: &Mesh,
    scene: &RayScene,
    settings: &BakeSettings,
    range: Range<u32>,
    progress: &indicatif::ProgressBar,
    sink: impl FnMut(&[f16]) -> anyhow::Result<()>,
) -> anyhow::Result<BakeStats> {
    let texels = (settings.resolution * settings.resolution) as usize;
    let offset = settings.epsilon * mesh.scale();
    let tables = (settings.edge_rays > 0).then(|| TexelTables::new(settings.resolution));
    let per_vertex = |v: u32, out: &mut [f16]| {
        let (p, n) = (mesh.positions[v as usize], mesh.normals[v as usize]);
        match &tables {
            Some(tables) => bake_vertex_adaptive(scene, settings, tables, v, p, n, offset, out),
            None => bake_vertex(scene, settings, v, p, n, offset, out),
        }
    };
    bake_batches(range, texels, progress, per_vertex, sink)
}

/// Bakes the visibility of `range` of the mesh's vertices at one ray per texel,
/// handing each vertex's bits to `sink` in vertex order.
pub fn bake_visibility_range(
    mesh: &Mesh,
    scene: &RayScene,
    settings: &BakeSettings,
    range: Range<u32>,
    progress: &indicatif::ProgressBar,
    sink: impl FnMut(&[u32]) -> anyhow::Result<()>,
) -> anyhow::Result<BakeStats> {
    let offset = settings.epsilon * mesh.scale();
    let per_vertex = |v: u32, out: &mut [u32]| {
        let (p, n) = (mesh.positions[v as usize], mesh.normals[v as usize]);
        bake_visibility(scene, settings, v, p, n, offset, out)
    };
    bake_batches(range, visibility_words(settings.resolution), progress, per_vertex, sink)
}

/// What a bake file stores of its rays (`trainer/DATASET.md`, "Bake").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BakeStorage {
    /// `T'_t` of every texel as f16 (array `transfer`): any number of rays.
    Images,
    /// One ray per texel: a bit per texel, set where it escaped above the horizon
    /// (array `visibility`); `T'_t` is the bit times the cosine of the texel's ray.
    Visibility,
}

impl BakeStorage {
    /// What a bake with these settings writes: the bits when there is one ray per
    /// texel (16 times smaller than f16 and exact), else the averages.
    pub fn of(settings: &BakeSettings) -> Self {
        if settings.rays_per_texel == 1 && settings.edge_rays == 0 { Self::Visibility } else { Self::Images }
    }

    /// The array that holds it.
    pub fn array(self) -> &'static str {
        match self {
            Self::Images => "transfer",
            Self::Visibility => "visibility",
        }
    }

    /// Its array's dtype and columns at side `n`.
    fn columns(self, n: u32) -> (Dtype, u64) {
        match self {
            Self::Images => (Dtype::F16, u64::from(n) * u64::from(n)),
            Self::Visibility => (Dtype::U32, visibility_words(n) as u64),
        }
    }

    /// Bytes it takes per vertex at side `n`.
    pub fn bytes_per_vertex(self, n: u32) -> u64 {
        let (dtype, cols) = self.columns(n);
        cols * dtype.size() as u64
    }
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
    /// The side of the bake this one was averaged down from (`nbf downsample`), whose
    /// rays it holds; absent for a bake of its own rays.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub downsampled_from: Option<u32>,
}

fn mesh_crc(mesh: &Mesh) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytemuck::cast_slice(&mesh.positions));
    h.update(bytemuck::cast_slice(&mesh.triangles));
    h.finalize()
}

pub(crate) fn bake_specs(mesh: &Mesh, rows: u32, storage: BakeStorage, resolution: u32) -> Vec<ArraySpec> {
    let (dtype, cols) = storage.columns(resolution);
    vec![
        ArraySpec::new("positions", Dtype::F32, mesh.positions.len() as u64, 3),
        ArraySpec::new("normals", Dtype::F32, mesh.normals.len() as u64, 3),
        ArraySpec::new("triangles", Dtype::U32, mesh.triangles.len() as u64, 3),
        ArraySpec::new(storage.array(), dtype, u64::from(rows), cols),
    ]
}

pub(crate) fn write_mesh(writer: &mut DataFileWriter, mesh: &Mesh) -> anyhow::Result<()> {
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
    let scene = RayScene::new(&mesh.positions, &mesh.triangles);
    let whole = Placed { world: mesh, scene: &scene, stored: mesh, first: 0 };
    bake_placed(&whole, floor_first_vertex, source, settings, range, out)
}

/// One part of a scene list (`Assembled::parts`) baked against the whole scene into
/// the bake file `out`: the part's own mesh, `range` of its vertices (all of them
/// when `None`). `scene` is the ray caster over `assembled.mesh`, shared by the parts.
pub fn bake_part_to_file(
    assembled: &Assembled,
    scene: &RayScene,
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
    scene: &'a RayScene,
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
    let info = BakeInfo {
        settings: *settings,
        total_vertices: total,
        first_vertex: range.start,
        vertex_count: range.end - range.start,
        floor_first_vertex,
        source: source.into(),
        mesh_crc: mesh_crc(mesh),
        downsampled_from: None,
    };
    let storage = BakeStorage::of(settings);
    let specs = bake_specs(mesh, info.vertex_count, storage, settings.resolution);
    let mut writer = DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&info)?, specs)?;
    write_mesh(&mut writer, mesh)?;
    let progress = crate::io::progress::bar(u64::from(info.vertex_count), "baking");
    let world_range = placed.first + range.start..placed.first + range.end;
    let stats = match storage {
        BakeStorage::Images => bake_range(placed.world, placed.scene, settings, world_range, &progress, |values| {
            writer.write(bytemuck::cast_slice(values))
        })?,
        BakeStorage::Visibility => {
            let sink = |bits: &[u32]| writer.write(bytemuck::cast_slice(bits));
            bake_visibility_range(placed.world, placed.scene, settings, world_range, &progress, sink)?
        }
    };
    progress.finish_and_clear();
    writer.finish()?;
    Ok(stats)
}

/// A bake file, memory-mapped.
pub struct Bake {
    file: DataFile,
    info: BakeInfo,
    storage: BakeStorage,
    /// Each texel's mean direction, for decoding visibility bits (made when first read).
    mean_directions: OnceLock<Vec<Vec3>>,
}

impl Bake {
    /// The file it was opened from.
    pub fn path(&self) -> &Path {
        self.file.path()
    }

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
        let storage = if file.arrays().any(|(a, _)| a.name == BakeStorage::Visibility.array()) {
            BakeStorage::Visibility
        } else {
            BakeStorage::Images
        };
        ensure!(
            storage == BakeStorage::Images || BakeStorage::of(&info.settings) == BakeStorage::Visibility,
            "{name}: visibility bits of a bake of {} rays per texel and {} on edges (they hold one ray's)",
            info.settings.rays_per_texel,
            info.settings.edge_rays
        );
        let bake = Self { file, info, storage, mean_directions: OnceLock::new() };
        let (_, rows) = bake.stored_bytes()?;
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

    /// What the file stores.
    pub fn storage(&self) -> BakeStorage {
        self.storage
    }

    /// The stored array's bytes and rows: what `merge` copies.
    pub fn stored_bytes(&self) -> anyhow::Result<(&[u8], u64)> {
        let n = self.info.settings.resolution;
        let (rows, bytes) = match self.storage {
            BakeStorage::Images => {
                let (v, rows) = self.file.f16(BakeStorage::Images.array(), BakeStorage::Images.columns(n).1)?;
                (rows, bytemuck::cast_slice(v))
            }
            BakeStorage::Visibility => {
                let (v, rows) = self.file.u32(BakeStorage::Visibility.array(), BakeStorage::Visibility.columns(n).1)?;
                (rows, bytemuck::cast_slice(v))
            }
        };
        Ok((bytes, rows))
    }

    /// Releases the mapped pages of `rows` (after a pass over them: [`DataFile::release`]).
    pub fn release(&self, rows: Range<usize>) {
        if let Ok((bytes, count)) = self.stored_bytes() {
            let per_row = bytes.len() / (count as usize).max(1);
            let (start, end) = (rows.start.min(count as usize) * per_row, rows.end.min(count as usize) * per_row);
            self.file.release(&bytes[start..end.max(start)]);
        }
    }

    /// Runs `f` on every row of the bake in parallel (its images decoded into a
    /// buffer of each thread), chunk after chunk, releasing each chunk's pages once
    /// done: a pass over a bake larger than memory keeps a chunk resident.
    pub fn par_map_rows<T: Send>(&self, f: impl Fn(usize, &[f32]) -> T + Sync) -> anyhow::Result<Vec<T>> {
        /// Rows per chunk: 4,096 rows of N = 128 images are 128 MiB.
        const ROWS: usize = 4096;
        let transfer = self.rows()?;
        let mut out = Vec::with_capacity(transfer.len());
        for at in (0..transfer.len()).step_by(ROWS) {
            let end = (at + ROWS).min(transfer.len());
            out.par_extend((at..end).into_par_iter().map_init(
                || vec![0.0; transfer.texels()],
                |row, r| {
                    transfer.row_into(r, row);
                    f(r, row)
                },
            ));
            self.release(at..end);
        }
        Ok(out)
    }

    /// The transfer images of the file's vertices, read row by row.
    pub fn rows(&self) -> anyhow::Result<TransferRows<'_>> {
        let n = self.info.settings.resolution;
        let stored = match self.storage {
            BakeStorage::Images => Stored::Images(self.file.f16(BakeStorage::Images.array(), BakeStorage::Images.columns(n).1)?.0),
            BakeStorage::Visibility => {
                Stored::Visibility(self.file.u32(BakeStorage::Visibility.array(), BakeStorage::Visibility.columns(n).1)?.0)
            }
        };
        let (normals, _) = self.file.f32("normals", 3)?;
        let first = self.info.first_vertex as usize;
        let normals = &normals[3 * first..3 * (first + self.info.vertex_count as usize)];
        let mean_directions = match self.storage {
            BakeStorage::Images => &[][..],
            BakeStorage::Visibility => self.mean_directions.get_or_init(|| mean_directions(n)),
        };
        Ok(TransferRows { stored, normals, resolution: n, mean_directions })
    }
}

/// What a bake file stores, borrowed from its map.
#[derive(Clone, Copy)]
enum Stored<'a> {
    Images(&'a [f16]),
    Visibility(&'a [u32]),
}

/// A bake's transfer images, decoded from what the file stores on demand: rows of
/// N * N values, row `r` the file's vertex `first_vertex + r`. A visibility bit
/// decodes to `bit_t * max(0, n . m_t)`, with `m_t` the texel's mean direction
/// (`Octahedral::mean_direction`): the texel's exact mean cosine where its ray saw
/// the sky, rather than the cosine of the one ray.
#[derive(Clone, Copy)]
pub struct TransferRows<'a> {
    stored: Stored<'a>,
    /// The rows' vertex normals, 3 per row.
    normals: &'a [f32],
    resolution: u32,
    /// Each texel's mean direction, for visibility bits (empty for images).
    mean_directions: &'a [Vec3],
}

impl TransferRows<'_> {
    /// Rows held.
    pub fn len(&self) -> usize {
        self.normals.len() / 3
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// N * N.
    pub fn texels(&self) -> usize {
        (self.resolution * self.resolution) as usize
    }

    /// Row `row` into `out` (N * N values). Panics when `row` is past the end, as an
    /// index does.
    pub fn row_into(&self, row: usize, out: &mut [f32]) {
        let texels = self.texels();
        match self.stored {
            Stored::Images(values) => {
                for (o, v) in out.iter_mut().zip(&values[row * texels..(row + 1) * texels]) {
                    *o = v.to_f32();
                }
            }
            Stored::Visibility(bits) => {
                let words = visibility_words(self.resolution);
                let normal = Vec3::from_slice(&self.normals[3 * row..3 * row + 3]);
                out[..texels].fill(0.0);
                for (w, &word) in bits[row * words..(row + 1) * words].iter().enumerate() {
                    let mut rest = word;
                    while rest != 0 {
                        let t = 32 * w + rest.trailing_zeros() as usize;
                        rest &= rest - 1;
                        // A texel past N * N (the last word's padding) names none.
                        if let (Some(o), Some(m)) = (out.get_mut(t), self.mean_directions.get(t)) {
                            *o = normal.dot(*m).max(0.0);
                        }
                    }
                }
            }
        }
    }

    /// Row `row` as f32.
    pub fn row(&self, row: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.texels()];
        self.row_into(row, &mut out);
        out
    }

    /// Rows `rows`, concatenated, appended to `out`.
    pub fn extend_rows(&self, rows: Range<usize>, out: &mut Vec<f32>) {
        let texels = self.texels();
        let at = out.len();
        out.resize(at + rows.len() * texels, 0.0);
        // On all threads: at N = 128 decoding visibility bits costs a pass as much as
        // its products.
        let first = rows.start;
        out[at..].par_chunks_exact_mut(texels.max(1)).enumerate().for_each(|(r, o)| self.row_into(first + r, o));
    }

    /// Rows `rows`, concatenated.
    pub fn rows_f32(&self, rows: Range<usize>) -> Vec<f32> {
        let mut out = Vec::new();
        self.extend_rows(rows, &mut out);
        out
    }

    /// Every row, concatenated: for small bakes (a large one is read a chunk at a time).
    pub fn all(&self) -> Vec<f32> {
        self.rows_f32(0..self.len())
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
    ensure!(
        bakes.iter().all(|b| b.storage == first.storage),
        "the shards store their rays differently (visibility bits and images): bake them with one version of nbf"
    );
    let specs = bake_specs(&mesh, expected, first.storage, first.info.settings.resolution);
    let mut writer = DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&info)?, specs)?;
    write_mesh(&mut writer, &mesh)?;
    for b in &bakes {
        writer.write(b.stored_bytes()?.0)?;
    }
    writer.finish()?;
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Vertices on a floor under a roof that shades part of their sky.
    pub(crate) fn shaded_floor() -> Mesh {
        let mut positions = vec![Vec3::new(-1.0, 0.5, -1.0), Vec3::new(1.0, 0.5, -1.0), Vec3::new(0.0, 0.5, 1.0)];
        let mut normals = vec![Vec3::NEG_Y; 3];
        for k in 0..12 {
            positions.push(Vec3::new(-1.5 + 0.25 * k as f32, 0.0, 0.1 * k as f32 - 0.6));
            normals.push(Vec3::new(0.05 * (k as f32 - 6.0), 1.0, 0.0).normalize());
        }
        Mesh { positions, normals, triangles: vec![[0, 2, 1]] }
    }

    /// The visibility bits are set exactly where an f16 bake of one ray per texel (the
    /// same rays) stored a value, and decode to the bit times the texel's mean cosine:
    /// close to the one ray's cosine, without its spread.
    #[test]
    fn visibility_bits_hold_the_rays_of_an_image_bake_of_one_ray() {
        let mesh = shaded_floor();
        let scene = RayScene::new(&mesh.positions, &mesh.triangles);
        let settings = BakeSettings { resolution: 16, rays_per_texel: 1, seed: 7, ..BakeSettings::default() };
        let vertices = 3..mesh.positions.len() as u32;
        let hidden = indicatif::ProgressBar::hidden();
        let mut images = Vec::new();
        bake_range(&mesh, &scene, &settings, vertices.clone(), &hidden, |v| {
            images.extend_from_slice(v);
            Ok(())
        })
        .unwrap();
        let mut bits = Vec::new();
        let stats = bake_visibility_range(&mesh, &scene, &settings, vertices.clone(), &hidden, |b| {
            bits.extend_from_slice(b);
            Ok(())
        })
        .unwrap();
        assert_eq!(bits.len(), 12 * visibility_words(16));
        let normals: Vec<f32> = mesh.normals[3..].iter().flat_map(|n| n.to_array()).collect();
        let means = mean_directions(16);
        let rows = TransferRows {
            stored: Stored::Visibility(&bits),
            normals: &normals,
            resolution: 16,
            mean_directions: &means,
        };
        let decoded = rows.all();
        let texels = 256;
        let mut lit = 0;
        for (r, normal) in mesh.normals[3..].iter().enumerate() {
            for t in 0..texels {
                let (image, bit) = (images[r * texels + t].to_f32(), bits[r * 8 + t / 32] >> (t % 32) & 1);
                assert_eq!(image > 0.0, bit == 1, "vertex {r}, texel {t}");
                let expected = if bit == 1 { normal.dot(means[t]).max(0.0) } else { 0.0 };
                assert_eq!(decoded[r * texels + t], expected);
                // The one ray's cosine is within a texel's width (13 degrees) of the mean.
                assert!((decoded[r * texels + t] - image).abs() < 0.25, "vertex {r}, texel {t}");
                lit += bit as usize;
            }
        }
        // Half the sphere is above the horizon; the roof shades some of it.
        assert!(stats.rays > 12 * 100 && (lit as u64) < stats.rays && lit > 12 * 50, "{lit} of {} rays", stats.rays);
    }

    /// Bakes the floor vertices with `settings`; returns the images and the rays.
    fn images(mesh: &Mesh, settings: &BakeSettings) -> (Vec<f32>, u64) {
        let scene = RayScene::new(&mesh.positions, &mesh.triangles);
        let mut images = Vec::new();
        let hidden = indicatif::ProgressBar::hidden();
        let stats = bake_range(mesh, &scene, settings, 3..mesh.positions.len() as u32, &hidden, |v| {
            images.extend(v.iter().map(|x| x.to_f32()));
            Ok(())
        })
        .unwrap();
        (images, stats.rays)
    }

    /// The adaptive bake spends its rays where they count: against 1,024 rays per
    /// texel, one ray and 16 more on edges and the horizon is closer than a uniform
    /// bake of at least as many rays; a texel it did not refine is the brute force's
    /// unshadowed texel.
    #[test]
    fn edge_rays_converge_where_the_rays_disagree() {
        let mesh = shaded_floor();
        let n = 16;
        let brute = |k: u32, seed: u64| {
            images(&mesh, &BakeSettings { resolution: n, rays_per_texel: k, seed, ..BakeSettings::default() })
        };
        let (truth, _) = brute(1024, 1);
        let adaptive_settings =
            BakeSettings { resolution: n, rays_per_texel: 1, edge_rays: 16, seed: 2, ..BakeSettings::default() };
        let (adaptive, adaptive_rays) = images(&mesh, &adaptive_settings);
        let (_, rays_of_one) = brute(1, 2);
        let k = adaptive_rays.div_ceil(rays_of_one) as u32;
        let (uniform, uniform_rays) = brute(k, 2);
        let error =
            |a: &[f32]| a.iter().zip(&truth).map(|(x, y)| f64::from((x - y).abs())).sum::<f64>() / truth.len() as f64;
        let (e_uniform, e_adaptive) = (error(&uniform), error(&adaptive));
        eprintln!("adaptive {e_adaptive:.2e} in {adaptive_rays} rays, {k} per texel {e_uniform:.2e} in {uniform_rays}");
        assert!(
            uniform_rays >= adaptive_rays && e_adaptive < e_uniform,
            "adaptive {e_adaptive:.2e} against {k} rays {e_uniform:.2e}"
        );
        let tables = TexelTables::new(n);
        let normal = mesh.normals[3];
        let mut exact = 0;
        for t in 0..(n * n) as usize {
            let mean = normal.dot(tables.mean[t]).max(0.0);
            if adaptive[t] != 0.0 && (adaptive[t] - mean).abs() < 1e-3 {
                // Unrefined and seen: the brute force agrees to its own noise.
                assert!((truth[t] - mean).abs() < 0.02, "texel {t}: {} against {mean}", truth[t]);
                exact += 1;
            }
        }
        assert!(exact > 20, "{exact} texels took their exact mean cosine");
    }
}
