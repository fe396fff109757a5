//! Vision of gazemap: from driver-camera frames to head poses, through the AprilTag headband of
//! the paper (Section IV). AprilTag detection behind a trait (the C library as backend), our own
//! tag-pose estimate (homography, Lu–Hager–Mjolsness orthogonal iteration, Schweighofer–Pinz
//! second solution), fusion of the tags' head poses (the paper's per-angle median, or a weighted
//! geodesic median), frame input (image directories, y4m streams), region-of-interest tracking,
//! and a renderer of the headband at known poses for tests and benchmarks.
//!
//! Conventions are those of `docs/conventions.md`: AprilTag's corner order and pixel convention,
//! the tag frame of `estimate_tag_pose`, `camera_from_head` as the head pose. The headband's
//! design is in `docs/headband.md`.
//!
//! # Overview
//!
//! - [`TagDetector`] (trait), [`AprilTagDetector`] (the C library 3.2.0 bundled by the
//!   `apriltag` crate, linked statically), [`DetectorParams`], [`TagDetection`].
//! - [`TagPoseEstimator`] / [`estimate_tag_pose_normalized`] → [`TagPose`]
//!   (`camera_from_tag` and its ambiguous alternative), [`TagPoseParams`].
//! - [`HeadbandModel`], [`fuse`] with [`FusionParams`] / [`FusionMethod`] →
//!   [`HeadPoseEstimate`] (pose, tags used, residual, missing).
//! - [`HeadPosePipeline`]: detection (with [`TrackingParams`]), pose and fusion per frame →
//!   [`FrameResult`]; [`frame_record`] turns it into a row of the head-pose CSV.
//! - [`ImageDirectory`], [`Y4mReader`]: frame sources yielding [`SourceFrame`]s.
//! - [`process_in_segments`]: offline input with frames in parallel (contiguous segments, one
//!   pipeline per worker, results in frame order).
//! - [`TagScene`] (tags anywhere, any camera, occlusion) and [`HeadbandRenderer`] (a user of it)
//!   with [`RenderParams`] → [`RenderedFrame`].
//!
//! ```
//! use gazemap_formats::Headband;
//! use gazemap_geometry::{Distortion, EulerAngles, HeadPose, ImageSize, Intrinsics, PinholeCamera};
//! use gazemap_vision::{
//!     AprilTagDetector, DetectorParams, FusionParams, HeadPosePipeline, HeadbandModel,
//!     HeadbandRenderer, RenderParams, TagPoseParams, TrackingParams,
//! };
//! use nalgebra::Vector3;
//!
//! let headband = Headband::read(std::path::Path::new(concat!(
//!     env!("CARGO_MANIFEST_DIR"),
//!     "/../../examples/headband.json"
//! )))?;
//! let model = HeadbandModel::from_headband(&headband)?;
//! let camera = PinholeCamera::new(
//!     ImageSize { width: 640, height: 480 },
//!     Intrinsics { fx: 720.0, fy: 720.0, cx: 320.0, cy: 240.0 },
//!     Distortion::default(),
//! )?;
//!
//! // Render the headband of a driver 0.6 m away, turned 40° to their right, looking down 10°.
//! let truth = HeadPose::new(Vector3::new(0.02, 0.0, 0.6), EulerAngles::from_degrees(10.0, 40.0, 5.0));
//! let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default())?;
//! let frame = renderer.render(&truth.camera_from_head(), 7);
//!
//! // Detect, estimate each tag's pose, fuse.
//! let detector = AprilTagDetector::new(DetectorParams::default())?;
//! let mut pipeline = HeadPosePipeline::new(
//!     detector, camera, model, TagPoseParams::default(), FusionParams::default(),
//!     TrackingParams::default(),
//! )?;
//! let result = pipeline.process(0, &frame.image)?;
//! let estimate = result.estimate.camera_from_head.expect("tags were seen");
//! assert!(result.estimate.tags_used.len() >= 4);
//! assert!(estimate.angle_to(&truth.camera_from_head()).to_degrees() < 1.0);
//! assert!((estimate.translation() - truth.position_m).norm() < 0.005);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **I/O:** besides `gazemap-formats` and the binary, this crate reads files, and only to read
//! frames ([`read_image`], [`ImageDirectory`]); it writes nothing.

mod detect;
mod error;
mod fusion;
mod image;
mod input;
mod parallel;
mod pipeline;
mod pose;
mod render;
mod tag36h11;

pub use detect::{AprilTagDetector, DetectorParams, TagDetection, TagDetector};
pub use error::VisionError;
pub use fusion::{
    FusionMethod, FusionParams, HeadPoseEstimate, HeadbandModel, TagObservation, ValidFusionParams,
    fuse, tag_weight,
};
pub use image::{GrayImage, PixelRect, decode_image, noise_sigma, read_image};
pub use input::{IMAGE_EXTENSIONS, ImageDirectory, SourceFrame, Y4mChroma, Y4mReader};
pub use parallel::{FrameInput, ProcessedFrame, QueuedFrame, process_in_segments};
pub use pipeline::{FrameResult, HeadPosePipeline, Search, TrackingParams, frame_record};
pub use pose::{TagPose, TagPoseEstimator, TagPoseParams, estimate_tag_pose_normalized};
pub use render::{HeadbandRenderer, RenderParams, RenderedFrame, TagScene, VisibleTag};
pub use tag36h11::{
    TAG36H11_BORDER_WIDTH, TAG36H11_CODES, TAG36H11_TOTAL_WIDTH, tag36h11_code, tag36h11_modules,
};
