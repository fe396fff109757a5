//! Targets and normalization: Eq. 1 against its formula on simulated data, the marker
//! mappings against hand-computed references, and the errors of unusable data.

use gazemap_formats::{FrameRecord, Marker, MarkerGroup, MarkerSet, Phase};
use gazemap_geometry::{EulerAngles, GazeAngles, HeadPose};
use gazemap_study::StudyError;
use gazemap_study::normalize::{MarkerMapping, NormalizationOptions, Normalizer, StatsFrames};
use gazemap_study::targets::labelled_targets;
use nalgebra::{Point3, Vector3};

use crate::support::{assert_close, default_study};

#[test]
fn normalized_frames_have_zero_mean_and_unit_sd_per_driver_and_phase() {
    let study = default_study();
    let frames: Vec<&FrameRecord> = study.frames().collect();
    for selection in [
        StatsFrames::All,
        StatsFrames::Labelled,
        StatsFrames::Unlabelled,
    ] {
        let options = NormalizationOptions {
            parked: selection,
            driving: selection,
            markers: MarkerMapping::None,
        };
        let normalizer = Normalizer::fit(frames.iter().copied(), options).unwrap();
        assert_eq!(normalizer.groups().count(), 32);
        for r in study.recordings.iter().take(4) {
            let selected: Vec<[f64; 6]> = r
                .frames
                .iter()
                .filter(|f| match selection {
                    StatsFrames::All => true,
                    StatsFrames::Labelled => f.target.is_some(),
                    StatsFrames::Unlabelled => f.target.is_none(),
                })
                .filter_map(|f| f.pose)
                .map(|p| normalizer.normalize(&r.driver, r.phase, &p).unwrap())
                .collect();
            let n = selected.len() as f64;
            for i in 0..6 {
                let mean = selected.iter().map(|x| x[i]).sum::<f64>() / n;
                let var = selected.iter().map(|x| (x[i] - mean).powi(2)).sum::<f64>() / (n - 1.0);
                assert_close("normalized mean", mean, 0.0, 1e-9);
                assert_close("normalized sd", var.sqrt(), 1.0, 1e-9);
            }
        }
    }
}

#[test]
fn the_statistics_frames_change_the_driving_reference() {
    // Road frames look straight ahead; the labelled frames are spread over the car. The mean
    // yaw of the road frames is the road direction, which the glances to the right pull away.
    let study = default_study();
    let fit = |s| {
        Normalizer::fit(
            study.frames(),
            NormalizationOptions {
                parked: s,
                driving: s,
                markers: MarkerMapping::None,
            },
        )
        .unwrap()
    };
    let (road, labelled) = (fit(StatsFrames::Unlabelled), fit(StatsFrames::Labelled));
    for d in &study.drivers {
        let r = road.stats(&d.id, Phase::Driving).unwrap();
        let l = labelled.stats(&d.id, Phase::Driving).unwrap();
        assert!(
            r.sd[4] < l.sd[4],
            "{}: road yaw sd {} vs labelled {}",
            d.id,
            r.sd[4],
            l.sd[4]
        );
    }
}

fn record(
    driver: &str,
    phase: Phase,
    frame: u64,
    target: Option<u32>,
    pose: HeadPose,
) -> FrameRecord {
    FrameRecord {
        driver: driver.into(),
        phase,
        frame,
        time_s: frame as f64 / 30.0,
        target,
        pose: Some(pose),
        tags_used: 9,
        residual: Some(0.5f64.to_radians()),
        calibration: false,
    }
}

fn marker_set(position: Point3<f64>) -> MarkerSet {
    MarkerSet::new([Marker {
        id: 1,
        name: "m".into(),
        group: MarkerGroup::Windshield,
        position_m: position,
        sigma_m: None,
        table_group: None,
    }])
    .unwrap()
}

/// Two frames whose statistics are known in closed form: for x₁ = a − h, x₂ = a + h the mean
/// is a and the (N − 1) sd is h √2.
fn two_frames() -> Vec<FrameRecord> {
    let p1 = HeadPose::new(
        Vector3::new(0.00, 0.10, 0.70),
        EulerAngles::new(0.10, 0.30, 0.00),
    );
    let p2 = HeadPose::new(
        Vector3::new(0.04, 0.12, 0.80),
        EulerAngles::new(0.14, 0.50, 0.02),
    );
    vec![
        record("d01", Phase::Parked, 0, Some(1), p1),
        record("d01", Phase::Parked, 1, Some(1), p2),
    ]
}

#[test]
fn eq1_uses_the_closed_form_statistics() {
    let frames = two_frames();
    let n = Normalizer::fit(&frames, NormalizationOptions::paper()).unwrap();
    let s = n.stats("d01", Phase::Parked).unwrap();
    let expected_mean = [0.02, 0.11, 0.75, 0.12, 0.40, 0.01];
    let expected_sd = [0.02, 0.01, 0.05, 0.02, 0.10, 0.01].map(|h| h * std::f64::consts::SQRT_2);
    for i in 0..6 {
        assert_close("mean", s.mean[i], expected_mean[i], 1e-15);
        assert_close("sd", s.sd[i], expected_sd[i], 1e-15);
    }
    // Each frame is ∓1/√2 standard deviations from the mean.
    let x = n
        .normalize("d01", Phase::Parked, &frames[0].pose.unwrap())
        .unwrap();
    for v in x {
        assert_close("normalized", v, -std::f64::consts::FRAC_1_SQRT_2, 1e-12);
    }
}

#[test]
fn the_marker_mappings_match_hand_computed_directions() {
    let frames = two_frames();
    let marker = Point3::new(-0.3, 0.25, 0.0);
    let markers = marker_set(marker);
    let pose = frames[0].pose.unwrap();
    let d_raw = marker - Point3::from(pose.position_m);
    let sd = [
        0.02 * std::f64::consts::SQRT_2,
        0.01 * std::f64::consts::SQRT_2,
        0.05 * std::f64::consts::SQRT_2,
    ];
    let cases = [
        (MarkerMapping::None, d_raw),
        // (m − μ)/σ − (p − μ)/σ = (m − p)/σ, componentwise.
        (
            MarkerMapping::Eq1,
            Vector3::new(d_raw.x / sd[0], d_raw.y / sd[1], d_raw.z / sd[2]),
        ),
        // R(mean angles)ᵀ (m − p), mean angles (0.12, 0.40, 0.01).
        (
            MarkerMapping::MeanHeadFrame,
            EulerAngles::new(0.12, 0.40, 0.01).to_rotation().inverse() * d_raw,
        ),
    ];
    for (mapping, direction) in cases {
        let options = NormalizationOptions {
            markers: mapping,
            ..NormalizationOptions::paper()
        };
        let n = Normalizer::fit(&frames, options).unwrap();
        let expected = GazeAngles::from_direction(&direction).unwrap();
        let samples = n.samples(&frames, &markers).unwrap();
        assert_eq!(samples.len(), 2);
        assert_close(
            &format!("{mapping:?} θ"),
            samples[0].target.theta,
            expected.theta,
            1e-12,
        );
        assert_close(
            &format!("{mapping:?} φ"),
            samples[0].target.phi,
            expected.phi,
            1e-12,
        );
    }
    // With no mapping the targets are those of the targets module.
    let n = Normalizer::fit(
        &frames,
        NormalizationOptions {
            markers: MarkerMapping::None,
            ..NormalizationOptions::paper()
        },
    )
    .unwrap();
    let targets = labelled_targets(&frames, &markers).unwrap();
    let samples = n.samples(&frames, &markers).unwrap();
    for (t, s) in targets.iter().zip(&samples) {
        assert_eq!(t.gaze, s.target);
    }
}

#[test]
fn the_mean_head_frame_target_of_the_mean_face_direction_is_zero() {
    let frames = two_frames();
    let options = NormalizationOptions {
        markers: MarkerMapping::MeanHeadFrame,
        ..NormalizationOptions::paper()
    };
    let n = Normalizer::fit(&frames, options).unwrap();
    let pose = frames[0].pose.unwrap();
    let face = EulerAngles::new(0.12, 0.40, 0.01).to_rotation() * Vector3::new(0.0, 0.0, -1.0);
    let marker = Point3::from(pose.position_m) + 0.9 * face;
    let t = n.target("d01", Phase::Parked, &pose, &marker).unwrap();
    assert_close("θ", t.theta, 0.0, 1e-12);
    assert_close("φ", t.phi, 0.0, 1e-12);
}

#[test]
fn unusable_data_give_clear_errors() {
    // Only unlabelled frames, statistics from labelled ones: no frames.
    let mut frames = two_frames();
    for f in &mut frames {
        f.target = None;
    }
    let options = NormalizationOptions {
        parked: StatsFrames::Labelled,
        ..NormalizationOptions::paper()
    };
    let err = Normalizer::fit(&frames, options).unwrap_err();
    assert!(
        matches!(&err, StudyError::NoFrames { driver, selection: "labelled", .. } if driver == "d01"),
        "{err}"
    );
    assert!(err.is_bad_input());
    // A parameter that does not vary.
    let mut frames = two_frames();
    if let Some(p) = &mut frames[1].pose {
        p.angles.roll = 0.0;
    }
    let err = Normalizer::fit(&frames, NormalizationOptions::paper()).unwrap_err();
    assert!(
        matches!(
            &err,
            StudyError::DegenerateStats {
                parameter: "roll",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("roll"));
    // Regression, issue 17 defect 4: a constant x_m of 0.05 over 7 frames has a round-off σ
    // (the mean is 0.05 − 6.9e-18), not 0; it panicked in the Eq. 1 marker mapping. It is the
    // same degenerate parameter.
    let p = |i: u32| {
        HeadPose::new(
            Vector3::new(0.05, 0.10 + 0.01 * f64::from(i), 0.70),
            EulerAngles::new(0.10, 0.30 + 0.02 * f64::from(i), 0.01 * f64::from(i)),
        )
    };
    let frames: Vec<_> = (0..7)
        .map(|i| record("d01", Phase::Parked, i, Some(1), p(i as u32)))
        .collect();
    let err = Normalizer::fit(&frames, NormalizationOptions::paper()).unwrap_err();
    assert!(
        matches!(
            &err,
            StudyError::DegenerateStats {
                parameter: "x_m",
                ..
            }
        ),
        "{err}"
    );
    // A driver without statistics, and a target that is not a marker.
    let frames = two_frames();
    let n = Normalizer::fit(&frames, NormalizationOptions::paper()).unwrap();
    assert!(matches!(
        n.stats("d02", Phase::Parked),
        Err(StudyError::UnknownDriver { .. })
    ));
    let err = n
        .samples(&frames, &MarkerSet::new([]).unwrap())
        .unwrap_err();
    assert!(
        matches!(err, StudyError::UnknownMarker { marker: 1, .. }),
        "{err}"
    );
}
