//! End-to-end tests of `gazemap attend`: a recording analysed offline (every output written and
//! consistent), the stream mode on standard input, and bad input (zones overlapping, naming
//! unknown markers, leaving directions unassigned; time going backwards) exiting 2 with a clear
//! message and no output.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

mod support;
use support::{gazemap, path, stderr};

/// A small study (3 drivers, each marker once) and a model trained on it, once.
fn fixture() -> &'static (tempfile::TempDir, PathBuf) {
    static DATA: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = support::simulate_small(
            "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 3\nmale = 2\n",
            &[],
        );
        let model = support::train_small(dir.path(), 500);
        (dir, model)
    })
}

/// The first `n` frames of d01's driving phase, as a frames CSV.
fn driving_frames(n: usize) -> String {
    let (dir, _) = fixture();
    let text = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let body: Vec<&str> = lines
        .filter(|l| l.starts_with("d01,driving,"))
        .take(n)
        .collect();
    format!("{header}\n{}\n", body.join("\n"))
}

#[test]
fn attend_offline_writes_every_output() {
    let (dir, model) = fixture();
    let frames = dir.path().join("d01.csv");
    std::fs::write(&frames, driving_frames(600)).unwrap();
    let out = dir.path().join("attention");
    let o = gazemap(&[
        "attend",
        "--model",
        path(model),
        "--markers",
        path(&dir.path().join("markers.json")),
        "--frames",
        path(&frames),
        "--samples",
        "20",
        "--out",
        path(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for name in [
        "frames.jsonl",
        "glances.jsonl",
        "events.jsonl",
        "summary.json",
        "summary.md",
        "timeline_d01_driving.png",
    ] {
        assert!(out.join(name).is_file(), "{name}");
    }
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("frames.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 600);
    for l in &lines {
        let p: f64 = l["p"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_f64().unwrap())
            .sum();
        assert!((p - 1.0).abs() < 1e-4, "{l}");
        assert!(l["buffer_s"].as_f64().unwrap() <= 2.0);
        assert!(l["p_buffer_empty"].is_number());
    }
    // Glances tile the recording.
    let glances: Vec<serde_json::Value> = std::fs::read_to_string(out.join("glances.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(!glances.is_empty());
    for w in glances.windows(2) {
        assert_eq!(w[0]["end_s"], w[1]["start_s"]);
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["recordings"][0]["frames"], 600);
    assert_eq!(summary["recordings"][0]["sampled_paths"], 20);
    let png = std::fs::read(out.join("timeline_d01_driving.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
}

#[test]
fn attend_streams_from_standard_input() {
    let (dir, model) = fixture();
    let mut child = Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args([
            "attend",
            "--model",
            path(model),
            "--markers",
            path(&dir.path().join("markers.json")),
            "--frames",
            "-",
            "--mode",
            "stream",
            "--warmup",
            "30",
            "--out",
            "-",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let text = driving_frames(300);
    let writer = std::thread::spawn(move || stdin.write_all(text.as_bytes()));
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let frames = lines.iter().filter(|l| l["type"] == "frame").count();
    assert_eq!(frames, 300);
    assert!(lines.iter().any(|l| l["type"] == "glance"));
    assert_eq!(lines.last().unwrap()["type"], "summary");
    assert!(
        lines
            .iter()
            .filter(|l| l["type"] == "frame")
            .all(|l| l["method"] == "filter")
    );
}

fn assert_bad_input(o: &Output, needles: &[&str]) {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    let e = stderr(o);
    for n in needles {
        assert!(e.contains(n), "{n:?} in {e}");
    }
}

fn attend_with_zones(zones: &str, frames: &str) -> (Output, PathBuf) {
    let (dir, model) = fixture();
    let case = tempfile::tempdir().unwrap().keep();
    let z = case.join("zones.json");
    std::fs::write(&z, zones).unwrap();
    let f = case.join("frames.csv");
    std::fs::write(&f, frames).unwrap();
    let out = case.join("out");
    let o = gazemap(&[
        "attend",
        "--model",
        path(model),
        "--markers",
        path(&dir.path().join("markers.json")),
        "--zones",
        path(&z),
        "--frames",
        path(&f),
        "--out",
        path(&out),
    ]);
    (o, out)
}

const HEAD: &str = r#"{"schema": "gazemap.zones/1", "frame": "driver_camera", "#;

#[test]
fn bad_zones_exit_2_and_say_which() {
    let frames = driving_frames(100);
    let all: String = (2..=21).map(|i| format!(", {i}")).collect();
    for (zones, needles) in [
        (
            format!(
                r#"{HEAD}"zones": [{{"name": "road", "role": "forward_road", "markers": [1{all}, 42]}}]}}"#
            ),
            vec!["marker 42", "road"],
        ),
        (
            format!(
                r#"{HEAD}"zones": [{{"name": "road", "role": "forward_road", "markers": [1{all}]}}, {{"name": "m", "role": "off_road", "markers": [14]}}]}}"#
            ),
            vec!["overlap", "marker 14"],
        ),
        (
            format!(
                r#"{HEAD}"zones": [{{"name": "road", "role": "forward_road", "markers": [1, 2, 3]}}]}}"#
            ),
            vec!["unassigned", "marker 4"],
        ),
        (
            format!(
                r#"{HEAD}"elsewhere": false, "zones": [{{"name": "road", "role": "forward_road", "markers": [1{all}]}}]}}"#
            ),
            vec!["unassigned", "cut-off"],
        ),
    ] {
        let (o, out) = attend_with_zones(&zones, &frames);
        assert_bad_input(&o, &needles);
        assert!(!out.join("frames.jsonl").exists(), "no output on bad input");
    }
}

#[test]
fn time_going_backwards_exits_2() {
    let mut frames: Vec<String> = driving_frames(200).lines().map(str::to_owned).collect();
    // Frame 100's time before frame 99's.
    let fields: Vec<&str> = frames[101].split(',').collect();
    let mut f: Vec<String> = fields.iter().map(|s| s.to_string()).collect();
    f[3] = "0.5".into();
    frames[101] = f.join(",");
    let text = frames.join("\n") + "\n";
    let (dir, model) = fixture();
    let case = tempfile::tempdir().unwrap().keep();
    let p = case.join("frames.csv");
    std::fs::write(&p, text).unwrap();
    let out = case.join("out");
    let o = gazemap(&[
        "attend",
        "--model",
        path(model),
        "--markers",
        path(&dir.path().join("markers.json")),
        "--frames",
        path(&p),
        "--out",
        path(&out),
    ]);
    assert_bad_input(&o, &["time", "not after the previous frame"]);
    assert!(!out.join("frames.jsonl").exists());
}
