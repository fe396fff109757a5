//! Throughput benchmark of issue 15 on rendered 1280×720 headband frames (the example headband
//! and driver camera, the renderer's noise): frames/s, recall (headband tags found) and pose
//! error of
//!
//! - random head poses (no frame-to-frame continuity, so no tracking): the whole frame at full
//!   resolution with the C library's own contrast threshold (the former search) and with the
//!   pipeline's threshold from the frame's noise (the default), on one worker and with frames
//!   in parallel on every core ([`process_in_segments`]); and the coarse search (quad
//!   decimation 2 with edge refinement, then full resolution in the region around what it
//!   found);
//! - a continuous head-turn sequence with region-of-interest tracking, former and default, on
//!   one worker and on every core.
//!
//! Each configuration runs on the same frames in one process, so machine load weighs on all;
//! the CPU time per frame (user + system of the process, from `/proc/self/stat`) is printed
//! beside the wall time, since on a shared machine the wall time is decided by the load.
//!
//! `cargo run --release -p gazemap-vision --example bench_throughput -- [FRAMES]` (default 120
//! per sequence).

use std::time::Instant;

use gazemap_formats::{CameraFile, Headband};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FrameInput, FrameResult, FusionParams, GrayImage,
    HeadPosePipeline, HeadbandModel, HeadbandRenderer, QueuedFrame, RenderParams, TagPoseParams,
    TrackingParams, process_in_segments,
};

mod support;

struct Run {
    name: String,
    workers: usize,
    seconds: f64,
    cpu_seconds: f64,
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
    let random = support::random_poses(frames);
    // The continuous sequence of bench_headpose (a driver looking around).
    let continuous = support::continuous_poses(frames);
    let started = Instant::now();
    let random_images = support::render_frames(&renderer, &random, 31_000);
    let continuous_images = support::render_frames(&renderer, &continuous, 9000);
    println!(
        "rendered 2 × {frames} frames of 1280×720 in {:.1} s; {cores} cores",
        started.elapsed().as_secs_f64()
    );

    // One search: tracking on/off, the coarse decimation, the noise contrast (0: the C
    // library's own contrast threshold, the former search).
    #[derive(Clone, Copy)]
    struct Config {
        tracking: bool,
        coarse: f32,
        noise_contrast: f64,
    }
    let make = |c: Config| {
        let model = model.clone();
        move || {
            HeadPosePipeline::new(
                AprilTagDetector::new(DetectorParams::default())?,
                camera,
                model.clone(),
                TagPoseParams::default(),
                FusionParams::default(),
                TrackingParams {
                    enabled: c.tracking,
                    coarse_decimate: c.coarse,
                    noise_contrast: c.noise_contrast,
                    ..TrackingParams::default()
                },
            )
        }
    };
    let run = |name: &str, images: &[GrayImage], workers: usize, c: Config| {
        let queued = images.iter().enumerate().map(|(k, image)| QueuedFrame {
            index: k as u64,
            name: format!("frame {k}"),
            input: FrameInput::Image(Ok(image.clone())),
        });
        let mut results = Vec::with_capacity(images.len());
        let segment = if c.tracking {
            images.len().div_ceil(workers)
        } else {
            8
        };
        let (started, cpu) = (Instant::now(), support::cpu_seconds("/proc/self/stat"));
        process_in_segments(queued, workers, segment, make(c), |(_, _, r)| {
            results.push(r.unwrap())
        })
        .unwrap();
        Run {
            name: name.to_owned(),
            workers,
            seconds: started.elapsed().as_secs_f64(),
            cpu_seconds: support::cpu_seconds("/proc/self/stat") - cpu,
            results,
        }
    };
    let former = TrackingParams {
        noise_contrast: 0.0,
        ..TrackingParams::default()
    };
    let default = TrackingParams::default();
    let whole = |t: &TrackingParams| Config {
        tracking: false,
        coarse: 1.0,
        noise_contrast: t.noise_contrast,
    };
    let coarse = Config {
        coarse: 2.0,
        ..whole(&default)
    };
    let tracked = |t: &TrackingParams| Config {
        tracking: true,
        ..whole(t)
    };
    let random_runs = [
        (
            "random poses, whole frame, upstream contrast threshold (former)",
            1,
            whole(&former),
        ),
        (
            "random poses, whole frame, contrast from noise (default)",
            1,
            whole(&default),
        ),
        (
            "random poses, whole frame, contrast from noise (default)",
            cores,
            whole(&default),
        ),
        (
            "random poses, coarse (decimate 2 + refine) then region, contrast from noise",
            cores,
            coarse,
        ),
    ];
    let continuous_runs = [
        (
            "continuous, ROI tracking, upstream contrast threshold (former)",
            1,
            tracked(&former),
        ),
        (
            "continuous, ROI tracking, contrast from noise (default)",
            1,
            tracked(&default),
        ),
        (
            "continuous, ROI tracking, contrast from noise (default)",
            cores,
            tracked(&default),
        ),
    ];
    let mut runs = Vec::new();
    for (name, workers, c) in random_runs {
        runs.push((run(name, &random_images, workers, c), &random));
    }
    for (name, workers, c) in continuous_runs {
        runs.push((run(name, &continuous_images, workers, c), &continuous));
    }
    println!(
        "| run (1280×720, {frames} frames) | workers | ms/frame (wall) | frames/s | CPU ms/frame | median rot err | p95 rot err | median pos err | frames with a pose | recall (tags) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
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
            "| {} | {} | {ms:.2} | {:.1} | {:.1} | {:.3}° | {:.3}° | {:.2} mm | {} | {tags} |",
            r.name,
            r.workers,
            1000.0 / ms,
            1000.0 * r.cpu_seconds / frames as f64,
            pct(&rot, 0.5),
            pct(&rot, 0.95),
            pct(&pos, 0.5),
            rot.len()
        );
    }
}
