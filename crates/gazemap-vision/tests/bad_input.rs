//! Inputs the AprilTag C library would crash on are refused before they reach it (issue 17,
//! defect 3: segmentation faults on images 2 px high or smaller, `--decimate 300`, `--blur
//! 1000`), and the sizes just inside the limits still run. The limits were found by running the
//! bundled C 3.2.0 on random images (a segmentation fault at 2 rows, after decimation; an
//! out-of-bounds write when the blur kernel is wider than the image).

use gazemap_vision::{AprilTagDetector, DetectorParams, GrayImage, TagDetector, VisionError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn noise(width: u32, height: u32) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    GrayImage::from_fn(width, height, |_, _| image::Luma([rng.random::<u8>()]))
}

fn detect(params: DetectorParams, width: u32, height: u32) -> Result<usize, VisionError> {
    let mut detector = AprilTagDetector::new(params)?;
    detector.detect(&noise(width, height)).map(|d| d.len())
}

fn refused(result: Result<usize, VisionError>, name: &str) -> String {
    match result {
        Err(e @ VisionError::InvalidParameter { .. }) => {
            assert!(e.is_bad_input());
            let text = e.to_string();
            assert!(text.contains(name), "{text}");
            text
        }
        other => panic!("expected a refusal naming {name}, got {other:?}"),
    }
}

#[test]
fn images_too_small_for_the_detector_are_refused() {
    // 19×3 and 3×3: a heap read out of bounds (AddressSanitizer, the `image_detect` fuzz
    // target): the C library's 4×4 threshold tiles number 0 along a 3-pixel side.
    for (w, h) in [
        (1, 1),
        (2, 2),
        (100, 1),
        (100, 2),
        (2, 100),
        (3, 3),
        (19, 3),
        (3, 100),
    ] {
        let text = refused(detect(DetectorParams::default(), w, h), "image");
        assert!(text.contains("4×4"), "{text}");
    }
    for (w, h) in [(4, 4), (100, 4), (4, 100)] {
        detect(DetectorParams::default(), w, h).unwrap();
    }
}

#[test]
fn a_decimation_that_leaves_too_few_pixels_is_refused() {
    let at = |decimate| DetectorParams {
        decimate,
        ..DetectorParams::default()
    };
    // 480 rows: 1 + ⌊479/240⌋ = 2 rows (crashed), 1 + ⌊479/200⌋ = 3 rows (read out of
    // bounds), 1 + ⌊479/150⌋ = 4 rows (runs).
    let text = refused(detect(at(300.0), 640, 480), "image");
    assert!(text.contains("decimate less"), "{text}");
    refused(detect(at(240.0), 640, 480), "image");
    refused(detect(at(200.0), 640, 480), "image");
    detect(at(150.0), 640, 480).unwrap();
}

#[test]
fn a_blur_wider_than_the_image_is_refused() {
    let blur = |blur_sigma| DetectorParams {
        blur_sigma,
        ..DetectorParams::default()
    };
    let text = refused(detect(blur(1000.0), 640, 480), "blur_sigma");
    assert!(text.contains("at most 120"), "{text}");
    refused(detect(blur(-1000.0), 640, 480), "blur_sigma");
    refused(detect(blur(20.0), 100, 4), "blur_sigma");
    detect(blur(100.0), 640, 480).unwrap();
}
