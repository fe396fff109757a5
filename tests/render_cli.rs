//! End-to-end tests of `gazemap render` through the real binary: PNGs per frame at the
//! camera's size (with and without `--predictions`), a YUV4MPEG2 stream on standard output, an
//! accumulated map with its shares, and bad input (a photo of the wrong size, a frame range
//! outside the input, a model from another command, a surface the camera does not see): exit
//! 2, a clear message, nothing written.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

mod support;
use support::{gazemap, stderr};

fn example(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
        .to_str()
        .unwrap()
        .to_owned()
}

/// A small simulated recording (2 drivers, one look per marker) and a small model, once.
fn fixture() -> &'static (tempfile::TempDir, PathBuf, PathBuf, PathBuf) {
    static DATA: OnceLock<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = support::simulate_small(
            "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 2\nmale = 1\n",
            &[],
        );
        let frames = dir.path().join("frames.csv");
        let markers = dir.path().join("markers.json");
        let model = support::train_small(dir.path(), 600);
        (dir, frames, markers, model)
    })
}

/// The frame number of the first labelled frame of d01, parked.
fn labelled_frame(frames: &Path) -> u64 {
    let text = std::fs::read_to_string(frames).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|f| f[0] == "d01" && f[1] == "parked" && !f[4].is_empty() && f[13] == "0")
        .map(|f| f[2].parse().unwrap())
        .unwrap()
}

fn base_args(f: &(tempfile::TempDir, PathBuf, PathBuf, PathBuf)) -> Vec<&str> {
    vec![
        "render",
        "--model",
        f.3.to_str().unwrap(),
        "--frames",
        f.1.to_str().unwrap(),
        "--markers",
        f.2.to_str().unwrap(),
    ]
}

#[test]
fn renders_one_png_per_frame_at_the_camera_size() {
    let f = fixture();
    let out = f.0.path().join("maps");
    let n = labelled_frame(&f.1);
    let range = format!("{n}..{}", n + 2);
    let cabin = example("cabin_camera.json");
    let mut args = base_args(f);
    args.extend([
        "--camera",
        &cabin,
        "--frames-select",
        &range,
        "--out",
        out.to_str().unwrap(),
    ]);
    let o = gazemap(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // Two drivers × two phases × two frames.
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names.len(), 8, "{names:?}");
    assert!(names.contains(&format!("d01_parked_{n:06}.png")));
    for name in &names {
        let img = image::open(out.join(name)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1280, 720), "{name}");
    }
    // The labelled frame has a heat map: some viridis-yellow pixels.
    let img = image::open(out.join(format!("d01_parked_{n:06}.png")))
        .unwrap()
        .to_rgb8();
    let yellow = img
        .pixels()
        .filter(|p| p[0] > 180 && p[1] > 180 && p[2] < 90)
        .count();
    assert!(yellow > 50, "{yellow} yellow pixels");
}

#[test]
fn reads_predictions_and_streams_y4m_on_stdout() {
    let f = fixture();
    let predictions = f.0.path().join("gaze.jsonl");
    let o = gazemap(&[
        "predict",
        "--model",
        f.3.to_str().unwrap(),
        "--frames",
        f.1.to_str().unwrap(),
        "--normalization",
        "whole",
        "--region",
        "per-axis",
        "--out",
        predictions.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let n = labelled_frame(&f.1);
    let range = format!("{n}..{}", n + 3);
    let road = example("road_camera.json");
    let mut args = base_args(f);
    args.extend([
        "--predictions",
        predictions.to_str().unwrap(),
        "--camera",
        &road,
        "--surface",
        "sphere",
        "--distance-m",
        "20",
        "--frames-select",
        &range,
        "--out",
        "-",
    ]);
    let o = gazemap(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let header_end = o.stdout.iter().position(|b| *b == b'\n').unwrap();
    let header = String::from_utf8_lossy(&o.stdout[..header_end]);
    assert!(
        header.starts_with("YUV4MPEG2 W1920 H1080 F30:1"),
        "{header}"
    );
    let frame = 6 + 3 * 1920 * 1080;
    // 2 drivers × 2 phases × 3 frames.
    assert_eq!(o.stdout.len() - header_end - 1, 12 * frame);
    assert_eq!(&o.stdout[header_end + 1..header_end + 7], b"FRAME\n");
}

#[test]
fn accumulates_a_drive_with_its_shares() {
    let f = fixture();
    let out = f.0.path().join("trip");
    let cabin = example("cabin_camera.json");
    let mut args = base_args(f);
    args.extend([
        "--camera",
        &cabin,
        "--frames-select",
        "0..60",
        "--accumulate",
        "--out",
        out.to_str().unwrap(),
    ]);
    let o = gazemap(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let img = image::open(out.join("accumulated.png")).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1280, 720));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("accumulated.json")).unwrap())
            .unwrap();
    let predicted = v["predicted_frames"].as_f64().unwrap();
    assert!(predicted > 100.0, "{v}"); // 2 drivers × 2 phases × 60 frames
    let total: f64 = v["shares"]
        .as_object()
        .unwrap()
        .values()
        .map(|x| x.as_f64().unwrap())
        .sum();
    assert!((total - 1.0).abs() < 1e-6, "shares sum to {total}");
    let mass = v["mass_in_image"].as_f64().unwrap();
    assert!(
        mass <= predicted * (1.0 + 1e-9) && mass > 0.5 * predicted,
        "{mass} of {predicted}"
    );
}

fn assert_bad_input(o: &Output, needles: &[&str], out: &Path) {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    let e = stderr(o);
    for n in needles {
        assert!(e.contains(n), "{n:?} in {e}");
    }
    assert!(
        !out.exists() || std::fs::read_dir(out).unwrap().next().is_none(),
        "partial output in {}",
        out.display()
    );
}

#[test]
fn bad_input_is_refused_with_exit_2_and_no_output() {
    let f = fixture();
    let cabin = example("cabin_camera.json");
    let driver = example("driver_camera.json");
    // A photo whose size differs from the camera's.
    let photo = f.0.path().join("photo.png");
    image::RgbImage::new(640, 480).save(&photo).unwrap();
    let out = f.0.path().join("bad1");
    let mut args = base_args(f);
    args.extend([
        "--camera",
        &cabin,
        "--image",
        photo.to_str().unwrap(),
        "--frames-select",
        "0..2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_bad_input(&gazemap(&args), &["640×480", "1280×720"], &out);
    // A frame range outside the input.
    let out = f.0.path().join("bad2");
    let mut args = base_args(f);
    args.extend([
        "--camera",
        &cabin,
        "--frames-select",
        "900000..900010",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_bad_input(
        &gazemap(&args),
        &["--frames-select", "outside the input"],
        &out,
    );
    // A model written by another command (a `gazemap gpr fit` model).
    let csv = f.0.path().join("xy.csv");
    std::fs::write(
        &csv,
        (0..30).fold("x,y\n".to_owned(), |s, k| {
            s + &format!("{},{}\n", k, (k as f64 * 0.3).sin())
        }),
    )
    .unwrap();
    let gp = f.0.path().join("gp.json");
    let o = gazemap(&[
        "gpr",
        "fit",
        "--data",
        csv.to_str().unwrap(),
        "--x",
        "x",
        "--y",
        "y",
        "--out",
        gp.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = f.0.path().join("bad3");
    let o = gazemap(&[
        "render",
        "--model",
        gp.to_str().unwrap(),
        "--frames",
        f.1.to_str().unwrap(),
        "--markers",
        f.2.to_str().unwrap(),
        "--camera",
        &cabin,
        "--frames-select",
        "0..2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_bad_input(&o, &["not a gaze model written by `gazemap train`"], &out);
    // A surface the camera does not see: the windshield from the driver camera, which looks
    // at the driver from the other side of the glass.
    let out = f.0.path().join("bad4");
    let mut args = base_args(f);
    args.extend([
        "--camera",
        &driver,
        "--surface",
        "windshield",
        "--frames-select",
        "0..2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_bad_input(
        &gazemap(&args),
        &["does not see the windshield plane"],
        &out,
    );
}

#[test]
fn predicting_here_equals_reading_predict_whole_output() {
    // Without --predictions, render predicts the selected frames with the whole input's
    // statistics: the pictures equal those drawn from `predict --normalization whole`.
    let f = fixture();
    let predictions = f.0.path().join("whole.jsonl");
    let o = gazemap(&[
        "predict",
        "--model",
        f.3.to_str().unwrap(),
        "--frames",
        f.1.to_str().unwrap(),
        "--normalization",
        "whole",
        "--out",
        predictions.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let n = labelled_frame(&f.1);
    let range = n.to_string();
    let cabin = example("cabin_camera.json");
    let here = f.0.path().join("here");
    let read = f.0.path().join("read");
    let mut a = base_args(f);
    a.extend([
        "--camera",
        &cabin,
        "--frames-select",
        &range,
        "--out",
        here.to_str().unwrap(),
    ]);
    assert_eq!(gazemap(&a).status.code(), Some(0));
    let mut b = base_args(f);
    b.extend([
        "--camera",
        &cabin,
        "--frames-select",
        &range,
        "--predictions",
        predictions.to_str().unwrap(),
        "--out",
        read.to_str().unwrap(),
    ]);
    let o = gazemap(&b);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let name = format!("d01_parked_{n:06}.png");
    let x = image::open(here.join(&name)).unwrap().to_rgb8();
    let y = image::open(read.join(&name)).unwrap().to_rgb8();
    // The JSON's degrees round-trip to within an ulp: at most a level of rounding differs.
    let worst = x
        .as_raw()
        .iter()
        .zip(y.as_raw())
        .map(|(p, q)| p.abs_diff(*q))
        .max()
        .unwrap();
    assert!(worst <= 2, "pictures differ by up to {worst} levels");
}
