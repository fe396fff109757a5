//! `gazemap attend`: zone probabilities, glances, distraction events and their summary for a
//! head-pose stream or recording, through the gaze model (`gazemap-study`) and the attention
//! layer (`gazemap-attention`); this module reads the inputs and writes the outputs.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::ValueEnum;
use gazemap_attention::output::{
    event_json, frame_csv, frame_json, frames_csv_header, glance_json, stream_frame_json, summary,
    summary_markdown,
};
use gazemap_attention::timeline::timeline_png;
use gazemap_attention::{
    AttentionParams, EventParams, MassWorkspace, RecordingAttention, RecordingInput,
    StreamAttention, ZoneHmm, ZoneSet, analyse,
};
use gazemap_formats::{
    FormatError, FrameRecord, FramesReader, MarkerSet, Phase, ZonesFile, check_output,
    write_bytes_atomic, write_text_atomic, write_together,
};
use gazemap_study::stream::PredictedFrame;
use gazemap_study::{GazeModel, Normalization, PredictOptions, RegionKind, StreamPredictor};
use rayon::prelude::*;

use crate::exit::UsageError;

/// Where the driver's attention goes: zone probabilities, glances and distraction events.
///
/// Predicts the gaze distribution of every frame with the model (as `gazemap predict`),
/// integrates it over the zones (areas of interest: the markers' cells merged by group into
/// forward road, each mirror, instrument cluster, infotainment, side windows, gear/lap and
/// elsewhere, or the zones of --zones), filters the zone sequence with a hidden Markov model
/// (dwell times from the glance literature), and finds glances (ISO 15007) and distraction
/// events: the AttenD 2 s buffer, long distractions (≥ 3 s away from the road) and visual
/// attention time sharing (≥ 10 s away within 30 s). Method and sources: docs/attention.md;
/// file schemas: docs/formats.md.
///
/// --mode offline (default, for recordings): the model's whole-input normalization, the
///   forward–backward smoother, and --samples posterior zone paths for the probability of
///   each glance and event and the uncertainty of counts and durations.
/// --mode stream (live): running normalization and the causal filter; each frame's record
///   is written as soon as it is predicted (with --out -), glances and events at the end.
///
/// Writes, in DIR: frames.jsonl (or frames.csv with --format csv: per frame the zone
/// probabilities, the decoded zone and the AttenD buffer), glances.jsonl, events.jsonl,
/// summary.json, summary.md and timeline_<driver>_<phase>.png. With --out -, JSON Lines on
/// standard output, each with a "type" (frame, glance, event, summary).
///
/// Examples:
///   gazemap attend --model gaze.model --markers car.json --frames drive.csv --out attention
///   gazemap attend --model gaze.model --markers car.json --zones zones.json --frames drive.csv --out att
///   tail -f live.csv | gazemap attend --model gaze.model --markers car.json --frames - --mode stream --out -
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct AttendArgs {
    /// Model written by `gazemap train`.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Head-pose frames CSV, or `-` for standard input.
    #[arg(long, value_name = "CSV|-")]
    pub frames: PathBuf,
    /// Markers JSON: the cells of the default zones and of the zones file's marker zones.
    #[arg(long, value_name = "JSON")]
    pub markers: Option<PathBuf>,
    /// Zones file (gazemap.zones/1, docs/formats.md); default: the markers' groups.
    #[arg(long, value_name = "JSON")]
    pub zones: Option<PathBuf>,
    /// offline (smoother, sampled paths) or stream (causal filter, running normalization).
    #[arg(long, value_enum, default_value_t = AttendMode::default())]
    pub mode: AttendMode,
    /// Output directory, or `-` for JSON Lines on standard output.
    #[arg(long, value_name = "DIR|-")]
    pub out: PathBuf,
    /// Format of the per-frame records in DIR.
    #[arg(long, value_enum, default_value_t = FramesFormat::default())]
    pub format: FramesFormat,
    /// Seed of the path sampling.
    #[arg(long, value_name = "N", default_value_t = AttentionParams::default().seed)]
    pub seed: u64,
    /// Stream mode: statistics frames per driver and phase before the running normalization
    /// is used.
    #[arg(long, value_name = "N", default_value_t = gazemap_study::stream::DEFAULT_WARMUP)]
    pub warmup: usize,
    #[command(flatten)]
    pub rules: RuleArgs,
}

/// The attention layer's options shared by `attend` and `evaluate-attention`: sampled paths,
/// the summary's window and the distraction rules.
#[derive(Debug, Clone, clap::Args)]
pub struct RuleArgs {
    /// Posterior zone paths drawn (offline) for the uncertainty of glances and events.
    #[arg(long, value_name = "N", default_value_t = AttentionParams::default().samples)]
    pub samples: usize,
    /// Window of the per-window statistics of the summary, s.
    #[arg(long, value_name = "S", default_value_t = AttentionParams::default().window_s)]
    pub window_s: f64,
    /// Long distraction: shortest time away from the road, s.
    #[arg(long, value_name = "S", default_value_t = EventParams::default().long_distraction_s)]
    pub long_distraction_s: f64,
    /// Time sharing: the window, s.
    #[arg(long, value_name = "S", default_value_t = EventParams::default().sharing_window_s)]
    pub sharing_window_s: f64,
    /// Time sharing: the time away from the road within the window, s.
    #[arg(long, value_name = "S", default_value_t = EventParams::default().sharing_total_s)]
    pub sharing_total_s: f64,
    /// AttenD buffer, s.
    #[arg(long, value_name = "S", default_value_t = EventParams::default().buffer_s)]
    pub buffer_s: f64,
}

impl RuleArgs {
    /// The attention parameters, with the path sampling's seed; bad values are a usage error.
    pub fn params(&self, seed: u64) -> anyhow::Result<AttentionParams> {
        let defaults = AttentionParams::default();
        let p = AttentionParams {
            events: EventParams {
                buffer_s: self.buffer_s,
                long_distraction_s: self.long_distraction_s,
                sharing_window_s: self.sharing_window_s,
                sharing_total_s: self.sharing_total_s,
                ..defaults.events
            },
            samples: self.samples,
            seed,
            window_s: self.window_s,
            ..defaults
        };
        p.check()
            .map_err(|e| UsageError(format!("bad option: {e}")))?;
        Ok(p)
    }
}

/// `--mode`.
#[derive(Debug, Clone, Copy, Default, ValueEnum, PartialEq, Eq)]
pub enum AttendMode {
    /// Whole recordings: smoother and sampled paths.
    #[default]
    Offline,
    /// Live streams: causal filter.
    Stream,
}

/// `--format`.
#[derive(Debug, Clone, Copy, Default, ValueEnum, PartialEq, Eq)]
pub enum FramesFormat {
    /// JSON Lines.
    #[default]
    Jsonl,
    /// CSV (one column per zone).
    Csv,
}

impl AttendArgs {
    fn params(&self) -> anyhow::Result<AttentionParams> {
        self.rules.params(self.seed)
    }
}

/// The zones of the command line: a zones file (with the markers its marker zones need) or
/// the markers' groups.
pub fn load_zones(zones: Option<&Path>, markers: Option<&Path>) -> anyhow::Result<ZoneSet> {
    let markers = markers.map(MarkerSet::read).transpose()?;
    zones_of(zones, markers.as_ref())
}

/// The zones of a zones file (with the markers its marker zones need), or the markers' groups.
pub fn zones_of(zones: Option<&Path>, markers: Option<&MarkerSet>) -> anyhow::Result<ZoneSet> {
    Ok(match zones {
        Some(path) => {
            let file = ZonesFile::read(path)?;
            ZoneSet::from_file(&file, markers)
                .with_context(|| format!("zones {}", path.display()))?
        }
        None => {
            let m = markers.ok_or_else(|| {
                UsageError(
                    "give --markers (the default zones are the markers' cells) or --zones".into(),
                )
            })?;
            ZoneSet::from_markers(m)?
        }
    })
}

/// Groups predicted frames by driver and phase (input order within each) and computes their
/// zone masses (parallel).
pub fn recordings_of(
    zones: &ZoneSet,
    predicted: Vec<PredictedFrame>,
) -> Vec<(RecordingInput, Vec<u64>)> {
    let mut groups: BTreeMap<(String, Phase), Vec<PredictedFrame>> = BTreeMap::new();
    for f in predicted {
        groups
            .entry((f.driver.clone(), f.phase))
            .or_default()
            .push(f);
    }
    groups
        .into_iter()
        .map(|((driver, phase), frames)| {
            let masses = zones.masses_of_frames(&frames);
            let input = RecordingInput {
                driver,
                phase,
                times: frames.iter().map(|f| f.time_s).collect(),
                masses,
            };
            (input, frames.iter().map(|f| f.frame).collect())
        })
        .collect()
}

fn read_model(path: &Path) -> anyhow::Result<GazeModel> {
    let bytes = std::fs::read(path)
        .map_err(|e| UsageError(format!("cannot read --model {}: {e}", path.display())))?;
    GazeModel::from_bytes(&bytes).with_context(|| format!("reading the model {}", path.display()))
}

fn reader(path: &Path) -> anyhow::Result<FramesReader<Box<dyn std::io::BufRead>>> {
    let input: Box<dyn std::io::BufRead> = if path == Path::new("-") {
        Box::new(std::io::BufReader::new(std::io::stdin().lock()))
    } else {
        Box::new(std::io::BufReader::new(gazemap_formats::open_input(path)?))
    };
    Ok(FramesReader::from_reader(path, input)?)
}

/// Reads every record, reporting and skipping malformed ones; `each` takes the good ones.
fn for_each_record(
    path: &Path,
    mut each: impl FnMut(FrameRecord) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut skipped = 0usize;
    for item in reader(path)? {
        match item {
            Ok(r) => each(r)?,
            Err(e @ FormatError::Io { .. }) => return Err(e.into()),
            Err(e) => {
                skipped += 1;
                let _ = writeln!(std::io::stderr().lock(), "warning: skipped: {e}");
            }
        }
    }
    if skipped > 0 {
        let _ = writeln!(
            std::io::stderr().lock(),
            "warning: skipped {skipped} malformed records"
        );
    }
    Ok(())
}

/// The output files of a directory.
const OUTPUTS: [&str; 6] = [
    "frames.jsonl",
    "frames.csv",
    "glances.jsonl",
    "events.jsonl",
    "summary.json",
    "summary.md",
];

/// Writes the outputs of analysed recordings into `dir` (together: all or none).
pub fn write_outputs(
    dir: &Path,
    zones: &ZoneSet,
    params: &AttentionParams,
    results: &[(RecordingAttention, Vec<u64>)],
    format: FramesFormat,
    truth: Option<&[Vec<u16>]>,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
    let mut frames = String::new();
    if format == FramesFormat::Csv {
        frames.push_str(&frames_csv_header(zones));
        frames.push('\n');
    }
    let mut glances = String::new();
    let mut events = String::new();
    let mut summaries = Vec::new();
    for (a, ids) in results {
        for (i, id) in ids.iter().enumerate() {
            frames.push_str(&match format {
                FramesFormat::Jsonl => frame_json(zones, a, i, *id),
                FramesFormat::Csv => frame_csv(zones, a, i, *id),
            });
            frames.push('\n');
        }
        for g in &a.primary().glances {
            glances.push_str(&glance_json(zones, a, g, ids));
            glances.push('\n');
        }
        for e in &a.primary().events {
            events.push_str(&event_json(a, e));
            events.push('\n');
        }
        summaries.push(summary(zones, a, params.window_s));
    }
    let pictures: Vec<(PathBuf, Vec<u8>)> = results
        .par_iter()
        .enumerate()
        .map(|(r, (a, _))| {
            let png = timeline_png(zones, a, truth.map(|t| &t[r][..]), None)?;
            Ok((
                dir.join(format!("timeline_{}_{}.png", a.driver, a.phase.as_str())),
                png,
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    let frames_name = match format {
        FramesFormat::Jsonl => "frames.jsonl",
        FramesFormat::Csv => "frames.csv",
    };
    write_together(|| -> anyhow::Result<Vec<PathBuf>> {
        let mut written = Vec::new();
        let mut text = |name: &str, body: &str| -> anyhow::Result<()> {
            let p = dir.join(name);
            write_text_atomic(&p, body)?;
            written.push(p);
            Ok(())
        };
        text(frames_name, &frames)?;
        text("glances.jsonl", &glances)?;
        text("events.jsonl", &events)?;
        text(
            "summary.json",
            &(serde_json::to_string_pretty(&serde_json::json!({
                "schema": "gazemap.attention-summary/1",
                "zones": zones.zones(),
                "params": params,
                "recordings": summaries,
            }))? + "\n"),
        )?;
        text("summary.md", &summary_markdown(&summaries))?;
        for (p, png) in &pictures {
            write_bytes_atomic(p, png)?;
            written.push(p.clone());
        }
        Ok(written)
    })
}

/// The stream mode's state shared by every frame.
struct Live<'z, 'w> {
    zones: &'z ZoneSet,
    hmm: &'z ZoneHmm,
    params: AttentionParams,
    work: &'w mut MassWorkspace,
    to_stdout: bool,
}

type Streams<'z> = BTreeMap<(String, Phase), (StreamAttention<'z>, Vec<u64>)>;

impl<'z> Live<'z, '_> {
    /// Feeds predicted frames to their recordings' causal attention; writes each frame's record
    /// at once with `--out -`.
    fn handle(
        &mut self,
        frames: Vec<PredictedFrame>,
        streams: &mut Streams<'z>,
        out: &mut dyn Write,
    ) -> anyhow::Result<()> {
        for f in frames {
            let key = (f.driver.clone(), f.phase);
            if !streams.contains_key(&key) {
                let s =
                    StreamAttention::new(self.zones, self.hmm, self.params, &f.driver, f.phase)?;
                streams.insert(key.clone(), (s, Vec::new()));
            }
            let (s, ids) = streams.get_mut(&key).expect("inserted");
            let m = self.zones.masses_of_frame(&f, self.work);
            let r = s.push(f.frame, f.time_s, m.as_deref(), self.hmm)?;
            ids.push(f.frame);
            if self.to_stdout {
                writeln!(
                    out,
                    "{}",
                    stream_frame_json(
                        self.zones,
                        &f.driver,
                        f.phase,
                        f.frame,
                        f.time_s,
                        m.is_some(),
                        &r
                    )
                )?;
            }
        }
        if self.to_stdout {
            out.flush()?;
        }
        Ok(())
    }
}

/// Runs `gazemap attend`.
pub fn attend(args: &AttendArgs) -> anyhow::Result<ExitCode> {
    let to_stdout = args.out == Path::new("-");
    let mut inputs: Vec<&Path> = vec![&args.model, &args.frames];
    inputs.extend(args.markers.as_deref());
    inputs.extend(args.zones.as_deref());
    // A directory that does not exist yet holds no input.
    if !to_stdout && args.out.is_dir() {
        for name in OUTPUTS {
            check_output(&args.out.join(name), &inputs)?;
        }
    }
    let params = args.params()?;
    let zones = load_zones(args.zones.as_deref(), args.markers.as_deref())?;
    let model = read_model(&args.model)?;
    let hmm = ZoneHmm::new(&zones, &params.hmm);
    let normalization = match args.mode {
        AttendMode::Offline => Normalization::Whole,
        AttendMode::Stream => Normalization::Running {
            warmup: args.warmup,
        },
    };
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization,
    }
    .check()
    .map_err(|e| UsageError(format!("--warmup: {e}")))?;
    let mut predictor = StreamPredictor::new(&model, options);

    let results: Vec<(RecordingAttention, Vec<u64>)> = match args.mode {
        AttendMode::Offline => {
            for_each_record(&args.frames, |r| {
                predictor.push(r)?;
                Ok(())
            })?;
            let predicted = predictor.finish()?;
            let recordings = recordings_of(&zones, predicted);
            for (input, ids) in &recordings {
                gazemap_attention::check_times(&input.driver, input.phase, ids, &input.times)?;
            }
            recordings
                .into_par_iter()
                .map(|(input, ids)| Ok((analyse(&zones, &hmm, &params, &input)?, ids)))
                .collect::<anyhow::Result<_>>()?
        }
        AttendMode::Stream => {
            let stdout = std::io::stdout();
            let mut out = stdout.lock();
            let mut streams: Streams<'_> = BTreeMap::new();
            let mut work = MassWorkspace::default();
            let mut live = Live {
                zones: &zones,
                hmm: &hmm,
                params,
                work: &mut work,
                to_stdout,
            };
            for_each_record(&args.frames, |r| {
                let frames = predictor.push(r)?;
                live.handle(frames, &mut streams, &mut out)
            })?;
            live.handle(predictor.finish()?, &mut streams, &mut out)?;
            streams
                .into_values()
                .map(|(s, ids)| (s.finish(), ids))
                .collect()
        }
    };

    if to_stdout {
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        for (a, ids) in &results {
            if args.mode == AttendMode::Offline {
                for (i, id) in ids.iter().enumerate() {
                    let line = frame_json(&zones, a, i, *id);
                    writeln!(out, "{{\"type\":\"frame\",{}", &line[1..])?;
                }
            }
            for g in &a.primary().glances {
                writeln!(out, "{}", glance_json(&zones, a, g, ids))?;
            }
            for e in &a.primary().events {
                writeln!(out, "{}", event_json(a, e))?;
            }
            let s = summary(&zones, a, params.window_s);
            let mut v = serde_json::to_value(&s)?;
            v["type"] = "summary".into();
            writeln!(out, "{v}")?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let written = write_outputs(&args.out, &zones, &params, &results, args.format, None)?;
    let mut stdout = std::io::stdout().lock();
    for (a, _) in &results {
        let d = a.primary();
        let s = summary(&zones, a, params.window_s);
        writeln!(
            stdout,
            "{} {}: {} frames, {} glances, eyes off the road {:.1} s ({:.1}%), {} events ({})",
            a.driver,
            a.phase,
            a.times.len(),
            d.glances.len(),
            s.off_road_s,
            100.0 * s.off_road_share,
            d.events.len(),
            s.events
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )?;
    }
    writeln!(
        stdout,
        "wrote {} files in {}",
        written.len(),
        args.out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}

/// `gazemap demo`'s attention part: simulated naturalistic drives of held-out drivers (one
/// light model fitted on the study frames of the other drivers),
/// their attention, the attention table against the drives' truth, the timeline of the first
/// drive and the reliability diagram, in `out/attention/`. Returns the files written and the
/// lines to print.
pub fn demo_attention(
    config: &gazemap_study::Config,
    records: &[FrameRecord],
    markers: &MarkerSet,
    out: &Path,
    quick: bool,
) -> anyhow::Result<(Vec<PathBuf>, Vec<String>)> {
    use gazemap_attention::drives::{evaluate_drives, truth_records};
    use gazemap_attention::evaluate::{per_zone_markdown, table_markdown};
    let zones = ZoneSet::from_markers(markers)?;
    let mut config = config.clone();
    let (drivers, duration_s, samples): (Vec<u32>, f64, usize) = if quick {
        (vec![0], 120.0, 20)
    } else {
        (vec![0, 1, 2], 300.0, 50)
    };
    config.drive.duration_s = duration_s;
    let drivers: Vec<u32> = drivers
        .into_iter()
        .filter(|&d| d < config.drivers.count)
        .collect();
    // The maps' light model (every 3rd training frame, few inducing points): seconds per fold.
    let model = gazemap_study::GazeModelParams::new(gazemap_study::Preset::Full)
        .inducing(if quick { 16 } else { 32 })
        .search_frames(if quick { 600 } else { 1000 })
        .check()?;
    let params = AttentionParams {
        samples,
        ..AttentionParams::default()
    };
    let (folds, scores) = evaluate_drives(
        &config, records, markers, &zones, &drivers, &model, 3, &params,
    )
    .context("evaluating the attention on simulated drives")?;
    let dir = out.join("attention");
    let first = &folds[0];
    let results = vec![(first.attention.clone(), first.frames.clone())];
    let mut written = write_outputs(
        &dir,
        &zones,
        &params,
        &results,
        FramesFormat::Jsonl,
        Some(std::slice::from_ref(&first.truth.labels)),
    )?;
    let data = dir.join(format!("drive_{}", first.drive.driver));
    std::fs::create_dir_all(&data)
        .with_context(|| format!("cannot create the output directory {}", data.display()))?;
    gazemap_formats::write_frames(&data.join("frames.csv"), first.drive.frames.iter())?;
    let (truth_frames, truth_glances) = truth_records(&zones, &first.drive, &first.truth);
    write_text_atomic(
        &data.join("truth_frames.csv"),
        &gazemap_formats::truth_frames_csv(&truth_frames),
    )?;
    write_text_atomic(
        &data.join("truth_glances.jsonl"),
        &gazemap_formats::truth_glances_jsonl(&truth_glances),
    )?;
    for name in ["frames.csv", "truth_frames.csv", "truth_glances.jsonl"] {
        written.push(data.join(name));
    }
    let table = table_markdown(&scores);
    let names: Vec<&str> = folds.iter().map(|f| f.drive.driver.as_str()).collect();
    let md = format!(
        "# Attention on simulated drives\n\nHeld-out drivers: {} drive(s) of {:.0} s ({}), predicted by one model fitted on the other drivers' study frames; glances and events against the drives' truth (docs/attention.md). The full leave-one-driver-out over every driver, one model per held-out driver, is `gazemap evaluate-attention`.\n\n{table}\nPer true zone (top-1 / top-3, smoother):\n\n{}",
        folds.len(),
        duration_s,
        names.join(", "),
        per_zone_markdown(&scores, gazemap_attention::Method::Smoother)
    );
    let table_path = dir.join("attention_table.md");
    write_text_atomic(&table_path, &md)?;
    let json_path = dir.join("attention_table.json");
    write_text_atomic(&json_path, &(serde_json::to_string_pretty(&scores)? + "\n"))?;
    let rel_path = dir.join("reliability.png");
    write_bytes_atomic(
        &rel_path,
        &gazemap_attention::timeline::reliability_png(&scores)?,
    )?;
    written.extend([table_path, json_path, rel_path]);
    let mut lines = vec![format!(
        "attention on {} simulated drive(s) of {:.0} s (held-out drivers):",
        folds.len(),
        duration_s
    )];
    lines.extend(table.lines().map(str::to_owned));
    Ok((written, lines))
}

/// `gazemap simulate --drive`: a drive of every driver of the study, with its truth, in `dir`
/// (written together). The truth's zones are the markers' default zones.
pub fn write_drives(
    config: &gazemap_study::Config,
    markers: &MarkerSet,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    use gazemap_attention::drives::{drive_truth, truth_records};
    use gazemap_study::simulator::drive::simulate_drive;
    let zones = ZoneSet::from_markers(markers)?;
    let params = AttentionParams::default();
    let drives = (0..config.drivers.count)
        .into_par_iter()
        .map(|i| simulate_drive(config, i))
        .collect::<Result<Vec<_>, _>>()
        .context("simulating the drives")?;
    let mut frames_truth = Vec::new();
    let mut glances = Vec::new();
    let mut events = String::new();
    for d in &drives {
        let truth = drive_truth(&zones, d);
        let (f, g) = truth_records(&zones, d, &truth);
        frames_truth.extend(f);
        glances.extend(g);
        let times: Vec<f64> = d.frames.iter().map(|f| f.time_s).collect();
        let ends = gazemap_attention::glances::frame_ends(&times);
        let (_, ev, _) =
            gazemap_attention::decode_labels(&zones, &params, &times, &ends, &truth.labels);
        for e in ev {
            events.push_str(
                &serde_json::json!({
                    "driver": d.driver,
                    "kind": e.kind.as_str(),
                    "start_s": e.start_s,
                    "end_s": e.end_s,
                    "onset_s": e.onset_s,
                })
                .to_string(),
            );
            events.push('\n');
        }
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
    let paths: Vec<PathBuf> = [
        "frames.csv",
        "truth_frames.csv",
        "truth_glances.jsonl",
        "truth_events.jsonl",
    ]
    .iter()
    .map(|n| dir.join(n))
    .collect();
    write_together(|| -> anyhow::Result<()> {
        gazemap_formats::write_frames(&paths[0], drives.iter().flat_map(|d| d.frames.iter()))?;
        write_text_atomic(&paths[1], &gazemap_formats::truth_frames_csv(&frames_truth))?;
        write_text_atomic(&paths[2], &gazemap_formats::truth_glances_jsonl(&glances))?;
        write_text_atomic(&paths[3], &events)?;
        Ok(())
    })?;
    Ok(paths)
}
