//! Hardening regressions through the real executable (issue 17): inputs the AprilTag C library
//! would crash on exit 2 with a message; and how the binary writes its outputs: an output that is one of the
//! inputs is refused (exit 2, the input untouched), whatever the spelling of its path; an
//! output in a missing directory is refused before any work; a special file (a device node
//! created here, never one of the machine's) is written into, not replaced; a symbolic link
//! stays a link; an existing file keeps its mode. The rules are in docs/formats.md, "How
//! outputs are written".

use std::path::Path;
use std::process::{Command, Output};

mod support;
use support::gazemap_in as gazemap;
use support::stderr;

/// A small regression data set for `gpr fit` (fits in milliseconds).
fn write_data(path: &Path) {
    let mut text = String::from("x,y\n");
    for i in 0..30 {
        let x = f64::from(i) * 0.2;
        text.push_str(&format!("{x},{}\n", x.sin()));
    }
    std::fs::write(path, text).unwrap();
}

fn assert_refused_as_input(o: &Output, input: &Path, before: &[u8]) {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    assert!(
        stderr(o).contains("is the same file as the input"),
        "{}",
        stderr(o)
    );
    assert_eq!(
        std::fs::read(input).unwrap(),
        before,
        "the input was changed"
    );
}

#[test]
fn an_output_that_is_an_input_is_refused_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data(&d.join("g.csv"));
    let before = std::fs::read(d.join("g.csv")).unwrap();
    // gpr fit: the same string, and another spelling of the same file.
    for out in ["g.csv", "./g.csv"] {
        let o = gazemap(
            d,
            &[
                "gpr", "fit", "--data", "g.csv", "--x", "x", "--y", "y", "--out", out,
            ],
        );
        assert_refused_as_input(&o, &d.join("g.csv"), &before);
    }
    // A hard link to the data is the same file too.
    std::fs::hard_link(d.join("g.csv"), d.join("link.csv")).unwrap();
    let o = gazemap(
        d,
        &[
            "gpr", "fit", "--data", "g.csv", "--x", "x", "--y", "y", "--out", "link.csv",
        ],
    );
    assert_refused_as_input(&o, &d.join("g.csv"), &before);
    // gpr predict: over its data and over its model.
    let o = gazemap(
        d,
        &[
            "gpr", "fit", "--data", "g.csv", "--x", "x", "--y", "y", "--out", "m.json",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let model = std::fs::read(d.join("m.json")).unwrap();
    let o = gazemap(
        d,
        &[
            "gpr", "predict", "--model", "m.json", "--data", "g.csv", "--out", "g.csv",
        ],
    );
    assert_refused_as_input(&o, &d.join("g.csv"), &before);
    let o = gazemap(
        d,
        &[
            "gpr", "predict", "--model", "m.json", "--data", "g.csv", "--out", "m.json",
        ],
    );
    assert_refused_as_input(&o, &d.join("m.json"), &model);
    // train and predict: over the frames, the markers, the model.
    std::fs::write(d.join("F.csv"), "frames").unwrap();
    std::fs::write(d.join("M.json"), "markers").unwrap();
    for (args, input) in [
        (
            vec![
                "train",
                "--frames",
                "F.csv",
                "--markers",
                "M.json",
                "--out",
                "F.csv",
            ],
            "F.csv",
        ),
        (
            vec![
                "train",
                "--frames",
                "F.csv",
                "--markers",
                "M.json",
                "--out",
                "./M.json",
            ],
            "M.json",
        ),
        (
            vec![
                "predict", "--model", "m.json", "--frames", "F.csv", "--out", "F.csv",
            ],
            "F.csv",
        ),
        (
            vec![
                "predict", "--model", "m.json", "--frames", "F.csv", "--out", "m.json",
            ],
            "m.json",
        ),
    ] {
        let before = std::fs::read(d.join(input)).unwrap();
        let o = gazemap(d, &args);
        assert_refused_as_input(&o, &d.join(input), &before);
    }
}

#[test]
fn an_output_in_a_missing_directory_is_refused_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data(&d.join("g.csv"));
    let o = gazemap(
        d,
        &[
            "gpr",
            "fit",
            "--data",
            "g.csv",
            "--x",
            "x",
            "--y",
            "y",
            "--out",
            "no/such/m.json",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not a directory"), "{}", stderr(&o));
    // An output that is a directory.
    std::fs::create_dir(d.join("out")).unwrap();
    let o = gazemap(
        d,
        &[
            "gpr", "fit", "--data", "g.csv", "--x", "x", "--y", "y", "--out", "out",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a directory"), "{}", stderr(&o));
}

#[cfg(unix)]
#[test]
fn special_files_links_and_modes_survive_an_output() {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_data(&d.join("g.csv"));
    let fit = |out: &str| {
        gazemap(
            d,
            &[
                "gpr", "fit", "--data", "g.csv", "--x", "x", "--y", "y", "--out", out,
            ],
        )
    };
    // A device node of our own (the null device's numbers), where the machine allows it
    // (root): it must stay a device, not become a regular file.
    let made = Command::new("mknod")
        .args([d.join("null").to_str().unwrap(), "c", "1", "3"])
        .status()
        .is_ok_and(|s| s.success());
    if made {
        let o = fit("null");
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let kind = std::fs::symlink_metadata(d.join("null"))
            .unwrap()
            .file_type();
        assert!(kind.is_char_device(), "the device node was replaced");
    } else {
        eprintln!("mknod is not permitted here: the device case is not run");
    }
    // A symbolic link: the file it points to is written, the link stays a link.
    std::fs::write(d.join("real.json"), "old").unwrap();
    std::os::unix::fs::symlink("real.json", d.join("link.json")).unwrap();
    let o = fit("link.json");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        std::fs::symlink_metadata(d.join("link.json"))
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert!(
        std::fs::read_to_string(d.join("real.json"))
            .unwrap()
            .contains("sigma_f")
    );
    // An existing private file keeps its mode.
    std::fs::write(d.join("private.json"), "old").unwrap();
    std::fs::set_permissions(
        d.join("private.json"),
        std::fs::Permissions::from_mode(0o600),
    )
    .unwrap();
    let o = fit("private.json");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mode = std::fs::metadata(d.join("private.json"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o600);
    // No temporary file is left anywhere.
    let hidden: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}

/// A binary PGM of `width × height` pixels of a fixed pattern.
fn write_pgm(path: &Path, width: u32, height: u32) {
    let mut bytes = format!("P5\n{width} {height}\n255\n").into_bytes();
    bytes.extend((0..width * height).map(|i| (i * 37 % 251) as u8));
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn tags_detect_refuses_what_would_crash_the_c_library() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (w, h) in [(2, 2), (100, 1), (100, 2), (19, 3)] {
        let name = format!("tiny_{w}x{h}.pgm");
        write_pgm(&d.join(&name), w, h);
        let o = gazemap(d, &["tags", "detect", &name]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("at least 4×4"), "{}", stderr(&o));
    }
    write_pgm(&d.join("frame.pgm"), 640, 480);
    let o = gazemap(d, &["tags", "detect", "frame.pgm", "--decimate", "300"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("decimate less"), "{}", stderr(&o));
    let o = gazemap(d, &["tags", "detect", "frame.pgm", "--blur", "1000"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("must be at most 120"), "{}", stderr(&o));
    let o = gazemap(
        d,
        &[
            "tags",
            "detect",
            "frame.pgm",
            "--decimate",
            "2",
            "--blur",
            "0.8",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// Regressions of issue 17, defect 8: wrong exit codes and silent acceptance.
#[test]
fn bad_inputs_that_were_exit_1_or_accepted_are_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A PNG given as the markers file: bad input (exit 2) located at its first non-UTF-8 byte.
    let png = [
        0x89u8, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, 0, 0, 0, 13,
    ];
    std::fs::write(d.join("markers.png"), png).unwrap();
    std::fs::write(d.join("F.csv"), "frames").unwrap();
    let o = gazemap(
        d,
        &[
            "train",
            "--frames",
            "F.csv",
            "--markers",
            "markers.png",
            "--out",
            "m.gzm",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("markers.png:1:1: not UTF-8 text"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("m.gzm").exists());
    // An empty driver id would write a CSV that `formats check` rejects.
    let o = gazemap(
        d,
        &[
            "headpose",
            "--frames",
            "-",
            "--camera",
            "c.json",
            "--headband",
            "h.json",
            "--out",
            "h.csv",
            "--driver",
            "",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--driver is empty"), "{}", stderr(&o));
    assert!(!d.join("h.csv").exists());
    // A Fig. 5 fold that no phase has was silently replaced by another one.
    std::fs::write(
        d.join("small.toml"),
        "[study]\nlooks_per_marker = 1\n[drivers]\ncount = 3\nmale = 2\n",
    )
    .unwrap();
    let o = gazemap(d, &["simulate", "--config", "small.toml", "--out", "sim"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = gazemap(
        d,
        &[
            "evaluate",
            "--frames",
            "sim/frames.csv",
            "--markers",
            "sim/markers.json",
            "--out",
            "eval",
            "--inducing",
            "16",
            "--figure-fold",
            "99",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("has 3 drivers: the fold is 0 to 2"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("eval").join("table1.md").exists());
}

/// Regression, issue 17 defect 7: an interrupted `simulate` left its hidden temporary file and
/// could leave a new frames.csv beside the old study.toml. Interrupted (SIGINT, then SIGTERM)
/// while frames.csv is being written, it exits 130, removes its temporary files and keeps the
/// old set of files as it was.
#[cfg(unix)]
#[test]
fn an_interrupted_simulate_leaves_the_old_outputs_and_no_temporary_file() {
    use std::time::{Duration, Instant};
    for signal in ["-INT", "-TERM"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim");
        std::fs::create_dir(&out).unwrap();
        for name in ["frames.csv", "markers.json", "study.toml"] {
            std::fs::write(out.join(name), format!("old {name}")).unwrap();
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_gazemap"))
            .args(["simulate", "--out", out.to_str().unwrap()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until the new frames.csv is being written, then interrupt.
        let started = Instant::now();
        let writing = || {
            std::fs::read_dir(&out)
                .unwrap()
                .filter_map(|e| e.ok())
                .any(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        };
        while !writing() {
            assert!(
                child.try_wait().unwrap().is_none(),
                "simulate finished before its output could be interrupted"
            );
            assert!(
                started.elapsed() < Duration::from_secs(120),
                "no output started"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(130), "{signal}: {}", stderr(&o));
        assert!(stderr(&o).contains("interrupted"), "{}", stderr(&o));
        let mut names: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["frames.csv", "markers.json", "study.toml"],
            "{signal}"
        );
        for name in names {
            let text = std::fs::read_to_string(out.join(&name)).unwrap();
            assert_eq!(text, format!("old {name}"), "{signal}: {name} changed");
        }
    }
}

/// Regressions of issue 17, defect 9: unclear messages of `gpr fit`.
#[test]
fn gpr_fit_names_a_repeated_column_and_an_empty_table() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("g.csv"), "x1,x2,y\n0,1,2\n1,2,3\n2,0,1\n").unwrap();
    let o = gazemap(
        d,
        &[
            "gpr", "fit", "--data", "g.csv", "--x", "x1,x1", "--y", "y", "--out", "m.json",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("names the column \"x1\" twice (positions 1 and 2)"),
        "{}",
        stderr(&o)
    );
    std::fs::write(d.join("header.csv"), "x1,x2,y\n").unwrap();
    let o = gazemap(
        d,
        &[
            "gpr",
            "fit",
            "--data",
            "header.csv",
            "--x",
            "x1,x2",
            "--y",
            "y",
            "--out",
            "m.json",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no data rows"), "{}", stderr(&o));
    assert!(!d.join("m.json").exists());
}
