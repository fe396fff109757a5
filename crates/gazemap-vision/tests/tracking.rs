//! Region-of-interest tracking on a rendered sequence: a head turning smoothly from one side to
//! the other. Tracking must find the same headband tags as full-frame detection on every frame,
//! and the pose the same, while searching mostly regions.

use gazemap_formats::Phase;
use gazemap_geometry::{EulerAngles, HeadPose};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FusionParams, HeadPosePipeline, HeadbandRenderer,
    RenderParams, Search, TagPoseParams, TrackingParams, frame_record,
};
use nalgebra::Vector3;

use crate::headband::{camera_1280, model};

#[test]
fn tracking_keeps_the_recall_of_full_frame_detection_on_a_head_turn() {
    let camera = camera_1280();
    let renderer = HeadbandRenderer::new(camera, &model(), RenderParams::default()).unwrap();
    let pipeline = |enabled| {
        HeadPosePipeline::new(
            AprilTagDetector::new(DetectorParams::default()).unwrap(),
            camera,
            model(),
            TagPoseParams::default(),
            FusionParams::default(),
            TrackingParams {
                enabled,
                // the reference searches every frame whole at full resolution
                coarse_decimate: if enabled { 2.0 } else { 1.0 },
                ..TrackingParams::default()
            },
        )
        .unwrap()
    };
    let (mut tracked, mut full) = (pipeline(true), pipeline(false));
    let frames = 24;
    let mut regions = 0;
    let mut worst: (f64, f64) = (0.0, 0.0);
    let mut counts = (0usize, 0usize);
    for k in 0..frames {
        // Yaw −80° → +80°, with a nod and a lean, over 24 frames (a fast turn at 30 frames/s).
        let s = k as f64 / (frames - 1) as f64;
        let truth = HeadPose::new(
            Vector3::new(0.05 * (3.0 * s).sin(), 0.02, 0.65 + 0.1 * s),
            EulerAngles::from_degrees(-15.0 + 25.0 * s, -80.0 + 160.0 * s, 10.0 * (5.0 * s).cos()),
        );
        let frame = renderer.render(&truth.camera_from_head(), 500 + k);
        let a = tracked.process(k, &frame.image).unwrap();
        let b = full.process(k, &frame.image).unwrap();
        // A tag at the limit of detectability may come and go with the crop (below); over the
        // sequence the tracked recall must be the full frame's.
        let (ta, tb) = (&a.estimate.tags_used, &b.estimate.tags_used);
        let only_full = tb.iter().filter(|id| !ta.contains(id)).count();
        let only_tracked = ta.iter().filter(|id| !tb.contains(id)).count();
        assert!(
            only_full + only_tracked <= 1,
            "frame {k}: tracked {ta:?}, full {tb:?}, {:?}",
            a.search
        );
        counts.0 += ta.len();
        counts.1 += tb.len();
        let (pa, pb) = (
            a.estimate.camera_from_head.unwrap(),
            b.estimate.camera_from_head.unwrap(),
        );
        // The C detector's adaptive threshold works on 4-px tiles aligned to the image it is
        // given, so a crop moves corners by hundredths of a pixel: same tags, a slightly
        // different pose, as accurate as the full frame's.
        let (angle, offset) = (
            pa.angle_to(&pb).to_degrees(),
            1000.0 * (pa.translation() - pb.translation()).norm(),
        );
        worst = (worst.0.max(angle), worst.1.max(offset));
        let truth = truth.camera_from_head();
        for (what, p) in [("tracked", pa), ("full frame", pb)] {
            let (angle, offset) = (
                p.angle_to(&truth).to_degrees(),
                1000.0 * (p.translation() - truth.translation()).norm(),
            );
            assert!(
                angle < 1.5 && offset < 10.0,
                "frame {k}, {what}: {angle}°, {offset} mm"
            );
        }
        if let Search::Region(region) = a.search {
            regions += 1;
            assert!(
                region.area() < 1280 * 720 / 4,
                "frame {k}: region {region:?}"
            );
        }
        assert_eq!(b.search, Search::Full);
        let record = frame_record("d01", Phase::Parked, k, k as f64 / 30.0, &a.estimate);
        assert!(!record.is_missing());
        assert_eq!(record.tags_used as usize, a.estimate.tags_used.len());
    }
    eprintln!(
        "tracking vs full frame: {regions}/{frames} frames in a region; tags found {} vs {}; pose differs by ≤ {:.4}°, {:.3} mm",
        counts.0, counts.1, worst.0, worst.1
    );
    assert!(
        100 * counts.0 >= 99 * counts.1,
        "tracked recall {} < 99 % of full-frame recall {}",
        counts.0,
        counts.1
    );
    assert!(
        regions >= frames as usize - 3,
        "only {regions} of {frames} frames tracked in a region"
    );
}

#[test]
fn a_frame_without_tags_is_missing_and_a_wrong_size_is_an_error() {
    let camera = camera_1280();
    let mut pipeline = HeadPosePipeline::new(
        AprilTagDetector::new(DetectorParams::default()).unwrap(),
        camera,
        model(),
        TagPoseParams::default(),
        FusionParams::default(),
        TrackingParams::default(),
    )
    .unwrap();
    let blank = image::GrayImage::from_pixel(1280, 720, image::Luma([90]));
    let result = pipeline.process(0, &blank).unwrap();
    assert!(result.estimate.is_missing());
    let record = frame_record("d01", Phase::Driving, 0, 0.0, &result.estimate);
    assert!(record.is_missing() && record.tags_used == 0);
    let small = image::GrayImage::new(640, 480);
    let err = pipeline.process(7, &small).unwrap_err();
    assert!(
        err.to_string()
            .contains("frame 7: image is 640×480 px but the camera file describes 1280×720 px"),
        "{err}"
    );
}
