//! The model files on arbitrary bytes: the GP model (binary and JSON) and the gaze model of
//! `gazemap train`. A model or a decode error, never a panic or an unbounded allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazemap_gp::GpModel::from_bytes(data);
    let _ = gazemap_study::GazeModel::from_bytes(data);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = gazemap_gp::GpModel::from_json(text);
    }
});
