//! End-to-end tests of `gazemap evaluate-attention`: the leave-one-driver-out evaluation of the
//! attention layer on a small simulated study and its drives written by `gazemap simulate
//! --drive` (every output written, one fold per driver, the folds' counts adding up to the
//! summed table), and bad input (a frame without truth, an unknown driver) exiting 2 with a
//! clear message and no output.

use std::path::Path;
use std::process::Output;
use std::sync::OnceLock;

mod support;
use support::{gazemap, path, stderr};

/// A small study (3 drivers, each marker once) with a 40 s drive per driver, once.
fn fixture() -> &'static tempfile::TempDir {
    static DATA: OnceLock<tempfile::TempDir> = OnceLock::new();
    DATA.get_or_init(|| {
        support::simulate_small(
            "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 3\nmale = 2\n[drive]\nduration_s = 40.0\n",
            &["--drive"],
        )
    })
}

fn evaluate(drives: &Path, out: &Path, extra: &[&str]) -> Output {
    let dir = fixture();
    let (frames, markers) = (
        dir.path().join("frames.csv"),
        dir.path().join("markers.json"),
    );
    let mut args = vec![
        "evaluate-attention",
        "--frames",
        path(&frames),
        "--markers",
        path(&markers),
        "--drives",
        path(drives),
        "--inducing",
        "16",
        "--search-frames",
        "400",
        "--samples",
        "5",
        "--out",
        path(out),
    ];
    args.extend_from_slice(extra);
    gazemap(&args)
}

#[test]
fn evaluate_attention_holds_out_each_driver_and_sums_the_folds() {
    let dir = fixture();
    let out = dir.path().join("eval");
    let o = evaluate(&dir.path().join("drives"), &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("leave-one-driver-out over 3 drive(s) (3600 frames)"),
        "{stdout}"
    );
    for name in [
        "attention_table.md",
        "attention_table.json",
        "folds.csv",
        "reliability.png",
    ] {
        assert!(out.join(name).is_file(), "{name} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("attention_table.json")).unwrap())
            .unwrap();
    assert_eq!(json["schema"], "gazemap.attention-evaluation/1");
    let folds = json["folds"].as_array().unwrap();
    let drivers: Vec<&str> = folds
        .iter()
        .map(|f| f["driver"].as_str().unwrap())
        .collect();
    assert_eq!(drivers, ["d01", "d02", "d03"]);
    // Each fold trains on the other two drivers' study frames only (driving phase): the
    // training counts differ per fold and none includes the held-out driver's frames.
    let study = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
    for f in folds {
        let held_out = f["driver"].as_str().unwrap();
        let others = study
            .lines()
            .skip(1)
            .filter(|l| l.contains(",driving,") && !l.starts_with(&format!("{held_out},")))
            .count();
        assert_eq!(f["training_frames"].as_u64().unwrap() as usize, others);
        assert_eq!(f["frames"], 1200);
    }
    // The summed scores are the folds' counts added: frames and true glances per method.
    for (k, m) in json["scores"].as_array().unwrap().iter().enumerate() {
        let sum = |key: &str| -> u64 {
            folds
                .iter()
                .map(|f| f["scores"][k][key].as_u64().unwrap())
                .sum()
        };
        assert_eq!(m["frames"].as_u64().unwrap(), sum("frames"));
        assert_eq!(m["glances_true"].as_u64().unwrap(), sum("glances_true"));
        let top1 = m["top1"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&top1), "{top1}");
    }
    let csv = std::fs::read_to_string(out.join("folds.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3 * 3, "{csv}");
    let md = std::fs::read_to_string(out.join("attention_table.md")).unwrap();
    assert!(
        md.contains("| smoother |") && md.contains("| d02 | 1200 |"),
        "{md}"
    );
}

#[test]
fn a_drive_frame_without_truth_exits_2_and_names_it() {
    let dir = fixture();
    let drives = dir.path().join("drives-cut");
    std::fs::create_dir_all(&drives).unwrap();
    for name in ["frames.csv", "truth_glances.jsonl"] {
        std::fs::copy(dir.path().join("drives").join(name), drives.join(name)).unwrap();
    }
    let truth = std::fs::read_to_string(dir.path().join("drives/truth_frames.csv")).unwrap();
    let kept: Vec<&str> = truth
        .lines()
        .filter(|l| !l.starts_with("d02,driving,7,"))
        .collect();
    assert_eq!(kept.len() + 1, truth.lines().count());
    std::fs::write(drives.join("truth_frames.csv"), kept.join("\n") + "\n").unwrap();
    let out = dir.path().join("eval-cut");
    let o = evaluate(&drives, &out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("d02") && e.contains("frame 7"), "{e}");
    assert!(!out.exists(), "no output on bad input");
}

#[test]
fn an_unknown_driver_exits_2_and_lists_the_drives() {
    let dir = fixture();
    let out = dir.path().join("eval-unknown");
    let o = evaluate(&dir.path().join("drives"), &out, &["--driver", "d09"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("d09") && e.contains("d01, d02, d03"), "{e}");
    assert!(!out.exists(), "no output on bad input");
}
