//! Shared helpers: the one closeness assertion, seeded configurations, the default study
//! simulated once per test run, and the parked frames of a recording.

use std::sync::OnceLock;

use gazemap_formats::{FrameRecord, Phase};
use gazemap_study::{Config, SimulatedStudy, simulate};

/// Asserts `|actual − expected| ≤ tolerance`, showing both values and what they are.
#[track_caller]
pub fn assert_close(what: &str, actual: f64, expected: f64, tolerance: f64) {
    assert!(
        (actual - expected).abs() <= tolerance,
        "{what}: expected {expected} ± {tolerance}, got {actual} (off by {})",
        (actual - expected).abs()
    );
}

/// The default study (seeded by its config), simulated once.
pub fn default_study() -> &'static SimulatedStudy {
    static STUDY: OnceLock<SimulatedStudy> = OnceLock::new();
    STUDY.get_or_init(|| simulate(&Config::default()).expect("the default study simulates"))
}

/// A configuration from TOML laid over the default.
pub fn config(toml: &str) -> Config {
    Config::from_toml_str(toml, "test").expect("test config is valid")
}

/// The default study without any noise, offset or sway: the measured pose is the true pose.
pub const NOISE_FREE: &str = r#"
[measurement]
headband_rotation_sd_deg = 0.0
headband_translation_sd_mm = 0.0
rotation_noise_deg = 0.0
translation_noise_mm = { x = 0.0, y = 0.0, z = 0.0 }
drop_rate = 0.0
min_tags = 0
[phases.parked]
sway = { rotation_sd_deg = 0.0, translation_sd_mm = 0.0, time_constant_s = 1.0 }
[phases.driving]
sway = { rotation_sd_deg = 0.0, translation_sd_mm = 0.0, time_constant_s = 1.0 }
vibration = { rotation_sd_deg = 0.0, translation_sd_mm = 0.0, time_constant_s = 0.05 }
"#;

/// The parked frames of a recording.
pub fn parked_frames(records: &[FrameRecord]) -> Vec<FrameRecord> {
    records
        .iter()
        .filter(|r| r.phase == Phase::Parked)
        .cloned()
        .collect()
}
