//! The baselines `nbf eval` fits (SH, PCA, CPCA, per-vertex wavelets), on what, and the set of
//! images they are fitted on.

use std::path::PathBuf;
use std::sync::Arc;

use super::budget::BasisPrecision;
use super::cpca::CpcaBaseline;
use super::method::Method;
use super::pca::{Pca, PcaBaseline};
use super::saved::SavedFits;
use super::sh::{Sh, ShData};
use super::wavelet::WaveletBaseline;
use super::{budget, fit_suffix, pca};
use crate::scene::bake::Bake;

/// Which linear baselines `nbf eval` fits, and on what.
#[derive(Debug, Clone, Default)]
pub struct Baselines {
    /// SH orders.
    pub sh_orders: Vec<usize>,
    /// PCA component counts, f32 coefficients.
    pub pca_k: Vec<usize>,
    /// PCA component counts, int8 coefficients.
    pub pca_int8_k: Vec<usize>,
    /// CPCA as (clusters, k), int8 coefficients.
    pub cpca: Vec<(usize, usize)>,
    /// Per-vertex wavelet PRT at these bytes per vertex (fitted on the scene alone:
    /// it shares nothing).
    pub wavelet_bytes: Vec<usize>,
    /// Bakes the PCA and CPCA bases are fitted on (empty: the scene).
    pub train: Vec<PathBuf>,
    /// PCA component counts, int8, fitted on the scene itself (beside `train`).
    pub scene_pca_int8_k: Vec<usize>,
    /// CPCA as (clusters, k), fitted on the scene itself (beside `train`).
    pub scene_cpca: Vec<(usize, usize)>,
    /// A folder where the PCA and CPCA fits are kept (`saved`), and found again by a
    /// later run on the same inputs.
    pub fits: Option<PathBuf>,
    /// Beside every int8 PCA and CPCA row over its shared budget (`budget`), the
    /// largest of its kind within it.
    pub within_budget: bool,
}

/// A PCA row: `(k, int8 coefficients, basis)`.
type PcaRow = (usize, bool, BasisPrecision);

/// A CPCA row: `(clusters, k, basis)`.
type CpcaRow = (usize, usize, BasisPrecision);

/// Images a PCA or CPCA basis is fitted on, at most.
const FIT_SAMPLES: usize = 32_768;

impl Baselines {
    /// The methods, fitted: SH on the scene, PCA and CPCA on the training bakes (on
    /// the scene when there are none), and the scene-fitted rows on the scene.
    pub fn methods(&self, scene: &Bake) -> anyhow::Result<Vec<Box<dyn Method>>> {
        let mut methods: Vec<Box<dyn Method>> = Vec::new();
        if let Some(&max_order) = self.sh_orders.iter().max() {
            let data = Arc::new(ShData::new(scene, max_order)?);
            for &order in &self.sh_orders {
                methods.push(Box::new(Sh { order, data: data.clone() }));
            }
        }
        let side = scene.info().settings.resolution;
        if !self.wavelet_bytes.is_empty() {
            if WaveletBaseline::supports(side) {
                WaveletBaseline::fit(scene, &self.wavelet_bytes)?.into_iter().for_each(|c| methods.push(Box::new(c)));
            } else {
                eprintln!("wavelet PRT left out: it needs a side that is a power of two up to 256, not N = {side}");
            }
        }
        let fits = [
            (self.train.clone(), self.pca_k.clone(), self.pca_int8_k.clone(), self.cpca.clone()),
            (Vec::new(), Vec::new(), self.scene_pca_int8_k.clone(), self.scene_cpca.clone()),
        ];
        for (bakes, pca_k, pca_int8_k, cpca) in fits {
            if pca_k.is_empty() && pca_int8_k.is_empty() && cpca.is_empty() {
                continue;
            }
            let saved = self.fits.as_deref().map(|dir| SavedFits::new(dir, scene, &bakes)).transpose()?;
            let mut set = FitSet { scene, bakes: &bakes, fitted_on: pca::fitted_on(&bakes), samples: None, saved };
            let (pcas, cpcas) = self.stores(&set.fitted_on, scene.texels(), (&pca_k, &pca_int8_k), &cpca);
            set.pca_baselines(&pcas, &mut methods)?;
            for (clusters, k, basis) in cpcas {
                methods.push(Box::new(set.cpca_baseline((clusters, k), basis)?));
            }
        }
        Ok(methods)
    }

    /// The PCA and CPCA rows of one fit set: f32 rows in f32, int8 ones on f16
    /// bases, and with `within_budget` beside each one over its budget the largest
    /// within it (`budget::largest_within`).
    pub(super) fn stores(
        &self,
        fitted_on: &str,
        texels: usize,
        (pca_k, pca_int8_k): (&[usize], &[usize]),
        cpca: &[(usize, usize)],
    ) -> (Vec<PcaRow>, Vec<CpcaRow>) {
        let limit = budget::shared_budget(fitted_on);
        let within = |clusters: usize, k: usize| {
            let over = clusters * BasisPrecision::F16.shared_bytes(k, texels) > limit;
            (self.within_budget && over).then(|| budget::largest_within(limit, clusters, k, texels)).flatten()
        };
        fn add<T: PartialEq>(rows: &mut Vec<T>, row: T) {
            if !rows.contains(&row) {
                rows.push(row);
            }
        }
        let mut pcas = Vec::new();
        pca_k.iter().for_each(|&k| add(&mut pcas, (k, false, BasisPrecision::F32)));
        for &k in pca_int8_k {
            add(&mut pcas, (k, true, BasisPrecision::F16));
            within(1, k).into_iter().for_each(|(_, k, basis)| add(&mut pcas, (k, true, basis)));
        }
        let mut cpcas = Vec::new();
        for &(clusters, k) in cpca {
            add(&mut cpcas, (clusters, k, BasisPrecision::F16));
            within(clusters, k).into_iter().for_each(|row| add(&mut cpcas, row));
        }
        (pcas, cpcas)
    }
}

/// The PCA and CPCA baselines fitted on one set of bakes: their samples are read
/// once, when a fit needs them (not when every fit is saved).
struct FitSet<'a> {
    scene: &'a Bake,
    bakes: &'a [PathBuf],
    fitted_on: String,
    samples: Option<Vec<f32>>,
    saved: Option<SavedFits>,
}

impl FitSet<'_> {
    fn samples(&mut self) -> anyhow::Result<&mut Vec<f32>> {
        if self.samples.is_none() {
            self.samples = Some(pca::samples(self.scene, self.bakes, FIT_SAMPLES)?);
        }
        self.samples.as_mut().ok_or_else(|| anyhow::anyhow!("no samples"))
    }

    /// PCA of every `(k, int8, basis)`, from one fit of the largest k: every smaller
    /// k is its leading directions.
    fn pca_baselines(&mut self, wanted: &[PcaRow], methods: &mut Vec<Box<dyn Method>>) -> anyhow::Result<()> {
        let Some(largest) = wanted.iter().map(|w| w.0).max() else { return Ok(()) };
        let texels = self.scene.texels();
        let mut fit = None;
        for &(k, int8, basis) in wanted {
            let int8_name = if int8 { "_int8" } else { "" };
            let name = format!("pca{k}{int8_name}{}{}", basis.slug(), fit_suffix(&self.fitted_on));
            let settings =
                format!("PCA k = {k} of {largest}, int8 {int8}{}, {FIT_SAMPLES} samples, seed 7", basis.label());
            let kept = self.saved.as_ref().and_then(|s| s.load(&name, &settings));
            if let Some(b) = kept.and_then(|a| PcaBaseline::from_saved(a, k, texels, &self.fitted_on, (int8, basis))) {
                methods.push(Box::new(b));
                continue;
            }
            if fit.is_none() {
                let progress =
                    crate::io::progress::spinner(&format!("fitting PCA k = {largest} on {}", self.fitted_on));
                fit = Some(Pca::fit(self.samples()?, texels, largest, 7)?);
                progress.finish_and_clear();
            }
            let directions = fit.as_ref().map(|f| f.leading(k)).ok_or_else(|| anyhow::anyhow!("no PCA fit"))?;
            let baseline = PcaBaseline::new(self.scene, directions, &self.fitted_on, int8, basis)?;
            if let Some(saved) = &self.saved {
                saved.save(&name, &settings, &baseline.saved_arrays())?;
            }
            methods.push(Box::new(baseline));
        }
        Ok(())
    }

    fn cpca_baseline(&mut self, (clusters, k): (usize, usize), basis: BasisPrecision) -> anyhow::Result<CpcaBaseline> {
        let name = format!("cpca{clusters}x{k}{}{}", basis.slug(), fit_suffix(&self.fitted_on));
        let settings = format!("CPCA {clusters} x {k}{}, {FIT_SAMPLES} samples, seed 11", basis.label());
        let texels = self.scene.texels();
        let kept = self.saved.as_ref().and_then(|s| s.load(&name, &settings));
        if let Some(b) = kept.and_then(|a| CpcaBaseline::from_saved(a, (clusters, k), texels, &self.fitted_on, basis)) {
            return Ok(b);
        }
        let (scene, fitted_on) = (self.scene, self.fitted_on.clone());
        let baseline = CpcaBaseline::fit(scene, self.samples()?, &fitted_on, (clusters, k), basis)?;
        if let Some(saved) = &self.saved {
            let arrays = baseline.saved_arrays();
            saved.save(&name, &settings, &arrays.iter().map(Vec::as_slice).collect::<Vec<_>>())?;
        }
        Ok(baseline)
    }
}
