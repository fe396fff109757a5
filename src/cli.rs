//! The command-line interface definition (clap derive), kept apart from what the commands do.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// Probabilistic driver gaze from head pose.
///
/// gazemap estimates where a driver is looking, as a probability map, from the position and
/// orientation of the driver's head (following "Probabilistic Estimation of the Driver's Gaze
/// from Head Orientation and Position"). Conventions (frames, angles, pixels) are in
/// docs/conventions.md; file formats in docs/formats.md.
///
/// Exit codes: 0 success, 1 failure, 2 bad input or usage.
#[derive(Debug, Parser)]
#[command(name = "gazemap", version, about, long_about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Validate gazemap files (head-pose frames, markers, camera, headband).
    Formats(FormatsArgs),
    /// Gaussian-process regression on CSV columns (fit a model, predict with it).
    Gpr(crate::cmd::gpr::GprArgs),
    Demo(crate::cmd::study::DemoArgs),
    Simulate(crate::cmd::simulate::SimulateArgs),
    Evaluate(crate::cmd::study::EvaluateArgs),
    Train(crate::cmd::study::TrainArgs),
    Predict(crate::cmd::predict::PredictArgs),
    Attend(crate::cmd::attend::AttendArgs),
    EvaluateAttention(crate::cmd::attend_eval::EvaluateAttentionArgs),
    Render(crate::cmd::render::RenderArgs),
    /// Detect AprilTags (tag36h11) in images; with a camera, each tag's pose.
    Tags(crate::cmd::vision::TagsArgs),
    /// Estimate the head pose of every frame from the AprilTag headband.
    Headpose(crate::cmd::vision::HeadposeArgs),
    /// Measure the markers (or a headband's layout) from photos of AprilTags.
    Calibrate(crate::cmd::calibrate::CalibrateArgs),
    /// Import head poses from camera-based trackers (OpenFace, MediaPipe, a declared 6-DoF CSV).
    Import(crate::cmd::import::ImportArgs),
}

#[derive(Debug, Args)]
pub struct FormatsArgs {
    #[command(subcommand)]
    pub command: FormatsCommand,
}

#[derive(Debug, Subcommand)]
pub enum FormatsCommand {
    /// Check that files are valid and say what they hold.
    ///
    /// A .csv file is read as head-pose frames; a .json file by its "schema" key (markers,
    /// camera or headband). Every problem is reported with file, line and column; the exit code
    /// is 2 if any file has a problem.
    ///
    /// Examples:
    ///   gazemap formats check examples/*.json examples/headpose.csv
    ///   gazemap formats check drive.csv --markers car.json
    #[command(verbatim_doc_comment)]
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Files to check.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,

    /// A markers file: also reject frames whose target is not one of its markers.
    #[arg(long, value_name = "MARKERS_JSON")]
    pub markers: Option<PathBuf>,

    /// Report at most this many problems per file (the count of the rest is still given).
    #[arg(long, default_value_t = crate::cmd::args::DEFAULT_MAX_ERRORS, value_name = "N")]
    pub max_errors: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
