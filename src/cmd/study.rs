//! `gazemap demo`, `gazemap evaluate` and `gazemap train`: the study's commands. They read
//! frames and markers through `gazemap-formats`, run the gaze model and the leave-one-driver-out
//! evaluation of `gazemap-study`, show progress on stderr and write every file atomically. The
//! argument types the study's commands share (presets, mappings, regions) are defined here;
//! `gazemap predict` is in `predict`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::ValueEnum;
use gazemap_formats::{
    FormatError, FrameRecord, MarkerSet, Phase, read_frames, write_frames, write_text_atomic,
};
use gazemap_study::conformal::{CalibrationOptions, ConformalMethod, ZoneRule};
use gazemap_study::evaluate::EvalProgress;
use gazemap_study::normalize::{MarkerMapping, NormalizationOptions, StatsFrames};
use gazemap_study::pose_norm::PoseNormalization;
use gazemap_study::{
    AngleModel, Config, EvaluationOptions, GazeModelParams, NoiseModel, Preset, RegionKind,
    SparseMethod, TrainSample, figure, report, simulate,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cmd::args::{PhaseArg, RegionArg, flag_of};
use crate::exit::UsageError;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PresetArg {
    /// Exact GP on a random subset of at most 2000 frames per model, as the paper with MATLAB
    /// fitrgp's defaults.
    Paper,
    /// All frames, sparse GP (VFE by default): the evaluated default.
    Full,
    /// `full`'s GPs, then conformal calibration per predicted zone with correlated angles
    /// (rotated ellipses), by leave-one-driver-out over the training drivers; the calibration
    /// travels in the model file.
    Calibrated,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ZonesArg {
    /// The Table I group of the marker nearest to the predicted gaze.
    PredictedGroup,
    /// The marker nearest to the predicted gaze.
    PredictedMarker,
    /// One zone for every frame.
    Pooled,
    /// A bin of the frame's normalized head yaw (5 bins) × pitch (3 bins).
    HeadBins,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ConformalMethodArg {
    /// The model of all training drivers predicts, its score against the quantile of the
    /// held-out scores (an ellipse per frame).
    Jackknife,
    /// Driver-level jackknife+: every leave-one-driver-out model predicts each frame
    /// (evaluate and demo only; not stored in a model file).
    JackknifePlus,
    /// Driver-level CV+ with --calibration-folds folds (evaluate and demo only).
    CvPlus,
    /// CV+ regions with the frames as the units of the finite-sample correction (no
    /// driver-level guarantee; evaluate and demo only).
    CvPlusFrames,
}

impl From<ConformalMethodArg> for ConformalMethod {
    fn from(m: ConformalMethodArg) -> Self {
        match m {
            ConformalMethodArg::Jackknife => ConformalMethod::Jackknife,
            ConformalMethodArg::JackknifePlus => ConformalMethod::JackknifePlus,
            ConformalMethodArg::CvPlus => ConformalMethod::CvPlus,
            ConformalMethodArg::CvPlusFrames => ConformalMethod::CvPlusFrames,
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MappingArg {
    /// Eq. 1 applied to the marker positions (the paper, literally).
    Eq1,
    /// No mapping: θ, φ in the driver-camera frame.
    None,
    /// θ, φ relative to the driver's mean head orientation.
    MeanHeadFrame,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum StatsArg {
    /// Every frame with a head pose (the paper).
    All,
    /// Only labelled (fixation) frames.
    Labelled,
    /// Only unlabelled frames (road looking and transitions).
    Unlabelled,
}

/// `--pose-normalization`: location and scale of each driver's head pose (issue 16,
/// docs/model.md "Normalization on a real drive").
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PoseNormArg {
    /// Eq. 1: the driver's own mean and standard deviation over the phase (the paper).
    Eq1,
    /// Eq. 1's statistics from a calibration segment of each driver (in train and evaluate:
    /// the protocol itself; in predict: --calibration, --calibration-frames or --driver-state).
    Calibration,
    /// The driver's road-ahead pose (robust mode of yaw/pitch) and the training drivers'
    /// pooled within-driver standard deviation (stored in the model).
    RoadAnchored,
    /// The head pose minus the driver's road-ahead pose, unscaled.
    Offset,
}

impl From<PoseNormArg> for PoseNormalization {
    fn from(m: PoseNormArg) -> Self {
        match m {
            PoseNormArg::Eq1 => PoseNormalization::Eq1,
            PoseNormArg::Calibration => PoseNormalization::Calibration,
            PoseNormArg::RoadAnchored => PoseNormalization::RoadAnchored,
            PoseNormArg::Offset => PoseNormalization::Offset,
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SparseArg {
    /// Variational free energy (Titsias 2009).
    Vfe,
    /// FITC (Snelson & Ghahramani 2006).
    Fitc,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum NoiseArg {
    /// One noise level per angle and phase (the paper's GP).
    Homoscedastic,
    /// Input-dependent noise: the log noise variance linear and quadratic in the normalized
    /// head pose, fitted with the kernel (docs/model.md, issue 12).
    Heteroscedastic,
    /// Input-dependent noise with the linear basis only (6 weights per GP).
    HeteroscedasticLinear,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AnglesArg {
    /// Two independent GPs, one per angle (the paper's model).
    Independent,
    /// One coregionalized two-output GP (exact ICM on an even thinning to --icm-frames) for
    /// (θ, φ): a 2×2 predictive covariance per frame, rotated ellipses (docs/model.md).
    Coregionalized,
}

impl From<AnglesArg> for AngleModel {
    fn from(a: AnglesArg) -> Self {
        match a {
            AnglesArg::Independent => AngleModel::Independent,
            AnglesArg::Coregionalized => AngleModel::Coregionalized,
        }
    }
}

impl From<NoiseArg> for NoiseModel {
    fn from(n: NoiseArg) -> Self {
        match n {
            NoiseArg::Homoscedastic => NoiseModel::Homoscedastic,
            NoiseArg::Heteroscedastic => NoiseModel::Heteroscedastic,
            NoiseArg::HeteroscedasticLinear => NoiseModel::HeteroscedasticLinear,
        }
    }
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Paper => Preset::Paper,
            PresetArg::Full => Preset::Full,
            PresetArg::Calibrated => Preset::Calibrated,
        }
    }
}

impl From<MappingArg> for MarkerMapping {
    fn from(m: MappingArg) -> Self {
        match m {
            MappingArg::Eq1 => MarkerMapping::Eq1,
            MappingArg::None => MarkerMapping::None,
            MappingArg::MeanHeadFrame => MarkerMapping::MeanHeadFrame,
        }
    }
}

impl From<StatsArg> for StatsFrames {
    fn from(s: StatsArg) -> Self {
        match s {
            StatsArg::All => StatsFrames::All,
            StatsArg::Labelled => StatsFrames::Labelled,
            StatsArg::Unlabelled => StatsFrames::Unlabelled,
        }
    }
}

impl From<SparseArg> for SparseMethod {
    fn from(s: SparseArg) -> Self {
        match s {
            SparseArg::Vfe => SparseMethod::Vfe,
            SparseArg::Fitc => SparseMethod::Fitc,
        }
    }
}

impl From<ZonesArg> for ZoneRule {
    fn from(z: ZonesArg) -> Self {
        match z {
            ZonesArg::PredictedGroup => ZoneRule::PredictedGroup,
            ZonesArg::PredictedMarker => ZoneRule::PredictedMarker,
            ZonesArg::Pooled => ZoneRule::Pooled,
            ZonesArg::HeadBins => ZoneRule::HeadBins,
        }
    }
}

/// What an evaluation measures, shared by `demo` and `evaluate`.
#[derive(Debug, Clone, clap::Args)]
pub struct MeasureArgs {
    /// Region definition of the coverage.
    #[arg(long, value_enum, default_value_t = flag_of(RegionKind::default()).expect("a flag"))]
    pub region: RegionArg,
    /// Training frames per fold that measure the train split (coverage, NLPD, angular
    /// error): a seeded random sample of N, or `all` (also 0). Test frames are always all
    /// evaluated; the fits are not affected. The report gives the frames used and the binomial
    /// standard error the sample implies (docs/model.md).
    #[arg(long, value_name = "N|all", default_value_t = TrainSample::default(), value_parser = parse_train_sample)]
    pub train_sample: TrainSample,
}

/// Options of the gaze model shared by `demo`, `evaluate` and `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// GP configuration (docs/model.md).
    #[arg(long, value_enum, default_value_t = flag_of(GazeModelParams::default().preset).expect("a flag"))]
    pub preset: PresetArg,
    /// How marker positions are mapped by the normalization (Sec. V-B).
    #[arg(long, value_enum,
          default_value_t = flag_of(GazeModelParams::default().normalization.markers).expect("a flag"))]
    pub marker_mapping: MappingArg,
    /// Frames whose mean and standard deviation normalize each driver and phase (Eq. 1).
    #[arg(long, value_enum,
          default_value_t = flag_of(GazeModelParams::default().normalization.parked).expect("a flag"))]
    pub stats_frames: StatsArg,
    /// Location and scale of each driver's head pose (docs/model.md, "Normalization on a real
    /// drive"); stored in the model file.
    #[arg(long, value_enum,
          default_value_t = flag_of(GazeModelParams::default().pose_normalization).expect("a flag"))]
    pub pose_normalization: PoseNormArg,
    /// Sparse approximation of --preset full.
    #[arg(long, value_enum, default_value_t = flag_of(GazeModelParams::default().sparse).expect("a flag"))]
    pub sparse: SparseArg,
    /// Inducing points of --preset full.
    #[arg(long, value_name = "M", default_value_t = GazeModelParams::new(Preset::Full).inducing)]
    pub inducing: usize,
    /// Frames of the hyperparameter search of --preset full (an even thinning).
    #[arg(long, value_name = "N", default_value_t = GazeModelParams::new(Preset::Full).search_frames)]
    pub search_frames: usize,
    /// Frames of the exact GP of --preset paper.
    #[arg(long, value_name = "N", default_value_t = GazeModelParams::new(Preset::Paper).subset_size)]
    pub subset: usize,
    /// Seed of subsets and k-means++.
    #[arg(long, value_name = "N", default_value_t = GazeModelParams::new(Preset::Full).seed)]
    pub model_seed: u64,
    /// --preset calibrated: the zones calibrated separately (Mondrian groups).
    #[arg(long, value_enum,
          default_value_t = flag_of(CalibrationOptions::default().zones).expect("a flag"))]
    pub calibration_zones: ZonesArg,
    /// --preset calibrated: no per-zone correlation of θ and φ (axis-aligned ellipses).
    #[arg(long)]
    pub no_correlation: bool,
    /// --preset calibrated: no conformal quantiles (the χ² radii of the per-zone shape).
    #[arg(long)]
    pub no_conformal: bool,
    /// --preset calibrated: leave-one-driver-out (0) or K folds of training drivers.
    #[arg(long, value_name = "K", default_value_t = CalibrationOptions::default().driver_folds)]
    pub calibration_folds: usize,
    /// --preset calibrated: frames of each inner fit (an even thinning).
    #[arg(long, value_name = "N", default_value_t = CalibrationOptions::default().inner_frames)]
    pub calibration_frames: usize,
    /// --preset calibrated: held-out scores per training driver (a seeded sample).
    #[arg(long, value_name = "N", default_value_t = CalibrationOptions::default().scores_per_driver)]
    pub calibration_scores: usize,
    /// --preset calibrated: how the held-out scores become regions (docs/model.md).
    #[arg(long, value_enum,
          default_value_t = flag_of(CalibrationOptions::default().method).expect("a flag"))]
    pub conformal_method: ConformalMethodArg,
    /// Noise of the GPs: one level per angle, or input-dependent (stored in the model file;
    /// `predict` reads it from there).
    #[arg(long, value_enum,
          default_value_t = flag_of(GazeModelParams::default().noise).expect("a flag"))]
    pub noise: NoiseArg,
    /// Independent angles, or one coregionalized GP for (θ, φ) (stored in the model file;
    /// `predict` reads it from there).
    #[arg(long, value_enum,
          default_value_t = flag_of(GazeModelParams::default().angles).expect("a flag"))]
    pub angles: AnglesArg,
    /// --angles coregionalized: frames of the exact coregionalized GP (an even thinning).
    #[arg(long, value_name = "N", default_value_t = GazeModelParams::default().icm_frames)]
    pub icm_frames: usize,
}

impl ModelArgs {
    pub(crate) fn params(&self) -> anyhow::Result<gazemap_study::ValidGazeModelParams> {
        let stats = StatsFrames::from(self.stats_frames);
        GazeModelParams::new(self.preset.into())
            .normalization(NormalizationOptions {
                parked: stats,
                driving: stats,
                markers: self.marker_mapping.into(),
            })
            .sparse(self.sparse.into())
            .inducing(self.inducing)
            .search_frames(self.search_frames)
            .subset_size(self.subset)
            .seed(self.model_seed)
            .pose_normalization(self.pose_normalization.into())
            .noise(self.noise.into())
            .angles(self.angles.into())
            .icm_frames(self.icm_frames)
            .calibration(CalibrationOptions {
                zones: self.calibration_zones.into(),
                correlation: !self.no_correlation,
                conformal: !self.no_conformal,
                inner_frames: self.calibration_frames,
                scores_per_driver: self.calibration_scores,
                driver_folds: self.calibration_folds,
                method: self.conformal_method.into(),
            })
            .check()
            .map_err(|e| UsageError(e.to_string()).into())
    }
}

/// Simulate the default study, evaluate it and write the report: the README's first command.
///
/// Simulates the paper's study (16 drivers looking at the 21 markers of a car, parked and
/// driving; docs/simulator.md), runs the leave-one-driver-out evaluation of the gaze model in
/// both phases (docs/model.md), prints Table I and writes, in DIR: data/ (frames.csv,
/// markers.json, study.toml: the simulated recording, to re-run `gazemap evaluate` on),
/// table1.md, table1.csv, table1.json, report.json (extra metrics, per marker, per fold),
/// report.md, fig5_parked.png, fig5_driving.png (Fig. 5 of one fold) and reliability_<group>.png
/// (coverage against nominal level, 5–95%, per marker group of Table I).
///
/// --quick runs a small study (4 drivers, 2 looks per marker) and a smaller model in a few
/// seconds, to check that everything works.
///
/// --from-video runs the path from driver-camera video instead, on a reduced study (4 drivers,
/// one look per marker, 15 frames/s; the --quick model): the headband rendered at the true poses
/// (1280×720, examples/driver_camera.json), detected, estimated and fused, evaluated, and
/// Table I printed beside the same study under the simulator's headband-noise model, with the
/// pose error of both against the truth (median and p95 per phase) and the share of missing
/// frames. Writes from_video.md, video/ and noise_model/ (each a report as above) and data/
/// (frames_video.csv, frames_noise_model.csv, labels.csv, markers.json, study.toml).
/// --video-drivers, --video-frame-rate-hz and --video-study make that study smaller (or
/// another); --video-camera and --video-headband render your own camera and headband.
///
/// Examples:
///   gazemap demo
///   gazemap demo --out demo --quick
///   gazemap demo --preset paper --out demo-paper
///   gazemap demo --from-video --out demo-video
///   gazemap demo --from-video --video-drivers 2 --video-frame-rate-hz 5 --out demo-video-quick
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct DemoArgs {
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR", default_value = "gazemap-demo")]
    pub out: PathBuf,
    /// A small study and model: seconds instead of a minute.
    #[arg(long)]
    pub quick: bool,
    /// Seed of the simulation (default: the study's, 2017).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// The whole path from driver-camera video on a reduced study (4 drivers, one look per
    /// marker, 15 frames/s): render the headband at the true poses, detect, estimate and fuse,
    /// evaluate, and print Table I beside the same study under the simulator's headband-noise
    /// model, with the pose error of both against the truth (a few minutes in release).
    #[arg(long, conflicts_with = "quick")]
    pub from_video: bool,
    #[command(flatten)]
    pub video: crate::cmd::video::FromVideoArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub measure: MeasureArgs,
}

/// Leave-one-driver-out evaluation of the gaze model on recorded (or simulated) frames.
///
/// For each phase and each driver, fits the θ and φ GPs (hyperparameters included) on the
/// other drivers' labelled frames of that phase and tests on the held-out driver, whose
/// normalization uses only their own frames (the paper, Sec. VI). Folds run in parallel.
/// Writes, in DIR: table1.md, table1.csv, table1.json (Table I: coverage of the 50/75/95%
/// regions, train and test, all markers and the paper's three groups, mean over folds),
/// report.json (solid angle of the 95% region, angular error, NLPD, per marker, per fold),
/// report.md, fig5_<phase>.png and reliability_<group>.png (coverage against nominal level,
/// 5–95%, per marker group). The groups of Table I come from the markers file's `table_group`
/// keys (the paper's ids for a paper-numbered car without them; docs/model.md).
///
/// --preset calibrated adds a conformal calibration per predicted zone, with correlated
/// angles, from the training drivers alone (leave one training driver out inside each fold).
///
/// Every driver needs labelled frames (a `target` column naming a marker of the markers
/// file) in every evaluated phase, and each phase needs at least 2 drivers.
///
/// Examples:
///   gazemap evaluate --frames sim/frames.csv --markers sim/markers.json --out eval
///   gazemap evaluate --frames f.csv --markers m.json --preset paper --phase driving --out eval
///   gazemap evaluate --frames f.csv --markers m.json --marker-mapping none --out eval-none
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct EvaluateArgs {
    /// Head-pose frames CSV (docs/formats.md).
    #[arg(long, value_name = "CSV")]
    pub frames: PathBuf,
    /// Markers JSON.
    #[arg(long, value_name = "JSON")]
    pub markers: PathBuf,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Evaluate only these phases (repeat the flag; default: every phase with labelled frames).
    #[arg(long, value_enum, value_name = "PHASE")]
    pub phase: Vec<PhaseArg>,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub measure: MeasureArgs,
    /// Fold of Fig. 5: index of the held-out driver in sorted order.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub figure_fold: usize,
}

/// Train the gaze model on every driver's labelled frames, one θ/φ GP pair per phase.
///
/// The model file holds the options (preset, normalization), the GPs in compact binary form
/// and the training drivers; `gazemap predict` reads it.
///
/// Examples:
///   gazemap train --frames sim/frames.csv --markers sim/markers.json --out gaze.model
///   gazemap train --frames f.csv --markers m.json --preset paper --out gaze-paper.model
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct TrainArgs {
    /// Head-pose frames CSV.
    #[arg(long, value_name = "CSV")]
    pub frames: PathBuf,
    /// Markers JSON.
    #[arg(long, value_name = "JSON")]
    pub markers: PathBuf,
    /// Model file to write.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// `--train-sample`: a number of frames (0 means all) or `all`.
fn parse_train_sample(s: &str) -> Result<TrainSample, String> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(TrainSample::All);
    }
    match s.parse::<usize>() {
        Ok(0) => Ok(TrainSample::All),
        Ok(n) => Ok(TrainSample::Random(n)),
        Err(_) => Err(format!("{s:?} is neither a number of frames nor `all`")),
    }
}

fn spinner(message: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{elapsed}]").expect("valid template"),
    );
    bar.set_message(message.to_owned());
    bar.enable_steady_tick(Duration::from_millis(100));
    bar
}

/// Reads frames and markers; malformed records are reported (up to 10) and skipped.
fn read_inputs(frames: &Path, markers: &Path) -> anyhow::Result<(Vec<FrameRecord>, MarkerSet)> {
    let bar = spinner(&format!("reading {}", frames.display()));
    let markers = MarkerSet::read(markers)?;
    // Read without the marker check: an unknown target is an error of the study, not a
    // record to skip.
    let file = read_frames(frames, None)?;
    bar.finish_and_clear();
    report_skipped(&file.skipped);
    Ok((file.records, markers))
}

pub(crate) fn report_skipped(skipped: &[FormatError]) {
    let mut stderr = std::io::stderr().lock();
    for e in skipped.iter().take(10) {
        let _ = writeln!(stderr, "warning: skipped: {e}");
    }
    if skipped.len() > 10 {
        let _ = writeln!(
            stderr,
            "warning: skipped {} more malformed records",
            skipped.len() - 10
        );
    }
}

/// Runs the evaluation with a progress bar over folds and writes the report into `out`.
fn evaluate_and_write(
    records: &[FrameRecord],
    markers: &MarkerSet,
    options: &EvaluationOptions,
    out: &Path,
) -> anyhow::Result<(gazemap_study::Evaluation, Vec<PathBuf>)> {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} evaluating {pos}/{len} folds {wide_bar} [{elapsed}<{eta}] {msg}",
        )
        .expect("valid template"),
    );
    bar.enable_steady_tick(Duration::from_millis(100));
    let bar_ref = Mutex::new(bar.clone());
    let evaluation = gazemap_study::evaluate(records, markers, options, &|p| {
        let bar = bar_ref.lock().expect("progress lock");
        match p {
            EvalProgress::Planned { folds } => bar.set_length(folds as u64),
            EvalProgress::FoldDone { phase, driver } => {
                bar.set_message(format!("{phase} {driver} done"));
                bar.inc(1);
            }
            // Progress events added later: nothing to show.
            _ => {}
        }
    })
    .context("leave-one-driver-out evaluation")?;
    bar.finish_and_clear();

    let bar = spinner("writing the report and figures");
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let mut written = Vec::new();
    let mut text = |name: &str, content: String| -> anyhow::Result<()> {
        let path = out.join(name);
        write_text_atomic(&path, &content)?;
        written.push(path);
        Ok(())
    };
    text("table1.md", report::table1_markdown(&evaluation))?;
    text("table1.csv", report::table1_csv(&evaluation))?;
    text("table1.json", report::table1_json(&evaluation))?;
    text("report.json", report::report_json(&evaluation))?;
    text(
        "report.md",
        format!(
            "# Gaze model evaluation\n\nModel: preset `{}`, normalization {:?}, pose normalization `{}`, region `{}`.\n\n{}\n## Beyond the paper\n\n{}",
            evaluation.model.preset.as_str(),
            evaluation.model.normalization,
            evaluation.pose_normalization.as_str(),
            evaluation.region.as_str(),
            report::table1_markdown(&evaluation),
            report::metrics_markdown(&evaluation)
        ),
    )?;
    for p in &evaluation.phases {
        let png = figure::render_fig5_png(&p.figure)?;
        let path = out.join(format!("fig5_{}.png", p.phase));
        gazemap_formats::write_bytes_atomic(&path, &png)?;
        written.push(path);
    }
    // Reliability diagrams, one per marker group of Table I (held-out drivers, both phases).
    for g in gazemap_study::Group::ALL {
        let png = figure::render_reliability_png(&evaluation, g)?;
        let path = out.join(format!("reliability_{}.png", g.as_str()));
        gazemap_formats::write_bytes_atomic(&path, &png)?;
        written.push(path);
    }
    bar.finish_and_clear();
    Ok((evaluation, written))
}

fn print_summary(
    evaluation: &gazemap_study::Evaluation,
    written: &[PathBuf],
    elapsed: Duration,
) -> anyhow::Result<()> {
    let mut stdout = std::io::stdout().lock();
    writeln!(
        stdout,
        "Table I — coverage of the {} regions (mean over the leave-one-driver-out folds), preset {}:\n",
        evaluation.region.as_str(),
        evaluation.model.preset.as_str()
    )?;
    write!(stdout, "{}", report::table1_terminal(evaluation))?;
    writeln!(stdout)?;
    for p in &evaluation.phases {
        writeln!(
            stdout,
            "{}: 95% region {:.2}% of the sphere (test mean); angular error of μ {:.2}° train, {:.2}° test; NLPD {:.3} train, {:.3} test",
            report::phase_title(p.phase),
            100.0 * p.solid_angle_95_share,
            p.angular_error_deg[0],
            p.angular_error_deg[1],
            p.nlpd[0],
            p.nlpd[1]
        )?;
    }
    if let Some(note) = report::train_sample_note(evaluation) {
        writeln!(stdout, "\n{note}")?;
    }
    writeln!(stdout, "\nin {:.1} s; wrote:", elapsed.as_secs_f64())?;
    for path in written {
        writeln!(stdout, "  {}", path.display())?;
    }
    Ok(())
}

fn phases_of(args: &[PhaseArg]) -> Option<Vec<Phase>> {
    (!args.is_empty()).then(|| {
        let mut p: Vec<Phase> = args.iter().map(|&a| Phase::from(a)).collect();
        p.sort();
        p.dedup();
        p
    })
}

/// The study of `--quick`: 4 drivers, 2 looks per marker.
const QUICK_STUDY: &str = "[study]\nlooks_per_marker = 2\n[drivers]\ncount = 4\nmale = 2\n";

/// Runs `gazemap demo`.
pub fn demo(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    // The output directory is checked before minutes of work, not after.
    if args.out.exists() && !args.out.is_dir() {
        return Err(UsageError(format!(
            "--out {}: exists and is not a directory (the demo writes a directory of reports)",
            args.out.display()
        ))
        .into());
    }
    if args.from_video {
        return demo_from_video(args);
    }
    let started = Instant::now();
    let mut model = args.model.clone();
    if args.quick {
        model.inducing = model.inducing.min(48);
        model.search_frames = model.search_frames.min(1500);
        model.subset = model.subset.min(1000);
        model.calibration_frames = model.calibration_frames.min(1500);
    }
    let params = model.params()?;
    let mut config = if args.quick {
        Config::from_toml_str(QUICK_STUDY, "--quick")?
    } else {
        Config::default()
    };
    if let Some(seed) = args.seed {
        config.study.seed = seed;
    }
    let bar = spinner(&format!("simulating {} drivers", config.drivers.count));
    let study = simulate(&config).context("simulating the study")?;
    bar.finish_and_clear();

    // The recording, the reports, the maps and the attention outputs land as one set (written
    // on this thread): a failure or an interruption leaves an earlier demo's set as it was.
    let (evaluation, written, map_summary) = gazemap_formats::write_together(
        || -> anyhow::Result<_> {
            let bar = spinner("writing the simulated recording");
            let data = args.out.join("data");
            std::fs::create_dir_all(&data).with_context(|| {
                format!("cannot create the output directory {}", data.display())
            })?;
            write_frames(&data.join("frames.csv"), study.frames())?;
            study.markers().write(&data.join("markers.json"))?;
            write_text_atomic(
                &data.join("study.toml"),
                &format!(
                    "# The study simulated by `gazemap demo` (all keys). Parameters: docs/simulator.md.\n\n{}",
                    config.to_toml_string()
                ),
            )?;
            bar.finish_and_clear();

            let records: Vec<FrameRecord> = study.frames().cloned().collect();
            let options = EvaluationOptions {
                model: params,
                phases: None,
                region: args.measure.region.kind(),
                figure_fold: 0,
                train_sample: args.measure.train_sample,
            };
            let (evaluation, mut written) =
                evaluate_and_write(&records, study.markers(), &options, &args.out)?;
            for name in ["frames.csv", "markers.json", "study.toml"] {
                written.push(data.join(name));
            }
            let bar = spinner("drawing the gaze maps (Fig. 6)");
            let maps_started = Instant::now();
            let (maps, mut map_summary) =
                crate::cmd::demo_maps::demo_maps(&records, study.markers(), &args.out, args.quick)?;
            map_summary.push(format!(
            "gaze maps (model fit on the other drivers, prediction, 3 maps, accumulation) in {:.1} s",
            maps_started.elapsed().as_secs_f64()
        ));
            bar.finish_and_clear();
            written.extend(maps);
            let bar = spinner("simulating drives and analysing their attention");
            let attention_started = Instant::now();
            let (attention, attention_summary) = crate::cmd::attend::demo_attention(
                &config,
                &records,
                study.markers(),
                &args.out,
                args.quick,
            )?;
            map_summary.extend(attention_summary);
            map_summary.push(format!(
            "attention (drives, model fits, zones, smoothing, sampled paths, figures) in {:.1} s",
            attention_started.elapsed().as_secs_f64()
        ));
            bar.finish_and_clear();
            written.extend(attention);
            Ok((evaluation, written, map_summary))
        },
    )?;
    print_summary(&evaluation, &written, started.elapsed())?;
    let mut stdout = std::io::stdout().lock();
    for line in map_summary {
        writeln!(stdout, "{line}")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `gazemap demo --from-video`: the model of `--quick` (the reduced study is small).
fn demo_from_video(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let mut model = args.model.clone();
    model.inducing = model.inducing.min(48);
    model.search_frames = model.search_frames.min(1500);
    model.subset = model.subset.min(1000);
    crate::cmd::video::demo_from_video(
        &args.out,
        args.seed,
        &args.video,
        || {
            Ok(EvaluationOptions {
                model: model.params()?,
                phases: None,
                region: args.measure.region.kind(),
                figure_fold: 0,
                train_sample: args.measure.train_sample,
            })
        },
        evaluate_and_write,
    )
}

/// Runs `gazemap evaluate`.
pub fn evaluate(args: &EvaluateArgs) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let params = args.model.params()?;
    let (records, markers) = read_inputs(&args.frames, &args.markers)?;
    let options = EvaluationOptions {
        model: params,
        phases: phases_of(&args.phase),
        region: args.measure.region.kind(),
        figure_fold: args.figure_fold,
        train_sample: args.measure.train_sample,
    };
    // The report's files land together or not at all (an interrupted run keeps an old set).
    let (evaluation, written) = gazemap_formats::write_together(|| {
        evaluate_and_write(&records, &markers, &options, &args.out)
    })
    .with_context(|| format!("evaluating {}", args.frames.display()))?;
    print_summary(&evaluation, &written, started.elapsed())?;
    Ok(ExitCode::SUCCESS)
}

/// Runs `gazemap train`.
pub fn train(args: &TrainArgs) -> anyhow::Result<ExitCode> {
    gazemap_formats::check_output(&args.out, &[&args.frames, &args.markers])?;
    let params = args.model.params()?;
    // Refused before reading the inputs; the flag as the user spelled it.
    params.check_storable().with_context(|| {
        let flag = args.model.conformal_method.to_possible_value();
        format!(
            "train --conformal-method {}: a model file cannot carry these regions",
            flag.as_ref().map_or("?", |v| v.get_name())
        )
    })?;
    let (records, markers) = read_inputs(&args.frames, &args.markers)?;
    let bar = spinner("fitting");
    let model = params
        .fit(records.iter(), &markers, &mut |phase, angle, event| match event {
            gazemap_gp::FitEvent::Iteration {
                iteration,
                log_marginal_likelihood,
                ..
            } => bar.set_message(format!(
                "fitting {phase} {}: iteration {iteration}, log marginal likelihood {log_marginal_likelihood:.1}",
                angle.as_str()
            )),
            gazemap_gp::FitEvent::Stage(stage) => {
                bar.set_message(format!("fitting {phase} {}: {stage}", angle.as_str()))
            }
            // Run starts, and events added later: nothing to show.
            _ => {}
        })
        .with_context(|| format!("training on {}", args.frames.display()))?;
    bar.finish_and_clear();
    let bytes = model.to_bytes();
    gazemap_formats::write_bytes_atomic(&args.out, &bytes)?;
    let mut stdout = std::io::stdout().lock();
    for (phase, m) in model.phases() {
        writeln!(
            stdout,
            "{phase}: {} frames of {} drivers; θ GP σf {:.4} ℓ {:.3} σn{centre} {:.4}; φ GP σf {:.4} ℓ {:.3} σn{centre} {:.4}",
            m.frames,
            m.drivers.len(),
            m.theta.hyperparameters().sigma_f,
            m.theta.hyperparameters().length_scale[0],
            m.theta.hyperparameters().sigma_n,
            m.phi.hyperparameters().sigma_f,
            m.phi.hyperparameters().length_scale[0],
            m.phi.hyperparameters().sigma_n,
            centre = if m.theta.hyperparameters().noise.is_some() {
                " (at the centre of the data; input-dependent noise)"
            } else {
                ""
            },
        )?;
    }
    writeln!(stdout, "wrote {}", args.out.display())?;
    Ok(ExitCode::SUCCESS)
}
