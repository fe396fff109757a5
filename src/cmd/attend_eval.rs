//! `gazemap evaluate-attention`: the attention layer's leave-one-driver-out evaluation, as
//! Table I — one gaze model per held-out driver, fitted on the other drivers' study frames, that
//! driver's drive predicted, decoded (per frame, filter, smoother) and scored against its truth
//! (`gazemap_attention::drives::evaluate_drives_lodo`). Reads a study and drives with their truth
//! files, or simulates both; writes the tables, the per-driver folds and the reliability diagram.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use gazemap_attention::drives::{LabelledDrive, LodoFold, evaluate_drives_lodo, labelled_drives};
use gazemap_attention::evaluate::{MethodScores, per_zone_markdown, table_markdown};
use gazemap_attention::{Method, ZoneSet};
use gazemap_formats::{
    FrameRecord, MarkerSet, check_output, read_frames, read_truth_frames, read_truth_glances,
    write_bytes_atomic, write_text_atomic, write_together,
};
use gazemap_study::simulator::drive::simulate_drive;
use gazemap_study::{Config, simulate};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::cmd::attend::{RuleArgs, zones_of};
use crate::cmd::study::{ModelArgs, report_skipped};
use crate::exit::UsageError;

/// Evaluate zone probabilities, glances and distraction events against drives' truth,
/// leave-one-driver-out.
///
/// For each drive, a gaze model is fitted on the study frames of every other driver (so the
/// driver is never in its own model's training data, as in Table I), the drive is predicted
/// with whole-input normalization on its own frames, and its attention (zones, HMM filter and
/// smoother, glances, events) is scored against the truth: top-1/top-3 zone accuracy, Brier
/// score and reliability, glance precision and recall (owl and lizard glances apart), event
/// precision, recall and onset latency. Counts are summed over the drives (docs/attention.md).
///
/// Without --frames: the embedded simulator's study (--seed) and a simulated naturalistic
/// drive of every driver (docs/simulator.md, Drive mode). With --frames, --markers and
/// --drives: a recorded study and drives; DIR holds frames.csv (the drives' head poses),
/// truth_frames.csv and truth_glances.jsonl (docs/formats.md, Drive truth), as
/// `gazemap simulate --drive` writes them in OUT/drives/.
///
/// Writes, in OUT: attention_table.md and attention_table.json (the scores summed over the
/// drives, and per driver), folds.csv (one row per driver and method) and reliability.png.
///
/// Examples:
///   gazemap evaluate-attention --out attention-eval
///   gazemap simulate --drive --out sim
///   gazemap evaluate-attention --frames sim/frames.csv --markers sim/markers.json --drives sim/drives --out ev
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct EvaluateAttentionArgs {
    /// The study's labelled head-pose frames CSV (the folds' training data).
    #[arg(long, value_name = "CSV", requires_all = ["markers", "drives"])]
    pub frames: Option<PathBuf>,
    /// Markers JSON of the study's car.
    #[arg(long, value_name = "JSON", requires = "frames")]
    pub markers: Option<PathBuf>,
    /// Directory of the drives and their truth (frames.csv, truth_frames.csv,
    /// truth_glances.jsonl).
    #[arg(long, value_name = "DIR", requires = "frames")]
    pub drives: Option<PathBuf>,
    /// Zones file (gazemap.zones/1); default: the markers' groups.
    #[arg(long, value_name = "JSON")]
    pub zones: Option<PathBuf>,
    /// Seed of the simulated study and drives (without --frames; default the study's).
    #[arg(long, value_name = "N", conflicts_with = "frames")]
    pub seed: Option<u64>,
    /// Duration of each simulated drive, s (without --frames; default the study's `[drive]`).
    #[arg(long, value_name = "S", conflicts_with = "frames")]
    pub duration_s: Option<f64>,
    /// Evaluate only these drivers' drives (comma-separated or repeated; default all).
    #[arg(long, value_name = "ID", value_delimiter = ',')]
    pub driver: Vec<String>,
    /// Seed of the posterior path sampling.
    #[arg(long, value_name = "N", default_value_t = gazemap_attention::AttentionParams::default().seed)]
    pub sample_seed: u64,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub rules: RuleArgs,
}

/// The study and the labelled drives of the command line.
struct Inputs {
    records: Vec<FrameRecord>,
    markers: MarkerSet,
    zones: ZoneSet,
    drives: Vec<LabelledDrive>,
    source: String,
}

fn simulated(args: &EvaluateAttentionArgs) -> anyhow::Result<Inputs> {
    let mut config = Config::default();
    if let Some(seed) = args.seed {
        config.study.seed = seed;
    }
    if let Some(d) = args.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(
                UsageError(format!("--duration-s {d}: a positive number of seconds")).into(),
            );
        }
        config.drive.duration_s = d;
    }
    let study = simulate(&config).context("simulating the study")?;
    let markers = study.markers().clone();
    let zones = zones_of(args.zones.as_deref(), Some(&markers))?;
    let drives = (0..config.drivers.count)
        .into_par_iter()
        .map(|i| simulate_drive(&config, i))
        .collect::<Result<Vec<_>, _>>()
        .context("simulating the drives")?
        .into_iter()
        .map(|d| LabelledDrive::simulated(&zones, d))
        .collect();
    Ok(Inputs {
        records: study.frames().cloned().collect(),
        markers,
        zones,
        drives,
        source: format!(
            "the simulated study (seed {}) and a simulated drive of {:.0} s per driver",
            config.study.seed, config.drive.duration_s
        ),
    })
}

fn recorded(
    frames: &Path,
    markers: &Path,
    dir: &Path,
    zones: Option<&Path>,
) -> anyhow::Result<Inputs> {
    let marker_set = MarkerSet::read(markers)?;
    let zone_set = zones_of(zones, Some(&marker_set))?;
    let study = read_frames(frames, None)?;
    report_skipped(&study.skipped);
    let drive_frames = read_frames(&dir.join("frames.csv"), None)?;
    report_skipped(&drive_frames.skipped);
    let truth = read_truth_frames(&dir.join("truth_frames.csv"))?;
    report_skipped(&truth.skipped);
    let glances = read_truth_glances(&dir.join("truth_glances.jsonl"))?;
    report_skipped(&glances.skipped);
    let drives = labelled_drives(
        &zone_set,
        drive_frames.records,
        &truth.records,
        &glances.records,
    )
    .with_context(|| format!("joining the drives of {} with their truth", dir.display()))?;
    Ok(Inputs {
        records: study.records,
        markers: marker_set,
        zones: zone_set,
        drives,
        source: format!(
            "the study {} and the drives of {}",
            frames.display(),
            dir.display()
        ),
    })
}

/// `gazemap evaluate-attention`.
pub fn evaluate_attention(args: &EvaluateAttentionArgs) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let model = args.model.params()?;
    let params = args.rules.params(args.sample_seed)?;
    const OUTPUTS: [&str; 4] = [
        "attention_table.md",
        "attention_table.json",
        "folds.csv",
        "reliability.png",
    ];
    let mut inputs: Vec<PathBuf> = Vec::new();
    inputs.extend(args.frames.clone());
    inputs.extend(args.markers.clone());
    inputs.extend(args.zones.clone());
    if let Some(d) = &args.drives {
        for name in ["frames.csv", "truth_frames.csv", "truth_glances.jsonl"] {
            inputs.push(d.join(name));
        }
    }
    // A directory that does not exist yet holds no input.
    if args.out.is_dir() {
        for name in OUTPUTS {
            check_output(&args.out.join(name), &inputs)?;
        }
    }
    let mut inputs = match (&args.frames, &args.markers, &args.drives) {
        (Some(f), Some(m), Some(d)) => recorded(f, m, d, args.zones.as_deref())?,
        _ => simulated(args)?,
    };
    if !args.driver.is_empty() {
        if let Some(unknown) = args
            .driver
            .iter()
            .find(|id| !inputs.drives.iter().any(|d| &d.driver == *id))
        {
            let known: Vec<&str> = inputs.drives.iter().map(|d| d.driver.as_str()).collect();
            return Err(UsageError(format!(
                "--driver {unknown}: no drive of this driver (drives: {})",
                known.join(", ")
            ))
            .into());
        }
        inputs.drives.retain(|d| args.driver.contains(&d.driver));
    }
    if inputs.drives.is_empty() {
        return Err(UsageError("no drive to evaluate".into()).into());
    }
    let bar = ProgressBar::new(inputs.drives.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} held-out drivers {pos}/{len} {wide_bar} [{elapsed}<{eta}]",
        )
        .expect("valid template"),
    );
    bar.enable_steady_tick(Duration::from_millis(100));
    let (folds, scores) = evaluate_drives_lodo(
        &inputs.records,
        &inputs.markers,
        &inputs.zones,
        &inputs.drives,
        &model,
        &params,
        &mut |done, _| bar.set_position(done as u64),
    )
    .context("leave-one-driver-out evaluation of the attention")?;
    bar.finish_and_clear();

    let table = table_markdown(&scores);
    let md = report_markdown(&inputs, &folds, &scores, &table);
    let json = serde_json::json!({
        "schema": "gazemap.attention-evaluation/1",
        "source": inputs.source,
        "drives": inputs.drives.len(),
        "scores": scores,
        "folds": folds.iter().map(|f| serde_json::json!({
            "driver": f.driver,
            "frames": f.frames,
            "training_frames": f.training_frames,
            "scores": f.scores,
        })).collect::<Vec<_>>(),
    });
    let png = gazemap_attention::timeline::reliability_png(&scores)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output directory {}", args.out.display()))?;
    let paths: Vec<PathBuf> = OUTPUTS.iter().map(|n| args.out.join(n)).collect();
    write_together(|| -> anyhow::Result<()> {
        write_text_atomic(&paths[0], &md)?;
        write_text_atomic(&paths[1], &(serde_json::to_string_pretty(&json)? + "\n"))?;
        write_text_atomic(&paths[2], &folds_csv(&folds))?;
        write_bytes_atomic(&paths[3], &png)?;
        Ok(())
    })?;
    println!(
        "attention, leave-one-driver-out over {} drive(s) ({} frames) in {:.1} s:",
        inputs.drives.len(),
        folds.iter().map(|f| f.frames).sum::<usize>(),
        started.elapsed().as_secs_f64()
    );
    print!("{table}");
    println!("wrote {} files in {}", paths.len(), args.out.display());
    Ok(ExitCode::SUCCESS)
}

fn report_markdown(
    inputs: &Inputs,
    folds: &[LodoFold],
    scores: &[MethodScores],
    table: &str,
) -> String {
    let mut per_driver = String::from(
        "| held-out driver | frames | training frames | top-1 | top-3 | glance P | glance R | lizard glances missed |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let pct = |v: f64| {
        if v.is_nan() {
            "–".to_owned()
        } else {
            format!("{:.1}%", 100.0 * v)
        }
    };
    for f in folds {
        if let Some(s) = f.scores.iter().find(|s| s.method == Method::Smoother) {
            per_driver.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} of {} |\n",
                f.driver,
                f.frames,
                f.training_frames,
                pct(s.top1),
                pct(s.top3),
                pct(s.glance_precision),
                pct(s.glance_recall),
                s.lizard_missed,
                s.lizard_glances
            ));
        }
    }
    format!(
        "# Attention, leave-one-driver-out\n\n{} drive(s) of {}: each predicted by a gaze model fitted on the other drivers' study frames, decoded and scored against its truth (docs/attention.md). Counts are summed over the drives before ratios are taken.\n\n{table}\nPer true zone (top-1 / top-3, smoother):\n\n{}\nPer held-out driver (smoother):\n\n{per_driver}",
        inputs.drives.len(),
        inputs.source,
        per_zone_markdown(scores, Method::Smoother),
    )
}

fn folds_csv(folds: &[LodoFold]) -> String {
    let mut s = String::from(
        "driver,frames,training_frames,method,top1,top3,brier,glance_precision,glance_recall,owl_recall,lizard_recall,lizard_missed,lizard_glances\n",
    );
    for f in folds {
        for m in &f.scores {
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                f.driver,
                f.frames,
                f.training_frames,
                m.method.as_str(),
                m.top1,
                m.top3,
                m.brier,
                m.glance_precision,
                m.glance_recall,
                m.owl_recall,
                m.lizard_recall,
                m.lizard_missed,
                m.lizard_glances
            ));
        }
    }
    s
}
