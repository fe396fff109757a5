//! The coregionalized angles of a gaze model (`--angles coregionalized`, issue 12): one
//! two-output GP (the intrinsic coregionalization model of `gazemap_gp::coregional`) per phase
//! for (θ, φ) jointly, in place of the θ and φ GPs' predictions: its 2×2 predictive covariance
//! per input gives rotated ellipses.
//!
//! The ICM is exact, so it is fitted on an even thinning of the phase's training frames to at
//! most [`super::GazeModelParams::icm_frames`] (default 1000: half the `paper` preset's
//! exact-GP size, because the calibration refits it per fold: `docs/model.md`). Its kernel is the SE kernel with one length scale shared by θ and φ: the geometric
//! mean of the θ and φ GPs' length scales (which the preset's own search found, on its own
//! thinning), kept fixed; B (the latent functions' 2×2 covariance) and Σ (the full 2×2 noise
//! covariance) maximize the ICM's joint marginal likelihood from B = diag(σf,θ², σf,φ²),
//! Σ = diag(σn,θ², σn,φ²). With ℓ fixed, the search costs one eigendecomposition of the n×n
//! kernel matrix (each step of B and Σ is O(n)); a joint search of ℓ would cost one per step.
//! The θ and φ GPs are still fitted (they give ℓ and the starting point, and `report.json`'s
//! per-angle summaries).
//!
//! In a model file the ICM is stored as its hyperparameters and its training frames (inputs
//! and targets) and refitted at those hyperparameters when the file is read (no search: one
//! eigendecomposition), so the file holds O(n) numbers, not the n×n eigenvectors.

use gazemap_gp::faer::MatRef;
use gazemap_gp::{
    Basis, GpModel, IcmData, IcmHyperparameters, IcmModel, IcmNoise, IcmParams, KernelKind,
};
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::normalize::Sample;
use crate::region::GazeDistribution;

/// How the two angles are modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AngleModel {
    /// Two independent GPs, one per angle (the paper's model).
    #[default]
    Independent,
    /// One coregionalized two-output GP (ICM) for (θ, φ): correlated latent functions and a
    /// full 2×2 noise covariance, a 2×2 predictive covariance per input.
    Coregionalized,
}

impl AngleModel {
    /// The name used on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            AngleModel::Independent => "independent",
            AngleModel::Coregionalized => "coregionalized",
        }
    }
}

/// A fitted ICM with what it was fitted on (to store and refit it).
#[derive(Debug, Clone)]
pub struct IcmPart {
    /// The fitted model.
    pub model: IcmModel,
    /// Its training inputs (row-major n×6) and targets θ, φ.
    stored: IcmStored,
}

impl PartialEq for IcmPart {
    fn eq(&self, other: &Self) -> bool {
        self.stored == other.stored
    }
}

/// The model file's form of an ICM (the phase header's `icm` field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct IcmStored {
    hyperparameters: IcmHyperparameters,
    /// Row-major n×6 normalized inputs.
    inputs: Vec<f64>,
    theta: Vec<f64>,
    phi: Vec<f64>,
}

fn gp_error(what: String) -> impl Fn(gazemap_gp::GpError) -> StudyError {
    move |source| StudyError::Gp {
        context: what.clone(),
        source,
    }
}

fn thinned<'a>(samples: &[&'a Sample], max_frames: usize) -> Vec<&'a Sample> {
    let stride = samples.len().div_ceil(max_frames.max(1)).max(1);
    samples.iter().step_by(stride).copied().collect()
}

fn params(fixed: Option<IcmHyperparameters>, initial: Option<IcmHyperparameters>) -> IcmParams {
    IcmParams {
        kernel: KernelKind::SquaredExponential,
        basis: Basis::Linear,
        noise: IcmNoise::Full,
        fixed,
        initial,
        fix_length_scale: true,
        ..IcmParams::default()
    }
}

impl IcmPart {
    fn fit_stored(
        stored: IcmStored,
        search: Option<IcmHyperparameters>,
    ) -> Result<Self, StudyError> {
        let n = stored.theta.len();
        let err = gp_error(format!(
            "fitting the coregionalized (θ, φ) GP on {n} frames"
        ));
        let x = MatRef::from_row_major_slice(&stored.inputs, n, 6);
        let data = IcmData::new(x, [&stored.theta, &stored.phi]).map_err(&err)?;
        let p = match search {
            Some(start) => params(None, Some(start)),
            None => params(Some(stored.hyperparameters.clone()), None),
        };
        let model = p.fit(&data).map_err(&err)?;
        let stored = IcmStored {
            hyperparameters: model.hyperparameters().clone(),
            ..stored
        };
        Ok(Self { model, stored })
    }

    fn stored_of(samples: &[&Sample], max_frames: usize, hyper: IcmHyperparameters) -> IcmStored {
        let kept = thinned(samples, max_frames);
        IcmStored {
            hyperparameters: hyper,
            inputs: kept.iter().flat_map(|s| s.input).collect(),
            theta: kept.iter().map(|s| s.target.theta).collect(),
            phi: kept.iter().map(|s| s.target.phi).collect(),
        }
    }

    /// Fits the ICM of a phase (see the module documentation), starting from the θ and φ GPs.
    pub fn fit(
        samples: &[&Sample],
        max_frames: usize,
        theta: &GpModel,
        phi: &GpModel,
    ) -> Result<Self, StudyError> {
        let (t, p) = (theta.hyperparameters(), phi.hyperparameters());
        let start = IcmHyperparameters {
            length_scale: vec![(t.length_scale[0] * p.length_scale[0]).sqrt()],
            b: [t.sigma_f * t.sigma_f, 0.0, p.sigma_f * p.sigma_f],
            noise: [t.sigma_n * t.sigma_n, 0.0, p.sigma_n * p.sigma_n],
        };
        let stored = Self::stored_of(samples, max_frames, start.clone());
        Self::fit_stored(stored, Some(start))
    }

    /// The ICM of `samples` (an even thinning to `max_frames`) at given hyperparameters (no
    /// search; e.g. B and Σ diagonal: two independent GPs with one length scale).
    pub fn with_hyperparameters(
        samples: &[&Sample],
        max_frames: usize,
        hyper: IcmHyperparameters,
    ) -> Result<Self, StudyError> {
        Self::fit_stored(Self::stored_of(samples, max_frames, hyper), None)
    }

    /// The ICM of `samples` at `like`'s hyperparameters (no search): the calibration's inner
    /// fits.
    pub fn refit(&self, samples: &[&Sample], max_frames: usize) -> Result<Self, StudyError> {
        let stored = Self::stored_of(samples, max_frames, self.stored.hyperparameters.clone());
        Self::fit_stored(stored, None)
    }

    /// The model file's form.
    pub(crate) fn stored(&self) -> &IcmStored {
        &self.stored
    }

    /// Refits a stored ICM at its hyperparameters (reading a model file).
    pub(crate) fn from_stored(stored: IcmStored) -> Result<Self, StudyError> {
        let n = stored.theta.len();
        if stored.phi.len() != n || stored.inputs.len() != 6 * n {
            return Err(StudyError::ModelFile {
                message: format!(
                    "coregionalized GP: {} inputs, {} θ and {} φ targets do not match",
                    stored.inputs.len(),
                    n,
                    stored.phi.len()
                ),
            });
        }
        Self::fit_stored(stored, None).map_err(|e| StudyError::ModelFile {
            message: format!("coregionalized GP: {e}"),
        })
    }

    /// The fitted hyperparameters.
    pub fn hyperparameters(&self) -> &IcmHyperparameters {
        self.model.hyperparameters()
    }

    /// Frames it was fitted on.
    pub fn frames(&self) -> usize {
        self.stored.theta.len()
    }

    /// Predicts normalized inputs: the marginal distribution of each angle and the correlation
    /// of (θ, φ) of a new observation.
    pub fn predict(&self, inputs: &[[f64; 6]]) -> Result<Vec<(GazeDistribution, f64)>, StudyError> {
        let flat: Vec<f64> = inputs.iter().flatten().copied().collect();
        let x = MatRef::from_row_major_slice(&flat, inputs.len(), 6);
        let p = self
            .model
            .predict(x)
            .map_err(gp_error(format!("predicting {} frames", inputs.len())))?;
        Ok(p.mean
            .iter()
            .zip(&p.cov)
            .map(|(m, c)| {
                let (a, b) = (c[0].sqrt(), c[2].sqrt());
                (
                    GazeDistribution {
                        theta: m[0],
                        phi: m[1],
                        sd_theta: a,
                        sd_phi: b,
                    },
                    (c[1] / (a * b)).clamp(-0.999_999, 0.999_999),
                )
            })
            .collect())
    }
}
