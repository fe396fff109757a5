//! Many recordings in one command (`gazemap headpose`, `gazemap predict` with `--out-dir`): the
//! expansion of the inputs (paths and glob patterns), one output per input named after it, the
//! parallel run over the inputs with one progress bar, and the per-input report and exit code
//! (an input that fails is reported and the others go on).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::exit::{BAD_INPUT, FAILURE, UsageError};

/// One input and the output it writes.
#[derive(Debug, Clone)]
pub struct Job {
    /// The input as given (or as a pattern expanded to).
    pub input: PathBuf,
    /// A name unique among the inputs (the output's file stem, and the default driver id).
    pub name: String,
    /// The output file.
    pub output: PathBuf,
}

/// True when `s` holds a glob metacharacter.
fn is_pattern(s: &str) -> bool {
    s.contains(['*', '?', '['])
}

/// The inputs: every path as given, every glob pattern (`*`, `?`, `[…]`, matched by the shell's
/// rules; a path that exists is taken literally even if it holds such a character) expanded in
/// sorted order. A pattern that matches nothing is a usage error; an input named twice is taken
/// once.
pub fn expand_inputs(given: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = Vec::new();
    for p in given {
        let text = p.to_string_lossy();
        if p.exists() || !is_pattern(&text) {
            out.push(p.clone());
            continue;
        }
        let paths = glob::glob(&text)
            .map_err(|e| UsageError(format!("the pattern {text:?}: {e}")))?
            .filter_map(Result::ok)
            .collect::<Vec<_>>();
        if paths.is_empty() {
            return Err(UsageError(format!("the pattern {text:?} matches no file")).into());
        }
        out.extend(paths);
    }
    let mut seen = std::collections::BTreeSet::new();
    out.retain(|p| seen.insert(p.clone()));
    Ok(out)
}

/// A name per input, unique among them: the file stem of the input (a directory's name), and
/// where two inputs share it, as many of their parent directories as make them distinct,
/// joined by `_` (`fleet/d01/frames` and `fleet/d02/frames` become `d01_frames` and
/// `d02_frames`).
pub fn unique_names(inputs: &[PathBuf]) -> anyhow::Result<Vec<String>> {
    let parts: Vec<Vec<String>> = inputs
        .iter()
        .map(|p| {
            let mut c: Vec<String> = p
                .components()
                .filter_map(|c| match c {
                    std::path::Component::Normal(s) => Some(s.to_string_lossy().into_owned()),
                    _ => None,
                })
                .collect();
            if let Some(last) = c.last_mut()
                && let Some(stem) = Path::new(last.as_str()).file_stem()
            {
                *last = stem.to_string_lossy().into_owned();
            }
            c
        })
        .collect();
    let mut depth = vec![1usize; inputs.len()];
    let name = |i: usize, d: usize| -> String {
        let c = &parts[i];
        let from = c.len().saturating_sub(d);
        c[from..].join("_")
    };
    loop {
        let mut by_name: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, &d) in depth.iter().enumerate() {
            by_name.entry(name(i, d)).or_default().push(i);
        }
        let mut grew = false;
        let mut clash = None;
        for (n, idx) in &by_name {
            if idx.len() > 1 {
                for &i in idx {
                    if depth[i] < parts[i].len() {
                        depth[i] += 1;
                        grew = true;
                    }
                }
                clash = Some((n.clone(), idx.clone()));
            }
        }
        match clash {
            None => break,
            Some((n, idx)) if !grew => {
                return Err(UsageError(format!(
                    "the inputs {} would all write the output named {n:?}: give them distinct names",
                    idx.iter()
                        .map(|&i| inputs[i].display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
                .into());
            }
            Some(_) => {}
        }
    }
    Ok((0..inputs.len())
        .map(|i| {
            let n = name(i, depth[i]);
            if n.is_empty() { "input".to_owned() } else { n }
        })
        .collect())
}

/// The jobs of `inputs` writing `<out_dir>/<name>.<extension>`; the directory is created if
/// needed, and no output may be one of the inputs (or another input's file).
pub fn jobs(inputs: &[PathBuf], out_dir: &Path, extension: &str) -> anyhow::Result<Vec<Job>> {
    if inputs.is_empty() {
        return Err(UsageError("no input given".to_owned()).into());
    }
    if out_dir.exists() && !out_dir.is_dir() {
        return Err(UsageError(format!(
            "--out-dir {}: exists and is not a directory",
            out_dir.display()
        ))
        .into());
    }
    gazemap_formats::create_output_dir(out_dir)?;
    let names = unique_names(inputs)?;
    let all: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let mut out = Vec::with_capacity(inputs.len());
    for (input, name) in inputs.iter().zip(names) {
        let output = out_dir.join(format!("{name}.{extension}"));
        gazemap_formats::check_output(&output, &all)?;
        out.push(Job {
            input: input.clone(),
            name,
            output,
        });
    }
    Ok(out)
}

/// The jobs of a batch command: `--frames` given (paths and glob patterns; standard input is
/// refused, it is one stream), each writing `<out_dir>/<name>.<extension>`, and no output over
/// one of the inputs or over a file every job reads (`shared`: a model, a camera file).
pub fn plan(
    frames: &[PathBuf],
    out_dir: &Path,
    extension: &str,
    shared: &[&Path],
) -> anyhow::Result<Vec<Job>> {
    if frames.iter().any(|f| f.as_os_str() == "-") {
        return Err(UsageError(
            "--frames - (standard input) is one stream: give it alone with --out".to_owned(),
        )
        .into());
    }
    let inputs = expand_inputs(frames)?;
    let jobs = jobs(&inputs, out_dir, extension)?;
    for job in &jobs {
        gazemap_formats::check_output(&job.output, shared)?;
    }
    Ok(jobs)
}

/// What one input's run reports: the exit code it asks for (0, or 2 when some of its records
/// were bad but the output was written) and a one-line summary.
#[derive(Debug)]
pub struct Done {
    /// 0, or [`BAD_INPUT`] for an output written with bad records skipped or marked.
    pub code: u8,
    /// The summary line (after `name: `).
    pub summary: String,
}

/// Runs `work` on every job in parallel (inputs across the cores; `work` may use the thread
/// pool inside), with one progress bar over the inputs (the units `work` reports through
/// `tick`). A failing input is reported (`error: INPUT: …` with its causes) and the others go
/// on. The exit code is 0 when every input succeeded, 2 when any failed on bad input (or wrote
/// its output with bad records), else 1 when any failed.
pub fn run_all(
    command: &str,
    jobs: &[Job],
    unit: &str,
    work: impl Fn(&Job, &(dyn Fn(u64) + Sync)) -> anyhow::Result<Done> + Sync,
) -> ExitCode {
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_draw_target(if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} inputs, {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let units = std::sync::atomic::AtomicU64::new(0);
    let tick = |n: u64| {
        let total = units.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
        let rate = total as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_message(format!("{total} {unit}, {rate:.1} {unit}/s"));
    };
    let failed: Mutex<Vec<(String, u8)>> = Mutex::new(Vec::new());
    let worst = std::sync::atomic::AtomicU8::new(0);
    jobs.par_iter().with_max_len(1).for_each(|job| {
        let outcome = work(job, &tick);
        bar.inc(1);
        let code = match outcome {
            Ok(done) => {
                bar.suspend(|| {
                    eprintln!(
                        "{command}: {}: {} → {}",
                        job.input.display(),
                        done.summary,
                        job.output.display()
                    )
                });
                done.code
            }
            Err(e) => {
                let code = exit_code_of(&e);
                bar.suspend(|| eprintln!("error: {}: {e:#}", job.input.display()));
                failed
                    .lock()
                    .expect("no panic holds the lock")
                    .push((job.input.display().to_string(), code));
                code
            }
        };
        worst.fetch_max(code, std::sync::atomic::Ordering::Relaxed);
    });
    bar.finish_and_clear();
    let failed = failed.into_inner().expect("no panic holds the lock");
    let elapsed = started.elapsed().as_secs_f64();
    let total = units.into_inner();
    if failed.is_empty() {
        eprintln!(
            "{command}: {} inputs done in {elapsed:.1} s ({total} {unit}, {:.1} {unit}/s)",
            jobs.len(),
            total as f64 / elapsed.max(1e-9)
        );
    } else {
        let mut names: Vec<String> = failed.iter().map(|f| f.0.clone()).collect();
        names.sort();
        eprintln!(
            "{command}: {} of {} inputs failed ({}); the other outputs were written",
            failed.len(),
            jobs.len(),
            names.join(", ")
        );
    }
    match worst.into_inner() {
        0 => ExitCode::SUCCESS,
        c if c == BAD_INPUT => ExitCode::from(BAD_INPUT),
        _ => ExitCode::from(FAILURE),
    }
}

/// The numeric exit code of an error (see [`crate::exit::code_for`]).
fn exit_code_of(e: &anyhow::Error) -> u8 {
    if crate::exit::code_for(e) == ExitCode::from(BAD_INPUT) {
        BAD_INPUT
    } else {
        FAILURE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_by_the_fewest_parent_directories() {
        let inputs: Vec<PathBuf> = [
            "fleet/d01/frames",
            "fleet/d02/frames",
            "other/x.csv",
            "y4m/a.y4m",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        assert_eq!(
            unique_names(&inputs).unwrap(),
            ["d01_frames", "d02_frames", "x", "a"]
        );
        // the same name at every depth cannot be told apart
        let same: Vec<PathBuf> = ["a/x.csv", "a/x.y4m"].iter().map(PathBuf::from).collect();
        let e = unique_names(&same).unwrap_err().to_string();
        assert!(e.contains("distinct names"), "{e}");
    }

    #[test]
    fn patterns_expand_sorted_and_a_pattern_matching_nothing_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["b.csv", "a.csv", "c.txt"] {
            std::fs::write(dir.path().join(f), "").unwrap();
        }
        let pattern = dir.path().join("*.csv");
        let got = expand_inputs(&[pattern.clone(), dir.path().join("a.csv")]).unwrap();
        assert_eq!(got, [dir.path().join("a.csv"), dir.path().join("b.csv")]);
        let none = dir.path().join("*.json");
        let e = expand_inputs(&[none]).unwrap_err().to_string();
        assert!(e.contains("matches no file"), "{e}");
    }
}
