//! Evaluation of transfer from the protocol to a drive (issue 16): a gaze model is trained on
//! the protocol recordings (driving phase) of the study's drivers except the held-out ones,
//! then each held-out driver's naturalistic drive (the simulator's drive mode, the same person
//! in the same car) is predicted under a normalization and compared with the drive's truth:
//!
//! - **road-ahead frames** (the gaze resting on the road between glances): bias (mean) and
//!   spread (standard deviation) of the predicted mean direction minus the driver's road-ahead
//!   direction, θ and φ in the driver-camera frame, degrees;
//! - **glance frames** (fixations of a marker): the share whose marker direction, seen from the
//!   measured head position and mapped into the model's angle space as the evaluation maps
//!   targets, lies in the predicted 50/75/95% region (the coverage of Table I, on a drive);
//! - **off-road detection per frame**: a frame is predicted off-road when the predicted mean
//!   direction is nearer (great-circle angle) to a marker outside the windshield (14–21) than
//!   to the road-ahead direction and the windshield markers (1–13); truly off-road when the
//!   drive's truth has a marker (the shift toward it included); precision and recall.
//!
//! Frames without a prediction (missing pose, no statistics) enter no measure; in running mode
//! the frames flagged `calibrating` are counted separately and do enter the measures. No I/O.

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, MarkerSet, Phase};
use gazemap_geometry::GazeAngles;
use nalgebra::{Point3, Vector3};
use serde::Serialize;

use crate::driver_state::CalibrationSegment;
use crate::model::{GazeModel, TargetFrame, ValidGazeModelParams};
use crate::normalize::group_stats;
use crate::pose_norm::PoseNormalization;
use crate::region::{RegionKind, TABLE_LEVELS};
use crate::simulator::config::Config;
use crate::simulator::drive::{DriveRecording, simulate_drive};
use crate::stream::{Normalization, Outcome, PredictOptions, StreamPredictor, StreamSetup};
use crate::{StudyError, normalize::NormalizationOptions};

/// Where a calibration-segment normalization takes its segment from in the transfer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationSource {
    /// The held-out driver's own protocol recording (driving phase), done once before.
    Protocol,
    /// The first seconds of the drive itself.
    DriveStart {
        /// Length of the segment, s.
        seconds: f64,
    },
}

/// One way of normalizing the drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TransferVariant {
    /// The normalization.
    pub method: PoseNormalization,
    /// The calibration segment (calibration only).
    pub calibration: Option<CalibrationSource>,
    /// Whole input or running (live) normalization.
    pub running: bool,
}

impl TransferVariant {
    /// A label for tables: `road_anchored, running`, `calibration (protocol), whole`.
    pub fn label(&self) -> String {
        let cal = match self.calibration {
            Some(CalibrationSource::Protocol) => " (protocol)".to_owned(),
            Some(CalibrationSource::DriveStart { seconds }) => {
                format!(" (first {seconds} s of the drive)")
            }
            None => String::new(),
        };
        format!(
            "{}{cal}, {}",
            self.method.as_str(),
            if self.running { "running" } else { "whole" }
        )
    }
}

/// Counts of the off-road classification.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Detection {
    /// Off-road frames predicted off-road.
    pub true_positive: usize,
    /// Road frames predicted off-road.
    pub false_positive: usize,
    /// Off-road frames predicted on the road.
    pub false_negative: usize,
    /// Road frames predicted on the road.
    pub true_negative: usize,
}

impl Detection {
    /// TP / (TP + FP).
    pub fn precision(&self) -> f64 {
        self.true_positive as f64 / (self.true_positive + self.false_positive).max(1) as f64
    }
    /// TP / (TP + FN).
    pub fn recall(&self) -> f64 {
        self.true_positive as f64 / (self.true_positive + self.false_negative).max(1) as f64
    }
    fn add(&mut self, o: &Detection) {
        self.true_positive += o.true_positive;
        self.false_positive += o.false_positive;
        self.false_negative += o.false_negative;
        self.true_negative += o.true_negative;
    }
}

/// Sums of the road-ahead errors (θ, φ, degrees).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RoadErrors {
    /// Frames.
    pub n: usize,
    /// Σ error, degrees (θ, φ).
    pub sum: [f64; 2],
    /// Σ error², degrees² (θ, φ).
    pub sum_sq: [f64; 2],
}

impl RoadErrors {
    fn push(&mut self, e: [f64; 2]) {
        self.n += 1;
        for ((s, q), e) in self.sum.iter_mut().zip(&mut self.sum_sq).zip(e) {
            *s += e;
            *q += e * e;
        }
    }
    fn add(&mut self, o: &RoadErrors) {
        self.n += o.n;
        for k in 0..2 {
            self.sum[k] += o.sum[k];
            self.sum_sq[k] += o.sum_sq[k];
        }
    }
    /// Mean error (θ, φ), degrees.
    pub fn bias(&self) -> [f64; 2] {
        self.sum.map(|s| s / self.n.max(1) as f64)
    }
    /// Standard deviation (θ, φ), degrees.
    pub fn spread(&self) -> [f64; 2] {
        let n = self.n.max(2) as f64;
        let b = self.bias();
        [0, 1].map(|k| {
            ((self.sum_sq[k] - n * b[k] * b[k]) / (n - 1.0))
                .max(0.0)
                .sqrt()
        })
    }
}

/// The measures of one drive, or pooled over drives.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TransferScores {
    /// Road-ahead frames' errors.
    pub road: RoadErrors,
    /// Glance (fixation) frames measured.
    pub glance_frames: usize,
    /// Of them, inside the 50, 75, 95% regions.
    pub glance_inside: [usize; 3],
    /// Off-road classification per frame.
    pub detection: Detection,
    /// Frames predicted while calibrating (running mode).
    pub calibrating_frames: usize,
    /// Frames with a prediction.
    pub predicted_frames: usize,
}

impl TransferScores {
    /// Coverage of the 50, 75, 95% regions on glance frames.
    pub fn coverage(&self) -> [f64; 3] {
        self.glance_inside
            .map(|k| k as f64 / self.glance_frames.max(1) as f64)
    }
    fn add(&mut self, o: &TransferScores) {
        self.road.add(&o.road);
        self.glance_frames += o.glance_frames;
        for k in 0..3 {
            self.glance_inside[k] += o.glance_inside[k];
        }
        self.detection.add(&o.detection);
        self.calibrating_frames += o.calibrating_frames;
        self.predicted_frames += o.predicted_frames;
    }
}

/// The transfer of one variant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferResult {
    /// The variant.
    pub variant: TransferVariant,
    /// Per held-out driver.
    pub drivers: Vec<(String, TransferScores)>,
    /// Pooled over the held-out drivers.
    pub pooled: TransferScores,
}

/// Trains the model of a transfer: the protocol's driving-phase frames of every driver but the
/// held-out ones (every `train_step`-th frame).
pub fn train_on_protocol(
    records: &[FrameRecord],
    markers: &MarkerSet,
    held_out: &[String],
    model: &ValidGazeModelParams,
    train_step: usize,
) -> Result<GazeModel, StudyError> {
    let training: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| r.phase == Phase::Driving && !held_out.contains(&r.driver))
        .step_by(train_step.max(1))
        .collect();
    model.fit(training.iter().copied(), markers, &mut |_, _, _| {})
}

/// Simulates the drives of the study's drivers `indices` (the same people as in the
/// protocol).
pub fn simulate_drives(
    config: &Config,
    indices: &[u32],
) -> Result<Vec<DriveRecording>, StudyError> {
    indices.iter().map(|&i| simulate_drive(config, i)).collect()
}

/// The model-space angles of a driver-camera direction (the inverse of
/// [`TargetFrame::to_camera`]).
fn to_model(frame: &TargetFrame, d: &Vector3<f64>) -> Option<GazeAngles> {
    let m = match frame {
        TargetFrame::Camera => *d,
        TargetFrame::Rotated(r) => r.inverse() * d,
        TargetFrame::Scaled(s) => d.component_div(s),
    };
    GazeAngles::from_direction(&m).ok()
}

/// Predicts the held-out drivers' drives under a variant and scores them.
pub fn evaluate_transfer(
    model: &GazeModel,
    protocol: &[FrameRecord],
    markers: &MarkerSet,
    drives: &[DriveRecording],
    variant: TransferVariant,
    warmup_s: f64,
) -> Result<TransferResult, StudyError> {
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization: if variant.running {
            Normalization::Running {
                warmup: crate::stream::DEFAULT_WARMUP,
            }
        } else {
            Normalization::Whole
        },
    }
    .check()?;
    let mut pooled = TransferScores::default();
    let mut drivers = Vec::new();
    for drive in drives {
        let mut setup = StreamSetup {
            method: Some(variant.method),
            warmup_s,
            ..StreamSetup::default()
        };
        match variant.calibration {
            Some(CalibrationSource::Protocol) => {
                let own = protocol
                    .iter()
                    .filter(|r| r.driver == drive.driver && r.phase == Phase::Driving);
                for (key, s) in group_stats(own, model.params().normalization) {
                    setup.calibration.insert(key, s?);
                }
            }
            Some(CalibrationSource::DriveStart { seconds }) => {
                let dt = drive.frames.get(1).map_or(1.0 / 30.0, |f| f.time_s);
                setup.calibration_segment = Some(CalibrationSegment::Frames {
                    start: 0,
                    end: (seconds / dt).round().max(2.0) as u64,
                });
            }
            None => {}
        }
        let mut predictor = StreamPredictor::with_setup(model, options, setup)?;
        let mut predicted = Vec::with_capacity(drive.frames.len());
        for r in &drive.frames {
            predicted.extend(predictor.push(r.clone())?);
        }
        predicted.extend(predictor.finish()?);
        predicted.sort_by_key(|f| f.frame);
        let scores = score_drive(drive, markers, &predicted, model.params().normalization)?;
        pooled.add(&scores);
        drivers.push((drive.driver.clone(), scores));
    }
    Ok(TransferResult {
        variant,
        drivers,
        pooled,
    })
}

fn score_drive(
    drive: &DriveRecording,
    markers: &MarkerSet,
    predicted: &[crate::stream::PredictedFrame],
    _options: NormalizationOptions,
) -> Result<TransferScores, StudyError> {
    let mut s = TransferScores::default();
    let road_dir = drive.road_camera.to_direction().into_inner();
    let positions: BTreeMap<u32, Point3<f64>> =
        markers.iter().map(|m| (m.id, m.position_m)).collect();
    for f in predicted {
        let k = f.frame as usize;
        let Outcome::Predicted(p) = &f.outcome else {
            continue;
        };
        let (Some(truth), Some(steady)) = (drive.truth.get(k), drive.steady.get(k)) else {
            continue;
        };
        s.predicted_frames += 1;
        s.calibrating_frames += usize::from(f.calibrating);
        let head = Point3::from(p.pose.position_m);
        let mean = p.gaze_camera.to_direction().into_inner();
        // Off-road: the nearest of the road direction and the markers.
        let mut best = (mean.angle(&road_dir), false);
        for (id, m) in &positions {
            let a = mean.angle(&(m - head));
            if a < best.0 {
                best = (a, (14..=21).contains(id));
            }
        }
        let predicted_off = best.1;
        let truly_off = truth.is_some();
        let d = &mut s.detection;
        match (truly_off, predicted_off) {
            (true, true) => d.true_positive += 1,
            (false, true) => d.false_positive += 1,
            (true, false) => d.false_negative += 1,
            (false, false) => d.true_negative += 1,
        }
        if !steady {
            continue;
        }
        match truth {
            None => {
                let e = [
                    (p.gaze_camera.theta - drive.road_camera.theta).to_degrees(),
                    (p.gaze_camera.phi - drive.road_camera.phi).to_degrees(),
                ];
                s.road.push(e);
            }
            Some(marker) => {
                let Some(m) = positions.get(marker) else {
                    continue;
                };
                let Some(t) = to_model(&p.target_frame, &(m - head)) else {
                    continue;
                };
                s.glance_frames += 1;
                for (i, &level) in TABLE_LEVELS.iter().enumerate() {
                    let r = p.distribution.region(RegionKind::Ellipse, level)?;
                    s.glance_inside[i] += usize::from(r.contains(t.theta, t.phi));
                }
            }
        }
    }
    Ok(s)
}
