//! End-to-end tests of the study commands of the `gazemap` binary: a short `demo --quick` (and
//! with the `paper` preset and a train sample), the schema of `table1.json`, `evaluate` on bad
//! input (exit 2 with a clear message), and `train` + `predict` from a stream on standard
//! input, with running and whole-input normalization.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

mod support;
use support::{gazemap, stderr};

/// `gazemap demo --quick` run once into a temporary directory shared by the tests.
fn quick_demo() -> &'static (tempfile::TempDir, Output) {
    static DEMO: OnceLock<(tempfile::TempDir, Output)> = OnceLock::new();
    DEMO.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("demo");
        let o = gazemap(&["demo", "--quick", "--out", out.to_str().unwrap()]);
        (dir, o)
    })
}

fn demo_dir() -> PathBuf {
    quick_demo().0.path().join("demo")
}

#[test]
fn a_quick_demo_prints_table1_and_writes_the_report() {
    let (_, o) = quick_demo();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for text in [
        "Phase 1 (while parked)",
        "Phase 2 (while driving)",
        "95% CI",
        "of the sphere",
    ] {
        assert!(stdout.contains(text), "{text:?} in\n{stdout}");
    }
    for name in [
        "table1.md",
        "table1.csv",
        "table1.json",
        "report.json",
        "report.md",
        "fig5_parked.png",
        "fig5_driving.png",
        "reliability_all.png",
        "reliability_left_windshield.png",
        "reliability_right_windshield.png",
        "reliability_outside_windshield.png",
        "data/frames.csv",
        "data/markers.json",
    ] {
        let path = demo_dir().join(name);
        assert!(path.is_file(), "{} written", path.display());
        assert!(
            stdout.contains(&path.display().to_string()),
            "the demo says where"
        );
    }
    let png = std::fs::read(demo_dir().join("fig5_parked.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
}

#[test]
fn table1_json_has_phases_groups_splits_and_levels() {
    let (_, o) = quick_demo();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(o));
    let text = std::fs::read_to_string(demo_dir().join("table1.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(keys(&v), ["driving", "parked", "schema"]);
    assert_eq!(v["schema"], "gazemap.table1/1");
    for phase in ["parked", "driving"] {
        assert_eq!(
            keys(&v[phase]),
            [
                "all",
                "left_windshield",
                "outside_windshield",
                "right_windshield"
            ]
        );
        for group in [
            "all",
            "left_windshield",
            "right_windshield",
            "outside_windshield",
        ] {
            assert_eq!(keys(&v[phase][group]), ["test", "train"]);
            for split in ["train", "test"] {
                let cell = &v[phase][group][split];
                assert_eq!(keys(cell), ["ci50", "ci75", "ci95"]);
                for level in ["ci50", "ci75", "ci95"] {
                    let x = cell[level].as_f64().expect("a number");
                    assert!(
                        (0.0..=1.0).contains(&x),
                        "{phase}/{group}/{split}/{level} = {x}"
                    );
                }
            }
        }
    }
}

/// A small simulated recording (3 drivers, each marker once), written by `gazemap simulate`.
fn small_recording() -> &'static (tempfile::TempDir, String) {
    static DATA: OnceLock<(tempfile::TempDir, String)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("small.toml");
        std::fs::write(
            &config,
            "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 3\nmale = 2\n",
        )
        .unwrap();
        let o = gazemap(&[
            "simulate",
            "--config",
            config.to_str().unwrap(),
            "--out",
            dir.path().to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let frames = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
        (dir, frames)
    })
}

/// Writes the frames whose lines pass `keep` (after `edit`) and runs `evaluate` on them.
fn evaluate_edited(name: &str, edit: impl Fn(&str) -> Option<String>) -> Output {
    let (dir, frames) = small_recording();
    let mut lines = frames.lines();
    let mut text = format!("{}\n", lines.next().unwrap());
    for line in lines {
        if let Some(l) = edit(line) {
            text.push_str(&l);
            text.push('\n');
        }
    }
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join(format!("{name}.out"));
    gazemap(&[
        "evaluate",
        "--frames",
        path.to_str().unwrap(),
        "--markers",
        dir.path().join("markers.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--inducing",
        "16",
    ])
}

/// Columns of the frames CSV: driver, phase, frame, time_s, target, …
fn field(line: &str, k: usize) -> &str {
    line.split(',').nth(k).unwrap_or("")
}

fn assert_bad_input(o: &Output, needles: &[&str]) {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    let e = stderr(o);
    for n in needles {
        assert!(e.contains(n), "{n:?} in\n{e}");
    }
}

#[test]
fn an_unknown_marker_id_is_bad_input() {
    let done = std::cell::Cell::new(false);
    let o = evaluate_edited("unknown.csv", |l| {
        if !done.get() && !field(l, 4).is_empty() {
            done.set(true);
            let mut f: Vec<&str> = l.split(',').collect();
            f[4] = "77";
            return Some(f.join(","));
        }
        Some(l.to_owned())
    });
    assert_bad_input(&o, &["target 77 is not a marker id", "d01"]);
}

#[test]
fn a_driver_without_frames_in_a_phase_is_bad_input() {
    let o = evaluate_edited("nophase.csv", |l| {
        (!(field(l, 0) == "d02" && field(l, 1) == "driving")).then(|| l.to_owned())
    });
    assert_bad_input(&o, &["driver d02", "driving"]);
}

#[test]
fn fewer_than_two_drivers_is_bad_input() {
    let o = evaluate_edited("one.csv", |l| (field(l, 0) == "d01").then(|| l.to_owned()));
    assert_bad_input(&o, &["at least 2 drivers", "d01"]);
}

#[test]
fn no_labelled_frames_is_bad_input() {
    let o = evaluate_edited("unlabelled.csv", |l| {
        let mut f: Vec<&str> = l.split(',').collect();
        f[4] = "";
        Some(f.join(","))
    });
    assert_bad_input(&o, &["no labelled frames"]);
}

#[test]
fn train_refuses_the_plus_methods_naming_the_flag_value() {
    for method in ["cv-plus", "jackknife-plus", "cv-plus-frames"] {
        let (o, model) = run_train(
            &format!("refused-{method}.model"),
            &["--preset", "calibrated", "--conformal-method", method],
        );
        let flag = format!("--conformal-method {method}:");
        let value = format!("= {method}:");
        assert_bad_input(&o, &[&flag, &value, "evaluate (or demo) measures them"]);
        let e = stderr(&o);
        for rust_name in ["CvPlus", "JackknifePlus", "CvPlusFrames"] {
            assert!(!e.contains(rust_name), "{rust_name:?} in\n{e}");
        }
        assert!(!model.exists(), "no model file written for {method}");
    }
}

/// The gaze model trained (`gazemap train`) on the small recording, once.
fn small_model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| train_small("gaze.model", &[]))
}

/// Runs `gazemap train` of a light model (16 inducing points) on the small recording into
/// `name` beside it, with `extra` flags; returns the run and the model's path.
fn run_train(name: &str, extra: &[&str]) -> (Output, PathBuf) {
    let (dir, _) = small_recording();
    let model = dir.path().join(name);
    let frames = dir.path().join("frames.csv");
    let markers = dir.path().join("markers.json");
    let mut args = vec![
        "train",
        "--frames",
        frames.to_str().unwrap(),
        "--markers",
        markers.to_str().unwrap(),
        "--inducing",
        "16",
        "--out",
        model.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    (gazemap(&args), model)
}

/// [`run_train`], which must succeed; the model's path.
fn train_small(name: &str, extra: &[&str]) -> PathBuf {
    let (o, model) = run_train(name, extra);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    model
}

/// The first 400 frames of the small recording (d01, parked) with a malformed line.
fn stream_input(frames: &str) -> String {
    let mut input: Vec<&str> = frames.lines().take(401).collect();
    input.insert(50, "d01,parked,not-a-number,0,,0,0,0,0,0,0,0,,0");
    input.join("\n") + "\n"
}

/// Runs `gazemap predict --frames -` with `text` on standard input.
fn predict_stdin(model: &Path, text: &str, extra: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args([
            "predict",
            "--model",
            model.to_str().unwrap(),
            "--frames",
            "-",
        ])
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let text = text.to_owned();
    let writer = std::thread::spawn(move || stdin.write_all(text.as_bytes()));
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    o
}

fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn train_then_predict_from_a_stream() {
    let (_, frames) = small_recording();
    let model = small_model();

    // Stream the first 400 frames of d01 and a malformed line on standard input.
    let o = predict_stdin(model, &stream_input(frames), &[]);
    // The malformed line is skipped and every other frame predicted; the run exits 2 for it.
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("skipped"),
        "the malformed line is reported"
    );
    let lines: Vec<serde_json::Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 400, "one record per good frame");
    let mut missing = 0;
    for (k, r) in lines.iter().enumerate() {
        assert_eq!(r["frame"].as_u64().unwrap(), k as u64, "in order");
        if r["missing"] == true {
            missing += 1;
            assert!(r.get("theta_deg").is_none());
        } else {
            let share = r["sphere_share"].as_f64().unwrap();
            assert!(share > 0.0 && share < 1.0, "{r}");
            assert!(r["sigma_theta_deg"].as_f64().unwrap() > 0.0);
            assert_eq!(r["region"]["level"], 0.95);
        }
    }
    let expected_missing = frames
        .lines()
        .skip(1)
        .take(400)
        .filter(|l| l.ends_with(",1") || l.ends_with(",true"))
        .count();
    assert_eq!(
        missing, expected_missing,
        "frames without a pose are marked"
    );
}

#[test]
fn predict_rejects_a_file_that_is_not_a_model() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.model");
    std::fs::write(&bogus, b"hello").unwrap();
    let frames = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/headpose.csv");
    let o = gazemap(&[
        "predict",
        "--model",
        bogus.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
    ]);
    assert_bad_input(&o, &["not a gazemap gaze model"]);
}

#[test]
fn predict_normalizes_with_the_whole_input_from_stdin_or_a_file() {
    let (dir, frames) = small_recording();
    let model = small_model();
    let text = stream_input(frames);
    let whole = predict_stdin(model, &text, &["--normalization", "whole"]);
    // The malformed line is skipped (exit 2), every other frame predicted.
    assert_eq!(whole.status.code(), Some(2), "{}", stderr(&whole));
    assert!(
        stderr(&whole).contains("skipped"),
        "the malformed line is reported"
    );
    let records = json_lines(&whole);
    assert_eq!(records.len(), 400, "one record per good frame");
    for (k, r) in records.iter().enumerate() {
        assert_eq!(r["frame"].as_u64().unwrap(), k as u64, "in input order");
    }
    // The same input from a file gives the same records.
    let file = dir.path().join("stream.csv");
    std::fs::write(&file, &text).unwrap();
    let from_file = gazemap(&[
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--frames",
        file.to_str().unwrap(),
        "--normalization",
        "whole",
    ]);
    assert_eq!(from_file.status.code(), Some(2), "{}", stderr(&from_file));
    assert_eq!(from_file.stdout, whole.stdout);
    // Running statistics differ from the whole input's during the stream and meet them at its
    // end (the last frame with a pose has seen every frame).
    let running = json_lines(&predict_stdin(model, &text, &[]));
    let posed: Vec<usize> = (0..400)
        .filter(|&k| records[k]["missing"] == false)
        .collect();
    let theta = |v: &[serde_json::Value], k: usize| v[k]["theta_deg"].as_f64().unwrap();
    let first = posed[0];
    let last = *posed.last().unwrap();
    assert!(
        (theta(&running, first) - theta(&records, first)).abs() > 1e-6,
        "the warm-up statistics are not the whole input's"
    );
    assert!(
        (theta(&running, last) - theta(&records, last)).abs() < 1e-6,
        "running {} whole {}",
        theta(&running, last),
        theta(&records, last)
    );
}

#[test]
fn the_paper_preset_runs_in_the_demo_with_a_train_sample() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let o = gazemap(&[
        "demo",
        "--quick",
        "--preset",
        "paper",
        "--subset",
        "300",
        "--train-sample",
        "500",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("preset paper"), "{stdout}");
    assert!(
        stdout.contains("random sample of 500 training frames"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["model"]["preset"], "paper");
    assert_eq!(report["model"]["subset_size"], 300);
    for phase in ["parked", "driving"] {
        let p = &report["phases"][phase];
        for fold in p["folds"].as_array().unwrap() {
            assert_eq!(fold["train_frames_evaluated"], 500, "{phase}");
            assert!(fold["train_frames"].as_u64().unwrap() > 500);
            let se = fold["train_sample_se"]["all"]["ci95"].as_f64().unwrap();
            assert!(se > 0.0 && se < 0.05, "{phase}: SE {se}");
        }
        assert!(
            p["train_sample"]["table1_train_se"]["all"]["ci95"]
                .as_f64()
                .unwrap()
                > 0.0
        );
    }
    let bad = gazemap(&[
        "demo",
        "--quick",
        "--train-sample",
        "lots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_bad_input(&bad, &["--train-sample", "lots"]);
}

/// A road-anchored model of the small recording (issue 16).
fn road_model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        train_small(
            "road.model",
            &[
                "--search-frames",
                "400",
                "--pose-normalization",
                "road-anchored",
            ],
        )
    })
}

#[test]
fn a_driver_state_saved_by_predict_calibrates_the_driver_from_the_first_frame() {
    let (dir, frames) = small_recording();
    let model = road_model();
    let state = dir.path().join("drivers.json");
    let _ = std::fs::remove_file(&state);
    let input: String = frames.lines().take(401).collect::<Vec<_>>().join("\n") + "\n";
    let state_arg = ["--driver-state", state.to_str().unwrap(), "--warmup-s", "5"];
    // From a file: a usage error ends a run before standard input is read.
    let input_file = dir.path().join("first400.csv");
    std::fs::write(&input_file, &input).unwrap();
    let predict_file = |model: &Path, extra: &[&str]| {
        let mut args = vec![
            "predict",
            "--model",
            model.to_str().unwrap(),
            "--frames",
            input_file.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        gazemap(&args)
    };
    let first = predict_file(model, &state_arg);
    assert_eq!(first.status.code(), Some(0), "{}", stderr(&first));
    let lines = json_lines(&first);
    assert_eq!(lines.len(), 400, "every frame at once, none held back");
    assert_eq!(lines[0]["calibrating"], true, "{}", lines[0]);
    assert_eq!(lines[399]["calibrating"], false, "{}", lines[399]);
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert_eq!(saved["schema"], "gazemap.driver_state/1");
    assert_eq!(saved["drivers"][0]["method"], "road_anchored");
    // The known driver is calibrated from the first frame of the next run.
    let again = predict_file(model, &state_arg);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert!(json_lines(&again).iter().all(|r| r["calibrating"] == false));
    // A normalization the model was not trained with is a usage error; so is a calibration
    // file for another normalization.
    let o = predict_file(small_model(), &["--pose-normalization", "offset"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("trained with the eq1"),
        "{}",
        stderr(&o)
    );
    let cal = dir.path().join("frames.csv");
    let o = predict_file(model, &["--calibration", cal.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // Eq. 1's model takes a calibration recording: every frame predicted, none calibrating.
    let o = predict_file(
        small_model(),
        &[
            "--pose-normalization",
            "calibration",
            "--calibration",
            cal.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 400);
    assert!(lines.iter().all(
        |r| r["calibrating"] == false && (r["missing"] == true || r.get("theta_deg").is_some())
    ));
    // A segment marked in the optional `calibration` column (the first 100 frames): held back,
    // then calibrating; every later frame is not. With a second source it is a usage error.
    let mut marked = String::new();
    for (i, line) in input.lines().enumerate() {
        let flag = match i {
            0 => "calibration",
            1..=100 => "1",
            _ => "0",
        };
        marked.push_str(&format!("{line},{flag}\n"));
    }
    std::fs::write(&input_file, &marked).unwrap();
    let column = [
        "--pose-normalization",
        "calibration",
        "--calibration-column",
    ];
    let o = predict_file(small_model(), &column);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 400);
    for (i, r) in lines.iter().enumerate() {
        assert_eq!(r["calibrating"], i < 100, "record {i}: {r}");
    }
    let o = predict_file(
        small_model(),
        &[&column[..], &["--calibration-frames", "0:10"]].concat(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("give one of"), "{}", stderr(&o));
}

#[test]
fn predict_runs_many_recordings_and_reports_a_failing_one_without_stopping() {
    let (dir, frames) = small_recording();
    let model = small_model();
    let fleet = dir.path().join("fleet");
    for d in ["a", "b"] {
        std::fs::create_dir_all(fleet.join(d)).unwrap();
        let text: Vec<&str> = frames.lines().take(201).collect();
        std::fs::write(fleet.join(d).join("frames.csv"), text.join("\n") + "\n").unwrap();
    }
    let out = dir.path().join("gaze");
    let missing = fleet.join("c/frames.csv");
    let glob = fleet.join("*/frames.csv");
    let o = gazemap(&[
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--frames",
        glob.to_str().unwrap(),
        missing.to_str().unwrap(),
        "--normalization",
        "whole",
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    // The missing input is reported by name and the run says so in its exit code (a wrong
    // path: 2); the two others are written in full, one output each, named after their folder.
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("c/frames.csv"), "{}", stderr(&o));
    for name in ["a_frames.jsonl", "b_frames.jsonl"] {
        let text =
            std::fs::read_to_string(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(text.lines().count(), 200, "{name}: one record per frame");
    }
    assert!(!out.join("c_frames.jsonl").exists());
    // --driver-state belongs to one recording.
    let o = gazemap(&[
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--frames",
        glob.to_str().unwrap(),
        "--driver-state",
        dir.path().join("state.json").to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--driver-state"), "{}", stderr(&o));
}

#[test]
fn predict_with_markers_adds_the_zone_filter_to_every_record() {
    let (dir, frames) = small_recording();
    let model = small_model();
    let markers = dir.path().join("markers.json");
    let input: String = frames.lines().take(301).collect::<Vec<_>>().join("\n") + "\n";
    let o = predict_stdin(model, &input, &["--markers", markers.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 300);
    let mut predicted = 0;
    for r in &lines {
        let a = &r["attention"];
        let p = a["p"].as_object().unwrap();
        assert_eq!(p.len(), 10, "the default zones: {a}");
        let sum: f64 = p.values().map(|v| v.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-4, "{a}");
        assert!(p.contains_key(a["zone"].as_str().unwrap()));
        let buffer = a["buffer_s"].as_f64().unwrap();
        assert!((0.0..=2.0).contains(&buffer), "{a}");
        // A frame with a prediction has its zone masses; the record's own keys are unchanged.
        if r.get("theta_deg").is_some() {
            predicted += 1;
            let m = a["p_frame"].as_object().unwrap();
            let sum: f64 = m.values().map(|v| v.as_f64().unwrap()).sum();
            assert!((sum - 1.0).abs() < 1e-4, "{a}");
        } else {
            assert!(a["p_frame"].is_null(), "{r}");
        }
    }
    assert!(predicted > 0);
    // Time going backwards within a recording is an error (exit 2) that says where.
    let mut rows: Vec<&str> = frames.lines().take(101).collect();
    rows.swap(60, 61);
    let o = predict_stdin(
        model,
        &(rows.join("\n") + "\n"),
        &[
            "--markers",
            markers.to_str().unwrap(),
            "--normalization",
            "whole",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("time"), "{}", stderr(&o));
}

/// `train --noise heteroscedastic` stores the noise in the model file, and `predict` reads it
/// from there (no flag) and predicts every frame with a positive spread.
#[test]
fn train_with_heteroscedastic_noise_then_predict() {
    let (_, frames) = small_recording();
    let model = train_small("hetero.model", &["--noise", "heteroscedastic"]);
    let bytes = std::fs::read(&model).unwrap();
    let needle = br#""noise":"heteroscedastic""#;
    assert!(
        bytes.windows(needle.len()).any(|w| w == needle),
        "the header names the noise"
    );
    let o = predict_stdin(&model, &stream_input(frames), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let sigmas: Vec<f64> = json_lines(&o)
        .iter()
        .filter_map(|r| r["sigma_theta_deg"].as_f64())
        .collect();
    assert!(sigmas.len() > 300);
    let (lo, hi) = sigmas
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(lo > 0.0 && hi > lo, "{lo} {hi}");
}

/// `train --angles coregionalized` stores the coregionalized GP in the model file, and
/// `predict` reads it from there: every record has the rotated ellipse of its 2×2 covariance.
/// Combinations it does not support are refused with exit 2, naming the flags.
#[test]
fn train_with_coregionalized_angles_then_predict_and_refuse_bad_combinations() {
    let (dir, frames) = small_recording();
    let model = train_small(
        "icm.model",
        &["--angles", "coregionalized", "--icm-frames", "300"],
    );
    let bytes = std::fs::read(&model).unwrap();
    let needle = br#""angles":"coregionalized""#;
    assert!(bytes.windows(needle.len()).any(|w| w == needle));
    let o = predict_stdin(&model, &stream_input(frames), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let covs: Vec<Vec<f64>> = json_lines(&o)
        .iter()
        .filter_map(|r| r.pointer("/region/calibrated/covariance_deg2").cloned())
        .map(|c| {
            c.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    assert!(covs.len() > 300, "{}", covs.len());
    assert!(covs.iter().all(|c| c[0] > 0.0 && c[0] * c[2] > c[1] * c[1]));
    assert!(covs.iter().any(|c| c[1] != 0.0), "correlated angles");
    let frames = dir.path().join("frames.csv");
    let markers = dir.path().join("markers.json");
    for (extra, needles) in [
        (
            &["--noise", "heteroscedastic"][..],
            &["--noise homoscedastic with --angles coregionalized"][..],
        ),
        (
            &["--preset", "calibrated", "--conformal-method", "cv-plus"][..],
            &["jackknife method with --angles coregionalized"][..],
        ),
    ] {
        let mut args = vec!["--angles", "coregionalized"];
        args.extend_from_slice(extra);
        let (o, out) = run_train("refused.model", &args);
        assert_bad_input(&o, needles);
        assert!(!out.exists());
    }
    let o = gazemap(&[
        "evaluate",
        "--frames",
        frames.to_str().unwrap(),
        "--markers",
        markers.to_str().unwrap(),
        "--angles",
        "coregionalized",
        "--region",
        "per-axis",
        "--out",
        dir.path().join("refused-eval").to_str().unwrap(),
    ]);
    assert_bad_input(&o, &["rotated ellipses: use the ellipse region"]);
}
