//! Benchmark and demo: renders a seeded head-turn sequence of the example headband at 1280×720
//! (the example driver camera, with its distortion), then times on the same frames, in one run:
//! the C library's detection alone (the `apriltag` crate called directly), our detection + tag
//! pose + fusion on the full frame, and the same with region-of-interest tracking, with 1 and 2
//! C threads. Prints a table with ratios and the pose errors.
//!
//! `cargo run --release -p gazemap-vision --example bench_headpose -- [FRAMES] [OUT_DIR]`
//! (with `OUT_DIR`, the frames are also written there as PNG, and as `frames.y4m`).

use std::io::Write;
use std::time::Instant;

use apriltag::{DetectorBuilder, Image, families::Tag36h11};
use gazemap_formats::{CameraFile, Headband};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FusionParams, HeadPosePipeline, HeadbandModel,
    HeadbandRenderer, RenderParams, Search, TagPoseParams, TrackingParams,
};

mod support;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args
        .get(1)
        .map(|s| s.parse().expect("FRAMES"))
        .unwrap_or(120);
    let out_dir = args.get(2).map(std::path::PathBuf::from);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let camera = CameraFile::read(&root.join("driver_camera.json"))
        .unwrap()
        .camera;
    let model = HeadbandModel::from_headband(&Headband::read(&root.join("headband.json")).unwrap())
        .unwrap();
    let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default()).unwrap();

    let truths = support::continuous_poses(frames);
    let started = Instant::now();
    let images = support::render_frames(&renderer, &truths, 9000);
    println!(
        "rendered {frames} frames of 1280×720 in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    if let Some(dir) = &out_dir {
        std::fs::create_dir_all(dir).unwrap();
        let mut y4m =
            std::io::BufWriter::new(std::fs::File::create(dir.join("frames.y4m")).unwrap());
        writeln!(y4m, "YUV4MPEG2 W1280 H720 F30:1 Ip A1:1 Cmono").unwrap();
        for (k, image) in images.iter().enumerate() {
            image.save(dir.join(format!("frame_{k:05}.png"))).unwrap();
            y4m.write_all(b"FRAME\n").unwrap();
            y4m.write_all(image.as_raw()).unwrap();
        }
    }

    println!(
        "| run (1280×720, {frames} frames) | C threads | ms/frame | frames/s | vs C detection | median rot err | p95 rot err | median pos err | recall (tags) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for threads in [1u32, 2] {
        // The C library alone: detector built and fed directly through the apriltag crate.
        let mut raw = DetectorBuilder::new()
            .add_family_bits(Tag36h11::default(), 2)
            .build()
            .unwrap();
        raw.set_decimation(1.0);
        raw.set_refine_edges(false);
        raw.set_thread_number(threads as u8);
        let mut buffer =
            Image::zeros_with_alignment(1280, 720, apriltag::image_buf::DEFAULT_ALIGNMENT_U8)
                .unwrap();
        let stride = buffer.stride();
        let mut c_tags = 0usize;
        let mut c_seconds = 0.0;
        // Full-frame runs are interleaved frame by frame with the C library alone, so that the
        // load of a shared machine weighs on both alike.
        let mut full = HeadPosePipeline::new(
            AprilTagDetector::new(DetectorParams {
                threads,
                ..DetectorParams::default()
            })
            .unwrap(),
            camera,
            model.clone(),
            TagPoseParams::default(),
            FusionParams::default(),
            TrackingParams {
                enabled: false,
                ..TrackingParams::default()
            },
        )
        .unwrap();
        let mut full_seconds = 0.0;
        let mut full_results = Vec::new();
        for (k, image) in images.iter().enumerate() {
            let started = Instant::now();
            let dst = buffer.as_slice_mut();
            for (row, src) in image.as_raw().chunks_exact(1280).enumerate() {
                dst[row * stride..row * stride + 1280].copy_from_slice(src);
            }
            c_tags += raw.detect(&buffer).len();
            c_seconds += started.elapsed().as_secs_f64();
            let started = Instant::now();
            full_results.push(full.process(k as u64, image).unwrap());
            full_seconds += started.elapsed().as_secs_f64();
        }
        let c_ms = 1000.0 * c_seconds / frames as f64;
        println!(
            "| C library detection alone | {threads} | {c_ms:.2} | {:.1} | 1.00 | | | | {c_tags} |",
            1000.0 / c_ms
        );
        for tracking in [false, true] {
            let (results, ms) = if tracking {
                let params = DetectorParams {
                    threads,
                    ..DetectorParams::default()
                };
                let mut pipeline = HeadPosePipeline::new(
                    AprilTagDetector::new(params).unwrap(),
                    camera,
                    model.clone(),
                    TagPoseParams::default(),
                    FusionParams::default(),
                    TrackingParams::default(),
                )
                .unwrap();
                let started = Instant::now();
                let results: Vec<_> = images
                    .iter()
                    .enumerate()
                    .map(|(k, image)| pipeline.process(k as u64, image).unwrap())
                    .collect();
                (
                    results,
                    1000.0 * started.elapsed().as_secs_f64() / frames as f64,
                )
            } else {
                (
                    std::mem::take(&mut full_results),
                    1000.0 * full_seconds / frames as f64,
                )
            };
            let (mut rot, mut pos, mut tags, mut regions) =
                (Vec::new(), Vec::new(), 0usize, 0usize);
            for (result, truth) in results.iter().zip(&truths) {
                tags += result.detections.len();
                if matches!(result.search, Search::Region(_)) {
                    regions += 1;
                }
                if let Some(p) = result.estimate.camera_from_head {
                    let t = truth.camera_from_head();
                    rot.push(p.angle_to(&t).to_degrees());
                    pos.push(1000.0 * (p.translation() - t.translation()).norm());
                }
            }
            rot.sort_by(f64::total_cmp);
            pos.sort_by(f64::total_cmp);
            let pct = |v: &[f64], q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
            let name = if tracking {
                format!(
                    "detection + pose + fusion, ROI tracking ({regions}/{frames} frames in a region)"
                )
            } else {
                "detection + pose + fusion, full frame".to_owned()
            };
            println!(
                "| {name} | {threads} | {ms:.2} | {:.1} | {:.2} | {:.3}° | {:.3}° | {:.2} mm | {tags} |",
                1000.0 / ms,
                ms / c_ms,
                pct(&rot, 0.5),
                pct(&rot, 0.95),
                pct(&pos, 0.5)
            );
        }
    }
}
