//! The driver-level jackknife+ / CV+ regions of the calibration (step 5 of the parent module):
//! every fold model predicts the frame, and a direction is inside the level-p region when the
//! drivers' held-out score shares below its score sum to less than p (K + 1). Not an ellipse:
//! membership of the truth gives the coverage, a grid over a bounding box the solid angle.

use std::collections::BTreeMap;

use super::{CalibratedGaze, Zone, mahalanobis2_standardized};
use crate::StudyError;
use crate::model::PhaseModel;
use crate::region::{GazeDistribution, normalized_distance};

/// Solid angle of the whole sphere, steradians.
const SPHERE_SR: f64 = 4.0 * std::f64::consts::PI;

/// Cells per side of the grid on which [`PlusRegion::solid_angle_with`] measures a region.
pub const PLUS_GRID: usize = 64;

/// The fold models and held-out scores of a jackknife+ / CV+ calibration (from
/// [`calibrate_plus`]; held by the evaluation, not stored in a model file).
///
/// For a frame x with zone z (the calibration's zone, from the prediction of the model of all
/// training drivers) and a candidate direction y, training driver d contributes
/// `F_d(y) = #{i : R_{d,i} < s_{k(d)}(x, y)} / n_d`: the share of d's held-out scores in z
/// (under z's shape C) below the score of y under the model of the fold k(d) that left d out.
/// The region of level p is `{y : Σ_d F_d(y) < p (K_z + 1)}`, K_z the drivers with scores in
/// z (Barber et al. 2021, jackknife+ and CV+, with the driver as the unit and each driver's
/// frames averaged). It is not an ellipse in general; with `p (K_z + 1) > K_z` (for 15
/// drivers: p > 15/16) it is the whole sphere.
#[derive(Debug, Clone)]
pub struct PlusCalibration {
    /// The fold models (θ and φ GPs refitted without the fold's drivers; `drivers` = the
    /// drivers each was fitted on).
    pub folds: Vec<PhaseModel>,
    /// The fold of each calibration driver (index into [`Calibration::drivers`]).
    pub driver_fold: Vec<usize>,
    /// Per calibrated zone: each driver's sorted scores in it.
    pub(super) zone_scores: BTreeMap<Zone, Vec<(usize, Vec<f64>)>>,
    /// The same over all zones (the pooled calibration's shape).
    pub(super) pooled_scores: Vec<(usize, Vec<f64>)>,
    /// [`ConformalMethod::CvPlusFrames`]: the frames are the units of the correction.
    pub(super) frame_units: bool,
}

impl PlusCalibration {
    /// Predicts `inputs` with every fold model: `[fold][frame]`.
    pub fn predict_folds(
        &self,
        inputs: &[[f64; 6]],
    ) -> Result<Vec<Vec<GazeDistribution>>, StudyError> {
        self.folds.iter().map(|m| m.predict(inputs)).collect()
    }

    /// The plus region of a frame: its calibrated prediction `gaze` (for the zone and shape)
    /// and the predictions of the fold models at the frame, `fold_dists[k]`.
    pub fn region<'a>(
        &'a self,
        gaze: &CalibratedGaze<'a>,
        fold_dists: &[GazeDistribution],
    ) -> PlusRegion<'a> {
        let scores = if gaze.calibration.zone == Zone::All {
            &self.pooled_scores
        } else {
            self.zone_scores
                .get(&gaze.calibration.zone)
                .unwrap_or(&self.pooled_scores)
        };
        let members: Vec<_> = scores
            .iter()
            .map(|(d, v)| (fold_dists[self.driver_fold[*d]], v.as_slice()))
            .collect();
        let k = members.len() as f64;
        let units = if self.frame_units {
            let n = members.iter().map(|(_, v)| v.len()).sum::<usize>() as f64;
            k * (n + 1.0) / n.max(1.0)
        } else {
            k + 1.0
        };
        PlusRegion {
            shape: gaze.calibration.shape,
            members,
            units,
        }
    }
}

/// A jackknife+ / CV+ region of one frame (see [`PlusCalibration`]): per calibration driver,
/// the prediction of the fold model that left it out and its sorted scores.
#[derive(Debug, Clone)]
pub struct PlusRegion<'a> {
    pub(super) shape: [f64; 3],
    pub(super) members: Vec<(GazeDistribution, &'a [f64])>,
    /// The bound at level p is `p · units` (K + 1 for drivers as the units).
    pub(super) units: f64,
}

impl<'a> PlusRegion<'a> {
    /// A region from the zone's shape `C` and, per driver, the prediction of the model that
    /// left it out with its sorted scores.
    pub fn new(shape: [f64; 3], members: Vec<(GazeDistribution, &'a [f64])>) -> Self {
        let units = members.len() as f64 + 1.0;
        Self {
            shape,
            members,
            units,
        }
    }

    /// The number of calibration drivers K.
    pub fn drivers(&self) -> usize {
        self.members.len()
    }

    fn score(&self, dist: &GazeDistribution, theta: f64, phi: f64) -> f64 {
        let d = [
            normalized_distance(theta, dist.theta, dist.sd_theta),
            normalized_distance(phi, dist.phi, dist.sd_phi),
        ];
        mahalanobis2_standardized(&self.shape, d)
    }

    /// `Σ_d F_d(y)`: the drivers (each its share of frames) whose held-out scores lie below the
    /// score of (θ, φ) under the model that left them out.
    pub fn count(&self, theta: f64, phi: f64) -> f64 {
        self.members
            .iter()
            .map(|(dist, scores)| {
                let s = self.score(dist, theta, phi);
                scores.partition_point(|&r| r < s) as f64 / scores.len().max(1) as f64
            })
            .sum()
    }

    /// The count's bound at level p: `p (K + 1)` (frames as the units: `p K (N + 1) / N`).
    pub fn bound(&self, level: f64) -> f64 {
        level * self.units
    }

    /// Whether (θ, φ) lies in the region of level `level` (`count < p (K + 1)`).
    pub fn contains(&self, level: f64, theta: f64, phi: f64) -> bool {
        self.count(theta, phi) < self.bound(level)
    }

    /// Whether the region of `level` is the whole sphere (`p (K + 1) > K`: too few drivers).
    pub fn is_sphere(&self, level: f64) -> bool {
        self.bound(level) > self.members.len() as f64
    }

    /// Solid angle of the region of `level` with an area factor (as
    /// [`ConfidenceRegion::solid_angle_with`]), steradians, measured on a
    /// [`PLUS_GRID`]² grid over the bounding box of the fold models' ellipses at the score
    /// `Q*` where the drivers' pooled count reaches the bound (outside them every driver's
    /// count is at least that, so the region lies inside). The whole sphere (4π) when
    /// [`PlusRegion::is_sphere`].
    pub fn solid_angle_with(&self, level: f64, factor: impl Fn(f64, f64) -> f64) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        if self.is_sphere(level) || self.members.is_empty() {
            return SPHERE_SR;
        }
        let bound = self.bound(level);
        let mut all: Vec<(f64, f64)> = self
            .members
            .iter()
            .flat_map(|(_, v)| v.iter().map(move |&x| (x, 1.0 / v.len() as f64)))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut acc = 0.0;
        let mut q = all.last().map_or(0.0, |p| p.0);
        for &(x, w) in &all {
            acc += w;
            if acc >= bound * (1.0 - 1e-12) {
                q = x;
                break;
            }
        }
        let q = q * (1.0 + 1e-9) + 1e-12;
        let (mut t_lo, mut t_hi, mut p_lo, mut p_hi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let c = &self.shape;
        for (d, _) in &self.members {
            let ht = (q * c[0]).sqrt() * d.sd_theta;
            let hp = (q * c[2]).sqrt() * d.sd_phi;
            t_lo = t_lo.min(d.theta - ht);
            t_hi = t_hi.max(d.theta + ht);
            p_lo = p_lo.min(d.phi - hp);
            p_hi = p_hi.max(d.phi + hp);
        }
        let (p_lo, p_hi) = (p_lo.max(-FRAC_PI_2), p_hi.min(FRAC_PI_2));
        if t_hi - t_lo > 2.0 * PI {
            let mid = 0.5 * (t_lo + t_hi);
            (t_lo, t_hi) = (mid - PI, mid + PI);
        }
        if !(p_hi > p_lo && t_hi > t_lo) {
            return 0.0;
        }
        let n = PLUS_GRID;
        let (dt, dp) = ((t_hi - t_lo) / n as f64, (p_hi - p_lo) / n as f64);
        let mut total = 0.0;
        for j in 0..n {
            let phi = p_lo + (j as f64 + 0.5) * dp;
            let cos = phi.cos();
            for i in 0..n {
                let theta = t_lo + (i as f64 + 0.5) * dt;
                if self.count(theta, phi) < bound {
                    total += factor(theta, phi) * cos;
                }
            }
        }
        total * dt * dp
    }
}
