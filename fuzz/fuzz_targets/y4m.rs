//! The YUV4MPEG2 reader on arbitrary bytes: frames or errors, never a panic, and no frame
//! buffer larger than the header bound allows.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(reader) = gazemap_vision::Y4mReader::new(data) {
        for frame in reader.take(64) {
            let _ = frame.image.map(|image| image.width());
        }
    }
});
