//! `gazemap import openface|mediapipe|generic`: the command-line glue over
//! `gazemap_formats::import` — read another tracker's head poses, convert them to gazemap's
//! `camera_from_head`, write a head-pose frames CSV and print a summary of frames read, missing
//! and rejected.

use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use gazemap_formats::import::generic::{GenericOptions, GenericReader};
use gazemap_formats::import::mediapipe::{FlatLayout, MediaPipeCsvReader, MediaPipeJsonlReader};
use gazemap_formats::import::openface::{OpenFaceOptions, OpenFaceReader};
use gazemap_formats::import::{
    AngleUnit, Axes, Convention, EulerOrder, ImportOptions, LengthUnit, import_frames_file,
    open_input,
};
use gazemap_formats::{check_output, read_labels};

use crate::cmd::args::{PhaseArg, flag_of};
use crate::exit::{BAD_INPUT, UsageError};

/// `gazemap import …`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub command: ImportCommand,
}

/// The trackers `gazemap import` reads.
#[derive(Debug, Subcommand)]
pub enum ImportCommand {
    /// OpenFace 2.x's CSV (pose_Tx..pose_Rz, confidence, success).
    Openface(OpenFaceArgs),
    /// MediaPipe face landmarker's facial transformation matrices (JSON Lines or CSV).
    Mediapipe(MediaPipeArgs),
    /// A 6-DoF CSV (frame, tx, ty, tz, rx, ry, rz) whose convention is declared by flags.
    Generic(GenericArgs),
}

/// What every importer shares: output, labelling, reporting.
#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// The tracker's file (- for standard input).
    #[arg(value_name = "FILE")]
    pub input: PathBuf,
    /// The head-pose frames CSV to write (atomically).
    #[arg(long, value_name = "CSV")]
    pub out: PathBuf,
    /// Driver id written into the CSV (without --labels).
    #[arg(long, default_value_t = ImportOptions::default().driver)]
    pub driver: String,
    /// Study phase written into the CSV (without --labels).
    #[arg(long, value_enum, default_value_t = flag_of(ImportOptions::default().phase).expect("a flag"))]
    pub phase: PhaseArg,
    /// Frames per second for time_s when the file has no time column.
    #[arg(long, value_name = "FPS", default_value_t = ImportOptions::default().fps)]
    pub fps: f64,
    /// A labels CSV of the same video (video_frame, driver, phase, frame, time_s, target;
    /// docs/formats.md): one frame per label, joined on the video frame, with its driver,
    /// phase, time and target; a label whose frame the tracker lacks is written missing.
    #[arg(long, value_name = "LABELS_CSV")]
    pub labels: Option<PathBuf>,
    /// Report at most this many rejected records (the count of the rest is still given).
    #[arg(long, default_value_t = crate::cmd::args::DEFAULT_MAX_ERRORS, value_name = "N")]
    pub max_errors: usize,
}

/// Import OpenFace 2.x's CSV (FeatureExtraction, FaceLandmarkVidMulti).
///
/// Reads frame, face_id, timestamp, confidence, success and pose_Tx..pose_Rz (other columns are
/// ignored) and converts OpenFace's pose (mm, radians, R = Rx·Ry·Rz, camera x right, y down,
/// z forward) to gazemap's camera_from_head (docs/conventions.md, "Head pose from other
/// trackers"). OpenFace numbers frames from 1: frame 1 is video frame 0. Frames with
/// success = 0 or a confidence below --min-confidence are kept as missing = 1, never dropped.
/// The head origin is OpenFace's face-model centre, not the headband's forehead tag.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    gazemap import openface drive_openface.csv --out frames.csv --driver d03 --phase driving\n  \
    gazemap import openface of.csv --labels labels.csv --out frames.csv --min-confidence 0.9")]
pub struct OpenFaceArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Frames whose confidence is below this are missing (OpenFace documents no threshold;
    /// 0.8 is a common choice in its users' analyses).
    #[arg(long, default_value_t = OpenFaceOptions::default().min_confidence, value_name = "C")]
    pub min_confidence: f64,
    /// The face to import from a multi-face file (face_id column).
    #[arg(long, default_value_t = OpenFaceOptions::default().face_id, value_name = "ID")]
    pub face_id: u64,
}

/// The file format of MediaPipe matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MediaPipeFormat {
    /// One JSON object per line: {"frame", "timestamp_ms", "matrix"}.
    Jsonl,
    /// Columns frame, timestamp_ms, m00..m33 (row-major).
    Csv,
}

/// The layout of a flat 16-number matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LayoutArg {
    /// Column after column (MediaPipe's MatrixData, the JavaScript API's Matrix.data).
    ColumnMajor,
    /// Row after row (numpy's flatten()).
    RowMajor,
}

/// Import MediaPipe face landmarker's facial transformation matrices.
///
/// One 4×4 matrix per frame (canonical face model → MediaPipe's metric space: OpenGL camera
/// axes, centimetres, a uniform scale allowed), written by your script as JSON Lines
/// ({"frame": 0, "timestamp_ms": 0.0, "matrix": [[...], [...], [...], [0, 0, 0, 1]]}, or 16
/// numbers, or null for no face) or as CSV (frame, timestamp_ms, m00..m33 row-major; empty
/// fields for no face). Converted to gazemap's camera_from_head (docs/conventions.md). Frames
/// without a face are kept as missing = 1. The head origin is the canonical model's, inside the
/// head about 7.6 cm behind the nose tip.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    gazemap import mediapipe matrices.jsonl --out frames.csv --driver d02\n  \
    gazemap import mediapipe matrices.csv --format csv --labels labels.csv --out frames.csv")]
pub struct MediaPipeArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// The input's format (default: csv for a .csv file, jsonl otherwise).
    #[arg(long, value_enum)]
    pub format: Option<MediaPipeFormat>,
    /// Layout of a JSON matrix given as 16 numbers.
    #[arg(long, value_enum, default_value_t = LayoutArg::ColumnMajor)]
    pub flat_layout: LayoutArg,
}

/// Import a 6-DoF head-pose CSV whose convention you declare.
///
/// Columns: frame, tx, ty, tz (the head's position in your tool's camera frame), rx, ry, rz
/// (angles about that frame's x, y, z axes), and optionally time_s, confidence and missing
/// (0/1); other columns are ignored. The rotation is R = product of the elementary rotations in
/// --euler-order (SciPy's notation: XYZ intrinsic, R = Rx·Ry·Rz; xyz extrinsic, R = Rz·Ry·Rx),
/// mapping your head frame's coordinates to your camera frame's. Axes are given as
/// x-DIR,y-DIR,z-DIR; for the camera, right/left/up/down are in the image and forward is out of
/// the lens; for the head, left/right are the person's and forward is where the nose points.
/// gazemap's own: --euler-order YXZ --angle-unit deg --length-unit m
/// --camera-axes x-right,y-down,z-forward --head-axes x-left,y-down,z-backward.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    gazemap import generic poses.csv --out frames.csv --euler-order XYZ --angle-unit deg \\\n      \
    --length-unit mm --camera-axes x-right,y-down,z-forward --head-axes x-left,y-down,z-backward\n  \
    gazemap import generic unity.csv --out frames.csv --euler-order zxy --angle-unit deg \\\n      \
    --length-unit m --camera-axes x-right,y-up,z-forward --head-axes x-right,y-up,z-forward")]
pub struct GenericArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Euler order: XYZ, YXZ, ZYX, … (intrinsic) or xyz, zyx, … (extrinsic).
    #[arg(long, value_name = "ORDER", value_parser = parse_from_str::<EulerOrder>)]
    pub euler_order: EulerOrder,
    /// Unit of rx, ry, rz: deg or rad.
    #[arg(long, value_name = "UNIT", value_parser = parse_from_str::<AngleUnit>)]
    pub angle_unit: AngleUnit,
    /// Unit of tx, ty, tz: m, cm or mm.
    #[arg(long, value_name = "UNIT", value_parser = parse_from_str::<LengthUnit>)]
    pub length_unit: LengthUnit,
    /// Axes of your camera frame, e.g. x-right,y-down,z-forward (OpenCV) or
    /// x-right,y-up,z-backward (OpenGL).
    #[arg(long, value_name = "AXES", value_parser = parse_from_str::<Axes>)]
    pub camera_axes: Axes,
    /// Axes of your head frame, e.g. x-left,y-down,z-backward (gazemap, OpenFace) or
    /// x-left,y-up,z-forward (MediaPipe).
    #[arg(long, value_name = "AXES", value_parser = parse_from_str::<Axes>)]
    pub head_axes: Axes,
    /// With a confidence column: frames below this are missing.
    #[arg(long, value_name = "C")]
    pub min_confidence: Option<f64>,
}

fn parse_from_str<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse()
}

/// Runs `gazemap import`.
pub fn import(args: &ImportArgs) -> anyhow::Result<ExitCode> {
    let common = match &args.command {
        ImportCommand::Openface(a) => &a.common,
        ImportCommand::Mediapipe(a) => &a.common,
        ImportCommand::Generic(a) => &a.common,
    };
    if !(common.fps.is_finite() && common.fps > 0.0) {
        return Err(UsageError(format!(
            "--fps must be a positive number, not {}",
            common.fps
        ))
        .into());
    }
    let mut inputs: Vec<&Path> = vec![&common.input];
    if let Some(l) = &common.labels {
        inputs.push(l);
    }
    check_output(&common.out, &inputs)?;
    let labels = match &common.labels {
        Some(path) => {
            let file = read_labels(path).context("reading --labels")?;
            if !file.skipped.is_empty() {
                for e in file.skipped.iter().take(common.max_errors) {
                    eprintln!("error: {e}");
                }
                return Err(UsageError(format!(
                    "{}: {} malformed label record(s); fix the labels file so no frame is shifted",
                    path.display(),
                    file.skipped.len()
                ))
                .into());
            }
            Some(file.labels)
        }
        None => None,
    };
    let options = ImportOptions {
        driver: common.driver.clone(),
        phase: common.phase.into(),
        fps: common.fps,
        labels,
    };
    let started = Instant::now();
    let input = open_input(&common.input)?;
    let path = common.input.as_path();
    let (outcome, convention) = match &args.command {
        ImportCommand::Openface(a) => {
            if !a.min_confidence.is_finite() {
                return Err(UsageError("--min-confidence must be a number".into()).into());
            }
            let reader = OpenFaceReader::new(
                path,
                input,
                OpenFaceOptions {
                    min_confidence: a.min_confidence,
                    face_id: a.face_id,
                },
            )?;
            (
                import_frames_file(reader, &options, &common.out)?,
                gazemap_formats::import::openface::OPENFACE_CONVENTION.to_string(),
            )
        }
        ImportCommand::Mediapipe(a) => {
            let format = a.format.unwrap_or_else(|| {
                if path
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
                {
                    MediaPipeFormat::Csv
                } else {
                    MediaPipeFormat::Jsonl
                }
            });
            let outcome = match format {
                MediaPipeFormat::Csv => import_frames_file(
                    MediaPipeCsvReader::new(path, input)?,
                    &options,
                    &common.out,
                )?,
                MediaPipeFormat::Jsonl => {
                    let layout = match a.flat_layout {
                        LayoutArg::ColumnMajor => FlatLayout::ColumnMajor,
                        LayoutArg::RowMajor => FlatLayout::RowMajor,
                    };
                    import_frames_file(
                        MediaPipeJsonlReader::new(path, BufReader::new(input), layout),
                        &options,
                        &common.out,
                    )?
                }
            };
            (
                outcome,
                "MediaPipe metric space (cm, OpenGL axes, canonical face model)".to_owned(),
            )
        }
        ImportCommand::Generic(a) => {
            let convention = Convention {
                euler: a.euler_order,
                angle_unit: a.angle_unit,
                length_unit: a.length_unit,
                camera_axes: a.camera_axes,
                head_axes: a.head_axes,
            };
            convention.check().map_err(UsageError)?;
            let reader = GenericReader::new(
                path,
                input,
                GenericOptions {
                    convention,
                    min_confidence: a.min_confidence,
                },
            )?;
            (
                import_frames_file(reader, &options, &common.out)?,
                convention.to_string(),
            )
        }
    };
    let elapsed = started.elapsed().as_secs_f64();

    let mut stderr = std::io::stderr().lock();
    for e in outcome.errors.iter().take(common.max_errors) {
        writeln!(stderr, "error: {e}")?;
    }
    if outcome.errors.len() > common.max_errors {
        writeln!(
            stderr,
            "… and {} more rejected record(s)",
            outcome.errors.len() - common.max_errors
        )?;
    }
    let s = &outcome.summary;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "convention: {convention}")?;
    writeln!(
        stdout,
        "read {} records, converted and written in {elapsed:.2} s: {} frames written, {} with a head pose, {} missing \
         ({} tracker failures, {} below the confidence threshold, {} from rejected records or unmatched labels)",
        s.read,
        s.written,
        s.with_pose,
        s.missing(),
        s.failed,
        s.low_confidence,
        s.missing().saturating_sub(s.failed + s.low_confidence),
    )?;
    writeln!(stdout, "rejected (malformed) records: {}", s.rejected)?;
    if s.other_faces > 0 {
        writeln!(stdout, "records of other faces ignored: {}", s.other_faces)?;
    }
    if s.duplicates > 0 {
        writeln!(
            stdout,
            "records repeating a frame (first kept): {}",
            s.duplicates
        )?;
    }
    if common.labels.is_some() {
        writeln!(
            stdout,
            "labels: {} tracker frames without a label (not written), {} labels without a tracker frame (written missing)",
            s.unlabelled, s.labels_without_frame
        )?;
    }
    writeln!(stdout, "wrote {}", common.out.display())?;
    Ok(if s.rejected > 0 {
        ExitCode::from(BAD_INPUT)
    } else {
        ExitCode::SUCCESS
    })
}
