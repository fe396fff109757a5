//! The normalization state of one driver and phase in a stream (issue 16): what has been seen
//! of the driver — the road-ahead pose's cells, Eq. 1's running statistics, the calibration
//! segment's statistics, the seconds of driving — saved and loaded with `gazemap predict
//! --driver-state`, so a known driver is calibrated from the first frame. The file is JSON
//! (schema [`DRIVER_STATE_SCHEMA`], `docs/formats.md`); floating-point values are written with
//! shortest round-trip digits, so a state reloads bit for bit. No I/O here.

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, Phase};
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::normalize::PoseStats;
use crate::pose_norm::{PoseNormalization, RoadPoseEstimator};
use crate::stream::RunningStats;

/// Schema of a driver-state file.
pub const DRIVER_STATE_SCHEMA: &str = "gazemap.driver_state/1";

/// A gap between two frames with a head pose longer than this (seconds) does not count as
/// driving (a pause, another recording).
pub const MAX_FRAME_GAP_S: f64 = 1.0;

/// Which frames of an input are each driver's calibration segment (`--pose-normalization
/// calibration` in a stream): the first segment of each driver and phase gives its statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationSegment {
    /// The frames `[start, end)` of each driver and phase (`--calibration-frames START:END`).
    Frames {
        /// First frame of the segment.
        start: u64,
        /// First frame after it.
        end: u64,
    },
    /// The frames the input marks in its `calibration` column (`--calibration-column`): the
    /// segment ends at the driver's first unmarked frame after a marked one.
    Column,
}

impl CalibrationSegment {
    /// Whether a frame is in the segment.
    pub fn contains(self, record: &FrameRecord) -> bool {
        match self {
            CalibrationSegment::Frames { start, end } => (start..end).contains(&record.frame),
            CalibrationSegment::Column => record.calibration,
        }
    }
}

/// The normalization state of one driver and phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverState {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// The normalization the state belongs to.
    pub method: PoseNormalization,
    /// Seconds of frames with a head pose seen (gaps over [`MAX_FRAME_GAP_S`] not counted).
    pub seconds: f64,
    /// Time of the last frame with a head pose, s (of the recording it came from).
    pub last_time_s: Option<f64>,
    /// Eq. 1: running statistics of the statistics frames; calibration segment: of the
    /// segment's frames until it ends.
    pub running: RunningStats,
    /// Road-anchored and offset: the road-ahead pose's cells.
    pub road: RoadPoseEstimator,
    /// Calibration segment: its statistics, once known.
    pub calibration: Option<PoseStats>,
}

impl DriverState {
    /// A state with nothing seen.
    pub fn new(driver: &str, phase: Phase, method: PoseNormalization) -> Self {
        Self {
            driver: driver.to_owned(),
            phase,
            method,
            seconds: 0.0,
            last_time_s: None,
            running: RunningStats::default(),
            road: RoadPoseEstimator::default(),
            calibration: None,
        }
    }

    /// Takes a frame: the clock for every frame with a pose; the accumulators for statistics
    /// frames (`selected`); the calibration segment's for frames in `segment` while the
    /// calibration is not known.
    pub fn push(
        &mut self,
        record: &FrameRecord,
        selected: bool,
        segment: Option<CalibrationSegment>,
    ) {
        let Some(pose) = &record.pose else {
            return;
        };
        if let Some(last) = self.last_time_s {
            let dt = record.time_s - last;
            if dt > 0.0 && dt <= MAX_FRAME_GAP_S {
                self.seconds += dt;
            }
        }
        self.last_time_s = Some(record.time_s);
        if !selected {
            return;
        }
        match self.method {
            PoseNormalization::Eq1 => self.running.push(pose),
            PoseNormalization::RoadAnchored | PoseNormalization::Offset => self.road.push(pose),
            PoseNormalization::Calibration => {
                if self.calibration.is_none() && segment.is_some_and(|s| s.contains(record)) {
                    self.running.push(pose);
                }
            }
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StatesFile {
    schema: String,
    drivers: Vec<DriverState>,
}

/// Driver states by driver and phase.
pub type DriverStates = BTreeMap<(String, Phase), DriverState>;

/// The JSON of a set of driver states (one document, sorted by driver and phase).
pub fn states_to_json(states: &DriverStates) -> String {
    let file = StatesFile {
        schema: DRIVER_STATE_SCHEMA.to_owned(),
        drivers: states.values().cloned().collect(),
    };
    let mut s = serde_json::to_string_pretty(&file).expect("driver states serialize");
    s.push('\n');
    s
}

/// Reads a driver-state file, checking the schema, that each driver and phase appears once and
/// that every state belongs to `method`.
pub fn states_from_json(text: &str, method: PoseNormalization) -> Result<DriverStates, StudyError> {
    let bad = |message: String| StudyError::DriverState { message };
    let file: StatesFile =
        serde_json::from_str(text).map_err(|e| bad(format!("not a driver-state file: {e}")))?;
    if file.schema != DRIVER_STATE_SCHEMA {
        return Err(bad(format!(
            "schema {:?}, this build reads {DRIVER_STATE_SCHEMA:?}",
            file.schema
        )));
    }
    let mut out = DriverStates::new();
    for s in file.drivers {
        if s.method != method {
            return Err(bad(format!(
                "driver {}, {}: saved for the {} normalization, the prediction uses {}",
                s.driver,
                s.phase,
                s.method.as_str(),
                method.as_str()
            )));
        }
        if !(s.seconds.is_finite() && s.seconds >= 0.0) {
            return Err(bad(format!(
                "driver {}, {}: seconds {} is not a duration",
                s.driver, s.phase, s.seconds
            )));
        }
        let key = (s.driver.clone(), s.phase);
        if out.insert(key, s).is_some() {
            return Err(bad("a driver and phase appears twice".to_owned()));
        }
    }
    Ok(out)
}
