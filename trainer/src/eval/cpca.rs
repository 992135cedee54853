//! Clustered PCA (Sloan, Hall, Hart, Snyder 2003, "Clustered Principal Components
//! for Precomputed Radiance Transfer"): vertices fall into clusters, each with its
//! mean and its own k-dimensional basis; a vertex stores its cluster's index and k
//! coefficients. Fitting alternates per-cluster PCA and moving every image to the
//! cluster that reconstructs it best, from a k-means start.

use std::ops::Range;
use std::time::Instant;

use faer::{Mat, MatRef};
use rayon::prelude::*;

use super::budget::{self, BasisPrecision};
use super::environment::Environment;
use super::fit_suffix;
use super::method::{Method, MethodRole, MethodStorage};
use super::pca::Pca;
use super::rows::{as_stored_int8, each_rows_chunk};
use crate::fit::kmeans::kmeans;
use crate::fit::rng::SplitMix;
use crate::scene::bake::Bake;

/// Alternations of fitting and reassignment.
const ROUNDS: usize = 8;
/// Images coded at a time: their product with the stacked bases is 4,096 x C (k + 1).
const ENCODE_ROWS: usize = 4096;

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
    /// Each round puts every cluster's rows in one block, so that its PCA runs on
    /// them in place, not on a copy; the rows are in their first order again at the end.
    pub fn fit(samples: &mut [f32], texels: usize, clusters: usize, k: usize, seed: u64) -> anyhow::Result<Self> {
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
        let mut origin: Vec<usize> = (0..rows).collect();
        for _ in 0..ROUNDS {
            let blocks = group_by_cluster(samples, texels, &mut assignment, &mut origin, clusters);
            model.clusters = blocks
                .iter()
                .enumerate()
                .map(|(c, block)| {
                    // A cluster too small for its basis borrows every sample.
                    let own =
                        if block.len() > k { &samples[block.start * texels..block.end * texels] } else { &*samples };
                    Pca::fit(own, texels, k, seed ^ c as u64)
                })
                .collect::<anyhow::Result<_>>()?;
            let (next, _) = model.encode(samples)?;
            let moved = next.iter().zip(&assignment).filter(|(a, b)| a != b).count();
            assignment = next;
            if moved * 1000 < rows {
                break;
            }
        }
        let mut first_order = vec![0; rows];
        for (at, &r) in origin.iter().enumerate() {
            first_order[r] = at;
        }
        permute_rows(samples, texels, &first_order);
        Ok(model)
    }

    /// Each image's cluster (the one that reconstructs it best) and its `k`
    /// coefficients in that cluster's basis. One product of the images with every
    /// cluster's mean and basis side by side gives all of it: the coefficients are
    /// `x B_c - m_c B_c`, and the error `|x - m_c|^2 - |a_c|^2`, with `|x - m_c|^2 =
    /// |x|^2 - 2 x . m_c + |m_c|^2`.
    pub fn encode(&self, images: &[f32]) -> anyhow::Result<(Vec<usize>, Vec<f32>)> {
        let (t, k) = (self.texels, self.k);
        let width = k + 1;
        let stacked = Mat::<f32>::from_fn(t, self.clusters.len() * width, |i, column| {
            let pca = &self.clusters[column / width];
            match column % width {
                0 => pca.mean[i],
                j => pca.basis[i * k + j - 1],
            }
        });
        let mean_on_basis: Vec<Vec<f32>> = self.clusters.iter().map(Pca::mean_on_basis).collect();
        let mean_norms: Vec<f64> =
            self.clusters.iter().map(|p| p.mean.iter().map(|&v| f64::from(v) * f64::from(v)).sum()).collect();
        let rows = images.len() / t;
        let (mut assignment, mut coefficients) = (Vec::with_capacity(rows), Vec::with_capacity(rows * k));
        for chunk in images[..rows * t].chunks(ENCODE_ROWS * t) {
            let x = MatRef::from_row_major_slice(chunk, chunk.len() / t, t);
            let product = x * &stacked;
            let norms: Vec<f64> =
                chunk.par_chunks_exact(t).map(|r| r.iter().map(|&v| f64::from(v) * f64::from(v)).sum()).collect();
            for (r, &norm) in norms.iter().enumerate() {
                let coefficient = |c: usize, j: usize| product[(r, c * width + 1 + j)] - mean_on_basis[c][j];
                let error = |c: usize| {
                    let captured: f64 = (0..k).map(|j| f64::from(coefficient(c, j)).powi(2)).sum();
                    norm - 2.0 * f64::from(product[(r, c * width)]) + mean_norms[c] - captured
                };
                let best = (0..self.clusters.len()).map(|c| (error(c), c)).min_by(|a, b| a.0.total_cmp(&b.0));
                let c = best.map_or(0, |(_, c)| c);
                assignment.push(c);
                coefficients.extend((0..k).map(|j| coefficient(c, j)));
            }
        }
        Ok((assignment, coefficients))
    }

    /// Per cluster, what a light contributes: `(w . mean, [w . b_j])`.
    pub fn light(&self, weights: &[f32]) -> Vec<(f32, Vec<f32>)> {
        self.clusters.iter().map(|p| p.light(weights)).collect()
    }
}

/// Puts each cluster's rows of `rows` (`[len, texels]`) in one block, in place, with
/// `assignment` and `origin` (each row's place in the caller's order) moved alike,
/// and returns the blocks.
fn group_by_cluster(
    rows: &mut [f32],
    texels: usize,
    assignment: &mut Vec<usize>,
    origin: &mut Vec<usize>,
    clusters: usize,
) -> Vec<Range<usize>> {
    let mut order: Vec<usize> = (0..assignment.len()).collect();
    order.sort_by_key(|&r| assignment[r]);
    permute_rows(rows, texels, &order);
    *origin = order.iter().map(|&r| origin[r]).collect();
    *assignment = order.iter().map(|&r| assignment[r]).collect();
    let mut blocks = Vec::with_capacity(clusters);
    let mut at = 0;
    for c in 0..clusters {
        let end = at + assignment[at..].iter().take_while(|&&a| a == c).count();
        blocks.push(at..end);
        at = end;
    }
    blocks
}

/// Row `i` of `rows` (`[len, texels]`) takes row `order[i]`, in place: each cycle of
/// the permutation is followed once, with one row of scratch.
fn permute_rows(rows: &mut [f32], texels: usize, order: &[usize]) {
    let mut placed = vec![false; order.len()];
    let mut scratch = vec![0.0f32; texels];
    for start in 0..order.len() {
        if placed[start] || order[start] == start {
            continue;
        }
        scratch.copy_from_slice(&rows[start * texels..(start + 1) * texels]);
        let mut at = start;
        loop {
            placed[at] = true;
            let from = order[at];
            if from == start {
                rows[at * texels..(at + 1) * texels].copy_from_slice(&scratch);
                break;
            }
            rows.copy_within(from * texels..(from + 1) * texels, at * texels);
            at = from;
        }
    }
}

/// Clustered PCA as a baseline: a cluster index (one byte) and `k` int8 coefficients
/// per vertex, f16 or int8 bases.
pub struct CpcaBaseline {
    /// The clusters.
    pub cpca: Cpca,
    /// `[V]`.
    pub assignment: Vec<usize>,
    /// `[V, k]`, dequantized.
    pub coefficients: Vec<f32>,
    /// Where the bases were fitted.
    pub fitted_on: String,
    /// How the bases are stored.
    pub basis: BasisPrecision,
}

impl CpcaBaseline {
    /// Fits `clusters` clusters of k directions to `samples` and codes every vertex of
    /// `scene` in them, as stored at `basis`.
    pub fn fit(
        scene: &Bake,
        samples: &mut [f32],
        fitted_on: &str,
        (clusters, k): (usize, usize),
        basis: BasisPrecision,
    ) -> anyhow::Result<Self> {
        let what = format!("fitting CPCA, {clusters} clusters of k = {k}, on {fitted_on}");
        let progress = crate::io::progress::spinner(&what);
        let mut cpca = Cpca::fit(samples, scene.texels(), clusters, k, 11)?;
        cpca.clusters.iter_mut().for_each(|pca| pca.store_as(basis));
        let (mut assignment, mut coefficients) = (Vec::new(), Vec::new());
        each_rows_chunk(scene, |rows| {
            let (a, c) = cpca.encode(rows)?;
            assignment.extend(a);
            coefficients.extend(c);
            Ok(())
        })?;
        progress.finish_and_clear();
        let coefficients = as_stored_int8(&coefficients, k);
        Ok(Self { cpca, assignment, coefficients, fitted_on: fitted_on.to_string(), basis })
    }

    /// What `saved` keeps of it: the assignment, the coefficients, then each
    /// cluster's mean and basis.
    pub fn saved_arrays(&self) -> Vec<Vec<f32>> {
        let mut arrays = vec![self.assignment.iter().map(|&c| c as f32).collect(), self.coefficients.clone()];
        for pca in &self.cpca.clusters {
            arrays.extend([pca.mean.clone(), pca.basis.clone()]);
        }
        arrays
    }

    /// It again from `saved_arrays` of `clusters` clusters of `k` directions at
    /// `texels`, if they are as many and as long as that.
    pub fn from_saved(
        arrays: Vec<Vec<f32>>,
        (clusters, k): (usize, usize),
        texels: usize,
        fitted_on: &str,
        basis: BasisPrecision,
    ) -> Option<Self> {
        if arrays.len() != 2 + 2 * clusters {
            return None;
        }
        let mut arrays = arrays.into_iter();
        let assignment: Vec<usize> = arrays.next()?.into_iter().map(|c| c as usize).collect();
        let coefficients = arrays.next()?;
        if coefficients.len() != assignment.len() * k || assignment.iter().any(|&c| c >= clusters) {
            return None;
        }
        let mut fitted = Vec::with_capacity(clusters);
        while let (Some(mean), Some(basis)) = (arrays.next(), arrays.next()) {
            fitted.push(Pca::from_parts(mean, basis, k, texels)?);
        }
        let cpca = Cpca { clusters: fitted, k, texels };
        Some(Self { cpca, assignment, coefficients, fitted_on: fitted_on.to_string(), basis })
    }
}

impl Method for CpcaBaseline {
    fn label(&self) -> String {
        let (clusters, k) = (self.cpca.clusters.len(), self.cpca.k);
        let over = budget::label_suffix(self.storage().shared_bytes, &self.fitted_on);
        format!("CPCA {clusters} clusters, k = {k} int8{} (fit on {}){over}", self.basis.label(), self.fitted_on)
    }

    fn slug(&self) -> String {
        let (clusters, k) = (self.cpca.clusters.len(), self.cpca.k);
        format!("cpca{clusters}x{k}{}{}", self.basis.slug(), fit_suffix(&self.fitted_on))
    }

    fn storage(&self) -> MethodStorage {
        MethodStorage {
            bytes_per_vertex: (self.cpca.k + 1) as f64,
            stored_as: format!("index + {} x int8", self.cpca.k),
            shared_bytes: self.cpca.clusters.len() * self.basis.shared_bytes(self.cpca.k, self.cpca.texels),
        }
    }

    fn role(&self) -> MethodRole {
        MethodRole::Baseline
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grouping_rows_by_cluster_moves_each_row_with_its_cluster() {
        let (texels, rows, clusters) = (3, 50, 4);
        let mut rng = SplitMix::new(3);
        let mut assignment: Vec<usize> =
            (0..rows).map(|_| (rng.uniform() * clusters as f32) as usize % clusters).collect();
        // Row r holds (r, r, its cluster).
        let mut values: Vec<f32> = (0..rows).flat_map(|r| [r as f32, r as f32, assignment[r] as f32]).collect();
        let before = assignment.clone();
        let mut origin: Vec<usize> = (0..rows).collect();
        let blocks = group_by_cluster(&mut values, texels, &mut assignment, &mut origin, clusters);
        assert_eq!(blocks.last().map(|b| b.end), Some(rows));
        let mut seen = vec![false; rows];
        for (c, block) in blocks.iter().enumerate() {
            for i in block.clone() {
                let row = &values[i * texels..(i + 1) * texels];
                let original = row[0] as usize;
                assert_eq!((row[1], row[2] as usize, assignment[i], before[original]), (row[0], c, c, c));
                assert_eq!(origin[i], original);
                seen[original] = true;
            }
        }
        assert!(seen.iter().all(|&s| s), "a row was lost or repeated");
    }

    #[test]
    fn encoding_picks_the_cluster_that_reconstructs_best() {
        // Two affine sets of rank 2 about different means, and noise.
        let (texels, k) = (40, 2);
        let mut rng = SplitMix::new(9);
        let mut samples = Vec::new();
        for r in 0..400 {
            let base = if r % 2 == 0 { 0.2 } else { 0.9 };
            let (a, b) = (rng.uniform() - 0.5, rng.uniform() - 0.5);
            samples.extend((0..texels).map(|t| {
                base + a * ((t + r % 2) as f32 * 0.3).sin() + b * (t as f32 * 0.1).cos() + 0.01 * rng.uniform()
            }));
        }
        let images = samples.clone();
        let model = Cpca::fit(&mut samples, texels, 2, k, 1).unwrap();
        assert!(samples == images, "the fit left the samples out of their order");
        let (assignment, coefficients) = model.encode(&images).unwrap();
        for (r, x) in images.chunks_exact(texels).enumerate() {
            // Each cluster's reconstruction error, spelled out.
            let errors: Vec<f32> = model
                .clusters
                .iter()
                .map(|p| {
                    let a: Vec<f32> =
                        (0..k).map(|j| (0..texels).map(|t| (x[t] - p.mean[t]) * p.basis[t * k + j]).sum()).collect();
                    (0..texels)
                        .map(|t| x[t] - p.mean[t] - (0..k).map(|j| a[j] * p.basis[t * k + j]).sum::<f32>())
                        .map(|e| e * e)
                        .sum()
                })
                .collect();
            let best = if errors[0] <= errors[1] { 0 } else { 1 };
            if (errors[0] - errors[1]).abs() > 1e-4 {
                assert_eq!(assignment[r], best, "row {r}: errors {errors:?}");
            }
            let p = &model.clusters[assignment[r]];
            for j in 0..k {
                let expected: f32 = (0..texels).map(|t| (x[t] - p.mean[t]) * p.basis[t * k + j]).sum();
                assert!((coefficients[r * k + j] - expected).abs() < 1e-4, "row {r}, coefficient {j}");
            }
        }
        // The two sets are told apart.
        let parity_agrees = (0..images.len() / texels).filter(|&r| assignment[r] == assignment[r % 2]).count();
        assert_eq!(parity_agrees, images.len() / texels);
    }
}
