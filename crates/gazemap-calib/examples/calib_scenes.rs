//! Rendered calibration scenes in release mode: the example data, the validation on rendered
//! images, and the benchmark (`docs/calibration.md`, `BENCHMARKS.md`).
//!
//! ```text
//! cargo run --release -p gazemap-calib --example calib_scenes -- example examples/calibration
//! cargo run --release -p gazemap-calib --example calib_scenes -- validate 20
//! cargo run --release -p gazemap-calib --example calib_scenes -- bench
//! cargo run --release -p gazemap-calib --example calib_scenes -- preview /tmp
//! ```
//!
//! - `example DIR`: the scene of `examples/calibration/` (the simulator's car, its 21 marker tags
//!   and 6 helpers; the driver camera's reference image; 10 photos by a portable camera with
//!   other intrinsics and distortion, rendered with blur and noise, saved as JPEG), the tag map,
//!   both camera files and the true marker positions (`truth_markers.json`).
//! - `validate N`: N seeded scenes of 8–20 rendered photos; tags detected by the AprilTag C
//!   library, solved; marker errors against the truth, σ honesty, the detected corners' error.
//! - `bench`: the issue's benchmark scene (20 photos at 1280×960, 27 tags): detection + solve and
//!   refinement alone, timed.

#[path = "../tests/support.rs"]
#[allow(dead_code)]
mod support;

use std::path::Path;
use std::time::Instant;

use gazemap_calib::scene::{SceneTag, visible_corners};
use gazemap_calib::{Problem, TagCorners, calibrate};
use gazemap_formats::{CameraFile, Marker, MarkerSet, TagMap, TagMapMarker};
use gazemap_geometry::{DriverCamera, PinholeCamera, Transform};
use gazemap_study::Config;
use gazemap_study::simulator::car::Car;
use gazemap_vision::{
    AprilTagDetector, DetectorParams, GrayImage, RenderParams, TagDetector, TagScene,
};
use nalgebra::Isometry3;
use support::*;

fn scene_renderer(tags: &[SceneTag]) -> TagScene<DriverCamera> {
    TagScene::new(
        tags.iter().map(|t| {
            (
                t.tag_id,
                t.size_m,
                Transform::from_isometry(t.world_from_tag),
            )
        }),
        RenderParams::default(),
    )
    .expect("valid scene")
}

fn detect(detector: &mut AprilTagDetector, image: &GrayImage) -> Vec<TagCorners> {
    detector
        .detect(image)
        .expect("detection runs")
        .into_iter()
        .map(|d| TagCorners {
            tag_id: d.id,
            corners_px: d.corners,
        })
        .collect()
}

/// RMS (px) of detected corners against the true projections, over all detections.
fn corner_error(
    camera: &PinholeCamera,
    pose: &Isometry3<f64>,
    tags: &[SceneTag],
    found: &[TagCorners],
) -> (f64, usize) {
    let vis = gazemap_calib::scene::Visibility {
        max_incidence_deg: 89.0,
        min_side_px: 1.0,
        margin_px: 0.0,
    };
    let mut sum = 0.0;
    let mut n = 0;
    for d in found {
        let Some(t) = tags.iter().find(|t| t.tag_id == d.tag_id) else {
            continue;
        };
        if let Some(c) = visible_corners(camera, pose, t, &vis) {
            for (truth, found) in c.iter().zip(&d.corners_px) {
                sum += (truth[0] - found[0]).powi(2) + (truth[1] - found[1]).powi(2);
                n += 1;
            }
        }
    }
    ((sum / n.max(1) as f64).sqrt(), n)
}

/// Renders and detects a scene; returns the problem, the detection time and the corner error.
fn rendered_problem(scene: &CabinScene, seed: u64) -> (Problem, f64, f64) {
    let renderer = scene_renderer(&scene.cabin.tags);
    let mut problem = cabin_problem(scene, 0.0, seed);
    let driver = driver_camera();
    let portable = portable_camera();
    let reference = renderer.render(
        &driver,
        &Transform::<DriverCamera, DriverCamera>::identity(),
        seed,
    );
    let images: Vec<GrayImage> = scene
        .photo_poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            renderer
                .render(
                    &portable,
                    &Transform::<gazemap_geometry::Camera, DriverCamera>::from_isometry(*p),
                    seed * 100 + k as u64,
                )
                .image
        })
        .collect();
    let start = Instant::now();
    let mut detector = AprilTagDetector::new(DetectorParams {
        threads: 2,
        ..DetectorParams::default()
    })
    .unwrap();
    problem.views[0].detections = detect(&mut detector, &reference.image);
    let mut err = 0.0;
    let mut count = 0;
    let (e, n) = corner_error(
        &driver,
        &Isometry3::identity(),
        &scene.cabin.tags,
        &problem.views[0].detections,
    );
    err += e * e * n as f64;
    count += n;
    for (k, image) in images.iter().enumerate() {
        problem.views[k + 1].detections = detect(&mut detector, image);
        let (e, n) = corner_error(
            &portable,
            &scene.photo_poses[k],
            &scene.cabin.tags,
            &problem.views[k + 1].detections,
        );
        err += e * e * n as f64;
        count += n;
    }
    let detection_s = start.elapsed().as_secs_f64();
    (problem, detection_s, (err / count.max(1) as f64).sqrt())
}

fn example(dir: &Path) {
    let scene = cabin_scene(2026, 10);
    std::fs::create_dir_all(dir.join("photos")).unwrap();
    let renderer = scene_renderer(&scene.cabin.tags);
    let reference = renderer.render(
        &driver_camera(),
        &Transform::<DriverCamera, DriverCamera>::identity(),
        1,
    );
    save_jpeg(&reference.image, &dir.join("reference.jpg"));
    for (k, p) in scene.photo_poses.iter().enumerate() {
        let frame = renderer.render(
            &portable_camera(),
            &Transform::<gazemap_geometry::Camera, DriverCamera>::from_isometry(*p),
            100 + k as u64,
        );
        save_jpeg(&frame.image, &dir.join(format!("photos/photo_{k:02}.jpg")));
    }
    let car = Car::new(&Config::default().car).unwrap();
    let map = TagMap {
        tag_family: "tag36h11".into(),
        tag_size_m: 0.05,
        markers: car
            .markers()
            .iter()
            .map(|m| TagMapMarker {
                id: m.id,
                tag_id: gazemap_calib::scene::MARKER_TAG_BASE + m.id,
                name: m.name.clone(),
                group: m.group,
                table_group: m.table_group,
            })
            .collect(),
        tag_sizes_m: scene.cabin.helper_tags.iter().map(|&t| (t, 0.08)).collect(),
    };
    map.write(&dir.join("tag_map.json")).unwrap();
    CameraFile {
        name: "driver".into(),
        camera: driver_camera(),
        driver_camera_from_camera: Transform::identity(),
    }
    .write(&dir.join("driver_camera.json"))
    .unwrap();
    CameraFile {
        name: "portable".into(),
        camera: portable_camera(),
        driver_camera_from_camera: Transform::identity(),
    }
    .write(&dir.join("portable_camera.json"))
    .unwrap();
    let truth = MarkerSet::new(car.markers().iter().map(|m| Marker {
        sigma_m: None,
        ..m.clone()
    }))
    .unwrap();
    truth.write(&dir.join("truth_markers.json")).unwrap();
    println!(
        "wrote {}: reference + {} photos; reference sees {:?}",
        dir.display(),
        scene.photo_poses.len(),
        scene.reference_tags
    );
}

fn save_jpeg(image: &GrayImage, path: &Path) {
    let file = std::fs::File::create(path).unwrap();
    let mut writer = std::io::BufWriter::new(file);
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut writer, 92);
    image.write_with_encoder(encoder).unwrap();
}

fn validate(scenes: u64) {
    let mut all = Vec::new();
    let mut within = 0;
    let mut corner = Vec::new();
    let mut ratios: Vec<f64> = Vec::new();
    for seed in 0..scenes {
        let photos = 8 + (seed as usize % 13);
        let scene = cabin_scene(500 + seed, photos);
        let (problem, _, corner_rms) = rendered_problem(&scene, 500 + seed);
        corner.push(corner_rms);
        let solution = match calibrate::<DriverCamera>(&problem) {
            Ok(s) => s,
            Err(e) => {
                println!("seed {seed}: {e}");
                continue;
            }
        };
        let errors = marker_errors(&scene.cabin, &solution);
        let max = errors.iter().map(|e| e.1).fold(0.0, f64::max);
        let mut e: Vec<f64> = errors.iter().map(|e| e.1).collect();
        let med = median(&mut e);
        within += errors.iter().filter(|e| e.1 <= 3.0 * e.2).count();
        ratios.extend(errors.iter().map(|e| e.1 / e.2));
        println!(
            "seed {seed}: {photos} photos, corner error {corner_rms:.3} px, RMS {:.3} → {:.3} px, σ̂ {:.3} px, marker error median {:.2} mm, max {:.2} mm, rejected {}",
            solution.rms_initial_px,
            solution.rms_final_px,
            solution.sigma_px,
            med * 1e3,
            max * 1e3,
            solution.rejected.len()
        );
        assert!(solution.rms_final_px <= solution.rms_initial_px);
        all.extend(e);
    }
    let max = all.iter().copied().fold(0.0, f64::max);
    let n = all.len();
    let med = median(&mut all);
    println!(
        "all: {n} markers, median {:.2} mm, max {:.2} mm, within 3σ {within}/{n} ({:.1}%), corner error median {:.3} px",
        med * 1e3,
        max * 1e3,
        100.0 * within as f64 / n as f64,
        median(&mut corner)
    );
    for f in [1.0, 1.5, 2.0, 2.5, 3.0] {
        let share = ratios.iter().filter(|r| **r <= 3.0 * f).count() as f64 / ratios.len() as f64;
        println!("σ × {f}: {:.1}% within 3σ", 100.0 * share);
    }
}

fn bench() {
    let scene = cabin_scene(777, 20);
    println!(
        "scene: {} photos at 1280×960, {} tags",
        scene.photo_poses.len(),
        scene.cabin.tags.len()
    );
    let (problem, detection_s, corner_rms) = rendered_problem(&scene, 777);
    let start = Instant::now();
    let solution = calibrate::<DriverCamera>(&problem).unwrap();
    let solve_s = start.elapsed().as_secs_f64();
    let errors = marker_errors(&scene.cabin, &solution);
    let max = errors.iter().map(|e| e.1).fold(0.0, f64::max);
    println!(
        "detection {detection_s:.3} s (21 images, 2 detector threads), solve {solve_s:.3} s (of which refinement {:.3} s), total {:.3} s; corner error {corner_rms:.3} px; max marker error {:.2} mm",
        solution.refine_seconds,
        detection_s + solve_s,
        max * 1e3
    );
    let mut times = Vec::new();
    for _ in 0..5 {
        let start = Instant::now();
        let s = calibrate::<DriverCamera>(&problem).unwrap();
        times.push((start.elapsed().as_secs_f64(), s.refine_seconds));
    }
    times.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "solve alone, best of 5: {:.3} s (refinement {:.3} s)",
        times[0].0, times[0].1
    );
}

/// The example scene's reference image and first photo as PNG, to look at.
fn preview(dir: &Path) {
    let scene = cabin_scene(2026, 10);
    let renderer = scene_renderer(&scene.cabin.tags);
    renderer
        .render(
            &driver_camera(),
            &Transform::<DriverCamera, DriverCamera>::identity(),
            1,
        )
        .image
        .save(dir.join("calib_reference.png"))
        .unwrap();
    for k in [0usize, 4] {
        renderer
            .render(
                &portable_camera(),
                &Transform::<gazemap_geometry::Camera, DriverCamera>::from_isometry(
                    scene.photo_poses[k],
                ),
                100 + k as u64,
            )
            .image
            .save(dir.join(format!("calib_photo_{k:02}.png")))
            .unwrap();
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("example") => example(Path::new(
            args.get(2).map_or("examples/calibration", String::as_str),
        )),
        Some("validate") => validate(args.get(2).and_then(|n| n.parse().ok()).unwrap_or(20)),
        Some("bench") => bench(),
        Some("preview") => preview(Path::new(args.get(2).map_or("/tmp", String::as_str))),
        _ => eprintln!("usage: calib_scenes example DIR | validate N | bench"),
    }
}
