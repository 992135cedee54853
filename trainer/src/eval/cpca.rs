//! Clustered PCA (Sloan, Hall, Hart, Snyder 2003, "Clustered Principal Components
//! for Precomputed Radiance Transfer"): vertices fall into clusters, each with its
//! mean and its own k-dimensional basis; a vertex stores its cluster's index and k
//! coefficients. Fitting alternates per-cluster PCA and moving every image to the
//! cluster that reconstructs it best, from a k-means start.

use std::time::Instant;

use super::method::{Method, Role, Storage};
use super::pca::Pca;
use super::{Environment, as_stored_int8, each_rows_chunk, fit_suffix};
use crate::fit::kmeans::kmeans;
use crate::fit::rng::SplitMix;
use crate::scene::bake::Bake;

/// Alternations of fitting and reassignment.
const ROUNDS: usize = 8;

/// Clusters, each a PCA basis.
pub struct Cpca {
    /// One per cluster.
    pub clusters: Vec<Pca>,
    /// Coefficients per vertex.
    pub k: usize,
    texels: usize,
}

impl Cpca {
    /// Fits `clusters` clusters of `k` directions to `samples` (`[rows, texels]`).
    pub fn fit(samples: &[f32], texels: usize, clusters: usize, k: usize, seed: u64) -> anyhow::Result<Self> {
        let rows = samples.len() / texels;
        anyhow::ensure!(clusters >= 1, "CPCA needs at least one cluster");
        anyhow::ensure!(
            rows > clusters * (k + 1),
            "CPCA with {clusters} clusters of k = {k} needs more than {} sample images, got {rows}",
            clusters * (k + 1)
        );
        // k-means on the leading 16 PCA coefficients of the whole set.
        let global = Pca::fit(samples, texels, k.clamp(1, 16), seed)?;
        let points = global.project(samples)?;
        let dims = global.k;
        let (_, mut assignment) = kmeans(&points, dims, clusters, 10, &mut SplitMix::new(seed ^ 0xc9ca));
        let mut model = Self { clusters: Vec::new(), k, texels };
        for _ in 0..ROUNDS {
            model.clusters = (0..clusters)
                .map(|c| {
                    let mine: Vec<usize> = (0..rows).filter(|&r| assignment[r] == c).collect();
                    // A cluster too small for its basis borrows every sample.
                    let own = (mine.len() > k).then_some(&mine[..]);
                    Pca::fit_rows(samples, texels, own, k, seed ^ c as u64)
                })
                .collect::<anyhow::Result<_>>()?;
            let next = model.assign(samples)?;
            let moved = next.iter().zip(&assignment).filter(|(a, b)| a != b).count();
            assignment = next;
            if moved * 1000 < rows {
                break;
            }
        }
        Ok(model)
    }

    /// The cluster that reconstructs each image best (`[rows]`).
    pub fn assign(&self, images: &[f32]) -> anyhow::Result<Vec<usize>> {
        let t = self.texels;
        let rows = images.len() / t;
        let mut best = vec![(f32::INFINITY, 0usize); rows];
        for (c, pca) in self.clusters.iter().enumerate() {
            let coefficients = pca.project(images)?;
            for (r, (image, a)) in images.chunks_exact(t).zip(coefficients.chunks_exact(pca.k)).enumerate() {
                let norm: f32 = image.iter().zip(&pca.mean).map(|(x, m)| (x - m).powi(2)).sum();
                let error = norm - a.iter().map(|v| v * v).sum::<f32>();
                if error < best[r].0 {
                    best[r] = (error, c);
                }
            }
        }
        Ok(best.into_iter().map(|(_, c)| c).collect())
    }

    /// Each image's cluster and its `k` coefficients in that cluster's basis.
    pub fn encode(&self, images: &[f32]) -> anyhow::Result<(Vec<usize>, Vec<f32>)> {
        let t = self.texels;
        let assignment = self.assign(images)?;
        let mut coefficients = vec![0.0f32; assignment.len() * self.k];
        for (c, pca) in self.clusters.iter().enumerate() {
            let rows: Vec<usize> = (0..assignment.len()).filter(|&r| assignment[r] == c).collect();
            if rows.is_empty() {
                continue;
            }
            let mine: Vec<f32> = rows.iter().flat_map(|&r| images[r * t..(r + 1) * t].iter().copied()).collect();
            for (&r, a) in rows.iter().zip(pca.project(&mine)?.chunks_exact(self.k)) {
                coefficients[r * self.k..(r + 1) * self.k].copy_from_slice(a);
            }
        }
        Ok((assignment, coefficients))
    }

    /// Per cluster, what a light contributes: `(w . mean, [w . b_j])`.
    pub fn light(&self, weights: &[f32]) -> Vec<(f32, Vec<f32>)> {
        self.clusters.iter().map(|p| p.light(weights)).collect()
    }
}
/// Clustered PCA as a baseline: a cluster index (one byte) and `k` int8 coefficients
/// per vertex, f16 bases.
pub struct CpcaBaseline {
    /// The clusters.
    pub cpca: Cpca,
    /// `[V]`.
    pub assignment: Vec<usize>,
    /// `[V, k]`, dequantized.
    pub coefficients: Vec<f32>,
    /// Where the bases were fitted.
    pub fitted_on: String,
}

impl CpcaBaseline {
    /// Fits `clusters` clusters of k directions to `samples` and codes every vertex of
    /// `scene` in them.
    pub fn fit(scene: &Bake, samples: &[f32], fitted_on: &str, clusters: usize, k: usize) -> anyhow::Result<Self> {
        let what = format!("fitting CPCA, {clusters} clusters of k = {k}, on {fitted_on}");
        let progress = crate::io::progress::spinner(&what);
        let mut cpca = Cpca::fit(samples, scene.texels(), clusters, k, 11)?;
        cpca.clusters.iter_mut().for_each(Pca::round_to_f16);
        let (mut assignment, mut coefficients) = (Vec::new(), Vec::new());
        each_rows_chunk(scene, |rows| {
            let (a, c) = cpca.encode(rows)?;
            assignment.extend(a);
            coefficients.extend(c);
            Ok(())
        })?;
        progress.finish_and_clear();
        let coefficients = as_stored_int8(&coefficients, k);
        Ok(Self { cpca, assignment, coefficients, fitted_on: fitted_on.to_string() })
    }
}

impl Method for CpcaBaseline {
    fn label(&self) -> String {
        format!("CPCA {} clusters, k = {} int8 (fit on {})", self.cpca.clusters.len(), self.cpca.k, self.fitted_on)
    }

    fn slug(&self) -> String {
        format!("cpca{}x{}{}", self.cpca.clusters.len(), self.cpca.k, fit_suffix(&self.fitted_on))
    }

    fn storage(&self) -> Storage {
        Storage {
            bytes_per_vertex: (self.cpca.k + 1) as f64,
            stored_as: format!("index + {} x int8", self.cpca.k),
            shared_bytes: 2 * self.cpca.clusters.iter().map(Pca::shared_values).sum::<usize>(),
        }
    }

    fn role(&self) -> Role {
        Role::Baseline
    }

    fn radiance(&self, env: &Environment, vertices: usize, albedo: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
        // Once per lighting change: the light on every cluster's mean and basis.
        let lights: [Vec<(f32, Vec<f32>)>; 3] = std::array::from_fn(|c| self.cpca.light(&env.weights[c]));
        let scale = nbf_runtime::radiance_scale(albedo, env.energy);
        let start = Instant::now();
        let out: Vec<[f32; 3]> = self
            .coefficients
            .chunks_exact(self.cpca.k)
            .zip(&self.assignment)
            .map(|(row, &a)| {
                std::array::from_fn(|c| {
                    let (offset, l) = &lights[c][a];
                    scale[c] * (offset + row.iter().zip(l).map(|(x, y)| x * y).sum::<f32>())
                })
            })
            .collect();
        Ok((out, start.elapsed().as_secs_f64() * 1e9 / vertices.max(1) as f64))
    }
}
