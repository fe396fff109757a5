//! `gazemap predict`'s JSON Lines (docs/formats.md): the record of one frame
//! ([`PredictedFrame`], what [`crate::stream::StreamPredictor`] hands out) and its one line of
//! JSON ([`PredictedFrame::to_json`]). This module does no I/O; the binary writes the lines.

use gazemap_formats::Phase;
use gazemap_geometry::{GazeAngles, HeadPose};
use serde_json::{Map, Value, json};

use crate::StudyError;
use crate::model::TargetFrame;
use crate::normalize::MarkerMapping;
use crate::region::{ConfidenceRegion, GazeDistribution, RegionKind};

/// A prediction of one frame with a head pose.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePrediction {
    /// The normalized input `[x, y, z, α, β, γ]` (Eq. 1).
    pub input: [f64; 6],
    /// μθ, μφ, σθ, σφ in the model's angle space.
    pub distribution: GazeDistribution,
    /// The confidence region.
    pub region: ConfidenceRegion,
    /// Its physical solid angle, steradians.
    pub solid_angle_sr: f64,
    /// The mean direction in the driver-camera frame.
    pub gaze_camera: GazeAngles,
    /// The measured head pose of the frame (its position is the apex of the gaze directions).
    pub pose: HeadPose,
    /// The map of the model's angle space to the driver-camera frame for this driver and phase
    /// (what the zone probabilities of `gazemap attend` integrate through).
    pub target_frame: TargetFrame,
    /// With a calibrated model and the ellipse region: the predicted zone, the calibrated
    /// covariance `[Σθθ, Σθφ, Σφφ]` (radians²) and the score threshold q of the level: the
    /// region is `ΔᵀΣ⁻¹Δ ≤ q` (a rotated ellipse).
    pub calibrated: Option<(crate::conformal::Zone, [f64; 3], f64)>,
}

/// What a frame gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The frame has no head pose.
    Missing,
    /// The driver and phase have no normalization statistics (yet, in running mode).
    NoStatistics {
        /// Why.
        reason: String,
    },
    /// The predicted distribution.
    Predicted(Box<FramePrediction>),
}

/// One output record.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedFrame {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// Time, seconds.
    pub time_s: f64,
    /// The result.
    pub outcome: Outcome,
    /// The model's angle space (`driver_camera`, `eq1_scaled`, `mean_head_frame`).
    pub space: &'static str,
    /// The frame came while its driver's normalization was still calibrating (Eq. 1's and the
    /// calibration segment's warm-up frames, held back and predicted when it ends; the first
    /// `warmup_s` seconds of a road-anchored or offset normalization, predicted at once with
    /// the road pose found so far). Never in whole-input mode.
    pub calibrating: bool,
}

impl PredictedFrame {
    /// The JSON Lines record of `gazemap predict` (one line, no newline): driver, phase,
    /// frame, time_s, missing; for a prediction, the angles in degrees, the region, the solid
    /// angle and the driver-camera direction; without statistics, `error`.
    pub fn to_json(&self) -> String {
        let mut o = Map::new();
        o.insert("driver".into(), self.driver.clone().into());
        o.insert("phase".into(), self.phase.as_str().into());
        o.insert("frame".into(), self.frame.into());
        o.insert("time_s".into(), self.time_s.into());
        o.insert(
            "missing".into(),
            matches!(self.outcome, Outcome::Missing).into(),
        );
        o.insert("calibrating".into(), self.calibrating.into());
        match &self.outcome {
            Outcome::Missing => {}
            Outcome::NoStatistics { reason } => {
                o.insert("error".into(), reason.clone().into());
            }
            Outcome::Predicted(p) => {
                let deg = f64::to_degrees;
                let (d, r) = (&p.distribution, &p.region);
                o.insert("space".into(), self.space.into());
                o.insert("theta_deg".into(), deg(d.theta).into());
                o.insert("phi_deg".into(), deg(d.phi).into());
                o.insert("sigma_theta_deg".into(), deg(d.sd_theta).into());
                o.insert("sigma_phi_deg".into(), deg(d.sd_phi).into());
                let mut region = json!({
                    "kind": r.kind.as_str(),
                    "level": r.level,
                    "semi_axes_deg": [deg(r.half_theta), deg(r.half_phi)],
                });
                if let Some((zone, cov, q)) = &p.calibrated {
                    let d2 = deg(1.0).powi(2);
                    region["shear"] = r.shear.into();
                    region["calibrated"] = json!({
                        "zone": zone,
                        "covariance_deg2": [cov[0] * d2, cov[1] * d2, cov[2] * d2],
                        "threshold": q,
                    });
                }
                o.insert("region".into(), region);
                o.insert("solid_angle_sr".into(), p.solid_angle_sr.into());
                o.insert(
                    "sphere_share".into(),
                    ConfidenceRegion::sphere_share(p.solid_angle_sr).into(),
                );
                o.insert(
                    "gaze_camera".into(),
                    json!({
                        "theta_deg": deg(p.gaze_camera.theta),
                        "phi_deg": deg(p.gaze_camera.phi),
                    }),
                );
            }
        }
        Value::Object(o).to_string()
    }
}

/// The name of a marker mapping's angle space in the output.
pub fn space_name(mapping: MarkerMapping) -> &'static str {
    match mapping {
        MarkerMapping::None => "driver_camera",
        MarkerMapping::Eq1 => "eq1_scaled",
        MarkerMapping::MeanHeadFrame => "mean_head_frame",
    }
}
