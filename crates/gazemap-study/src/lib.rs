//! The study of gazemap: a physical simulator of the paper's experiment, and the data side of
//! the gaze model (gaze targets θ, φ and the per-driver normalization of Eq. 1).
//!
//! # Overview
//!
//! - [`Config`]: the study (`study.toml`, embedded as [`DEFAULT_STUDY_TOML`]; every parameter
//!   and its source in `docs/simulator.md`). `Config::from_toml_str` lays a partial file over
//!   the default and checks it.
//! - [`simulate`]: runs the physical model (car, drivers, head–eye coordination, protocol,
//!   headband measurement) and returns a [`SimulatedStudy`]: the frames (`FrameRecord`s of the
//!   head-pose CSV) and the markers (`MarkerSet`) a real recording gives, with the truth behind
//!   them. Deterministic by seed.
//! - [`targets`]: θ, φ of the unit vector from the measured head position to the marker.
//! - [`normalize`]: Eq. 1 per driver and phase, with the statistics' frame selection and the
//!   marker mapping as explicit options ([`NormalizationOptions`]).
//! - [`transfer`]: train on the protocol, test on simulated drives of held-out drivers (road-ahead
//!   bias and spread, coverage on glance frames, off-road precision and recall per frame);
//!   [`driver_state`]: a stream's per-driver normalization state, saved and loaded.
//! - [`pose_norm`]: the four normalizations ([`PoseNormalization`]: Eq. 1, calibration
//!   segment, road-anchored, offset) and the robust road-ahead pose ([`RoadPoseEstimator`]).
//!
//! - [`model`]: the gaze model — [`GazeModelParams`] (presets `paper`, `full`, `calibrated`) →
//!   `check()` → `fit` → [`GazeModel`] (a θ/φ GP pair per phase), predicting a
//!   [`GazeDistribution`] per frame; [`region`]: its confidence regions (the joint χ² ellipse,
//!   per-axis intervals) and their solid angle.
//! - [`conformal`]: the `calibrated` preset's calibration — per predicted zone, the 2×2 shape of
//!   the standardized residuals (correlated angles, rotated ellipses) and conformal quantiles of
//!   the squared Mahalanobis scores, by leave-one-driver-out over the training drivers.
//! - [`evaluate()`]: leave-one-driver-out evaluation (Table I, extra metrics, Fig. 5 data);
//!   [`report`] and [`figure`] turn it into text and PNG bytes.
//! - [`stream`]: prediction of a head-pose stream ([`StreamPredictor`], `gazemap predict`),
//!   normalized by running statistics or by those of the whole input ([`Normalization`]).
//!
//! - [`video`]: the simulated study as driver-camera video (the headband rendered at the true
//!   poses) and the vision pipeline run on it, with the pose error against the truth.
//!
//! This crate does no I/O: the binary writes the frames, markers, reports and figures through
//! `gazemap-formats`.
//!
//! ```
//! use gazemap_study::{simulate, Config};
//!
//! // A small study: 2 drivers, each marker looked at once per phase.
//! let config = Config::from_toml_str(
//!     "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 2\nmale = 1\n",
//!     "example",
//! )?;
//! let study = simulate(&config)?;
//! assert_eq!(study.markers().len(), 21);
//! // Every labelled frame targets a marker of the car; 21 looks per recording.
//! assert!(study.frames().filter_map(|f| f.target).all(|id| study.markers().contains(id)));
//! assert!(study.summary().iter().all(|r| r.looks == 21));
//! // The same seed gives the same study.
//! let again = simulate(&config)?;
//! assert!(study.frames().eq(again.frames()));
//!
//! // Leave-one-driver-out evaluation of a small sparse model.
//! use gazemap_study::{evaluate, EvaluationOptions, GazeModelParams, Preset, RegionKind, TrainSample};
//! let records: Vec<_> = study.frames().cloned().collect();
//! let options = EvaluationOptions {
//!     model: GazeModelParams::new(Preset::Full).inducing(16).check()?,
//!     phases: None,
//!     region: RegionKind::Ellipse,
//!     figure_fold: 0,
//!     train_sample: TrainSample::Random(500),
//! };
//! let evaluation = evaluate(&records, study.markers(), &options, &|_| {})?;
//! let parked = &evaluation.phases[0];
//! assert_eq!(parked.folds.len(), 2);
//! let test_95 = parked.table[0][1][2]; // all markers, test, 95% CI
//! assert!((0.0..=1.0).contains(&test_95));
//! // The train split was measured on 500 frames per fold, the fits used all of them.
//! assert!(parked.folds.iter().all(|f| f.n_train_evaluated == 500.min(f.n_train)));
//! # Ok::<(), gazemap_study::StudyError>(())
//! ```

pub mod conformal;
pub mod driver_state;
mod error;
pub mod evaluate;
pub mod figure;
pub mod model;
pub mod normalize;
pub mod pose_norm;
pub mod predictions;
pub mod region;
pub mod report;
pub mod simulator;
pub mod stream;
pub mod targets;
pub mod transfer;
pub mod video;

pub use error::StudyError;
pub use evaluate::{
    EvalProgress, Evaluation, EvaluationOptions, Group, Split, TrainSample, evaluate,
};
pub use model::{
    AngleModel, GazeModel, GazeModelParams, NoiseModel, Preset, SparseMethod, ValidGazeModelParams,
};
pub use normalize::{MarkerMapping, NormalizationOptions, Normalizer, PoseStats, StatsFrames};
pub use pose_norm::{PoseNormalization, RoadPoseEstimator};
pub use region::{ConfidenceRegion, GazeDistribution, RegionKind};
pub use simulator::config::{Config, DEFAULT_STUDY_TOML};
pub use simulator::{RecordingSummary, SimulatedStudy, simulate};
pub use stream::{Normalization, PredictOptions, StreamPredictor, StreamSetup};
