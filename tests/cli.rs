//! End-to-end tests of the `gazemap` binary: exit codes, messages and the documented examples.

use std::path::{Path, PathBuf};
use std::process::Output;

mod support;
use support::gazemap_at_root as gazemap;
use support::stderr;

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
}

#[test]
fn formats_check_accepts_the_examples() {
    let files: Vec<String> = [
        "markers.json",
        "driver_camera.json",
        "road_camera.json",
        "headband.json",
        "headpose.csv",
    ]
    .iter()
    .map(|f| example(f).display().to_string())
    .collect();
    let mut args = vec!["formats", "check"];
    args.extend(files.iter().map(String::as_str));
    let markers = example("markers.json").display().to_string();
    args.extend(["--markers", &markers]);
    let out = gazemap(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("ok: ")).count(),
        5,
        "{stdout}"
    );
}

#[test]
fn a_malformed_frames_csv_exits_2_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("headpose.csv")).unwrap();
    // A NaN in the 6th data row: line 7 of the file.
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut fields: Vec<&str> = lines[6].split(',').collect();
    fields[9] = "NaN";
    lines[6] = fields.join(",");
    let nan = dir.path().join("nan.csv");
    std::fs::write(&nan, lines.join("\n")).unwrap();
    let out = gazemap(&["formats", "check", nan.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains(&format!("error: {}:7: column \"yaw_deg\"", nan.display())),
        "{err}"
    );

    // A missing column.
    let cut: Vec<String> = text
        .lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 8)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect();
    let nocol = dir.path().join("nocol.csv");
    std::fs::write(&nocol, cut.join("\n")).unwrap();
    let out = gazemap(&["formats", "check", nocol.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains(&format!(
            "{}:1: missing column \"pitch_deg\"",
            nocol.display()
        )),
        "{err}"
    );
}

#[test]
fn usage_errors_exit_2_and_help_lists_the_commands() {
    let out = gazemap(&["no-such-command"]);
    assert_eq!(out.status.code(), Some(2));
    let out = gazemap(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(help.contains("formats"), "{help}");
    assert!(help.contains("Exit codes"), "{help}");
}

#[test]
fn an_unknown_marker_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("headpose.csv"))
        .unwrap()
        .replacen(",5,", ",42,", 1);
    let path = dir.path().join("unknown.csv");
    std::fs::write(&path, text).unwrap();
    let markers = example("markers.json");
    let out = gazemap(&[
        "formats",
        "check",
        path.to_str().unwrap(),
        "--markers",
        markers.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("unknown marker id"),
        "{}",
        stderr(&out)
    );
}

/// The closed-form data set of `scripts/cli_reference_values.py`.
fn write_reference_data(path: &Path) {
    let mut text = String::from("x1,x2,y,unused\n");
    for i in 0..40 {
        let i = f64::from(i);
        let x1 = (0.37 * i).sin();
        let x2 = (0.71 * i + 0.3).cos();
        let y = x1 * x1 - 0.5 * x2 + 0.1 * (5.3 * i).sin();
        text += &format!("{x1},{x2},{y},abc\n");
    }
    std::fs::write(path, text).unwrap();
}

fn read_csv_column(path: &Path, column: usize) -> Vec<f64> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(column).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn gpr_fit_fixed_and_predict_match_scikit_learn() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("train.csv");
    write_reference_data(&data);
    let model = dir.path().join("model.json");
    let out = gazemap(&[
        "gpr",
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--x",
        "x1,x2",
        "--y",
        "y",
        "--basis",
        "none",
        "--fixed",
        "sigma_f=1.3,length_scale=0.8,sigma_n=0.2",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    for key in [
        "hyperparameters",
        "beta",
        "log_marginal_likelihood",
        "method",
        "basis",
        "kernel",
        "n_train",
    ] {
        assert!(json.get(key).is_some(), "model JSON lacks {key}");
    }
    // scikit-learn 1.9.1, scripts/cli_reference_values.py: fixed kernel, optimizer=None, alpha=0.
    let lml = json["log_marginal_likelihood"].as_f64().unwrap();
    assert!((lml - 1.3434274941173356).abs() <= 1e-9 * 1.34, "LML {lml}");
    assert_eq!(json["n_train"].as_u64(), Some(40));

    let pred = dir.path().join("pred.csv");
    let out = gazemap(&[
        "gpr",
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let header = std::fs::read_to_string(&pred)
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_owned();
    assert_eq!(header, "mean,sd_latent,sd,lower,upper");
    let mean = read_csv_column(&pred, 0);
    let sd = read_csv_column(&pred, 2);
    let lower = read_csv_column(&pred, 3);
    assert_eq!(mean.len(), 40);
    let ref_mean = [
        -0.4913203286825727,
        -0.14605604726265264,
        0.5390513686049196,
    ];
    let ref_sd = [0.2159332675467725, 0.22446417230375465, 0.22708976512695206];
    for k in 0..3 {
        assert!(
            (mean[k] - ref_mean[k]).abs() < 1e-8,
            "mean[{k}] {} vs {}",
            mean[k],
            ref_mean[k]
        );
        assert!(
            (sd[k] - ref_sd[k]).abs() < 1e-8,
            "sd[{k}] {} vs {}",
            sd[k],
            ref_sd[k]
        );
        // 95% interval of a new observation: z = 1.959963984540054 (scipy.stats.norm.ppf(0.975)).
        let expect = ref_mean[k] - 1.959963984540054 * ref_sd[k];
        assert!((lower[k] - expect).abs() < 1e-8, "lower[{k}]");
    }
}

#[test]
fn gpr_fit_reaches_scikit_learns_optimum_and_the_binary_form_predicts_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("train.csv");
    write_reference_data(&data);
    let json_model = dir.path().join("model.json");
    let bin_model = dir.path().join("model.gpm");
    for model in [&json_model, &bin_model] {
        let out = gazemap(&[
            "gpr",
            "fit",
            "--data",
            data.to_str().unwrap(),
            "--x",
            "x1,x2",
            "--y",
            "y",
            "--basis",
            "none",
            "--restarts",
            "3",
            "--out",
            model.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_model).unwrap()).unwrap();
    // scikit-learn 1.9.1 with 5 restarts: 24.54697761130972.
    let lml = json["log_marginal_likelihood"].as_f64().unwrap();
    assert!(lml >= 24.54697761130972 - 1e-6 * 24.55, "LML {lml}");
    let mut predictions = Vec::new();
    for model in [&json_model, &bin_model] {
        let pred = dir.path().join("pred.csv");
        let out = gazemap(&[
            "gpr",
            "predict",
            "--model",
            model.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            pred.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        predictions.push(std::fs::read_to_string(&pred).unwrap());
    }
    assert_eq!(
        predictions[0], predictions[1],
        "JSON and binary models predict identically"
    );
}

#[test]
fn gpr_bad_input_exits_2_with_a_located_message() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("train.csv");
    write_reference_data(&data);
    let text = std::fs::read_to_string(&data).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let bad_row = "0.1,NaN,0.3,abc";
    lines[5] = bad_row;
    let nan = dir.path().join("nan.csv");
    std::fs::write(&nan, lines.join("\n")).unwrap();
    let model = dir.path().join("m.json");
    let m = model.to_str().unwrap();
    let cases: Vec<(Vec<&str>, String)> = vec![
        (
            vec!["--data", nan.to_str().unwrap(), "--x", "x1,x2", "--y", "y"],
            format!("{}:6: column \"x2\"", nan.display()),
        ),
        (
            vec!["--data", data.to_str().unwrap(), "--x", "x1,x3", "--y", "y"],
            "missing column \"x3\"".to_owned(),
        ),
        (
            vec![
                "--data",
                data.to_str().unwrap(),
                "--x",
                "x1",
                "--y",
                "unused",
            ],
            "column \"unused\"".to_owned(),
        ),
        (
            vec![
                "--data",
                data.to_str().unwrap(),
                "--x",
                "x1",
                "--y",
                "y",
                "--fixed",
                "sigma_f=1",
            ],
            "--fixed".to_owned(),
        ),
        (
            vec![
                "--data",
                data.to_str().unwrap(),
                "--x",
                "x1",
                "--y",
                "y",
                "--fixed",
                "sigma_f=-1,length_scale=1,sigma_n=0.1",
            ],
            "sigma_f".to_owned(),
        ),
    ];
    for (args, expect) in cases {
        let mut full = vec!["gpr", "fit", "--out", m];
        full.extend(args);
        let out = gazemap(&full);
        assert_eq!(out.status.code(), Some(2), "{full:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(&expect),
            "{full:?}: expected {expect:?} in {}",
            stderr(&out)
        );
        assert!(!model.exists(), "no model file is written on bad input");
    }
    let constant = dir.path().join("constant.csv");
    std::fs::write(&constant, "x,y\n0.1,2\n0.5,2\n0.9,2\n1.3,2\n").unwrap();
    let out = gazemap(&[
        "gpr",
        "fit",
        "--data",
        constant.to_str().unwrap(),
        "--x",
        "x",
        "--y",
        "y",
        "--out",
        m,
    ]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "constant target: {}",
        stderr(&out)
    );
    assert!(stderr(&out).contains("std(y) = 0"), "{}", stderr(&out));
    assert!(!model.exists());

    let not_a_model = dir.path().join("x.json");
    std::fs::write(&not_a_model, "{\"a\": 1}").unwrap();
    let pred = dir.path().join("p.csv");
    let out = gazemap(&[
        "gpr",
        "predict",
        "--model",
        not_a_model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(!pred.exists());
}

#[test]
fn simulate_writes_files_that_formats_check_accepts() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("small.toml");
    std::fs::write(
        &config,
        "[drivers]\ncount = 2\nmale = 1\n\n[study]\nlooks_per_marker = 1\n",
    )
    .unwrap();
    let out_dir = dir.path().join("sim");
    let out = gazemap(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let frames = out_dir.join("frames.csv");
    let markers = out_dir.join("markers.json");
    let out = gazemap(&[
        "formats",
        "check",
        frames.to_str().unwrap(),
        markers.to_str().unwrap(),
        "--markers",
        markers.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("2 drivers"), "{stdout}");
    // The same seed gives the same bytes.
    let again = dir.path().join("again");
    let out = gazemap(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(
        std::fs::read(&frames).unwrap(),
        std::fs::read(again.join("frames.csv")).unwrap()
    );
}

#[test]
fn simulate_rejects_a_bad_config_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[drivers]\ncuont = 2\n").unwrap();
    let out_dir = dir.path().join("sim");
    let out = gazemap(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("cuont"), "{}", stderr(&out));
    assert!(!out_dir.join("frames.csv").exists());
}

#[test]
fn tags_detect_finds_the_upstream_apriltag_test_tags() {
    // The AprilTag C library's own test images (crates/gazemap-vision/tests/data, BSD and
    // CC BY-SA 2.0; see the README there): 12, 25 and 10 tags of id 0.
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/gazemap-vision/tests/data");
    let names = [
        "33369213973_9d9bb4cc96_c_luma.pgm",
        "34085369442_304b6bafd9_c_luma.pgm",
        "34139872896_defdb2f8d9_c_luma.pgm",
    ];
    let paths: Vec<String> = names
        .iter()
        .map(|n| data.join(n).display().to_string())
        .collect();
    let mut args = vec!["tags", "detect", "--json"];
    args.extend(paths.iter().map(String::as_str));
    let out = gazemap(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["schema"], "gazemap.tag_detections/1");
    let json = &json["images"];
    let counts: Vec<usize> = json
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["detections"].as_array().unwrap().len())
        .collect();
    assert_eq!(counts, vec![12, 25, 10]);
    assert!(
        json[0]["detections"]
            .as_array()
            .unwrap()
            .iter()
            .all(|d| d["id"] == 0)
    );
}

#[test]
fn tags_detect_reports_a_corrupt_image_and_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let good = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/gazemap-vision/tests/data/34139872896_defdb2f8d9_c_luma.pgm");
    let out = gazemap(&[
        "tags",
        "detect",
        "--json",
        corrupt.to_str().unwrap(),
        good.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("corrupt.png"), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let good_entry = json["images"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| {
            f["file"]
                .as_str()
                .unwrap()
                .ends_with("defdb2f8d9_c_luma.pgm")
        })
        .expect("the good image is still processed");
    assert_eq!(good_entry["detections"].as_array().unwrap().len(), 10);
}

/// The frames CSV's rows as (driver, phase, frame, target, pose: [x, y, z, pitch, yaw, roll]).
type PoseRow = (String, String, u64, String, Option<[f64; 6]>);

fn pose_rows(path: &Path) -> Vec<PoseRow> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let pose = (f[5..11].iter().all(|v| !v.is_empty()))
                .then(|| std::array::from_fn(|k| f[5 + k].parse::<f64>().unwrap()));
            (
                f[0].to_owned(),
                f[1].to_owned(),
                f[2].parse().unwrap(),
                f[4].to_owned(),
                pose,
            )
        })
        .collect()
}

#[test]
fn simulate_video_then_headpose_with_labels_recovers_the_studys_poses() {
    // One driver, one look per marker, 2 frames per second (the slowest rate at which a
    // fixation still spans a frame): a 319-frame video of the protocol, rendered at the true
    // head poses (labels beside the frames CSV); `headpose --labels` joins the poses back.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(
        &config,
        "[drivers]\ncount = 1\nmale = 1\n\n[study]\nlooks_per_marker = 1\nframe_rate_hz = 2.0\n",
    )
    .unwrap();
    let sim = dir.path().join("sim");
    let video = sim.join("video");
    let out = gazemap(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        sim.to_str().unwrap(),
        "--video",
        video.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let labels = sim.join("labels.csv");
    let png = std::fs::read_dir(&video)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "png")
        })
        .count();
    let label_rows = std::fs::read_to_string(&labels).unwrap().lines().count() - 1;
    assert!(
        png > 20 && png == label_rows,
        "{png} frames, {label_rows} labels"
    );
    let measured = dir.path().join("headpose.csv");
    let out = gazemap(&[
        "headpose",
        "--frames",
        video.to_str().unwrap(),
        "--camera",
        example("driver_camera.json").to_str().unwrap(),
        "--headband",
        example("headband.json").to_str().unwrap(),
        "--labels",
        labels.to_str().unwrap(),
        "--out",
        measured.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // Row for row the study's frames (same driver, phase, frame, target), with a pose in
    // (almost) every frame, near the study's: the study's poses carry the simulator's headband
    // noise (about 1° and a few mm), the video's the vision pipeline's error (0.3° median), so
    // a convention or sign error (tens of degrees) or a shifted join cannot pass.
    let study = pose_rows(&sim.join("frames.csv"));
    let video_rows = pose_rows(&measured);
    assert_eq!(study.len(), video_rows.len());
    let mut posed = 0;
    for (s, v) in study.iter().zip(&video_rows) {
        assert_eq!((&s.0, &s.1, s.2, &s.3), (&v.0, &v.1, v.2, &v.3));
        if let (Some(a), Some(b)) = (s.4, v.4) {
            posed += 1;
            for k in 0..3 {
                assert!(
                    (a[k] - b[k]).abs() < 0.03,
                    "frame {}: position {k}: {a:?} vs {b:?}",
                    s.2
                );
            }
            for k in 3..6 {
                assert!(
                    (a[k] - b[k]).abs() < 6.0,
                    "frame {}: angle {k}: {a:?} vs {b:?}",
                    s.2
                );
            }
        }
    }
    assert!(
        posed * 100 >= study.len() * 95,
        "{posed} of {} frames with a pose",
        study.len()
    );
}

/// `headpose` over several inputs (a directory of rendered frames, a glob pattern matching a
/// second one, and a directory that does not exist): one CSV per input named after it, the
/// missing input reported by name without stopping the others, exit code 2; a bad
/// `--noise-contrast` is a usage error.
#[test]
fn headpose_runs_many_recordings_and_reports_a_failing_one_without_stopping() {
    use gazemap_vision::{HeadbandModel, HeadbandRenderer, RenderParams};
    let dir = tempfile::tempdir().unwrap();
    let camera = gazemap_formats::CameraFile::read(&example("driver_camera.json"))
        .unwrap()
        .camera;
    let headband = gazemap_formats::Headband::read(&example("headband.json")).unwrap();
    let model = HeadbandModel::from_headband(&headband).unwrap();
    let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default()).unwrap();
    for (drive, yaw) in [("drive_a", -20.0), ("drive_b", 35.0)] {
        let frames = dir.path().join("fleet").join(drive);
        std::fs::create_dir_all(&frames).unwrap();
        for k in 0..2u32 {
            let pose = gazemap_geometry::HeadPose::new(
                nalgebra::Vector3::new(0.0, 0.0, 0.7),
                gazemap_geometry::EulerAngles::from_degrees(5.0, yaw + 10.0 * f64::from(k), 0.0),
            );
            let image = renderer
                .render(&pose.camera_from_head(), u64::from(k))
                .image;
            image.save(frames.join(format!("{k:06}.png"))).unwrap();
        }
    }
    let out_dir = dir.path().join("poses");
    let fleet = dir.path().join("fleet");
    let args = |extra: &[&str]| -> Output {
        let a = fleet.join("drive_a");
        let pattern = fleet.join("drive_b*");
        let missing = fleet.join("drive_c");
        let mut v = vec![
            "headpose",
            "--frames",
            a.to_str().unwrap(),
            pattern.to_str().unwrap(),
            missing.to_str().unwrap(),
            "--camera",
            "examples/driver_camera.json",
            "--headband",
            "examples/headband.json",
            "--out-dir",
            out_dir.to_str().unwrap(),
        ];
        v.extend_from_slice(extra);
        gazemap(&v)
    };
    let out = args(&[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("drive_c"), "{err}");
    assert!(err.contains("1 of 3 inputs failed"), "{err}");
    for drive in ["drive_a", "drive_b"] {
        let csv = std::fs::read_to_string(out_dir.join(format!("{drive}.csv"))).unwrap();
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len(), 2, "{drive}: {csv}");
        assert!(
            rows.iter()
                .all(|r| r.starts_with(drive) && !r.contains("missing")),
            "{drive}: {csv}"
        );
    }
    assert!(!out_dir.join("drive_c.csv").exists());
    let out = args(&["--noise-contrast=-1"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("noise_contrast"), "{}", stderr(&out));
}
