//! The predicted gaze distribution as a density over directions in the driver-camera frame C.
//!
//! The model predicts, per frame, independent Gaussians on the angles of its own angle space
//! (θ_m, φ_m) (`gazemap_study::model::TargetFrame`: C itself, the driver's mean head frame, or
//! the paper's Eq. 1 scaling `d_m ∝ S⁻¹ d_C`, `S = diag(σx, σy, σz)`). A direction `d` of C has
//! model direction `u = M⁻¹ d / |M⁻¹ d|` (`M = I`, `R`, or `S`), model angles
//! `θ_m = atan2(−u_x, −u_z)`, `φ_m = atan2(u_y, √(u_x² + u_z²))`, and density per steradian of C
//!
//! ```text
//! f_C(d) = N(θ_m; μθ, σθ²) · N(φ_m; μφ, σφ²) / (cos φ_m · J(u))
//! ```
//!
//! where `cos φ_m dθ_m dφ_m` is the solid angle in model space and `J = dΩ_C / dΩ_m` the area
//! factor of the map (1 for rotations; `det S / |S u|³ = det S · |S⁻¹ d|³` for the scaling, the
//! factor `TargetFrame::area_factor` integrates). θ differences are wrapped into (−π, π].

use gazemap_geometry::GazeAngles;
use gazemap_study::model::TargetFrame;
use gazemap_study::region::wrap_angle;
use gazemap_study::{ConfidenceRegion, GazeDistribution, RegionKind, StudyError};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

/// A frame's gaze density over directions of C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionDensity {
    distribution: GazeDistribution,
    frame: TargetFrame,
    /// `M⁻¹`: C directions to (unnormalized) model directions.
    camera_to_model: Matrix3<f64>,
    /// `det S` for the scaling (1 otherwise).
    det: f64,
    /// Whether the area factor is 1.
    area_preserving: bool,
    /// `−ln(2π σθ σφ)`.
    log_norm: f64,
    inv_sd: (f64, f64),
}

impl DirectionDensity {
    /// The density of a prediction in its model space `frame`.
    pub fn new(distribution: GazeDistribution, frame: TargetFrame) -> Self {
        let (camera_to_model, det) = match frame {
            TargetFrame::Camera => (Matrix3::identity(), 1.0),
            TargetFrame::Rotated(r) => (r.matrix().transpose(), 1.0),
            TargetFrame::Scaled(s) => (
                Matrix3::from_diagonal(&Vector3::new(1.0 / s.x, 1.0 / s.y, 1.0 / s.z)),
                s.x * s.y * s.z,
            ),
        };
        Self {
            distribution,
            frame,
            camera_to_model,
            det,
            area_preserving: frame.preserves_area(),
            log_norm: -(2.0 * PI * distribution.sd_theta * distribution.sd_phi).ln(),
            inv_sd: (1.0 / distribution.sd_theta, 1.0 / distribution.sd_phi),
        }
    }

    /// The predicted distribution (model space).
    pub fn distribution(&self) -> &GazeDistribution {
        &self.distribution
    }

    /// The model space.
    pub fn frame(&self) -> &TargetFrame {
        &self.frame
    }

    /// The model angles of a direction of C (any length > 0) and `|M⁻¹ d|/|d|`.
    #[inline]
    pub fn model_angles(&self, d: &Vector3<f64>) -> (f64, f64, f64) {
        let u = self.camera_to_model * d;
        let n = u.norm() / d.norm();
        let h = u.x.hypot(u.z);
        ((-u.x).atan2(-u.z), u.y.atan2(h), n)
    }

    /// `dθ² + dφ²` of a direction of C.
    #[inline]
    pub fn mahalanobis2(&self, d: &Vector3<f64>) -> f64 {
        let (t, p, _) = self.model_angles(d);
        let dt = wrap_angle(t - self.distribution.theta) * self.inv_sd.0;
        let dp = (p - self.distribution.phi) * self.inv_sd.1;
        dt * dt + dp * dp
    }

    /// The density per steradian of C at the unit direction `d` (see the module
    /// documentation), and its `dθ² + dφ²`.
    #[inline]
    pub fn per_steradian(&self, d: &Vector3<f64>) -> (f64, f64) {
        let u = self.camera_to_model * d;
        let n2 = u.norm_squared();
        let h = u.x.hypot(u.z);
        let theta = (-u.x).atan2(-u.z);
        let phi = u.y.atan2(h);
        let dt = wrap_angle(theta - self.distribution.theta) * self.inv_sd.0;
        let dp = (phi - self.distribution.phi) * self.inv_sd.1;
        let m2 = dt * dt + dp * dp;
        // cos φ_m = h / |u|.
        let cos_phi = h / n2.sqrt();
        let jacobian = if self.area_preserving {
            1.0
        } else {
            self.det * n2 * n2.sqrt()
        };
        ((self.log_norm - 0.5 * m2).exp() / (cos_phi * jacobian), m2)
    }

    /// The normalized offsets `(dθ, dφ)` of a unit direction of C and the log of its density
    /// per steradian plus `dθ² + dφ²`/2: `f_C(d) = exp(log_f0 − (dθ² + dφ²)/2)` (the map's
    /// interpolated evaluation uses these smooth parts).
    #[inline]
    pub fn offsets(&self, d: &Vector3<f64>) -> (f64, f64, f64) {
        let u = self.camera_to_model * d;
        let n2 = u.norm_squared();
        let h = u.x.hypot(u.z);
        let theta = (-u.x).atan2(-u.z);
        let phi = u.y.atan2(h);
        let dt = wrap_angle(theta - self.distribution.theta) * self.inv_sd.0;
        let dp = (phi - self.distribution.phi) * self.inv_sd.1;
        let cos_phi = h / n2.sqrt();
        let jacobian = if self.area_preserving {
            1.0
        } else {
            self.det * n2 * n2.sqrt()
        };
        (dt, dp, self.log_norm - (cos_phi * jacobian).ln())
    }

    /// The direction of C of model angles `(θ_m, φ_m)`, unit length.
    pub fn camera_direction(&self, theta: f64, phi: f64) -> Vector3<f64> {
        self.frame
            .to_camera(&GazeAngles::new(theta, phi))
            .to_direction()
            .into_inner()
    }

    /// The mean direction in C.
    pub fn mean_direction(&self) -> Vector3<f64> {
        self.camera_direction(self.distribution.theta, self.distribution.phi)
    }

    /// A confidence region of the prediction (model space).
    pub fn region(&self, kind: RegionKind, level: f64) -> Result<ConfidenceRegion, StudyError> {
        self.distribution.region(kind, level)
    }

    /// `n` points (model angles) on the boundary of a region, counter-clockwise in (θ, φ):
    /// the ellipse `(μθ + a cos s, μφ + b sin s)` at equal steps of `s`, or the rectangle's
    /// perimeter at equal steps of normalized length. The polygon is closed implicitly.
    pub fn boundary_angles(region: &ConfidenceRegion, n: usize) -> Vec<(f64, f64)> {
        let (a, b) = (region.half_theta, region.half_phi);
        match region.kind {
            RegionKind::Ellipse => (0..n)
                .map(|k| {
                    let s = 2.0 * PI * k as f64 / n as f64;
                    (region.theta + a * s.cos(), region.phi + b * s.sin())
                })
                .collect(),
            RegionKind::PerAxis => (0..n)
                .map(|k| {
                    // Perimeter parameter in [0, 4): one unit per side, corners at integers.
                    let s = 4.0 * k as f64 / n as f64;
                    let side = s.floor();
                    let f = s - side;
                    let (u, v) = match side as u32 {
                        0 => (1.0, -1.0 + 2.0 * f),
                        1 => (1.0 - 2.0 * f, 1.0),
                        2 => (-1.0, 1.0 - 2.0 * f),
                        _ => (-1.0 + 2.0 * f, -1.0),
                    };
                    (region.theta + a * u, region.phi + b * v)
                })
                .collect(),
        }
    }
}
