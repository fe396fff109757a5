//! The error type of the attention crate.

use gazemap_formats::Phase;

/// What can go wrong in the attention layer. Every variant carries what a user needs to find
/// the problem (zone names, marker ids, driver, frame, times).
#[derive(Debug, thiserror::Error)]
pub enum AttentionError {
    /// A zone names a marker the markers file does not have.
    #[error("zone {zone:?} names marker {marker}, which is not in the markers file (ids: {known})")]
    UnknownMarker {
        /// The zone.
        zone: String,
        /// The marker id.
        marker: u32,
        /// The ids the markers file has.
        known: String,
    },
    /// Two zones claim the same directions.
    #[error("zones {first:?} and {second:?} overlap ({detail})")]
    Overlap {
        /// One zone.
        first: String,
        /// The other.
        second: String,
        /// Where (a marker, or a direction in degrees).
        detail: String,
    },
    /// Some directions are in no zone and there is no "elsewhere".
    #[error(
        "the zones leave directions unassigned: {detail}; set \"elsewhere\": true or extend the zones"
    )]
    Unassigned {
        /// Which directions (a marker's cell, a direction in degrees, the cut-off).
        detail: String,
    },
    /// Zones need markers but none were given.
    #[error("zone {zone:?} is made of marker cells: give the markers file (--markers)")]
    MarkersNeeded {
        /// The zone.
        zone: String,
    },
    /// A recording's time goes backwards or stands still.
    #[error(
        "driver {driver}, {phase}, frame {frame}: time {time_s} s is not after the previous frame's {previous_s} s (time must increase)"
    )]
    TimeNotIncreasing {
        /// Driver.
        driver: String,
        /// Phase.
        phase: Phase,
        /// Frame index.
        frame: u64,
        /// Its time.
        time_s: f64,
        /// The previous frame's time.
        previous_s: f64,
    },
    /// A frame has no usable timestamp.
    #[error("driver {driver}, {phase}, frame {frame}: no timestamp (time_s {time_s})")]
    NoTimestamp {
        /// Driver.
        driver: String,
        /// Phase.
        phase: Phase,
        /// Frame index.
        frame: u64,
        /// The value found.
        time_s: f64,
    },
    /// A frame of a drive has no row in the truth file.
    #[error(
        "driver {driver}, {phase}, frame {frame}: the truth file has no row for this frame (every frame of a drive needs one)"
    )]
    MissingTruth {
        /// Driver.
        driver: String,
        /// Phase.
        phase: Phase,
        /// Frame index.
        frame: u64,
    },
    /// A parameter is out of range.
    #[error("attention parameter `{key}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        key: String,
        /// Its value.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// The study layer (simulator, gaze model) failed.
    #[error("{context}: {source}")]
    Study {
        /// What was being done.
        context: String,
        /// The error.
        #[source]
        source: Box<gazemap_study::StudyError>,
    },
    /// Drawing the timeline failed.
    #[error("drawing the timeline: {message}")]
    Figure {
        /// The backend's message.
        message: String,
    },
}

impl AttentionError {
    /// Whether the error is about the input (zones, frames, parameters: exit code 2) rather
    /// than a failure of the program.
    pub fn is_bad_input(&self) -> bool {
        match self {
            AttentionError::Figure { .. } => false,
            AttentionError::Study { source, .. } => source.is_bad_input(),
            _ => true,
        }
    }
}
