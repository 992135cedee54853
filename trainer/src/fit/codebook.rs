//! Coded latents: the bits of a vertex's record are shared out among the basis
//! coefficients, and each coefficient gets a scalar codebook of `2^bits` values
//! (Lloyd-Max: the levels that minimize its mean squared error). Many coarse
//! coefficients beat few fine ones: at 512 bits per vertex the allocation keeps
//! about 140 directions at 1 to 8 bits, where int8 keeps 64 (trainer/README.md).

use rayon::prelude::*;

use crate::fit::rng::SplitMix;

/// The most bits one coefficient gets (a code is at most a byte).
pub const MAX_BITS: u8 = nbf_format::quant::MAX_CODE_BITS;

/// Lloyd-Max iterations: the levels settle long before.
const ITERATIONS: usize = 40;

/// A scalar quantizer: sorted levels; a value is coded as its nearest level.
#[derive(Debug, Clone, PartialEq)]
pub struct Codebook {
    /// `2^bits` levels, increasing.
    pub levels: Vec<f32>,
}

impl Codebook {
    /// The Lloyd-Max codebook of `2^bits` levels for `samples` (each counting as its
    /// `weights` entry), and its weighted mean squared error on them. Levels start at
    /// the weighted quantiles, then alternate nearest-level assignment and centroids.
    pub fn fit(samples: &[f32], weights: &[f32], bits: u8) -> (Self, f64) {
        let count = 1usize << bits;
        let mut sorted: Vec<(f64, f64)> = samples
            .iter()
            .zip(weights)
            .filter(|(x, w)| x.is_finite() && w.is_finite() && **w > 0.0)
            .map(|(&x, &w)| (f64::from(x), f64::from(w)))
            .collect();
        let total: f64 = sorted.iter().map(|p| p.1).sum();
        if sorted.is_empty() || total <= 0.0 {
            return (Self { levels: vec![0.0; count] }, 0.0);
        }
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut levels = Vec::with_capacity(count);
        let mut cumulative = 0.0;
        let mut at = 0;
        for i in 0..count {
            let target = (2 * i + 1) as f64 / (2 * count) as f64 * total;
            while at + 1 < sorted.len() && cumulative + sorted[at].1 <= target {
                cumulative += sorted[at].1;
                at += 1;
            }
            levels.push(sorted[at].0);
        }
        for _ in 0..ITERATIONS {
            // Sorted samples: each level's cell is a contiguous run between midpoints.
            let mut sums = vec![0.0f64; count];
            let mut mass = vec![0.0f64; count];
            let mut cell = 0;
            for &(x, w) in &sorted {
                while cell + 1 < count && x > 0.5 * (levels[cell] + levels[cell + 1]) {
                    cell += 1;
                }
                sums[cell] += w * x;
                mass[cell] += w;
            }
            for i in 0..count {
                if mass[i] > 0.0 {
                    levels[i] = sums[i] / mass[i];
                }
            }
            levels.sort_by(f64::total_cmp);
        }
        let book = Self { levels: levels.iter().map(|&l| l as f32).collect() };
        let error =
            sorted.iter().map(|&(x, w)| w * (x - f64::from(book.value(book.code(x as f32)))).powi(2)).sum::<f64>()
                / total;
        (book, error)
    }

    /// Bits of a code.
    pub fn bits(&self) -> u8 {
        self.levels.len().trailing_zeros() as u8
    }

    /// The code of the level nearest to `x`.
    pub fn code(&self, x: f32) -> u32 {
        let l = &self.levels;
        let above = l.partition_point(|&v| v < x);
        let code = match above {
            0 => 0,
            i if i == l.len() => l.len() - 1,
            i => {
                if x - l[i - 1] <= l[i] - x {
                    i - 1
                } else {
                    i
                }
            }
        };
        code as u32
    }

    /// The value of `code`.
    pub fn value(&self, code: u32) -> f32 {
        self.levels.get(code as usize).copied().unwrap_or(0.0)
    }
}

/// A codebook per coefficient, bits shared out greedily.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentCode {
    /// One per coefficient kept, in basis order; none has 0 bits.
    pub books: Vec<Codebook>,
    /// The basis coefficient each book codes.
    pub dims: Vec<usize>,
}

impl LatentCode {
    /// Shares `total_bits` among the `k` coefficients of `samples` (`[rows, k]`, row
    /// r counting as `weights[r]`):
    /// every step gives one more bit to the coefficient whose squared error it lowers
    /// most (each at its Lloyd-Max optimum); a coefficient with 0 bits is dropped
    /// (coded as 0, its mean). Greedy is optimal here because each coefficient's
    /// error falls ever more slowly with its bits.
    pub fn allocate(samples: &[f32], weights: &[f32], k: usize, total_bits: usize, max_bits: u8) -> Self {
        let rows = samples.len() / k.max(1);
        let total: f64 = weights[..rows].iter().map(|&w| f64::from(w.max(0.0))).sum::<f64>().max(f64::MIN_POSITIVE);
        let max_bits = max_bits.min(MAX_BITS);
        // error[j][b]: coefficient j at b bits.
        let fitted: Vec<(Vec<f64>, Vec<Codebook>)> = (0..k)
            .into_par_iter()
            .map(|j| {
                let column: Vec<f32> = (0..rows).map(|r| samples[r * k + j]).collect();
                let mut errors = vec![
                    column
                        .iter()
                        .zip(weights)
                        .map(|(&x, &w)| f64::from(w.max(0.0)) * f64::from(x).powi(2))
                        .sum::<f64>()
                        / total,
                ];
                let mut books = vec![Codebook { levels: vec![0.0] }];
                for b in 1..=max_bits {
                    let (book, error) = Codebook::fit(&column, weights, b);
                    errors.push(error.min(errors[usize::from(b) - 1]));
                    books.push(book);
                }
                (errors, books)
            })
            .collect();
        let mut bits = vec![0u8; k];
        for _ in 0..total_bits {
            let best = (0..k)
                .filter(|&j| bits[j] < max_bits)
                .map(|j| (j, fitted[j].0[usize::from(bits[j])] - fitted[j].0[usize::from(bits[j]) + 1]))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((j, gain)) if gain > 0.0 => bits[j] += 1,
                _ => break,
            }
        }
        let dims: Vec<usize> = (0..k).filter(|&j| bits[j] > 0).collect();
        let books = dims.iter().map(|&j| fitted[j].1[usize::from(bits[j])].clone()).collect();
        Self { books, dims }
    }

    /// Bits of one record's codes.
    pub fn total_bits(&self) -> usize {
        self.books.iter().map(|b| usize::from(b.bits())).sum()
    }

    /// The codes `[rows, books]` of coefficients `[rows, k]` (all `k` of the basis).
    pub fn codes(&self, coefficients: &[f32], k: usize) -> Vec<u32> {
        coefficients
            .par_chunks_exact(k.max(1))
            .flat_map_iter(|row| self.dims.iter().zip(&self.books).map(move |(&j, b)| b.code(row[j])))
            .collect()
    }

    /// Code widths and the concatenated levels, as the blob stores them.
    pub fn tables(&self) -> (Vec<u8>, Vec<f32>) {
        (self.books.iter().map(Codebook::bits).collect(), self.books.iter().flat_map(|b| b.levels.clone()).collect())
    }
}

/// `count` rows of `0..weights.len()` drawn with probability proportional to
/// `weights` (with replacement), in increasing order.
pub fn weighted_sample(weights: &[f32], count: usize, seed: u64) -> Vec<usize> {
    let mut cumulative = Vec::with_capacity(weights.len());
    let mut total = 0.0f64;
    for &w in weights {
        total += f64::from(w.max(0.0));
        cumulative.push(total);
    }
    let mut rng = SplitMix::new(seed);
    let mut rows: Vec<usize> = (0..count)
        .map(|_| cumulative.partition_point(|&c| c < f64::from(rng.uniform()) * total).min(weights.len() - 1))
        .collect();
    rows.sort_unstable();
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lloyd_max_is_exact_on_as_many_values_as_levels() {
        let samples: Vec<f32> = (0..400).map(|i| [-2.0, -0.5, 0.25, 3.0][i % 4]).collect();
        let (book, error) = Codebook::fit(&samples, &[1.0; 400], 2);
        assert_eq!(book.levels, vec![-2.0, -0.5, 0.25, 3.0]);
        assert!(error < 1e-12);
        assert_eq!(book.code(0.3), 2);
        assert_eq!(book.code(-10.0), 0);
        assert_eq!(book.code(10.0), 3);
    }

    #[test]
    fn a_heavy_sample_pulls_a_level_to_itself() {
        // 99 samples at 0 and one at 10: a 1-bit book puts its levels at 0 and 10
        // whatever the weights, and the error counts the far sample at its weight.
        let mut samples = vec![0.0f32; 99];
        samples.push(10.0);
        let (book, error) = Codebook::fit(&samples, &[1.0; 100], 1);
        assert_eq!(book.levels, vec![0.0, 10.0]);
        assert!(error < 1e-12);
        // Two values 1 apart near 0, and the far one: 1 bit cannot hold all three;
        // the far value keeps its own level only when it weighs enough.
        let samples = [0.0f32, 1.0, 10.0];
        let (light, _) = Codebook::fit(&samples, &[1.0, 1.0, 0.001], 1);
        let (heavy, _) = Codebook::fit(&samples, &[1.0, 1.0, 1.0], 1);
        assert!(light.levels[1] < 5.0, "{:?}", light.levels);
        assert_eq!(heavy.levels[1], 10.0);
    }

    #[test]
    fn bits_go_where_the_variance_is() {
        // Coefficient 0 spreads 16x wider than coefficient 1; coefficient 2 is 0.
        let mut rng = SplitMix::new(1);
        let rows = 4000;
        let samples: Vec<f32> =
            (0..rows).flat_map(|_| [16.0 * (rng.uniform() - 0.5), rng.uniform() - 0.5, 0.0]).collect();
        let code = LatentCode::allocate(&samples, &vec![1.0; rows], 3, 8, 8);
        assert_eq!(code.dims, vec![0, 1], "the constant coefficient gets no bits");
        let bits: Vec<u8> = code.books.iter().map(Codebook::bits).collect();
        // Uniform sources: each bit divides the error by 4, so 16x the spread earns 4 bits more.
        assert_eq!(bits, vec![6, 2]);
        assert_eq!(code.total_bits(), 8);
    }
}
