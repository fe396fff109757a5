//! End-to-end tests of `gazemap import`: fixtures written from the trackers' documented formats
//! (`tests/data/import/`: OpenFace 2.2 FeatureExtraction's header with its ", " separators and
//! 150+ columns; MediaPipe matrices as a Python script writes them with `ndarray.tolist()`), the
//! hand-derived sign cases of docs/conventions.md, the label join, and bad inputs.

use std::path::{Path, PathBuf};

use gazemap_formats::{FrameRecord, read_frames};

mod support;
use support::gazemap_at_root as gazemap;

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/import")
        .join(name)
        .display()
        .to_string()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn frames(path: &Path) -> Vec<FrameRecord> {
    let file = read_frames(path, None).unwrap();
    assert!(file.skipped.is_empty(), "{:?}", file.skipped);
    file.records
}

/// The five hand-derived cases of the fixtures: frontal, 30° to the right, 20° down, 15° of
/// roll towards the left shoulder, then a translation of (5, −3, 60) cm in C. Angles to the
/// 3 decimals of radians OpenFace writes (0.03°).
fn check_cases(records: &[FrameRecord]) {
    let deg = |k: usize| records[k].pose.unwrap().angles.to_degrees();
    assert!(deg(0).iter().all(|a| a.abs() < 0.05), "{:?}", deg(0));
    assert!(
        (deg(1)[1] - 30.0).abs() < 0.05 && deg(1)[0].abs() < 0.05,
        "{:?}",
        deg(1)
    );
    assert!(
        (deg(2)[0] - 20.0).abs() < 0.05 && deg(2)[1].abs() < 0.05,
        "{:?}",
        deg(2)
    );
    assert!(
        (deg(3)[2] - 15.0).abs() < 0.05 && deg(3)[1].abs() < 0.05,
        "{:?}",
        deg(3)
    );
    let p = records[4].pose.unwrap().position_m;
    assert!(
        (p - nalgebra::Vector3::new(0.05, -0.03, 0.6)).norm() < 1e-9,
        "{p:?}"
    );
    assert!((records[0].pose.unwrap().position_m.z - 0.6).abs() < 1e-9);
}

#[test]
fn openface_fixture_imports_with_gazemap_signs_and_keeps_failed_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames.csv");
    let o = gazemap(&[
        "import",
        "openface",
        &fixture("openface_featureextraction.csv"),
        "--out",
        &s(&out),
        "--driver",
        "d03",
        "--phase",
        "driving",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("read 7 records"), "{stdout}");
    assert!(
        stdout.contains("2 missing (1 tracker failures, 1 below the confidence threshold"),
        "{stdout}"
    );
    let records = frames(&out);
    assert_eq!(records.len(), 7);
    // OpenFace's frame 1 is video frame 0; its timestamps are kept.
    assert_eq!(
        records.iter().map(|r| r.frame).collect::<Vec<_>>(),
        (0..7).collect::<Vec<_>>()
    );
    assert!((records[3].time_s - 0.1).abs() < 1e-12);
    assert!(records.iter().all(|r| r.driver == "d03"));
    check_cases(&records);
    assert!(records[5].pose.is_none() && records[6].pose.is_none());
}

#[test]
fn mediapipe_fixture_imports_with_gazemap_signs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames.csv");
    let o = gazemap(&[
        "import",
        "mediapipe",
        &fixture("mediapipe_matrices.jsonl"),
        "--out",
        &s(&out),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let records = frames(&out);
    assert_eq!(records.len(), 6);
    check_cases(&records);
    assert!(records[5].pose.is_none());
    assert!((records[1].time_s - 0.033333).abs() < 1e-9);
}

#[test]
fn labels_join_exactly_and_a_label_without_a_frame_is_written_missing() {
    let dir = tempfile::tempdir().unwrap();
    let labels = dir.path().join("labels.csv");
    let mut text = String::from("video_frame,driver,phase,frame,time_s,target\n");
    // The tracker has video frames 0..=5; label 6 has none, and frame 0 is left unlabelled.
    for v in 1..=6u32 {
        let target = if v.is_multiple_of(2) {
            (v / 2).to_string()
        } else {
            String::new()
        };
        text.push_str(&format!(
            "{v},d09,parked,{},{},{target}\n",
            100 + v,
            f64::from(v) * 0.5
        ));
    }
    std::fs::write(&labels, text).unwrap();
    let out = dir.path().join("frames.csv");
    let o = gazemap(&[
        "import",
        "mediapipe",
        &fixture("mediapipe_matrices.jsonl"),
        "--labels",
        &s(&labels),
        "--out",
        &s(&out),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}");
    assert!(
        stdout.contains("1 tracker frames without a label"),
        "{stdout}"
    );
    assert!(
        stdout.contains("1 labels without a tracker frame"),
        "{stdout}"
    );
    let records = frames(&out);
    assert_eq!(records.len(), 6);
    for (k, r) in records.iter().enumerate() {
        let v = k as u64 + 1;
        assert_eq!(r.frame, 100 + v);
        assert_eq!(r.driver, "d09");
        assert_eq!(r.target, v.is_multiple_of(2).then_some(v as u32 / 2));
        assert!((r.time_s - v as f64 * 0.5).abs() < 1e-12);
    }
    // Video frame 1 (30° to the right) is the first row: no shift.
    let yaw = records[0].pose.unwrap().angles.to_degrees()[1];
    assert!((yaw - 30.0).abs() < 1e-9, "{yaw}");
    // Video frame 5 has no face, video frame 6 no tracker row: both missing.
    assert!(records[4].pose.is_none() && records[5].pose.is_none());
}

#[test]
fn bad_inputs_are_reported_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("poses.csv");
    std::fs::write(
        &input,
        "frame,tx,ty,tz,rx,ry,rz\n0,0,0,600,0,0,0\n1,0,0,abc,0,0,0\n2,0,0,600,0,10,0\n",
    )
    .unwrap();
    let out = dir.path().join("frames.csv");
    let generic = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "import".to_owned(),
            "generic".into(),
            s(&input),
            "--out".into(),
            s(out),
        ];
        args.extend(extra.iter().map(|a| a.to_string()));
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        gazemap(&refs)
    };
    let flags = [
        "--euler-order",
        "XYZ",
        "--angle-unit",
        "deg",
        "--length-unit",
        "mm",
        "--camera-axes",
        "x-right,y-down,z-forward",
        "--head-axes",
        "x-left,y-down,z-backward",
    ];
    // A malformed row: reported with its line and column, its frame kept as missing, exit 2.
    let o = generic(&flags, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(":3: column \"tz\": not a finite number (value \"abc\")"),
        "{err}"
    );
    let records = frames(&out);
    assert_eq!(records.len(), 3);
    assert!(records[1].pose.is_none());
    assert!((records[2].pose.unwrap().angles.to_degrees()[1] - 10.0).abs() < 1e-9);

    // Mixed handedness, an unknown axis word, a missing flag: usage errors, nothing written.
    let fresh = dir.path().join("fresh.csv");
    let mut mixed = flags;
    mixed[7] = "x-right,y-up,z-forward";
    let o = generic(&mixed, &fresh);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("left-handed"), "{err}");
    let mut unknown = flags;
    unknown[9] = "x-left,y-down,z-back";
    let o = generic(&unknown, &fresh);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("unknown direction \"back\""), "{err}");
    let o = generic(&flags[..8], &fresh);
    assert_eq!(o.status.code(), Some(2));
    assert!(!fresh.exists());

    // The output is the input: refused before anything is read.
    let o = generic(&flags, &input);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("same file as the input"), "{err}");
    assert!(
        std::fs::read_to_string(&input)
            .unwrap()
            .starts_with("frame,tx")
    );

    // A file that is not OpenFace's.
    let o = gazemap(&["import", "openface", &s(&input), "--out", &s(&fresh)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("missing column \"timestamp\""), "{err}");
    let _: PathBuf = fresh;
}
