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

use gazemap_formats::{FrameRecord, MarkerSet, Phase};
use rayon::prelude::*;

use crate::StudyError;
use crate::model::{Preset, ValidGazeModelParams};
use crate::normalize::{Normalizer, Sample};
use crate::region::RegionKind;

mod aggregate;
mod fold;
pub use fold::PLUS_SOLID_ANGLE_FRAMES;
mod groups;
mod results;
mod sample;

pub use groups::{Group, GroupSource, RELIABILITY_LEVELS, TableGroups};
pub use results::{
    Counts, Evaluation, FigureData, FoldResult, GpSummary, MarkerCounts, MarkerRow,
    PhaseEvaluation, Split, SplitResult,
};
pub use sample::{DEFAULT_TRAIN_SAMPLE, TrainSample, sample_standard_error};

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
    if options.model.params().angles == crate::model::AngleModel::Coregionalized
        && options.region != RegionKind::Ellipse
    {
        return Err(StudyError::InvalidModelOption {
            key: "region".into(),
            value: options.region.as_str().into(),
            reason: "coregionalized angles predict a correlated Gaussian, whose regions are \
                     rotated ellipses: use the ellipse region"
                .into(),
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
            let r = fold::run_fold(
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
        phases.push(aggregate::aggregate(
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
