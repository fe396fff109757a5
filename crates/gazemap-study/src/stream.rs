//! Prediction of a head-pose stream with a fitted [`GazeModel`] (`gazemap predict`): frames go
//! in one at a time ([`StreamPredictor::push`]), predicted frames come out as soon as their
//! driver and phase can be normalized, and [`StreamPredictor::finish`] releases the rest at the
//! end of the stream. Two normalizations ([`Normalization`]):
//!
//! - **running** (the default, for live streams): each driver and phase is normalized (Eq. 1)
//!   by the running mean and sample standard deviation of its own statistics frames seen so
//!   far (Welford's update). The first `warmup` statistics frames of each driver and phase are
//!   held back; when the warm-up is over they are predicted with the statistics of the warm-up
//!   frames, and every later frame with the statistics of all frames up to and including it.
//!   Records of one driver and phase come out in input order; records of different drivers
//!   may interleave differently from the input.
//! - **whole** (for recordings): every frame is buffered, the statistics of each driver and
//!   phase are computed over the whole input exactly as training and evaluation compute them
//!   ([`crate::normalize::group_stats`]: the same [`crate::StatsFrames`] selection, the same
//!   two-pass mean and N − 1 standard deviation), then every frame is predicted (batched), in
//!   input order. A driver's normalized inputs are then those the evaluation gives it as a
//!   held-out driver.
//!
//! A frame without a head pose gives [`Outcome::Missing`]; a driver and phase whose statistics
//! do not exist (fewer than two poses, a parameter that does not vary) give
//! [`Outcome::NoStatistics`] with the reason. The predicted mean, standard deviations and
//! region live in the model's angle space (named by [`StreamPredictor::space`]); the solid
//! angle and `gaze_camera` are physical (driver-camera frame), as in the evaluation.
//! With a calibrated model (preset `calibrated`) and the ellipse region, the region is the
//! calibration's rotated ellipse of the frame's predicted zone ([`crate::conformal`]); the
//! per-axis region stays the model's own rectangle.
//! This module does no I/O: the binary reads the records and writes
//! [`PredictedFrame::to_json`] lines.

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, Phase};
use gazemap_geometry::{GazeAngles, HeadPose};
use serde_json::{Map, Value, json};

use crate::StudyError;
use crate::model::{GazeModel, PhaseModel, TargetFrame};
use crate::normalize::{MarkerMapping, PoseStats, group_stats};
use crate::region::{ConfidenceRegion, GazeDistribution, RegionKind};

/// How a stream is normalized (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalization {
    /// Running statistics of the frames seen so far, after a warm-up of this many statistics
    /// frames per driver and phase (at least 2).
    Running {
        /// Statistics frames held back per driver and phase.
        warmup: usize,
    },
    /// Statistics of the whole input (two passes; the input is buffered).
    Whole,
}

/// Default warm-up of [`Normalization::Running`]: 150 frames, 5 s at 30 frames/s.
pub const DEFAULT_WARMUP: usize = 150;

/// Unchecked options of a stream prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictOptions {
    /// Region definition.
    pub region: RegionKind,
    /// Level of the region, in (0, 1).
    pub level: f64,
    /// Normalization.
    pub normalization: Normalization,
}

impl Default for PredictOptions {
    /// The 95% ellipse, running normalization with [`DEFAULT_WARMUP`].
    fn default() -> Self {
        Self {
            region: RegionKind::Ellipse,
            level: 0.95,
            normalization: Normalization::Running {
                warmup: DEFAULT_WARMUP,
            },
        }
    }
}

impl PredictOptions {
    /// Checks the level and the warm-up.
    pub fn check(self) -> Result<ValidPredictOptions, StudyError> {
        if !(self.level > 0.0 && self.level < 1.0) {
            return Err(StudyError::InvalidLevel { level: self.level });
        }
        if let Normalization::Running { warmup } = self.normalization
            && warmup < 2
        {
            return Err(StudyError::InvalidModelOption {
                key: "warmup".to_owned(),
                value: warmup.to_string(),
                reason: "must be at least 2 (Eq. 1 needs a standard deviation)".to_owned(),
            });
        }
        Ok(ValidPredictOptions(self))
    }
}

/// Checked options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidPredictOptions(PredictOptions);

impl ValidPredictOptions {
    /// The options.
    pub fn options(&self) -> &PredictOptions {
        &self.0
    }
}

/// Welford's running mean and sample variance of the six pose parameters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunningStats {
    n: usize,
    mean: [f64; 6],
    m2: [f64; 6],
}

impl RunningStats {
    /// Adds a pose.
    pub fn push(&mut self, pose: &HeadPose) {
        self.n += 1;
        for ((v, mean), m2) in pose.to_array().iter().zip(&mut self.mean).zip(&mut self.m2) {
            let d = v - *mean;
            *mean += d / self.n as f64;
            *m2 += d * (v - *mean);
        }
    }

    /// Poses added.
    pub fn frames(&self) -> usize {
        self.n
    }

    /// The statistics, if there are at least two poses and every parameter varies.
    pub fn stats(&self) -> Option<PoseStats> {
        if self.n < 2 {
            return None;
        }
        let stats = PoseStats {
            mean: self.mean,
            sd: self.m2.map(|m| (m / (self.n - 1) as f64).sqrt()),
            frames: self.n,
        };
        stats.degenerate_parameter().is_none().then_some(stats)
    }
}

/// A prediction of one frame with a head pose.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePrediction {
    /// The normalized input `[x, y, z, α, β, γ]` (Eq. 1).
    pub input: [f64; 6],
    /// μθ, μφ, σθ, σφ in the model's angle space.
    pub distribution: GazeDistribution,
    /// The confidence region.
    pub region: ConfidenceRegion,
    /// Its physical solid angle, steradians.
    pub solid_angle_sr: f64,
    /// The mean direction in the driver-camera frame.
    pub gaze_camera: GazeAngles,
    /// The measured head pose of the frame (its position is the apex of the gaze directions).
    pub pose: HeadPose,
    /// The map of the model's angle space to the driver-camera frame for this driver and phase
    /// (what the zone probabilities of `gazemap attend` integrate through).
    pub target_frame: TargetFrame,
    /// With a calibrated model and the ellipse region: the predicted zone, the calibrated
    /// covariance `[Σθθ, Σθφ, Σφφ]` (radians²) and the score threshold q of the level: the
    /// region is `ΔᵀΣ⁻¹Δ ≤ q` (a rotated ellipse).
    pub calibrated: Option<(crate::conformal::Zone, [f64; 3], f64)>,
}

/// What a frame gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The frame has no head pose.
    Missing,
    /// The driver and phase have no normalization statistics (yet, in running mode).
    NoStatistics {
        /// Why.
        reason: String,
    },
    /// The predicted distribution.
    Predicted(Box<FramePrediction>),
}

/// One output record.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedFrame {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// Time, seconds.
    pub time_s: f64,
    /// The result.
    pub outcome: Outcome,
    /// The model's angle space (`driver_camera`, `eq1_scaled`, `mean_head_frame`).
    pub space: &'static str,
}

impl PredictedFrame {
    /// The JSON Lines record of `gazemap predict` (one line, no newline): driver, phase,
    /// frame, time_s, missing; for a prediction, the angles in degrees, the region, the solid
    /// angle and the driver-camera direction; without statistics, `error`.
    pub fn to_json(&self) -> String {
        let mut o = Map::new();
        o.insert("driver".into(), self.driver.clone().into());
        o.insert("phase".into(), self.phase.as_str().into());
        o.insert("frame".into(), self.frame.into());
        o.insert("time_s".into(), self.time_s.into());
        o.insert(
            "missing".into(),
            matches!(self.outcome, Outcome::Missing).into(),
        );
        match &self.outcome {
            Outcome::Missing => {}
            Outcome::NoStatistics { reason } => {
                o.insert("error".into(), reason.clone().into());
            }
            Outcome::Predicted(p) => {
                let deg = f64::to_degrees;
                let (d, r) = (&p.distribution, &p.region);
                o.insert("space".into(), self.space.into());
                o.insert("theta_deg".into(), deg(d.theta).into());
                o.insert("phi_deg".into(), deg(d.phi).into());
                o.insert("sigma_theta_deg".into(), deg(d.sd_theta).into());
                o.insert("sigma_phi_deg".into(), deg(d.sd_phi).into());
                let mut region = json!({
                    "kind": r.kind.as_str(),
                    "level": r.level,
                    "semi_axes_deg": [deg(r.half_theta), deg(r.half_phi)],
                });
                if let Some((zone, cov, q)) = &p.calibrated {
                    let d2 = deg(1.0).powi(2);
                    region["shear"] = r.shear.into();
                    region["calibrated"] = json!({
                        "zone": zone,
                        "covariance_deg2": [cov[0] * d2, cov[1] * d2, cov[2] * d2],
                        "threshold": q,
                    });
                }
                o.insert("region".into(), region);
                o.insert("solid_angle_sr".into(), p.solid_angle_sr.into());
                o.insert(
                    "sphere_share".into(),
                    ConfidenceRegion::sphere_share(p.solid_angle_sr).into(),
                );
                o.insert(
                    "gaze_camera".into(),
                    json!({
                        "theta_deg": deg(p.gaze_camera.theta),
                        "phi_deg": deg(p.gaze_camera.phi),
                    }),
                );
            }
        }
        Value::Object(o).to_string()
    }
}

/// The name of a marker mapping's angle space in the output.
pub fn space_name(mapping: MarkerMapping) -> &'static str {
    match mapping {
        MarkerMapping::None => "driver_camera",
        MarkerMapping::Eq1 => "eq1_scaled",
        MarkerMapping::MeanHeadFrame => "mean_head_frame",
    }
}

/// Running mode, per driver and phase: the statistics and the frames held back.
#[derive(Debug, Default)]
struct Running {
    stats: RunningStats,
    held: Vec<FrameRecord>,
    live: bool,
}

/// Predicts a stream of frames (see the module documentation).
#[derive(Debug)]
pub struct StreamPredictor<'m> {
    model: &'m GazeModel,
    options: PredictOptions,
    running: BTreeMap<(String, Phase), Running>,
    buffer: Vec<FrameRecord>,
}

/// Why running statistics are missing.
const NO_RUNNING_STATS: &str =
    "no normalization statistics: the driver's head pose did not vary over the frames seen";

impl<'m> StreamPredictor<'m> {
    /// A predictor with a model and checked options.
    pub fn new(model: &'m GazeModel, options: ValidPredictOptions) -> Self {
        Self {
            model,
            options: options.0,
            running: BTreeMap::new(),
            buffer: Vec::new(),
        }
    }

    /// The model's angle space, as named in the output.
    pub fn space(&self) -> &'static str {
        space_name(self.model.params().normalization.markers)
    }

    /// Takes the next frame; returns the frames that can be predicted now (running mode: this
    /// one, or the held frames of its driver and phase when its warm-up ends; whole mode:
    /// none).
    pub fn push(&mut self, record: FrameRecord) -> Result<Vec<PredictedFrame>, StudyError> {
        let Normalization::Running { warmup } = self.options.normalization else {
            self.buffer.push(record);
            return Ok(Vec::new());
        };
        let selection = self.model.params().normalization.stats_frames(record.phase);
        let s = self
            .running
            .entry((record.driver.clone(), record.phase))
            .or_default();
        if let Some(pose) = &record.pose
            && selection.selects(&record)
        {
            s.stats.push(pose);
        }
        if s.live {
            let stats = s.stats.stats();
            return Ok(vec![self.one(&record, stats.as_ref())?]);
        }
        s.held.push(record);
        if s.stats.frames() >= warmup
            && let Some(stats) = s.stats.stats()
        {
            s.live = true;
            let held = std::mem::take(&mut s.held);
            return held.iter().map(|h| self.one(h, Some(&stats))).collect();
        }
        Ok(Vec::new())
    }

    /// Ends the stream: running mode predicts the frames still held with what statistics
    /// there are; whole mode computes the statistics of the whole input and predicts every
    /// frame, in input order.
    pub fn finish(mut self) -> Result<Vec<PredictedFrame>, StudyError> {
        if let Normalization::Running { .. } = self.options.normalization {
            let running = std::mem::take(&mut self.running);
            let mut out = Vec::new();
            for s in running.into_values() {
                let stats = s.stats.stats();
                for h in &s.held {
                    out.push(self.one(h, stats.as_ref())?);
                }
            }
            return Ok(out);
        }
        let buffer = std::mem::take(&mut self.buffer);
        let stats = group_stats(buffer.iter(), self.model.params().normalization);
        // Normalize every frame with a pose whose group has statistics; predict per phase in
        // one batch.
        let mut inputs: BTreeMap<Phase, (Vec<usize>, Vec<[f64; 6]>)> = BTreeMap::new();
        for (i, r) in buffer.iter().enumerate() {
            if let (Some(pose), Some(Ok(s))) = (&r.pose, stats.get(&(r.driver.clone(), r.phase))) {
                let e = inputs.entry(r.phase).or_default();
                e.0.push(i);
                e.1.push(s.normalize(pose));
            }
        }
        let mut predicted: Vec<Option<([f64; 6], GazeDistribution)>> = vec![None; buffer.len()];
        for (phase, (idx, x)) in &inputs {
            let d = self.phase_model(*phase)?.predict(x)?;
            for ((i, x), d) in idx.iter().zip(x).zip(d) {
                predicted[*i] = Some((*x, d));
            }
        }
        buffer
            .iter()
            .zip(predicted)
            .map(|(r, p)| {
                let group = stats.get(&(r.driver.clone(), r.phase));
                let outcome = match (&r.pose, group, p) {
                    (None, _, _) => Outcome::Missing,
                    (Some(pose), Some(Ok(s)), Some((input, d))) => {
                        self.outcome(r.phase, input, d, s, *pose)?
                    }
                    (Some(_), Some(Err(e)), _) => Outcome::NoStatistics {
                        reason: format!("no normalization statistics: {e}"),
                    },
                    // Not reached: every frame with a pose has a group, and a group with
                    // statistics predicted its frames.
                    (Some(_), _, _) => Outcome::NoStatistics {
                        reason: NO_RUNNING_STATS.to_owned(),
                    },
                };
                Ok(self.frame(r, outcome))
            })
            .collect()
    }

    fn phase_model(&self, phase: Phase) -> Result<&'m PhaseModel, StudyError> {
        self.model
            .phase(phase)
            .ok_or_else(|| StudyError::PhaseNotModelled {
                phase,
                trained: self
                    .model
                    .phases()
                    .map(|(p, _)| p.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    fn frame(&self, r: &FrameRecord, outcome: Outcome) -> PredictedFrame {
        PredictedFrame {
            driver: r.driver.clone(),
            phase: r.phase,
            frame: r.frame,
            time_s: r.time_s,
            outcome,
            space: self.space(),
        }
    }

    /// Region, solid angle and camera direction of a predicted distribution.
    fn outcome(
        &self,
        phase: Phase,
        input: [f64; 6],
        d: GazeDistribution,
        stats: &PoseStats,
        pose: HeadPose,
    ) -> Result<Outcome, StudyError> {
        let calibration = self.phase_model(phase)?.calibration.as_ref();
        let (region, calibrated) = match calibration {
            Some(c) if self.options.region == RegionKind::Ellipse => {
                let g = c.apply(stats, &input, d);
                let q = g.threshold(self.options.level)?;
                (
                    g.region(self.options.level)?,
                    Some((g.zone, g.covariance(), q)),
                )
            }
            _ => (d.region(self.options.region, self.options.level)?, None),
        };
        let frame = TargetFrame::new(self.model.params().normalization.markers, stats);
        let solid_angle_sr = if frame.preserves_area() {
            region.solid_angle()
        } else {
            region.solid_angle_with(|t, p| frame.area_factor(t, p))
        };
        let gaze_camera = frame.to_camera(&GazeAngles::new(d.theta, d.phi));
        Ok(Outcome::Predicted(Box::new(FramePrediction {
            input,
            distribution: d,
            region,
            solid_angle_sr,
            gaze_camera,
            pose,
            target_frame: frame,
            calibrated,
        })))
    }

    /// Predicts one frame with low latency (running mode).
    fn one(
        &self,
        r: &FrameRecord,
        stats: Option<&PoseStats>,
    ) -> Result<PredictedFrame, StudyError> {
        let outcome = match (&r.pose, stats) {
            (None, _) => Outcome::Missing,
            (Some(_), None) => Outcome::NoStatistics {
                reason: NO_RUNNING_STATS.to_owned(),
            },
            (Some(pose), Some(stats)) => {
                let input = stats.normalize(pose);
                let d = self.phase_model(r.phase)?.predict_one(&input)?;
                self.outcome(r.phase, input, d, stats, *pose)?
            }
        };
        Ok(self.frame(r, outcome))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn welford_matches_the_two_pass_statistics() {
        // Poses far from the origin relative to their spread: the case where a one-pass sum of
        // squares loses digits and Welford's update must not.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let poses: Vec<HeadPose> = (0..5000)
            .map(|_| {
                HeadPose::from_array(std::array::from_fn(|i| {
                    [0.3, -0.1, 0.8, 0.05, -0.4, 0.02][i] + 1e-3 * rng.random::<f64>()
                }))
            })
            .collect();
        let mut running = RunningStats::default();
        for (k, p) in poses.iter().enumerate() {
            running.push(p);
            if k == 1 || k == 99 || k == 4999 {
                let got = running.stats().expect("varying poses have statistics");
                let want = PoseStats::of(&poses[..=k]).expect("at least two poses");
                assert_eq!(got.frames, want.frames);
                for i in 0..6 {
                    let (m, s) = (want.mean[i], want.sd[i]);
                    assert!(
                        (got.mean[i] - m).abs() <= 1e-13 * m.abs().max(1.0),
                        "mean {i}"
                    );
                    assert!(
                        (got.sd[i] - s).abs() <= 1e-9 * s,
                        "sd {i}: {} vs {s}",
                        got.sd[i]
                    );
                }
            }
        }
        // A parameter that does not vary gives no statistics.
        let mut flat = RunningStats::default();
        for _ in 0..10 {
            flat.push(&HeadPose::from_array([0.1; 6]));
        }
        assert!(flat.stats().is_none());
    }

    #[test]
    fn options_are_checked() {
        let bad_level = PredictOptions {
            level: 1.0,
            ..PredictOptions::default()
        };
        assert!(matches!(
            bad_level.check(),
            Err(StudyError::InvalidLevel { .. })
        ));
        let bad_warmup = PredictOptions {
            normalization: Normalization::Running { warmup: 1 },
            ..PredictOptions::default()
        };
        assert!(matches!(
            bad_warmup.check(),
            Err(StudyError::InvalidModelOption { .. })
        ));
        let whole = PredictOptions {
            normalization: Normalization::Whole,
            ..PredictOptions::default()
        };
        assert!(whole.check().is_ok());
    }
}
