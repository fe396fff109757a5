//! The head-pose frames CSV reader on arbitrary bytes: every record is an item or a located
//! error, never a panic; the stream goes on after a malformed record.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(reader) = gazemap_formats::FramesReader::from_reader(Path::new("fuzz.csv"), data) {
        for item in reader {
            let _ = item.map(|r| r.is_missing());
        }
    }
});
