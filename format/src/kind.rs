//! What kind of model a blob holds, as types: how its DPI stage makes `y` from the two
//! latents ([`DpiHead`]), how its latents are stored ([`LatentStorage`]) and what its
//! light encoder reads ([`LightEncoding`]). Each kind is legal with each other one;
//! within a kind, the illegal combinations of the container's flags (a feature head
//! with the dot-product flag, a dot product alone with DPI layers, an empty DPI
//! network without it) cannot be built. Reader, writer, runtime, GPU path and
//! trainer match them exhaustively; FORMAT.md, "Model kinds", gives the version that
//! introduced each.

use crate::container::{FLAG_CODED_LATENTS, FLAG_DOT_PRODUCT, FLAG_FEATURE_HEAD, FLAG_WAVELET_LIGHT};

/// How `y` is made from the light's latent `z_L` and a vertex's `z_T`, carrying the
/// DPI network where there is one (`N`: the reader's borrowed layers, the writer's
/// buffers, the trainer's networks, or `()` for the kind alone).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DpiHead<N> {
    /// `y = MLP([z_L; z_T])`: the paper's DPI network (1.0).
    Network(N),
    /// `y = MLP([z_L; z_T]) + z_L . z_T`: an MLP's correction to the dot product (1.1).
    NetworkPlusDotProduct(N),
    /// `y = z_L . z_T`, no DPI layers (1.2).
    DotProduct,
    /// `y = z_L[..D] . z_T + z_L[D..D + H] . f(z_T) + z_L[D + H]`: the network `f` maps
    /// `z_T` to `H` features that the light's latent weighs (1.3).
    FeatureHead(N),
}

impl<N> DpiHead<N> {
    /// The DPI network, where the head has one.
    pub fn network(&self) -> Option<&N> {
        match self {
            Self::Network(n) | Self::NetworkPlusDotProduct(n) | Self::FeatureHead(n) => Some(n),
            Self::DotProduct => None,
        }
    }

    /// The same head over `f` of its network.
    pub fn map<M>(self, f: impl FnOnce(N) -> M) -> DpiHead<M> {
        match self {
            Self::Network(n) => DpiHead::Network(f(n)),
            Self::NetworkPlusDotProduct(n) => DpiHead::NetworkPlusDotProduct(f(n)),
            Self::DotProduct => DpiHead::DotProduct,
            Self::FeatureHead(n) => DpiHead::FeatureHead(f(n)),
        }
    }

    /// The same head over `f` of its network, or `f`'s error.
    ///
    /// # Errors
    ///
    /// The error `f` returns.
    pub fn try_map<M, E>(self, f: impl FnOnce(N) -> Result<M, E>) -> Result<DpiHead<M>, E> {
        Ok(match self {
            Self::Network(n) => DpiHead::Network(f(n)?),
            Self::NetworkPlusDotProduct(n) => DpiHead::NetworkPlusDotProduct(f(n)?),
            Self::DotProduct => DpiHead::DotProduct,
            Self::FeatureHead(n) => DpiHead::FeatureHead(f(n)?),
        })
    }

    /// The same head borrowing its network.
    pub fn as_ref(&self) -> DpiHead<&N> {
        match self {
            Self::Network(n) => DpiHead::Network(n),
            Self::NetworkPlusDotProduct(n) => DpiHead::NetworkPlusDotProduct(n),
            Self::DotProduct => DpiHead::DotProduct,
            Self::FeatureHead(n) => DpiHead::FeatureHead(n),
        }
    }

    /// The kind alone.
    pub fn kind(&self) -> DpiHead<()> {
        self.as_ref().map(|_| ())
    }

    /// Whether `y` holds the dot product `z_L . z_T` (its whole, or plus an MLP's
    /// correction), the container's DOT_PRODUCT flag.
    pub fn adds_dot_product(&self) -> bool {
        matches!(self, Self::NetworkPlusDotProduct(_) | Self::DotProduct)
    }

    /// The container's flags that say this head.
    pub fn flags(&self) -> u32 {
        match self {
            Self::Network(_) => 0,
            Self::NetworkPlusDotProduct(_) | Self::DotProduct => FLAG_DOT_PRODUCT,
            Self::FeatureHead(_) => FLAG_FEATURE_HEAD,
        }
    }

    /// The minor version that introduced this head.
    pub fn minor(&self) -> u16 {
        match self {
            Self::Network(_) => 0,
            Self::NetworkPlusDotProduct(_) => 1,
            Self::DotProduct => 2,
            Self::FeatureHead(_) => 3,
        }
    }
}

impl DpiHead<()> {
    /// The head that `flags` and a DPI network of `dpi_layers` layers say, or `None`
    /// for a combination no blob may hold.
    pub fn from_flags(flags: u32, dpi_layers: usize) -> Option<Self> {
        let (dot, features) = (flags & FLAG_DOT_PRODUCT != 0, flags & FLAG_FEATURE_HEAD != 0);
        match (dot, features, dpi_layers) {
            (true, true, _) | (false, false, 0) | (false, true, 0) => None,
            (true, false, 0) => Some(Self::DotProduct),
            (true, false, _) => Some(Self::NetworkPlusDotProduct(())),
            (false, true, _) => Some(Self::FeatureHead(())),
            (false, false, _) => Some(Self::Network(())),
        }
    }
}

/// How a blob stores its vertices' latents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatentStorage {
    /// A matrix `[vertices, D]` of f32, f16 or int8 (1.0).
    Matrix,
    /// Coded records: a cluster index and each direction's code (1.2).
    Coded,
}

/// What a blob's light encoder's first layer reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LightEncoding {
    /// Every texel of the octahedral map (1.0).
    Dense,
    /// The map's tiled Haar coefficients at a support per block of outputs (1.4).
    Wavelet,
}

/// A blob's kind, whole: its head, its latents and its light encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelShape {
    /// How `y` is made.
    pub head: DpiHead<()>,
    /// How latents are stored.
    pub latents: LatentStorage,
    /// What the light encoder reads.
    pub light: LightEncoding,
}

impl ModelShape {
    /// The container's flags that say this shape.
    pub fn flags(&self) -> u32 {
        let coded = match self.latents {
            LatentStorage::Matrix => 0,
            LatentStorage::Coded => FLAG_CODED_LATENTS,
        };
        let wavelet = match self.light {
            LightEncoding::Dense => 0,
            LightEncoding::Wavelet => FLAG_WAVELET_LIGHT,
        };
        self.head.flags() | coded | wavelet
    }

    /// The lowest minor version that holds this shape: the newest of its parts.
    pub fn minor(&self) -> u16 {
        let latents = match self.latents {
            LatentStorage::Matrix => 0,
            LatentStorage::Coded => 2,
        };
        let light = match self.light {
            LightEncoding::Dense => 0,
            LightEncoding::Wavelet => 4,
        };
        self.head.minor().max(latents).max(light)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_head_reads_back_from_its_flags_and_illegal_ones_do_not() {
        for head in
            [DpiHead::Network(()), DpiHead::NetworkPlusDotProduct(()), DpiHead::DotProduct, DpiHead::FeatureHead(())]
        {
            let layers = if head == DpiHead::DotProduct { 0 } else { 2 };
            assert_eq!(DpiHead::from_flags(head.flags(), layers), Some(head));
        }
        assert_eq!(DpiHead::from_flags(FLAG_DOT_PRODUCT | FLAG_FEATURE_HEAD, 2), None);
        assert_eq!(DpiHead::from_flags(0, 0), None);
        assert_eq!(DpiHead::from_flags(FLAG_FEATURE_HEAD, 0), None);
    }

    #[test]
    fn a_shape_needs_the_minor_of_its_newest_part() {
        let shape = |head, latents, light| ModelShape { head, latents, light }.minor();
        assert_eq!(shape(DpiHead::Network(()), LatentStorage::Matrix, LightEncoding::Dense), 0);
        assert_eq!(shape(DpiHead::NetworkPlusDotProduct(()), LatentStorage::Matrix, LightEncoding::Dense), 1);
        assert_eq!(shape(DpiHead::DotProduct, LatentStorage::Matrix, LightEncoding::Dense), 2);
        assert_eq!(shape(DpiHead::Network(()), LatentStorage::Coded, LightEncoding::Dense), 2);
        assert_eq!(shape(DpiHead::FeatureHead(()), LatentStorage::Coded, LightEncoding::Dense), 3);
        assert_eq!(shape(DpiHead::DotProduct, LatentStorage::Coded, LightEncoding::Wavelet), 4);
    }
}
