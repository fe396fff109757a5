//! Throughput benchmark of issue 15 on rendered 1280×720 headband frames (the example headband
//! and driver camera, the renderer's noise): frames/s, recall (headband tags found) and pose
//! error of
//!
//! - random head poses (no frame-to-frame continuity, so no tracking): the whole frame at full
//!   resolution (the former search), and the coarse search (quad decimation 2 with edge
//!   refinement, then full resolution in the region around what it found), on one worker and
//!   with frames in parallel on every core ([`process_in_segments`]);
//! - a continuous head-turn sequence with region-of-interest tracking, on one worker and on
//!   every core.
//!
//! Each configuration runs on the same frames in one process, so machine load weighs on all.
//!
//! `cargo run --release -p gazemap-vision --example bench_throughput -- [FRAMES]` (default 120
//! per sequence).

use std::time::Instant;

use gazemap_formats::{CameraFile, Headband};
use gazemap_geometry::{EulerAngles, HeadPose};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FrameInput, FrameResult, FusionParams, GrayImage,
    HeadPosePipeline, HeadbandModel, HeadbandRenderer, QueuedFrame, RenderParams, TagPoseParams,
    TrackingParams, process_in_segments,
};
use nalgebra::Vector3;

/// A seeded uniform number in [0, 1) (SplitMix64), to keep the example free of dependencies.
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) as f64 / (u64::MAX as f64 + 1.0)
}

struct Run {
    name: String,
    workers: usize,
    seconds: f64,
    results: Vec<FrameResult>,
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("FRAMES"))
        .unwrap_or(120);
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let camera = CameraFile::read(&root.join("driver_camera.json"))
        .unwrap()
        .camera;
    let model = HeadbandModel::from_headband(&Headband::read(&root.join("headband.json")).unwrap())
        .unwrap();
    let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default()).unwrap();

    // Random poses at the study's distances: yaw ±80°, pitch ±25°, roll ±15°, 0.55–0.85 m.
    let mut state = 15u64;
    let random: Vec<HeadPose> = (0..frames)
        .map(|_| {
            let mut u = || 2.0 * uniform(&mut state) - 1.0;
            HeadPose::new(
                Vector3::new(0.04 * u(), 0.03 * u(), 0.7 + 0.15 * u()),
                EulerAngles::from_degrees(25.0 * u(), 80.0 * u(), 15.0 * u()),
            )
        })
        .collect();
    // The continuous sequence of bench_headpose (a driver looking around).
    let continuous: Vec<HeadPose> = (0..frames)
        .map(|k| {
            let s = k as f64 / frames as f64 * std::f64::consts::TAU;
            HeadPose::new(
                Vector3::new(
                    0.04 * s.sin(),
                    0.03 * (2.0 * s).cos(),
                    0.7 + 0.15 * (0.5 * s).sin(),
                ),
                EulerAngles::from_degrees(
                    25.0 * (3.0 * s).sin(),
                    80.0 * (2.0 * s).sin(),
                    15.0 * s.cos(),
                ),
            )
        })
        .collect();
    let started = Instant::now();
    let render = |truths: &[HeadPose], seed: u64| -> Vec<GrayImage> {
        truths
            .iter()
            .enumerate()
            .map(|(k, t)| {
                renderer
                    .render(&t.camera_from_head(), seed + k as u64)
                    .image
            })
            .collect()
    };
    let random_images = render(&random, 31_000);
    let continuous_images = render(&continuous, 9000);
    println!(
        "rendered 2 × {frames} frames of 1280×720 in {:.1} s; {cores} cores",
        started.elapsed().as_secs_f64()
    );

    let make = |tracking: bool, coarse: f32| {
        let model = model.clone();
        move || {
            HeadPosePipeline::new(
                AprilTagDetector::new(DetectorParams::default())?,
                camera,
                model.clone(),
                TagPoseParams::default(),
                FusionParams::default(),
                TrackingParams {
                    enabled: tracking,
                    coarse_decimate: coarse,
                    ..TrackingParams::default()
                },
            )
        }
    };
    let run = |name: &str, images: &[GrayImage], workers: usize, tracking: bool, coarse: f32| {
        let queued = images.iter().enumerate().map(|(k, image)| QueuedFrame {
            index: k as u64,
            name: format!("frame {k}"),
            input: FrameInput::Image(Ok(image.clone())),
        });
        let mut results = Vec::with_capacity(images.len());
        let segment = if tracking {
            images.len().div_ceil(workers)
        } else {
            8
        };
        let started = Instant::now();
        process_in_segments(
            queued,
            workers,
            segment,
            make(tracking, coarse),
            |(_, _, r)| results.push(r.unwrap()),
        )
        .unwrap();
        Run {
            name: name.to_owned(),
            workers,
            seconds: started.elapsed().as_secs_f64(),
            results,
        }
    };
    let runs = [
        (
            run(
                "random poses, whole frame at full resolution",
                &random_images,
                1,
                false,
                1.0,
            ),
            &random,
        ),
        (
            run(
                "random poses, coarse (decimate 2 + refine) then region",
                &random_images,
                1,
                false,
                2.0,
            ),
            &random,
        ),
        (
            run(
                "random poses, whole frame at full resolution",
                &random_images,
                cores,
                false,
                1.0,
            ),
            &random,
        ),
        (
            run(
                "random poses, coarse (decimate 2 + refine) then region",
                &random_images,
                cores,
                false,
                2.0,
            ),
            &random,
        ),
        (
            run(
                "continuous, ROI tracking, full-resolution fallback",
                &continuous_images,
                1,
                true,
                1.0,
            ),
            &continuous,
        ),
        (
            run(
                "continuous, ROI tracking, coarse fallback",
                &continuous_images,
                1,
                true,
                2.0,
            ),
            &continuous,
        ),
        (
            run(
                "continuous, ROI tracking, coarse fallback",
                &continuous_images,
                cores,
                true,
                2.0,
            ),
            &continuous,
        ),
    ];
    println!(
        "| run (1280×720, {frames} frames) | workers | ms/frame (wall) | frames/s | median rot err | p95 rot err | median pos err | frames with a pose | recall (tags) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (r, truths) in &runs {
        let (mut rot, mut pos, mut tags) = (Vec::new(), Vec::new(), 0usize);
        for (result, truth) in r.results.iter().zip(truths.iter()) {
            tags += result.detections.len();
            if let Some(p) = result.estimate.camera_from_head {
                let t = truth.camera_from_head();
                rot.push(p.angle_to(&t).to_degrees());
                pos.push(1000.0 * (p.translation() - t.translation()).norm());
            }
        }
        rot.sort_by(f64::total_cmp);
        pos.sort_by(f64::total_cmp);
        let pct = |v: &[f64], q: f64| {
            if v.is_empty() {
                f64::NAN
            } else {
                v[((v.len() - 1) as f64 * q).round() as usize]
            }
        };
        let ms = 1000.0 * r.seconds / frames as f64;
        println!(
            "| {} | {} | {ms:.2} | {:.1} | {:.3}° | {:.3}° | {:.2} mm | {} | {tags} |",
            r.name,
            r.workers,
            1000.0 / ms,
            pct(&rot, 0.5),
            pct(&rot, 0.95),
            pct(&pos, 0.5),
            rot.len()
        );
    }
}
