//! The same fault gets the same exit code in every command (issues 14 and 17): a `--model`
//! that does not exist, or is a directory, is a wrong path on the command line — bad input,
//! exit 2 — in `predict`, `gpr predict` and `render`, as every other input path is
//! (`src/exit.rs`); the message names the file. The same holds for an input that does not
//! exist, a model file that is not one, a flag value out of its range and an output in a
//! directory that does not exist, in every command that takes one (README's exit-code table).

use std::path::Path;

mod support;
use support::gazemap_in as gazemap;

#[test]
fn a_model_path_that_is_wrong_is_exit_2_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let frames = examples.join("headpose.csv");
    let frames = frames.to_str().unwrap();
    let markers = examples.join("markers.json");
    let camera = examples.join("cabin_camera.json");
    std::fs::write(dir.path().join("g.csv"), "x,y\n0,1\n").unwrap();
    let commands: [&[&str]; 3] = [
        &["predict", "--model", "absent.model", "--frames", frames],
        &[
            "gpr",
            "predict",
            "--model",
            "absent.json",
            "--data",
            "g.csv",
            "--out",
            "p.csv",
        ],
        &[
            "render",
            "--model",
            "absent.model",
            "--frames",
            frames,
            "--markers",
            markers.to_str().unwrap(),
            "--camera",
            camera.to_str().unwrap(),
            "--out",
            "maps",
        ],
    ];
    for args in commands {
        let o = gazemap(dir.path(), args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("absent.") && err.contains("cannot read"),
            "{args:?}: {err}"
        );
        // A directory where the model file should be: the same answer.
        let absent = args.iter().find(|a| a.starts_with("absent.")).unwrap();
        std::fs::create_dir_all(dir.path().join(absent)).unwrap();
        let o = gazemap(dir.path(), args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?} (a directory): {err}");
        std::fs::remove_dir(dir.path().join(absent)).unwrap();
    }
}

#[test]
fn the_same_fault_is_exit_2_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let ex = |name: &str| examples.join(name).display().to_string();
    let (frames, markers, cabin) = (
        ex("headpose.csv"),
        ex("markers.json"),
        ex("cabin_camera.json"),
    );
    let (camera, headband) = (ex("driver_camera.json"), ex("headband.json"));
    let image = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/gazemap-vision/tests/data/34139872896_defdb2f8d9_c_luma.pgm")
        .display()
        .to_string();
    std::fs::write(dir.path().join("g.csv"), "x,y\n0,1\n1,2\n2,2.5\n").unwrap();
    std::fs::write(dir.path().join("bad.model"), "not a model\n").unwrap();
    std::fs::write(dir.path().join("bad.json"), "{\"x\": 1}\n").unwrap();
    // (what the message names, the command)
    let cases: Vec<(&str, Vec<&str>)> = vec![
        // An input that does not exist.
        (
            "absent.csv",
            vec![
                "train",
                "--frames",
                "absent.csv",
                "--markers",
                &markers,
                "--out",
                "t.model",
            ],
        ),
        (
            "absent.csv",
            vec![
                "evaluate",
                "--frames",
                "absent.csv",
                "--markers",
                &markers,
                "--out",
                "ev",
            ],
        ),
        (
            "absent.csv",
            vec![
                "gpr",
                "fit",
                "--data",
                "absent.csv",
                "--x",
                "x",
                "--y",
                "y",
                "--out",
                "g.json",
            ],
        ),
        (
            "absent.csv",
            vec!["import", "openface", "absent.csv", "--out", "i.csv"],
        ),
        ("absent.csv", vec!["formats", "check", "absent.csv"]),
        ("absent.png", vec!["tags", "detect", "absent.png"]),
        (
            "absent_dir",
            vec![
                "headpose",
                "--frames",
                "absent_dir",
                "--camera",
                &camera,
                "--headband",
                &headband,
                "--out",
                "h.csv",
            ],
        ),
        (
            "absent.toml",
            vec!["simulate", "--config", "absent.toml", "--out", "sim"],
        ),
        // A model file that is not one.
        (
            "gaze model",
            vec!["predict", "--model", "bad.model", "--frames", &frames],
        ),
        (
            "gaze model",
            vec![
                "attend",
                "--model",
                "bad.model",
                "--frames",
                &frames,
                "--markers",
                &markers,
                "--out",
                "att",
            ],
        ),
        (
            "gaze model",
            vec![
                "render",
                "--model",
                "bad.model",
                "--frames",
                &frames,
                "--camera",
                &cabin,
                "--markers",
                &markers,
                "--out",
                "maps",
            ],
        ),
        (
            "GP model",
            vec![
                "gpr", "predict", "--model", "bad.json", "--data", "g.csv", "--out", "p.csv",
            ],
        ),
        // A flag value out of its range.
        (
            "--fps",
            vec![
                "render",
                "--model",
                "bad.model",
                "--frames",
                &frames,
                "--camera",
                &cabin,
                "--fps",
                "0",
                "--out",
                "maps",
            ],
        ),
        (
            "min_tags",
            vec![
                "headpose",
                "--frames",
                "absent_dir",
                "--camera",
                &camera,
                "--headband",
                &headband,
                "--min-tags",
                "0",
                "--out",
                "h.csv",
            ],
        ),
        (
            "decimate",
            vec!["tags", "detect", "--decimate", "0", &image],
        ),
        (
            "inducing",
            vec![
                "gpr",
                "fit",
                "--data",
                "g.csv",
                "--x",
                "x",
                "--y",
                "y",
                "--method",
                "vfe",
                "--inducing",
                "0",
                "--out",
                "g.json",
            ],
        ),
        (
            "--warmup",
            vec![
                "predict",
                "--model",
                "bad.model",
                "--frames",
                &frames,
                "--warmup",
                "x",
            ],
        ),
        // An output in a directory that does not exist.
        (
            "nodir",
            vec![
                "gpr",
                "fit",
                "--data",
                "g.csv",
                "--x",
                "x",
                "--y",
                "y",
                "--out",
                "nodir/g.json",
            ],
        ),
        (
            "nodir",
            vec![
                "predict",
                "--model",
                "bad.model",
                "--frames",
                &frames,
                "--out",
                "nodir/p.jsonl",
            ],
        ),
        (
            "nodir",
            vec![
                "train",
                "--frames",
                &frames,
                "--markers",
                &markers,
                "--out",
                "nodir/t.model",
            ],
        ),
        (
            "nodir",
            vec!["import", "openface", "g.csv", "--out", "nodir/i.csv"],
        ),
    ];
    let mut wrong = Vec::new();
    for (names, args) in &cases {
        let o = gazemap(dir.path(), args);
        let err = String::from_utf8_lossy(&o.stderr);
        if o.status.code() != Some(2) || !err.contains(names) || err.contains("panicked") {
            wrong.push(format!(
                "{args:?}: exit {:?}, the message should name {names:?}: {err}",
                o.status.code()
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
