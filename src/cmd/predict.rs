//! `gazemap predict`: the gaze distribution of every frame of a head-pose stream, as JSON Lines
//! (docs/formats.md). Reads the model and the frames through `gazemap-formats`, feeds the
//! library's stream predictor (`gazemap_study::stream`) record by record, writes its records as
//! they come (atomically into a file, or to standard output), and with `--out-dir` runs many
//! recordings through `batch`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::ValueEnum;
use gazemap_formats::{FormatError, FramesReader, read_frames, write_text_atomic};
use gazemap_study::driver_state::{CalibrationSegment, states_from_json, states_to_json};
use gazemap_study::normalize::group_stats;
use gazemap_study::pose_norm::{DEFAULT_WARMUP_S, PoseNormalization};
use gazemap_study::stream::{DEFAULT_WARMUP, Outcome, PredictedFrame, ValidPredictOptions};
use gazemap_study::{
    GazeModel, Normalization, PredictOptions, StreamPredictor, StreamSetup, StudyError,
};

use crate::cmd::args::{RegionArg, flag_of};
use crate::cmd::study::{PoseNormArg, report_skipped};
use crate::exit::UsageError;

/// Predict the gaze distribution of every frame of a head-pose stream, as JSON Lines.
///
/// Reads a head-pose frames CSV from FILE or `-` (standard input) and writes one JSON object
/// per frame, in order: driver, phase, frame, time_s, missing; for frames with a pose, the
/// predicted mean θ, φ and standard deviations (degrees, in the model's angle space, named by
/// "space"), the confidence region (kind, level, semi-axes), its solid angle (steradians and
/// share of the sphere) and the mean direction in the driver-camera frame ("gaze_camera").
/// Frames without a head pose give {"missing": true}. Malformed records are reported on stderr
/// and skipped.
///
/// Normalization (Eq. 1, per driver and phase, docs/model.md):
///   --normalization running (default, for live streams): the mean and standard deviation of
///     the driver's frames seen so far. The first --warmup frames of each driver and phase
///     are held back until the statistics exist, predicted with the statistics of the
///     warm-up, then every frame is predicted as it arrives, with the statistics up to it.
///   --normalization whole (for recordings): reads the whole input first (a file or standard
///     input, buffered), computes each driver's and phase's statistics over all of it exactly
///     as `train` and `evaluate` do, then predicts every frame, in input order. A driver then
///     gets the inputs the evaluation gives them as a held-out driver. Nothing is written
///     before the input ends.
///
/// Location and scale (--pose-normalization; default: the model's, set by `train
/// --pose-normalization`; docs/model.md, "Normalization on a real drive"):
///   eq1: Eq. 1 with the statistics above (the paper).
///   calibration: Eq. 1's statistics from a calibration segment: --calibration CSV (e.g. the
///     driver's protocol recording; the driver is calibrated from the first frame) or
///     --calibration-frames START:END of the input, or --calibration-column (the frames the
///     input marks in its `calibration` column; docs/formats.md): held back until the
///     segment ends.
///   road-anchored: the driver's road-ahead pose (robust mode of the head's yaw/pitch) and
///     the training drivers' pooled spread; offset: the pose minus the road-ahead pose. Both
///     predict from the first frame with the road pose found so far; in running mode a
///     driver is "calibrating" for the first --warmup-s seconds of driving.
/// Every record says "calibrating": true or false. --driver-state FILE loads each driver's
/// state if the file exists and saves every driver's at the end, so a known driver starts
/// calibrated.
///
/// Examples:
///   gazemap predict --model gaze.model --frames drive.csv --out gaze.jsonl
///   gazemap predict --model gaze.model --frames drive.csv --normalization whole --out gaze.jsonl
///   tail -f live.csv | gazemap predict --model gaze.model --frames - --out -
///   gazemap predict --model road.model --frames drive.csv --driver-state drivers.json --out g.jsonl
///   gazemap predict --model gaze.model --frames drive.csv --pose-normalization calibration \
///     --calibration protocol.csv --out gaze.jsonl
///   gazemap predict --model gaze.model --frames 'fleet/*.csv' --out-dir gaze/
///   tail -f live.csv | gazemap predict --model gaze.model --markers car.json --frames - --out -
///
/// Zone filtering (--markers and/or --zones, docs/attention.md): every record gains
/// "attention": the zone masses of the frame's prediction ("p_frame"), the causal HMM
/// filter's zone probabilities ("p", "zone") and the AttenD buffer ("buffer_s", and
/// "buffer_empty" when an empty-buffer spell ended with the frame), per driver and phase, as
/// the frames arrive (schema: docs/formats.md). Glances and the rating-style events are
/// `gazemap attend`'s. A recording whose time does not increase is an error (exit 2).
///
/// Many recordings: several --frames inputs (or quoted glob patterns) with --out-dir write
/// DIR/NAME.jsonl per input (NAME: the input's file stem, with parent directories added where
/// two inputs share one), in parallel with one progress bar; an input that fails is reported
/// and the others go on. Exit code 0 when all succeeded, 2 when any failed on bad input or
/// skipped records, else 1.
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct PredictArgs {
    /// Model written by `gazemap train`.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Head-pose frames CSV, or `-` for standard input; with --out-dir, several CSVs or glob
    /// patterns (quoted).
    #[arg(long, value_name = "CSV|-", num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
    /// JSON Lines output, or `-` for standard output (one input).
    #[arg(
        long,
        value_name = "FILE|-",
        default_value = "-",
        conflicts_with = "out_dir"
    )]
    pub out: PathBuf,
    /// The directory of the outputs, one NAME.jsonl per input (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Level of the confidence region.
    #[arg(long, default_value_t = PredictOptions::default().level)]
    pub level: f64,
    /// Region definition.
    #[arg(long, value_enum, default_value_t = flag_of(PredictOptions::default().region).expect("a flag"))]
    pub region: RegionArg,
    /// Statistics of the normalization: running (frames so far) or whole (the whole input).
    #[arg(long, value_enum, default_value_t = NormalizationArg::of(PredictOptions::default().normalization))]
    pub normalization: NormalizationArg,
    /// --normalization running: statistics frames with a pose per driver and phase before the
    /// statistics are used.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_WARMUP)]
    pub warmup: usize,
    /// Location and scale of the head pose (default: the model's). A model trained with eq1
    /// or calibration takes either; road-anchored and offset models only their own.
    #[arg(long, value_enum)]
    pub pose_normalization: Option<PoseNormArg>,
    /// Road-anchored and offset: seconds of driving (frames with a pose) after which a
    /// driver's road-ahead pose is no longer "calibrating"; frames are predicted from the
    /// first one with the road pose found so far.
    #[arg(long, value_name = "S", default_value_t = DEFAULT_WARMUP_S)]
    pub warmup_s: f64,
    /// Calibration: a frames CSV (e.g. each driver's protocol recording) whose frames give
    /// each driver's and phase's statistics, used from the first frame of the input.
    #[arg(long, value_name = "CSV")]
    pub calibration: Option<PathBuf>,
    /// Calibration: the frames START:END (END excluded) of each driver and phase of the input
    /// are its calibration segment; their frames are held back until it ends (flagged
    /// "calibrating"), every later frame uses its statistics.
    #[arg(long, value_name = "START:END", value_parser = parse_frame_range)]
    pub calibration_frames: Option<(u64, u64)>,
    /// Calibration: the frames marked 1 in the input's optional `calibration` column are each
    /// driver's and phase's calibration segment (e.g. an announced calibration period); the
    /// driver's frames are held back until its first unmarked frame after the segment.
    #[arg(long)]
    pub calibration_column: bool,
    /// Per-driver normalization state (JSON, docs/formats.md): read at the start if the file
    /// exists (a known driver is then calibrated from the first frame), written at the end
    /// with every driver seen.
    #[arg(long, value_name = "FILE")]
    pub driver_state: Option<PathBuf>,
    /// Zone filtering: the markers JSON whose cells, merged by group, are the zones (and the
    /// cells of --zones' marker zones). Each record gains "attention".
    #[arg(long, value_name = "JSON")]
    pub markers: Option<PathBuf>,
    /// Zone filtering with the zones of a zones file (gazemap.zones/1, docs/formats.md)
    /// instead of the markers' groups. Each record gains "attention".
    #[arg(long, value_name = "JSON")]
    pub zones: Option<PathBuf>,
}

/// `--calibration-frames START:END`.
fn parse_frame_range(s: &str) -> Result<(u64, u64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?} is not START:END"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u64>()
            .map_err(|_| format!("{v:?} is not a frame number"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a >= b {
        return Err(format!("{s:?}: END must be greater than START"));
    }
    Ok((a, b))
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum NormalizationArg {
    /// Running statistics of the frames seen so far, after a warm-up (live streams).
    Running,
    /// Statistics of the whole input, as training and evaluation (recordings; buffers the input).
    Whole,
}

impl NormalizationArg {
    /// The flag naming a library normalization (its warm-up has its own flag).
    fn of(n: Normalization) -> Self {
        match n {
            Normalization::Running { .. } => NormalizationArg::Running,
            Normalization::Whole => NormalizationArg::Whole,
        }
    }
}

/// The normalization setup of `gazemap predict`: the method, the warm-up, the calibration
/// sources and the saved driver states.
fn predict_setup(args: &PredictArgs, model: &GazeModel) -> anyhow::Result<StreamSetup> {
    let method = args
        .pose_normalization
        .map_or(model.pose_normalization(), PoseNormalization::from);
    let sources = usize::from(args.calibration.is_some())
        + usize::from(args.calibration_frames.is_some())
        + usize::from(args.calibration_column);
    if sources > 0 && method != PoseNormalization::Calibration {
        return Err(UsageError(format!(
            "--calibration, --calibration-frames and --calibration-column belong to \
             --pose-normalization calibration (this prediction uses {})",
            method.as_str()
        ))
        .into());
    }
    if sources > 1 {
        return Err(UsageError(
            "give one of --calibration, --calibration-frames, --calibration-column".to_owned(),
        )
        .into());
    }
    let segment = match (args.calibration_frames, args.calibration_column) {
        (Some((start, end)), _) => Some(CalibrationSegment::Frames { start, end }),
        (None, true) => Some(CalibrationSegment::Column),
        (None, false) => None,
    };
    let mut setup = StreamSetup {
        method: Some(method),
        warmup_s: args.warmup_s,
        calibration_segment: segment,
        keep_states: args.driver_state.is_some(),
        ..StreamSetup::default()
    };
    if let Some(path) = &args.calibration {
        let file = read_frames(path, None)?;
        report_skipped(&file.skipped);
        for ((driver, phase), s) in group_stats(file.records.iter(), model.params().normalization) {
            let s = s.map_err(|e| UsageError(format!("--calibration {}: {e}", path.display())))?;
            setup.calibration.insert((driver, phase), s);
        }
    }
    if let Some(path) = &args.driver_state
        && path.exists()
    {
        let text = gazemap_formats::read_bytes(path)?;
        let text = String::from_utf8(text)
            .map_err(|_| UsageError(format!("--driver-state {}: not UTF-8", path.display())))?;
        setup.states = states_from_json(&text, method)
            .map_err(|e| UsageError(format!("--driver-state {}: {e}", path.display())))?;
    }
    Ok(setup)
}

/// Runs `gazemap predict`: reads the frames, feeds them to the library's stream predictor and
/// writes its records.
pub fn predict(args: &PredictArgs) -> anyhow::Result<ExitCode> {
    let single = match (&args.out_dir, args.frames.as_slice()) {
        (None, [frames]) => {
            let mut inputs: Vec<&Path> = vec![&args.model, frames];
            inputs.extend(args.calibration.as_deref());
            inputs.extend(args.driver_state.as_deref());
            inputs.extend(args.markers.as_deref());
            inputs.extend(args.zones.as_deref());
            gazemap_formats::check_output(&args.out, &inputs)?;
            Some(frames)
        }
        (None, many) => {
            return Err(UsageError(format!(
                "{} inputs given with --out: give one input with --out, or several with --out-dir",
                many.len()
            ))
            .into());
        }
        (Some(_), _) => None,
    };
    let options = PredictOptions {
        region: args.region.kind(),
        level: args.level,
        normalization: match args.normalization {
            NormalizationArg::Running => Normalization::Running {
                warmup: args.warmup,
            },
            NormalizationArg::Whole => Normalization::Whole,
        },
    }
    .check()
    .map_err(|e| {
        UsageError(match e {
            StudyError::InvalidLevel { level } => format!("--level {level} must be in (0, 1)"),
            StudyError::InvalidModelOption { value, reason, .. } => {
                format!("--warmup {value} {reason}")
            }
            other => other.to_string(),
        })
    })?;
    let bytes = gazemap_formats::read_bytes(&args.model)?;
    let model = GazeModel::from_bytes(&bytes)
        .with_context(|| format!("reading the model {}", args.model.display()))?;
    let setup = predict_setup(args, &model)?;
    let zones = (args.markers.is_some() || args.zones.is_some())
        .then(|| crate::cmd::attend::load_zones(args.zones.as_deref(), args.markers.as_deref()))
        .transpose()?;
    let zones = zones.as_ref();
    let Some(frames) = single else {
        let out_dir = args.out_dir.as_ref().expect("the batch mode has --out-dir");
        if args.driver_state.is_some() {
            return Err(UsageError(
                "--driver-state holds the drivers of one recording: give it with one input and --out"
                    .to_owned(),
            )
            .into());
        }
        let mut shared: Vec<&Path> = vec![&args.model];
        shared.extend(args.calibration.as_deref());
        shared.extend(args.markers.as_deref());
        shared.extend(args.zones.as_deref());
        let jobs = crate::cmd::batch::plan(&args.frames, out_dir, "jsonl", &shared)?;
        return Ok(crate::cmd::batch::run_all(
            "predict",
            &jobs,
            "frames",
            |job, tick| {
                let label = format!("{}: ", job.input.display());
                let run = Run {
                    model: &model,
                    options,
                    setup: setup.clone(),
                    driver_state: None,
                    zones,
                };
                let (n, skipped) = predict_one(run, &job.input, &job.output, &label)?;
                tick(n as u64);
                Ok(crate::cmd::batch::Done {
                    code: if skipped == 0 {
                        0
                    } else {
                        crate::exit::BAD_INPUT
                    },
                    summary: format!("predicted {n} frames, skipped {skipped} malformed records"),
                })
            },
        ));
    };
    let stdin_name = Path::new("-");
    if args.out != stdin_name {
        let run = Run {
            model: &model,
            options,
            setup,
            driver_state: args.driver_state.as_deref(),
            zones,
        };
        let (n, skipped) = predict_one(run, frames, &args.out, "")?;
        writeln!(
            std::io::stderr().lock(),
            "predicted {n} frames; wrote {}",
            args.out.display()
        )?;
        return Ok(if skipped == 0 {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(crate::exit::BAD_INPUT)
        });
    }
    // Standard output is line-buffered: one write per record, at camera rate.
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    let run = Run {
        model: &model,
        options,
        setup,
        driver_state: args.driver_state.as_deref(),
        zones,
    };
    let skipped = predict_stream(run, frames, &mut lock, "")?.1;
    // Every good record is written; a skipped one makes the run exit 2 all the same, so a
    // batch script notices (the rule of every command that reads a stream of records).
    Ok(if skipped == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(crate::exit::BAD_INPUT)
    })
}

/// Appends a predicted frame's record with the zone filtering's "attention" object added (the
/// record's keys unchanged, "attention" last), and a newline, to `line`.
fn with_attention(
    a: &mut gazemap_attention::RunningAttention<'_>,
    f: &PredictedFrame,
    line: &mut Vec<u8>,
) -> anyhow::Result<()> {
    let prediction = match &f.outcome {
        Outcome::Predicted(p) => Some(gazemap_attention::Prediction {
            gaussian: gazemap_attention::AngleGaussian::of_prediction(p),
            frame: &p.target_frame,
            head_camera: nalgebra::Point3::from(p.pose.position_m),
        }),
        _ => None,
    };
    let r = a.push(&f.driver, f.phase, f.frame, f.time_s, prediction)?;
    f.write_json(line);
    let close = line.pop();
    debug_assert_eq!(close, Some(b'}'), "a record is a JSON object");
    if line.last() != Some(&b'{') {
        line.push(b',');
    }
    line.extend_from_slice(b"\"attention\":");
    r.write_json(line);
    line.extend_from_slice(b"}\n");
    Ok(())
}

/// Predicts the frames of `frames` (a file, or `-` for standard input) into the file `out`
/// (atomically: a failed run leaves no file), and saves the driver states to `driver_state`
/// when given. Returns (frames written, records skipped).
fn predict_one(
    run: Run<'_>,
    frames: &Path,
    out: &Path,
    label: &str,
) -> anyhow::Result<(usize, usize)> {
    gazemap_formats::write_atomic_with(out, |w| predict_stream(run, frames, w, label))
}

/// What one prediction run over an input uses: the model, the options, the stream's setup,
/// where to save the driver states, and the zones to filter (if any).
struct Run<'a> {
    model: &'a GazeModel,
    options: ValidPredictOptions,
    setup: StreamSetup,
    driver_state: Option<&'a Path>,
    zones: Option<&'a gazemap_attention::ZoneSet>,
}

/// Predicts the frames of `frames` (a file, or `-` for standard input) into `out`, one JSON
/// line per frame, flushed after each batch, and saves the driver states to `driver_state`
/// when given; with `zones`, each record gains the zone filtering's "attention". Returns
/// (frames written, records skipped).
fn predict_stream(
    run: Run<'_>,
    frames: &Path,
    out: &mut dyn Write,
    label: &str,
) -> anyhow::Result<(usize, usize)> {
    let Run {
        model,
        options,
        setup,
        driver_state,
        zones,
    } = run;
    let stdin_name = Path::new("-");
    let input: Box<dyn std::io::Read> = if frames == stdin_name {
        Box::new(std::io::stdin().lock())
    } else {
        Box::new(gazemap_formats::open_input(frames)?)
    };
    let reader = FramesReader::from_reader(frames, std::io::BufReader::new(input))?;
    let whole = matches!(options.options().normalization, Normalization::Whole);
    {
        let mut predictor = StreamPredictor::with_setup(model, options, setup)
            .map_err(|e| UsageError(e.to_string()))?;
        let mut written = 0usize;
        let mut skipped = 0usize;
        // Frames written without a prediction, by reason (a driver and phase whose statistics
        // are degenerate, say): each record carries its reason, the summary says it once.
        let mut unpredicted: BTreeMap<String, usize> = BTreeMap::new();
        let hmm = zones
            .map(|z| gazemap_attention::ZoneHmm::new(z, &gazemap_attention::HmmParams::default()));
        let mut attention = match (zones, &hmm) {
            (Some(z), Some(h)) => Some(gazemap_attention::RunningAttention::new(
                z,
                h,
                gazemap_attention::EventParams::default(),
            )?),
            _ => None,
        };
        // One record's line (reused: no allocation per record).
        let mut line = Vec::new();
        let mut emit = |out: &mut dyn Write, frames: Vec<PredictedFrame>| -> anyhow::Result<()> {
            if frames.is_empty() {
                return Ok(());
            }
            for f in &frames {
                line.clear();
                match attention.as_mut() {
                    None => {
                        f.write_json(&mut line);
                        line.push(b'\n');
                    }
                    Some(a) => with_attention(a, f, &mut line)?,
                }
                out.write_all(&line)?;
                if let Outcome::NoStatistics { reason } = &f.outcome {
                    *unpredicted.entry(reason.clone()).or_default() += 1;
                }
            }
            written += frames.len();
            out.flush()?;
            Ok(())
        };
        for item in reader {
            let r = match item {
                Ok(r) => r,
                Err(e @ FormatError::Io { .. }) => return Err(e.into()),
                Err(e) => {
                    skipped += 1;
                    let _ = writeln!(std::io::stderr().lock(), "{label}warning: skipped: {e}");
                    continue;
                }
            };
            emit(out, predictor.push(r)?)?;
        }
        let (last, states) = predictor.finish_with_states()?;
        emit(out, last)?;
        if let Some(path) = driver_state {
            write_text_atomic(path, &states_to_json(&states))?;
        }
        // In running mode the first frames of every driver wait for the warm-up (documented);
        // with whole-input statistics a frame without a prediction is worth a warning.
        if whole {
            for (reason, n) in &unpredicted {
                let _ = writeln!(
                    std::io::stderr().lock(),
                    "{label}warning: {n} frames written without a prediction: {reason}"
                );
            }
        }
        if skipped > 0 {
            let _ = writeln!(
                std::io::stderr().lock(),
                "{label}warning: skipped {skipped} malformed records"
            );
        }
        Ok((written, skipped))
    }
}
