//! The image path into the AprilTag C library: decode arbitrary bytes (PNG, JPEG, PNM), and
//! detect tags in what decodes (bounded to 256×256 pixels so that an execution stays short),
//! with one of 16 decimation and blur settings taken from the input's first byte. Nothing reaching the FFI
//! may crash. One detector per setting is kept (the `apriltag` crate leaks its family struct,
//! 72 bytes, once per detector created: a known upstream leak, so leak detection is off for
//! this target, see RELIABILITY.md).
#![no_main]
use gazemap_vision::{AprilTagDetector, DetectorParams, TagDetector};
use libfuzzer_sys::fuzz_target;
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::Path;

thread_local! {
    static DETECTORS: RefCell<HashMap<u8, Option<AprilTagDetector>>> = RefCell::new(HashMap::new());
}

fuzz_target!(|data: &[u8]| {
    let Some((&knobs, bytes)) = data.split_first() else {
        return;
    };
    let Ok(image) = gazemap_vision::decode_image(Path::new("fuzz.img"), bytes) else {
        return;
    };
    if image.width() > 256 || image.height() > 256 {
        return;
    }
    // 16 settings (decimation 1, 2, 3 or 8; blur −2, 0, 0.8 or 6), so that the detectors kept
    // (each holds its tag family's decode table, a few MB) stay within the memory limit.
    let knobs = knobs & 0x33;
    DETECTORS.with(|d| {
        let mut d = d.borrow_mut();
        let detector = d.entry(knobs).or_insert_with(|| {
            AprilTagDetector::new(DetectorParams {
                decimate: [1.0, 2.0, 3.0, 8.0][usize::from(knobs & 0x03)],
                blur_sigma: [-2.0, 0.0, 0.8, 6.0][usize::from(knobs >> 4)],
                ..DetectorParams::default()
            })
            .ok()
        });
        if let Some(detector) = detector {
            let _ = detector.detect(&image);
        }
    });
});
