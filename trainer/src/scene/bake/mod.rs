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

pub mod merge;
pub mod rays;

use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context as _, bail, ensure};
use glam::Vec3;
use half::f16;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::io::datafile::{ArraySpec, DataFile, DataFileWriter, Dtype, Kind, check_resolution};
use crate::io::mesh::Mesh;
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
    /// its exact mean cosine times that visibility ([`rays::bake_vertex_adaptive`]).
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

/// u32 words of one vertex's visibility bits at side `n`.
pub fn visibility_words(n: u32) -> usize {
    (n as usize * n as usize).div_ceil(32)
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
            BakeStorage::Images => {
                Stored::Images(self.file.f16(BakeStorage::Images.array(), BakeStorage::Images.columns(n).1)?.0)
            }
            BakeStorage::Visibility => Stored::Visibility(
                self.file.u32(BakeStorage::Visibility.array(), BakeStorage::Visibility.columns(n).1)?.0,
            ),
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

    /// Row `row`'s vertex normal. Panics when `row` is past the end, as an index does.
    pub fn normal(&self, row: usize) -> Vec3 {
        Vec3::from_slice(&self.normals[3 * row..3 * row + 3])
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
                let normal = self.normal(row);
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
