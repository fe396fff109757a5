//! The per-frame pipeline from a driver-camera image to a head pose: detection (in a region of
//! interest around the previous frame's headband when tracking; when there is none or the
//! headband is lost there, optionally a coarse search of the whole frame at a quad decimation,
//! refined at full resolution in a region around what it found, and a full-resolution search of
//! the whole frame when that is off or fails), with the detector's contrast threshold set above
//! each frame's noise; tag poses; and fusion.

use gazemap_geometry::PinholeCamera;

use crate::VisionError;
use crate::detect::{TagDetection, TagDetector};
use crate::fusion::{
    FusionParams, HeadPoseEstimate, HeadbandModel, TagObservation, ValidFusionParams, fuse,
    tag_weight,
};
use crate::image::{GrayImage, PixelRect};
use crate::pose::{TagPoseEstimator, TagPoseParams};

/// Where and how the pipeline searches a frame: region-of-interest tracking, the contrast
/// threshold from the frame's noise, and the coarse whole-frame search.
///
/// | name | default | range | purpose |
/// | --- | --- | --- | --- |
/// | `enabled` | `true` | — | search near the previous frame's headband first |
/// | `margin_factor` | `0.6` | ≥ 0 | the region is the box of the previous frame's headband tag corners grown by this fraction of its larger side on every side (room for head motion and for tags turning into view) |
/// | `min_margin_px` | `24` | ≥ 0 | … and by at least this many pixels |
/// | `noise_contrast` | `7.0` | ≥ 0 (0: off) | the detector's minimum local contrast is raised, per frame, to this many times the frame's noise σ ([`crate::noise_sigma`]): the range of 144 noise samples (the C library's 3×3 tiles of 4×4 pixels) stays below ≈ 6.5σ, so flat areas are not segmented into noise blobs. On the renderer sweep at noise σ 2, 4 and 6 this keeps every tag and pose and cuts the whole-frame search's CPU time 20–25× (`BENCHMARKS.md`) |
/// | `max_contrast` | `40` | 0–255 | … but to no more than this many gray levels (a tag's black–white step must exceed it: at 50 the low-contrast sweep lost tags) |
/// | `coarse_decimate` | `1.0` (off: at 2 the renderer sweep's p95 rotation error at 640×480 rose from within its 1.5° bar to 1.84°) | 1 (off), or > 1 | the whole frame is first searched at this quad decimation (with edge refinement), and the headband tags it finds give a region (grown as above) searched at full resolution; 1 searches the whole frame at full resolution directly |
///
/// The whole frame is searched when there is no previous headband (or `enabled` is off), or
/// when the region yields fewer headband tags than the fusion's `min_tags` or fewer than the
/// previous frame had minus one (a tag lost at the region's edge): coarsely first (when
/// `coarse_decimate` > 1), accepted when its full-resolution region holds `min_tags` headband
/// tags, else at full resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingParams {
    /// Use a region of interest.
    pub enabled: bool,
    /// Margin, fraction of the headband box's larger side.
    pub margin_factor: f64,
    /// Minimum margin, pixels.
    pub min_margin_px: f64,
    /// Quad decimation of the coarse whole-frame search (1: none).
    pub coarse_decimate: f32,
    /// The detector's minimum contrast as a multiple of the frame's noise σ (0: the detector's
    /// own setting only).
    pub noise_contrast: f64,
    /// Upper bound of the noise-derived contrast, gray levels.
    pub max_contrast: u8,
}

/// Every how many rows the frame's noise is sampled ([`crate::noise_sigma`]): 180 rows of a
/// 720-row frame, ≈ 0.2 ms.
const NOISE_ROW_STEP: u32 = 4;

impl Default for TrackingParams {
    fn default() -> Self {
        Self {
            enabled: true,
            margin_factor: 0.6,
            min_margin_px: 24.0,
            coarse_decimate: 1.0,
            noise_contrast: 7.0,
            max_contrast: 40,
        }
    }
}

/// Where the detector looked in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// The whole frame only.
    Full,
    /// The region only (enough tags there).
    Region(PixelRect),
    /// The region, then the whole frame (the headband was lost in the region).
    RegionThenFull(PixelRect),
    /// The whole frame coarsely, then at full resolution the region around what it found
    /// (after a lost `previous` region, if any).
    Coarse {
        /// The tracked region searched first, if any.
        previous: Option<PixelRect>,
        /// The full-resolution region around the coarse search's tags.
        region: PixelRect,
    },
}

/// What the pipeline found in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// The fused head pose (or a missing frame).
    pub estimate: HeadPoseEstimate,
    /// The detections of headband tags, in full-frame pixels.
    pub detections: Vec<TagDetection>,
    /// Tags whose pose could not be estimated, with the reason (their corners could not be
    /// undistorted, or were degenerate); they are left out of the fusion.
    pub rejected: Vec<(u32, String)>,
    /// Where the detector looked.
    pub search: Search,
}

/// From frames to head poses: a tag detector, the camera, the headband and the settings.
pub struct HeadPosePipeline<D: TagDetector> {
    detector: D,
    estimator: TagPoseEstimator,
    model: HeadbandModel,
    fusion: ValidFusionParams,
    tracking: TrackingParams,
    previous: Option<(PixelRect, usize)>,
}

impl<D: TagDetector> std::fmt::Debug for HeadPosePipeline<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HeadPosePipeline")
            .field("backend", &self.detector.backend())
            .field("fusion", &self.fusion)
            .field("tracking", &self.tracking)
            .finish_non_exhaustive()
    }
}

impl<D: TagDetector> HeadPosePipeline<D> {
    /// A pipeline for frames of `camera` showing `model`'s headband.
    ///
    /// # Errors
    ///
    /// The parameter checks of [`TagPoseParams`] and [`FusionParams`], and
    /// [`VisionError::InvalidParameter`] for negative tracking margins.
    pub fn new(
        detector: D,
        camera: PinholeCamera,
        model: HeadbandModel,
        pose: TagPoseParams,
        fusion: FusionParams,
        tracking: TrackingParams,
    ) -> Result<Self, VisionError> {
        let fusion = fusion.check()?;
        if !(tracking.coarse_decimate.is_finite() && tracking.coarse_decimate >= 1.0) {
            return Err(VisionError::InvalidParameter {
                name: "coarse_decimate",
                value: tracking.coarse_decimate.to_string(),
                reason: "must be ≥ 1 (1: no coarse search)".into(),
            });
        }
        for (name, value) in [
            ("margin_factor", tracking.margin_factor),
            ("min_margin_px", tracking.min_margin_px),
            ("noise_contrast", tracking.noise_contrast),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(VisionError::InvalidParameter {
                    name,
                    value: value.to_string(),
                    reason: "must be finite and ≥ 0".into(),
                });
            }
        }
        let estimator = TagPoseEstimator::new(camera, model.tag_size_m(), pose)?;
        Ok(Self {
            detector,
            estimator,
            model,
            fusion,
            tracking,
            previous: None,
        })
    }

    /// The headband model.
    pub fn model(&self) -> &HeadbandModel {
        &self.model
    }

    /// The detector.
    pub fn detector(&self) -> &D {
        &self.detector
    }

    /// Forgets the previous frame (the next frame is searched whole), e.g. at a cut.
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// Processes frame `index` (for messages).
    ///
    /// # Errors
    ///
    /// [`VisionError::FrameSizeMismatch`] when the image is not the camera's size, and the
    /// detector's errors. A frame without tags is not an error: its estimate is missing.
    pub fn process(&mut self, index: u64, image: &GrayImage) -> Result<FrameResult, VisionError> {
        let size = self.estimator.camera().image_size();
        if (image.width(), image.height()) != (size.width, size.height) {
            return Err(VisionError::FrameSizeMismatch {
                frame: index,
                width: image.width(),
                height: image.height(),
                expected_width: size.width,
                expected_height: size.height,
            });
        }
        if self.tracking.noise_contrast > 0.0 {
            let sigma = crate::image::noise_sigma(image, NOISE_ROW_STEP);
            let levels = (self.tracking.noise_contrast * sigma)
                .ceil()
                .min(f64::from(self.tracking.max_contrast));
            // In 0..=255 by the bound above.
            self.detector.set_min_contrast(levels as u8);
        }
        let needed = self.fusion.min_tags;
        let previous = self.previous.filter(|_| self.tracking.enabled);
        let tracked = match previous {
            Some((region, previous_count)) => {
                let found = self.headband_detections(image, region)?;
                (found.len() >= needed && found.len() + 1 >= previous_count)
                    .then_some((found, Search::Region(region)))
            }
            None => None,
        };
        let (detections, search) = match tracked {
            Some(t) => t,
            None => {
                let previous = previous.map(|p| p.0);
                match self.coarse_search(image, previous)? {
                    Some(c) => c,
                    None => (
                        self.headband_detections(image, PixelRect::full(image))?,
                        match previous {
                            Some(region) => Search::RegionThenFull(region),
                            None => Search::Full,
                        },
                    ),
                }
            }
        };
        let mut observations = Vec::with_capacity(detections.len());
        let mut rejected = Vec::new();
        for d in &detections {
            match self.estimator.estimate(d) {
                Ok(pose) => observations.push(TagObservation {
                    id: d.id,
                    weight: tag_weight(d, &pose),
                    pose,
                }),
                Err(e) => rejected.push((d.id, e.to_string())),
            }
        }
        let estimate = fuse(&self.model, &observations, &self.fusion)?;
        self.previous = self.next_region(&detections, image);
        Ok(FrameResult {
            estimate,
            detections,
            rejected,
            search,
        })
    }

    /// The coarse whole-frame search and its full-resolution region: `None` when it is off or
    /// the region does not hold `min_tags` headband tags.
    fn coarse_search(
        &mut self,
        image: &GrayImage,
        previous: Option<PixelRect>,
    ) -> Result<Option<(Vec<TagDetection>, Search)>, VisionError> {
        let factor = self.tracking.coarse_decimate;
        if factor <= 1.0 {
            return Ok(None);
        }
        let mut coarse =
            self.detector
                .detect_in_decimated(image, PixelRect::full(image), factor)?;
        coarse.retain(|d| self.model.head_from_tag(d.id).is_some());
        let Some((region, _)) = self.next_region(&coarse, image) else {
            return Ok(None);
        };
        let found = self.headband_detections(image, region)?;
        Ok(
            (found.len() >= self.fusion.min_tags && found.len() >= coarse.len())
                .then_some((found, Search::Coarse { previous, region })),
        )
    }

    fn headband_detections(
        &mut self,
        image: &GrayImage,
        region: PixelRect,
    ) -> Result<Vec<TagDetection>, VisionError> {
        let mut found = self.detector.detect_in(image, region)?;
        found.retain(|d| self.model.head_from_tag(d.id).is_some());
        Ok(found)
    }

    fn next_region(
        &self,
        detections: &[TagDetection],
        image: &GrayImage,
    ) -> Option<(PixelRect, usize)> {
        if detections.is_empty() {
            return None;
        }
        let corners = detections.iter().flat_map(|d| d.corners);
        let tight = PixelRect::around_points(corners, 0.0, image.width(), image.height())?;
        let side = f64::from(tight.width.max(tight.height));
        let margin = (self.tracking.margin_factor * side).max(self.tracking.min_margin_px);
        let region = PixelRect::around_points(
            detections.iter().flat_map(|d| d.corners),
            margin,
            image.width(),
            image.height(),
        )?;
        Some((region, detections.len()))
    }
}

/// The head-pose CSV row of a frame (`docs/formats.md`): the pose, the number of tags fused,
/// the residual, and `missing` when there is no pose. `target` is left empty (frames are
/// labelled by the study, not by the vision).
pub fn frame_record(
    driver: &str,
    phase: gazemap_formats::Phase,
    frame: u64,
    time_s: f64,
    estimate: &HeadPoseEstimate,
) -> gazemap_formats::FrameRecord {
    gazemap_formats::FrameRecord {
        driver: driver.to_owned(),
        phase,
        frame,
        time_s,
        target: None,
        pose: estimate
            .camera_from_head
            .as_ref()
            .map(gazemap_geometry::HeadPose::from_camera_from_head),
        tags_used: estimate.tags_used.len() as u32,
        residual: estimate.residual,
        calibration: false,
    }
}
