//! Tag detection behind the [`TagDetector`] trait, with the AprilTag C library as the backend
//! ([`AprilTagDetector`], through the `apriltag` crate, which builds the C sources it bundles and
//! links them statically).
//!
//! A [`TagDetection`] follows AprilTag's own conventions, which are gazemap's
//! (`docs/conventions.md`, *AprilTag corners*): the corners `p0…p3` are the tag-frame points
//! `(−1, +1), (+1, +1), (+1, −1), (−1, −1)` (half tag sizes, `y` down in the printed tag) pushed
//! through the detection's homography, i.e. bottom-left, bottom-right, top-right, top-left of an
//! upright tag, counter-clockwise on screen; they are the outer corners of the black border; and
//! pixel coordinates have `(0, 0)` at the top-left corner of the top-left pixel.

use apriltag::{Detector, DetectorBuilder, Image, families::Tag36h11};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::VisionError;
use crate::image::{GrayImage, PixelRect};

/// One detected tag, in full-image pixel coordinates.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagDetection {
    /// The tag id in its family.
    pub id: u32,
    /// Number of bits corrected to decode it (0 = an exact code).
    pub hamming: u32,
    /// The decoder's decision margin: the average difference between the intensity of each data
    /// bit and the black/white threshold. Larger is more certain; the quality weight of fusion.
    pub decision_margin: f64,
    /// The tag's centre (the homography's image of the tag-frame origin), pixels.
    pub center: [f64; 2],
    /// The corners `p0…p3` in the order and convention of the module docs, pixels.
    pub corners: [[f64; 2]; 4],
    /// The homography from tag-frame points in half tag sizes, `(x, y, 1)`, to pixels
    /// (row-major, `H[2][2] = 1` as the C library normalizes it).
    pub homography: [[f64; 3]; 3],
}

impl TagDetection {
    /// The homography as a matrix.
    pub fn homography_matrix(&self) -> Matrix3<f64> {
        let h = &self.homography;
        Matrix3::new(
            h[0][0], h[0][1], h[0][2], h[1][0], h[1][1], h[1][2], h[2][0], h[2][1], h[2][2],
        )
    }

    /// The same detection moved by an integer pixel offset (a crop's origin): corners and centre
    /// shift by `(dx, dy)` and the homography is premultiplied by the translation.
    pub fn offset(mut self, dx: u32, dy: u32) -> Self {
        let (dx, dy) = (f64::from(dx), f64::from(dy));
        for corner in &mut self.corners {
            corner[0] += dx;
            corner[1] += dy;
        }
        self.center[0] += dx;
        self.center[1] += dy;
        let shift = Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0);
        let h = shift * self.homography_matrix();
        self.homography = [
            [h[(0, 0)], h[(0, 1)], h[(0, 2)]],
            [h[(1, 0)], h[(1, 1)], h[(1, 2)]],
            [h[(2, 0)], h[(2, 1)], h[(2, 2)]],
        ];
        self
    }

    /// The pixel the homography maps a tag-frame point `(x, y)` (half tag sizes) to.
    pub fn project(&self, x: f64, y: f64) -> [f64; 2] {
        let p = self.homography_matrix() * Vector3::new(x, y, 1.0);
        [p.x / p.z, p.y / p.z]
    }

    /// Side length of the tag in the image: the square root of the area of its corner
    /// quadrilateral, pixels.
    pub fn side_px(&self) -> f64 {
        let c = &self.corners;
        let mut twice_area = 0.0;
        for i in 0..4 {
            let j = (i + 1) % 4;
            twice_area += c[i][0] * c[j][1] - c[j][0] * c[i][1];
        }
        (0.5 * twice_area.abs()).sqrt()
    }
}

/// A tag detector: finds tags in a grayscale image, or in a rectangle of it.
///
/// Implementations return detections in full-image coordinates, sorted by id and then by
/// centre (`u`, then `v`), so results do not depend on the backend's thread scheduling.
pub trait TagDetector {
    /// A short name of the backend, for reports ("apriltag-c 3.2.0").
    fn backend(&self) -> &'static str;

    /// Detects tags inside `region` (which must fit in the image); a tag is found only if it
    /// lies wholly inside the region.
    ///
    /// # Errors
    ///
    /// [`VisionError::InvalidParameter`] for a region outside the image;
    /// [`VisionError::Detector`] when the backend fails.
    fn detect_in(
        &mut self,
        image: &GrayImage,
        region: PixelRect,
    ) -> Result<Vec<TagDetection>, VisionError>;

    /// Detects tags in the whole image.
    ///
    /// # Errors
    ///
    /// As [`TagDetector::detect_in`].
    fn detect(&mut self, image: &GrayImage) -> Result<Vec<TagDetection>, VisionError> {
        self.detect_in(image, PixelRect::full(image))
    }

    /// Detects tags inside `region` with quad detection on the image shrunk by `decimate`
    /// (a coarse, faster search; decoding stays at full resolution). The default ignores the
    /// factor and searches as [`TagDetector::detect_in`].
    ///
    /// # Errors
    ///
    /// As [`TagDetector::detect_in`].
    fn detect_in_decimated(
        &mut self,
        image: &GrayImage,
        region: PixelRect,
        decimate: f32,
    ) -> Result<Vec<TagDetection>, VisionError> {
        let _ = decimate;
        self.detect_in(image, region)
    }

    /// Raises the minimum local contrast (gray levels) that the quad search segments to
    /// `gray_levels` for the following calls, or lowers it back to no less than the
    /// detector's own setting (the pipeline sets it above each frame's noise). The default
    /// ignores it.
    fn set_min_contrast(&mut self, gray_levels: u8) {
        let _ = gray_levels;
    }
}

/// Settings of the AprilTag detector.
///
/// | name | default | range | purpose |
/// | --- | --- | --- | --- |
/// | `max_hamming` | `2` | 0–3 | bits the decoder may correct; more finds damaged tags but costs memory (the 3-bit table of tag36h11 is ~40 MB) and raises false positives |
/// | `decimate` | `1.0` | ≥ 1 | quad detection on an image shrunk by this factor (decoding stays at full resolution): faster, but loses small tags, which is what a headband shows at extreme rotations |
/// | `blur_sigma` | `0.0` | finite | Gaussian blur (σ, px) of the segmentation image; > 0 helps very noisy images, < 0 sharpens |
/// | `refine_edges` | `false` | — | snap the quad edges to strong gradients; worth it with `decimate` > 1, but at decimation 1 the bundled C 3.2.0 moves exact corners by 0.1–0.2 px (measured on the synthetic test image), so it is off by default |
/// | `decode_sharpening` | `0.25` | ≥ 0 | sharpening of the sampled bits; helps small tags |
/// | `threads` | `1` | 1–64 | threads the C library uses inside one detection |
/// | `min_decision_margin` | `0.0` | ≥ 0 | drop detections whose decision margin is lower (0 keeps all) |
/// | `min_white_black_diff` | `5` | 0–255 | the C library's `qtp.min_white_black_diff`: a 4×4 tile whose 3×3-tile neighbourhood spans fewer gray levels is left out of the segmentation. At the upstream 5, sensor noise of σ ≈ 2 gray levels alone spans more, so every flat area is segmented into noise blobs that the quad fit then rejects one by one (most of the time of a whole-frame search); a printed tag's black–white step is far larger |
/// | `min_cluster_pixels` | `5` | ≥ 1 | the C library's `qtp.min_cluster_pixels`: boundary clusters with fewer points (in the segmentation image, i.e. after decimation) are not fitted as quads; a tag of side `s` segmentation pixels gives a cluster of about `8s` points ([`DetectorParams::min_cluster_pixels_for_side`]) |
///
/// The defaults are the settings of the upstream AprilTag regression test
/// ([`DetectorParams::upstream_test`]): `max_hamming 2, decimate 1, blur 0, refine_edges false,
/// sharpening 0.25, threads 1`, and the C library's own quad thresholds (`min_white_black_diff
/// 5, min_cluster_pixels 5`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorParams {
    /// Maximum corrected bits (see the table).
    pub max_hamming: u32,
    /// Quad decimation factor.
    pub decimate: f32,
    /// Segmentation blur σ, pixels.
    pub blur_sigma: f32,
    /// Edge refinement.
    pub refine_edges: bool,
    /// Decode sharpening.
    pub decode_sharpening: f64,
    /// Threads inside the C library.
    pub threads: u32,
    /// Minimum decision margin kept.
    pub min_decision_margin: f64,
    /// Minimum local contrast segmented, gray levels.
    pub min_white_black_diff: u8,
    /// Minimum boundary points of a quad candidate, segmentation pixels.
    pub min_cluster_pixels: u32,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self {
            max_hamming: 2,
            decimate: 1.0,
            blur_sigma: 0.0,
            refine_edges: false,
            decode_sharpening: 0.25,
            threads: 1,
            min_decision_margin: 0.0,
            min_white_black_diff: 5,
            min_cluster_pixels: 5,
        }
    }
}

impl DetectorParams {
    /// The settings of the upstream `test_detection.c` (which are the defaults).
    pub fn upstream_test() -> Self {
        Self {
            max_hamming: 2,
            decimate: 1.0,
            blur_sigma: 0.0,
            refine_edges: false,
            decode_sharpening: 0.25,
            threads: 1,
            min_decision_margin: 0.0,
            min_white_black_diff: 5,
            min_cluster_pixels: 5,
        }
    }

    /// The `min_cluster_pixels` that keeps every tag whose side is at least `side_px` pixels of
    /// the full-resolution image at quad decimation `decimate`: half the ≈ 8 boundary points
    /// per side pixel that the C library's clustering gathers around a tag (two per boundary
    /// pixel, on both sides of the black border's outer edge), so foreshortening to half the
    /// side along one axis still passes. At least the upstream 5.
    pub fn min_cluster_pixels_for_side(side_px: f64, decimate: f32) -> u32 {
        let side = side_px / f64::from(decimate.max(1.0));
        if side.is_finite() {
            ((4.0 * side).floor() as u32).max(5)
        } else {
            5
        }
    }

    /// Checks the ranges of the table.
    ///
    /// # Errors
    ///
    /// [`VisionError::InvalidParameter`] naming the parameter.
    pub fn check(&self) -> Result<(), VisionError> {
        let invalid = |name: &'static str, value: String, reason: &str| {
            Err(VisionError::InvalidParameter {
                name,
                value,
                reason: reason.to_owned(),
            })
        };
        if self.max_hamming > 3 {
            return invalid("max_hamming", self.max_hamming.to_string(), "must be 0..=3");
        }
        if !(self.decimate.is_finite() && self.decimate >= 1.0) {
            return invalid(
                "decimate",
                self.decimate.to_string(),
                "must be a finite number ≥ 1",
            );
        }
        if !self.blur_sigma.is_finite() {
            return invalid("blur_sigma", self.blur_sigma.to_string(), "must be finite");
        }
        if !(self.decode_sharpening.is_finite() && self.decode_sharpening >= 0.0) {
            return invalid(
                "decode_sharpening",
                self.decode_sharpening.to_string(),
                "must be finite and ≥ 0",
            );
        }
        if self.min_cluster_pixels == 0 {
            return invalid("min_cluster_pixels", "0".into(), "must be at least 1");
        }
        if !(1..=64).contains(&self.threads) {
            return invalid("threads", self.threads.to_string(), "must be 1..=64");
        }
        if !(self.min_decision_margin.is_finite() && self.min_decision_margin >= 0.0) {
            return invalid(
                "min_decision_margin",
                self.min_decision_margin.to_string(),
                "must be finite and ≥ 0",
            );
        }
        Ok(())
    }
}

/// The AprilTag C library's detector for tag36h11 (the `apriltag` crate 0.4, which bundles
/// and statically links the C library 3.2.0).
///
/// The C detector is not thread-safe, so this type is neither `Send` nor `Sync`: make one per
/// thread. Each detector keeps its image buffer between calls, so detecting a stream of
/// same-sized frames allocates nothing.
pub struct AprilTagDetector {
    detector: Detector,
    params: DetectorParams,
    buffer: Option<Image>,
    /// The `min_white_black_diff` in effect (≥ the params'; see [`TagDetector::set_min_contrast`]).
    contrast: u8,
}

impl std::fmt::Debug for AprilTagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AprilTagDetector")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl AprilTagDetector {
    /// A tag36h11 detector with checked settings.
    ///
    /// # Errors
    ///
    /// [`DetectorParams::check`]'s, and [`VisionError::Detector`] when the C library cannot
    /// create the detector.
    pub fn new(params: DetectorParams) -> Result<Self, VisionError> {
        params.check()?;
        let mut detector = DetectorBuilder::new()
            .add_family_bits(Tag36h11::default(), params.max_hamming as usize)
            .build()
            .map_err(|e| VisionError::Detector {
                reason: e.to_string(),
            })?;
        detector.set_decimation(params.decimate);
        detector.set_sigma(params.blur_sigma);
        detector.set_refine_edges(params.refine_edges);
        detector.set_shapening(params.decode_sharpening);
        detector.set_thresholds(quad_thresholds(&params));
        // `threads` ≤ 64 was checked.
        detector.set_thread_number(params.threads as u8);
        Ok(Self {
            detector,
            params,
            buffer: None,
            contrast: params.min_white_black_diff,
        })
    }

    /// The settings.
    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// The minimum local contrast in effect, gray levels: the settings' `min_white_black_diff`
    /// or what [`TagDetector::set_min_contrast`] raised it to.
    pub fn min_contrast(&self) -> u8 {
        self.contrast
    }

    /// The C image buffer for a `width × height` region, reused when the size is unchanged.
    fn buffer(&mut self, width: u32, height: u32) -> Result<&mut Image, VisionError> {
        let reusable = self
            .buffer
            .as_ref()
            .is_some_and(|b| b.width() == width as usize && b.height() == height as usize);
        if !reusable {
            let image = Image::zeros_with_alignment(
                width as usize,
                height as usize,
                apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
            )
            .map_err(|e| VisionError::Detector {
                reason: e.to_string(),
            })?;
            self.buffer = Some(image);
        }
        Ok(self.buffer.as_mut().expect("buffer was just set"))
    }
}

impl TagDetector for AprilTagDetector {
    fn backend(&self) -> &'static str {
        "apriltag-c 3.2.0 (apriltag crate 0.4)"
    }

    fn detect_in(
        &mut self,
        image: &GrayImage,
        region: PixelRect,
    ) -> Result<Vec<TagDetection>, VisionError> {
        if !region.fits(image.width(), image.height()) || region.area() == 0 {
            return Err(VisionError::InvalidParameter {
                name: "region",
                value: format!("{region:?}"),
                reason: format!(
                    "must be a non-empty rectangle inside the {}×{} image",
                    image.width(),
                    image.height()
                ),
            });
        }
        check_c_limits(&self.params, region.width, region.height)?;
        let full_width = image.width() as usize;
        let src = image.as_raw();
        let buffer = self.buffer(region.width, region.height)?;
        let stride = buffer.stride();
        let width = region.width as usize;
        let dst = buffer.as_slice_mut();
        for row in 0..region.height as usize {
            let from = (region.y as usize + row) * full_width + region.x as usize;
            dst[row * stride..row * stride + width].copy_from_slice(&src[from..from + width]);
        }
        let raw = {
            let buffer = self.buffer.as_ref().expect("buffer was just set");
            self.detector.detect(buffer)
        };
        let mut detections: Vec<TagDetection> = raw
            .iter()
            .filter(|d| f64::from(d.decision_margin()) >= self.params.min_decision_margin)
            .map(|d| {
                let h = d.homography().data();
                TagDetection {
                    id: d.id() as u32,
                    hamming: d.hamming() as u32,
                    decision_margin: f64::from(d.decision_margin()),
                    center: d.center(),
                    corners: d.corners(),
                    homography: [[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], h[8]]],
                }
                .offset(region.x, region.y)
            })
            .collect();
        sort_detections(&mut detections);
        Ok(detections)
    }

    /// The C library's quad decimation at `decimate` (at least the detector's own) with edge
    /// refinement (which recovers the corners' accuracy the decimation loses), for this call.
    fn detect_in_decimated(
        &mut self,
        image: &GrayImage,
        region: PixelRect,
        decimate: f32,
    ) -> Result<Vec<TagDetection>, VisionError> {
        let own = self.params;
        let coarse = DetectorParams {
            decimate: decimate.max(own.decimate),
            refine_edges: true,
            ..own
        };
        coarse.check()?;
        self.detector.set_decimation(coarse.decimate);
        self.detector.set_refine_edges(true);
        self.params = coarse;
        let found = self.detect_in(image, region);
        self.detector.set_decimation(own.decimate);
        self.detector.set_refine_edges(own.refine_edges);
        self.params = own;
        found
    }

    fn set_min_contrast(&mut self, gray_levels: u8) {
        let contrast = gray_levels.max(self.params.min_white_black_diff);
        if contrast != self.contrast {
            self.contrast = contrast;
            self.detector
                .set_thresholds(quad_thresholds(&DetectorParams {
                    min_white_black_diff: contrast,
                    ..self.params
                }));
        }
    }
}

/// The C library's quad thresholds for `params`: its own defaults (`apriltag_detector_create`
/// of 3.2.0: `max_nmaxima` 10, `critical_rad` 0, `cos_critical_rad` cos 10°, `max_line_fit_mse`
/// 10, `deglitch` off) except the two of [`DetectorParams`].
///
/// apriltag 0.4 writes `min_opposite_angle.as_radians()` into `cos_critical_rad` unconverted
/// (`QuadThresholds::to_c_params`), so the cosine is passed as that angle's radians to keep the
/// C default.
fn quad_thresholds(params: &DetectorParams) -> apriltag::detector::QuadThresholds {
    use measurements::Angle;
    apriltag::detector::QuadThresholds {
        min_cluster_pixels: params.min_cluster_pixels,
        max_maxima_number: 10,
        min_angle: Angle::from_radians(0.0),
        min_opposite_angle: Angle::from_radians(10f64.to_radians().cos()),
        max_mse: noisy_float::types::r32(10.0),
        min_white_black_diff: params.min_white_black_diff,
        deglitch: false,
    }
}

/// The size of the image the C library segments at decimation `decimate`, as its
/// `image_u8_decimate` computes it (3.2.0): `⌊2w/3⌋` at 1.5, else `1 + ⌊(w − 1)/⌊d⌋⌋`.
fn decimated_len(len: u32, decimate: f32) -> u32 {
    if decimate <= 1.0 {
        len
    } else if decimate == 1.5 {
        len / 3 * 2
    } else {
        1 + (len.saturating_sub(1)) / (decimate as u32)
    }
}

/// Refuses what the C library would crash on or read out of bounds for (measured on the
/// bundled 3.2.0; `issue 17` regression tests in `tests/bad_input.rs`): a segmentation image
/// less than 4 pixels high or wide, after decimation (a segmentation fault for 2 rows or fewer;
/// for 3, a heap read out of bounds in `threshold`, whose 4×4 tiles then number 0 in that
/// direction: found by the `image_detect` fuzz target under AddressSanitizer on a 19×3 image),
/// and a segmentation blur whose kernel (`4|σ|` pixels, made odd) does not fit in it (its 1-D
/// convolution then writes before the row it convolves).
fn check_c_limits(params: &DetectorParams, width: u32, height: u32) -> Result<(), VisionError> {
    let (w, h) = (
        decimated_len(width, params.decimate),
        decimated_len(height, params.decimate),
    );
    if w < 4 || h < 4 {
        return Err(VisionError::InvalidParameter {
            name: "image",
            value: format!("{width}×{height}"),
            reason: if params.decimate > 1.0 {
                format!(
                    "decimation {} leaves {w}×{h} pixels; the detector needs at least 4×4: \
                     decimate less",
                    params.decimate
                )
            } else {
                "the detector needs an image of at least 4×4 pixels".to_owned()
            },
        });
    }
    let kernel = ((4.0 * params.blur_sigma.abs()) as u32) | 1;
    if kernel > 1 && kernel > w.min(h) {
        return Err(VisionError::InvalidParameter {
            name: "blur_sigma",
            value: params.blur_sigma.to_string(),
            reason: format!(
                "its kernel ({kernel} px) does not fit in the {w}×{h} segmentation image: \
                 |σ| must be at most {:.2}",
                (w.min(h) as f32) / 4.0
            ),
        });
    }
    Ok(())
}

/// Sorts by id, then by centre `u`, then `v`.
pub(crate) fn sort_detections(detections: &mut [TagDetection]) {
    detections.sort_by(|a, b| {
        a.id.cmp(&b.id)
            .then(a.center[0].total_cmp(&b.center[0]))
            .then(a.center[1].total_cmp(&b.center[1]))
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_out_of_range_are_named() {
        let bad = DetectorParams {
            decimate: 0.5,
            ..DetectorParams::default()
        };
        let err = bad.check().unwrap_err();
        assert!(err.to_string().contains("decimate = 0.5"), "{err}");
        let bad = DetectorParams {
            threads: 0,
            ..DetectorParams::default()
        };
        assert!(matches!(
            bad.check(),
            Err(VisionError::InvalidParameter {
                name: "threads",
                ..
            })
        ));
        assert!(
            AprilTagDetector::new(DetectorParams {
                max_hamming: 4,
                ..DetectorParams::default()
            })
            .is_err()
        );
    }

    #[test]
    fn an_offset_detection_stays_consistent_with_its_homography() {
        let d = TagDetection {
            id: 3,
            hamming: 0,
            decision_margin: 50.0,
            center: [10.0, 20.0],
            corners: [[5.0, 25.0], [15.0, 25.0], [15.0, 15.0], [5.0, 15.0]],
            homography: [[5.0, 0.0, 10.0], [0.0, 5.0, 20.0], [0.0, 0.0, 1.0]],
        };
        let moved = d.offset(100, 7);
        assert_eq!(moved.corners[0], [105.0, 32.0]);
        for (corner, (x, y)) in
            moved
                .corners
                .iter()
                .zip([(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)])
        {
            let p = moved.project(x, y);
            assert!((p[0] - corner[0]).abs() < 1e-12 && (p[1] - corner[1]).abs() < 1e-12);
        }
        assert!((moved.side_px() - 10.0).abs() < 1e-12);
    }

    #[test]
    fn a_region_outside_the_image_is_refused() {
        let mut detector = AprilTagDetector::new(DetectorParams::default()).unwrap();
        let image = GrayImage::new(64, 48);
        let err = detector
            .detect_in(
                &image,
                PixelRect {
                    x: 40,
                    y: 0,
                    width: 30,
                    height: 10,
                },
            )
            .unwrap_err();
        assert!(err.to_string().contains("inside the 64×48 image"), "{err}");
        assert!(detector.detect(&image).unwrap().is_empty());
    }
}
