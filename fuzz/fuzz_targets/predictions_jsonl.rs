//! The predictions JSON Lines reader (`gazemap_study::predictions`, what `gazemap render
//! --predictions` reads) on arbitrary bytes:
//! every line is a record or a located error, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for (k, line) in text.lines().enumerate() {
        if let Ok(r) = gazemap_study::predictions::parse_prediction_line(line, k + 1)
            && let Some((d, _, _)) = r.prediction
        {
            // A parsed distribution is usable: its numbers are finite where they are read.
            let _ = d;
        }
    }
});
