//! The transfer evaluation of issue 16 (`docs/model.md`, "Normalization on a real drive"):
//! the default study is simulated, a gaze model is trained on the protocol (driving phase) of
//! the drivers not held out, under each normalization, and the held-out drivers' 10-minute
//! naturalistic drives (the simulator's drive mode) are predicted (whole input and running)
//! and scored against the drives' truth. Prints a Markdown table and writes JSON beside it.
//!
//! ```text
//! cargo run --release -p gazemap-study --example transfer -- [--held-out 4] [--train-step 1] [--json out.json] [--only NAME,…]
//! ```
//!
//! `--only` keeps the variants whose label (as printed in the first column, e.g.
//! `road_anchored, running`) contains one of the comma-separated names. The time each variant's
//! prediction and scoring took is printed to stderr with its cost per frame, so the running
//! rows against the whole-input rows give the per-frame cost of the streaming state update.

use gazemap_study::transfer::{
    CalibrationSource, TransferVariant, evaluate_transfer, simulate_drives, train_on_protocol,
};
use gazemap_study::{Config, GazeModelParams, PoseNormalization, Preset, simulate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let held: u32 = value("--held-out").map_or(Ok(4), |v| v.parse())?;
    let train_step: usize = value("--train-step").map_or(Ok(1), |v| v.parse())?;
    let json_path = value("--json");
    let only: Option<Vec<String>> =
        value("--only").map(|v| v.split(',').map(|s| s.trim().to_owned()).collect());
    let config = Config::from_toml_str("", "default")?;
    let study = simulate(&config)?;
    let records: Vec<_> = study.frames().cloned().collect();
    let n = config.drivers.count;
    let indices: Vec<u32> = (n - held..n).collect();
    let drives = simulate_drives(&config, &indices)?;
    let held_out: Vec<String> = drives.iter().map(|d| d.driver.clone()).collect();
    eprintln!(
        "study: {} drivers, {} frames; held out {:?}: {} drive frames",
        n,
        records.len(),
        held_out,
        drives.iter().map(|d| d.frames.len()).sum::<usize>()
    );
    let mut variants = Vec::new();
    for running in [false, true] {
        for (method, calibration) in [
            (PoseNormalization::Eq1, None),
            (
                PoseNormalization::Calibration,
                Some(CalibrationSource::Protocol),
            ),
            (
                PoseNormalization::Calibration,
                Some(CalibrationSource::DriveStart { seconds: 120.0 }),
            ),
            (PoseNormalization::RoadAnchored, None),
            (PoseNormalization::Offset, None),
        ] {
            variants.push(TransferVariant {
                method,
                calibration,
                running,
            });
        }
    }
    let mut results = Vec::new();
    let mut models = std::collections::BTreeMap::new();
    println!(
        "| normalization | road bias θ, φ (°) | road spread θ, φ (°) | glance coverage 50/75/95% | off-road precision | recall | calibrating frames |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for v in variants {
        if let Some(only) = &only
            && !only.iter().any(|o| v.label().contains(o.as_str()))
        {
            continue;
        }
        // Eq. 1 and the calibration segment train the same model.
        let train_method = if v.method == PoseNormalization::Calibration {
            PoseNormalization::Eq1
        } else {
            v.method
        };
        if let std::collections::btree_map::Entry::Vacant(slot) = models.entry(train_method) {
            let t = std::time::Instant::now();
            let params = GazeModelParams::new(Preset::Full)
                .pose_normalization(train_method)
                .check()?;
            let m = train_on_protocol(&records, study.markers(), &held_out, &params, train_step)?;
            eprintln!("trained {} in {:.1?}", train_method.as_str(), t.elapsed());
            slot.insert(m);
        }
        let model = &models[&train_method];
        let t = std::time::Instant::now();
        let r = evaluate_transfer(
            model,
            &records,
            study.markers(),
            &drives,
            v,
            gazemap_study::pose_norm::DEFAULT_WARMUP_S,
        )?;
        let p = &r.pooled;
        let took = t.elapsed();
        eprintln!(
            "{}: predicted and scored in {:.2?} ({:.1} µs per predicted frame)",
            v.label(),
            took,
            1e6 * took.as_secs_f64() / p.predicted_frames.max(1) as f64
        );
        let (b, s, c) = (p.road.bias(), p.road.spread(), p.coverage());
        println!(
            "| {} | {:+.1}, {:+.1} | {:.1}, {:.1} | {:.1} / {:.1} / {:.1} | {:.2} | {:.2} | {} of {} |",
            v.label(),
            b[0],
            b[1],
            s[0],
            s[1],
            100.0 * c[0],
            100.0 * c[1],
            100.0 * c[2],
            p.detection.precision(),
            p.detection.recall(),
            p.calibrating_frames,
            p.predicted_frames,
        );
        results.push(r);
    }
    if let Some(path) = json_path {
        std::fs::write(&path, serde_json::to_string_pretty(&results)?)?;
        eprintln!("wrote {path}");
    }
    Ok(())
}
