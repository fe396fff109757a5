//! End-to-end test of `gazemap demo --from-video` on a tiny study (2 drivers, one look per
//! marker, 2 frames/s, short road looks between the fixations: about 350 frames instead of the
//! reduced study's 9 724): the whole path — render, detect, estimate, fuse, evaluate — and the
//! content of what it writes: the pose error per phase of both sources against the truth, the
//! missing share, Table I of both sources, and the exact join of the video frames to the labels.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// The tiny study: the default study's keys except these (the flags then set 2 drivers and
/// 2 frames/s). Road looks of 0.5–0.6 s, the shortest the protocol allows at 2 frames/s.
const TINY_STUDY: &str = "[study]\nlooks_per_marker = 1\n\
    [phases.parked]\nbetween_looks_s = { min = 0.5, max = 0.6 }\n\
    [phases.driving]\nbetween_looks_s = { min = 0.5, max = 0.6 }\n";

/// One row of the pose-error table of `from_video.md`.
#[derive(Debug)]
struct PoseError {
    frames: usize,
    missing_pct: f64,
    rotation_deg: [f64; 2],
    position_mm: [f64; 2],
}

/// The cells of the markdown table rows of `text` under the heading starting with `heading`.
fn table_rows(text: &str, heading: &str) -> Vec<Vec<String>> {
    let start = text
        .find(heading)
        .unwrap_or_else(|| panic!("no {heading:?} in:\n{text}"));
    text[start..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2) // the header and the alignment row
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_owned())
                .collect()
        })
        .collect()
}

fn number(cell: &str) -> f64 {
    cell.trim_end_matches(['%', '°'])
        .trim_end_matches(" mm")
        .parse()
        .unwrap_or_else(|_| panic!("not a number: {cell:?}"))
}

/// The key columns (driver, phase, frame, target) of a frames or labels CSV, by header name.
fn key_columns(path: &Path) -> Vec<[String; 4]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let idx = [col("driver"), col("phase"), col("frame"), col("target")];
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            idx.map(|i| f[i].to_owned())
        })
        .collect()
}

#[test]
fn from_video_on_a_tiny_study_writes_pose_errors_and_table1_of_both_sources() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("tiny.toml");
    std::fs::write(&study, TINY_STUDY).unwrap();
    let out = dir.path().join("demo");
    let output = Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args(["demo", "--from-video", "--video-study"])
        .arg(&study)
        .args([
            "--video-drivers",
            "2",
            "--video-frame-rate-hz",
            "2",
            "--out",
        ])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = std::fs::read_to_string(out.join("from_video.md")).unwrap();
    assert!(stdout.contains(&report), "the report is printed too");

    // The labels join exactly: one frame per label, in the labels' order, in both sources.
    let labels = key_columns(&out.join("data/labels.csv"));
    assert!(
        (200..600).contains(&labels.len()),
        "{} frames: not the tiny study",
        labels.len()
    );
    assert_eq!(key_columns(&out.join("data/frames_video.csv")), labels);
    assert_eq!(
        key_columns(&out.join("data/frames_noise_model.csv")),
        labels
    );
    let drivers: std::collections::BTreeSet<&str> = labels.iter().map(|k| k[0].as_str()).collect();
    assert_eq!(drivers.len(), 2, "{drivers:?}");
    assert!(report.contains(&format!("{} frames rendered (1280×720", labels.len())));

    // Pose error per phase and source against the truth.
    let mut errors: BTreeMap<(String, String), PoseError> = BTreeMap::new();
    for row in table_rows(&report, "## Head-pose error against the truth") {
        assert_eq!(row.len(), 8, "{row:?}");
        let e = PoseError {
            frames: row[2].parse().unwrap(),
            missing_pct: number(&row[3]),
            rotation_deg: [number(&row[4]), number(&row[5])],
            position_mm: [number(&row[6]), number(&row[7])],
        };
        assert!(e.rotation_deg[0] <= e.rotation_deg[1], "{row:?}");
        assert!(e.position_mm[0] <= e.position_mm[1], "{row:?}");
        errors.insert((row[0].clone(), row[1].clone()), e);
    }
    assert_eq!(errors.len(), 4, "{errors:?}");
    let mut frames = 0;
    for phase in ["parked", "driving"] {
        let video = &errors[&(phase.to_owned(), "video path".to_owned())];
        let noise = &errors[&(phase.to_owned(), "headband-noise model".to_owned())];
        assert_eq!(video.frames, noise.frames);
        frames += video.frames;
        // The video path: the bars of the renderer sweep (gazemap-vision's
        // `rendered_headband_poses_are_recovered_within_the_bars`: blur σ 0.6 px, noise σ 2
        // gray levels at 1280×720 give a rotation median ≤ 0.5°, p95 ≤ 1.5°, a position median
        // ≤ 3 mm, p95 ≤ 10 mm); the headband stays in view, so few frames are missing.
        assert!(
            video.rotation_deg[0] <= 0.5 && video.rotation_deg[1] <= 1.5,
            "{phase}: {video:?}"
        );
        assert!(
            video.position_mm[0] <= 3.0 && video.position_mm[1] <= 10.0,
            "{phase}: {video:?}"
        );
        assert!(video.missing_pct < 5.0, "{phase}: {video:?}");
        // The noise model: 0.7° per axis ([measurement] rotation_noise_deg), so the angle of
        // the rotation error is about 0.7° · √3 · (median of a χ₃ / √3 ≈ 0.89) ≈ 1.1°, with a
        // few percent of dropped frames (drop_rate and the tags' view angle).
        assert!(
            (0.7..1.6).contains(&noise.rotation_deg[0]),
            "{phase}: {noise:?}"
        );
        assert!(noise.missing_pct < 10.0, "{phase}: {noise:?}");
    }
    assert_eq!(frames, labels.len());

    // Table I of both sources, both phases, every group: nested regions, coverage in [0, 100].
    let rows = table_rows(&report, "## Table I");
    let mut seen = std::collections::BTreeSet::new();
    for row in &rows {
        assert_eq!(row.len(), 6, "{row:?}");
        let c = [number(&row[3]), number(&row[4]), number(&row[5])];
        assert!(
            c.iter().all(|v| (0.0..=100.0).contains(v)) && c[0] <= c[1] && c[1] <= c[2],
            "{row:?}"
        );
        seen.insert((row[0].clone(), row[1].clone(), row[2].clone()));
    }
    for phase in ["parked", "driving"] {
        for group in [
            "all",
            "left_windshield",
            "right_windshield",
            "outside_windshield",
        ] {
            for source in ["video path", "headband-noise model"] {
                let key = (phase.to_owned(), group.to_owned(), source.to_owned());
                assert!(seen.contains(&key), "no Table I row {key:?}");
            }
        }
    }
    // Each source's full report, as `gazemap evaluate` writes it.
    for source in ["video", "noise_model"] {
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(source).join("table1.json")).unwrap())
                .unwrap();
        assert!(json.get("schema").is_some(), "{source}: {json}");
        assert!(out.join(source).join("table1.md").is_file());
    }
}

#[test]
fn from_video_study_flags_are_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    for (args, message) in [
        (
            vec!["--video-drivers", "1"],
            "leave-one-driver-out evaluation needs at least 2",
        ),
        (vec!["--video-frame-rate-hz", "1"], "one frame"),
        (vec!["--video-study", "no-such.toml"], "no-such.toml"),
    ] {
        let out = dir.path().join("demo");
        let output = Command::new(env!("CARGO_BIN_EXE_gazemap"))
            .args(["demo", "--from-video"])
            .args(&args)
            .arg("--out")
            .arg(&out)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?}: nothing is written");
    }
    // The flags belong to --from-video.
    let output = Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args(["demo", "--video-drivers", "2", "--out"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
}
