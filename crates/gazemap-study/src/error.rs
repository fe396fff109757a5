//! The error type of `gazemap-study` ([`StudyError`]): bad study configurations (with the key
//! and value at fault), data the gaze model cannot use (unknown markers, drivers without
//! frames, too few drivers, degenerate statistics), GP failures and unreadable model files,
//! each carrying what a user needs to find the problem.

use gazemap_formats::Phase;
use gazemap_geometry::GeometryError;
use gazemap_gp::GpError;

/// What can go wrong in the study crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// The study file is not valid TOML.
    #[error("{source_name}: {message}")]
    ConfigSyntax {
        /// The file (or "--config").
        source_name: String,
        /// The TOML parser's message, with line and column.
        message: String,
    },
    /// A key of the study file is unknown or has the wrong type.
    #[error("{source_name}: key `{key}`: {message}")]
    ConfigKey {
        /// The file.
        source_name: String,
        /// Dotted path of the key (`phases.parked.fixation_s.min`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A study parameter has a value outside its range or inconsistent with another.
    #[error("study config: `{key}` = {value}: {reason}")]
    InvalidConfig {
        /// Dotted path of the key.
        key: String,
        /// The offending value.
        value: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// A frame's target is not a marker of the markers file.
    #[error("driver {driver}, {phase}, frame {frame}: target {marker} is not a marker id")]
    UnknownMarker {
        /// Driver id.
        driver: String,
        /// Phase.
        phase: Phase,
        /// Frame index.
        frame: u64,
        /// The unknown id.
        marker: u32,
    },
    /// Normalization statistics need frames with a head pose, and there are none.
    #[error("driver {driver}, {phase}: no frames with a head pose among the {selection} frames")]
    NoFrames {
        /// Driver id.
        driver: String,
        /// Phase.
        phase: Phase,
        /// Which frames were selected ("all", "labelled", "unlabelled").
        selection: &'static str,
    },
    /// A head-pose parameter does not vary, so Eq. 1 would divide by zero.
    #[error(
        "driver {driver}, {phase}: {parameter} does not vary (standard deviation {sd:.3e} over {frames} frames); \
         Eq. 1 cannot scale it"
    )]
    DegenerateStats {
        /// Driver id.
        driver: String,
        /// Phase.
        phase: Phase,
        /// The parameter (`x_m`, `yaw`, …).
        parameter: &'static str,
        /// Its standard deviation.
        sd: f64,
        /// Number of frames it was computed over.
        frames: usize,
    },
    /// Statistics were asked for a driver and phase that had none.
    #[error(
        "driver {driver}, {phase}: no normalization statistics (the driver has no frames in this phase)"
    )]
    UnknownDriver {
        /// Driver id.
        driver: String,
        /// Phase.
        phase: Phase,
    },
    /// A confidence level outside (0, 1).
    #[error("confidence level {level} is not in (0, 1)")]
    InvalidLevel {
        /// The level.
        level: f64,
    },
    /// A gaze-model option out of range.
    #[error("gaze model option `{key}` = {value}: {reason}")]
    InvalidModelOption {
        /// The option.
        key: String,
        /// Its value.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// There are no labelled frames (with a head pose) to train or evaluate on.
    #[error(
        "no labelled frames with a head pose in {what}: the model needs frames whose `target` \
         column names the marker the driver looked at"
    )]
    NoLabelledFrames {
        /// Where ("the frames", "phase parked", …).
        what: String,
    },
    /// Leave-one-driver-out needs at least two drivers in a phase.
    #[error(
        "{phase}: leave-one-driver-out needs at least 2 drivers with labelled frames, found {count} ({drivers})"
    )]
    TooFewDrivers {
        /// Phase.
        phase: Phase,
        /// How many drivers were found.
        count: usize,
        /// Their ids, comma-separated.
        drivers: String,
    },
    /// A driver has frames in one phase of the study but no labelled frames in another.
    #[error(
        "driver {driver} has no labelled frames with a head pose in phase {phase} (the other \
         drivers do); training and testing are in matched phases, so every driver needs both \
         (or evaluate only the phases they all have with --phase)"
    )]
    DriverMissingPhase {
        /// Driver id.
        driver: String,
        /// The phase without frames.
        phase: Phase,
    },
    /// A Gaussian-process fit or prediction failed.
    #[error("{context}: {source}")]
    Gp {
        /// What was being done.
        context: String,
        /// The GP error.
        #[source]
        source: GpError,
    },
    /// A gaze-model file cannot be read.
    #[error("gaze model: {message}")]
    ModelFile {
        /// What is wrong.
        message: String,
    },
    /// A phase the model has no GPs for.
    #[error("the model has no GPs for phase {phase} (it was trained on: {trained})")]
    PhaseNotModelled {
        /// Phase.
        phase: Phase,
        /// The phases it has.
        trained: String,
    },
    /// Rendering a figure failed.
    #[error("rendering the figure: {message}")]
    Figure {
        /// The plotting or encoding error.
        message: String,
    },
    /// A geometric computation failed (a head at a marker's position, a non-finite value).
    #[error("{context}: {source}")]
    Geometry {
        /// What was being computed.
        context: String,
        /// The geometry error.
        #[source]
        source: GeometryError,
    },
    /// A saved driver state (`--driver-state`) cannot be used: wrong schema, another
    /// normalization than the model's, inconsistent contents.
    #[error("driver state: {message}")]
    DriverState {
        /// What is wrong.
        message: String,
    },
    /// A line of `gazemap predict`'s JSON Lines is not a prediction record.
    #[error("line {line}: {message}")]
    PredictionLine {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A line of predictions declares a schema this version does not read (a file of a newer
    /// gazemap, or not predictions at all).
    #[error(
        "line {line}: schema `{found}` is not `{expected}`: the file was written by another \
         version of gazemap (or is not `gazemap predict`'s output); predict again with this one"
    )]
    PredictionSchema {
        /// 1-based line number.
        line: usize,
        /// The schema found.
        found: String,
        /// The schema this version reads.
        expected: &'static str,
    },
    /// The vision pipeline of the video path failed (a detector that cannot be set up, an
    /// invalid rendering or fusion parameter).
    #[error("video path: {context}: {source}")]
    Vision {
        /// What was being done.
        context: String,
        /// The vision error.
        #[source]
        source: gazemap_vision::VisionError,
    },
}

impl StudyError {
    /// True when the error is the user's input (a config or data file): the binary exits with
    /// code 2.
    pub fn is_bad_input(&self) -> bool {
        match self {
            StudyError::ConfigSyntax { .. }
            | StudyError::ConfigKey { .. }
            | StudyError::InvalidConfig { .. }
            | StudyError::UnknownMarker { .. }
            | StudyError::NoFrames { .. }
            | StudyError::DegenerateStats { .. }
            | StudyError::UnknownDriver { .. }
            | StudyError::InvalidLevel { .. }
            | StudyError::InvalidModelOption { .. }
            | StudyError::NoLabelledFrames { .. }
            | StudyError::TooFewDrivers { .. }
            | StudyError::DriverMissingPhase { .. }
            | StudyError::ModelFile { .. }
            | StudyError::PhaseNotModelled { .. }
            | StudyError::DriverState { .. }
            | StudyError::PredictionLine { .. }
            | StudyError::PredictionSchema { .. }
            // A head at a marker's position, or a non-finite pose: the data are at fault.
            | StudyError::Geometry { .. } => true,
            StudyError::Figure { .. } => false,
            StudyError::Vision { source, .. } => source.is_bad_input(),
            // Data the GP cannot use (non-finite, constant, too few) are the input's fault; a
            // failed factorization is not.
            StudyError::Gp { source, .. } => matches!(
                source,
                GpError::NonFiniteInput { .. }
                    | GpError::NonFiniteTarget { .. }
                    | GpError::TooFewPoints { .. }
                    | GpError::ConstantTarget { .. }
                    | GpError::ConstantColumn { .. }
                    | GpError::DuplicatePoints { .. }
            ),
        }
    }
}
