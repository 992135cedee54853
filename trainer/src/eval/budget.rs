//! The shared bytes a game ships beside the 64 bytes per vertex, for every method
//! alike: at most 4 MiB for a model fitted on training objects (pretrained), at most
//! 1 MiB for one fitted to the object it shades. At N = 128 a basis image is 16,384
//! texels, so a CPCA of 16 clusters of 63 f16 images (32 MiB) is far over, and the
//! baselines held to the budget trade clusters, then directions, for what fits.

use super::SCENE_ITSELF;

/// How a basis is stored: what decides the shared bytes a budget holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BasisPrecision {
    /// Mean and basis images in f32.
    F32,
    /// Mean and basis images in f16.
    F16,
    /// The mean in f16 (it carries most of every image), each basis image in int8
    /// with an f32 scale: half the bytes of f16, so a budget holds twice the images.
    Int8,
}

impl BasisPrecision {
    /// Bytes of a mean and `k` basis images of `texels` stored so.
    pub fn shared_bytes(self, k: usize, texels: usize) -> usize {
        match self {
            Self::F32 => 4 * texels * (k + 1),
            Self::F16 => 2 * texels * (k + 1),
            Self::Int8 => 2 * texels + k * (texels + 4),
        }
    }

    /// What a label says of it: nothing for the usual store of its coefficients.
    pub fn label(self) -> &'static str {
        if self == Self::Int8 { ", int8 basis" } else { "" }
    }

    /// What a file name says of it.
    pub fn slug(self) -> &'static str {
        if self == Self::Int8 { "_i8basis" } else { "" }
    }
}

/// Shared bytes of a model fitted on training objects.
pub const PRETRAINED: usize = 4 << 20;

/// Shared bytes of a model fitted to the object it shades.
pub const FITTED_TO_OBJECT: usize = 1 << 20;

/// The budget of a basis fitted on `fitted_on`.
pub fn shared_budget(fitted_on: &str) -> usize {
    if fitted_on == SCENE_ITSELF { FITTED_TO_OBJECT } else { PRETRAINED }
}

/// What a label ends with when `shared` bytes are over the budget of `fitted_on`.
pub fn label_suffix(shared: usize, fitted_on: &str) -> &'static str {
    if shared > shared_budget(fitted_on) { ", no budget" } else { "" }
}

/// Within `budget` bytes, the largest basis of at most `clusters` clusters of at
/// most `k` directions of `texels`: `(clusters, k, precision)`. The largest `k` that
/// holds one cluster, then the most clusters at it, in f16 where that holds as many
/// as int8. None when not even one direction fits.
pub fn largest_within(
    budget: usize,
    clusters: usize,
    k: usize,
    texels: usize,
) -> Option<(usize, usize, BasisPrecision)> {
    (1..=k).rev().find_map(|k| {
        let held = |p: BasisPrecision| (budget / p.shared_bytes(k, texels)).min(clusters);
        let (f16, int8) = (held(BasisPrecision::F16), held(BasisPrecision::Int8));
        let (count, precision) = if f16 >= int8 { (f16, BasisPrecision::F16) } else { (int8, BasisPrecision::Int8) };
        (count >= 1).then_some((count, k, precision))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_128_the_budgets_hold_three_int8_clusters_and_one_basis_of_61() {
        let texels = 128 * 128;
        assert_eq!(largest_within(PRETRAINED, 16, 63, texels), Some((3, 63, BasisPrecision::Int8)));
        // A mean and 63 int8 images are 1,065,212 bytes: over 1 MiB, and 61 fit.
        assert_eq!(largest_within(FITTED_TO_OBJECT, 8, 63, texels), Some((1, 61, BasisPrecision::Int8)));
        assert_eq!(largest_within(FITTED_TO_OBJECT, 1, 64, texels), Some((1, 61, BasisPrecision::Int8)));
        assert!(BasisPrecision::Int8.shared_bytes(61, texels) <= FITTED_TO_OBJECT);
        assert!(BasisPrecision::Int8.shared_bytes(62, texels) > FITTED_TO_OBJECT);
    }

    #[test]
    fn at_32_the_usual_baselines_fit_in_f16() {
        let texels = 32 * 32;
        assert_eq!(largest_within(PRETRAINED, 16, 63, texels), Some((16, 63, BasisPrecision::F16)));
        assert_eq!(largest_within(FITTED_TO_OBJECT, 8, 63, texels), Some((8, 63, BasisPrecision::F16)));
        assert_eq!(label_suffix(BasisPrecision::F16.shared_bytes(63, texels) * 8, SCENE_ITSELF), "");
        assert_eq!(label_suffix(FITTED_TO_OBJECT + 1, SCENE_ITSELF), ", no budget");
        assert_eq!(label_suffix(FITTED_TO_OBJECT + 1, "30 training bakes"), "");
        assert_eq!(largest_within(10, 4, 8, texels), None);
    }
}
