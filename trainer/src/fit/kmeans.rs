//! Lloyd's k-means, the start of both clusterings: clustered PCA (`eval::cpca`) and
//! nbf's clusters (`fit::coded`), each of which then refits bases and reassigns.

use rayon::prelude::*;

use crate::fit::rng::SplitMix;

/// The index of the centroid (`centroids`: `[k, dims]`) nearest to `x`, in squared
/// distance; ties go to the lower index.
pub fn nearest(x: &[f32], centroids: &[f32], dims: usize) -> usize {
    centroids
        .chunks_exact(dims)
        .map(|c| c.iter().zip(x).map(|(a, b)| (a - b).powi(2)).sum::<f32>())
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i)
}

/// `rounds` rounds of Lloyd's algorithm on `points` (`[rows, dims]`) from `k` points
/// drawn by `rng`. Returns the centroids (`[k, dims]`) and the assignment of the last
/// round, made before its centroid update. A centroid left without points stays.
pub fn kmeans(points: &[f32], dims: usize, k: usize, rounds: usize, rng: &mut SplitMix) -> (Vec<f32>, Vec<usize>) {
    let rows = points.len() / dims;
    let mut centroids: Vec<f32> = (0..k)
        .flat_map(|_| {
            let r = (rng.next_u64() % rows.max(1) as u64) as usize;
            points[r * dims..(r + 1) * dims].to_vec()
        })
        .collect();
    let mut assignment = vec![0usize; rows];
    for _ in 0..rounds {
        assignment = points.par_chunks_exact(dims).map(|x| nearest(x, &centroids, dims)).collect();
        let mut sums = vec![0.0f64; k * dims];
        let mut counts = vec![0usize; k];
        for (x, &a) in points.chunks_exact(dims).zip(&assignment) {
            counts[a] += 1;
            for (s, &v) in sums[a * dims..(a + 1) * dims].iter_mut().zip(x) {
                *s += f64::from(v);
            }
        }
        for (c, &count) in counts.iter().enumerate() {
            if count > 0 {
                for j in 0..dims {
                    centroids[c * dims + j] = (sums[c * dims + j] / count as f64) as f32;
                }
            }
        }
    }
    (centroids, assignment)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_separates_two_clouds() {
        // Two clouds of 50 points about (0, 0) and (10, 10).
        let mut rng = SplitMix::new(3);
        let points: Vec<f32> = (0..100)
            .flat_map(|i| {
                let centre = if i < 50 { 0.0 } else { 10.0 };
                [centre + rng.uniform() - 0.5, centre + rng.uniform() - 0.5]
            })
            .collect();
        let (centroids, assignment) = kmeans(&points, 2, 2, 10, &mut SplitMix::new(1));
        assert_ne!(assignment[0], assignment[99], "the clouds share a cluster");
        assert!(assignment[..50].iter().all(|&a| a == assignment[0]));
        assert!(assignment[50..].iter().all(|&a| a == assignment[99]));
        let far = &centroids[assignment[99] * 2..assignment[99] * 2 + 2];
        assert!(far.iter().all(|&v| (v - 10.0).abs() < 0.5), "{far:?}");
        assert_eq!(nearest(&[9.0, 9.0], &centroids, 2), assignment[99]);
    }
}
