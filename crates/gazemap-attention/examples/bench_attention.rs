//! Benchmark of the attention layer (BENCHMARKS.md): on the default simulated study (16
//! drivers, both phases, ~383k frames), the offline analysis (zone masses, smoothing, glances,
//! events; no path sampling) in frames per second on all cores, and the cost per frame of the
//! streaming mode (zone masses, causal filter, AttenD buffer), one frame at a time: as
//! `gazemap attend --mode stream` ([`StreamAttention`]) and as `gazemap predict --markers`
//! ([`RunningAttention`], with the record's "attention" object serialized; and that less the
//! same frames' masses alone, alternating, least of 3 runs). Wall and CPU time
//! (the process's user + system time from /proc/self/stat, Linux; other sessions may share
//! the cores) are printed; the zone masses also by the contours' counters (frames, fallbacks
//! to the columns by reason, boundary points), against the columns alone (alternating, least of
//! 3 runs), on consecutive frames (least of 3 runs), against the converged columns (the largest
//! error, on every 329th frame) and by the reference grid, on fewer frames. `MASSES_ONLY=1`
//! stops after the zone masses; `REPEAT=1` only times the masses, each frame 20 times over
//! (for a profile of them alone). `ZONES=FILE` takes the zones of a zones file (with polygons,
//! checked against the midpoint lattice, `ZoneSet::masses_lattice_of`, instead).
//!
//! `cargo run --release -p gazemap-attention --example bench_attention [DRIVERS]`

use std::collections::BTreeMap;
use std::time::Instant;

use gazemap_attention::drives::predict_whole;
use gazemap_attention::{
    AttentionParams, MassWorkspace, Prediction, RecordingInput, RunningAttention, StreamAttention,
    ZoneHmm, ZoneSet, analyse,
};
use gazemap_formats::{FrameRecord, Phase};
use gazemap_study::stream::{Outcome, PredictedFrame};
use gazemap_study::{Config, GazeModelParams, Preset, simulate};
use nalgebra::Point3;
use rayon::prelude::*;

/// The process's CPU time (user + system, all threads), s; NaN where /proc is missing.
fn cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the command name (which is in parentheses): utime and stime are the 12th
    // and 13th, in clock ticks (100 per second on Linux).
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|v| v.parse().ok())
        .collect();
    if f.len() == 2 {
        (f[0] + f[1]) / 100.0
    } else {
        f64::NAN
    }
}

/// Wall and CPU time of `f`, s.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (wall, cpu) = (Instant::now(), cpu_s());
    let v = f();
    (v, wall.elapsed().as_secs_f64(), cpu_s() - cpu)
}

fn main() {
    let config = Config::default();
    let study = simulate(&config).unwrap();
    let records: Vec<FrameRecord> = study.frames().cloned().collect();
    // `ZONES=FILE`: a zones file (e.g. `examples/zones.json`, with a polygon) instead of the
    // default zones of the markers' groups.
    // The converged columns do not solve polygons: with polygons the masses are checked
    // against the midpoint lattice of 900² points instead.
    let (zones, polygons) = match std::env::var("ZONES") {
        Ok(path) => {
            let text = std::fs::read_to_string(&path).unwrap();
            let file =
                gazemap_formats::ZonesFile::parse(std::path::Path::new(&path), &text).unwrap();
            let polygons = file.zones.iter().any(|z| !z.polygon.is_empty());
            (
                ZoneSet::from_file(&file, Some(study.markers())).unwrap(),
                polygons,
            )
        }
        Err(_) => (ZoneSet::from_markers(study.markers()).unwrap(), false),
    };
    let train: Vec<&FrameRecord> = records.iter().step_by(5).collect();
    let model = GazeModelParams::new(Preset::Full)
        .inducing(64)
        .check()
        .unwrap()
        .fit(train.iter().copied(), study.markers(), &mut |_, _, _| {})
        .unwrap();
    // `bench_attention N`: only the first N drivers' frames are predicted and analysed (a
    // quicker run; the recorded numbers use all 16).
    let drivers: Option<usize> = std::env::args().nth(1).and_then(|s| s.parse().ok());
    let ids: Vec<String> = (1..=drivers.unwrap_or(usize::MAX).min(99))
        .map(|i| format!("d{i:02}"))
        .collect();
    let records: Vec<FrameRecord> = match drivers {
        Some(_) => records
            .into_iter()
            .filter(|r| ids.contains(&r.driver))
            .collect(),
        None => records,
    };
    let predicted = predict_whole(&model, &records).unwrap();
    let n = predicted.len();
    println!(
        "{n} frames predicted, {} threads",
        rayon::current_num_threads()
    );

    // `REPEAT=1`: the masses alone, each frame of every 5th 20 times over (for a profile).
    if std::env::var_os("REPEAT").is_some() {
        let sample: Vec<&PredictedFrame> = predicted.iter().step_by(5).collect();
        let mut w = MassWorkspace::default();
        let mut total = 0.0;
        for f in &sample {
            zones.masses_of_frame(f, &mut w);
            let t = Instant::now();
            for _ in 0..20 {
                std::hint::black_box(zones.masses_of_frame(f, &mut w));
            }
            total += t.elapsed().as_secs_f64();
        }
        println!(
            "zone masses, each frame 20 times over: {:.2} µs per frame wall, one thread",
            total * 1e6 / (20 * sample.len()) as f64
        );
        return;
    }
    // Offline: zone masses (parallel), then every recording analysed (parallel).
    let params = AttentionParams {
        samples: 0,
        ..AttentionParams::default()
    };
    let hmm = ZoneHmm::new(&zones, &params.hmm);
    let started = Instant::now();
    let cpu_started = cpu_s();
    let mut groups: BTreeMap<(String, Phase), Vec<&PredictedFrame>> = BTreeMap::new();
    for f in &predicted {
        groups
            .entry((f.driver.clone(), f.phase))
            .or_default()
            .push(f);
    }
    let inputs: Vec<RecordingInput> = groups
        .into_iter()
        .map(|((driver, phase), frames)| RecordingInput {
            driver,
            phase,
            times: frames.iter().map(|f| f.time_s).collect(),
            masses: zones.masses_of_frames(&frames),
        })
        .collect();
    let masses_s = started.elapsed().as_secs_f64();
    let analysed: Vec<_> = inputs
        .par_iter()
        .map(|i| analyse(&zones, &hmm, &params, i).unwrap())
        .collect();
    let total_s = started.elapsed().as_secs_f64();
    let total_cpu = cpu_s() - cpu_started;
    let glances: usize = analysed.iter().map(|a| a.primary().glances.len()).sum();
    println!(
        "offline: {:.0} frames/s ({:.2} s: zone masses {:.2} s, HMM + glances + events {:.2} s; {glances} glances); CPU {:.1} µs per frame",
        n as f64 / total_s,
        total_s,
        masses_s,
        total_s - masses_s,
        total_cpu * 1e6 / n as f64
    );

    // The zone masses alone, one thread, on every 5th predicted frame; the reference grid on
    // every 250th.
    let sample: Vec<&PredictedFrame> = predicted.iter().step_by(5).collect();
    let mut work = MassWorkspace::default();
    let ((), wall, cpu) = timed(|| {
        for f in &sample {
            std::hint::black_box(zones.masses_of_frame(f, &mut work));
        }
    });
    let (columns, updates, breaks) = work.counters();
    let (walks, replays, repairs) = work.chain_counters();
    println!(
        "zone masses: {:.2} µs per frame wall, {:.2} µs CPU, one thread ({} frames; {:.1} columns per frame, kinks found again at {updates} frames, {:.1} breaks per frame; chains {:.1} wrapped, {:.1} replayed, {:.1} replayed in part per frame)",
        wall * 1e6 / sample.len() as f64,
        cpu * 1e6 / sample.len() as f64,
        sample.len(),
        columns as f64 / sample.len() as f64,
        breaks as f64 / sample.len() as f64,
        walks as f64 / sample.len() as f64,
        replays as f64 / sample.len() as f64,
        repairs as f64 / sample.len() as f64
    );
    let (contours, fallbacks, evaluations) = work.contour_counters();
    println!(
        "zone masses by contours: {contours} frames, {fallbacks:?} handed to the columns (unsupported, wide, seam, topology), {:.1} boundary points per contour frame",
        evaluations as f64 / contours.max(1) as f64
    );
    // The contours (with their fallback) against the columns alone, on the same frames,
    // alternating, the least of 3 runs each (other sessions share the cores).
    let mut best = [f64::INFINITY; 2];
    for _ in 0..3 {
        for (k, mut w) in [MassWorkspace::default(), MassWorkspace::columns_only()]
            .into_iter()
            .enumerate()
        {
            let ((), _, cpu) = timed(|| {
                for f in &sample {
                    std::hint::black_box(zones.masses_of_frame(f, &mut w));
                }
            });
            best[k] = best[k].min(cpu);
        }
    }
    println!(
        "zone masses, least of 3 alternating runs: {:.2} µs CPU per frame (contours where they apply), {:.2} µs (columns only), one thread",
        best[0] * 1e6 / sample.len() as f64,
        best[1] * 1e6 / sample.len() as f64,
    );
    // Consecutive frames, as a recording streams them; the least of 3 repetitions (other
    // sessions share the cores).
    let mut consecutive = MassWorkspace::default();
    let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        let ((), w, c) = timed(|| {
            for f in &predicted[..sample.len()] {
                std::hint::black_box(zones.masses_of_frame(f, &mut consecutive));
            }
        });
        wall = wall.min(w);
        cpu = cpu.min(c);
    }
    let (columns, updates, _) = consecutive.counters();
    println!(
        "zone masses, consecutive frames: {:.2} µs per frame wall, {:.2} µs CPU ({:.1} columns per frame, kinks found again at {updates} of {} frames)",
        wall * 1e6 / sample.len() as f64,
        cpu * 1e6 / sample.len() as f64,
        columns as f64 / (3 * sample.len()) as f64,
        3 * sample.len()
    );
    // Against the converged column masses (adaptive Simpson at 1e-9, no shortcut) on every
    // 329th frame (1 166 of the study's).
    let (mut fast, mut slow) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
    // A frame's largest error against the converged masses and whether the contours gave its
    // masses, if `only` accepts it (given whether it had a cell around a model pole).
    let mut error_of = |f: &PredictedFrame,
                        work: &mut MassWorkspace,
                        only: &dyn Fn(bool) -> bool|
     -> Option<(f64, bool)> {
        let Outcome::Predicted(p) = &f.outcome else {
            return None;
        };
        let head = Point3::from(p.pose.position_m);
        let g = gazemap_attention::AngleGaussian::of_prediction(p);
        let (poles, frames) = (work.contour_pole_frames(), work.contour_counters().0);
        zones.masses_of(&g, &p.target_frame, &head, work, &mut fast);
        if !only(work.contour_pole_frames() > poles) {
            return None;
        }
        let by_contours = work.contour_counters().0 > frames;
        if polygons {
            zones.masses_lattice_of(&g, &p.target_frame, &head, 900, &mut slow);
        } else {
            zones.masses_converged_of(&g, &p.target_frame, &head, work, &mut slow);
        }
        let e = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        Some((e, by_contours))
    };
    let reference = if polygons {
        "the midpoint lattice (900²)"
    } else {
        "the converged masses"
    };
    let (mut largest, mut sum, mut count, mut over) = (0.0f64, 0.0, 0usize, 0usize);
    for f in predicted.iter().step_by(329) {
        if let Some((e, _)) = error_of(f, &mut work, &|_| true) {
            largest = largest.max(e);
            sum += e;
            count += 1;
            over += usize::from(e > 1e-3);
        }
    }
    println!(
        "against {reference} ({count} frames): largest error {largest:.2e}, mean {:.1e}, {over} frames above 1e-3",
        sum / count.max(1) as f64
    );
    // The same on the frames (of every 7th) with a cell around a model pole.
    let (mut largest, mut count, mut contours) = (0.0f64, 0usize, 0usize);
    for f in predicted.iter().step_by(7) {
        if let Some((e, by_contours)) = error_of(f, &mut work, &|pole| pole) {
            largest = largest.max(e);
            count += 1;
            contours += usize::from(by_contours);
        }
    }
    println!(
        "with a cell around a model pole ({count} of every 7th frame, {contours} by the contours): largest error {largest:.2e} against {reference}"
    );
    if std::env::var_os("MASSES_ONLY").is_some() {
        return;
    }
    let sample: Vec<&PredictedFrame> = predicted.iter().step_by(250).collect();
    let mut largest = 0.0f64;
    let (mut fast, mut slow) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
    let mut reference_s = 0.0;
    for f in &sample {
        if let Outcome::Predicted(p) = &f.outcome {
            let head = Point3::from(p.pose.position_m);
            zones.masses(
                &p.distribution,
                &p.target_frame,
                &head,
                &mut work,
                &mut fast,
            );
            let t = Instant::now();
            zones.masses_reference(
                &p.distribution,
                &p.target_frame,
                &head,
                &mut work,
                &mut slow,
            );
            reference_s += t.elapsed().as_secs_f64();
            for (a, b) in fast.iter().zip(&slow) {
                largest = largest.max((a - b).abs());
            }
        }
    }
    println!(
        "reference grid: {:.1} µs per frame ({} frames); largest difference to the masses {largest:.2e}",
        reference_s * 1e6 / sample.len() as f64,
        sample.len()
    );

    // Streaming: one frame at a time, one thread.
    let mut work = MassWorkspace::default();
    let mut streams: BTreeMap<(String, Phase), StreamAttention<'_>> = BTreeMap::new();
    let take = 60_000.min(n);
    let started = Instant::now();
    for f in &predicted[..take] {
        let m = zones.masses_of_frame(f, &mut work);
        let s = streams
            .entry((f.driver.clone(), f.phase))
            .or_insert_with(|| {
                StreamAttention::new(&zones, &hmm, params, &f.driver, f.phase).unwrap()
            });
        std::hint::black_box(s.push(f.frame, f.time_s, m.as_deref(), &hmm).unwrap());
    }
    let per_frame_us = started.elapsed().as_secs_f64() * 1e6 / take as f64;
    println!(
        "attend stream: {per_frame_us:.1} µs per frame added to the prediction ({take} frames, one thread)"
    );

    // `gazemap predict --markers`: zone masses, filter, buffer and the "attention" object.
    let predict_markers = || {
        let mut running = RunningAttention::new(&zones, &hmm, params.events).unwrap();
        let mut line = Vec::new();
        let ((), wall, cpu) = timed(|| {
            for f in &predicted[..take] {
                let prediction = match &f.outcome {
                    Outcome::Predicted(p) => Some(Prediction {
                        gaussian: gazemap_attention::AngleGaussian::of_prediction(p),
                        frame: &p.target_frame,
                        head_camera: Point3::from(p.pose.position_m),
                    }),
                    _ => None,
                };
                let r = running
                    .push(&f.driver, f.phase, f.frame, f.time_s, prediction)
                    .unwrap();
                line.clear();
                r.write_json(&mut line);
                std::hint::black_box(&line);
            }
        });
        (wall, cpu)
    };
    let (wall, cpu) = predict_markers();
    println!(
        "predict --markers: {:.1} µs per frame wall, {:.1} µs CPU, added to the prediction ({take} frames, one thread)",
        wall * 1e6 / take as f64,
        cpu * 1e6 / take as f64
    );
    // What the zone masses leave of it (filter, buffer, the object's text): the same loop
    // against the same frames' masses alone, alternating, the least of 3 CPU times each.
    let mut best = [f64::INFINITY; 2];
    for _ in 0..3 {
        best[0] = best[0].min(predict_markers().1);
        let (mut work, mut m) = (MassWorkspace::default(), vec![0.0; zones.len()]);
        let ((), _, cpu) = timed(|| {
            for f in &predicted[..take] {
                if let Outcome::Predicted(p) = &f.outcome {
                    let g = gazemap_attention::AngleGaussian::of_prediction(p);
                    let head = Point3::from(p.pose.position_m);
                    zones.masses_of(&g, &p.target_frame, &head, &mut work, &mut m);
                    std::hint::black_box(&m);
                }
            }
        });
        best[1] = best[1].min(cpu);
    }
    println!(
        "predict --markers outside the masses: {:.1} µs CPU per frame ({:.1} with them, {:.1} the masses alone; least of 3 alternating runs)",
        (best[0] - best[1]) * 1e6 / take as f64,
        best[0] * 1e6 / take as f64,
        best[1] * 1e6 / take as f64
    );
}
