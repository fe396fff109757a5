//! The gaze model (paper, Sec. V-C): two Gaussian processes, one for θ and one for φ, on the
//! normalized 6-D head pose, with a linear basis and the squared-exponential kernel; one pair
//! per phase. Built as `GazeModelParams` (builder, with the presets) → [`GazeModelParams::check`]
//! → [`ValidGazeModelParams::fit`] → [`GazeModel`], which predicts a [`GazeDistribution`] per
//! frame and serializes to bytes.
//!
//! # Presets
//!
//! | preset | GP per angle | hyperparameters | why |
//! | --- | --- | --- | --- |
//! | [`Preset::Paper`] | exact GP on a seeded random subset of at most 2000 frames (MATLAB `fitrgp`'s default `FitMethod = 'sd'`, `ActiveSetSize = 2000`, `ActiveSetMethod = 'random'` for n > 2000), plug-in β, linear basis, isotropic SE | maximum likelihood on the subset | faithful to the paper and `fitrgp` |
//! | [`Preset::Full`] | every training frame, sparse (VFE by default, FITC as an option) with `inducing` k-means++ inducing points | VFE bound maximized on an even thinning to `search_frames` frames, then the posterior on all frames with those hyperparameters | all the data at a cost that fits the evaluation's budget; chosen by evaluation (`docs/model.md`) |
//! | [`Preset::Calibrated`] | `Full`'s GPs, then [`crate::conformal::calibrate`] on the training drivers (stored in [`PhaseModel::calibration`]) | as `Full`; the calibration's inner fits reuse them | regions calibrated per predicted zone, correlated angles (`docs/model.md`) |
//!
//! # Parameters
//!
//! | name | default | range | purpose |
//! | --- | --- | --- | --- |
//! | `preset` | `Full` | `Paper`, `Full`, `Calibrated` | the GP method (above) |
//! | `calibration` | [`crate::conformal::CalibrationOptions::default`] | see there | `Calibrated`: the calibration |
//! | `normalization` | [`NormalizationOptions::paper`] | see [`crate::normalize`] | Eq. 1 frames and marker mapping |
//! | `seed` | 0 | any | subsets, k-means++ |
//! | `subset_size` | 2000 | ≥ 10 | `Paper`: frames of the exact GP |
//! | `sparse` | `Vfe` | `Vfe`, `Fitc` | `Full`: approximation |
//! | `inducing` | 128 | ≥ 8 | `Full`: inducing points |
//! | `search_frames` | 6000 | ≥ 100 | `Full`: frames of the hyperparameter search (all if fewer) |
//! | `angles` | `Independent` | `Independent`, `Coregionalized` | two GPs, or one coregionalized two-output GP for (θ, φ) with a 2×2 predictive covariance ([`icm`]) |
//! | `icm_frames` | 1000 | 100–8000 | `Coregionalized`: frames of the exact ICM (an even thinning) |
//! | `noise` | `Homoscedastic` | `Homoscedastic`, `Heteroscedastic`, `HeteroscedasticLinear` | one noise level per angle, or ln σn²(x) quadratic (or linear) in the normalized 6-D input, fitted with the kernel ([`NoiseModel`], `gazemap_gp::noise`) |

mod file;
mod icm;

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, MarkerSet, Phase};
use gazemap_geometry::GazeAngles;
use gazemap_gp::faer::MatRef;
use gazemap_gp::{
    ActiveSet, Basis, BetaMode, FitObserver, FitReport, GpModel, GpParams, Inducing, KernelKind,
    Method, NoiseBasis,
};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::normalize::{MarkerMapping, NormalizationOptions, Normalizer, PoseStats, Sample};
use crate::pose_norm::{PoseNormalization, check_scale, pooled_scales};
use crate::region::GazeDistribution;
pub use file::{MODEL_SCHEMA, POSE_NORMALIZATION_SCHEMA};
pub use icm::{AngleModel, IcmPart};

/// The GP configuration of a gaze model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Exact GP on a subset of at most 2000 frames, as the paper with MATLAB `fitrgp`.
    Paper,
    /// All frames, sparse GP.
    Full,
    /// `Full`'s GPs, then a conformal calibration (`crate::conformal`): per predicted zone, the
    /// standardized residuals' 2×2 covariance (rotated ellipses) and the conformal quantiles of
    /// the squared Mahalanobis scores, from leave-one-driver-out over the training drivers.
    Calibrated,
}

impl Preset {
    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Full => "full",
            Preset::Calibrated => "calibrated",
        }
    }
}

/// The sparse approximation of [`Preset::Full`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum SparseMethod {
    /// Variational free energy (Titsias 2009).
    Vfe,
    /// Fully independent training conditional (Snelson & Ghahramani 2006).
    Fitc,
}

/// The noise of each angle's GP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NoiseModel {
    /// One noise level σn per angle and phase (the paper's model).
    #[default]
    Homoscedastic,
    /// Input-dependent noise: ln σn²(x) = ln σn² + wᵀψ(x), ψ linear and quadratic
    /// ([`NoiseBasis::Quadratic`]) in the standardized normalized 6-D input, the 12 weights
    /// fitted with the kernel hyperparameters by the same likelihood (the spread of the eyes
    /// around the head grows with how far the driver turns).
    Heteroscedastic,
    /// Input-dependent noise with the linear basis only ([`NoiseBasis::Linear`]: ln σn²(x)
    /// linear in the standardized input, 6 weights): a spread that grows toward one side of
    /// each pose parameter, not with the distance from the centre (measured in
    /// `docs/model.md`).
    HeteroscedasticLinear,
}

impl NoiseModel {
    /// The GP library's noise basis.
    pub fn basis(self) -> NoiseBasis {
        match self {
            NoiseModel::Homoscedastic => NoiseBasis::Constant,
            NoiseModel::Heteroscedastic => NoiseBasis::Quadratic,
            NoiseModel::HeteroscedasticLinear => NoiseBasis::Linear,
        }
    }
}

/// Unchecked options of a gaze model (builder; see the module's parameter table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GazeModelParams {
    /// GP configuration.
    pub preset: Preset,
    /// Normalization options.
    pub normalization: NormalizationOptions,
    /// Seed of subsets and k-means++.
    pub seed: u64,
    /// `Paper`: frames of the exact GP.
    pub subset_size: usize,
    /// `Full`: approximation.
    pub sparse: SparseMethod,
    /// `Full`: inducing points.
    pub inducing: usize,
    /// `Full`: frames of the hyperparameter search.
    pub search_frames: usize,
    /// Location and scale of the normalization (issue 16; default Eq. 1). Stored in the model
    /// file's own `pose_normalization` field, not among these options.
    #[serde(skip)]
    pub pose_normalization: PoseNormalization,
    /// `Calibrated`: the conformal calibration (absent in older files: the defaults).
    #[serde(default)]
    pub calibration: crate::conformal::CalibrationOptions,
    /// The noise of the GPs (absent in older files: homoscedastic).
    #[serde(default)]
    pub noise: NoiseModel,
    /// Independent or coregionalized angles (absent in older files: independent).
    #[serde(default)]
    pub angles: AngleModel,
    /// `Coregionalized`: frames of the exact ICM (absent in older files: 1000).
    #[serde(default = "default_icm_frames")]
    pub icm_frames: usize,
}

fn default_icm_frames() -> usize {
    1000
}

impl Default for GazeModelParams {
    fn default() -> Self {
        Self::new(Preset::Full)
    }
}

impl GazeModelParams {
    /// The defaults of a preset.
    pub fn new(preset: Preset) -> Self {
        Self {
            preset,
            normalization: NormalizationOptions::paper(),
            seed: 0,
            subset_size: 2000,
            sparse: SparseMethod::Vfe,
            inducing: 128,
            search_frames: 6000,
            pose_normalization: PoseNormalization::Eq1,
            calibration: crate::conformal::CalibrationOptions::default(),
            noise: NoiseModel::Homoscedastic,
            angles: AngleModel::Independent,
            icm_frames: default_icm_frames(),
        }
    }
    /// Independent or coregionalized angles ([`AngleModel`]).
    pub fn angles(mut self, a: AngleModel) -> Self {
        self.angles = a;
        self
    }
    /// Frames of the exact ICM of `Coregionalized`.
    pub fn icm_frames(mut self, n: usize) -> Self {
        self.icm_frames = n;
        self
    }
    /// The noise of the GPs ([`NoiseModel`]).
    pub fn noise(mut self, n: NoiseModel) -> Self {
        self.noise = n;
        self
    }
    /// Location and scale of the normalization ([`PoseNormalization`]).
    pub fn pose_normalization(mut self, m: PoseNormalization) -> Self {
        self.pose_normalization = m;
        self
    }
    /// Options of the conformal calibration of `Calibrated`.
    pub fn calibration(mut self, c: crate::conformal::CalibrationOptions) -> Self {
        self.calibration = c;
        self
    }
    /// Normalization options.
    pub fn normalization(mut self, n: NormalizationOptions) -> Self {
        self.normalization = n;
        self
    }
    /// Seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Subset size of `Paper`.
    pub fn subset_size(mut self, m: usize) -> Self {
        self.subset_size = m;
        self
    }
    /// Sparse method of `Full`.
    pub fn sparse(mut self, s: SparseMethod) -> Self {
        self.sparse = s;
        self
    }
    /// Inducing points of `Full`.
    pub fn inducing(mut self, m: usize) -> Self {
        self.inducing = m;
        self
    }
    /// Hyperparameter-search frames of `Full`.
    pub fn search_frames(mut self, n: usize) -> Self {
        self.search_frames = n;
        self
    }

    /// Checks the ranges.
    pub fn check(self) -> Result<ValidGazeModelParams, StudyError> {
        let bad = |key: &str, value: usize, reason: &str| StudyError::InvalidModelOption {
            key: key.to_owned(),
            value: value.to_string(),
            reason: reason.to_owned(),
        };
        if self.subset_size < 10 {
            return Err(bad("subset_size", self.subset_size, "must be at least 10"));
        }
        if self.inducing < 8 {
            return Err(bad("inducing", self.inducing, "must be at least 8"));
        }
        if self.search_frames < 100 {
            return Err(bad(
                "search_frames",
                self.search_frames,
                "must be at least 100",
            ));
        }
        self.calibration.check()?;
        if self.angles == AngleModel::Coregionalized {
            let bad_combo = |key: &str, value: &str, reason: &str| StudyError::InvalidModelOption {
                key: key.to_owned(),
                value: value.to_owned(),
                reason: reason.to_owned(),
            };
            if self.icm_frames < 100 || self.icm_frames > gazemap_gp::ICM_MAX_POINTS {
                return Err(bad(
                    "icm_frames",
                    self.icm_frames,
                    &format!(
                        "must be between 100 and {} (the exact ICM's size limit)",
                        gazemap_gp::ICM_MAX_POINTS
                    ),
                ));
            }
            if self.noise != NoiseModel::Homoscedastic {
                return Err(bad_combo(
                    "noise",
                    match self.noise {
                        NoiseModel::Heteroscedastic => "heteroscedastic",
                        _ => "heteroscedastic-linear",
                    },
                    "the coregionalized angles have one 2×2 noise covariance for every input: \
                     use --noise homoscedastic with --angles coregionalized",
                ));
            }
            if self.preset == Preset::Calibrated && self.calibration.method.is_plus() {
                return Err(bad_combo(
                    "calibration.method",
                    self.calibration.method.as_str(),
                    "jackknife+ and CV+ regions are not built for coregionalized angles: use \
                     the jackknife method with --angles coregionalized",
                ));
            }
        }
        Ok(ValidGazeModelParams(self))
    }
}

/// Checked options: fits models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidGazeModelParams(GazeModelParams);

/// Which of the two GPs a fit event belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Angle {
    /// θ.
    Theta,
    /// φ.
    Phi,
}

impl Angle {
    /// `theta` or `phi`.
    pub fn as_str(self) -> &'static str {
        match self {
            Angle::Theta => "theta",
            Angle::Phi => "phi",
        }
    }
}

/// The two GPs of one phase, with what they were trained on.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseModel {
    /// GP of θ.
    pub theta: GpModel,
    /// GP of φ.
    pub phi: GpModel,
    /// The reports of the hyperparameter searches of θ and φ.
    pub search: [FitReport; 2],
    /// The drivers whose frames trained it (sorted).
    pub drivers: Vec<String>,
    /// Number of training frames.
    pub frames: usize,
    /// The conformal calibration (`Calibrated` only), computed from the training drivers.
    pub calibration: Option<crate::conformal::Calibration>,
    /// The coregionalized (θ, φ) GP (`AngleModel::Coregionalized` only): it predicts, in
    /// place of `theta` and `phi`.
    pub icm: Option<IcmPart>,
}

impl ValidGazeModelParams {
    /// The options.
    pub fn params(&self) -> &GazeModelParams {
        &self.0
    }

    fn gp_params(&self, n: usize, seed: u64) -> GpParams {
        let base = GpParams::new()
            .basis(Basis::Linear)
            .kernel(KernelKind::SquaredExponential)
            .beta(BetaMode::Plugin)
            .noise(self.0.noise.basis())
            .seed(seed);
        let p = &self.0;
        match p.preset {
            Preset::Paper if n <= p.subset_size => base.method(Method::Exact),
            Preset::Paper => base
                .method(Method::SubsetOfData)
                .subset_size(p.subset_size)
                .active_set(ActiveSet::Random),
            Preset::Full | Preset::Calibrated => base
                .method(match p.sparse {
                    SparseMethod::Vfe => Method::Vfe,
                    SparseMethod::Fitc => Method::Fitc,
                })
                .inducing(Inducing::KMeans(p.inducing.min(n))),
        }
    }

    /// Fits one GP to inputs (row-major n×6) and targets; returns the model and the report of
    /// the hyperparameter search.
    fn fit_gp(
        &self,
        x: &[f64],
        y: &[f64],
        seed: u64,
        observer: &mut dyn FitObserver,
    ) -> Result<(GpModel, FitReport), gazemap_gp::GpError> {
        let n = y.len();
        let params = self.gp_params(n, seed);
        let full_data = gazemap_gp::TrainingData::from_rows(x.to_vec(), 6, y.to_vec())?;
        if self.0.preset == Preset::Paper || n <= self.0.search_frames {
            let model = params.check()?.fit_observed(&full_data, observer)?;
            let report = model.report().clone();
            return Ok((model, report));
        }
        // Full preset: hyperparameters on an even thinning, then the posterior on all frames
        // with those hyperparameters (the fixed fit evaluates once, it does not search).
        let stride = n.div_ceil(self.0.search_frames);
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for i in (0..n).step_by(stride) {
            xs.extend_from_slice(&x[6 * i..6 * i + 6]);
            ys.push(y[i]);
        }
        let search = gazemap_gp::TrainingData::from_rows(xs, 6, ys)?;
        let pilot = params.clone().check()?.fit_observed(&search, observer)?;
        let model = params
            .fixed(pilot.hyperparameters().clone())
            .check()?
            .fit_observed(&full_data, observer)?;
        Ok((model, pilot.report().clone()))
    }

    /// Fits the θ and φ GPs of one phase to samples (all of that phase).
    pub fn fit_phase(
        &self,
        samples: &[&Sample],
        observer: &mut dyn FnMut(Angle, &gazemap_gp::FitEvent),
    ) -> Result<PhaseModel, StudyError> {
        let Some(first) = samples.first() else {
            return Err(StudyError::NoLabelledFrames {
                what: "the training set".to_owned(),
            });
        };
        let phase = first.phase;
        let x: Vec<f64> = samples.iter().flat_map(|s| s.input).collect();
        let yt: Vec<f64> = samples.iter().map(|s| s.target.theta).collect();
        let yp: Vec<f64> = samples.iter().map(|s| s.target.phi).collect();
        let mut drivers: Vec<String> = samples.iter().map(|s| s.driver.clone()).collect();
        drivers.sort();
        drivers.dedup();
        let gp_error = |angle: Angle| {
            let drivers = drivers.clone();
            move |source| StudyError::Gp {
                context: format!(
                    "fitting the {} GP of {phase} on {} frames of {} drivers",
                    angle.as_str(),
                    samples.len(),
                    drivers.len()
                ),
                source,
            }
        };
        let seed = self.0.seed;
        let (theta, theta_search) = self
            .fit_gp(&x, &yt, seed, &mut |e: &gazemap_gp::FitEvent| {
                observer(Angle::Theta, e)
            })
            .map_err(gp_error(Angle::Theta))?;
        let (phi, phi_search) = self
            .fit_gp(
                &x,
                &yp,
                seed.wrapping_add(1),
                &mut |e: &gazemap_gp::FitEvent| observer(Angle::Phi, e),
            )
            .map_err(gp_error(Angle::Phi))?;
        let icm = match self.0.angles {
            AngleModel::Independent => None,
            AngleModel::Coregionalized => {
                Some(IcmPart::fit(samples, self.0.icm_frames, &theta, &phi)?)
            }
        };
        Ok(PhaseModel {
            theta,
            phi,
            search: [theta_search, phi_search],
            drivers,
            frames: samples.len(),
            calibration: None,
            icm,
        })
    }

    /// The θ and φ GPs of `samples` at the hyperparameters of `like` (no search): the inner
    /// fits of the conformal calibration. Every frame when there are at most `max_frames`,
    /// else an even thinning to `max_frames`.
    pub(crate) fn refit_fixed(
        &self,
        like: &PhaseModel,
        samples: &[&Sample],
        max_frames: usize,
    ) -> Result<(GpModel, GpModel), StudyError> {
        let stride = samples.len().div_ceil(max_frames.max(1)).max(1);
        let kept: Vec<&Sample> = samples.iter().step_by(stride).copied().collect();
        let x: Vec<f64> = kept.iter().flat_map(|s| s.input).collect();
        let err = |source| StudyError::Gp {
            context: format!("refitting a GP of the calibration on {} frames", kept.len()),
            source,
        };
        let fit = |gp: &GpModel, y: Vec<f64>, seed: u64| -> Result<GpModel, StudyError> {
            let data = gazemap_gp::TrainingData::from_rows(x.clone(), 6, y).map_err(err)?;
            self.gp_params(kept.len(), seed)
                .fixed(gp.hyperparameters().clone())
                .check()
                .map_err(err)?
                .fit_observed(&data, &mut |_: &gazemap_gp::FitEvent| {})
                .map_err(err)
        };
        let seed = self.0.seed;
        let theta = fit(
            &like.theta,
            kept.iter().map(|s| s.target.theta).collect(),
            seed,
        )?;
        let phi = fit(
            &like.phi,
            kept.iter().map(|s| s.target.phi).collect(),
            seed.wrapping_add(1),
        )?;
        Ok((theta, phi))
    }

    /// Checks that a model of these options can be stored in a model file: jackknife+ and CV+
    /// regions need every fold model at prediction time, which a model file does not carry
    /// ([`GazeModel`] refuses them in [`Self::fit`]; `train` asks before reading its inputs).
    pub fn check_storable(&self) -> Result<(), StudyError> {
        if self.0.preset == Preset::Calibrated && self.0.calibration.method.is_plus() {
            return Err(StudyError::InvalidModelOption {
                key: "calibration.method".to_owned(),
                value: self.0.calibration.method.as_str().to_owned(),
                reason: "jackknife+ and CV+ regions need every fold model at prediction time, \
                         which a model file does not store: evaluate (or demo) measures them; \
                         train a model with the jackknife method"
                    .to_owned(),
            });
        }
        Ok(())
    }

    /// Fits a model for every phase of `records`: the normalization of each driver and phase
    /// from their own frames, then the GPs of each phase on all its labelled frames.
    pub fn fit<'a>(
        &self,
        records: impl IntoIterator<Item = &'a FrameRecord> + Clone,
        markers: &MarkerSet,
        observer: &mut dyn FnMut(Phase, Angle, &gazemap_gp::FitEvent),
    ) -> Result<GazeModel, StudyError> {
        self.check_storable()?;
        let method = self.0.pose_normalization;
        let pose_scale = if method.uses_pooled_scale() {
            let scales = pooled_scales(records.clone(), self.0.normalization)?;
            for (phase, s) in &scales {
                check_scale(*phase, s)?;
            }
            scales
        } else {
            BTreeMap::new()
        };
        let normalizer =
            Normalizer::fit_method(records.clone(), self.0.normalization, method, &pose_scale)?;
        let samples = normalizer.samples(records, markers)?;
        let mut phases = BTreeMap::new();
        for phase in Phase::ALL {
            let of_phase: Vec<&Sample> = samples.iter().filter(|s| s.phase == phase).collect();
            if of_phase.is_empty() {
                continue;
            }
            let mut m = self.fit_phase(&of_phase, &mut |a, e| observer(phase, a, e))?;
            if self.0.preset == Preset::Calibrated {
                let groups = crate::evaluate::TableGroups::from_markers(markers);
                m.calibration = Some(crate::conformal::calibrate(
                    self,
                    &m,
                    &of_phase,
                    &normalizer,
                    markers,
                    &groups,
                )?);
            }
            phases.insert(phase, m);
        }
        if phases.is_empty() {
            return Err(StudyError::NoLabelledFrames {
                what: "the frames".to_owned(),
            });
        }
        Ok(GazeModel {
            params: self.0,
            phases,
            pose_scale,
        })
    }
}

/// A fitted gaze model: the options it was fitted with and a θ/φ GP pair per phase.
#[derive(Debug, Clone, PartialEq)]
pub struct GazeModel {
    params: GazeModelParams,
    phases: BTreeMap<Phase, PhaseModel>,
    /// The training drivers' pooled within-driver σ per phase (road-anchored only).
    pose_scale: BTreeMap<Phase, [f64; 6]>,
}

impl GazeModel {
    /// The options it was fitted with.
    pub fn params(&self) -> &GazeModelParams {
        &self.params
    }

    /// The GP pair of a phase.
    pub fn phase(&self, phase: Phase) -> Option<&PhaseModel> {
        self.phases.get(&phase)
    }

    /// The phases it has models for.
    pub fn phases(&self) -> impl Iterator<Item = (Phase, &PhaseModel)> {
        self.phases.iter().map(|(p, m)| (*p, m))
    }

    /// Builds a model from fitted phase models.
    pub fn from_phases(params: GazeModelParams, phases: BTreeMap<Phase, PhaseModel>) -> Self {
        Self {
            params,
            phases,
            pose_scale: BTreeMap::new(),
        }
    }

    /// The same model with the pooled scale of road-anchored normalization (per phase).
    pub fn with_pose_scale(mut self, pose_scale: BTreeMap<Phase, [f64; 6]>) -> Self {
        self.pose_scale = pose_scale;
        self
    }

    /// The normalization's method ([`GazeModelParams::pose_normalization`]).
    pub fn pose_normalization(&self) -> PoseNormalization {
        self.params.pose_normalization
    }

    /// The pooled scale per phase (road-anchored; empty otherwise).
    pub fn pose_scale(&self) -> &BTreeMap<Phase, [f64; 6]> {
        &self.pose_scale
    }
}

impl PhaseModel {
    /// Predicts a batch of normalized inputs with the correlation of (θ, φ) of each (0 with
    /// independent angles; the coregionalized GP's otherwise).
    pub fn predict_joint(
        &self,
        inputs: &[[f64; 6]],
    ) -> Result<Vec<(GazeDistribution, f64)>, StudyError> {
        match &self.icm {
            Some(icm) => icm.predict(inputs),
            None => Ok(self
                .predict(inputs)?
                .into_iter()
                .map(|d| (d, 0.0))
                .collect()),
        }
    }

    /// Predicts a batch of normalized inputs (batched, parallel): each angle's marginal (with
    /// coregionalized angles, without their correlation: see [`PhaseModel::predict_joint`]).
    pub fn predict(&self, inputs: &[[f64; 6]]) -> Result<Vec<GazeDistribution>, StudyError> {
        if let Some(icm) = &self.icm {
            return Ok(icm.predict(inputs)?.into_iter().map(|p| p.0).collect());
        }
        let flat: Vec<f64> = inputs.iter().flatten().copied().collect();
        let x = MatRef::from_row_major_slice(&flat, inputs.len(), 6);
        let err = |source| StudyError::Gp {
            context: format!("predicting {} frames", inputs.len()),
            source,
        };
        let t = self.theta.predict(x).map_err(err)?;
        let p = self.phi.predict(x).map_err(err)?;
        Ok((0..inputs.len())
            .map(|i| GazeDistribution {
                theta: t.mean[i],
                phi: p.mean[i],
                sd_theta: t.var[i].sqrt(),
                sd_phi: p.var[i].sqrt(),
            })
            .collect())
    }

    /// Predicts one normalized input with low latency, with the correlation of (θ, φ).
    pub fn predict_one_joint(
        &self,
        input: &[f64; 6],
    ) -> Result<(GazeDistribution, f64), StudyError> {
        match &self.icm {
            Some(icm) => Ok(icm.predict(std::slice::from_ref(input))?[0]),
            None => Ok((self.predict_one(input)?, 0.0)),
        }
    }

    /// Predicts one normalized input with low latency (each angle's marginal).
    pub fn predict_one(&self, input: &[f64; 6]) -> Result<GazeDistribution, StudyError> {
        if self.icm.is_some() {
            return Ok(self.predict_one_joint(input)?.0);
        }
        let err = |source| StudyError::Gp {
            context: "predicting a frame".to_owned(),
            source,
        };
        let t = self.theta.predict_point(input).map_err(err)?;
        let p = self.phi.predict_point(input).map_err(err)?;
        Ok(GazeDistribution {
            theta: t.mean,
            phi: p.mean,
            sd_theta: t.var.sqrt(),
            sd_phi: p.var.sqrt(),
        })
    }
}

/// The space the model's angles live in, for one driver and phase, and its map to the
/// driver-camera frame (see [`crate::normalize::MarkerMapping`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetFrame {
    /// The driver-camera frame itself.
    Camera,
    /// Directions in the driver's mean head frame: `d_camera = R d_model`.
    Rotated(Rotation3<f64>),
    /// Eq. 1 on the markers: `d_model ∝ S⁻¹ d_camera`, `S = diag(σx, σy, σz)`.
    Scaled(Vector3<f64>),
}

impl TargetFrame {
    /// The frame of a driver and phase with statistics `stats` under `mapping`.
    pub fn new(mapping: MarkerMapping, stats: &PoseStats) -> Self {
        match mapping {
            MarkerMapping::None => TargetFrame::Camera,
            MarkerMapping::MeanHeadFrame => TargetFrame::Rotated(stats.mean_angles().to_rotation()),
            MarkerMapping::Eq1 => {
                TargetFrame::Scaled(Vector3::new(stats.sd[0], stats.sd[1], stats.sd[2]))
            }
        }
    }

    /// The direction of model-space angles, in the driver-camera frame.
    pub fn to_camera(&self, g: &GazeAngles) -> GazeAngles {
        let d = g.to_direction().into_inner();
        let c = match self {
            TargetFrame::Camera => return *g,
            TargetFrame::Rotated(r) => r * d,
            TargetFrame::Scaled(s) => d.component_mul(s),
        };
        GazeAngles::from_direction(&c).expect("a mapped unit direction is non-zero and finite")
    }

    /// The area factor of the map at model-space angles (1 for rotations; `det S / |S u|³` for
    /// the scaling).
    pub fn area_factor(&self, theta: f64, phi: f64) -> f64 {
        match self {
            TargetFrame::Camera | TargetFrame::Rotated(_) => 1.0,
            TargetFrame::Scaled(s) => {
                let u = GazeAngles::new(theta, phi).to_direction().into_inner();
                let su = u.component_mul(s).norm();
                s.x * s.y * s.z / (su * su * su)
            }
        }
    }

    /// Whether the map preserves areas.
    pub fn preserves_area(&self) -> bool {
        !matches!(self, TargetFrame::Scaled(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_scaled_frame_area_factor_integrates_to_the_sphere() {
        // The map u ↦ Su/|Su| is a bijection of the sphere: its area factor integrates to 4π.
        let f = TargetFrame::Scaled(Vector3::new(0.02, 0.05, 0.1));
        let n = 400;
        let mut total = 0.0;
        for i in 0..n {
            let phi = -PI / 2.0 + PI * (i as f64 + 0.5) / n as f64;
            for j in 0..2 * n {
                let theta = -PI + PI * (j as f64 + 0.5) / n as f64;
                total += f.area_factor(theta, phi) * phi.cos();
            }
        }
        total *= (PI / n as f64) * (PI / n as f64);
        assert!((total - 4.0 * PI).abs() < 2e-3 * 4.0 * PI, "{total}");
        // The mapped direction of a model direction points where S sends it.
        let g = GazeAngles::new(0.3, 0.1);
        let c = f.to_camera(&g);
        let expect = g
            .to_direction()
            .into_inner()
            .component_mul(&Vector3::new(0.02, 0.05, 0.1));
        assert!(c.to_direction().into_inner().angle(&expect) < 1e-12);
    }

    #[test]
    fn options_are_checked() {
        assert!(matches!(
            GazeModelParams::new(Preset::Full).inducing(2).check(),
            Err(StudyError::InvalidModelOption { .. })
        ));
        assert!(GazeModelParams::new(Preset::Paper).check().is_ok());
    }
}
