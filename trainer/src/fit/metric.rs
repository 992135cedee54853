//! The light metric: `M = E[w w^T]` over the training lights `w`, the metric every
//! light-weighted fit measures its error in (`fit::basis`). At N = 128 it would be a
//! 16,384 x 16,384 matrix (2 GiB in f64), but its rank is at most the number of
//! training light channels, so it is kept as its eigenvectors of nonzero eigenvalue,
//! `M = V^T diag(e) V`. A fit uses `M + lift I` (the ridge), whose powers apply to a
//! block of p columns in `O(N^2 rank p)`: `f(M + lift I) x = f(lift) x + V^T
//! diag(f(e + lift) - f(lift)) V x`.

use anyhow::ensure;
use faer::{Mat, MatRef, Side};

/// Largest `N^2` fitted densely: moments and eigendecompositions of `N^2 x N^2`
/// (N <= 64), the metric exact. Above it a fit streams the rows (`fit::basis`,
/// `fit::principal`), as N = 128 needs.
pub const DENSE_TEXELS: usize = 4096;
/// Relative eigenvalue below which a direction of the light moment is taken as zero
/// (f32 noise).
const RANK_TOLERANCE: f64 = 1e-6;
/// Eigenvalue, relative to the ridge's lift, below which a direction changes the
/// lifted metric's root by less than 0.05%, and is left out of products with it.
const NEGLIGIBLE: f64 = 1e-3;

/// `M = V^T diag(e) V` of the training lights, `V` orthonormal rows.
#[derive(Debug, Clone, PartialEq)]
pub struct LightMetric {
    /// `[rank, N^2]`: the eigenvectors, orthonormal rows, by decreasing eigenvalue.
    pub directions: Vec<f32>,
    /// `[rank]`: their eigenvalues, all positive.
    pub values: Vec<f32>,
    /// `N^2`.
    pub texels: usize,
}

impl LightMetric {
    /// `E[w w^T]` of the rows `w` of `lights` (`[rows, texels]`), each weighing the same.
    /// Solved on the smaller of the two Gram matrices: `W^T W` (`texels` square) or
    /// `W W^T` (`rows` square), whose eigenvectors `u` give `M`'s as `W^T u`.
    ///
    /// # Errors
    /// No rows, a non-finite value, or an eigendecomposition that fails.
    pub fn of_lights(lights: &[f32], texels: usize) -> anyhow::Result<Self> {
        let rows = lights.len() / texels.max(1);
        ensure!(rows > 0 && lights.len() == rows * texels, "no lights to take the metric of");
        ensure!(lights.iter().all(|v| v.is_finite()), "a light has a NaN or infinite value");
        let w = Mat::<f64>::from_fn(rows, texels, |r, c| f64::from(lights[r * texels + c]));
        let scale = 1.0 / rows as f64;
        if texels <= rows {
            let moment = w.transpose() * &w * faer::Scale(scale);
            return Self::from_dense(&moment);
        }
        let gram = &w * w.transpose() * faer::Scale(scale);
        let (u, e) = sorted_eigen(&gram, "the lights' Gram matrix")?;
        let keep = rank(&e);
        // M (W^T u) = e W^T u, and |W^T u|^2 = rows e.
        let lifted = w.transpose() * u.subcols(0, keep);
        let mut directions = Vec::with_capacity(keep * texels);
        for (j, &value) in e.iter().enumerate().take(keep) {
            let norm = 1.0 / (value * rows as f64).sqrt();
            directions.extend(lifted.col(j).iter().map(|&x| (x * norm) as f32));
        }
        Ok(Self { directions, values: e[..keep].iter().map(|&v| v as f32).collect(), texels })
    }

    /// The metric of a dense moment `[texels, texels]` (row-major): what older
    /// checkpoints stored.
    ///
    /// # Errors
    /// A moment that is not square, not finite, or whose eigendecomposition fails.
    pub fn from_moment(moment: &[f32], texels: usize) -> anyhow::Result<Self> {
        ensure!(moment.len() == texels * texels, "the light moment is not {texels} x {texels}");
        let m = MatRef::from_row_major_slice(moment, texels, texels);
        Self::from_dense(&Mat::<f64>::from_fn(texels, texels, |i, j| 0.5 * f64::from(m[(i, j)] + m[(j, i)])))
    }

    fn from_dense(moment: &Mat<f64>) -> anyhow::Result<Self> {
        let texels = moment.nrows();
        let (u, e) = sorted_eigen(moment, "the light moment")?;
        let keep = rank(&e);
        let directions = (0..keep).flat_map(|j| u.col(j).iter().map(|&x| x as f32).collect::<Vec<_>>()).collect();
        Ok(Self { directions, values: e[..keep].iter().map(|&v| v as f32).collect(), texels })
    }

    /// Directions of nonzero eigenvalue.
    pub fn rank(&self) -> usize {
        self.values.len()
    }

    /// What the ridge adds to the metric's diagonal: `ridge` times its mean diagonal
    /// (`trace / texels`). The fitted metric is `M + lift I`.
    pub fn lift(&self, ridge: f64) -> f64 {
        let trace: f64 = self.values.iter().map(|&v| f64::from(v)).sum();
        ridge * (trace / self.texels.max(1) as f64).max(f64::MIN_POSITIVE)
    }

    /// `f(M + lift I) x` for the columns of `x` (`[texels, p]`). Up to
    /// `DENSE_TEXELS` (N = 64) exact: every direction, in f64, so that the fits there
    /// keep the figures they had with the dense moment. Above, for speed, directions
    /// whose eigenvalue is below `NEGLIGIBLE` of `lift` count as `lift` alone (at
    /// N = 128 with the recipes' ridge, 1,334 of the 3,072 channels' directions
    /// count) and the low-rank part is multiplied in f32.
    pub fn apply(&self, x: MatRef<'_, f64>, lift: f64, f: impl Fn(f64) -> f64) -> Mat<f64> {
        let t = self.texels;
        let exact = t <= DENSE_TEXELS;
        let used = match exact {
            true => self.rank(),
            false => self.values.iter().take_while(|&&e| f64::from(e) > NEGLIGIBLE * lift).count(),
        };
        // A full-rank metric has no complement, so f(lift) need not be finite there.
        let outside = if used == t { 0.0 } else { f(lift) };
        let gains: Vec<f64> = self.values[..used].iter().map(|&e| f(f64::from(e) + lift) - outside).collect();
        let directions = &self.directions[..used * t];
        let low_rank: Mat<f64> = if exact {
            let v = Mat::<f64>::from_fn(used, t, |j, i| f64::from(directions[j * t + i]));
            let mut inner = &v * x;
            for (row, &g) in inner.row_iter_mut().zip(&gains) {
                row.iter_mut().for_each(|x| *x *= g);
            }
            v.transpose() * inner
        } else {
            let v = MatRef::from_row_major_slice(directions, used, t);
            let mut inner = v * Mat::<f32>::from_fn(t, x.ncols(), |i, j| x[(i, j)] as f32);
            for (row, &g) in inner.row_iter_mut().zip(&gains) {
                row.iter_mut().for_each(|x| *x *= g as f32);
            }
            let product = v.transpose() * inner;
            Mat::from_fn(t, x.ncols(), |i, j| f64::from(product[(i, j)]))
        };
        Mat::from_fn(t, x.ncols(), |i, j| outside * x[(i, j)] + low_rank[(i, j)])
    }

    /// `f(M + lift I)` itself, `[texels, texels]`: for the dense fits of N <= 64.
    pub fn dense(&self, lift: f64, f: impl Fn(f64) -> f64) -> Mat<f64> {
        self.apply(Mat::<f64>::identity(self.texels, self.texels).as_ref(), lift, f)
    }

    /// The arrays a checkpoint keeps: `{prefix}directions`, `{prefix}values`.
    pub fn checkpoint_arrays(&self, prefix: &str) -> Vec<(String, Vec<f32>)> {
        vec![(format!("{prefix}directions"), self.directions.clone()), (format!("{prefix}values"), self.values.clone())]
    }

    /// The metric of a checkpoint's arrays (`read(name)`), or of the dense moment
    /// `legacy` that checkpoints before the low-rank metric stored.
    ///
    /// # Errors
    /// Arrays missing or of sizes that disagree with `texels`.
    pub fn from_checkpoint(
        read: &dyn Fn(&str) -> anyhow::Result<Vec<f32>>,
        prefix: &str,
        legacy: &str,
        texels: usize,
    ) -> anyhow::Result<Self> {
        let Ok(values) = read(&format!("{prefix}values")) else {
            return Self::from_moment(&read(legacy)?, texels);
        };
        let directions = read(&format!("{prefix}directions"))?;
        ensure!(
            values.len() <= texels && directions.len() == values.len() * texels,
            "the light metric's directions are not {} x {texels}",
            values.len()
        );
        ensure!(values.iter().all(|v| v.is_finite() && *v > 0.0), "the light metric has an eigenvalue <= 0");
        Ok(Self { directions, values, texels })
    }
}

/// The eigenvectors (columns) and eigenvalues of the symmetric `m`, by decreasing
/// eigenvalue.
pub fn sorted_eigen(m: &Mat<f64>, what: &str) -> anyhow::Result<(Mat<f64>, Vec<f64>)> {
    ensure!(m.as_ref().is_all_finite(), "{what} has a NaN or infinite entry");
    let eig = m
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| anyhow::anyhow!("the eigendecomposition of {what} failed ({e:?})"))?;
    let values = eig.S().column_vector();
    let mut order: Vec<usize> = (0..m.nrows()).collect();
    order.sort_by(|&i, &j| values[j].total_cmp(&values[i]));
    let u = Mat::<f64>::from_fn(m.nrows(), order.len(), |i, j| eig.U()[(i, order[j])]);
    Ok((u, order.iter().map(|&j| values[j]).collect()))
}

/// Eigenvalues (decreasing) that count: above the tolerance relative to the largest.
fn rank(e: &[f64]) -> usize {
    let top = e.first().copied().unwrap_or(0.0);
    e.iter().take_while(|&&v| v > top * RANK_TOLERANCE && v > 0.0).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    fn dense_moment(lights: &[f32], t: usize) -> Mat<f64> {
        let rows = lights.len() / t;
        Mat::<f64>::from_fn(t, t, |i, j| {
            (0..rows).map(|r| f64::from(lights[r * t + i]) * f64::from(lights[r * t + j])).sum::<f64>() / rows as f64
        })
    }

    /// Fewer lights than texels (the Gram side) and more (the moment side) give the
    /// same `M + lift I`, its root and inverse root as the dense matrix's own.
    #[test]
    fn both_sides_give_the_dense_metric_and_its_roots() {
        let mut rng = SplitMix::new(4);
        for (rows, t) in [(7usize, 20usize), (30, 12)] {
            let lights: Vec<f32> = (0..rows * t).map(|_| rng.uniform()).collect();
            let metric = LightMetric::of_lights(&lights, t).unwrap();
            assert_eq!(metric.rank(), rows.min(t));
            let m = dense_moment(&lights, t);
            let lift = metric.lift(0.5);
            let trace: f64 = (0..t).map(|i| m[(i, i)]).sum();
            assert!((lift - 0.5 * trace / t as f64).abs() < 1e-6 * lift);
            let plus = metric.dense(lift, |x| x);
            let root = metric.dense(lift, f64::sqrt);
            let inverse = metric.dense(lift, |x| 1.0 / x.sqrt());
            let square = &root * &root;
            let identity = &root * &inverse;
            for i in 0..t {
                for j in 0..t {
                    let want = m[(i, j)] + if i == j { lift } else { 0.0 };
                    assert!((plus[(i, j)] - want).abs() < 1e-4, "M + lift at ({i}, {j}): {} vs {want}", plus[(i, j)]);
                    assert!((square[(i, j)] - want).abs() < 1e-4, "root^2 at ({i}, {j})");
                    let one = if i == j { 1.0 } else { 0.0 };
                    assert!((identity[(i, j)] - one).abs() < 1e-4, "root * inverse root at ({i}, {j})");
                }
            }
        }
    }

    /// A checkpoint's arrays give the metric back; an old checkpoint's dense moment
    /// gives the same metric.
    #[test]
    fn checkpoint_arrays_and_the_old_dense_moment_give_the_same_metric() {
        let mut rng = SplitMix::new(9);
        let t = 10;
        let lights: Vec<f32> = (0..4 * t).map(|_| rng.uniform()).collect();
        let metric = LightMetric::of_lights(&lights, t).unwrap();
        let arrays = metric.checkpoint_arrays("m.");
        let read = |name: &str| {
            arrays.iter().find(|(n, _)| n == name).map(|(_, v)| v.clone()).ok_or_else(|| anyhow::anyhow!("no {name}"))
        };
        assert_eq!(LightMetric::from_checkpoint(&read, "m.", "legacy", t).unwrap(), metric);
        let m = dense_moment(&lights, t);
        let legacy: Vec<f32> = (0..t * t).map(|i| m[(i / t, i % t)] as f32).collect();
        let old = |name: &str| if name == "legacy" { Ok(legacy.clone()) } else { anyhow::bail!("no {name}") };
        let migrated = LightMetric::from_checkpoint(&old, "m.", "legacy", t).unwrap();
        assert_eq!(migrated.rank(), 4);
        let (a, b) = (migrated.dense(0.1, |x| x), metric.dense(0.1, |x| x));
        assert!((0..t * t).all(|i| (a[(i / t, i % t)] - b[(i / t, i % t)]).abs() < 1e-4));
        assert!(LightMetric::from_checkpoint(&read, "m.", "legacy", t + 1).is_err());
    }
}
