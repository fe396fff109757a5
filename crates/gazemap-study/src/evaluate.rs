//! Leave-one-driver-out evaluation (paper, Sec. VI): for each phase and each driver, the θ/φ
//! GPs are fitted (hyperparameters included) on the other drivers' labelled frames of that phase
//! and tested on the held-out driver's, whose normalization uses only their own frames. Folds
//! run in parallel (rayon); the results do not depend on the number of threads.
//!
//! Per fold and split (train, test) it measures:
//!
//! - **coverage**: the share of labelled frames whose true (θ, φ) lies in the predicted region
//!   of level 50, 75 and 95% ([`crate::region`]), for all markers and the paper's three groups
//!   ([`Group`]); Table I is the **mean over folds** of these shares, as the paper;
//! - **NLPD**: the mean negative log predictive density of the true (θ, φ), nats (radians);
//! - **angular error**: the mean great-circle angle between the predicted mean direction and
//!   the true direction, both mapped to the driver-camera frame, degrees;
//! - on the test split, the mean **solid angle of the 95% region**, as a share of the sphere
//!   (the physical one: with the area factor of the map to the driver-camera frame when the
//!   marker mapping distorts directions).
//!
//! Per marker, the counts are pooled over folds. One fold's normalized distances (Eq. 3) are kept
//! for Fig. 5.
//!
//! **Test frames are always all evaluated.** The train split is measured on every training
//! frame or, with [`TrainSample::Random`] (the default, [`DEFAULT_TRAIN_SAMPLE`] frames), on a
//! seeded random sample of each fold's training frames drawn without replacement: an exact GP
//! of the `paper` preset costs O(2000²) per predicted frame, and each fold has about 47,000
//! training frames. The sample's binomial standard error (with the finite-population
//! correction, since the sample is drawn from the fold's training frames) is reported per fold
//! and for Table I's mean over folds ([`FoldResult::train_sample_se`],
//! [`PhaseEvaluation::train_sample_se`]); it is 0 when every frame is used. The sample decides
//! only which frames are *measured*: the GPs are fitted exactly as without it.

use std::collections::{BTreeMap, BTreeSet};

use gazemap_formats::{FrameRecord, MarkerSet, Phase, TableGroup};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::StudyError;
use crate::model::{Angle, PhaseModel, Preset, TargetFrame, ValidGazeModelParams};
use crate::normalize::{Normalizer, Sample};
use crate::region::{ConfidenceRegion, RegionKind, TABLE_LEVELS, normalized_distance};

/// The marker groups of Table I (ids of the paper's Fig. 1(b)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Every marker.
    All,
    /// Windshield near the frontal gaze: 1, 2, 5, 6, 10, 11.
    LeftWindshield,
    /// Windshield to the driver's right: 3, 4, 7, 8, 9, 12, 13.
    RightWindshield,
    /// Mirrors, side windows, speedometer, radio, gear: 14–21.
    OutsideWindshield,
}

impl Group {
    /// The groups, in Table I's order.
    pub const ALL: [Group; 4] = [
        Group::All,
        Group::LeftWindshield,
        Group::RightWindshield,
        Group::OutsideWindshield,
    ];

    /// The key in table1.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Group::All => "all",
            Group::LeftWindshield => "left_windshield",
            Group::RightWindshield => "right_windshield",
            Group::OutsideWindshield => "outside_windshield",
        }
    }

    /// Table I's column title.
    pub fn title(self) -> &'static str {
        match self {
            Group::All => "All Markers",
            Group::LeftWindshield => "Left Windshield",
            Group::RightWindshield => "Right Windshield",
            Group::OutsideWindshield => "Outside Windshield",
        }
    }

    /// The group of a file's [`TableGroup`].
    pub fn from_table_group(g: TableGroup) -> Self {
        match g {
            TableGroup::LeftWindshield => Group::LeftWindshield,
            TableGroup::RightWindshield => Group::RightWindshield,
            TableGroup::OutsideWindshield => Group::OutsideWindshield,
        }
    }

    /// Whether a marker id of the **paper's numbering** belongs to the group (ids outside 1–21
    /// are only in `All`). The evaluation resolves groups from the markers file instead
    /// ([`TableGroups`]); this is its default for a paper-numbered car.
    pub fn contains(self, marker: u32) -> bool {
        match self {
            Group::All => true,
            Group::LeftWindshield => matches!(marker, 1 | 2 | 5 | 6 | 10 | 11),
            Group::RightWindshield => matches!(marker, 3 | 4 | 7 | 8 | 9 | 12 | 13),
            Group::OutsideWindshield => (14..=21).contains(&marker),
        }
    }
}

/// How the groups of a markers file were resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupSource {
    /// Every marker declares its `table_group`.
    File,
    /// No marker declares one and the car is numbered as the paper's (ids 1–21 with the
    /// paper's kinds: 1–13 windshield, 14–16 mirrors, 17–18 side windows, 19 speedometer,
    /// 20 radio, 21 gear): the paper's ids.
    PaperIds,
    /// Some or none declare one and the car is not the paper's: declared groups where given;
    /// otherwise mirrors, side windows, speedometer, radio and gear are outside the
    /// windshield, and windshield or other markers without a key are in no group but `All`.
    Rule,
}

/// Each marker's group in Table I, resolved once from the markers file: a marker's own
/// `table_group` key when it has one; otherwise the paper's ids for a paper-numbered car
/// ([`GroupSource::PaperIds`]) or the rule of [`GroupSource::Rule`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableGroups {
    /// Marker id → its group (`None`: only in `All`).
    pub of: BTreeMap<u32, Option<Group>>,
    /// How the groups were resolved.
    pub source: GroupSource,
}

impl TableGroups {
    /// Resolves the groups of a car's markers.
    pub fn from_markers(markers: &MarkerSet) -> Self {
        use gazemap_formats::MarkerGroup as K;
        let declared = markers.iter().filter(|m| m.table_group.is_some()).count();
        let paper_kind = |id: u32| match id {
            1..=13 => Some(K::Windshield),
            14..=16 => Some(K::Mirror),
            17 | 18 => Some(K::SideWindow),
            19 => Some(K::Speedometer),
            20 => Some(K::Radio),
            21 => Some(K::Gear),
            _ => None,
        };
        let paper_numbered =
            markers.len() == 21 && markers.iter().all(|m| paper_kind(m.id) == Some(m.group));
        let source = if declared == markers.len() {
            GroupSource::File
        } else if paper_numbered {
            GroupSource::PaperIds
        } else {
            GroupSource::Rule
        };
        let of = markers
            .iter()
            .map(|m| {
                let g = match (m.table_group, source) {
                    (Some(g), _) => Some(Group::from_table_group(g)),
                    (None, GroupSource::PaperIds) => [
                        Group::LeftWindshield,
                        Group::RightWindshield,
                        Group::OutsideWindshield,
                    ]
                    .into_iter()
                    .find(|g| g.contains(m.id)),
                    (None, _) => match m.group {
                        K::Windshield | K::Other => None,
                        _ => Some(Group::OutsideWindshield),
                    },
                };
                (m.id, g)
            })
            .collect();
        Self { of, source }
    }

    /// The group of a marker (`None`: only in `All`, also for an unknown id).
    pub fn group(&self, marker: u32) -> Option<Group> {
        self.of.get(&marker).copied().flatten()
    }

    /// Whether a marker is in a group of the table (every marker is in `All`).
    pub fn contains(&self, group: Group, marker: u32) -> bool {
        group == Group::All || self.group(marker) == Some(group)
    }
}

/// The nominal levels of the reliability diagram: 5%, 10%, …, 95%.
pub const RELIABILITY_LEVELS: [f64; 19] = [
    0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50, 0.55, 0.60, 0.65, 0.70, 0.75, 0.80,
    0.85, 0.90, 0.95,
];

/// Training or test frames of a fold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// The training drivers' frames.
    Train,
    /// The held-out driver's frames.
    Test,
}

impl Split {
    /// Both, in Table I's order.
    pub const ALL: [Split; 2] = [Split::Train, Split::Test];

    /// The key in table1.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// Default size of the per-fold random sample of training frames that measures the train split:
/// the binomial standard error of a fold's 95% train coverage near 0.93 is then
/// √(0.93 · 0.07 / 5000) ≈ 0.36 percentage points, and that of Table I's mean over 16 folds
/// about 0.09 points, below the table's last digit.
pub const DEFAULT_TRAIN_SAMPLE: usize = 5000;

/// Which training frames of a fold measure the train split (coverage, NLPD, angular error,
/// Fig. 5's training points). Fitting always uses every training frame the preset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainSample {
    /// Every training frame.
    All,
    /// A random sample of this many training frames per fold (every frame when the fold has
    /// no more, or with 0), drawn without replacement and seeded by the model seed, the phase and the
    /// fold: the same for any number of threads.
    Random(usize),
}

impl Default for TrainSample {
    /// [`TrainSample::Random`] of [`DEFAULT_TRAIN_SAMPLE`] frames.
    fn default() -> Self {
        TrainSample::Random(DEFAULT_TRAIN_SAMPLE)
    }
}

impl std::fmt::Display for TrainSample {
    /// `all`, or the sample size (the command line's `--train-sample` value).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrainSample::All => f.write_str("all"),
            TrainSample::Random(n) => write!(f, "{n}"),
        }
    }
}

impl TrainSample {
    /// The indices (sorted) of the frames of a fold's `n` training frames that are measured.
    /// `stream` distinguishes the folds of a phase and the phases.
    pub fn indices(self, n: usize, seed: u64, stream: u64) -> Vec<usize> {
        match self {
            TrainSample::Random(m) if m > 0 && m < n => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ TRAIN_SAMPLE_SALT);
                rng.set_stream(stream);
                let mut idx = rand::seq::index::sample(&mut rng, n, m).into_vec();
                idx.sort_unstable();
                idx
            }
            _ => (0..n).collect(),
        }
    }
}

/// Separates the train sample's random stream from the model's (subsets, k-means++).
const TRAIN_SAMPLE_SALT: u64 = 0x7472_6169_6e5f_7361;

/// Binomial standard error of a coverage `c` measured on `n` of `total` frames drawn without
/// replacement: `√(c(1 − c)/n · (total − n)/(total − 1))`; 0 when every frame is measured.
pub fn sample_standard_error(c: f64, n: usize, total: usize) -> f64 {
    if n == 0 || n >= total {
        return 0.0;
    }
    let fpc = (total - n) as f64 / (total - 1) as f64;
    (c * (1.0 - c) / n as f64 * fpc).sqrt()
}

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvaluationOptions {
    /// The model.
    pub model: ValidGazeModelParams,
    /// The phases (default: every phase with labelled frames).
    pub phases: Option<Vec<Phase>>,
    /// The region definition.
    pub region: RegionKind,
    /// The fold whose distances are kept for Fig. 5: index of the held-out driver among the
    /// phase's drivers in sorted order (an index no phase has is an error).
    pub figure_fold: usize,
    /// The training frames that measure the train split (test frames: always all).
    pub train_sample: TrainSample,
}

/// Progress of an evaluation.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum EvalProgress {
    /// Samples are ready: this many folds will run.
    Planned {
        /// Number of folds over all phases.
        folds: usize,
    },
    /// A fold finished.
    FoldDone {
        /// Phase.
        phase: Phase,
        /// Held-out driver.
        driver: String,
    },
}

/// Counts of frames inside the regions of the three levels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Frames.
    pub n: usize,
    /// Frames inside the 50, 75, 95% regions.
    pub inside: [usize; 3],
}

impl Counts {
    fn add(&mut self, inside: [bool; 3]) {
        self.n += 1;
        for (c, i) in self.inside.iter_mut().zip(inside) {
            *c += usize::from(i);
        }
    }

    /// The coverages, or `None` with no frames.
    pub fn coverage(&self) -> Option<[f64; 3]> {
        (self.n > 0).then(|| self.inside.map(|k| k as f64 / self.n as f64))
    }
}

/// The measures of one split of one fold.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SplitResult {
    /// Counts per group, in [`Group::ALL`] order.
    pub groups: [Counts; 4],
    /// Mean negative log predictive density, nats.
    pub nlpd: f64,
    /// Mean angular error of the predicted mean, degrees.
    pub angular_error_deg: f64,
}

/// Fitted hyperparameters of one GP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GpSummary {
    /// σf, radians.
    pub sigma_f: f64,
    /// ℓ (normalized input units).
    pub length_scale: f64,
    /// σn, radians.
    pub sigma_n: f64,
    /// Linear basis coefficients β̂ (intercept first).
    pub beta: Vec<f64>,
    /// Whether the hyperparameter search converged.
    pub converged: bool,
    /// Iterations of the search.
    pub iterations: usize,
}

/// One fold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FoldResult {
    /// Phase.
    pub phase: Phase,
    /// The held-out driver.
    pub test_driver: String,
    /// The drivers whose frames trained the GPs (as the fitted model records them).
    pub train_drivers: Vec<String>,
    /// Training frames (every one is given to the fit).
    pub n_train: usize,
    /// Training frames measured for the train split (the sample; `n_train` with all).
    pub n_train_evaluated: usize,
    /// Binomial standard error of the train coverage from the sample, `[group][level]`
    /// (see [`sample_standard_error`]; 0 when every training frame is measured).
    pub train_sample_se: [[f64; 3]; 4],
    /// Test frames.
    pub n_test: usize,
    /// θ GP.
    pub theta: GpSummary,
    /// φ GP.
    pub phi: GpSummary,
    /// Training split.
    pub train: SplitResult,
    /// Test split.
    pub test: SplitResult,
    /// The drivers whose held-out scores calibrated the model (`calibrated` only; never the
    /// test driver).
    pub calibration_drivers: Vec<String>,
    /// The fold's calibration (`calibrated` only).
    #[serde(skip)]
    pub calibration: Option<crate::conformal::Calibration>,
    /// Test frames inside the ellipse of each [`RELIABILITY_LEVELS`] level, per group
    /// (`[group][level]`; the frames per group are `test.groups[g].n`).
    #[serde(skip)]
    pub reliability: [[usize; 19]; 4],
    /// Mean solid angle of the test frames' 95% regions, steradians.
    pub solid_angle_95_sr: f64,
    /// The same as a share of the sphere.
    pub solid_angle_95_share: f64,
    /// Marker id → (train, test) counts and the test angular-error sum (degrees).
    #[serde(skip)]
    pub per_marker: BTreeMap<u32, MarkerCounts>,
}

/// Per-marker counts of one fold (or pooled).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MarkerCounts {
    /// Training frames.
    pub train: Counts,
    /// Test frames.
    pub test: Counts,
    /// Sum of the test frames' angular errors, degrees.
    pub test_error_sum_deg: f64,
}

/// Normalized distances (Eq. 3) of one fold, for Fig. 5.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureData {
    /// Phase.
    pub phase: Phase,
    /// The held-out driver.
    pub test_driver: String,
    /// (dθ, dφ) of every training frame.
    pub train: Vec<[f64; 2]>,
    /// (dθ, dφ) of every test frame.
    pub test: Vec<[f64; 2]>,
}

/// A per-marker row (pooled over folds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerRow {
    /// Marker id.
    pub marker: u32,
    /// Its group in Table I (`None`: only in all markers).
    pub group: Option<Group>,
    /// Marker name.
    pub name: String,
    /// Test frames.
    pub n_test: usize,
    /// Test coverage at 50, 75, 95%.
    pub test_coverage: [f64; 3],
    /// Training coverage at 50, 75, 95%.
    pub train_coverage: [f64; 3],
    /// Mean test angular error of μ, degrees.
    pub test_angular_error_deg: f64,
}

/// The evaluation of one phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseEvaluation {
    /// Phase.
    pub phase: Phase,
    /// Folds, in sorted order of the held-out driver.
    pub folds: Vec<FoldResult>,
    /// Table I: mean over folds of the coverage, `[group][split][level]`.
    pub table: [[[f64; 3]; 2]; 4],
    /// Standard error of Table I's train entries from the train sample, `[group][level]`:
    /// `√(Σ SE_k²) / K` over the K folds (the folds' samples are independent); 0 with every
    /// training frame.
    pub train_sample_se: [[f64; 3]; 4],
    /// Training frames measured, summed over folds, and training frames in all, summed over
    /// folds.
    pub train_frames_evaluated: [usize; 2],
    /// Mean over folds of the NLPD, (train, test).
    pub nlpd: [f64; 2],
    /// Mean over folds of the angular error, degrees, (train, test).
    pub angular_error_deg: [f64; 2],
    /// Mean over folds of the mean 95% solid angle (test), share of the sphere.
    pub solid_angle_95_share: f64,
    /// Reliability diagram: mean over folds of the test coverage of the ellipse at each
    /// [`RELIABILITY_LEVELS`] level, `[group][level]` (as Table I).
    pub reliability: [[f64; 19]; 4],
    /// Per marker, pooled over folds.
    pub markers: Vec<MarkerRow>,
    /// One fold's normalized distances.
    pub figure: FigureData,
}

/// A whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The model options.
    pub model: crate::model::GazeModelParams,
    /// The normalization's location and scale (issue 16; not among the serialized options).
    pub pose_normalization: crate::PoseNormalization,
    /// The region definition.
    pub region: RegionKind,
    /// The training frames that measured the train split.
    pub train_sample: TrainSample,
    /// Each marker's group in Table I, as resolved from the markers file.
    pub table_groups: TableGroups,
    /// Per phase.
    pub phases: Vec<PhaseEvaluation>,
}

/// The labelled samples of a fold: (training, test) — every sample of another driver trains,
/// every sample of `test_driver` tests.
pub fn split_fold<'a>(
    samples: &[&'a Sample],
    test_driver: &str,
) -> (Vec<&'a Sample>, Vec<&'a Sample>) {
    samples.iter().partition(|s| s.driver != test_driver)
}

/// Checks the data and returns the samples of each evaluated phase with their drivers.
struct Prepared {
    normalizer: Normalizer,
    samples: Vec<Sample>,
    phases: Vec<(Phase, Vec<String>)>,
}

fn prepare(
    records: &[FrameRecord],
    markers: &MarkerSet,
    options: &EvaluationOptions,
) -> Result<Prepared, StudyError> {
    let normalization = options.model.params().normalization;
    // Unknown markers first (they are errors even on frames without a pose).
    crate::targets::labelled_targets(records.iter(), markers)?;
    let method = options.model.params().pose_normalization;
    // Road-anchored: every driver's own road pose; the scale pooled over all drivers here is
    // replaced in each fold by that of the fold's training drivers (`run_job`).
    let scales = if method.uses_pooled_scale() {
        crate::pose_norm::pooled_scales(records.iter(), normalization)?
    } else {
        BTreeMap::new()
    };
    let normalizer = Normalizer::fit_method(records.iter(), normalization, method, &scales)?;
    let samples = normalizer.samples(records.iter(), markers)?;
    if samples.is_empty() {
        return Err(StudyError::NoLabelledFrames {
            what: "the frames".to_owned(),
        });
    }
    let mut per_phase: BTreeMap<Phase, BTreeSet<&str>> = BTreeMap::new();
    for s in &samples {
        per_phase.entry(s.phase).or_default().insert(&s.driver);
    }
    let phases: Vec<Phase> = match &options.phases {
        Some(p) => p.clone(),
        None => per_phase.keys().copied().collect(),
    };
    let all_drivers: BTreeSet<&str> = phases
        .iter()
        .filter_map(|p| per_phase.get(p))
        .flatten()
        .copied()
        .collect();
    let mut out = Vec::new();
    for phase in phases {
        let drivers = per_phase.get(&phase).cloned().unwrap_or_default();
        if drivers.is_empty() {
            return Err(StudyError::NoLabelledFrames {
                what: format!("phase {phase}"),
            });
        }
        if let Some(d) = all_drivers.iter().find(|d| !drivers.contains(*d)) {
            return Err(StudyError::DriverMissingPhase {
                driver: (*d).to_owned(),
                phase,
            });
        }
        if drivers.len() < 2 {
            return Err(StudyError::TooFewDrivers {
                phase,
                count: drivers.len(),
                drivers: drivers.iter().copied().collect::<Vec<_>>().join(", "),
            });
        }
        out.push((phase, drivers.into_iter().map(str::to_owned).collect()));
    }
    Ok(Prepared {
        normalizer,
        samples,
        phases: out,
    })
}

/// Runs the leave-one-driver-out evaluation. `progress` is called from worker threads.
pub fn evaluate(
    records: &[FrameRecord],
    markers: &MarkerSet,
    options: &EvaluationOptions,
    progress: &(dyn Fn(EvalProgress) + Sync),
) -> Result<Evaluation, StudyError> {
    let prepared = prepare(records, markers, options)?;
    if options.model.params().preset == Preset::Calibrated && options.region != RegionKind::Ellipse
    {
        return Err(StudyError::InvalidModelOption {
            key: "region".into(),
            value: options.region.as_str().into(),
            reason: "the calibrated preset calibrates ellipses: use the ellipse region".into(),
        });
    }
    let groups = TableGroups::from_markers(markers);
    // The fold of Fig. 5 must exist in every phase (it was clamped silently; issue 17).
    if let Some((phase, drivers)) = prepared
        .phases
        .iter()
        .find(|(_, d)| options.figure_fold >= d.len())
    {
        return Err(StudyError::InvalidModelOption {
            key: "figure_fold".into(),
            value: options.figure_fold.to_string(),
            reason: format!(
                "the {phase} phase has {} drivers: the fold is 0 to {}",
                drivers.len(),
                drivers.len() - 1
            ),
        });
    }
    let jobs: Vec<(Phase, usize, &str)> = prepared
        .phases
        .iter()
        .flat_map(|(phase, drivers)| {
            drivers
                .iter()
                .enumerate()
                .map(move |(k, d)| (*phase, k, d.as_str()))
        })
        .collect();
    progress(EvalProgress::Planned { folds: jobs.len() });
    let by_phase: BTreeMap<Phase, Vec<&Sample>> =
        prepared.samples.iter().fold(BTreeMap::new(), |mut m, s| {
            m.entry(s.phase).or_insert_with(Vec::new).push(s);
            m
        });
    // Road-anchored: each driver's Eq. 1 statistics, whose pooled σ over a fold's training
    // drivers scales that fold (the held-out driver's spread never enters it).
    let driver_stats = options
        .model
        .params()
        .pose_normalization
        .uses_pooled_scale()
        .then(|| {
            crate::normalize::group_stats(records.iter(), options.model.params().normalization)
        });
    let results: Vec<(FoldResult, Option<FigureData>)> = jobs
        .par_iter()
        .map(|&(phase, k, driver)| {
            let keep_figure = k == options.figure_fold;
            let stream = ((phase as u64) << 32) | k as u64;
            let fold = match &driver_stats {
                None => None,
                Some(stats) => {
                    let scale = crate::pose_norm::pooled_scale(
                        stats
                            .iter()
                            .filter(|((d, p), _)| *p == phase && d != driver)
                            .filter_map(|(_, s)| s.as_ref().ok()),
                    )
                    .ok_or_else(|| StudyError::NoLabelledFrames {
                        what: format!("the training drivers of the {phase} fold of {driver}"),
                    })?;
                    crate::pose_norm::check_scale(phase, &scale)?;
                    let n = prepared.normalizer.with_scale(phase, scale);
                    let samples =
                        n.samples(records.iter().filter(|r| r.phase == phase), markers)?;
                    Some((n, samples))
                }
            };
            let (normalizer, samples): (&Normalizer, Vec<&Sample>) = match &fold {
                Some((n, s)) => (n, s.iter().collect()),
                None => (&prepared.normalizer, by_phase[&phase].clone()),
            };
            let r = run_fold(
                &samples,
                driver,
                normalizer,
                (markers, &groups),
                options,
                keep_figure,
                stream,
            );
            progress(EvalProgress::FoldDone {
                phase,
                driver: driver.to_owned(),
            });
            r
        })
        .collect::<Result<_, _>>()?;

    let mut phases = Vec::new();
    let mut results = results.into_iter();
    for (phase, drivers) in &prepared.phases {
        let mut folds = Vec::with_capacity(drivers.len());
        let mut figure = None;
        for _ in drivers {
            let (fold, fig) = results.next().expect("one result per job");
            if fig.is_some() {
                figure = fig;
            }
            folds.push(fold);
        }
        phases.push(aggregate(
            *phase,
            folds,
            figure.expect("one fold keeps its figure"),
            markers,
            &groups,
        ));
    }
    Ok(Evaluation {
        model: *options.model.params(),
        pose_normalization: options.model.params().pose_normalization,
        region: options.region,
        train_sample: options.train_sample,
        table_groups: groups,
        phases,
    })
}

fn gp_summary(m: &gazemap_gp::GpModel, search: &gazemap_gp::FitReport) -> GpSummary {
    let h = m.hyperparameters();
    GpSummary {
        sigma_f: h.sigma_f,
        length_scale: h.length_scale[0],
        sigma_n: h.sigma_n,
        beta: m.beta().to_vec(),
        converged: search.converged,
        iterations: search.iterations,
    }
}

/// Fits and measures one fold.
fn run_fold(
    samples: &[&Sample],
    test_driver: &str,
    normalizer: &Normalizer,
    (markers, groups): (&MarkerSet, &TableGroups),
    options: &EvaluationOptions,
    keep_figure: bool,
    stream: u64,
) -> Result<(FoldResult, Option<FigureData>), StudyError> {
    let (train, test) = split_fold(samples, test_driver);
    let phase = samples[0].phase;
    let mut model: PhaseModel = options
        .model
        .fit_phase(&train, &mut |_: Angle, _: &gazemap_gp::FitEvent| {})?;
    if options.model.params().preset == Preset::Calibrated {
        // The calibration sees the training drivers only (`train`), never `test_driver`.
        model.calibration = Some(crate::conformal::calibrate(
            &options.model,
            &model,
            &train,
            normalizer,
            markers,
            groups,
        )?);
    }
    let mut reliability = [[0usize; 19]; 4];
    let measured: Vec<&Sample> = options
        .train_sample
        .indices(train.len(), options.model.params().seed, stream)
        .into_iter()
        .map(|i| train[i])
        .collect();
    let mapping = options.model.params().normalization.markers;
    let mut per_marker: BTreeMap<u32, MarkerCounts> = BTreeMap::new();
    let mut figure = keep_figure.then(|| FigureData {
        phase,
        test_driver: test_driver.to_owned(),
        train: Vec::new(),
        test: Vec::new(),
    });
    let mut solid = (0.0, 0usize);
    let mut splits = [SplitResult::default(), SplitResult::default()];
    for (split, set) in [(Split::Train, &measured), (Split::Test, &test)] {
        let inputs: Vec<[f64; 6]> = set.iter().map(|s| s.input).collect();
        let predictions = model.predict(&inputs)?;
        let result = &mut splits[split as usize];
        let (mut nlpd, mut err) = (0.0, 0.0);
        // Frames of a driver share the target frame: look it up once per driver.
        let mut frames: BTreeMap<&str, TargetFrame> = BTreeMap::new();
        for (s, d) in set.iter().zip(&predictions) {
            let frame = match frames.get(s.driver.as_str()) {
                Some(f) => *f,
                None => {
                    let f = TargetFrame::new(mapping, normalizer.stats(&s.driver, phase)?);
                    frames.insert(&s.driver, f);
                    f
                }
            };
            let (t, p) = (s.target.theta, s.target.phi);
            // The score of the truth, its thresholds at the table's and the diagram's levels,
            // the 95% region and the density: calibrated, or the model's own χ² ellipses.
            let (inside, reliable, r95, nll) = match &model.calibration {
                Some(c) => {
                    let g = c.apply(normalizer.stats(&s.driver, phase)?, &s.input, *d);
                    let score = g.score(t, p);
                    let mut inside = [false; 3];
                    for (i, &l) in TABLE_LEVELS.iter().enumerate() {
                        inside[i] = score <= g.threshold(l)?;
                    }
                    let mut reliable = [false; 19];
                    for (i, &l) in RELIABILITY_LEVELS.iter().enumerate() {
                        reliable[i] = score <= g.threshold(l)?;
                    }
                    (inside, reliable, g.region(0.95)?, g.neg_log_density(t, p))
                }
                None => {
                    let regions: Vec<ConfidenceRegion> = TABLE_LEVELS
                        .iter()
                        .map(|&l| d.region(options.region, l))
                        .collect::<Result<_, _>>()?;
                    let m2 = d.mahalanobis2(t, p);
                    let mut reliable = [false; 19];
                    for (i, &l) in RELIABILITY_LEVELS.iter().enumerate() {
                        reliable[i] = m2 <= crate::region::chi2_2dof_radius(l)?.powi(2);
                    }
                    (
                        [0, 1, 2].map(|k| regions[k].contains(t, p)),
                        reliable,
                        regions[2],
                        d.neg_log_density(t, p),
                    )
                }
            };
            for (gi, (g, counts)) in Group::ALL.iter().zip(result.groups.iter_mut()).enumerate() {
                if groups.contains(*g, s.marker) {
                    counts.add(inside);
                    if split == Split::Test {
                        for (c, r) in reliability[gi].iter_mut().zip(reliable) {
                            *c += usize::from(r);
                        }
                    }
                }
            }
            nlpd += nll;
            let mean = gazemap_geometry::GazeAngles::new(d.theta, d.phi);
            let e = frame
                .to_camera(&mean)
                .angle_to(&frame.to_camera(&s.target))
                .to_degrees();
            err += e;
            let m = per_marker.entry(s.marker).or_default();
            match split {
                Split::Train => m.train.add(inside),
                Split::Test => {
                    m.test.add(inside);
                    m.test_error_sum_deg += e;
                    solid.0 += if frame.preserves_area() {
                        r95.solid_angle()
                    } else {
                        r95.solid_angle_with(|th, ph| frame.area_factor(th, ph))
                    };
                    solid.1 += 1;
                }
            }
            if let Some(f) = figure.as_mut() {
                let dist = [
                    normalized_distance(t, d.theta, d.sd_theta),
                    normalized_distance(p, d.phi, d.sd_phi),
                ];
                match split {
                    Split::Train => f.train.push(dist),
                    Split::Test => f.test.push(dist),
                }
            }
        }
        let n = set.len().max(1) as f64;
        result.nlpd = nlpd / n;
        result.angular_error_deg = err / n;
    }
    let solid_angle_95_sr = solid.0 / solid.1.max(1) as f64;
    let [train_split, test_split] = splits;
    let mut train_sample_se = [[0.0; 3]; 4];
    for (g, (se, counts)) in Group::ALL
        .iter()
        .zip(train_sample_se.iter_mut().zip(&train_split.groups))
    {
        let total = train
            .iter()
            .filter(|s| groups.contains(*g, s.marker))
            .count();
        if let Some(c) = counts.coverage() {
            *se = c.map(|c| sample_standard_error(c, counts.n, total));
        }
    }
    Ok((
        FoldResult {
            phase,
            test_driver: test_driver.to_owned(),
            train_drivers: model.drivers.clone(),
            n_train: train.len(),
            n_train_evaluated: measured.len(),
            train_sample_se,
            n_test: test.len(),
            calibration_drivers: model
                .calibration
                .as_ref()
                .map(|c| c.drivers.clone())
                .unwrap_or_default(),
            calibration: model.calibration.clone(),
            reliability,
            theta: gp_summary(&model.theta, &model.search[0]),
            phi: gp_summary(&model.phi, &model.search[1]),
            train: train_split,
            test: test_split,
            solid_angle_95_sr,
            solid_angle_95_share: ConfidenceRegion::sphere_share(solid_angle_95_sr),
            per_marker,
        },
        figure,
    ))
}

/// Mean of the values that exist.
fn mean_of(values: impl Iterator<Item = Option<f64>>) -> f64 {
    let (s, n) = values
        .flatten()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

fn aggregate(
    phase: Phase,
    folds: Vec<FoldResult>,
    figure: FigureData,
    markers: &MarkerSet,
    groups: &TableGroups,
) -> PhaseEvaluation {
    let mut table = [[[f64::NAN; 3]; 2]; 4];
    for (g, row) in table.iter_mut().enumerate() {
        for (s, cell) in row.iter_mut().enumerate() {
            for (l, v) in cell.iter_mut().enumerate() {
                *v = mean_of(folds.iter().map(|f| {
                    let split = if s == 0 { &f.train } else { &f.test };
                    split.groups[g].coverage().map(|c| c[l])
                }));
            }
        }
    }
    let mut train_sample_se = [[0.0; 3]; 4];
    for (g, row) in train_sample_se.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            // Folds without frames of the group do not enter the mean (as in the table).
            let (sum_sq, k) = folds
                .iter()
                .filter(|f| f.train.groups[g].n > 0)
                .fold((0.0, 0usize), |(s, k), f| {
                    (s + f.train_sample_se[g][l].powi(2), k + 1)
                });
            *v = if k == 0 {
                0.0
            } else {
                sum_sq.sqrt() / k as f64
            };
        }
    }
    let train_frames_evaluated = [
        folds.iter().map(|f| f.n_train_evaluated).sum(),
        folds.iter().map(|f| f.n_train).sum(),
    ];
    let split_mean = |get: fn(&SplitResult) -> f64| {
        [
            mean_of(folds.iter().map(|f| Some(get(&f.train)))),
            mean_of(folds.iter().map(|f| Some(get(&f.test)))),
        ]
    };
    let nlpd = split_mean(|s| s.nlpd);
    let angular_error_deg = split_mean(|s| s.angular_error_deg);
    let solid_angle_95_share = mean_of(folds.iter().map(|f| Some(f.solid_angle_95_share)));
    let mut reliability = [[f64::NAN; 19]; 4];
    for (g, row) in reliability.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            *v = mean_of(folds.iter().map(|f| {
                let n = f.test.groups[g].n;
                (n > 0).then(|| f.reliability[g][l] as f64 / n as f64)
            }));
        }
    }
    let mut pooled: BTreeMap<u32, MarkerCounts> = BTreeMap::new();
    for f in &folds {
        for (id, c) in &f.per_marker {
            let p = pooled.entry(*id).or_default();
            p.train.n += c.train.n;
            p.test.n += c.test.n;
            for k in 0..3 {
                p.train.inside[k] += c.train.inside[k];
                p.test.inside[k] += c.test.inside[k];
            }
            p.test_error_sum_deg += c.test_error_sum_deg;
        }
    }
    let markers = pooled
        .into_iter()
        .map(|(id, c)| MarkerRow {
            marker: id,
            group: groups.group(id),
            name: markers.get(id).map(|m| m.name.clone()).unwrap_or_default(),
            n_test: c.test.n,
            test_coverage: c.test.coverage().unwrap_or([f64::NAN; 3]),
            train_coverage: c.train.coverage().unwrap_or([f64::NAN; 3]),
            test_angular_error_deg: c.test_error_sum_deg / c.test.n.max(1) as f64,
        })
        .collect();
    PhaseEvaluation {
        phase,
        folds,
        table,
        train_sample_se,
        train_frames_evaluated,
        nlpd,
        angular_error_deg,
        solid_angle_95_share,
        reliability,
        markers,
        figure,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_are_the_papers() {
        let left: Vec<u32> = (1..=21)
            .filter(|&m| Group::LeftWindshield.contains(m))
            .collect();
        let right: Vec<u32> = (1..=21)
            .filter(|&m| Group::RightWindshield.contains(m))
            .collect();
        let out: Vec<u32> = (1..=21)
            .filter(|&m| Group::OutsideWindshield.contains(m))
            .collect();
        assert_eq!(left, [1, 2, 5, 6, 10, 11]);
        assert_eq!(right, [3, 4, 7, 8, 9, 12, 13]);
        assert_eq!(out, (14..=21).collect::<Vec<_>>());
        assert!(!Group::OutsideWindshield.contains(22) && Group::All.contains(22));
    }
}
