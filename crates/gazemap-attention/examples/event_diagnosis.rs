//! Why distraction events are (not) detected on simulated drives: for each true event of the
//! drives of held-out drivers (the demo's setting), the true glances inside it (zone, duration,
//! owl/lizard, eyes only) and what the smoother decoded over the same frames (share of frames
//! decoded as the forward road, mean posterior of the road), and the detected events.
//!
//! `cargo run --release -p gazemap-attention --example event_diagnosis [DRIVERS] [SECONDS] [NORMALIZATION]`
//! (NORMALIZATION: a pose normalization's name, e.g. `road_anchored`; default `eq1`).

use gazemap_attention::drives::evaluate_drives;
use gazemap_attention::{AttentionParams, ZoneSet, decode_labels};
use gazemap_study::{Config, GazeModelParams, Preset, simulate};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let drivers: u32 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let seconds: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(300.0);
    let normalization = args
        .get(3)
        .map(|name| {
            *gazemap_study::PoseNormalization::ALL
                .iter()
                .find(|m| m.as_str() == name)
                .expect("a pose normalization's name")
        })
        .unwrap_or_default();
    let mut config = Config::default();
    config.drive.duration_s = seconds;
    let study = simulate(&config).expect("the default study simulates");
    let records: Vec<_> = study.frames().cloned().collect();
    let zones = ZoneSet::from_markers(study.markers()).expect("zones from the markers");
    let model = GazeModelParams::new(Preset::Full)
        .inducing(32)
        .search_frames(1000)
        .pose_normalization(normalization)
        .check()
        .expect("valid model parameters");
    let params = AttentionParams {
        samples: 0,
        ..AttentionParams::default()
    };
    let ids: Vec<u32> = (0..drivers).collect();
    let (folds, scores) = evaluate_drives(
        &config,
        &records,
        study.markers(),
        &zones,
        &ids,
        &model,
        3,
        &params,
    )
    .expect("the drives evaluate");
    let name = |z: usize| zones.zones()[z].name.clone();
    for f in &folds {
        let a = &f.attention;
        let s = a.primary();
        let (_, true_events, _) =
            decode_labels(&zones, &params, &a.times, &a.ends, &f.truth.labels);
        println!(
            "== {}: {} true events, {} detected (smoother)",
            f.drive.driver,
            true_events.len(),
            s.events.len()
        );
        let road = zones.road();
        for e in &true_events {
            let idx: Vec<usize> = (0..a.times.len())
                .filter(|&i| a.times[i] >= e.start_s - 1e-9 && a.times[i] <= e.end_s + 1e-9)
                .collect();
            let n = idx.len().max(1) as f64;
            let road_frames = idx
                .iter()
                .filter(|&&i| s.labels[i] as usize == road)
                .count();
            let k = zones.len();
            let road_post: f64 = idx.iter().map(|&i| s.posterior[i * k + road]).sum::<f64>() / n;
            let frame_road: f64 = idx
                .iter()
                .filter(|&&i| a.frame.labels[i] as usize == road)
                .count() as f64
                / n;
            println!(
                "  true {} {:.1}–{:.1} s (onset {:.1}): decoded road {:.0}% of frames (per-frame argmax {:.0}%), mean road posterior {:.2}",
                e.kind.as_str(),
                e.start_s,
                e.end_s,
                e.onset_s,
                100.0 * road_frames as f64 / n,
                100.0 * frame_road,
                road_post
            );
            for (g, t) in f.drive.glances.iter().zip(&f.truth.glances) {
                if g.marker.is_some() && g.end_s > e.start_s && g.start_s < e.end_s {
                    let gi: Vec<usize> = (0..a.times.len())
                        .filter(|&i| a.times[i] >= g.start_s && a.times[i] < g.end_s)
                        .collect();
                    let mut hist = vec![0usize; k];
                    for &i in &gi {
                        hist[s.labels[i] as usize] += 1;
                    }
                    let top: Vec<String> = (0..k)
                        .filter(|&z| hist[z] > 0)
                        .map(|z| format!("{} {}", name(z), hist[z]))
                        .collect();
                    // The head's turn during the glance, from the drive's median (road) pose.
                    let angles = |i: usize| {
                        f.drive.frames[i]
                            .pose
                            .as_ref()
                            .map(|p| p.angles.to_degrees())
                    };
                    let median = |c: usize| {
                        let mut v: Vec<f64> = (0..f.drive.frames.len())
                            .filter_map(|i| angles(i).map(|a| a[c]))
                            .collect();
                        v.sort_by(f64::total_cmp);
                        v[v.len() / 2]
                    };
                    let (p0, y0) = (median(0), median(1));
                    let turn: Vec<(f64, f64)> = gi
                        .iter()
                        .filter_map(|&i| angles(i).map(|a| (a[0] - p0, a[1] - y0)))
                        .collect();
                    let peak = turn
                        .iter()
                        .copied()
                        .max_by(|a, b| a.0.hypot(a.1).total_cmp(&b.0.hypot(b.1)))
                        .unwrap_or((0.0, 0.0));
                    print!(
                        "    head turn at peak: pitch {:+.1}°, yaw {:+.1}°;",
                        peak.0, peak.1
                    );
                    println!(
                        "    glance {:>8} (marker {:?}) {:.1}–{:.1} s ({:.1} s) {} {}{}: decoded [{}]",
                        name(t.glance.zone),
                        g.marker,
                        g.start_s,
                        g.end_s,
                        g.end_s - g.start_s,
                        if g.head_led { "owl" } else { "lizard" },
                        if g.eyes_only { "eyes-only " } else { "" },
                        if g.task { "task" } else { "" },
                        top.join(", ")
                    );
                }
            }
        }
        for e in &s.events {
            // The true zones over the detected event's frames.
            let k = zones.len();
            let mut hist = vec![0usize; k];
            let mut decoded = vec![0usize; k];
            for i in (0..a.times.len())
                .filter(|&i| a.times[i] >= e.start_s - 1e-9 && a.times[i] <= e.end_s + 1e-9)
            {
                hist[f.truth.labels[i] as usize] += 1;
                decoded[s.labels[i] as usize] += 1;
            }
            let show = |h: &[usize]| {
                (0..k)
                    .filter(|&z| h[z] > 0)
                    .map(|z| format!("{} {}", name(z), h[z]))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            println!(
                "  detected {} {:.1}–{:.1} s p={:.2}: truth [{}], decoded [{}]",
                e.kind.as_str(),
                e.start_s,
                e.end_s,
                e.probability,
                show(&hist),
                show(&decoded)
            );
        }
    }
    println!("{}", gazemap_attention::evaluate::table_markdown(&scores));
}
