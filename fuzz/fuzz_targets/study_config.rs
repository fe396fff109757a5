//! The simulator's study file (TOML) on arbitrary text: a checked configuration or an error
//! naming the key, never a panic; a configuration that parses is within the frame bound.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = gazemap_study::Config::from_toml_str(text, "fuzz.toml") {
        assert!(config.estimated_frames() <= 20_000_000.0);
    }
});
