//! nbf's recipe in closed form: the transfer images fall into a few clusters; each
//! cluster has its light-weighted principal basis (`fit::basis`) and a codebook per
//! coefficient (`fit::codebook`); a vertex stores its cluster and the codes of its
//! coefficients in a fixed record (blob format 1.2), and there is no DPI network:
//! `y = z_L . z_T` is exact for what the basis holds. The same fit, run on the
//! target's own bake, is `nbf export --fine-tune`.
//!
//! Clusters work as in clustered PCA (Sloan et al. 2003): alternate fitting each
//! cluster's basis and codes to its vertices and moving every vertex to the cluster
//! that codes it with the least error of `y`. That error, in the light metric `M`,
//! is `|R(T - m_c)|^2 - |c|^2 + |c - q(c)|^2` for the cluster's mean `m_c`,
//! coefficients `c` and coded values `q(c)`; the first term is `T^T M T` (the same
//! for every cluster) `- 2 (M m_c) . T + m_c^T M m_c`, so a cluster's score costs
//! one dot product beyond its coefficients.

use anyhow::{Context as _, ensure};
use nbf_format::Activation;

use crate::config::CodedRecipe;
use crate::fit::basis::{LinearBasis, Visit, fit_bases};
use crate::fit::codebook::{Codebook, LatentCode, weighted_sample};
use crate::fit::kmeans::{kmeans, nearest};
use crate::fit::metric::LightMetric;
use crate::fit::mlp::{Layer, Mlp};
use crate::fit::principal::times_transpose;
use crate::fit::rng::{SplitMix, mix};
use crate::io::datafile::DataFile;

/// Rows read per step when streaming the training set. (At N = 128 a chunk is
/// 128 MiB, which the allocator maps afresh each time; 128-row chunks, which it does
/// not, made the training slower: its products are less efficient.)
pub const CHUNK: usize = 2048;
/// Basis coefficients that seed the clustering (k-means on them).
const SEED_COEFFICIENTS: usize = 16;
/// Rounds of refit and reassignment.
pub const ROUNDS: usize = 3;

/// One cluster: its basis restricted to the coefficients that get bits, and their
/// codebooks.
#[derive(Debug, Clone, PartialEq)]
pub struct Cluster {
    /// `[N^2]`.
    pub mean: Vec<f32>,
    /// `[kept, N^2]`: coefficient `j = encoder_j . (T - mean)`.
    pub encoder: Vec<f32>,
    /// `[kept, N^2]`: what coefficient j stands for; lights project onto it.
    pub decoder: Vec<f32>,
    /// One per kept coefficient.
    pub books: Vec<Codebook>,
    /// `-2 M mean` (`[N^2]`) and `mean^T M mean`: the cluster's score (module docs).
    pub score: (Vec<f32>, f32),
}

/// The coded model: clusters (a power of two) sharing one light metric.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusteredCode {
    /// The clusters.
    pub clusters: Vec<Cluster>,
    /// Bytes of a vertex's record.
    pub record_len: u32,
    /// `E[w w^T]` of the training lights: the metric of every fit.
    pub metric: LightMetric,
    /// Texels.
    pub texels: usize,
}

/// A vertex's cluster and the codes of its cluster's coefficients.
pub struct Coded {
    /// Per vertex.
    pub clusters: Vec<u32>,
    /// `[vertices, block]`, 0 past the cluster's own coefficients.
    pub codes: Vec<u32>,
}

impl ClusteredCode {
    /// Latent columns per cluster: the most coefficients any cluster keeps, plus its mean.
    pub fn block(&self) -> usize {
        self.clusters.iter().map(|c| c.books.len()).max().unwrap_or(0) + 1
    }

    /// Latent size D of the blob.
    pub fn latent_dim(&self) -> usize {
        self.clusters.len() * self.block()
    }

    /// The light encoder: `[D, N^2]`, block c's rows `decoder_j / N`, then its mean's
    /// `mean / N^2`, then zero rows; `z_T` is coefficient / N and 1 for the mean.
    pub fn light_encoder(&self, n: u32) -> Mlp {
        let (t, block, scale) = (self.texels, self.block(), 1.0 / n as f32);
        let mut weight = Vec::with_capacity(self.latent_dim() * t);
        for c in &self.clusters {
            weight.extend(c.decoder.iter().map(|v| v * scale));
            weight.extend(c.mean.iter().map(|v| v * scale * scale));
            weight.extend(std::iter::repeat_n(0.0, (block - 1 - c.books.len()) * t));
        }
        let d = self.latent_dim();
        Mlp {
            layers: vec![Layer { inputs: t, outputs: d, activation: Activation::Identity, weight, bias: vec![0.0; d] }],
        }
    }

    /// Code widths `[clusters, block]` and the codebook, in latent units, as the blob
    /// stores them. The mean's column has one level, 1; padding columns one level, 0.
    pub fn tables(&self, n: u32) -> (Vec<u8>, Vec<f32>) {
        let (block, scale) = (self.block(), 1.0 / n as f32);
        let (mut widths, mut levels) = (Vec::new(), Vec::new());
        for c in &self.clusters {
            for b in &c.books {
                widths.push(b.bits());
                levels.extend(b.levels.iter().map(|l| l * scale));
            }
            widths.push(0);
            levels.push(1.0);
            for _ in c.books.len() + 1..block {
                widths.push(0);
                levels.push(0.0);
            }
        }
        (widths, levels)
    }

    /// The typical size of each latent `[D]`, from the model alone: the root mean
    /// square of its codebook's levels (each level the code of as many training
    /// coefficients, roughly), 1 for a mean's column, 0 for padding.
    pub fn latent_scales(&self, n: u32) -> Vec<f32> {
        let (widths, levels) = self.tables(n);
        let mut scales = Vec::with_capacity(widths.len());
        let mut at = 0;
        for &bits in &widths {
            let book = &levels[at..at + (1usize << bits)];
            scales.push((book.iter().map(|l| l * l).sum::<f32>() / book.len() as f32).sqrt());
            at += book.len();
        }
        scales
    }

    /// Each row's cluster (least coding error of y) and codes, for rows `[rows, N^2]`.
    pub fn encode(&self, rows: &[f32]) -> Coded {
        let t = self.texels;
        let count = rows.len() / t;
        let block = self.block();
        let per_cluster: Vec<(Vec<f64>, Vec<u32>)> = self
            .clusters
            .iter()
            .map(|c| {
                let coefficients = c.coefficients(rows, t);
                let kept = c.books.len();
                let score = times_transpose(rows, &c.score.0, t);
                let mut errors = Vec::with_capacity(count);
                let mut codes = Vec::with_capacity(count * kept);
                for (row, s) in coefficients.chunks_exact(kept.max(1)).zip(&score) {
                    let mut e = f64::from(*s) + f64::from(c.score.1);
                    for (&x, b) in row.iter().zip(&c.books) {
                        let code = b.code(x);
                        e += f64::from(x - b.value(code)).powi(2) - f64::from(x).powi(2);
                        codes.push(code);
                    }
                    errors.push(e);
                }
                (errors, codes)
            })
            .collect();
        let mut clusters = Vec::with_capacity(count);
        let mut codes = vec![0u32; count * block];
        for r in 0..count {
            let best = (0..self.clusters.len())
                .min_by(|&a, &b| per_cluster[a].0[r].total_cmp(&per_cluster[b].0[r]))
                .unwrap_or(0);
            let kept = self.clusters[best].books.len();
            codes[r * block..r * block + kept].copy_from_slice(&per_cluster[best].1[r * kept..(r + 1) * kept]);
            clusters.push(best as u32);
        }
        Coded { clusters, codes }
    }

    /// The float latents `[rows, D]` of rows (coefficients / N in their cluster's
    /// block, 1 for its mean, 0 elsewhere) with their clusters chosen as `encode` does.
    pub fn float_latents(&self, rows: &[f32], n: u32) -> Vec<f32> {
        let (t, block, d) = (self.texels, self.block(), self.latent_dim());
        let coded = self.encode(rows);
        let mut out = vec![0.0f32; coded.clusters.len() * d];
        for (r, (&c, row)) in coded.clusters.iter().zip(rows.chunks_exact(t)).enumerate() {
            let cluster = &self.clusters[c as usize];
            let coefficients = cluster.coefficients(row, t);
            let at = r * d + c as usize * block;
            for (o, x) in out[at..].iter_mut().zip(&coefficients) {
                *o = x / n as f32;
            }
            out[at + cluster.books.len()] = 1.0;
        }
        out
    }
}

impl ClusteredCode {
    /// The cluster and codes of float latents made by [`Self::float_latents`]: the
    /// cluster is the block whose mean column is 1, each code the nearest level.
    pub fn codes_of_latents(&self, latents: &[f32], n: u32) -> anyhow::Result<Coded> {
        let (block, d) = (self.block(), self.latent_dim());
        let rows = latents.len() / d.max(1);
        let mut clusters = Vec::with_capacity(rows);
        let mut codes = vec![0u32; rows * block];
        for (r, z) in latents.chunks_exact(d).enumerate() {
            let c = (0..self.clusters.len())
                .find(|&c| z[c * block + self.clusters[c].books.len()] == 1.0)
                .context("a latent row belongs to no cluster")?;
            for (k, b) in self.clusters[c].books.iter().enumerate() {
                codes[r * block + k] = b.code(z[c * block + k] * n as f32);
            }
            clusters.push(c as u32);
        }
        Ok(Coded { clusters, codes })
    }
}

impl Cluster {
    fn coefficients(&self, rows: &[f32], t: usize) -> Vec<f32> {
        let centered: Vec<f32> =
            rows.chunks_exact(t).flat_map(|r| r.iter().zip(&self.mean).map(|(v, m)| v - m)).collect();
        times_transpose(&centered, &self.encoder, t)
    }
}

/// What a fit reads: the rows to code (streamed by chunks), their area weights, and
/// the light metric.
pub struct FitData<'a> {
    /// Rows `i..` in chunks: `rows(i)` returns the chunk's rows `[.., N^2]`, `None` past the end.
    pub rows: &'a dyn Fn(usize) -> anyhow::Result<Option<Vec<f32>>>,
    /// Area weight of every row, in order.
    pub areas: &'a [f32],
    /// `E[w w^T]` of the training lights.
    pub metric: &'a LightMetric,
    /// Texels.
    pub texels: usize,
}

/// Fits the clustered coded model to `data` as `recipe` says (`clusters`,
/// `latent_dim` directions per cluster before the bit allocation).
pub fn fit(data: &FitData<'_>, recipe: &CodedRecipe, seed: u64) -> anyhow::Result<ClusteredCode> {
    let t = data.texels;
    let count = data.areas.len();
    ensure!(count > 0, "no transfer images to fit");
    let clusters = recipe.clusters as usize;
    let record_bits = recipe.bits_per_vertex as usize;
    let code_bits = record_bits - clusters.trailing_zeros() as usize;
    let k = recipe.directions;
    let ridge = recipe.light_ridge;
    // The rows the codebooks and the first clustering see, drawn by area.
    let sample_rows = weighted_sample(data.areas, recipe.samples, mix(seed ^ 0xc0de));
    let samples = gather(data, &sample_rows)?;
    let lift = data.metric.lift(ridge);
    let fit_cluster =
        |basis: LinearBasis, samples: &[f32], member: &dyn Fn(usize) -> bool| -> anyhow::Result<Cluster> {
            let (coefficients, weights) =
                with_outliers(data, &basis, basis.encode(samples), sample_rows.len(), member)?;
            let code = LatentCode::allocate(&coefficients, &weights, basis.k(), code_bits, recipe.max_bits);
            ensure!(!code.dims.is_empty(), "no basis coefficient varies: nothing to code");
            let basis = basis.select(&code.dims);
            // The score is in the metric the basis was fitted in: M plus its ridge.
            let m = faer::Mat::<f64>::from_fn(t, 1, |i, _| f64::from(basis.mean[i]));
            let mm = data.metric.apply(m.as_ref(), lift, |x| x);
            let constant = (0..t).map(|i| m[(i, 0)] * mm[(i, 0)]).sum::<f64>() as f32;
            Ok(Cluster {
                mean: basis.mean,
                encoder: basis.encoder,
                decoder: basis.decoder,
                books: code.books,
                score: ((0..t).map(|i| (-2.0 * mm[(i, 0)]) as f32).collect(), constant),
            })
        };
    let mut assignment = first_assignment(data, clusters, ridge, &samples, seed)?;
    let mut model = None;
    let rounds = if clusters > 1 { ROUNDS } else { 1 };
    for round in 0..rounds {
        let bases = bases_of(data, &assignment, clusters, k, ridge, mix(seed ^ round as u64))?;
        let mut whole = None;
        let mut fitted = Vec::with_capacity(clusters);
        for (c, basis) in bases.into_iter().enumerate() {
            let own: Vec<usize> = sample_rows.iter().copied().filter(|&r| assignment[r] == c as u32).collect();
            // A cluster that lost every sample keeps coding something: all rows.
            let fitted_cluster = match basis {
                Some(basis) if own.len() >= 16 => {
                    fit_cluster(basis, &gather(data, &own)?, &|r| assignment[r] == c as u32)
                }
                _ => {
                    if whole.is_none() {
                        whole = bases_of(data, &vec![0; count], 1, k, ridge, mix(seed ^ 0x3e))?.remove(0);
                    }
                    let basis = whole.clone().context("no rows of any weight to fit")?;
                    fit_cluster(basis, &samples, &|_| true)
                }
            };
            fitted.push(fitted_cluster.with_context(|| format!("cluster {c}"))?);
        }
        let code = ClusteredCode {
            clusters: fitted,
            record_len: recipe.bits_per_vertex / 8,
            metric: data.metric.clone(),
            texels: t,
        };
        if round + 1 < rounds {
            let moved = reassign(data, &code, &mut assignment)?;
            eprintln!(
                "clusters, round {}: {:.1}% of the vertices moved",
                round + 1,
                100.0 * moved as f64 / count as f64
            );
        }
        model = Some(code);
    }
    model.context("no clustering round ran")
}

/// The clustering's start: every row in one cluster; with more, k-means on the
/// leading coefficients of the whole set's basis, fitted on `samples`.
fn first_assignment(
    data: &FitData<'_>,
    clusters: usize,
    ridge: f64,
    samples: &[f32],
    seed: u64,
) -> anyhow::Result<Vec<u32>> {
    let mut assignment = vec![0u32; data.areas.len()];
    if clusters > 1 {
        let basis = bases_of(data, &assignment, 1, SEED_COEFFICIENTS, ridge, mix(seed ^ 0x5eed))?
            .remove(0)
            .context("no rows of any weight to fit")?;
        let (centroids, _) =
            kmeans(&basis.encode(samples), SEED_COEFFICIENTS, clusters, 30, &mut SplitMix::new(mix(seed ^ 0x4b)));
        let mut at = 0;
        while let Some(rows) = (data.rows)(at)? {
            let n_rows = rows.len() / data.texels;
            let coefficients = basis.encode(&rows);
            for (r, x) in coefficients.chunks_exact(SEED_COEFFICIENTS).enumerate() {
                assignment[at + r] = nearest(x, &centroids, SEED_COEFFICIENTS) as u32;
            }
            at += n_rows;
        }
    }
    Ok(assignment)
}

/// Moves every row to the cluster of `code` that codes it with the least error;
/// returns how many moved.
fn reassign(data: &FitData<'_>, code: &ClusteredCode, assignment: &mut [u32]) -> anyhow::Result<usize> {
    let mut at = 0;
    let mut moved = 0usize;
    while let Some(rows) = (data.rows)(at)? {
        let coded = code.encode(&rows);
        for (r, &c) in coded.clusters.iter().enumerate() {
            moved += usize::from(assignment[at + r] != c);
            assignment[at + r] = c;
        }
        at += coded.clusters.len();
    }
    Ok(moved)
}

/// The coefficients `[rows, k]` that codebooks are fitted on, and their weights: the
/// sample's (1 each), then every row of the cluster (`member`) with a coefficient
/// outside the sample's range, weighted by its area in sample units. The basis comes
/// from every row's moments, so it may hold a direction that only a few rows use;
/// a sample that missed them gets a codebook that clamps them to its end level
/// (what that did to the dragon: trainer/README.md, "Codes").
fn with_outliers(
    data: &FitData<'_>,
    basis: &LinearBasis,
    sample_coefficients: Vec<f32>,
    sample_count: usize,
    member: &dyn Fn(usize) -> bool,
) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    let (t, k) = (data.texels, basis.k());
    let mut range = vec![(f32::INFINITY, f32::NEG_INFINITY); k];
    for row in sample_coefficients.chunks_exact(k.max(1)) {
        for (r, &x) in range.iter_mut().zip(row) {
            *r = (r.0.min(x), r.1.max(x));
        }
    }
    let sample_rows = sample_coefficients.len() / k.max(1);
    let (mut coefficients, mut weights) = (sample_coefficients, vec![1.0f32; sample_rows]);
    let total_area: f64 = data.areas.iter().map(|&a| f64::from(a.max(0.0))).sum();
    let per_sample = total_area / sample_count.max(1) as f64;
    let mut at = 0;
    while let Some(rows) = (data.rows)(at)? {
        let n = rows.len() / t;
        let mine: Vec<usize> = (0..n).filter(|&r| member(at + r)).collect();
        let images: Vec<f32> = mine.iter().flat_map(|&r| rows[r * t..(r + 1) * t].iter().copied()).collect();
        for (&r, x) in mine.iter().zip(basis.encode(&images).chunks_exact(k.max(1))) {
            if x.iter().zip(&range).any(|(&v, &(lo, hi))| v < lo || v > hi) {
                coefficients.extend_from_slice(x);
                weights.push((f64::from(data.areas[at + r].max(0.0)) / per_sample) as f32);
            }
        }
        at += n;
    }
    Ok((coefficients, weights))
}

fn gather(data: &FitData<'_>, rows: &[usize]) -> anyhow::Result<Vec<f32>> {
    // Rows are sorted: walk the chunks once.
    let t = data.texels;
    let mut out = Vec::with_capacity(rows.len() * t);
    let mut at = 0;
    let mut next = rows.iter().peekable();
    while let Some(chunk) = (data.rows)(at)? {
        let n = chunk.len() / t;
        while let Some(&&r) = next.peek() {
            if r >= at + n {
                break;
            }
            out.extend_from_slice(&chunk[(r - at) * t..(r - at + 1) * t]);
            next.next();
        }
        at += n;
    }
    Ok(out)
}

/// The light-weighted basis of each cluster of `assignment` (`fit_bases`, one pass
/// or a few over the rows): `None` for a cluster without rows.
fn bases_of(
    data: &FitData<'_>,
    assignment: &[u32],
    clusters: usize,
    k: usize,
    ridge: f64,
    seed: u64,
) -> anyhow::Result<Vec<Option<LinearBasis>>> {
    let t = data.texels;
    let pass = |visit: &mut Visit<'_>| -> anyhow::Result<()> {
        let mut at = 0;
        while let Some(rows) = (data.rows)(at)? {
            let n = rows.len() / t;
            visit(&rows, &data.areas[at..at + n], &assignment[at..at + n])?;
            at += n;
        }
        Ok(())
    };
    fit_bases(&pass, clusters, data.metric, k, ridge, seed)
}

/// What coded rows stand for, `[rows, clusters * block]` (as the runtime decodes them).
pub fn decode(coded: &Coded, block: usize, widths: &[u8], levels: &[f32], clusters: usize) -> Vec<f32> {
    let mut bases = Vec::with_capacity(widths.len());
    let mut at = 0;
    for &w in widths {
        bases.push(at);
        at += 1usize << w;
    }
    let d = clusters * block;
    let mut out = vec![0.0f32; coded.clusters.len() * d];
    for (r, &c) in coded.clusters.iter().enumerate() {
        for k in 0..block {
            let column = c as usize * block + k;
            out[r * d + column] = levels[bases[column] + coded.codes[r * block + k] as usize];
        }
    }
    out
}

impl ClusteredCode {
    /// The arrays a checkpoint keeps of the basis: the light metric (`LightMetric`'s), then per cluster its mean,
    /// encoder, decoder, score, code widths (small integers, exact in f32) and levels.
    pub fn checkpoint_arrays(&self) -> Vec<(String, Vec<f32>)> {
        let code = self;
        let mut out = code.metric.checkpoint_arrays("light_metric.");
        for (i, c) in code.clusters.iter().enumerate() {
            let mut score = c.score.0.clone();
            score.push(c.score.1);
            out.push((format!("c{i}.mean"), c.mean.clone()));
            out.push((format!("c{i}.encoder"), c.encoder.clone()));
            out.push((format!("c{i}.decoder"), c.decoder.clone()));
            out.push((format!("c{i}.score"), score));
            out.push((format!("c{i}.widths"), c.books.iter().map(|b| f32::from(b.bits())).collect()));
            out.push((format!("c{i}.levels"), c.books.iter().flat_map(|b| b.levels.clone()).collect()));
        }
        out
    }

    /// The coded basis a checkpoint's `file` holds, its sizes checked against
    /// `clusters` and the resolution `n`.
    pub fn from_checkpoint(file: &DataFile, record_len: u32, clusters: usize, n: u32) -> anyhow::Result<Self> {
        ensure!((1..=nbf_format::MAX_CLUSTERS).contains(&clusters), "{clusters} clusters, where 1 to 16 are possible");
        let t = (n * n) as usize;
        let read = |name: &str| file.f32(name, 1).map(|(v, _)| v.to_vec());
        let metric = LightMetric::from_checkpoint(&read, "light_metric.", "light_moment", t)?;
        let mut out = Vec::with_capacity(clusters);
        for i in 0..clusters {
            let (mean, encoder, decoder) =
                (read(&format!("c{i}.mean"))?, read(&format!("c{i}.encoder"))?, read(&format!("c{i}.decoder"))?);
            let (mut score, widths, levels) =
                (read(&format!("c{i}.score"))?, read(&format!("c{i}.widths"))?, read(&format!("c{i}.levels"))?);
            let kept = widths.len();
            ensure!(
                mean.len() == t && encoder.len() == kept * t && decoder.len() == kept * t && score.len() == t + 1,
                "cluster {i}'s arrays disagree in size"
            );
            ensure!(
                widths.iter().all(|&w| (1.0..=8.0).contains(&w) && w.fract() == 0.0),
                "cluster {i}: code widths must be 1..=8 bits"
            );
            let mut books = Vec::with_capacity(kept);
            let mut at = 0;
            for &w in &widths {
                let len = 1usize << (w as u32);
                ensure!(at + len <= levels.len(), "cluster {i}: too few codebook levels");
                books.push(Codebook { levels: levels[at..at + len].to_vec() });
                at += len;
            }
            ensure!(at == levels.len(), "cluster {i}: too many codebook levels");
            let constant = score.pop().unwrap_or(0.0);
            out.push(Cluster { mean, encoder, decoder, books, score: (score, constant) });
        }
        Ok(ClusteredCode { clusters: out, record_len, metric, texels: t })
    }
}
