//! What the head-pose examples share (included with `mod support;`; not an example itself):
//! a seeded uniform generator, the random and the continuous head poses at the study's
//! distances, the rendering of a pose sequence and CPU time from `/proc`.

// Each example uses a part of this module; the rest is dead code to it.
#![allow(dead_code)]

use gazemap_geometry::{EulerAngles, HeadPose};
use gazemap_vision::{GrayImage, HeadbandRenderer};
use nalgebra::Vector3;

/// A seeded uniform number in [0, 1) (SplitMix64), to keep the examples free of dependencies.
pub fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) as f64 / (u64::MAX as f64 + 1.0)
}

/// `frames` random head poses at the study's distances (seed 15): yaw ±80°, pitch ±25°, roll
/// ±15°, 0.55–0.85 m from the camera.
pub fn random_poses(frames: usize) -> Vec<HeadPose> {
    let mut state = 15u64;
    (0..frames)
        .map(|_| {
            let mut u = || 2.0 * uniform(&mut state) - 1.0;
            HeadPose::new(
                Vector3::new(0.04 * u(), 0.03 * u(), 0.7 + 0.15 * u()),
                EulerAngles::from_degrees(25.0 * u(), 80.0 * u(), 15.0 * u()),
            )
        })
        .collect()
}

/// `frames` poses of a driver looking around, continuous from frame to frame: yaw sweeps ±80°
/// twice, pitch ±25°, roll ±15°, 0.55–0.85 m from the camera.
pub fn continuous_poses(frames: usize) -> Vec<HeadPose> {
    (0..frames)
        .map(|k| {
            let s = k as f64 / frames as f64 * std::f64::consts::TAU;
            HeadPose::new(
                Vector3::new(
                    0.04 * s.sin(),
                    0.03 * (2.0 * s).cos(),
                    0.7 + 0.15 * (0.5 * s).sin(),
                ),
                EulerAngles::from_degrees(
                    25.0 * (3.0 * s).sin(),
                    80.0 * (2.0 * s).sin(),
                    15.0 * s.cos(),
                ),
            )
        })
        .collect()
}

/// Renders each pose, frame k with the noise seed `seed + k`.
pub fn render_frames(
    renderer: &HeadbandRenderer,
    truths: &[HeadPose],
    seed: u64,
) -> Vec<GrayImage> {
    truths
        .iter()
        .enumerate()
        .map(|(k, t)| {
            renderer
                .render(&t.camera_from_head(), seed + k as u64)
                .image
        })
        .collect()
}

/// CPU time (user + system) so far, seconds, from a Linux `stat` file (`/proc/self/stat` for
/// the process, `/proc/thread-self/stat` for the calling thread; fields 14 and 15, in clock
/// ticks of 1/100 s); 0 where the file does not exist.
pub fn cpu_seconds(stat_path: &str) -> f64 {
    let Ok(stat) = std::fs::read_to_string(stat_path) else {
        return 0.0;
    };
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // After the command name, field 3 (state) is index 0, so utime (14) is 11 and stime 12.
    (ticks(11) + ticks(12)) / 100.0
}
