//! The attention table of one simulated drive (4-driver study, 300 s drive) for the emission
//! variants (divisor prior, tempering), and the timing of the zone masses, the analysis and the
//! timeline: how the defaults of docs/attention.md were chosen.
//!
//! `cargo run --release -p gazemap-attention --example emission_variants`

use gazemap_attention::drives::{drive_truth, predict_whole};
use gazemap_attention::evaluate::{Tally, table_markdown};
use gazemap_attention::{
    AttentionParams, EmissionPrior, HmmParams, MassWorkspace, RecordingInput, ZoneHmm, ZoneSet,
    analyse,
};
use gazemap_formats::{FrameRecord, Phase};
use gazemap_study::simulator::drive::simulate_drive;
use gazemap_study::{Config, GazeModelParams, Preset, simulate};

fn main() {
    let config = Config::from_toml_str(
        "[study]\nlooks_per_marker = 2\n[drivers]\ncount = 4\nmale = 2\n[drive]\nduration_s = 300.0\n",
        "experiment",
    )
    .unwrap();
    let study = simulate(&config).unwrap();
    let zones = ZoneSet::from_markers(study.markers()).unwrap();
    let drive = simulate_drive(&config, 0).unwrap();
    let records: Vec<&FrameRecord> = study
        .frames()
        .filter(|r| r.driver != drive.driver)
        .step_by(3)
        .collect();
    let model = GazeModelParams::new(Preset::Full)
        .inducing(16)
        .search_frames(600)
        .check()
        .unwrap()
        .fit(records.iter().copied(), study.markers(), &mut |_, _, _| {})
        .unwrap();
    let predicted = predict_whole(&model, &drive.frames).unwrap();
    let mut work = MassWorkspace::default();
    let t = std::time::Instant::now();
    let input = RecordingInput {
        driver: drive.driver.clone(),
        phase: Phase::Driving,
        times: predicted.iter().map(|f| f.time_s).collect(),
        masses: predicted
            .iter()
            .map(|f| zones.masses_of_frame(f, &mut work))
            .collect(),
    };
    println!(
        "masses: {:.2} s for {} frames",
        t.elapsed().as_secs_f64(),
        input.times.len()
    );
    let truth = drive_truth(&zones, &drive);
    {
        let params = AttentionParams {
            samples: 20,
            ..AttentionParams::default()
        };
        let hmm = ZoneHmm::new(&zones, &params.hmm);
        let t = std::time::Instant::now();
        let a = analyse(&zones, &hmm, &params, &input).unwrap();
        println!("analyse with 20 paths: {:.2} s", t.elapsed().as_secs_f64());
        let t = std::time::Instant::now();
        let png = gazemap_attention::timeline::timeline_png(&zones, &a, Some(&truth.labels), None)
            .unwrap();
        println!("timeline: {:.2} s", t.elapsed().as_secs_f64());
        std::fs::write(
            std::env::temp_dir().join("emission_variants_timeline.png"),
            png,
        )
        .unwrap();
    }
    for prior in [EmissionPrior::Training, EmissionPrior::Uniform] {
        for correlation_s in [0.0, 0.2, 0.5, 1.0] {
            let params = AttentionParams {
                hmm: HmmParams {
                    prior,
                    correlation_s,
                    ..HmmParams::default()
                },
                samples: 0,
                ..AttentionParams::default()
            };
            let hmm = ZoneHmm::new(&zones, &params.hmm);
            let a = analyse(&zones, &hmm, &params, &input).unwrap();
            let mut t = Tally::new(&zones);
            t.add(&zones, &params, &a, &truth);
            println!("prior {prior:?}, correlation {correlation_s} s");
            println!("{}", table_markdown(&t.finish(&zones)));
        }
    }
}
