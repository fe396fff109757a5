//! The four normalizations of the head pose ([`PoseNormalization`], issue 16) and the driver's
//! road-ahead pose they anchor to: a per-driver location and scale turned into the
//! [`PoseStats`] that Eq. 1's code path already consumes (`(x − location) / scale`, the marker
//! mapping, the target frame), so every later stage is shared.
//!
//! | method | location | scale |
//! | --- | --- | --- |
//! | [`PoseNormalization::Eq1`] | the driver's mean over the phase | the driver's σ over the phase (the paper) |
//! | [`PoseNormalization::Calibration`] | mean over a designated calibration segment | σ over that segment |
//! | [`PoseNormalization::RoadAnchored`] | the driver's road-ahead pose (robust mode) | the training drivers' pooled within-driver σ (stored in the model) |
//! | [`PoseNormalization::Offset`] | the driver's road-ahead pose | none (1) |
//!
//! **The road-ahead pose** ([`RoadPoseEstimator`]) is the mode of the head's (yaw, pitch)
//! distribution: the frames are binned on a [`ROAD_BIN_DEG`] grid (each cell keeps its count and
//! the sums of the six parameters, so the state is small, exact to accumulate and the same
//! whether frames arrive one by one or at once); mean shift with a Gaussian kernel of bandwidth
//! [`ROAD_BANDWIDTH_DEG`] (truncated at 3 bandwidths) is started from the [`ROAD_STARTS`]
//! fullest cells and the converged point of highest kernel density wins; the location of all six
//! parameters is the kernel-weighted mean of the frames around it (position and roll at the
//! mode). Looking at the road is what a driver does most of any drive, so the mode exists in a
//! drive as in the protocol (whose road segments between looks are its largest share), and it
//! does not move with the share of glances elsewhere: glances 10° or more away get a kernel
//! weight below e^{-12}.
//!
//! **The pooled scale** ([`pooled_scale`]) is `√(Σ_d (n_d − 1) σ_d² / Σ_d (n_d − 1))` over the
//! training drivers' Eq. 1 statistics of a phase: a spread typical of the protocol, the same for
//! every driver, so a driver who rarely turns is not stretched.
//!
//! This module does no I/O.

use std::collections::BTreeMap;

use gazemap_formats::{FrameRecord, Phase};
use gazemap_geometry::HeadPose;
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::normalize::{NormalizationOptions, POSE_PARAMETERS, PoseStats, group_stats};

/// Which location and scale normalize a driver's head pose (see the module documentation).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum PoseNormalization {
    /// Eq. 1: the driver's own mean and σ over the phase (the paper; models written before
    /// issue 16 read as this).
    #[default]
    Eq1,
    /// Eq. 1's statistics from a designated calibration segment of each driver (in training
    /// and evaluation: the protocol itself), used for all of that driver's frames.
    Calibration,
    /// Location: the road-ahead pose (robust mode); scale: the training drivers' pooled
    /// within-driver σ.
    RoadAnchored,
    /// The pose minus the road-ahead pose, unscaled.
    Offset,
}

impl PoseNormalization {
    /// Every method, in the order of the docs.
    pub const ALL: [PoseNormalization; 4] = [
        PoseNormalization::Eq1,
        PoseNormalization::Calibration,
        PoseNormalization::RoadAnchored,
        PoseNormalization::Offset,
    ];

    /// The name in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            PoseNormalization::Eq1 => "eq1",
            PoseNormalization::Calibration => "calibration",
            PoseNormalization::RoadAnchored => "road_anchored",
            PoseNormalization::Offset => "offset",
        }
    }

    /// Whether the location is the road-ahead pose.
    pub fn uses_road_pose(self) -> bool {
        matches!(
            self,
            PoseNormalization::RoadAnchored | PoseNormalization::Offset
        )
    }

    /// Whether the scale is the training drivers' pooled σ (stored in the model file).
    pub fn uses_pooled_scale(self) -> bool {
        self == PoseNormalization::RoadAnchored
    }

    /// Whether a model trained with `self` gives the GP the same input space as `other`: Eq. 1
    /// and the calibration segment both z-score with a driver's own statistics (in training
    /// they are the same), the other two only match themselves.
    pub fn compatible_with(self, other: PoseNormalization) -> bool {
        let eq1_like = |m: PoseNormalization| {
            matches!(m, PoseNormalization::Eq1 | PoseNormalization::Calibration)
        };
        self == other || (eq1_like(self) && eq1_like(other))
    }
}

/// Width of the (yaw, pitch) cells of [`RoadPoseEstimator`], degrees.
pub const ROAD_BIN_DEG: f64 = 0.25;
/// Bandwidth of the mean-shift kernel of [`RoadPoseEstimator`], degrees: about the spread of
/// the head around its road pose while driving (scanning 2°, sway 1°, measurement 0.7°;
/// `docs/simulator.md`).
pub const ROAD_BANDWIDTH_DEG: f64 = 2.0;
/// Number of fullest cells mean shift starts from.
pub const ROAD_STARTS: usize = 4;
/// In a stream ([`RoadPoseEstimator::track`]): the most frames between two full searches of the
/// road pose; in between, the mode found last is followed by mean shift from where it was.
pub const ROAD_SEARCH_EVERY: u64 = 1024;
/// Default minimum of driving (seconds with a head pose) before a road-anchored or offset
/// normalization stops calibrating in a stream.
pub const DEFAULT_WARMUP_S: f64 = 30.0;

/// One (yaw, pitch) cell: frames and the sums of their six parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Cell {
    n: u64,
    sum: [f64; 6],
}

/// The driver's road-ahead pose found so far (see the module documentation). Push poses one at
/// a time or all at once: the state, and so [`RoadPoseEstimator::estimate`], is the same.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(into = "EstimatorFile", try_from = "EstimatorFile")]
pub struct RoadPoseEstimator {
    cells: BTreeMap<(i32, i32), Cell>,
    frames: u64,
    /// Streams only: the road pose [`RoadPoseEstimator::track`] follows, and the frame count at
    /// which its next full search is due.
    tracked: Option<(RoadPose, u64)>,
}

/// The serialized form: cells as `[yaw_bin, pitch_bin, count, [sums]]`, in key order.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EstimatorFile {
    bin_deg: f64,
    frames: u64,
    cells: Vec<(i32, i32, u64, [f64; 6])>,
    /// A stream's tracked road pose (absent in states written by whole-input runs and by
    /// earlier versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tracked: Option<TrackedFile>,
}

/// The serialized tracked road pose: the pose, its support, the frames it was found at and the
/// frame count of the next full search.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrackedFile {
    pose: [f64; 6],
    support: f64,
    frames: u64,
    next_search: u64,
}

impl From<RoadPoseEstimator> for EstimatorFile {
    fn from(e: RoadPoseEstimator) -> Self {
        EstimatorFile {
            bin_deg: ROAD_BIN_DEG,
            frames: e.frames,
            cells: e
                .cells
                .into_iter()
                .map(|((y, p), c)| (y, p, c.n, c.sum))
                .collect(),
            tracked: e.tracked.map(|(r, next_search)| TrackedFile {
                pose: r.pose,
                support: r.support,
                frames: r.frames,
                next_search,
            }),
        }
    }
}

impl TryFrom<EstimatorFile> for RoadPoseEstimator {
    type Error = String;
    fn try_from(f: EstimatorFile) -> Result<Self, String> {
        if f.bin_deg != ROAD_BIN_DEG {
            return Err(format!(
                "road-pose cells of {}°, this build uses {ROAD_BIN_DEG}°",
                f.bin_deg
            ));
        }
        let mut cells = BTreeMap::new();
        let mut total = 0u64;
        for (y, p, n, sum) in f.cells {
            if n == 0 || sum.iter().any(|v| !v.is_finite()) {
                return Err(format!("road-pose cell ({y}, {p}) is empty or not finite"));
            }
            total += n;
            if cells.insert((y, p), Cell { n, sum }).is_some() {
                return Err(format!("road-pose cell ({y}, {p}) appears twice"));
            }
        }
        if total != f.frames {
            return Err(format!(
                "road-pose cells hold {total} frames, the state says {}",
                f.frames
            ));
        }
        let tracked = match f.tracked {
            Some(t) => {
                if t.pose.iter().chain([&t.support]).any(|v| !v.is_finite()) || t.frames > f.frames
                {
                    return Err("the tracked road pose is not finite or ahead of the cells".into());
                }
                Some((
                    RoadPose {
                        pose: t.pose,
                        support: t.support,
                        frames: t.frames,
                    },
                    t.next_search,
                ))
            }
            None => None,
        };
        Ok(Self {
            cells,
            frames: f.frames,
            tracked,
        })
    }
}

/// The road-ahead pose of a driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPose {
    /// `[x, y, z, α, β, γ]` at the mode (metres, radians).
    pub pose: [f64; 6],
    /// Kernel-weighted number of frames at the mode (its support).
    pub support: f64,
    /// Frames seen.
    pub frames: u64,
}

const YAW: usize = 4;
const PITCH: usize = 3;

impl RoadPoseEstimator {
    /// Adds a pose.
    pub fn push(&mut self, pose: &HeadPose) {
        let x = pose.to_array();
        if x.iter().any(|v| !v.is_finite()) {
            return;
        }
        let bin = ROAD_BIN_DEG.to_radians();
        let key = (
            (x[YAW] / bin).floor() as i32,
            (x[PITCH] / bin).floor() as i32,
        );
        let c = self.cells.entry(key).or_default();
        c.n += 1;
        for (s, v) in c.sum.iter_mut().zip(x) {
            *s += v;
        }
        self.frames += 1;
    }

    /// Poses added.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Kernel-weighted sums around (yaw, pitch): (Σ w n, Σ w sum).
    fn window(&self, yaw: f64, pitch: f64) -> (f64, [f64; 6]) {
        let bin = ROAD_BIN_DEG.to_radians();
        let h = ROAD_BANDWIDTH_DEG.to_radians();
        let reach = 3.0 * h;
        let (y0, y1) = (
            ((yaw - reach) / bin).floor() as i32,
            ((yaw + reach) / bin).floor() as i32,
        );
        let (p0, p1) = (
            ((pitch - reach) / bin).floor() as i32,
            ((pitch + reach) / bin).floor() as i32,
        );
        let mut wn = 0.0;
        let mut ws = [0.0; 6];
        for yb in y0..=y1 {
            for (_, c) in self.cells.range((yb, p0)..=(yb, p1)) {
                let n = c.n as f64;
                let dy = c.sum[YAW] / n - yaw;
                let dp = c.sum[PITCH] / n - pitch;
                let d2 = (dy * dy + dp * dp) / (h * h);
                if d2 > 9.0 {
                    continue;
                }
                let w = (-0.5 * d2).exp();
                wn += w * n;
                for (a, s) in ws.iter_mut().zip(c.sum) {
                    *a += w * s;
                }
            }
        }
        (wn, ws)
    }

    /// The road-ahead pose: mean shift from the fullest cells (see the module documentation);
    /// `None` before the first pose.
    pub fn estimate(&self) -> Option<RoadPose> {
        if self.frames == 0 {
            return None;
        }
        // The fullest cells (ties: key order), as starts: one pass keeping the best few.
        let mut starts: Vec<(&(i32, i32), &Cell)> = Vec::with_capacity(ROAD_STARTS + 1);
        for (k, c) in &self.cells {
            if starts.len() == ROAD_STARTS && c.n <= starts[ROAD_STARTS - 1].1.n {
                continue;
            }
            let at = starts.partition_point(|(_, s)| s.n >= c.n);
            starts.insert(at, (k, c));
            starts.truncate(ROAD_STARTS);
        }
        let mut best: Option<(f64, [f64; 6])> = None;
        for (_, c) in starts {
            let n = c.n as f64;
            let (wn, ws) = self.climb(c.sum[YAW] / n, c.sum[PITCH] / n);
            if best.is_none_or(|(b, _)| wn > b) {
                best = Some((wn, ws.map(|s| s / wn)));
            }
        }
        best.map(|(support, pose)| RoadPose {
            pose,
            support,
            frames: self.frames,
        })
    }

    /// Mean shift from (yaw, pitch) until a step is below 10⁻³ of the bandwidth (at most 100
    /// steps): the kernel-weighted sums at the converged point.
    fn climb(&self, mut yaw: f64, mut pitch: f64) -> (f64, [f64; 6]) {
        let tol = 1e-3 * ROAD_BANDWIDTH_DEG.to_radians();
        let mut at = self.window(yaw, pitch);
        for _ in 0..100 {
            let (wn, ws) = at;
            if wn <= 0.0 {
                break;
            }
            let (ny, np) = (ws[YAW] / wn, ws[PITCH] / wn);
            let step = (ny - yaw).hypot(np - pitch);
            yaw = ny;
            pitch = np;
            at = self.window(yaw, pitch);
            if step < tol {
                break;
            }
        }
        at
    }

    /// The road pose for a stream, after each [`RoadPoseEstimator::push`]: a full search
    /// ([`RoadPoseEstimator::estimate`]) at the 1st, 2nd, 4th, 8th, … frame and then every
    /// [`ROAD_SEARCH_EVERY`] frames; in between, mean shift from the pose found last, which
    /// the one new frame moves by little, so it converges in a step or two. A full search costs
    /// a few milliseconds (four starts, up to 100 kernel windows each); following costs one or
    /// two windows. The mode followed is the full search's to within the mean shift's
    /// tolerance while it stays the densest; a denser mode elsewhere is taken at the next full
    /// search. `None` before the first pose.
    pub fn track(&mut self) -> Option<RoadPose> {
        if self.frames == 0 {
            return None;
        }
        let road = match self.tracked {
            Some((last, next_search)) if self.frames < next_search => {
                let (wn, ws) = self.climb(last.pose[YAW], last.pose[PITCH]);
                if wn > 0.0 {
                    self.tracked = Some((
                        RoadPose {
                            pose: ws.map(|s| s / wn),
                            support: wn,
                            frames: self.frames,
                        },
                        next_search,
                    ));
                    return self.tracked.map(|(r, _)| r);
                }
                // No frame left under the kernel (cannot happen with counts that only grow):
                // search.
                self.estimate()?
            }
            _ => self.estimate()?,
        };
        let next_search = self.frames + self.frames.min(ROAD_SEARCH_EVERY);
        self.tracked = Some((road, next_search));
        Some(road)
    }

    /// The road pose [`RoadPoseEstimator::track`] gave last, if it ran since the last push.
    pub fn tracked(&self) -> Option<RoadPose> {
        self.tracked
            .filter(|(r, _)| r.frames == self.frames)
            .map(|(r, _)| r)
    }

    /// Whether two estimators hold the same cells (the state of the road pose, whatever was
    /// tracked in a stream).
    pub fn same_cells(&self, other: &RoadPoseEstimator) -> bool {
        self.frames == other.frames && self.cells == other.cells
    }
}

/// The pooled within-driver standard deviation of each parameter over the drivers' statistics
/// (`√(Σ (n − 1) σ² / Σ (n − 1))`); `None` without two frames in all.
pub fn pooled_scale<'a>(stats: impl IntoIterator<Item = &'a PoseStats>) -> Option<[f64; 6]> {
    let mut ss = [0.0; 6];
    let mut dof = 0usize;
    for s in stats {
        if s.frames < 2 {
            continue;
        }
        let k = (s.frames - 1) as f64;
        for (a, sd) in ss.iter_mut().zip(s.sd) {
            *a += k * sd * sd;
        }
        dof += s.frames - 1;
    }
    (dof > 0).then(|| ss.map(|a| (a / dof as f64).sqrt()))
}

/// The pooled scale of every phase of `records` (each driver's Eq. 1 statistics over the
/// selected frames, [`group_stats`]); a driver without statistics is an error, as in Eq. 1.
pub fn pooled_scales<'a>(
    records: impl IntoIterator<Item = &'a FrameRecord>,
    options: NormalizationOptions,
) -> Result<BTreeMap<Phase, [f64; 6]>, StudyError> {
    let mut per_phase: BTreeMap<Phase, Vec<PoseStats>> = BTreeMap::new();
    for ((_, phase), s) in group_stats(records, options) {
        per_phase.entry(phase).or_default().push(s?);
    }
    Ok(per_phase
        .into_iter()
        .filter_map(|(p, s)| pooled_scale(&s).map(|sc| (p, sc)))
        .collect())
}

/// The statistics ([`PoseStats`]: location as `mean`, scale as `sd`) of a road-anchored or
/// offset normalization from a road pose, with the pooled `scale` (road-anchored) or 1
/// (offset).
pub fn road_stats(
    method: PoseNormalization,
    road: &RoadPose,
    scale: Option<&[f64; 6]>,
) -> Option<PoseStats> {
    let sd = match method {
        PoseNormalization::Offset => [1.0; 6],
        PoseNormalization::RoadAnchored => *scale?,
        _ => return None,
    };
    Some(PoseStats {
        mean: road.pose,
        sd,
        frames: usize::try_from(road.frames).unwrap_or(usize::MAX),
    })
}

/// The statistics of every driver and phase of `records` under `method` — the one rule of the
/// four normalizations, as [`group_stats`] is Eq. 1's (and is used for Eq. 1 and the
/// calibration segment, whose segment in training and evaluation is the whole protocol): the
/// road pose of each driver's selected frames, with the phase's `scales` for road-anchored.
pub fn method_stats<'a>(
    records: impl IntoIterator<Item = &'a FrameRecord>,
    options: NormalizationOptions,
    method: PoseNormalization,
    scales: &BTreeMap<Phase, [f64; 6]>,
) -> BTreeMap<(String, Phase), Result<PoseStats, StudyError>> {
    if !method.uses_road_pose() {
        return group_stats(records, options);
    }
    let mut groups: BTreeMap<(String, Phase), RoadPoseEstimator> = BTreeMap::new();
    for r in records {
        let e = groups.entry((r.driver.clone(), r.phase)).or_default();
        if let Some(pose) = r.pose
            && options.stats_frames(r.phase).selects(r)
        {
            e.push(&pose);
        }
    }
    groups
        .into_iter()
        .map(|((driver, phase), e)| {
            let result = match e.estimate() {
                None => Err(StudyError::NoFrames {
                    driver: driver.clone(),
                    phase,
                    selection: options.stats_frames(phase).as_str(),
                }),
                Some(road) => road_stats(method, &road, scales.get(&phase)).ok_or_else(|| {
                    StudyError::ModelFile {
                        message: format!(
                            "the model has no pooled scale for {phase} (road-anchored normalization)"
                        ),
                    }
                }),
            };
            ((driver, phase), result)
        })
        .collect()
}

/// Checks a pooled scale: every parameter varies.
pub fn check_scale(phase: Phase, scale: &[f64; 6]) -> Result<(), StudyError> {
    match scale.iter().position(|s| !(s.is_finite() && *s > 1e-12)) {
        None => Ok(()),
        Some(i) => Err(StudyError::DegenerateStats {
            driver: "(training drivers pooled)".to_owned(),
            phase,
            parameter: POSE_PARAMETERS[i],
            sd: scale[i],
            frames: 0,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_geometry::EulerAngles;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn pose(x: [f64; 6]) -> HeadPose {
        HeadPose::from_array(x)
    }

    /// A stream's road pose ([`RoadPoseEstimator::track`]) is the full search's at every
    /// search frame (1, 2, 4, …, then every [`ROAD_SEARCH_EVERY`]) and within the mean shift's
    /// tolerance of it in between, on a drive-like sequence: the road ahead at (yaw, pitch) =
    /// (−3°, 2°) with 2° of spread, and a glance 10–60° away every few seconds.
    #[test]
    fn tracking_follows_the_full_search_within_the_mean_shift_tolerance() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut e = RoadPoseEstimator::default();
        let mut away = 0;
        let (mut searched, mut compared) = (0, 0);
        for k in 1..=2_600u64 {
            if away == 0 && rng.random::<f64>() < 0.01 {
                away = rng.random_range(10..40);
            }
            let (dy, dp) = if away > 0 {
                away -= 1;
                (rng.random_range(10.0..60.0), -15.0)
            } else {
                (0.0, 0.0)
            };
            let g = |s: f64, rng: &mut ChaCha8Rng| s * (rng.random::<f64>() - 0.5) * 3.46;
            let (yaw, pitch) = (-3.0 + dy + g(2.0, &mut rng), 2.0 + dp + g(2.0, &mut rng));
            e.push(&pose([
                0.0,
                0.0,
                0.7,
                pitch.to_radians(),
                yaw.to_radians(),
                0.0,
            ]));
            let tracked = e.track().unwrap();
            assert_eq!(e.tracked(), Some(tracked));
            if k.is_power_of_two() || k % ROAD_SEARCH_EVERY == 0 {
                assert_eq!(tracked, e.estimate().unwrap(), "frame {k}: a full search");
                searched += 1;
            } else if k % 97 == 0 {
                let full = e.estimate().unwrap();
                for i in [YAW, PITCH] {
                    let d = (tracked.pose[i] - full.pose[i]).abs();
                    assert!(d < 2e-4, "frame {k}, parameter {i}: off by {d} rad");
                }
                compared += 1;
            }
        }
        assert_eq!((searched, compared > 20), (12, true));
        // The tracked pose travels in the state file and comes back.
        let back: RoadPoseEstimator =
            serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        assert_eq!(back, e);
        assert_eq!(back.tracked(), e.tracked());
    }

    #[test]
    fn the_estimator_state_round_trips_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut e = RoadPoseEstimator::default();
        for _ in 0..500 {
            e.push(&HeadPose::new(
                Vector3::new(0.01 * rng.random::<f64>(), 0.1, 0.7),
                EulerAngles::new(0.05 * rng.random::<f64>(), 0.1 * rng.random::<f64>(), 0.0),
            ));
        }
        let json = serde_json::to_string(&e).unwrap();
        let back: RoadPoseEstimator = serde_json::from_str(&json).unwrap();
        assert_eq!(back, e);
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
        assert_eq!(back.estimate(), e.estimate());
        // A tampered count is refused.
        let bad = json.replacen("\"frames\":500", "\"frames\":501", 1);
        assert!(serde_json::from_str::<RoadPoseEstimator>(&bad).is_err());
    }

    #[test]
    fn pooled_scale_weights_by_degrees_of_freedom() {
        let a = PoseStats {
            mean: [0.0; 6],
            sd: [1.0; 6],
            frames: 11,
        };
        let b = PoseStats {
            mean: [5.0; 6],
            sd: [2.0; 6],
            frames: 31,
        };
        // (10·1 + 30·4) / 40 = 3.25.
        let s = pooled_scale([&a, &b]).unwrap();
        assert!(s.iter().all(|v| (v - 3.25f64.sqrt()).abs() < 1e-15));
        assert!(pooled_scale(std::iter::empty()).is_none());
        let _ = pose([0.0; 6]);
    }
}
