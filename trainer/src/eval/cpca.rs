//! Clustered PCA (Sloan, Hall, Hart, Snyder 2003, "Clustered Principal Components
//! for Precomputed Radiance Transfer"): vertices fall into clusters, each with its
//! mean and its own k-dimensional basis; a vertex stores its cluster's index and k
//! coefficients. Fitting alternates per-cluster PCA and moving every image to the
//! cluster that reconstructs it best, from a k-means start.

use crate::eval::pca::Pca;
use crate::kmeans::kmeans;
use crate::rng::SplitMix;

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
                    let mine: Vec<f32> = samples
                        .chunks_exact(texels)
                        .zip(&assignment)
                        .filter(|(_, a)| **a == c)
                        .flat_map(|(r, _)| r.iter().copied())
                        .collect();
                    // A cluster too small for its basis borrows every sample.
                    let own = if mine.len() / texels > k { &mine[..] } else { samples };
                    Pca::fit(own, texels, k, seed ^ c as u64)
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
