//! Helpers shared by the binary's end-to-end tests: running `gazemap`, reading its standard
//! error, and a small simulated study (with a small model trained on it) in a temporary
//! directory. Each test crate uses the part it needs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the binary with `args`.
pub fn gazemap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// The standard error of a run.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path as an argument.
pub fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `gazemap simulate --config small.toml [extra…] --out DIR` into a new temporary directory,
/// `config` being the study file's text; the run must succeed.
pub fn simulate_small(config: &str, extra: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("small.toml");
    std::fs::write(&file, config).unwrap();
    let mut args = vec!["simulate", "--config", path(&file)];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", path(dir.path())]);
    let o = gazemap(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    dir
}

/// `gazemap train` of a small sparse model (16 inducing points, `search_frames` frames in the
/// search) on `dir`'s frames.csv and markers.json, into `dir/gaze.model`.
pub fn train_small(dir: &Path, search_frames: usize) -> PathBuf {
    let model = dir.join("gaze.model");
    let search = search_frames.to_string();
    let o = gazemap(&[
        "train",
        "--frames",
        path(&dir.join("frames.csv")),
        "--markers",
        path(&dir.join("markers.json")),
        "--inducing",
        "16",
        "--search-frames",
        &search,
        "--out",
        path(&model),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    model
}

/// Runs the binary with `args` in the directory `dir`.
pub fn gazemap_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the binary runs")
}

/// Runs the binary with `args` in the repository's root (where `examples/` is).
pub fn gazemap_at_root(args: &[&str]) -> Output {
    gazemap_in(Path::new(env!("CARGO_MANIFEST_DIR")), args)
}
