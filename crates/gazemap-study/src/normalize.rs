//! The per-driver normalization of the 6-D head pose (paper, Eq. 1 and Sec. V-B):
//! `x_norm = (x_obs − μ) / σ` for each of `[x, y, z, α, β, γ]`, with μ, σ computed per driver
//! and per phase, and the consistent mapping of the marker positions.
//!
//! The paper's choices, and the variants, are explicit options ([`NormalizationOptions`]):
//!
//! - **Which frames give μ and σ** ([`StatsFrames`]), per phase. The paper: phase 1 "while the
//!   subject was conducting the task" and phase 2 "during the time that a subject was driving".
//!   In a recording every frame of phase 1 belongs to the task and every frame of phase 2 is
//!   driving, so both are [`StatsFrames::All`]. Variants: only the labelled (fixation) frames,
//!   or only the unlabelled ones (road and transitions: what a deployed system sees).
//! - **How markers are mapped** ([`MarkerMapping`]). The paper: "we apply the same mapping
//!   operation to the 3D location of the target markers". Read literally
//!   ([`MarkerMapping::Eq1`]), Eq. 1 is applied to the marker coordinates as to the head
//!   position, and the target is the direction from the normalized head position to the
//!   normalized marker: `d = (m − μ_p)/σ_p − (p − μ_p)/σ_p = (m − p) ⊘ σ_p`. The centring cancels;
//!   the per-axis scaling distorts directions (it is not a rotation), so θ, φ live in a
//!   driver-dependent space. Variants: [`MarkerMapping::None`] (θ, φ in the driver-camera frame,
//!   unchanged) and [`MarkerMapping::MeanHeadFrame`] (θ, φ relative to the driver's mean head
//!   orientation: `d = R(μ_α, μ_β, μ_γ)ᵀ (m − p)`, the rotational reading of "the reference axes
//!   also change").
//!
//! σ is the sample standard deviation (N − 1), as MATLAB's `std`. Angles are averaged
//! arithmetically (no wrap-around: head yaw stays far from ±180° in a car).

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, MarkerSet, Phase};
use gazemap_geometry::{EulerAngles, GazeAngles, HeadPose};
use nalgebra::{Point3, Vector3};

use crate::StudyError;

/// Names of the six pose parameters, in the paper's order `[x, y, z, α, β, γ]`.
pub const POSE_PARAMETERS: [&str; 6] = ["x_m", "y_m", "z_m", "pitch", "yaw", "roll"];

/// Which frames of a driver's phase give the normalization statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StatsFrames {
    /// Every frame with a head pose (the paper, both phases).
    All,
    /// Only labelled (fixation) frames.
    Labelled,
    /// Only unlabelled frames (road looking and transitions).
    Unlabelled,
}

impl StatsFrames {
    /// The name used in messages.
    pub fn as_str(self) -> &'static str {
        match self {
            StatsFrames::All => "all",
            StatsFrames::Labelled => "labelled",
            StatsFrames::Unlabelled => "unlabelled",
        }
    }

    /// Whether a frame is one of the selected frames.
    pub fn selects(self, record: &FrameRecord) -> bool {
        match self {
            StatsFrames::All => true,
            StatsFrames::Labelled => record.target.is_some(),
            StatsFrames::Unlabelled => record.target.is_none(),
        }
    }
}

/// How marker positions are mapped before θ, φ are computed (Sec. V-B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerMapping {
    /// No mapping: θ, φ from the measured head position to the marker, driver-camera frame.
    None,
    /// Eq. 1 applied to the marker coordinates as to the head position (the paper, literally).
    Eq1,
    /// Directions expressed in the driver's mean head frame (rotation by the mean angles).
    MeanHeadFrame,
}

/// The options of the normalization.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct NormalizationOptions {
    /// Statistics frames of phase 1 (parked).
    pub parked: StatsFrames,
    /// Statistics frames of phase 2 (driving).
    pub driving: StatsFrames,
    /// Marker mapping.
    pub markers: MarkerMapping,
}

impl NormalizationOptions {
    /// The paper (Sec. V-B): all frames of each phase, markers mapped by Eq. 1.
    pub fn paper() -> Self {
        Self {
            parked: StatsFrames::All,
            driving: StatsFrames::All,
            markers: MarkerMapping::Eq1,
        }
    }

    /// The frame selection of a phase.
    pub fn stats_frames(&self, phase: Phase) -> StatsFrames {
        match phase {
            Phase::Parked => self.parked,
            Phase::Driving => self.driving,
        }
    }
}

impl Default for NormalizationOptions {
    /// [`NormalizationOptions::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

/// Mean and sample standard deviation of the six pose parameters over some frames.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseStats {
    /// μ of `[x, y, z, α, β, γ]` (metres, radians).
    pub mean: [f64; 6],
    /// σ (N − 1) of the same.
    pub sd: [f64; 6],
    /// Number of frames.
    pub frames: usize,
}

impl PoseStats {
    /// The statistics of some poses (two passes, for accuracy). `None` for fewer than 2 poses.
    pub fn of<'a>(poses: impl IntoIterator<Item = &'a HeadPose> + Clone) -> Option<Self> {
        let mut sum = [0.0; 6];
        let mut n = 0usize;
        for p in poses.clone() {
            for (s, v) in sum.iter_mut().zip(p.to_array()) {
                *s += v;
            }
            n += 1;
        }
        if n < 2 {
            return None;
        }
        let mean = sum.map(|s| s / n as f64);
        let mut ss = [0.0; 6];
        for p in poses {
            for ((s, v), m) in ss.iter_mut().zip(p.to_array()).zip(mean) {
                *s += (v - m) * (v - m);
            }
        }
        Some(Self {
            mean,
            sd: ss.map(|s| (s / (n - 1) as f64).sqrt()),
            frames: n,
        })
    }

    /// The first parameter that does not vary: its σ is not above round-off
    /// (`σ ≤ 1e-9 · max(1, |μ|)`, metres or radians; a measured head pose varies by 1e-4 or
    /// more), so Eq. 1 would divide by (nearly) zero. A constant column's σ computes to ~1e-18,
    /// not 0, which is why an exact-zero test is not enough (issue 17, defect 4).
    pub fn degenerate_parameter(&self) -> Option<usize> {
        (0..6).find(|&i| {
            let floor = 1e-9 * self.mean[i].abs().max(1.0);
            !(self.sd[i] > floor && self.sd[i].is_finite())
        })
    }

    /// Eq. 1: `(x − μ) / σ` for each parameter.
    pub fn normalize(&self, pose: &HeadPose) -> [f64; 6] {
        let x = pose.to_array();
        std::array::from_fn(|i| (x[i] - self.mean[i]) / self.sd[i])
    }

    /// Eq. 1 on a point's coordinates with the position statistics.
    pub fn normalize_point(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(
            (p.x - self.mean[0]) / self.sd[0],
            (p.y - self.mean[1]) / self.sd[1],
            (p.z - self.mean[2]) / self.sd[2],
        )
    }

    /// The mean head orientation.
    pub fn mean_angles(&self) -> EulerAngles {
        EulerAngles::new(self.mean[3], self.mean[4], self.mean[5])
    }
}

/// The statistics of every driver and phase present in `records`, each from that driver's own
/// selected frames ([`NormalizationOptions::stats_frames`]), or why it has none: no selected
/// frame with a pose ([`StudyError::NoFrames`]), a single one, or a parameter that does not
/// vary ([`StudyError::DegenerateStats`]). The one rule of Eq. 1's statistics: training,
/// evaluation and whole-input prediction all use it.
pub fn group_stats<'a>(
    records: impl IntoIterator<Item = &'a FrameRecord>,
    options: NormalizationOptions,
) -> BTreeMap<(String, Phase), Result<PoseStats, StudyError>> {
    let mut groups: BTreeMap<(String, Phase), Vec<HeadPose>> = BTreeMap::new();
    for r in records {
        let poses = groups.entry((r.driver.clone(), r.phase)).or_default();
        if let Some(pose) = r.pose
            && options.stats_frames(r.phase).selects(r)
        {
            poses.push(pose);
        }
    }
    groups
        .into_iter()
        .map(|((driver, phase), poses)| {
            let selection = options.stats_frames(phase).as_str();
            let s = match PoseStats::of(&poses) {
                Some(s) => s,
                None if poses.is_empty() => {
                    return (
                        (driver.clone(), phase),
                        Err(StudyError::NoFrames {
                            driver,
                            phase,
                            selection,
                        }),
                    );
                }
                None => {
                    return (
                        (driver.clone(), phase),
                        Err(StudyError::DegenerateStats {
                            driver,
                            phase,
                            parameter: "every parameter",
                            sd: f64::NAN,
                            frames: poses.len(),
                        }),
                    );
                }
            };
            let result = match s.degenerate_parameter() {
                Some(i) => Err(StudyError::DegenerateStats {
                    driver: driver.clone(),
                    phase,
                    parameter: POSE_PARAMETERS[i],
                    sd: s.sd[i],
                    frames: s.frames,
                }),
                None => Ok(s),
            };
            ((driver, phase), result)
        })
        .collect()
}

/// One normalized labelled frame: the model's input and target.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// The marker.
    pub marker: u32,
    /// Normalized `[x, y, z, α, β, γ]`.
    pub input: [f64; 6],
    /// θ, φ after the marker mapping.
    pub target: GazeAngles,
}

/// Normalization statistics of every driver and phase of a set of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    options: NormalizationOptions,
    stats: BTreeMap<(String, Phase), PoseStats>,
}

impl Normalizer {
    /// Computes the statistics of every driver and phase present in `records` from that
    /// driver's own frames ([`group_stats`]). A driver and phase whose selected frames have
    /// fewer than two poses, or a parameter that does not vary, is an error.
    pub fn fit<'a>(
        records: impl IntoIterator<Item = &'a FrameRecord>,
        options: NormalizationOptions,
    ) -> Result<Self, StudyError> {
        let mut stats = BTreeMap::new();
        for (key, s) in group_stats(records, options) {
            stats.insert(key, s?);
        }
        Ok(Self { options, stats })
    }

    /// Computes the statistics of every driver and phase under one of the four
    /// normalizations ([`crate::pose_norm::method_stats`]; `scales`: the pooled scale per phase
    /// of [`crate::PoseNormalization::RoadAnchored`]). Eq. 1 and the calibration segment give
    /// exactly [`Normalizer::fit`].
    pub fn fit_method<'a>(
        records: impl IntoIterator<Item = &'a FrameRecord>,
        options: NormalizationOptions,
        method: crate::PoseNormalization,
        scales: &BTreeMap<Phase, [f64; 6]>,
    ) -> Result<Self, StudyError> {
        let mut stats = BTreeMap::new();
        for (key, s) in crate::pose_norm::method_stats(records, options, method, scales) {
            stats.insert(key, s?);
        }
        Ok(Self { options, stats })
    }

    /// The same normalizer with the scale of every group of `phase` replaced (the pooled
    /// scale of a fold's training drivers, road-anchored).
    pub fn with_scale(&self, phase: Phase, scale: [f64; 6]) -> Self {
        let mut out = self.clone();
        for ((_, p), s) in out.stats.iter_mut() {
            if *p == phase {
                s.sd = scale;
            }
        }
        out
    }

    /// The options.
    pub fn options(&self) -> &NormalizationOptions {
        &self.options
    }

    /// The statistics of a driver and phase.
    pub fn stats(&self, driver: &str, phase: Phase) -> Result<&PoseStats, StudyError> {
        self.stats
            .get(&(driver.to_owned(), phase))
            .ok_or_else(|| StudyError::UnknownDriver {
                driver: driver.to_owned(),
                phase,
            })
    }

    /// Every driver and phase with statistics.
    pub fn groups(&self) -> impl Iterator<Item = (&str, Phase, &PoseStats)> {
        self.stats.iter().map(|((d, p), s)| (d.as_str(), *p, s))
    }

    /// Eq. 1 on a pose of a driver and phase.
    pub fn normalize(
        &self,
        driver: &str,
        phase: Phase,
        pose: &HeadPose,
    ) -> Result<[f64; 6], StudyError> {
        Ok(self.stats(driver, phase)?.normalize(pose))
    }

    /// θ, φ of a marker seen from a pose, after the configured marker mapping.
    pub fn target(
        &self,
        driver: &str,
        phase: Phase,
        pose: &HeadPose,
        marker_position: &Point3<f64>,
    ) -> Result<GazeAngles, StudyError> {
        let head = Point3::from(pose.position_m);
        let direction = match self.options.markers {
            MarkerMapping::None => marker_position - head,
            MarkerMapping::Eq1 => {
                let s = self.stats(driver, phase)?;
                s.normalize_point(marker_position) - s.normalize_point(&head)
            }
            MarkerMapping::MeanHeadFrame => {
                let s = self.stats(driver, phase)?;
                s.mean_angles().to_rotation().inverse() * (marker_position - head)
            }
        };
        GazeAngles::from_direction(&direction).map_err(|source| StudyError::Geometry {
            context: format!("gaze target of driver {driver}, {phase}"),
            source,
        })
    }

    /// The normalized input and mapped target of every labelled frame with a pose.
    pub fn samples<'a>(
        &self,
        records: impl IntoIterator<Item = &'a FrameRecord>,
        markers: &MarkerSet,
    ) -> Result<Vec<Sample>, StudyError> {
        let mut out = Vec::new();
        for r in records {
            let Some((marker, m, pose)) = crate::targets::labelled(r, markers)? else {
                continue;
            };
            out.push(Sample {
                driver: r.driver.clone(),
                phase: r.phase,
                frame: r.frame,
                marker,
                input: self.normalize(&r.driver, r.phase, &pose)?,
                target: self.target(&r.driver, r.phase, &pose, &m.position_m)?,
            });
        }
        Ok(out)
    }
}
