//! What an evaluation returns: per split, fold, marker and phase ([`Evaluation`] down to
//! [`Counts`]); the files written from it are in [`crate::report`].

use std::collections::BTreeMap;

use gazemap_formats::Phase;
use serde::Serialize;

use super::{Group, TableGroups, TrainSample};
use crate::region::RegionKind;

/// Training or test frames of a fold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// The training drivers' frames.
    Train,
    /// The held-out driver's frames.
    Test,
}

impl Split {
    /// Both, in Table I's order.
    pub const ALL: [Split; 2] = [Split::Train, Split::Test];

    /// The key in table1.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// Counts of frames inside the regions of the three levels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Frames.
    pub n: usize,
    /// Frames inside the 50, 75, 95% regions.
    pub inside: [usize; 3],
}

impl Counts {
    pub(super) fn add(&mut self, inside: [bool; 3]) {
        self.n += 1;
        for (c, i) in self.inside.iter_mut().zip(inside) {
            *c += usize::from(i);
        }
    }

    /// The coverages, or `None` with no frames.
    pub fn coverage(&self) -> Option<[f64; 3]> {
        (self.n > 0).then(|| self.inside.map(|k| k as f64 / self.n as f64))
    }
}

/// The measures of one split of one fold.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SplitResult {
    /// Counts per group, in [`Group::ALL`] order.
    pub groups: [Counts; 4],
    /// Mean negative log predictive density, nats.
    pub nlpd: f64,
    /// Mean angular error of the predicted mean, degrees.
    pub angular_error_deg: f64,
}

/// Fitted hyperparameters of one GP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GpSummary {
    /// σf, radians.
    pub sigma_f: f64,
    /// ℓ (normalized input units).
    pub length_scale: f64,
    /// σn, radians: the noise standard deviation of a homoscedastic GP; with input-dependent
    /// noise (`noise` ≠ `constant`) the noise at the centre of the training inputs (where the
    /// noise basis is 0), not a noise level of every input.
    pub sigma_n: f64,
    /// The noise basis: `constant` (one level σn), `linear` or `quadratic` (input-dependent).
    pub noise: &'static str,
    /// What `sigma_n` is, in words (`report.json` readers need not know the basis).
    pub sigma_n_is: &'static str,
    /// Linear basis coefficients β̂ (intercept first).
    pub beta: Vec<f64>,
    /// Whether the hyperparameter search converged.
    pub converged: bool,
    /// Iterations of the search.
    pub iterations: usize,
}

/// One fold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FoldResult {
    /// Phase.
    pub phase: Phase,
    /// The held-out driver.
    pub test_driver: String,
    /// The drivers whose frames trained the GPs (as the fitted model records them).
    pub train_drivers: Vec<String>,
    /// Training frames (every one is given to the fit).
    pub n_train: usize,
    /// Training frames measured for the train split (the sample; `n_train` with all).
    pub n_train_evaluated: usize,
    /// Binomial standard error of the train coverage from the sample, `[group][level]`
    /// (see [`super::sample_standard_error`]; 0 when every training frame is measured).
    pub train_sample_se: [[f64; 3]; 4],
    /// Test frames.
    pub n_test: usize,
    /// θ GP.
    pub theta: GpSummary,
    /// φ GP.
    pub phi: GpSummary,
    /// Training split.
    pub train: SplitResult,
    /// Test split.
    pub test: SplitResult,
    /// The drivers whose held-out scores calibrated the model (`calibrated` only; never the
    /// test driver).
    pub calibration_drivers: Vec<String>,
    /// The fold's calibration (`calibrated` only).
    #[serde(skip)]
    pub calibration: Option<crate::conformal::Calibration>,
    /// Test frames inside the ellipse of each [`super::RELIABILITY_LEVELS`] level, per group
    /// (`[group][level]`; the frames per group are `test.groups[g].n`).
    #[serde(skip)]
    pub reliability: [[usize; 19]; 4],
    /// Mean solid angle of the test frames' 95% regions, steradians.
    pub solid_angle_95_sr: f64,
    /// The same as a share of the sphere.
    pub solid_angle_95_share: f64,
    /// Mean solid angle of the test frames' regions at 50, 75 and 95%, shares of the sphere
    /// (jackknife+ / CV+: on at most [`super::PLUS_SOLID_ANGLE_FRAMES`] frames).
    pub solid_angle_share: [f64; 3],
    /// The same per group of the frames' true markers, `[group][level]` (NaN: no frame).
    pub solid_angle_share_by_group: [[f64; 3]; 4],
    /// Jackknife+ / CV+ only: the training drivers of each fold model (never the test
    /// driver).
    pub plus_fold_drivers: Vec<Vec<String>>,
    /// Marker id → (train, test) counts and the test angular-error sum (degrees).
    #[serde(skip)]
    pub per_marker: BTreeMap<u32, MarkerCounts>,
}

/// Per-marker counts of one fold (or pooled).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MarkerCounts {
    /// Training frames.
    pub train: Counts,
    /// Test frames.
    pub test: Counts,
    /// Sum of the test frames' angular errors, degrees.
    pub test_error_sum_deg: f64,
}

/// Normalized distances (Eq. 3) of one fold, for Fig. 5.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureData {
    /// Phase.
    pub phase: Phase,
    /// The held-out driver.
    pub test_driver: String,
    /// (dθ, dφ) of every training frame.
    pub train: Vec<[f64; 2]>,
    /// (dθ, dφ) of every test frame.
    pub test: Vec<[f64; 2]>,
}

/// A per-marker row (pooled over folds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerRow {
    /// Marker id.
    pub marker: u32,
    /// Its group in Table I (`None`: only in all markers).
    pub group: Option<Group>,
    /// Marker name.
    pub name: String,
    /// Test frames.
    pub n_test: usize,
    /// Test coverage at 50, 75, 95%.
    pub test_coverage: [f64; 3],
    /// Training coverage at 50, 75, 95%.
    pub train_coverage: [f64; 3],
    /// Mean test angular error of μ, degrees.
    pub test_angular_error_deg: f64,
}

/// The evaluation of one phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseEvaluation {
    /// Phase.
    pub phase: Phase,
    /// Folds, in sorted order of the held-out driver.
    pub folds: Vec<FoldResult>,
    /// Table I: mean over folds of the coverage, `[group][split][level]`.
    pub table: [[[f64; 3]; 2]; 4],
    /// Standard error of Table I's train entries from the train sample, `[group][level]`:
    /// `√(Σ SE_k²) / K` over the K folds (the folds' samples are independent); 0 with every
    /// training frame.
    pub train_sample_se: [[f64; 3]; 4],
    /// Training frames measured, summed over folds, and training frames in all, summed over
    /// folds.
    pub train_frames_evaluated: [usize; 2],
    /// Mean over folds of the NLPD, (train, test).
    pub nlpd: [f64; 2],
    /// Mean over folds of the angular error, degrees, (train, test).
    pub angular_error_deg: [f64; 2],
    /// Mean over folds of the mean solid angle (test) at 50, 75 and 95%, shares of the sphere.
    pub solid_angle_share: [f64; 3],
    /// The same per group of the frames' true markers, `[group][level]`.
    pub solid_angle_share_by_group: [[f64; 3]; 4],
    /// Mean over folds of the mean 95% solid angle (test), share of the sphere.
    pub solid_angle_95_share: f64,
    /// Reliability diagram: mean over folds of the test coverage of the ellipse at each
    /// [`super::RELIABILITY_LEVELS`] level, `[group][level]` (as Table I).
    pub reliability: [[f64; 19]; 4],
    /// Per marker, pooled over folds.
    pub markers: Vec<MarkerRow>,
    /// One fold's normalized distances.
    pub figure: FigureData,
}

/// A whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The model options.
    pub model: crate::model::GazeModelParams,
    /// The normalization's location and scale (issue 16; not among the serialized options).
    pub pose_normalization: crate::PoseNormalization,
    /// The region definition.
    pub region: RegionKind,
    /// The training frames that measured the train split.
    pub train_sample: TrainSample,
    /// Each marker's group in Table I, as resolved from the markers file.
    pub table_groups: TableGroups,
    /// Per phase.
    pub phases: Vec<PhaseEvaluation>,
}
