//! What the zone-mass tests share: the Eq. 1 frames they draw, head positions of the
//! simulated drivers, the model angles of a camera direction and Gaussians around them.

#![allow(dead_code)]

use gazemap_attention::AngleGaussian;
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The strongly anisotropic Eq. 1 frame (σ of the head's x, y, z in metres, as the study's
/// drivers have them).
pub const ANISOTROPIC: [f64; 3] = [0.02, 0.01, 0.03];

/// The model-space angles (θ, φ) of a camera-frame direction under `frame`.
pub fn model_angles(dir: Vector3<f64>, frame: &TargetFrame) -> (f64, f64) {
    let m = match frame {
        TargetFrame::Camera => dir,
        TargetFrame::Rotated(r) => r.inverse() * dir,
        TargetFrame::Scaled(s) => dir.component_div(s).normalize(),
    };
    ((-m.x).atan2(-m.z), m.y.clamp(-1.0, 1.0).asin())
}

/// A head position of the simulated drivers (driver-camera frame, metres).
pub fn random_head(rng: &mut ChaCha8Rng) -> Point3<f64> {
    Point3::new(
        rng.random_range(-0.05..0.05),
        rng.random_range(0.0..0.1),
        rng.random_range(0.65..0.85),
    )
}

/// The four kinds of frame in turn: the camera, a rotated mean-head frame, a mild and a
/// strongly anisotropic Eq. 1 scaling.
pub fn frame_of(case: usize, rng: &mut ChaCha8Rng) -> TargetFrame {
    match case % 4 {
        0 => TargetFrame::Camera,
        1 => TargetFrame::Rotated(Rotation3::from_euler_angles(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.1..0.1),
        )),
        2 => TargetFrame::Scaled(Vector3::new(0.45, 0.2, 0.25)),
        _ => TargetFrame::Scaled(Vector3::from(ANISOTROPIC)),
    }
}

/// A random Gaussian around the model angles `(θ, φ)`: the mean within `spread_deg` of them
/// (φ kept within ±1.5 rad), σ 2°–13°, ρ up to ±0.6 in every other case.
pub fn gaussian_near(
    (t, p): (f64, f64),
    spread_deg: f64,
    case: usize,
    rng: &mut ChaCha8Rng,
) -> AngleGaussian {
    AngleGaussian {
        dist: GazeDistribution {
            theta: t + rng.random_range(-spread_deg..spread_deg).to_radians(),
            phi: (p + rng.random_range(-spread_deg..spread_deg).to_radians()).clamp(-1.5, 1.5),
            sd_theta: rng.random_range(2f64..13.0).to_radians(),
            sd_phi: rng.random_range(2f64..13.0).to_radians(),
        },
        rho: if case % 2 == 1 {
            rng.random_range(-0.6..0.6)
        } else {
            0.0
        },
    }
}
