//! The conformal calibration (preset `calibrated`) and Table I's groups from the markers file:
//! the test driver never reaches the calibration, the calibration travels in the model file
//! and reaches stream prediction, and a renumbered car gives the same table.

use std::sync::OnceLock;

use gazemap_formats::{FrameRecord, Marker, MarkerSet, Phase, TableGroup};
use gazemap_study::evaluate::{Group, GroupSource, TableGroups};
use gazemap_study::region::RegionKind;
use gazemap_study::{
    Evaluation, EvaluationOptions, GazeModel, GazeModelParams, NoiseModel, Normalization,
    PredictOptions, Preset, StreamPredictor, StudyError, TrainSample, evaluate,
};

use crate::evaluation::{small_options, small_study};

fn calibrated_options() -> EvaluationOptions {
    EvaluationOptions {
        model: GazeModelParams::new(Preset::Calibrated)
            .inducing(24)
            .search_frames(800)
            .calibration(gazemap_study::conformal::CalibrationOptions {
                inner_frames: 800,
                scores_per_driver: 150,
                ..Default::default()
            })
            .check()
            .unwrap(),
        phases: Some(vec![Phase::Parked]),
        ..small_options()
    }
}

fn calibrated_evaluation() -> &'static Evaluation {
    static EVAL: OnceLock<Evaluation> = OnceLock::new();
    EVAL.get_or_init(|| {
        let (records, markers) = small_study();
        evaluate(records, markers, &calibrated_options(), &|_| {}).unwrap()
    })
}

#[test]
fn the_test_driver_never_reaches_the_calibration() {
    let (records, markers) = small_study();
    let e = calibrated_evaluation();
    let p = &e.phases[0];
    for f in &p.folds {
        let c = f.calibration.as_ref().expect("a calibrated fold");
        assert!(
            !c.drivers.contains(&f.test_driver),
            "{}: the test driver calibrated the model ({:?})",
            f.test_driver,
            c.drivers
        );
        assert_eq!(
            c.drivers, f.train_drivers,
            "every training driver calibrates"
        );
        assert_eq!(f.calibration_drivers, c.drivers);
    }
    // Stronger: change everything about one driver's frames (poses and targets) and the
    // calibration of the fold that holds that driver out is bit for bit the same.
    let victim = &p.folds[2].test_driver;
    let other = markers.iter().map(|m| m.id).max().unwrap();
    let changed: Vec<FrameRecord> = records
        .iter()
        .map(|r| {
            let mut r = r.clone();
            if &r.driver == victim {
                if let Some(pose) = r.pose.as_mut() {
                    pose.position_m[0] += 0.05 * (r.frame % 7) as f64;
                    pose.angles.yaw += 0.2;
                }
                if r.target.is_some() {
                    r.target = Some(other);
                }
            }
            r
        })
        .collect();
    let again = evaluate(&changed, markers, &calibrated_options(), &|_| {}).unwrap();
    let (before, after) = (&p.folds[2], &again.phases[0].folds[2]);
    assert_eq!(&after.test_driver, victim);
    assert_eq!(
        before.calibration, after.calibration,
        "the held-out driver's frames changed the calibration"
    );
    // …while the calibration of a fold that trains on the victim does change.
    assert_ne!(p.folds[0].calibration, again.phases[0].folds[0].calibration);
}

#[test]
fn cv_plus_fold_models_never_see_the_test_driver() {
    // Driver-level CV+ (4 drivers: each fold trains on 3, so 3 fold models = leave one out):
    // every fold model is fitted on training drivers only, one model per calibration driver
    // left out, and with K = 3 drivers the 95% region is the whole sphere (p (K + 1) > K).
    let (records, markers) = small_study();
    let mut options = calibrated_options();
    options.model = GazeModelParams {
        calibration: gazemap_study::conformal::CalibrationOptions {
            method: gazemap_study::conformal::ConformalMethod::CvPlus,
            ..options.model.params().calibration
        },
        ..*options.model.params()
    }
    .check()
    .unwrap();
    let e = evaluate(records, markers, &options, &|_| {}).unwrap();
    let p = &e.phases[0];
    for f in &p.folds {
        assert_eq!(f.plus_fold_drivers.len(), f.train_drivers.len());
        for (k, drivers) in f.plus_fold_drivers.iter().enumerate() {
            assert!(
                !drivers.contains(&f.test_driver),
                "fold model {k}: {drivers:?}"
            );
            assert_eq!(drivers.len(), f.train_drivers.len() - 1);
            assert!(drivers.iter().all(|d| f.train_drivers.contains(d)));
        }
        assert!(f.solid_angle_share[0] > 0.0 && f.solid_angle_share[0] < f.solid_angle_share[1]);
        assert!(
            (f.solid_angle_share[2] - 1.0).abs() < 1e-12,
            "95% with 3 drivers: the sphere, not {}",
            f.solid_angle_share[2]
        );
        assert_eq!(f.test.groups[0].coverage().unwrap()[2], 1.0);
    }
    // The split-style default on the same data: same held-out scores and calibration.
    let split = calibrated_evaluation();
    for (a, b) in p.folds.iter().zip(&split.phases[0].folds) {
        assert_eq!(
            a.calibration.as_ref().map(|c| &c.zones),
            b.calibration.as_ref().map(|c| &c.zones)
        );
    }
    // …and a model file cannot carry the fold models: train refuses.
    let parked = crate::support::parked_frames(records);
    assert!(matches!(
        options.model.fit(parked.iter(), markers, &mut |_, _, _| {}),
        Err(StudyError::InvalidModelOption { .. })
    ));
}

#[test]
fn calibrated_coverage_and_regions_are_reported() {
    let e = calibrated_evaluation();
    let p = &e.phases[0];
    for g in 0..4 {
        let row = &p.reliability[g];
        assert!(row.iter().all(|c| (0.0..=1.0).contains(c)), "{row:?}");
        // The nested regions: coverage does not decrease with the level.
        assert!(row.windows(2).all(|w| w[0] <= w[1] + 1e-12), "{row:?}");
        // The table's 50, 75 and 95% are the diagram's 50, 75 and 95% (same counts).
        for (l, k) in [(0, 9), (1, 14), (2, 18)] {
            assert!((p.table[g][1][l] - row[k]).abs() < 1e-12);
        }
    }
    assert!(p.solid_angle_95_share > 0.0 && p.solid_angle_95_share < 0.5);
    assert!(p.nlpd[1].is_finite());
    // The calibrated preset refuses the per-axis region (it calibrates ellipses).
    let (records, markers) = small_study();
    let per_axis = EvaluationOptions {
        region: RegionKind::PerAxis,
        ..calibrated_options()
    };
    assert!(matches!(
        evaluate(records, markers, &per_axis, &|_| {}),
        Err(StudyError::InvalidModelOption { .. })
    ));
}

#[test]
fn the_calibration_travels_in_the_model_file_and_reaches_predict() {
    let (records, markers) = small_study();
    let parked = crate::support::parked_frames(records);
    let model = calibrated_options()
        .model
        .fit(parked.iter(), markers, &mut |_, _, _| {})
        .unwrap();
    let c = model.phase(Phase::Parked).unwrap().calibration.as_ref();
    assert!(c.is_some_and(|c| c.drivers.len() == 4));
    let back = GazeModel::from_bytes(&model.to_bytes()).unwrap();
    assert_eq!(back, model);
    let options = PredictOptions {
        normalization: Normalization::Whole,
        ..Default::default()
    }
    .check()
    .unwrap();
    let mut predictor = StreamPredictor::new(&back, options);
    for r in parked.iter().take(400) {
        predictor.push(r.clone()).unwrap();
    }
    let out = predictor.finish().unwrap();
    let line = out
        .iter()
        .map(|f| f.to_json())
        .find(|l| l.contains("\"calibrated\""));
    let line = line.expect("a calibrated region in the output");
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    let cov = &v["region"]["calibrated"]["covariance_deg2"];
    assert!(cov[0].as_f64().unwrap() > 0.0 && cov[2].as_f64().unwrap() > 0.0);
    assert!(v["region"]["calibrated"]["threshold"].as_f64().unwrap() > 0.0);
}

/// The markers with ids renumbered (`id → 100 + 22 − id`) and, with `declare`, the paper's
/// groups declared in `table_group`.
fn renumbered(markers: &MarkerSet, declare: bool) -> MarkerSet {
    MarkerSet::new(markers.iter().map(|m| Marker {
        id: 122 - m.id,
        table_group: declare.then_some(match m.id {
            1 | 2 | 5 | 6 | 10 | 11 => TableGroup::LeftWindshield,
            3 | 4 | 7 | 8 | 9 | 12 | 13 => TableGroup::RightWindshield,
            _ => TableGroup::OutsideWindshield,
        }),
        ..m.clone()
    }))
    .unwrap()
}

#[test]
fn a_renumbered_car_gives_the_same_table() {
    let (records, markers) = small_study();
    assert_eq!(
        TableGroups::from_markers(markers).source,
        GroupSource::PaperIds
    );
    let declared = renumbered(markers, true);
    let groups = TableGroups::from_markers(&declared);
    assert_eq!(groups.source, GroupSource::File);
    assert_eq!(groups.group(122 - 5), Some(Group::LeftWindshield));
    assert_eq!(groups.group(122 - 4), Some(Group::RightWindshield));
    assert_eq!(groups.group(122 - 19), Some(Group::OutsideWindshield));
    // The markers file keeps the key.
    let back = MarkerSet::parse(std::path::Path::new("m.json"), &declared.to_json()).unwrap();
    assert_eq!(back, declared);
    let frames: Vec<FrameRecord> = records
        .iter()
        .filter(|r| r.phase == Phase::Parked)
        .map(|r| FrameRecord {
            target: r.target.map(|id| 122 - id),
            ..r.clone()
        })
        .collect();
    let options = EvaluationOptions {
        phases: Some(vec![Phase::Parked]),
        train_sample: TrainSample::Random(300),
        ..small_options()
    };
    let original = evaluate(records, markers, &options, &|_| {}).unwrap();
    let moved = evaluate(&frames, &declared, &options, &|_| {}).unwrap();
    assert_eq!(original.phases[0].table, moved.phases[0].table);
    // Without the keys, the renumbered car is not the paper's: mirrors and the rest are
    // outside the windshield by their kind, the windshield markers in no group.
    let bare = renumbered(markers, false);
    let rule = TableGroups::from_markers(&bare);
    assert_eq!(rule.source, GroupSource::Rule);
    assert_eq!(rule.group(122 - 14), Some(Group::OutsideWindshield));
    assert_eq!(rule.group(122 - 5), None);
    let unsplit = evaluate(&frames, &bare, &options, &|_| {}).unwrap();
    let t = &unsplit.phases[0].table;
    assert!(
        t[1][1][2].is_nan() && t[2][1][2].is_nan(),
        "no windshield group"
    );
    assert_eq!(
        t[3], original.phases[0].table[3],
        "outside windshield unchanged"
    );
}

/// `--noise heteroscedastic`: each GP's log noise variance is quadratic in the normalized pose
/// (12 weights fitted with the kernel), stored in the model file, and the predictive spread
/// then varies with the pose by more than the latent variance does.
#[test]
fn heteroscedastic_noise_is_fitted_and_travels_in_the_model_file() {
    let (records, markers) = small_study();
    let parked = crate::support::parked_frames(records);
    let params = GazeModelParams::new(Preset::Calibrated)
        .inducing(24)
        .search_frames(800)
        .noise(NoiseModel::Heteroscedastic)
        .calibration(gazemap_study::conformal::CalibrationOptions {
            inner_frames: 800,
            scores_per_driver: 150,
            ..Default::default()
        })
        .check()
        .unwrap();
    let model = params
        .fit(parked.iter(), markers, &mut |_, _, _| {})
        .unwrap();
    assert_eq!(model.params().noise, NoiseModel::Heteroscedastic);
    let phase = model.phase(Phase::Parked).unwrap();
    for gp in [&phase.theta, &phase.phi] {
        let f = gp
            .hyperparameters()
            .noise
            .as_ref()
            .expect("a noise function");
        assert_eq!(f.weights.len(), 12);
        assert!(f.weights.iter().any(|w| w.abs() > 1e-3), "{:?}", f.weights);
        // The noise variance differs between the centre and a turned head.
        let centre = f.center.clone();
        let mut turned = centre.clone();
        turned[3] += 2.0 * f.scale[3];
        let h = gp.hyperparameters();
        assert!(
            (h.noise_var_at(&turned) / h.noise_var_at(&centre))
                .ln()
                .abs()
                > 0.05
        );
    }
    let back = GazeModel::from_bytes(&model.to_bytes()).unwrap();
    assert_eq!(back, model);
}
