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

use crate::StudyError;
use crate::driver_state::{CalibrationSegment, DriverState, DriverStates};
use crate::model::{GazeModel, PhaseModel, TargetFrame};
use crate::normalize::{PoseStats, group_stats};
use crate::pose_norm::{DEFAULT_WARMUP_S, PoseNormalization, road_stats};
use crate::region::{GazeDistribution, RegionKind};

pub use crate::predictions::{
    CalibratedPrediction, FramePrediction, Outcome, PredictedFrame, space_name,
};

/// A prediction with the correlation of (θ, φ) ([`PhaseModel::predict_joint`]).
type Joint = (GazeDistribution, f64);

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
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// Running mode, per driver and phase: the statistics and the frames held back.
#[derive(Debug, Default)]
struct Running {
    stats: RunningStats,
    held: Vec<FrameRecord>,
    live: bool,
}

/// How a stream is normalized beyond [`PredictOptions`] (issue 16): the method, its warm-up,
/// where calibration segments come from, and the saved driver states to start from.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSetup {
    /// The normalization (`None`: the model's). Must be compatible with the model's
    /// ([`PoseNormalization::compatible_with`]).
    pub method: Option<PoseNormalization>,
    /// Road-anchored and offset: seconds of driving with a head pose before a driver stops
    /// calibrating.
    pub warmup_s: f64,
    /// Calibration segment: the statistics of each driver and phase from a calibration
    /// recording (e.g. the protocol), used from the first frame.
    pub calibration: BTreeMap<(String, Phase), PoseStats>,
    /// Calibration segment: the frames of each driver and phase of the input that are its
    /// calibration (a frames range, e.g. the first minutes of a drive, or the frames marked in
    /// the input's `calibration` column); they are held back until the segment ends.
    pub calibration_segment: Option<CalibrationSegment>,
    /// Saved states to continue from.
    pub states: DriverStates,
    /// Keep the driver states (to save them): the state path is used even for Eq. 1.
    pub keep_states: bool,
}

impl Default for StreamSetup {
    /// The model's method, [`DEFAULT_WARMUP_S`], no calibration, no states.
    fn default() -> Self {
        Self {
            method: None,
            warmup_s: DEFAULT_WARMUP_S,
            calibration: BTreeMap::new(),
            calibration_segment: None,
            states: DriverStates::new(),
            keep_states: false,
        }
    }
}

/// Predicts a stream of frames (see the module documentation).
#[derive(Debug)]
pub struct StreamPredictor<'m> {
    model: &'m GazeModel,
    options: PredictOptions,
    running: BTreeMap<(String, Phase), Running>,
    buffer: Vec<FrameRecord>,
    method: PoseNormalization,
    setup: StreamSetup,
    /// Whether the driver-state path runs (any method but Eq. 1, or states kept).
    stateful: bool,
    held: BTreeMap<(String, Phase), Vec<FrameRecord>>,
}

/// Why running statistics are missing.
const NO_RUNNING_STATS: &str =
    "no normalization statistics: the driver's head pose did not vary over the frames seen";

impl<'m> StreamPredictor<'m> {
    /// A predictor with a model and checked options.
    pub fn new(model: &'m GazeModel, options: ValidPredictOptions) -> Self {
        let method = model.pose_normalization();
        Self {
            model,
            options: options.0,
            running: BTreeMap::new(),
            buffer: Vec::new(),
            method,
            stateful: method != PoseNormalization::Eq1,
            setup: StreamSetup::default(),
            held: BTreeMap::new(),
        }
    }

    /// A predictor with a normalization setup: the method (checked against the model's),
    /// calibration sources and saved driver states.
    pub fn with_setup(
        model: &'m GazeModel,
        options: ValidPredictOptions,
        setup: StreamSetup,
    ) -> Result<Self, StudyError> {
        let trained = model.pose_normalization();
        let method = setup.method.unwrap_or(trained);
        if !trained.compatible_with(method) {
            return Err(StudyError::InvalidModelOption {
                key: "pose-normalization".to_owned(),
                value: method.as_str().to_owned(),
                reason: format!(
                    "the model was trained with the {} normalization, whose inputs differ",
                    trained.as_str()
                ),
            });
        }
        if !(setup.warmup_s.is_finite() && setup.warmup_s >= 0.0) {
            return Err(StudyError::InvalidModelOption {
                key: "warmup-s".to_owned(),
                value: setup.warmup_s.to_string(),
                reason: "must be a non-negative number of seconds".to_owned(),
            });
        }
        if let Some(CalibrationSegment::Frames { start: a, end: b }) = setup.calibration_segment
            && a >= b
        {
            return Err(StudyError::InvalidModelOption {
                key: "calibration-frames".to_owned(),
                value: format!("{a}:{b}"),
                reason: "the range is empty (START:END, END excluded)".to_owned(),
            });
        }
        if let Some(s) = setup.states.values().find(|s| s.method != method) {
            return Err(StudyError::DriverState {
                message: format!(
                    "driver {}, {}: saved for the {} normalization, the prediction uses {}",
                    s.driver,
                    s.phase,
                    s.method.as_str(),
                    method.as_str()
                ),
            });
        }
        let mut p = Self::new(model, options);
        p.method = method;
        p.stateful = method != PoseNormalization::Eq1 || setup.keep_states;
        p.setup = setup;
        Ok(p)
    }

    /// The normalization in use.
    pub fn pose_normalization(&self) -> PoseNormalization {
        self.method
    }

    /// The driver states so far (the state path: any method but Eq. 1, or states kept).
    pub fn states(&self) -> &DriverStates {
        &self.setup.states
    }

    /// The model's angle space, as named in the output.
    pub fn space(&self) -> &'static str {
        space_name(self.model.params().normalization.markers)
    }

    /// Takes the next frame; returns the frames that can be predicted now (running mode: this
    /// one, or the held frames of its driver and phase when its warm-up ends; whole mode:
    /// none).
    pub fn push(&mut self, record: FrameRecord) -> Result<Vec<PredictedFrame>, StudyError> {
        if self.stateful {
            return self.push_stateful(record);
        }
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
            return held
                .iter()
                .map(|h| self.one(h, Some(&stats)).map(calibrating))
                .collect();
        }
        Ok(Vec::new())
    }

    /// Ends the stream: running mode predicts the frames still held with what statistics
    /// there are; whole mode computes the statistics of the whole input and predicts every
    /// frame, in input order.
    pub fn finish(self) -> Result<Vec<PredictedFrame>, StudyError> {
        Ok(self.finish_with_states()?.0)
    }

    /// [`StreamPredictor::finish`], also returning the driver states at the end of the stream
    /// (to save; empty on the Eq. 1 path without [`StreamSetup::keep_states`]).
    pub fn finish_with_states(mut self) -> Result<(Vec<PredictedFrame>, DriverStates), StudyError> {
        if self.stateful {
            let out = self.finish_stateful()?;
            return Ok((out, std::mem::take(&mut self.setup.states)));
        }
        if let Normalization::Running { .. } = self.options.normalization {
            let running = std::mem::take(&mut self.running);
            let mut out = Vec::new();
            for s in running.into_values() {
                let stats = s.stats.stats();
                for h in &s.held {
                    out.push(self.one(h, stats.as_ref()).map(calibrating)?);
                }
            }
            return Ok((out, DriverStates::new()));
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
        let mut predicted: Vec<Option<([f64; 6], Joint)>> = vec![None; buffer.len()];
        for (phase, (idx, x)) in &inputs {
            let d = self.phase_model(*phase)?.predict_joint(x)?;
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
            .collect::<Result<Vec<_>, StudyError>>()
            .map(|out| (out, DriverStates::new()))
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
            calibrating: false,
        }
    }

    /// Region, solid angle and camera direction of a predicted distribution.
    fn outcome(
        &self,
        phase: Phase,
        input: [f64; 6],
        (d, rho): (GazeDistribution, f64),
        stats: &PoseStats,
        pose: HeadPose,
    ) -> Result<Outcome, StudyError> {
        let model = self.phase_model(phase)?;
        // A calibrated model's prediction, or a coregionalized model's own rotated ellipse
        // (written as a calibrated region with the identity shape and the χ² threshold).
        let joint = match (&model.calibration, &model.icm) {
            (Some(c), _) => Some((c.apply_joint(stats, &input, d, rho), c.options.conformal)),
            (None, Some(_)) => Some((
                crate::conformal::CalibratedGaze::uncalibrated(d, rho),
                false,
            )),
            (None, None) => None,
        };
        let (region, calibrated) = match joint {
            Some((g, conformal)) if self.options.region == RegionKind::Ellipse => {
                let calibrated = CalibratedPrediction {
                    zone: g.zone,
                    covariance: g.covariance(),
                    threshold: g.threshold(self.options.level)?,
                    density_scale: if conformal {
                        g.calibration.density_scale
                    } else {
                        1.0
                    },
                };
                (g.region(self.options.level)?, Some(calibrated))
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
                let d = self.phase_model(r.phase)?.predict_one_joint(&input)?;
                self.outcome(r.phase, input, d, stats, *pose)?
            }
        };
        Ok(self.frame(r, outcome))
    }
}

/// Marks a record as predicted while its driver's normalization was calibrating.
fn calibrating(mut f: PredictedFrame) -> PredictedFrame {
    f.calibrating = true;
    f
}

/// What the state path decides for a frame.
enum Decision {
    /// Predict now with these statistics (or say why there are none).
    Now(Option<PoseStats>, bool, Option<String>),
    /// Hold the frame until the warm-up or calibration segment ends.
    Hold,
    /// The warm-up or segment ended with this frame: release the held frames (calibrating)
    /// and this one, with these statistics.
    Release(Option<PoseStats>, Option<String>),
}

/// The state path (issue 16): every normalization through the per-driver [`DriverState`].
impl StreamPredictor<'_> {
    fn key(r: &FrameRecord) -> (String, Phase) {
        (r.driver.clone(), r.phase)
    }

    /// Updates the driver's state with a frame.
    fn update_state(&mut self, r: &FrameRecord) {
        let selected = self
            .model
            .params()
            .normalization
            .stats_frames(r.phase)
            .selects(r);
        let method = self.method;
        let from_file = self.setup.calibration.get(&Self::key(r)).copied();
        let range = self.setup.calibration_segment;
        let state = self
            .setup
            .states
            .entry(Self::key(r))
            .or_insert_with(|| DriverState::new(&r.driver, r.phase, method));
        if method == PoseNormalization::Calibration
            && let Some(c) = from_file
        {
            state.calibration = Some(c);
        }
        state.push(r, selected, range);
        // A stream follows the road pose frame by frame (a full search only now and then);
        // the whole input estimates it once, at the end.
        if method.uses_road_pose()
            && matches!(self.options.normalization, Normalization::Running { .. })
            && state.road.tracked().is_none()
        {
            state.road.track();
        }
    }

    /// The statistics a driver's state gives now, or why there are none.
    fn state_stats(&self, key: &(String, Phase)) -> (Option<PoseStats>, Option<String>) {
        let Some(state) = self.setup.states.get(key) else {
            return (None, Some(NO_RUNNING_STATS.to_owned()));
        };
        match self.method {
            PoseNormalization::Eq1 => (state.running.stats(), Some(NO_RUNNING_STATS.to_owned())),
            PoseNormalization::RoadAnchored | PoseNormalization::Offset => (
                match self.options.normalization {
                    Normalization::Running { .. } => {
                        state.road.tracked().or_else(|| state.road.estimate())
                    }
                    Normalization::Whole => state.road.estimate(),
                }
                .and_then(|road| {
                    road_stats(self.method, &road, self.model.pose_scale().get(&key.1))
                }),
                Some(format!(
                    "no normalization statistics: no head pose of driver {} yet, or the model has \
                     no pooled scale for {}",
                    key.0, key.1
                )),
            ),
            PoseNormalization::Calibration => match state.calibration {
                Some(c) => (Some(c), None),
                None => (
                    state.running.stats(),
                    Some(format!(
                        "no calibration for driver {}, {}: give --calibration, --calibration-frames \
                         (whose frames need two poses that vary) or a --driver-state holding one",
                        key.0, key.1
                    )),
                ),
            },
        }
    }

    fn decide(&mut self, r: &FrameRecord) -> Decision {
        let key = Self::key(r);
        let (stats, why) = self.state_stats(&key);
        let state = &self.setup.states[&key];
        let held = self.held.get(&key).is_some_and(|h| !h.is_empty());
        match self.method {
            PoseNormalization::RoadAnchored | PoseNormalization::Offset => {
                Decision::Now(stats, state.seconds < self.setup.warmup_s, why)
            }
            PoseNormalization::Eq1 => {
                let Normalization::Running { warmup } = self.options.normalization else {
                    return Decision::Hold;
                };
                if state.running.frames() >= warmup && stats.is_some() {
                    if held {
                        Decision::Release(stats, why)
                    } else {
                        Decision::Now(stats, false, why)
                    }
                } else {
                    Decision::Hold
                }
            }
            PoseNormalization::Calibration => {
                if state.calibration.is_some() {
                    return if held {
                        Decision::Release(stats, why)
                    } else {
                        Decision::Now(stats, false, why)
                    };
                }
                // Before the segment ends every frame is held: a range's frames before its end;
                // a column's frames until the first unmarked frame after a marked one with a
                // pose (frames before the segment starts are held too, and predicted with it).
                let open = match self.setup.calibration_segment {
                    Some(CalibrationSegment::Frames { end, .. }) => r.frame < end,
                    Some(CalibrationSegment::Column) => {
                        r.calibration || self.setup.states[&key].running.frames() == 0
                    }
                    None => false,
                };
                match self.setup.calibration_segment {
                    Some(_) if open => Decision::Hold,
                    Some(_) => {
                        // The segment is over: its statistics, fixed from now on.
                        let c = self.setup.states[&key].running.stats();
                        let state = self.setup.states.get_mut(&key).expect("updated above");
                        state.calibration = c;
                        let (stats, why) = self.state_stats(&key);
                        Decision::Release(stats, why)
                    }
                    None => Decision::Now(None, false, why),
                }
            }
        }
    }

    fn one_with(
        &self,
        r: &FrameRecord,
        stats: Option<&PoseStats>,
        why: Option<&str>,
    ) -> Result<PredictedFrame, StudyError> {
        let mut f = self.one(r, stats)?;
        if let (Outcome::NoStatistics { reason }, Some(why)) = (&mut f.outcome, why) {
            *reason = why.to_owned();
        }
        Ok(f)
    }

    fn push_stateful(&mut self, record: FrameRecord) -> Result<Vec<PredictedFrame>, StudyError> {
        self.update_state(&record);
        if matches!(self.options.normalization, Normalization::Whole) {
            self.buffer.push(record);
            return Ok(Vec::new());
        }
        match self.decide(&record) {
            Decision::Now(stats, cal, why) => {
                let f = self.one_with(&record, stats.as_ref(), why.as_deref())?;
                Ok(vec![if cal { calibrating(f) } else { f }])
            }
            Decision::Hold => {
                self.held
                    .entry(Self::key(&record))
                    .or_default()
                    .push(record);
                Ok(Vec::new())
            }
            Decision::Release(stats, why) => {
                let held = self.held.remove(&Self::key(&record)).unwrap_or_default();
                let mut out = Vec::with_capacity(held.len() + 1);
                for h in &held {
                    out.push(calibrating(self.one_with(
                        h,
                        stats.as_ref(),
                        why.as_deref(),
                    )?));
                }
                out.push(self.one_with(&record, stats.as_ref(), why.as_deref())?);
                Ok(out)
            }
        }
    }

    fn finish_stateful(&mut self) -> Result<Vec<PredictedFrame>, StudyError> {
        // A calibration segment still open ends with the stream.
        if self.method == PoseNormalization::Calibration && self.setup.calibration_segment.is_some()
        {
            for s in self.setup.states.values_mut() {
                if s.calibration.is_none() {
                    s.calibration = s.running.stats();
                }
            }
        }
        if let Normalization::Running { .. } = self.options.normalization {
            let held = std::mem::take(&mut self.held);
            let mut out = Vec::new();
            for (key, frames) in held {
                let (stats, why) = self.state_stats(&key);
                for h in &frames {
                    out.push(calibrating(self.one_with(
                        h,
                        stats.as_ref(),
                        why.as_deref(),
                    )?));
                }
            }
            return Ok(out);
        }
        // Whole input: every driver's statistics at the end of the input (the states took every
        // frame in `push`), every frame predicted with them, batched per phase, in input order.
        let buffer = std::mem::take(&mut self.buffer);
        let mut stats: BTreeMap<(String, Phase), (Option<PoseStats>, Option<String>)> =
            BTreeMap::new();
        for key in self.setup.states.keys() {
            stats.insert(key.clone(), self.state_stats(key));
        }
        let mut inputs: BTreeMap<Phase, (Vec<usize>, Vec<[f64; 6]>)> = BTreeMap::new();
        for (i, r) in buffer.iter().enumerate() {
            if let (Some(pose), Some((Some(s), _))) = (&r.pose, stats.get(&Self::key(r))) {
                let e = inputs.entry(r.phase).or_default();
                e.0.push(i);
                e.1.push(s.normalize(pose));
            }
        }
        let mut predicted: Vec<Option<([f64; 6], Joint)>> = vec![None; buffer.len()];
        for (phase, (idx, x)) in &inputs {
            let d = self.phase_model(*phase)?.predict_joint(x)?;
            for ((i, x), d) in idx.iter().zip(x).zip(d) {
                predicted[*i] = Some((*x, d));
            }
        }
        buffer
            .iter()
            .zip(predicted)
            .map(|(r, p)| {
                let outcome = match (&r.pose, stats.get(&Self::key(r)), p) {
                    (None, _, _) => Outcome::Missing,
                    (Some(pose), Some((Some(s), _)), Some((input, d))) => {
                        self.outcome(r.phase, input, d, s, *pose)?
                    }
                    (Some(_), Some((None, Some(why))), _) => Outcome::NoStatistics {
                        reason: why.clone(),
                    },
                    (Some(_), _, _) => Outcome::NoStatistics {
                        reason: NO_RUNNING_STATS.to_owned(),
                    },
                };
                Ok(self.frame(r, outcome))
            })
            .collect()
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
