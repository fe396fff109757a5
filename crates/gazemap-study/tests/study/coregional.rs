//! Coregionalized angles (`--angles coregionalized`, issue 12): the evaluation runs end to end
//! with and without the calibration, every predicted 2×2 covariance is positive definite, an
//! ICM with B and Σ diagonal gives the independent GPs' regions, bad combinations are refused,
//! and the ICM travels in the model file.

use gazemap_formats::Phase;
use gazemap_gp::{BetaMode, GpParams, Hyperparameters, IcmHyperparameters, KernelKind, Method};
use gazemap_study::conformal::{CalibratedGaze, CalibrationOptions, ConformalMethod};
use gazemap_study::model::IcmPart;
use gazemap_study::normalize::{Normalizer, Sample};
use gazemap_study::region::RegionKind;
use gazemap_study::{
    AngleModel, EvaluationOptions, GazeModel, GazeModelParams, NoiseModel, Preset, StudyError,
    TrainSample, evaluate,
};

use crate::evaluation::{small_options, small_study};

fn params(preset: Preset) -> GazeModelParams {
    GazeModelParams::new(preset)
        .inducing(24)
        .search_frames(800)
        .angles(AngleModel::Coregionalized)
        .icm_frames(400)
        .calibration(CalibrationOptions {
            inner_frames: 800,
            scores_per_driver: 150,
            ..Default::default()
        })
}

#[test]
fn coregionalized_angles_run_end_to_end_with_positive_definite_covariances() {
    let (records, markers) = small_study();
    for preset in [Preset::Full, Preset::Calibrated] {
        let options = EvaluationOptions {
            model: params(preset).check().unwrap(),
            phases: Some(vec![Phase::Parked]),
            train_sample: TrainSample::Random(300),
            ..small_options()
        };
        let e = evaluate(records, markers, &options, &|_| {}).unwrap();
        let p = &e.phases[0];
        for f in &p.folds {
            // Coverage is monotone in the level and the regions grow with it.
            let all = f.test.groups[0].coverage().expect("test frames");
            assert!(all[0] <= all[1] && all[1] <= all[2], "{preset:?}: {all:?}");
            assert!(all[2] > 0.5, "{preset:?}: {all:?}");
            let s = f.solid_angle_share;
            assert!(
                0.0 < s[0] && s[0] < s[1] && s[1] < s[2] && s[2] < 1.0,
                "{s:?}"
            );
            assert!(f.test.nlpd.is_finite());
        }
    }
    // The 2×2 covariances of a model of every training frame: positive definite, and
    // correlated (the simulated eyes move θ and φ together).
    let frames = crate::support::parked_frames(records);
    let model = params(Preset::Calibrated)
        .check()
        .unwrap()
        .fit(frames.iter(), markers, &mut |_, _, _| {})
        .unwrap();
    let phase = model.phase(Phase::Parked).unwrap();
    let normalizer = Normalizer::fit(frames.iter(), model.params().normalization).unwrap();
    let samples = normalizer.samples(frames.iter(), markers).unwrap();
    let inputs: Vec<[f64; 6]> = samples.iter().step_by(7).map(|s| s.input).collect();
    let joint = phase.predict_joint(&inputs).unwrap();
    let calibration = phase.calibration.as_ref().unwrap();
    let mut max_rho: f64 = 0.0;
    for ((d, rho), s) in joint.iter().zip(samples.iter().step_by(7)) {
        assert!(d.sd_theta > 0.0 && d.sd_phi > 0.0 && rho.abs() < 1.0);
        max_rho = max_rho.max(rho.abs());
        let stats = normalizer.stats(&s.driver, Phase::Parked).unwrap();
        for c in [
            CalibratedGaze::uncalibrated(*d, *rho).covariance(),
            calibration
                .apply_joint(stats, &s.input, *d, *rho)
                .covariance(),
        ] {
            assert!(
                c[0] > 0.0 && c[2] > 0.0 && c[0] * c[2] - c[1] * c[1] > 0.0,
                "{c:?}"
            );
        }
    }
    assert!(max_rho > 1e-3, "no correlation at all: {max_rho}");
}

/// With B and Σ diagonal the ICM is two independent GPs with one length scale: its regions are
/// those of two exact GPs at the same hyperparameters (the identity is exact; the tolerance is
/// the round-off of an eigendecomposition against a Cholesky factorization).
#[test]
fn a_diagonal_icm_reproduces_the_independent_regions() {
    let (records, markers) = small_study();
    let frames = crate::support::parked_frames(records);
    let normalizer =
        Normalizer::fit(frames.iter(), gazemap_study::NormalizationOptions::paper()).unwrap();
    let samples: Vec<Sample> = normalizer.samples(frames.iter(), markers).unwrap();
    let refs: Vec<&Sample> = samples.iter().collect();
    let n = 500;
    let (l, sf, sn) = (1.7, [0.45, 0.25], [0.05, 0.04]);
    let icm = IcmPart::with_hyperparameters(
        &refs,
        n,
        IcmHyperparameters {
            length_scale: vec![l],
            b: [sf[0] * sf[0], 0.0, sf[1] * sf[1]],
            noise: [sn[0] * sn[0], 0.0, sn[1] * sn[1]],
        },
    )
    .unwrap();
    let stride = refs.len().div_ceil(n);
    let kept: Vec<&Sample> = refs.iter().step_by(stride).copied().collect();
    assert_eq!(kept.len(), icm.frames());
    let x: Vec<f64> = kept.iter().flat_map(|s| s.input).collect();
    let gp = |k: usize, y: Vec<f64>| {
        let data = gazemap_gp::TrainingData::from_rows(x.clone(), 6, y).unwrap();
        GpParams::new()
            .basis(gazemap_gp::Basis::Linear)
            .kernel(KernelKind::SquaredExponential)
            .beta(BetaMode::Plugin)
            .method(Method::Exact)
            .fixed(Hyperparameters::new(sf[k], l, sn[k]))
            .check()
            .unwrap()
            .fit(&data)
            .unwrap()
    };
    let theta = gp(0, kept.iter().map(|s| s.target.theta).collect());
    let phi = gp(1, kept.iter().map(|s| s.target.phi).collect());
    let inputs: Vec<[f64; 6]> = refs.iter().step_by(11).map(|s| s.input).collect();
    let flat: Vec<f64> = inputs.iter().flatten().copied().collect();
    let xs = gazemap_gp::faer::MatRef::from_row_major_slice(&flat, inputs.len(), 6);
    let (t, p) = (theta.predict(xs).unwrap(), phi.predict(xs).unwrap());
    for (i, (d, rho)) in icm.predict(&inputs).unwrap().into_iter().enumerate() {
        assert!(rho.abs() < 1e-9, "{rho}");
        let independent = gazemap_study::GazeDistribution {
            theta: t.mean[i],
            phi: p.mean[i],
            sd_theta: t.var[i].sqrt(),
            sd_phi: p.var[i].sqrt(),
        };
        for level in [0.5, 0.75, 0.95] {
            let a = CalibratedGaze::uncalibrated(d, rho).region(level).unwrap();
            let b = independent.region(RegionKind::Ellipse, level).unwrap();
            for (u, v) in [
                (a.theta, b.theta),
                (a.phi, b.phi),
                (a.half_theta, b.half_theta),
                (a.half_phi, b.half_phi),
            ] {
                assert!((u - v).abs() <= 1e-8 * v.abs().max(1e-2), "{u} {v}");
            }
            assert!(a.shear.abs() < 1e-8, "{}", a.shear);
            let (sa, sb) = (a.solid_angle(), b.solid_angle());
            assert!((sa - sb).abs() <= 1e-7 * sb, "{sa} {sb}");
        }
    }
}

#[test]
fn unsupported_combinations_are_refused() {
    let refused = |p: GazeModelParams, key: &str| match p.check() {
        Err(StudyError::InvalidModelOption { key: k, .. }) => assert_eq!(k, key),
        other => panic!("{key}: {other:?}"),
    };
    refused(
        params(Preset::Calibrated).noise(NoiseModel::Heteroscedastic),
        "noise",
    );
    refused(
        params(Preset::Calibrated).calibration(CalibrationOptions {
            method: ConformalMethod::CvPlus,
            ..Default::default()
        }),
        "calibration.method",
    );
    refused(params(Preset::Full).icm_frames(20_000), "icm_frames");
    let (records, markers) = small_study();
    let options = EvaluationOptions {
        model: params(Preset::Full).check().unwrap(),
        region: RegionKind::PerAxis,
        ..small_options()
    };
    assert!(matches!(
        evaluate(records, markers, &options, &|_| {}),
        Err(StudyError::InvalidModelOption { key, .. }) if key == "region"
    ));
}

#[test]
fn the_coregionalized_model_travels_in_the_model_file() {
    let (records, markers) = small_study();
    let frames = crate::support::parked_frames(records);
    let model = params(Preset::Calibrated)
        .check()
        .unwrap()
        .fit(frames.iter(), markers, &mut |_, _, _| {})
        .unwrap();
    assert_eq!(model.params().angles, AngleModel::Coregionalized);
    let back = GazeModel::from_bytes(&model.to_bytes()).unwrap();
    assert_eq!(back, model);
    let (a, b) = (
        model.phase(Phase::Parked).unwrap(),
        back.phase(Phase::Parked).unwrap(),
    );
    let inputs: Vec<[f64; 6]> = (0..50)
        .map(|i| {
            let t = i as f64 / 10.0 - 2.5;
            [0.1 * t, -0.2, 0.3, t, 0.5 * t, 0.0]
        })
        .collect();
    for ((p, r), (q, s)) in a
        .predict_joint(&inputs)
        .unwrap()
        .into_iter()
        .zip(b.predict_joint(&inputs).unwrap())
    {
        for (u, v) in [
            (p.theta, q.theta),
            (p.phi, q.phi),
            (p.sd_theta, q.sd_theta),
            (p.sd_phi, q.sd_phi),
            (r, s),
        ] {
            assert!((u - v).abs() <= 1e-10 * u.abs().max(1.0), "{u} {v}");
        }
    }
    // An independent model's file reads as independent angles (the field's default).
    let independent = GazeModelParams::new(Preset::Full)
        .inducing(24)
        .search_frames(800)
        .check()
        .unwrap()
        .fit(frames.iter(), markers, &mut |_, _, _| {})
        .unwrap();
    let back = GazeModel::from_bytes(&independent.to_bytes()).unwrap();
    assert_eq!(back.params().angles, AngleModel::Independent);
    assert!(back.phase(Phase::Parked).unwrap().icm.is_none());
    // Options written before the keys existed read as independent angles, 1000 ICM frames.
    let mut old = serde_json::to_value(model.params()).unwrap();
    let o = old.as_object_mut().unwrap();
    assert!(o.remove("angles").is_some() && o.remove("icm_frames").is_some());
    let read: GazeModelParams = serde_json::from_value(old).unwrap();
    assert_eq!(read.angles, AngleModel::Independent);
    assert_eq!(read.icm_frames, 1000);
}
