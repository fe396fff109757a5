//! Rendered headband frames at known head poses through the whole pipeline (detection, tag
//! pose, fusion): a seeded sample over yaw −90…+90°, pitch −30…+30°, roll −20…+20°, 0.5–0.9 m,
//! at 640×480 and 1280×720 (the latter with the example driver camera's lens distortion).
//! Bars: median rotation error ≤ 0.5°, position ≤ 3 mm; 95th percentile ≤ 1.5°, 10 mm.

use gazemap_formats::{CameraFile, Headband};
use gazemap_geometry::{Distortion, EulerAngles, HeadPose, ImageSize, Intrinsics, PinholeCamera};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FusionMethod, FusionParams, HeadPosePipeline, HeadbandModel,
    HeadbandRenderer, RenderParams, TagPoseParams, TrackingParams,
};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn examples(name: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name)
}

pub fn model() -> HeadbandModel {
    HeadbandModel::from_headband(&Headband::read(&examples("headband.json")).unwrap()).unwrap()
}

/// 640×480 with a 48° horizontal field of view (f = 720 px), no distortion.
pub fn camera_640() -> PinholeCamera {
    PinholeCamera::new(
        ImageSize {
            width: 640,
            height: 480,
        },
        Intrinsics {
            fx: 720.0,
            fy: 720.0,
            cx: 320.0,
            cy: 240.0,
        },
        Distortion::default(),
    )
    .unwrap()
}

/// The example driver camera: 1280×720, f = 920 px, k1 = −0.28.
pub fn camera_1280() -> PinholeCamera {
    CameraFile::read(&examples("driver_camera.json"))
        .unwrap()
        .camera
}

/// A seeded random head pose in the validation ranges, with the head in view.
pub fn random_pose(rng: &mut ChaCha8Rng) -> HeadPose {
    let z = rng.random_range(0.5..0.9);
    let position = Vector3::new(
        rng.random_range(-0.08..0.08) * z,
        rng.random_range(-0.06..0.06) * z,
        z,
    );
    HeadPose::new(
        position,
        EulerAngles::from_degrees(
            rng.random_range(-30.0..30.0),
            rng.random_range(-90.0..90.0),
            rng.random_range(-20.0..20.0),
        ),
    )
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k]
}

struct Sweep {
    rotation_deg: Vec<f64>,
    position_mm: Vec<f64>,
    missing: usize,
}

fn sweep(camera: PinholeCamera, frames: usize, seed: u64, method: FusionMethod) -> Sweep {
    let model = model();
    let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default()).unwrap();
    let detector = AprilTagDetector::new(DetectorParams::default()).unwrap();
    let fusion = FusionParams {
        method,
        ..FusionParams::default()
    };
    let tracking = TrackingParams {
        enabled: false,
        ..TrackingParams::default()
    };
    let mut pipeline = HeadPosePipeline::new(
        detector,
        camera,
        model,
        TagPoseParams::default(),
        fusion,
        tracking,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Sweep {
        rotation_deg: Vec::new(),
        position_mm: Vec::new(),
        missing: 0,
    };
    for index in 0..frames {
        let truth = random_pose(&mut rng);
        let frame = renderer.render(&truth.camera_from_head(), seed * 1000 + index as u64);
        let result = pipeline.process(index as u64, &frame.image).unwrap();
        match result.estimate.camera_from_head {
            Some(estimate) => {
                let truth = truth.camera_from_head();
                out.rotation_deg
                    .push(estimate.angle_to(&truth).to_degrees());
                out.position_mm
                    .push(1000.0 * (estimate.translation() - truth.translation()).norm());
            }
            None => out.missing += 1,
        }
    }
    out.rotation_deg.sort_by(f64::total_cmp);
    out.position_mm.sort_by(f64::total_cmp);
    out
}

#[test]
fn rendered_headband_poses_are_recovered_within_the_bars() {
    for (name, camera, seed) in [
        ("640x480", camera_640(), 11),
        ("1280x720", camera_1280(), 12),
    ] {
        for method in [FusionMethod::GeodesicMedian, FusionMethod::PerAngleMedian] {
            let s = sweep(camera, 40, seed, method);
            let (r50, r95) = (
                percentile(&s.rotation_deg, 0.5),
                percentile(&s.rotation_deg, 0.95),
            );
            let (p50, p95) = (
                percentile(&s.position_mm, 0.5),
                percentile(&s.position_mm, 0.95),
            );
            eprintln!(
                "{name} {method:?}: rotation median {r50:.3}° p95 {r95:.3}° max {:.3}°; position median {p50:.2} mm p95 {p95:.2} mm max {:.2} mm; missing {}/40",
                s.rotation_deg.last().unwrap(),
                s.position_mm.last().unwrap(),
                s.missing
            );
            if method == FusionMethod::GeodesicMedian {
                assert_eq!(s.missing, 0, "{name}");
                assert!(
                    r50 <= 0.5 && r95 <= 1.5,
                    "{name}: rotation median {r50}°, p95 {r95}°"
                );
                assert!(
                    p50 <= 3.0 && p95 <= 10.0,
                    "{name}: position median {p50} mm, p95 {p95} mm"
                );
            }
        }
    }
}

/// The contrast threshold from the frame's noise (the default) finds the same headband tags
/// with the same corners as the C library's own threshold, at the renderer's noise and at three
/// times it with dim tags (white 0.35, black 0.1), on seeded random poses at 1280×720.
#[test]
fn the_noise_contrast_threshold_keeps_every_tag_of_the_upstream_threshold() {
    let camera = camera_1280();
    for (noise_sigma, white, black, seed) in [(2.0, 0.85, 0.06, 21), (6.0, 0.35, 0.1, 22)] {
        let render = RenderParams {
            noise_sigma,
            white,
            black,
            ..RenderParams::default()
        };
        let renderer = HeadbandRenderer::new(camera, &model(), render).unwrap();
        let pipeline = |noise_contrast| {
            HeadPosePipeline::new(
                AprilTagDetector::new(DetectorParams::default()).unwrap(),
                camera,
                model(),
                TagPoseParams::default(),
                FusionParams::default(),
                TrackingParams {
                    enabled: false,
                    noise_contrast,
                    ..TrackingParams::default()
                },
            )
            .unwrap()
        };
        let (mut upstream, mut from_noise) = (pipeline(0.0), pipeline(7.0));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut tags = 0;
        for index in 0..4u64 {
            let truth = random_pose(&mut rng);
            let image = renderer
                .render(&truth.camera_from_head(), seed * 100 + index)
                .image;
            let a = upstream.process(index, &image).unwrap();
            let b = from_noise.process(index, &image).unwrap();
            assert_eq!(
                a.detections, b.detections,
                "noise σ {noise_sigma}, frame {index}"
            );
            assert_eq!(a.estimate, b.estimate);
            tags += a.detections.len();
        }
        assert!(
            tags >= 12,
            "noise σ {noise_sigma}: only {tags} tags in 4 frames"
        );
        let raised = from_noise.detector().min_contrast();
        let expected = (7.0 * noise_sigma).min(40.0);
        assert!(
            (f64::from(raised) - expected).abs() <= 0.15 * expected,
            "noise σ {noise_sigma}: contrast {raised}, expected ≈ {expected}"
        );
    }
}
