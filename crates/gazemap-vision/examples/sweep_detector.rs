//! Sweep of the detector's quad thresholds and the coarse search's decimation on rendered
//! 1280×720 headband frames at random head poses (no tracking): CPU time per frame, recall and
//! pose error, to choose the head-pose defaults (issue 15).
//!
//! `cargo run --release -p gazemap-vision --example sweep_detector -- [FRAMES]` (default 60).

use std::time::Instant;

use gazemap_formats::{CameraFile, Headband};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FusionParams, HeadPosePipeline, HeadbandModel,
    HeadbandRenderer, RenderParams, TagPoseParams, TrackingParams,
};

mod support;

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("FRAMES"))
        .unwrap_or(60);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let camera = CameraFile::read(&root.join("driver_camera.json"))
        .unwrap()
        .camera;
    let model = HeadbandModel::from_headband(&Headband::read(&root.join("headband.json")).unwrap())
        .unwrap();
    // Optional third argument: `noise_sigma,white,black` of the renderer.
    let mut render = RenderParams::default();
    if let Some(r) = std::env::args().nth(3) {
        let v: Vec<f64> = r.split(',').map(|x| x.parse().unwrap()).collect();
        (render.noise_sigma, render.white, render.black) = (v[0], v[1], v[2]);
    }
    println!(
        "renderer: noise σ {} gray levels, white {}, black {}",
        render.noise_sigma, render.white, render.black
    );
    let renderer = HeadbandRenderer::new(camera, &model, render).unwrap();
    let truths = support::random_poses(frames);
    let images = support::render_frames(&renderer, &truths, 31_000);
    // Second argument: `decimate,min_white_black_diff,min_cluster_pixels,noise_contrast;…`.
    let configs: Vec<(f32, u8, u32, f64)> = std::env::args()
        .nth(2)
        .map(|s| {
            s.split(';')
                .map(|c| {
                    let v: Vec<&str> = c.split(',').collect();
                    (
                        v[0].parse().unwrap(),
                        v[1].parse().unwrap(),
                        v[2].parse().unwrap(),
                        v[3].parse().unwrap(),
                    )
                })
                .collect()
        })
        .unwrap_or_else(|| {
            vec![
                (1.0, 5, 5, 0.0),
                (2.0, 5, 5, 0.0),
                (1.0, 5, 5, 7.0),
                (2.0, 5, 5, 7.0),
            ]
        });
    println!(
        "| coarse decimate | min_white_black_diff | min_cluster_pixels | noise contrast | CPU ms/frame | wall ms/frame | frames with a pose | tags | median rot err | p95 rot err | median pos err |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (decimate, wbd, mcp, noise_contrast) in configs {
        let mut pipeline = HeadPosePipeline::new(
            AprilTagDetector::new(DetectorParams {
                min_white_black_diff: wbd,
                min_cluster_pixels: mcp,
                ..DetectorParams::default()
            })
            .unwrap(),
            camera,
            model.clone(),
            TagPoseParams::default(),
            FusionParams::default(),
            TrackingParams {
                enabled: false,
                coarse_decimate: decimate,
                noise_contrast,
                ..TrackingParams::default()
            },
        )
        .unwrap();
        let (cpu, wall) = (
            support::cpu_seconds("/proc/thread-self/stat"),
            Instant::now(),
        );
        let results: Vec<_> = images
            .iter()
            .enumerate()
            .map(|(k, im)| pipeline.process(k as u64, im).unwrap())
            .collect();
        let (cpu, wall) = (
            support::cpu_seconds("/proc/thread-self/stat") - cpu,
            wall.elapsed().as_secs_f64(),
        );
        let (mut rot, mut pos, mut tags) = (Vec::new(), Vec::new(), 0);
        for (r, t) in results.iter().zip(&truths) {
            tags += r.detections.len();
            if let Some(p) = r.estimate.camera_from_head {
                let t = t.camera_from_head();
                rot.push(p.angle_to(&t).to_degrees());
                pos.push(1000.0 * (p.translation() - t.translation()).norm());
            }
        }
        rot.sort_by(f64::total_cmp);
        pos.sort_by(f64::total_cmp);
        let pct = |v: &[f64], q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        println!(
            "| {decimate} | {wbd} | {mcp} | {noise_contrast} | {:.1} | {:.1} | {} | {tags} | {:.3}° | {:.3}° | {:.2} mm |",
            1000.0 * cpu / frames as f64,
            1000.0 * wall / frames as f64,
            rot.len(),
            pct(&rot, 0.5),
            pct(&rot, 0.95),
            pct(&pos, 0.5)
        );
    }
}
