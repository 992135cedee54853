//! Casting the rays of a bake: one vertex (`bake_vertex`, and the adaptive truth's
//! `bake_vertex_adaptive`), ranges of vertices in parallel, and a mesh or a scene
//! list's part to a bake file.

use std::ops::Range;
use std::path::Path;
use std::time::Instant;

use anyhow::ensure;
use glam::{Vec2, Vec3};
use half::f16;
use nbf_runtime::octahedral::Octahedral;
use rayon::prelude::*;

use super::{BakeInfo, BakeSettings, BakeStats, BakeStorage, bake_specs, mesh_crc, visibility_words, write_mesh};
use crate::fit::rng::mix;
use crate::io::datafile::{DataFileWriter, Kind};
use crate::io::mesh::Mesh;
use crate::scene::list::{Assembled, Part};
use crate::scene::raycast::RayScene;
use crate::scene::truth::mean_directions;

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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::bake::{Stored, TransferRows};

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
