//! Conformal calibration of a fitted gaze model, per predicted zone (Mondrian), with the
//! correlation of θ and φ: the `calibrated` preset.
//!
//! A fitted phase model predicts, per frame, independent Gaussians for θ and φ. The calibration
//! adds, from the **training drivers only**:
//!
//! 1. **Held-out scores, by driver.** For each training driver d, the θ/φ GPs are refitted on
//!    the other training drivers at the fitted model's hyperparameters (no search; an even
//!    thinning to [`CalibrationOptions::inner_frames`] frames), and d's frames (a seeded
//!    sample of at most [`CalibrationOptions::scores_per_driver`]) are predicted: standardized
//!    residuals `d = (Δθ/σθ, Δφ/σφ)`. Drivers, not frames, are the exchangeable units, so the
//!    residuals of a driver come from a model that never saw that driver (the driver-level
//!    jackknife; with [`CalibrationOptions::driver_folds`] > 0, driver-level K-fold CV).
//! 2. **Zones known at prediction time** ([`ZoneRule`]): the marker nearest to the *predicted*
//!    mean direction (computed from the frame's own head position and normalization), or its
//!    Table I group — never the true marker or its group, which a deployed system does not
//!    know.
//! 3. **Shape per zone** ([`CalibrationOptions::correlation`]): the driver-weighted second
//!    moment `C = E[d dᵀ]` of the zone's standardized residuals, so the predictive covariance is
//!    `Σ(x) = D(x) C D(x)`, `D = diag(σθ(x), σφ(x))` — correlated angles, rotated ellipses.
//! 4. **Conformal quantiles per zone** ([`CalibrationOptions::conformal`]): scores
//!    `s = dᵀ C⁻¹ d` (the squared Mahalanobis distance under the calibrated shape); the region
//!    of level p is `{ΔᵀΣ⁻¹Δ ≤ q_p}` with `q_p` the driver-weighted quantile of the zone's scores
//!    at level `⌈p (N + 1)⌉ / N` (N scores; each driver weighs the same, spread over its
//!    frames). Without `conformal`, `q_p` is the χ²₂ quantile `−2 ln(1 − p)`.
//!
//! A zone with fewer than [`MIN_ZONE_DRIVERS`] drivers or [`MIN_ZONE_FRAMES`] scores uses the
//! pooled calibration of all zones.
//!
//! 5. **Jackknife+ / CV+ at the driver level** ([`CalibrationOptions::method`],
//!    [`ConformalMethod`]): instead of predicting a frame with the model of all training
//!    drivers and comparing its score with the quantile (the default,
//!    [`ConformalMethod::Jackknife`]: a split-style use of the held-out residuals), every
//!    fold model predicts the frame and a direction y is in the level-p region when
//!    `Σ_d F_d(y) < p (K + 1)`, `F_d(y)` the share of driver d's held-out scores (in the
//!    frame's zone, under the zone's shape) below y's score under the model that left d out
//!    ([`PlusCalibration`], [`PlusRegion`]). Not an ellipse: coverage is membership of the
//!    truth, the solid angle is measured on a grid. [`calibrate_plus`] returns the fold
//!    models; a model file does not carry them (training refuses the plus methods).
//! 6. **Zones by head pose** ([`ZoneRule::HeadBins`]): bins of the normalized head yaw ×
//!    pitch, known at prediction time without the model.
//!
//! # What is guaranteed, and what is not
//!
//! - **Holds (finite sample):** if the calibration scores and the new frame's score are
//!   exchangeable — i.i.d. frames, or one frame per exchangeable driver with the jackknife's
//!   models — the region of level p holds the truth with probability ≥ p (and < p + 1/(N + 1)
//!   for continuous scores), per zone (Mondrian: conditional on the zone). The tests check
//!   this on exchangeable synthetic data over many seeds.
//! - **Does not hold exactly:** frames of one driver are dependent, and the pooled quantile
//!   uses many per driver: the coverage for a *new driver* is then p up to the between-driver
//!   spread (an error shrinking like 1/√K for K drivers), not ≥ p in finite samples. An exact
//!   driver-level guarantee (one score per driver) needs ⌈p (K + 1)⌉ ≤ K: with the study's 15
//!   training drivers it exists only up to p = 15/16 = 93.75%, so not at 95%. Also the test
//!   frames are predicted with the model of all training drivers, not with the held-out models
//!   (the jackknife, not jackknife+), and the hyperparameters and the per-zone shape `C` were
//!   estimated on data that include the calibration drivers: both make the scores nearly, not
//!   exactly, exchangeable. And the guarantee is per *predicted* zone: conditional on the true
//!   marker group (Table I's columns) nothing is guaranteed, since frames of one true group fall
//!   in several predicted zones.
//! - **Jackknife+ / CV+ (driver level):** with i.i.d. drivers, a symmetric fit and **one
//!   score per driver**, the region of level p covers a new driver's frame with probability
//!   ≥ 1 − 2(1 − p) (Barber et al. 2021, Theorem 1, the driver as the unit; CV+ the same bound
//!   up to a term of order K/n the paper gives). With many frames per driver, F_d averages the
//!   driver's frames (the de-randomized version of picking one frame of each driver at
//!   random); averaging costs at most another factor 2 on the miscoverage in the worst case
//!   (averaged conformal p-values: Vovk & Wang 2020), so the bound that is proved for it is
//!   1 − 4(1 − p); in practice (a test on exchangeable synthetic drivers) it covers ≈ p. The
//!   bound needs `p (K + 1) ≤ K`: with 15 training drivers, p ≤ 15/16, so the 95% region is
//!   the whole sphere. The zone is taken from the model of all training drivers, and the
//!   hyperparameters and shapes from all training drivers: as above, nearly, not exactly,
//!   symmetric. [`ConformalMethod::CvPlusFrames`] replaces `K + 1` by the frames' count
//!   `K (N + 1) / N`: finite regions at 95%, no driver-level guarantee.

use std::collections::{BTreeMap, BTreeSet};

use gazemap_formats::MarkerSet;
use gazemap_geometry::GazeAngles;
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod plus;

pub use plus::{PLUS_GRID, PlusCalibration, PlusRegion};

use crate::StudyError;
use crate::evaluate::{Group, TableGroups};
use crate::model::{PhaseModel, ValidGazeModelParams};
use crate::normalize::{MarkerMapping, Normalizer, PoseStats, Sample};
use crate::region::{ConfidenceRegion, GazeDistribution, chi2_2dof_radius, normalized_distance};

/// A zone with fewer calibration drivers than this uses the pooled calibration.
pub const MIN_ZONE_DRIVERS: usize = 3;
/// A zone with fewer calibration scores than this uses the pooled calibration.
pub const MIN_ZONE_FRAMES: usize = 100;
/// Levels of the stored quantile table: `QUANTILE_STEPS − 1` levels `i / QUANTILE_STEPS`.
pub const QUANTILE_STEPS: usize = 1000;

/// How a frame's zone is decided from what is known when predicting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZoneRule {
    /// The Table I group of the marker nearest (in angle) to the predicted mean direction.
    PredictedGroup,
    /// The marker nearest (in angle) to the predicted mean direction.
    PredictedMarker,
    /// One zone for every frame (no Mondrian split).
    Pooled,
    /// A bin of the frame's normalized head yaw × pitch ([`YAW_EDGES`] × [`PITCH_EDGES`]):
    /// known at prediction time without the model's prediction.
    HeadBins,
}

/// Edges of the [`ZoneRule::HeadBins`] bins of the normalized head yaw (input column 4): five
/// bins, the central one around the driver's usual yaw.
pub const YAW_EDGES: [f64; 4] = [-1.5, -0.5, 0.5, 1.5];
/// Edges of the [`ZoneRule::HeadBins`] bins of the normalized head pitch (input column 3):
/// three bins.
pub const PITCH_EDGES: [f64; 2] = [-0.5, 0.5];

/// The [`ZoneRule::HeadBins`] zone of a normalized input: `yaw bin · 3 + pitch bin`.
pub fn head_bin(input: &[f64; 6]) -> Zone {
    let bin = |x: f64, edges: &[f64]| edges.iter().filter(|&&e| x >= e).count() as u32;
    Zone::HeadBin(
        bin(input[4], &YAW_EDGES) * (PITCH_EDGES.len() as u32 + 1) + bin(input[3], &PITCH_EDGES),
    )
}

/// How the held-out scores become regions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ConformalMethod {
    /// The test frame is predicted by the model of all training drivers and its score
    /// compared with the quantile of the held-out scores (the split-style use of jackknife /
    /// CV residuals): an ellipse per frame, no finite-sample guarantee for a new driver.
    #[default]
    Jackknife,
    /// Driver-level jackknife+: leave one training driver out (whatever
    /// [`CalibrationOptions::driver_folds`] says); the region is
    /// `{y : Σ_d F_d(s_{−d}(x, y)) < p (K + 1)}` ([`PlusRegion`]).
    JackknifePlus,
    /// Driver-level CV+: as [`ConformalMethod::JackknifePlus`] with the models of
    /// [`CalibrationOptions::driver_folds`] folds of drivers.
    CvPlus,
    /// CV+ regions with the frames as the units of the finite-sample correction:
    /// `Σ_d F_d(y) < p K (N + 1) / N`, N the drivers' scores in the zone. Not a driver-level
    /// guarantee (the frames of a driver are dependent); it shows what the fold models'
    /// predictions buy without the driver-level "+1", which with 15 drivers makes every
    /// region above p = 15/16 the whole sphere.
    CvPlusFrames,
}

impl ConformalMethod {
    /// The name on the command line (`--conformal-method`) and in messages.
    pub fn as_str(self) -> &'static str {
        match self {
            ConformalMethod::Jackknife => "jackknife",
            ConformalMethod::JackknifePlus => "jackknife-plus",
            ConformalMethod::CvPlus => "cv-plus",
            ConformalMethod::CvPlusFrames => "cv-plus-frames",
        }
    }

    /// Whether the region is the jackknife+ / CV+ one (the fold models predict every frame).
    pub fn is_plus(self) -> bool {
        self != ConformalMethod::Jackknife
    }
}

/// Options of the calibration (part of [`crate::GazeModelParams`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationOptions {
    /// The zones (Mondrian groups).
    pub zones: ZoneRule,
    /// Per-zone 2×2 shape of the standardized residuals (rotated ellipses); `false`: the
    /// identity (axis-aligned ellipses).
    pub correlation: bool,
    /// Conformal quantiles of the scores; `false`: the χ²₂ quantiles of the Gaussian.
    pub conformal: bool,
    /// At most this many frames in each inner fit (an even thinning).
    pub inner_frames: usize,
    /// At most this many scores of each held-out training driver (a seeded sample).
    pub scores_per_driver: usize,
    /// 0: leave one driver out; K ≥ 2: K folds of drivers (sorted ids dealt round-robin).
    pub driver_folds: usize,
    /// How the scores become regions (split-style, jackknife+ or CV+).
    pub method: ConformalMethod,
}

impl Default for CalibrationOptions {
    /// Mondrian by predicted marker, correlated, conformal; 6000 inner frames, 1500 scores
    /// per driver, 5 folds of drivers (chosen by evaluation: `docs/model.md`).
    fn default() -> Self {
        Self {
            zones: ZoneRule::PredictedMarker,
            correlation: true,
            conformal: true,
            inner_frames: 6000,
            scores_per_driver: 1500,
            driver_folds: 5,
            method: ConformalMethod::Jackknife,
        }
    }
}

impl CalibrationOptions {
    /// Checks the ranges.
    pub fn check(&self) -> Result<(), StudyError> {
        let bad = |key: &str, value: usize, reason: &str| StudyError::InvalidModelOption {
            key: format!("calibration.{key}"),
            value: value.to_string(),
            reason: reason.to_owned(),
        };
        if self.inner_frames < 100 {
            return Err(bad(
                "inner_frames",
                self.inner_frames,
                "must be at least 100",
            ));
        }
        if self.scores_per_driver < 10 {
            return Err(bad(
                "scores_per_driver",
                self.scores_per_driver,
                "must be at least 10",
            ));
        }
        if self.driver_folds == 1 {
            return Err(bad("driver_folds", 1, "0 (leave one out) or at least 2"));
        }
        if self.method.is_plus() && !self.conformal {
            return Err(StudyError::InvalidModelOption {
                key: "calibration.method".to_owned(),
                value: self.method.as_str().to_owned(),
                reason: "jackknife+ and CV+ are conformal: not with conformal = false".to_owned(),
            });
        }
        Ok(())
    }

    /// The number of driver folds for `drivers` training drivers.
    pub fn folds(&self, drivers: usize) -> usize {
        if self.driver_folds == 0 || self.method == ConformalMethod::JackknifePlus {
            drivers
        } else {
            self.driver_folds.min(drivers)
        }
    }
}

/// A zone of the calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Zone {
    /// Nearest marker in the left-windshield group.
    LeftWindshield,
    /// Nearest marker in the right-windshield group.
    RightWindshield,
    /// Nearest marker outside the windshield.
    OutsideWindshield,
    /// Nearest marker in no group of the table.
    Ungrouped,
    /// Every frame ([`ZoneRule::Pooled`], and the fallback).
    All,
    /// Nearest marker ([`ZoneRule::PredictedMarker`]).
    Marker(u32),
    /// A bin of head yaw × pitch ([`ZoneRule::HeadBins`], [`head_bin`]).
    HeadBin(u32),
}

impl Zone {
    fn of_group(g: Option<Group>) -> Self {
        match g {
            Some(Group::LeftWindshield) => Zone::LeftWindshield,
            Some(Group::RightWindshield) => Zone::RightWindshield,
            Some(Group::OutsideWindshield) => Zone::OutsideWindshield,
            Some(Group::All) | None => Zone::Ungrouped,
        }
    }
}

/// A marker of the car as the zone rule needs it (the calibration is self-contained).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoneMarker {
    /// Marker id.
    pub id: u32,
    /// Position in the driver-camera frame, metres.
    pub position_m: [f64; 3],
    /// Its zone (from its Table I group).
    pub zone: Zone,
}

/// The calibration of one zone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoneCalibration {
    /// The zone.
    pub zone: Zone,
    /// Calibration drivers with scores in the zone.
    pub drivers: usize,
    /// Scores in the zone.
    pub frames: usize,
    /// Shape `C = [c_θθ, c_θφ, c_φφ]` of the standardized residuals (identity without
    /// correlation).
    pub shape: [f64; 3],
    /// Driver-weighted quantiles of the scores at levels `i / QUANTILE_STEPS`,
    /// `i = 1 … QUANTILE_STEPS − 1`, then the largest score.
    pub quantiles: Vec<f64>,
    /// Maximum-likelihood scale `c` of a Gaussian `N(μ, c Σ)` fitted to the scores
    /// (`c = E[s] / 2`): the calibrated density of the NLPD.
    pub density_scale: f64,
}

/// A fitted calibration of one phase model (stored in the model file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Options it was computed with.
    pub options: CalibrationOptions,
    /// The marker mapping of the model's angles (for the marker directions of the zone rule).
    pub mapping: MarkerMapping,
    /// The drivers whose held-out scores calibrate (the training drivers; sorted).
    pub drivers: Vec<String>,
    /// The car's markers.
    pub markers: Vec<ZoneMarker>,
    /// Per zone (only zones with enough data).
    pub zones: Vec<ZoneCalibration>,
    /// All scores together.
    pub pooled: ZoneCalibration,
}

/// A held-out standardized residual with its driver and zone.
#[derive(Debug, Clone, Copy)]
struct Residual {
    driver: usize,
    zone: Zone,
    d: [f64; 2],
}

/// The direction from a frame's head to a marker in the model's angle space, from the
/// frame's normalized input and its driver's statistics (the same map as
/// [`Normalizer::target`]).
pub fn marker_direction(
    mapping: MarkerMapping,
    stats: &PoseStats,
    input: &[f64; 6],
    marker: &Point3<f64>,
) -> Vector3<f64> {
    let normalized = Vector3::new(input[0], input[1], input[2]);
    let head = Point3::new(
        stats.mean[0] + stats.sd[0] * input[0],
        stats.mean[1] + stats.sd[1] * input[1],
        stats.mean[2] + stats.sd[2] * input[2],
    );
    match mapping {
        MarkerMapping::None => marker - head,
        MarkerMapping::Eq1 => stats.normalize_point(marker) - normalized,
        MarkerMapping::MeanHeadFrame => {
            stats.mean_angles().to_rotation().inverse() * (marker - head)
        }
    }
}

/// The weighted quantile of `(score, weight)` pairs sorted by score: the smallest score whose
/// cumulative weight reaches `level` of the total (`level` ≥ 1: the largest score).
pub fn weighted_quantile(sorted: &[(f64, f64)], level: f64) -> f64 {
    let total: f64 = sorted.iter().map(|p| p.1).sum();
    let target = level * total;
    let mut acc = 0.0;
    for &(s, w) in sorted {
        acc += w;
        if acc >= target * (1.0 - 1e-12) {
            return s;
        }
    }
    sorted.last().map_or(f64::INFINITY, |p| p.0)
}

/// The conformal level of `p` with `n` scores, `⌈p (n + 1)⌉ / n` (≥ 1: the largest score).
pub fn conformal_level(p: f64, n: usize) -> f64 {
    ((p * (n as f64 + 1.0)).ceil() / n.max(1) as f64).min(1.0)
}

fn zone_calibration(zone: Zone, residuals: &[&Residual], correlation: bool) -> ZoneCalibration {
    // Each driver weighs the same, spread over its frames in the zone.
    let mut per_driver: BTreeMap<usize, usize> = BTreeMap::new();
    for r in residuals {
        *per_driver.entry(r.driver).or_default() += 1;
    }
    let weight = |r: &Residual| 1.0 / (per_driver.len() as f64 * per_driver[&r.driver] as f64);
    let shape = if correlation {
        let mut c = [0.0; 3];
        for r in residuals {
            let w = weight(r);
            c[0] += w * r.d[0] * r.d[0];
            c[1] += w * r.d[0] * r.d[1];
            c[2] += w * r.d[1] * r.d[1];
        }
        c
    } else {
        [1.0, 0.0, 1.0]
    };
    let mut scores: Vec<(f64, f64)> = residuals
        .iter()
        .map(|r| (mahalanobis2_standardized(&shape, r.d), weight(r)))
        .collect();
    scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    // One pass over the sorted scores for every level (the same rule as `weighted_quantile`).
    let total: f64 = scores.iter().map(|p| p.1).sum();
    let mut quantiles = Vec::with_capacity(QUANTILE_STEPS);
    let (mut k, mut acc) = (0usize, 0.0);
    for i in 1..QUANTILE_STEPS {
        let target = i as f64 / QUANTILE_STEPS as f64 * total * (1.0 - 1e-12);
        while k < scores.len() && acc + scores[k].1 < target {
            acc += scores[k].1;
            k += 1;
        }
        quantiles.push(
            scores
                .get(k)
                .or(scores.last())
                .map_or(f64::INFINITY, |p| p.0),
        );
    }
    quantiles.push(scores.last().map_or(f64::INFINITY, |p| p.0));
    let mean_score: f64 = scores.iter().map(|(s, w)| s * w).sum();
    ZoneCalibration {
        zone,
        drivers: per_driver.len(),
        frames: residuals.len(),
        shape,
        quantiles,
        density_scale: (mean_score / 2.0).max(1e-12),
    }
}

/// `dᵀ C⁻¹ d` for a 2×2 shape `C`.
pub(super) fn mahalanobis2_standardized(c: &[f64; 3], d: [f64; 2]) -> f64 {
    let det = c[0] * c[2] - c[1] * c[1];
    (c[2] * d[0] * d[0] - 2.0 * c[1] * d[0] * d[1] + c[0] * d[1] * d[1]) / det
}

impl ZoneCalibration {
    /// The driver-weighted score quantile at `level` (linear between stored levels).
    pub fn quantile(&self, level: f64) -> f64 {
        let x = level * QUANTILE_STEPS as f64;
        if x <= 1.0 {
            return self.quantiles[0];
        }
        let last = self.quantiles.len() - 1;
        if x >= QUANTILE_STEPS as f64 {
            return self.quantiles[last];
        }
        let i = x.floor() as usize; // level i / STEPS is quantiles[i - 1]
        let t = x - i as f64;
        let lo = self.quantiles[i - 1];
        let hi = self.quantiles[i.min(last)];
        lo + t * (hi - lo)
    }
}

/// The standardized residual `d = (Δθ/σθ, Δφ/σφ)` whitened by the model's own correlation ρ
/// of (θ, φ): `w = L⁻¹ d`, `L = [[1, 0], [ρ, √(1 − ρ²)]]` the Cholesky factor of the model's
/// correlation matrix (`w = d` exactly when ρ = 0: independent angles).
pub fn whiten(d: [f64; 2], rho: f64) -> [f64; 2] {
    [d[0], (d[1] - rho * d[0]) / (1.0 - rho * rho).sqrt()]
}

/// The calibration of a model without one (coregionalized angles without the `calibrated`
/// preset): the identity shape and the χ² radii, so that [`CalibratedGaze`] is the model's own
/// rotated ellipse.
pub static UNCALIBRATED: ZoneCalibration = ZoneCalibration {
    zone: Zone::All,
    drivers: 0,
    frames: 0,
    shape: [1.0, 0.0, 1.0],
    quantiles: Vec::new(),
    density_scale: 1.0,
};

/// A prediction under a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibratedGaze<'a> {
    /// The model's prediction: each angle's marginal.
    pub dist: GazeDistribution,
    /// The model's correlation of (θ, φ) (0 with independent angles): the shape `C` is that
    /// of the residuals whitened by it ([`whiten`]).
    pub rho: f64,
    /// The zone it falls in.
    pub zone: Zone,
    /// The calibration used (its zone's, or the pooled one).
    pub calibration: &'a ZoneCalibration,
    conformal: bool,
}

impl CalibratedGaze<'static> {
    /// The model's own distribution (coregionalized angles, no calibration): the rotated
    /// ellipses of its 2×2 covariance with the χ² radii.
    pub fn uncalibrated(dist: GazeDistribution, rho: f64) -> Self {
        CalibratedGaze {
            dist,
            rho,
            zone: Zone::All,
            calibration: &UNCALIBRATED,
            conformal: false,
        }
    }
}

impl CalibratedGaze<'_> {
    /// The predictive covariance `Σ = D L C Lᵀ D`, `[Σθθ, Σθφ, Σφφ]`, radians² (`D C D` with
    /// independent angles; L of [`whiten`]).
    pub fn covariance(&self) -> [f64; 3] {
        let (a, b) = (self.dist.sd_theta, self.dist.sd_phi);
        let c = &self.calibration.shape;
        // M = L C Lᵀ (exactly C when ρ = 0)
        let (r, s) = (self.rho, (1.0 - self.rho * self.rho).sqrt());
        let m = [
            c[0],
            r * c[0] + s * c[1],
            r * r * c[0] + 2.0 * r * s * c[1] + s * s * c[2],
        ];
        [m[0] * a * a, m[1] * a * b, m[2] * b * b]
    }

    /// The score of a direction: `ΔᵀΣ⁻¹Δ`.
    pub fn score(&self, theta: f64, phi: f64) -> f64 {
        let d = [
            normalized_distance(theta, self.dist.theta, self.dist.sd_theta),
            normalized_distance(phi, self.dist.phi, self.dist.sd_phi),
        ];
        mahalanobis2_standardized(&self.calibration.shape, whiten(d, self.rho))
    }

    /// The score threshold of level `level` (conformal quantile or χ²₂ quantile).
    pub fn threshold(&self, level: f64) -> Result<f64, StudyError> {
        let chi2 = chi2_2dof_radius(level)?.powi(2);
        if !self.conformal {
            return Ok(chi2);
        }
        Ok(self
            .calibration
            .quantile(conformal_level(level, self.calibration.frames)))
    }

    /// The region of a level: the rotated ellipse `ΔᵀΣ⁻¹Δ ≤ q`.
    pub fn region(&self, level: f64) -> Result<ConfidenceRegion, StudyError> {
        let q = self.threshold(level)?;
        Ok(ConfidenceRegion::from_covariance(
            level,
            self.dist.theta,
            self.dist.phi,
            self.covariance(),
            q,
        ))
    }

    /// Negative log density of a direction under the calibrated Gaussian `N(μ, c Σ)` (nats,
    /// per radian²; `c = 1` without conformal calibration).
    pub fn neg_log_density(&self, theta: f64, phi: f64) -> f64 {
        let c = if self.conformal {
            self.calibration.density_scale
        } else {
            1.0
        };
        let s = self.covariance();
        let det = c * c * (s[0] * s[2] - s[1] * s[1]);
        0.5 * self.score(theta, phi) / c + (2.0 * std::f64::consts::PI).ln() + 0.5 * det.ln()
    }
}

impl Calibration {
    /// The zone of a prediction for a frame with normalized `input` of a driver and phase
    /// with statistics `stats`.
    pub fn zone_of(&self, stats: &PoseStats, input: &[f64; 6], dist: &GazeDistribution) -> Zone {
        if self.options.zones == ZoneRule::HeadBins {
            return head_bin(input);
        }
        if self.options.zones == ZoneRule::Pooled || self.markers.is_empty() {
            return Zone::All;
        }
        let u = GazeAngles::new(dist.theta, dist.phi)
            .to_direction()
            .into_inner();
        let mut best = (f64::NEG_INFINITY, Zone::Ungrouped);
        for m in &self.markers {
            let d = marker_direction(self.mapping, stats, input, &Point3::from(m.position_m));
            let n = d.norm();
            if n > 0.0 && n.is_finite() {
                let c = u.dot(&d) / n;
                if c > best.0 {
                    let zone = match self.options.zones {
                        ZoneRule::PredictedMarker => Zone::Marker(m.id),
                        _ => m.zone,
                    };
                    best = (c, zone);
                }
            }
        }
        best.1
    }

    /// The calibration of a zone (the pooled one when the zone had too little data).
    pub fn zone(&self, zone: Zone) -> &ZoneCalibration {
        self.zones
            .iter()
            .find(|z| z.zone == zone)
            .unwrap_or(&self.pooled)
    }

    /// Applies the calibration to a prediction of independent angles.
    pub fn apply(
        &self,
        stats: &PoseStats,
        input: &[f64; 6],
        dist: GazeDistribution,
    ) -> CalibratedGaze<'_> {
        self.apply_joint(stats, input, dist, 0.0)
    }

    /// Applies the calibration to a prediction with the model's correlation `rho` of (θ, φ)
    /// ([`crate::model::PhaseModel::predict_joint`]).
    pub fn apply_joint(
        &self,
        stats: &PoseStats,
        input: &[f64; 6],
        dist: GazeDistribution,
        rho: f64,
    ) -> CalibratedGaze<'_> {
        let zone = self.zone_of(stats, input, &dist);
        CalibratedGaze {
            dist,
            rho,
            zone,
            calibration: self.zone(zone),
            conformal: self.options.conformal,
        }
    }
}

/// Separates the calibration's sampling stream from the others.
const CALIBRATION_SALT: u64 = 0x6361_6c69_6272_6174;

/// Calibrates a phase model fitted on `train` (one phase) from the training drivers alone:
/// see the module documentation. `normalizer` must hold the statistics of every driver of
/// `train`; `groups` gives each marker's zone.
pub fn calibrate(
    params: &ValidGazeModelParams,
    model: &PhaseModel,
    train: &[&Sample],
    normalizer: &Normalizer,
    markers: &MarkerSet,
    groups: &TableGroups,
) -> Result<Calibration, StudyError> {
    Ok(calibrate_with_folds(params, model, train, normalizer, markers, groups, false)?.0)
}

/// As [`calibrate`], and with a jackknife+ / CV+ method ([`ConformalMethod::is_plus`]) also
/// the fold models and the per-driver scores of the jackknife+ regions ([`PlusCalibration`];
/// `None` for [`ConformalMethod::Jackknife`]). The fold models are not stored in a model
/// file: the plus regions are evaluated by `evaluate` (and `demo`), not by `predict`.
pub fn calibrate_plus(
    params: &ValidGazeModelParams,
    model: &PhaseModel,
    train: &[&Sample],
    normalizer: &Normalizer,
    markers: &MarkerSet,
    groups: &TableGroups,
) -> Result<(Calibration, Option<PlusCalibration>), StudyError> {
    let keep = params.params().calibration.method.is_plus();
    calibrate_with_folds(params, model, train, normalizer, markers, groups, keep)
}

fn calibrate_with_folds(
    params: &ValidGazeModelParams,
    model: &PhaseModel,
    train: &[&Sample],
    normalizer: &Normalizer,
    markers: &MarkerSet,
    groups: &TableGroups,
    keep_folds: bool,
) -> Result<(Calibration, Option<PlusCalibration>), StudyError> {
    let options = params.params().calibration;
    options.check()?;
    let mapping = params.params().normalization.markers;
    let drivers: Vec<String> = train
        .iter()
        .map(|s| s.driver.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let Some(first) = train.first() else {
        return Err(StudyError::NoLabelledFrames {
            what: "the calibration".to_owned(),
        });
    };
    let phase = first.phase;
    if drivers.len() < 2 {
        return Err(StudyError::TooFewDrivers {
            phase,
            count: drivers.len(),
            drivers: drivers.join(", "),
        });
    }
    let zone_markers: Vec<ZoneMarker> = markers
        .iter()
        .map(|m| ZoneMarker {
            id: m.id,
            position_m: m.position_m.coords.into(),
            zone: Zone::of_group(groups.group(m.id)),
        })
        .collect();
    let mut calibration = Calibration {
        options,
        mapping,
        drivers: drivers.clone(),
        markers: zone_markers,
        zones: Vec::new(),
        pooled: ZoneCalibration {
            zone: Zone::All,
            drivers: 0,
            frames: 0,
            shape: [1.0, 0.0, 1.0],
            quantiles: vec![0.0],
            density_scale: 1.0,
        },
    };
    // Driver folds: each driver alone, or K groups dealt round-robin from the sorted ids.
    let k = options.folds(drivers.len());
    let fold_of = |d: usize| d % k;
    let index: BTreeMap<&str, usize> = drivers
        .iter()
        .enumerate()
        .map(|(i, d)| (d.as_str(), i))
        .collect();
    let seed = params.params().seed;
    type FoldOut = (Vec<Residual>, Option<PhaseModel>);
    let per_fold: Vec<FoldOut> = (0..k)
        .into_par_iter()
        .map(|fold| -> Result<FoldOut, StudyError> {
            let (inner, held): (Vec<&Sample>, Vec<&Sample>) = train
                .iter()
                .partition(|s| fold_of(index[s.driver.as_str()]) != fold);
            let (theta, phi) = params.refit_fixed(model, &inner, options.inner_frames)?;
            let mut inner_drivers: Vec<String> = inner.iter().map(|s| s.driver.clone()).collect();
            inner_drivers.sort();
            inner_drivers.dedup();
            let icm = match &model.icm {
                Some(i) => Some(i.refit(&inner, params.params().icm_frames)?),
                None => None,
            };
            let inner_model = PhaseModel {
                theta,
                phi,
                search: model.search.clone(),
                drivers: inner_drivers,
                frames: inner.len(),
                calibration: None,
                icm,
            };
            let mut out = Vec::new();
            let mut by_driver: BTreeMap<usize, Vec<&Sample>> = BTreeMap::new();
            for s in held {
                by_driver
                    .entry(index[s.driver.as_str()])
                    .or_default()
                    .push(s);
            }
            for (d, frames) in by_driver {
                let chosen: Vec<&Sample> = if frames.len() > options.scores_per_driver {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ CALIBRATION_SALT);
                    rng.set_stream(d as u64);
                    let mut idx =
                        rand::seq::index::sample(&mut rng, frames.len(), options.scores_per_driver)
                            .into_vec();
                    idx.sort_unstable();
                    idx.into_iter().map(|i| frames[i]).collect()
                } else {
                    frames
                };
                let inputs: Vec<[f64; 6]> = chosen.iter().map(|s| s.input).collect();
                let predictions = inner_model.predict_joint(&inputs)?;
                let stats = normalizer.stats(&drivers[d], phase)?;
                for (s, (p, rho)) in chosen.iter().zip(predictions) {
                    out.push(Residual {
                        driver: d,
                        zone: calibration.zone_of(stats, &s.input, &p),
                        d: whiten(
                            [
                                normalized_distance(s.target.theta, p.theta, p.sd_theta),
                                normalized_distance(s.target.phi, p.phi, p.sd_phi),
                            ],
                            rho,
                        ),
                    });
                }
            }
            Ok((out, keep_folds.then_some(inner_model)))
        })
        .collect::<Result<_, _>>()?;
    let mut fold_models = Vec::new();
    let mut residuals: Vec<Residual> = Vec::new();
    for (r, m) in per_fold {
        residuals.extend(r);
        fold_models.extend(m);
    }
    let all: Vec<&Residual> = residuals.iter().collect();
    calibration.pooled = zone_calibration(Zone::All, &all, options.correlation);
    let zones: Vec<Zone> = match options.zones {
        ZoneRule::Pooled => Vec::new(),
        ZoneRule::PredictedGroup => vec![
            Zone::LeftWindshield,
            Zone::RightWindshield,
            Zone::OutsideWindshield,
            Zone::Ungrouped,
        ],
        ZoneRule::PredictedMarker => markers.iter().map(|m| Zone::Marker(m.id)).collect(),
        ZoneRule::HeadBins => (0..((YAW_EDGES.len() + 1) * (PITCH_EDGES.len() + 1)) as u32)
            .map(Zone::HeadBin)
            .collect(),
    };
    {
        for zone in zones {
            let of_zone: Vec<&Residual> = residuals.iter().filter(|r| r.zone == zone).collect();
            let n_drivers = of_zone
                .iter()
                .map(|r| r.driver)
                .collect::<BTreeSet<_>>()
                .len();
            if n_drivers >= MIN_ZONE_DRIVERS && of_zone.len() >= MIN_ZONE_FRAMES {
                calibration
                    .zones
                    .push(zone_calibration(zone, &of_zone, options.correlation));
            }
        }
    }
    if !keep_folds {
        return Ok((calibration, None));
    }
    // The scores of each calibrated zone (and of the pooled calibration) under its shape,
    // per driver and sorted: the plus regions compare a candidate's score with them.
    let scores_of = |zc: &ZoneCalibration, of_zone: &mut dyn Iterator<Item = &Residual>| {
        let mut by_driver: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for r in of_zone {
            by_driver
                .entry(r.driver)
                .or_default()
                .push(mahalanobis2_standardized(&zc.shape, r.d));
        }
        by_driver
            .into_iter()
            .map(|(d, mut v)| {
                v.sort_by(f64::total_cmp);
                (d, v)
            })
            .collect::<Vec<_>>()
    };
    let zone_scores = calibration
        .zones
        .iter()
        .map(|zc| {
            let mut it = residuals.iter().filter(|r| r.zone == zc.zone);
            (zc.zone, scores_of(zc, &mut it))
        })
        .collect();
    let pooled_scores = scores_of(&calibration.pooled, &mut residuals.iter());
    let plus = PlusCalibration {
        driver_fold: (0..drivers.len()).map(fold_of).collect(),
        folds: fold_models,
        zone_scores,
        pooled_scores,
        frame_units: options.method == ConformalMethod::CvPlusFrames,
    };
    Ok((calibration, Some(plus)))
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_quantiles_and_the_conformal_level() {
        let s: Vec<(f64, f64)> = (1..=10).map(|i| (i as f64, 1.0)).collect();
        assert_eq!(weighted_quantile(&s, 0.5), 5.0);
        assert_eq!(weighted_quantile(&s, 0.51), 6.0);
        assert_eq!(weighted_quantile(&s, 1.0), 10.0);
        // ⌈0.9 · 11⌉ / 10 = 1: the largest score.
        assert_eq!(conformal_level(0.9, 10), 1.0);
        assert!((conformal_level(0.5, 10) - 0.6).abs() < 1e-15);
        // Unequal weights: a driver with one frame weighs as much as one with three.
        let w = [
            (1.0, 0.5),
            (2.0, 0.5 / 3.0),
            (3.0, 0.5 / 3.0),
            (4.0, 0.5 / 3.0),
        ];
        assert_eq!(weighted_quantile(&w, 0.5), 1.0);
        assert_eq!(weighted_quantile(&w, 0.6), 2.0);
    }

    use rand::Rng;
    use rand_distr::{Distribution, StandardNormal, StudentT};

    /// A pooled calibration of `residuals` (one zone).
    fn pooled(residuals: &[Residual], correlation: bool) -> Calibration {
        let refs: Vec<&Residual> = residuals.iter().collect();
        Calibration {
            options: CalibrationOptions {
                zones: ZoneRule::Pooled,
                correlation,
                ..Default::default()
            },
            mapping: MarkerMapping::None,
            drivers: Vec::new(),
            markers: Vec::new(),
            zones: Vec::new(),
            pooled: zone_calibration(Zone::All, &refs, correlation),
        }
    }

    /// A misspecified model's standardized residuals: correlated, heavy-tailed (Student t,
    /// 4 dof), scaled by `scale`.
    fn residual(rng: &mut ChaCha8Rng, driver: usize, scale: f64) -> Residual {
        let t = StudentT::new(4.0).unwrap();
        let (a, b): (f64, f64) = (t.sample(rng), StandardNormal.sample(rng));
        Residual {
            driver,
            zone: Zone::All,
            d: [scale * a, scale * (0.7 * a + 0.5 * b)],
        }
    }

    #[test]
    fn the_finite_sample_guarantee_holds_on_exchangeable_data() {
        // Exchangeable data: every calibration score and the test score are i.i.d. (20
        // "drivers" × 10 frames, equal weights). Over 4000 seeds the coverage of the level-p
        // region is ≥ p and < p + 1/(N + 1) (continuous scores), up to 3 Monte-Carlo standard
        // errors.
        let stats = PoseStats {
            mean: [0.0; 6],
            sd: [1.0; 6],
            frames: 2,
        };
        let dist = GazeDistribution {
            theta: 0.0,
            phi: 0.0,
            sd_theta: 1.0,
            sd_phi: 1.0,
        };
        let seeds = 4000;
        for p in [0.5, 0.75, 0.95] {
            for correlation in [false, true] {
                let (mut covered, mut chi2_covered) = (0usize, 0usize);
                for seed in 0..seeds {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    // Residual scales in radians well below π (no wrapping of θ).
                    let scale = rng.random_range(0.05..0.2);
                    let residuals: Vec<Residual> = (0..200)
                        .map(|i| residual(&mut rng, i / 10, scale))
                        .collect();
                    let c = pooled(&residuals, correlation);
                    let g = c.apply(&stats, &[0.0; 6], dist);
                    let test = residual(&mut rng, 99, scale);
                    covered +=
                        usize::from(g.score(test.d[0], test.d[1]) <= g.threshold(p).unwrap());
                    chi2_covered += usize::from(
                        dist.mahalanobis2(test.d[0], test.d[1])
                            <= chi2_2dof_radius(p).unwrap().powi(2),
                    );
                }
                let coverage = covered as f64 / seeds as f64;
                let se = (p * (1.0 - p) / seeds as f64).sqrt();
                assert!(
                    coverage >= p - 3.0 * se && coverage <= p + 1.0 / 201.0 + 3.0 * se,
                    "p = {p}, correlation {correlation}: coverage {coverage}"
                );
                // The uncalibrated χ² region of the same misspecified model (unit σ for
                // residuals of 0.05–0.2), for contrast: far off the level.
                let chi2 = chi2_covered as f64 / seeds as f64;
                assert!((chi2 - p).abs() > 0.04, "the χ² region covers {chi2}");
            }
        }
    }

    #[test]
    fn mondrian_zones_are_calibrated_separately() {
        // Two zones with residual scales 0.5 and 2: the pooled quantile over-covers one and
        // under-covers the other; per zone, each is covered at p.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut residuals = Vec::new();
        for i in 0..4000 {
            let (zone, scale) = if i % 2 == 0 {
                (Zone::LeftWindshield, 0.5)
            } else {
                (Zone::OutsideWindshield, 2.0)
            };
            residuals.push(Residual {
                zone,
                ..residual(&mut rng, i % 40, scale)
            });
        }
        let refs =
            |z: Zone| -> Vec<&Residual> { residuals.iter().filter(|r| r.zone == z).collect() };
        let left = zone_calibration(Zone::LeftWindshield, &refs(Zone::LeftWindshield), true);
        let out = zone_calibration(
            Zone::OutsideWindshield,
            &refs(Zone::OutsideWindshield),
            true,
        );
        let all: Vec<&Residual> = residuals.iter().collect();
        let pooled = zone_calibration(Zone::All, &all, true);
        let p = 0.9;
        let level = conformal_level(p, 2000);
        let (ql, qo, qp) = (
            left.quantile(level),
            out.quantile(level),
            pooled.quantile(level),
        );
        // Shapes are scale-invariant in the score: the zone quantiles agree, while the shape
        // carries the scale (c_θθ ≈ scale² · E[t²] = scale² · 2 for t with 4 dof).
        assert!(
            (left.shape[0] / out.shape[0] - 1.0 / 16.0).abs() < 0.02,
            "{:?}",
            left.shape
        );
        assert!((ql / qo - 1.0).abs() < 0.15, "{ql} {qo}");
        // The pooled shape is dominated by the wide zone: the narrow zone's scores shrink.
        let frac = |c: &ZoneCalibration, z: Zone| {
            let r = refs(z);
            r.iter()
                .filter(|r| mahalanobis2_standardized(&c.shape, r.d) <= c.quantile(level))
                .count() as f64
                / r.len() as f64
        };
        assert!((frac(&left, Zone::LeftWindshield) - p).abs() < 0.01);
        assert!((frac(&out, Zone::OutsideWindshield) - p).abs() < 0.01);
        assert!(
            frac(&pooled, Zone::LeftWindshield) > 0.98,
            "pooled over-covers the narrow zone"
        );
        assert!(frac(&pooled, Zone::OutsideWindshield) < 0.85, "{qp}");
    }

    /// Equal fold models at `dist`, drivers with `per_driver[d]` scores each.
    fn equal_models_region<'a>(dist: GazeDistribution, scores: &'a [Vec<f64>]) -> PlusRegion<'a> {
        PlusRegion::new(
            [1.0, 0.0, 1.0],
            scores.iter().map(|v| (dist, v.as_slice())).collect(),
        )
    }

    #[test]
    fn plus_regions_agree_with_the_split_method_when_the_fold_models_are_equal() {
        let dist = GazeDistribution {
            theta: 0.1,
            phi: -0.2,
            sd_theta: 0.05,
            sd_phi: 0.08,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for frames_per_driver in [1usize, 7] {
            // 12 drivers; with 7 "frames" each, unequal numbers (driver d has 1 + (d % 7)).
            let scores: Vec<Vec<f64>> = (0..12)
                .map(|d| {
                    let n = if frames_per_driver == 1 { 1 } else { 1 + d % 7 };
                    let mut v: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..8.0)).collect();
                    v.sort_by(f64::total_cmp);
                    v
                })
                .collect();
            let region = equal_models_region(dist, &scores);
            let k = scores.len();
            // The driver-weighted split rule: each driver weighs 1/K, spread over its frames;
            // the level ⌈p (K + 1)⌉ / K with one frame per driver (split conformal with the
            // drivers as the N = K units), p (K + 1) / K in general.
            let mut weighted: Vec<(f64, f64)> = scores
                .iter()
                .flat_map(|v| v.iter().map(|&x| (x, 1.0 / (k * v.len()) as f64)))
                .collect();
            weighted.sort_by(|a, b| a.0.total_cmp(&b.0));
            for p in [0.5, 0.75, 0.9] {
                let level = if frames_per_driver == 1 {
                    conformal_level(p, k)
                } else {
                    p * (k as f64 + 1.0) / k as f64
                };
                let q = weighted_quantile(&weighted, level);
                for _ in 0..400 {
                    let (u, v): (f64, f64) =
                        (rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
                    let (theta, phi) = (dist.theta + u * dist.sd_theta, dist.phi + v * dist.sd_phi);
                    let score = u * u + v * v;
                    assert_eq!(
                        region.contains(p, theta, phi),
                        score <= q,
                        "p {p}, {frames_per_driver} frames: score {score}, split threshold {q}"
                    );
                }
                // The same region's solid angle on the grid against the ellipse's quadrature.
                let ellipse = ConfidenceRegion::from_covariance(
                    p,
                    dist.theta,
                    dist.phi,
                    [dist.sd_theta.powi(2), 0.0, dist.sd_phi.powi(2)],
                    q,
                );
                let (grid, exact) = (
                    region.solid_angle_with(p, |_, _| 1.0),
                    ellipse.solid_angle(),
                );
                assert!(
                    (grid / exact - 1.0).abs() < 0.01,
                    "p {p}: grid {grid} sr, quadrature {exact} sr"
                );
            }
            // Frames as the units (CV+ frames): the driver-weighted quantile at p (N + 1) / N.
            let n: usize = scores.iter().map(Vec::len).sum();
            let frames = PlusRegion {
                units: k as f64 * (n as f64 + 1.0) / n as f64,
                ..region.clone()
            };
            let q = weighted_quantile(&weighted, 0.75 * (n as f64 + 1.0) / n as f64);
            for _ in 0..400 {
                let (u, v): (f64, f64) = (rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
                let (theta, phi) = (dist.theta + u * dist.sd_theta, dist.phi + v * dist.sd_phi);
                assert_eq!(frames.contains(0.75, theta, phi), u * u + v * v <= q);
            }
            // Too few drivers for 95%: p (K + 1) = 12.35 > K = 12, the whole sphere.
            assert!(region.is_sphere(0.95) && region.contains(0.95, 3.0, 1.5));
            assert_eq!(
                region.solid_angle_with(0.95, |_, _| 1.0),
                4.0 * std::f64::consts::PI
            );
        }
    }

    #[test]
    fn jackknife_plus_covers_a_new_driver_on_exchangeable_data() {
        // Exchangeable drivers: a driver offset b ~ N(0, 0.1²) per angle, frames b + ε with
        // heavy-tailed, correlated ε (`residual`, scale 0.05), 19 drivers of 2–9 frames.
        // The fold models are the leave-one-driver-out means (a "model" that never saw the
        // held-out driver) with a fixed, misspecified σ = 0.1; the scores of driver d are its
        // frames' under the model without d; a new driver's frame is covered when
        // Σ_d F_d(s_{−d}(y)) < p (K + 1). Jackknife+ guarantees ≥ 1 − 2(1 − p) (Barber et
        // al. 2021, Theorem 1, the driver as the unit); in practice it is close to p. Over
        // 3000 seeds, within 3 Monte-Carlo standard errors.
        let seeds = 3000;
        let k = 19;
        for p in [0.5, 0.75, 0.9] {
            let mut covered = 0usize;
            for seed in 0..seeds {
                let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
                let driver_frames = |rng: &mut ChaCha8Rng, n: usize| -> Vec<[f64; 2]> {
                    let (z0, z1): (f64, f64) = (
                        StandardNormal.sample(&mut *rng),
                        StandardNormal.sample(&mut *rng),
                    );
                    let b = [0.1 * z0, 0.1 * z1];
                    (0..n)
                        .map(|_| {
                            let e = residual(rng, 0, 0.05).d;
                            [b[0] + e[0], b[1] + e[1]]
                        })
                        .collect()
                };
                let drivers: Vec<Vec<[f64; 2]>> = (0..k)
                    .map(|_| {
                        let n = rng.random_range(2..10);
                        driver_frames(&mut rng, n)
                    })
                    .collect();
                let sums: Vec<([f64; 2], usize)> = drivers
                    .iter()
                    .map(|f| {
                        let s = f.iter().fold([0.0, 0.0], |a, y| [a[0] + y[0], a[1] + y[1]]);
                        (s, f.len())
                    })
                    .collect();
                let total = sums.iter().fold(([0.0, 0.0], 0), |a, (s, n)| {
                    ([a.0[0] + s[0], a.0[1] + s[1]], a.1 + n)
                });
                let model_without = |d: usize| {
                    let n = (total.1 - sums[d].1) as f64;
                    GazeDistribution {
                        theta: (total.0[0] - sums[d].0[0]) / n,
                        phi: (total.0[1] - sums[d].0[1]) / n,
                        sd_theta: 0.1,
                        sd_phi: 0.1,
                    }
                };
                let models: Vec<GazeDistribution> = (0..k).map(model_without).collect();
                let scores: Vec<Vec<f64>> = drivers
                    .iter()
                    .zip(&models)
                    .map(|(f, m)| {
                        let mut v: Vec<f64> =
                            f.iter().map(|y| m.mahalanobis2(y[0], y[1])).collect();
                        v.sort_by(f64::total_cmp);
                        v
                    })
                    .collect();
                let region = PlusRegion::new(
                    [1.0, 0.0, 1.0],
                    models
                        .iter()
                        .copied()
                        .zip(scores.iter().map(|v| v.as_slice()))
                        .collect(),
                );
                let new = driver_frames(&mut rng, 1)[0];
                covered += usize::from(region.contains(p, new[0], new[1]));
            }
            let coverage = covered as f64 / seeds as f64;
            let se = (p * (1.0 - p) / seeds as f64).sqrt();
            assert!(
                coverage >= 1.0 - 2.0 * (1.0 - p) - 3.0 * se,
                "p = {p}: coverage {coverage} below the jackknife+ bound"
            );
            assert!(
                (coverage - p).abs() < 0.03 + 3.0 * se,
                "p = {p}: coverage {coverage}, not close to p"
            );
        }
    }
}
