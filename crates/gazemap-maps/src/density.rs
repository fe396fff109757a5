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
//!
//! A calibrated prediction (preset `calibrated`, `gazemap_study::conformal`) has correlated
//! angles: the Gaussian `N(μ, cΣ)` in model angles, `Σ = [Σθθ, Σθφ; Σθφ, Σφφ]` and `c` the
//! calibration's density scale (the density its NLPD scores), and confidence regions
//! `ΔᵀΣ⁻¹Δ ≤ q_p` with the conformal thresholds `q_p` of the prediction's zone. The density then
//! uses the whitened offsets `dφ = Δφ / √(cΣφφ)`, `dθ = (Δθ − k Δφ) / √(c(Σθθ − kΣθφ))`,
//! `k = Σθφ / Σφφ` (the Cholesky factor in (φ, θ) order; `dθ² + dφ² = ΔᵀΣ⁻¹Δ / c`), which are
//! the independent case's `Δθ/σθ, Δφ/σφ` when `Σθφ = 0` and `c = 1`.

use std::f64::consts::PI;
use std::sync::Arc;

use gazemap_geometry::GazeAngles;
use gazemap_study::conformal::{CalibratedGaze, ZoneCalibration, conformal_level};
use gazemap_study::model::TargetFrame;
use gazemap_study::region::{chi2_2dof_radius, wrap_angle};
use gazemap_study::{ConfidenceRegion, GazeDistribution, RegionKind, StudyError};
use nalgebra::{Matrix3, Vector3};

/// How the thresholds of a density's elliptical regions are found.
#[derive(Debug, Clone, PartialEq)]
enum Thresholds {
    /// The Gaussian's own: `q_p = χ²₂(p)`.
    Gaussian,
    /// A zone's calibration: its conformal score quantiles, or `χ²₂(p)` without conformal.
    Calibrated {
        zone: Arc<ZoneCalibration>,
        conformal: bool,
    },
}

/// A frame's gaze density over directions of C.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionDensity {
    /// The mean and the marginal standard deviations (model space).
    distribution: GazeDistribution,
    /// `Σ` of the regions, `[Σθθ, Σθφ, Σφφ]` (model space, radians²).
    covariance: [f64; 3],
    /// `k = Σθφ / Σφφ` of the whitening (0 for independent angles).
    shear: f64,
    /// Whether the angles are independent with `c = 1` (the model's own Gaussian).
    independent: bool,
    /// `c`: the density is `N(μ, cΣ)`.
    scale: f64,
    thresholds: Thresholds,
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
    /// The density of a prediction in its model space `frame`: independent Gaussian angles.
    pub fn new(distribution: GazeDistribution, frame: TargetFrame) -> Self {
        let d = distribution;
        Self::build(
            d.theta,
            d.phi,
            [d.sd_theta * d.sd_theta, 0.0, d.sd_phi * d.sd_phi],
            1.0,
            Thresholds::Gaussian,
            frame,
        )
    }

    /// The Gaussian of correlated angles: mean `(θ, φ)` and covariance `[Σθθ, Σθφ, Σφφ]`
    /// (model space, radians²); regions `ΔᵀΣ⁻¹Δ ≤ χ²₂(p)`. `None` unless `Σ` is positive
    /// definite.
    pub fn with_covariance(
        theta: f64,
        phi: f64,
        covariance: [f64; 3],
        frame: TargetFrame,
    ) -> Option<Self> {
        positive_definite(&covariance)
            .then(|| Self::build(theta, phi, covariance, 1.0, Thresholds::Gaussian, frame))
    }

    /// A calibrated prediction: the density `N(μ, cΣ)` (`c` the zone's density scale with
    /// conformal calibration, 1 without) and the zone's regions (see the module
    /// documentation). `conformal` is the calibration's option (`CalibrationOptions`).
    pub fn calibrated(gaze: &CalibratedGaze<'_>, conformal: bool, frame: TargetFrame) -> Self {
        let scale = if conformal {
            gaze.calibration.density_scale
        } else {
            1.0
        };
        Self::build(
            gaze.dist.theta,
            gaze.dist.phi,
            gaze.covariance(),
            scale,
            Thresholds::Calibrated {
                zone: Arc::new(gaze.calibration.clone()),
                conformal,
            },
            frame,
        )
    }

    fn build(
        theta: f64,
        phi: f64,
        covariance: [f64; 3],
        scale: f64,
        thresholds: Thresholds,
        frame: TargetFrame,
    ) -> Self {
        let [s_tt, s_tp, s_pp] = covariance;
        let shear = s_tp / s_pp;
        // The whitening of cΣ: √(c Σφφ) and the conditional √(c (Σθθ − k Σθφ)).
        let sd_phi_w = (scale * s_pp).sqrt();
        let sd_theta_w = (scale * (s_tt - shear * s_tp)).max(0.0).sqrt();
        let distribution = GazeDistribution {
            theta,
            phi,
            sd_theta: s_tt.sqrt(),
            sd_phi: s_pp.sqrt(),
        };
        let independent = s_tp == 0.0 && scale == 1.0 && thresholds == Thresholds::Gaussian;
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
            covariance,
            shear,
            independent,
            scale,
            thresholds,
            frame,
            camera_to_model,
            det,
            area_preserving: frame.preserves_area(),
            log_norm: -(2.0 * PI * sd_theta_w * sd_phi_w).ln(),
            inv_sd: (1.0 / sd_theta_w, 1.0 / sd_phi_w),
        }
    }

    /// The whitened offsets `(dθ, dφ)` of model angles (see the module documentation).
    #[inline]
    fn whitened(&self, theta: f64, phi: f64) -> (f64, f64) {
        let dphi = phi - self.distribution.phi;
        let dt = (wrap_angle(theta - self.distribution.theta) - self.shear * dphi) * self.inv_sd.0;
        (dt, dphi * self.inv_sd.1)
    }

    /// The jump of the whitened `dθ` across the θ cut (±π), over 2: `π / √(c(Σθθ − kΣθφ))`.
    pub(crate) fn half_theta_jump(&self) -> f64 {
        PI * self.inv_sd.0
    }

    /// The predicted distribution (model space): the mean and the marginal standard
    /// deviations (of `Σ`, not of `cΣ`).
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

    /// `dθ² + dφ²` of a direction of C (whitened offsets: `ΔᵀΣ⁻¹Δ / c`).
    #[inline]
    pub fn mahalanobis2(&self, d: &Vector3<f64>) -> f64 {
        let (t, p, _) = self.model_angles(d);
        let (dt, dp) = self.whitened(t, p);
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
        let (dt, dp) = self.whitened(theta, phi);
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
        let (dt, dp) = self.whitened(theta, phi);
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

    /// A confidence region of the prediction (model space): the model's own for independent
    /// angles; for correlated ones the rotated ellipse `ΔᵀΣ⁻¹Δ ≤ q_p` (a calibration's
    /// threshold, or `χ²₂(p)`), and the rectangle of the marginal standard deviations.
    pub fn region(&self, kind: RegionKind, level: f64) -> Result<ConfidenceRegion, StudyError> {
        if self.independent || kind == RegionKind::PerAxis {
            return self.distribution.region(kind, level);
        }
        let chi2 = chi2_2dof_radius(level)?.powi(2);
        let q = match &self.thresholds {
            Thresholds::Calibrated {
                zone,
                conformal: true,
            } => zone.quantile(conformal_level(level, zone.frames)),
            _ => chi2,
        };
        Ok(ConfidenceRegion::from_covariance(
            level,
            self.distribution.theta,
            self.distribution.phi,
            self.covariance,
            q,
        ))
    }

    /// The ellipse of the density itself that holds the share `level` of its mass (`cΣ`,
    /// `χ²₂` radius): the region where a map must evaluate it.
    pub fn density_ellipse(&self, level: f64) -> Result<ConfidenceRegion, StudyError> {
        if self.independent {
            return self.distribution.region(RegionKind::Ellipse, level);
        }
        let c = self.covariance.map(|v| v * self.scale);
        Ok(ConfidenceRegion::from_covariance(
            level,
            self.distribution.theta,
            self.distribution.phi,
            c,
            chi2_2dof_radius(level)?.powi(2),
        ))
    }

    /// `n` points (model angles) on the boundary of a region, counter-clockwise in (θ, φ):
    /// the ellipse `(μθ + a cos s + k b sin s, μφ + b sin s)` at equal steps of `s` (`k` the
    /// region's shear, 0 unless the angles are correlated), or the rectangle's
    /// perimeter at equal steps of normalized length. The polygon is closed implicitly.
    pub fn boundary_angles(region: &ConfidenceRegion, n: usize) -> Vec<(f64, f64)> {
        let (a, b) = (region.half_theta, region.half_phi);
        match region.kind {
            RegionKind::Ellipse => (0..n)
                .map(|k| {
                    let s = 2.0 * PI * k as f64 / n as f64;
                    let v = b * s.sin();
                    (
                        region.theta + a * s.cos() + region.shear * v,
                        region.phi + v,
                    )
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

/// Whether `[Σθθ, Σθφ, Σφφ]` is a finite positive definite covariance.
fn positive_definite(c: &[f64; 3]) -> bool {
    c.iter().all(|v| v.is_finite()) && c[0] > 0.0 && c[2] > 0.0 && c[0] * c[2] - c[1] * c[1] > 0.0
}
