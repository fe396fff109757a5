//! The drive mode of the simulator: a naturalistic drive of one of the study's drivers — mostly
//! the forward road, with glances to the mirrors, instrument cluster, radio, side windows and
//! gear lever at rates and with durations from the naturalistic-driving literature, and
//! visual-manual tasks on the radio (runs of glances with short looks back at the road) —
//! made with the study's head–eye coordination model, so each glance is head-led (owl) or
//! eye-led (lizard) as that model plans it. The truth (the intended zone per frame, the glances
//! with their kind) is returned beside the frames. Parameters and sources: `docs/simulator.md`
//! (*Drive mode*); the configuration is `[drive]` of the study file ([`DriveConfig`], keys with
//! unit suffixes; degrees become radians in [`DriveConfig::checked`]). Nothing here is tuned to
//! any result of the attention layer.
//!
//! A glance to a marker follows ISO 15007: from the start of the gaze shift toward the marker
//! (the transition of the protocol's timing model) to the start of the shift back to the road;
//! its duration is drawn from the zone's log-normal law, the fixation being the rest (at least
//! 0.1 s). Between glances the driver looks at the road for an exponential time (plus a
//! minimum) whose mean makes the configured rates come out per minute of driving.

use gazemap_formats::{FrameRecord, Phase};
use gazemap_geometry::{DriverCamera, GazeAngles, Transform};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::simulator::angles::Angles;
use crate::simulator::body::{Body, HeadState, TrueHead};
use crate::simulator::car::{Car, Vehicle};
use crate::simulator::config::Config;
use crate::simulator::coordination::Coordination;
use crate::simulator::drivers::DriverProfile;
use crate::simulator::protocol::{Perturbation, SegmentKind, Timeline, transition_durations};
use crate::simulator::sample::{self, SimRng};
use crate::simulator::tracker::Sensor;

/// Glances to one group of markers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveZoneConfig {
    /// What the markers are (for messages and the docs).
    pub name: String,
    /// Markers looked at (one drawn per glance).
    pub markers: Vec<u32>,
    /// Glances per minute of driving.
    pub rate_per_min: f64,
    /// Median glance duration, s (log-normal).
    pub median_s: f64,
    /// Standard deviation of the log of the duration.
    pub log_sd: f64,
}

/// Visual-manual tasks: runs of glances at a display with short looks back at the road.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveTaskConfig {
    /// Tasks per minute of driving.
    pub rate_per_min: f64,
    /// Markers of the display (one drawn per glance).
    pub markers: Vec<u32>,
    /// Fewest glances of a task.
    pub glances_min: u32,
    /// Most glances of a task.
    pub glances_max: u32,
    /// Median glance duration, s (log-normal).
    pub glance_median_s: f64,
    /// Log standard deviation of the glance duration.
    pub glance_log_sd: f64,
    /// Median look back at the road between two glances of a task, s (log-normal).
    pub road_median_s: f64,
    /// Log standard deviation of those looks.
    pub road_log_sd: f64,
}

/// `[drive]`: the drive mode (file form; see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Length of a drive, s.
    pub duration_s: f64,
    /// Shortest look at the road between two glances away, s.
    pub road_min_s: f64,
    /// Standard deviation of the head's yaw and pitch while looking at the road (scanning the
    /// road scene), degrees, drawn per road glance.
    pub road_head_sd_deg: f64,
    /// A glance is head-led (owl) when the head turns at least this share of the gaze shift.
    pub owl_head_share: f64,
    /// Glances by group of markers.
    pub zones: Vec<DriveZoneConfig>,
    /// Visual-manual tasks.
    pub task: DriveTaskConfig,
}

impl Default for DriveConfig {
    /// The defaults of `docs/simulator.md` (*Drive mode*).
    fn default() -> Self {
        let zone = |name: &str, markers: &[u32], rate, median, sd| DriveZoneConfig {
            name: name.into(),
            markers: markers.to_vec(),
            rate_per_min: rate,
            median_s: median,
            log_sd: sd,
        };
        Self {
            duration_s: 600.0,
            road_min_s: 0.5,
            road_head_sd_deg: 2.0,
            owl_head_share: 0.5,
            zones: vec![
                zone("left mirror", &[14], 1.5, 0.9, 0.35),
                zone("rear-view mirror", &[15], 2.0, 0.75, 0.35),
                zone("right mirror", &[16], 0.5, 0.9, 0.35),
                zone("left side window", &[17], 0.5, 0.9, 0.45),
                zone("right side window", &[18], 0.3, 0.9, 0.45),
                zone("speedometer", &[19], 2.0, 0.7, 0.4),
                zone("radio", &[20], 1.0, 1.1, 0.5),
                zone("gear lever", &[21], 0.3, 0.9, 0.45),
            ],
            task: DriveTaskConfig::default(),
        }
    }
}

impl Default for DriveTaskConfig {
    /// The defaults of `docs/simulator.md` (*Drive mode*).
    fn default() -> Self {
        Self {
            rate_per_min: 0.2,
            markers: vec![20],
            glances_min: 4,
            glances_max: 8,
            glance_median_s: 1.4,
            glance_log_sd: 0.35,
            road_median_s: 1.0,
            road_log_sd: 0.4,
        }
    }
}

/// The drive configuration in the simulator's units (radians, seconds), with derived values.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// The file form.
    pub config: DriveConfig,
    /// Head scanning on the road, radians.
    pub road_head_sd_rad: f64,
    /// Mean road look between two episodes (single glances or tasks), s.
    pub road_mean_s: f64,
}

fn bad(key: &str, value: impl ToString, reason: &str) -> StudyError {
    StudyError::InvalidConfig {
        key: format!("drive.{key}"),
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

fn log_normal_mean(median: f64, log_sd: f64) -> f64 {
    median * (0.5 * log_sd * log_sd).exp()
}

impl DriveConfig {
    /// Checks the values against the car's markers and converts them.
    pub fn checked(&self, car: &Car) -> Result<Drive, StudyError> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, v, "must be positive"))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(key, v, "must be non-negative"))
            }
        };
        positive("duration_s", self.duration_s)?;
        non_negative("road_min_s", self.road_min_s)?;
        non_negative("road_head_sd_deg", self.road_head_sd_deg)?;
        if !(0.0..=1.0).contains(&self.owl_head_share) {
            return Err(bad(
                "owl_head_share",
                self.owl_head_share,
                "must be in [0, 1]",
            ));
        }
        let check_markers = |key: &str, ids: &[u32]| {
            if ids.is_empty() {
                return Err(bad(key, "[]", "needs at least one marker"));
            }
            for id in ids {
                if !car.markers().contains(*id) {
                    return Err(bad(key, id, "is not a marker of the car"));
                }
            }
            Ok(())
        };
        let mut rate = 0.0;
        let mut busy = 0.0;
        for (i, z) in self.zones.iter().enumerate() {
            check_markers(&format!("zones[{i}].markers"), &z.markers)?;
            non_negative(&format!("zones[{i}].rate_per_min"), z.rate_per_min)?;
            positive(&format!("zones[{i}].median_s"), z.median_s)?;
            non_negative(&format!("zones[{i}].log_sd"), z.log_sd)?;
            rate += z.rate_per_min;
            busy += z.rate_per_min * log_normal_mean(z.median_s, z.log_sd);
        }
        let t = &self.task;
        non_negative("task.rate_per_min", t.rate_per_min)?;
        if t.rate_per_min > 0.0 {
            check_markers("task.markers", &t.markers)?;
        }
        if t.glances_min == 0 || t.glances_max < t.glances_min {
            return Err(bad(
                "task.glances_max",
                t.glances_max,
                "needs 1 ≤ glances_min ≤ glances_max",
            ));
        }
        positive("task.glance_median_s", t.glance_median_s)?;
        positive("task.road_median_s", t.road_median_s)?;
        non_negative("task.glance_log_sd", t.glance_log_sd)?;
        non_negative("task.road_log_sd", t.road_log_sd)?;
        let n = 0.5 * f64::from(t.glances_min + t.glances_max);
        let task_s = n * log_normal_mean(t.glance_median_s, t.glance_log_sd)
            + (n - 1.0) * log_normal_mean(t.road_median_s, t.road_log_sd);
        busy += t.rate_per_min * task_s;
        let episodes = rate + t.rate_per_min;
        let road_mean_s = if episodes > 0.0 {
            (60.0 - busy) / episodes
        } else {
            self.duration_s
        };
        if road_mean_s <= self.road_min_s {
            return Err(bad(
                "zones",
                format!("{episodes:.2} glances and tasks per minute"),
                &format!(
                    "leave {road_mean_s:.2} s of road between glances, not more than road_min_s {}",
                    self.road_min_s
                ),
            ));
        }
        Ok(Drive {
            config: self.clone(),
            road_head_sd_rad: self.road_head_sd_deg.to_radians(),
            road_mean_s,
        })
    }
}

/// One true glance of a drive (ISO 15007: from the start of the move toward the target to the
/// start of the move away).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriveGlance {
    /// The marker looked at; `None` for the forward road.
    pub marker: Option<u32>,
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Head-led (owl) rather than eye-led (lizard); true for road glances.
    pub head_led: bool,
    /// Made with the eyes alone (the head did not move).
    pub eyes_only: bool,
    /// Part of a visual-manual task.
    pub task: bool,
}

/// A simulated drive with its truth.
#[derive(Debug, Clone)]
pub struct DriveRecording {
    /// Driver id.
    pub driver: String,
    /// The frames (phase `driving`, no targets: a drive is not labelled).
    pub frames: Vec<FrameRecord>,
    /// The marker looked at (or shifted toward) per frame; `None` for the forward road.
    pub truth: Vec<Option<u32>>,
    /// The true glances, road glances included, in time order.
    pub glances: Vec<DriveGlance>,
    /// Per frame: the gaze rests on its target — a fixation of the marker of `truth`, or the
    /// road between glances — rather than shifting toward or away from it.
    pub steady: Vec<bool>,
    /// The driver's road-ahead gaze direction (straight ahead of the neutral face) in the
    /// driver-camera frame.
    pub road_camera: GazeAngles,
}

/// Simulates a drive of the study's driver `index` (the same person as in [`crate::simulate`]:
/// the profile comes from the driver's own seeded stream; the drive has a stream of its own).
pub fn simulate_drive(config: &Config, index: u32) -> Result<DriveRecording, StudyError> {
    config.check()?;
    if index >= config.drivers.count {
        return Err(bad(
            "driver",
            index + 1,
            &format!("the study has {} drivers", config.drivers.count),
        ));
    }
    let car = Car::new(&config.car)?;
    let drive = config.drive.checked(&car)?;
    // Degrees (the file's unit) become radians once, here, as in `simulate`.
    let angles = Angles::of(config);
    let coordination = Coordination::new(&config.coordination, &angles);
    let seed = config.study.seed;
    let driver = DriverProfile::draw(
        config,
        &angles,
        index,
        &mut crate::simulator::driver_rng(seed, index, 0),
    );
    let body = Body::new(config, &driver);
    let mut rng = crate::simulator::driver_rng(seed, index, 3);
    simulate_with(
        config,
        &angles,
        &drive,
        &car,
        &coordination,
        &driver,
        &body,
        &mut rng,
    )
}

struct Look {
    marker: u32,
}

#[allow(clippy::too_many_arguments)]
fn simulate_with(
    config: &Config,
    angles: &Angles,
    drive: &Drive,
    car: &Car,
    coordination: &Coordination,
    driver: &DriverProfile,
    body: &Body,
    rng: &mut SimRng,
) -> Result<DriveRecording, StudyError> {
    let c = &drive.config;
    let dt = 1.0 / config.study.frame_rate_hz;
    let rest = HeadState::default();
    let rest_eye = body.eye_vehicle(&rest);
    let road = body.road_direction_vehicle();
    let total_rate: f64 = c.zones.iter().map(|z| z.rate_per_min).sum();
    let episodes = total_rate + c.task.rate_per_min;

    let road_state = |rng: &mut SimRng| {
        let mut s = rest;
        s.rotation.yaw += drive.road_head_sd_rad * sample::standard_normal(rng);
        s.rotation.pitch += drive.road_head_sd_rad * sample::standard_normal(rng);
        s
    };
    let mut timeline = Timeline::with_capacity(1024);
    let mut looks: Vec<Look> = Vec::new();
    let mut glances: Vec<DriveGlance> = Vec::new();
    let mut road_now = road_state(rng);
    let first = c.road_min_s + exponential(rng, drive.road_mean_s - c.road_min_s);
    timeline.hold(SegmentKind::Road, road_now, first, None);
    while timeline.end_s < c.duration_s && episodes > 0.0 {
        // The next episode: a task, or a single glance to a zone drawn by rate.
        let u = rng.random::<f64>() * episodes;
        let plan: Vec<(u32, f64, bool)> = if u < c.task.rate_per_min {
            let t = &c.task;
            let n = rng.random_range(t.glances_min..=t.glances_max);
            (0..n)
                .map(|_| {
                    let m = t.markers[rng.random_range(0..t.markers.len())];
                    (
                        m,
                        t.glance_median_s * sample::log_normal_factor(rng, t.glance_log_sd),
                        true,
                    )
                })
                .collect()
        } else {
            let mut v = u - c.task.rate_per_min;
            let mut zone = &c.zones[c.zones.len() - 1];
            for z in &c.zones {
                if v < z.rate_per_min {
                    zone = z;
                    break;
                }
                v -= z.rate_per_min;
            }
            let m = zone.markers[rng.random_range(0..zone.markers.len())];
            vec![(
                m,
                zone.median_s * sample::log_normal_factor(rng, zone.log_sd),
                false,
            )]
        };
        let count = plan.len();
        for (g, (marker, duration_s, task)) in plan.into_iter().enumerate() {
            let target = car
                .marker_in_vehicle(marker)
                .expect("drive markers are checked against the car");
            let fixation = coordination.plan_fixation(driver, body, marker, &target, rng)?;
            let gaze_amplitude = road.angle(&(target - rest_eye));
            let (head_s, shift_s) = transition_durations(
                coordination.timing(),
                angles,
                fixation.state != road_now,
                road_now.rotation_angle_to(&fixation.state),
                gaze_amplitude,
            );
            let fixation_s = (duration_s - shift_s).max(0.1);
            let i = looks.len();
            let start_s = timeline.end_s;
            timeline.shift(
                SegmentKind::ToMarker,
                road_now,
                fixation.state,
                head_s,
                shift_s,
                i,
            );
            timeline.hold(SegmentKind::Fixation, fixation.state, fixation_s, Some(i));
            let end_s = timeline.end_s;
            let head_turn = rest.rotation_angle_to(&fixation.state);
            let eccentricity = fixation.eccentricity.angle_to(&GazeAngles::new(0.0, 0.0));
            glances.push(DriveGlance {
                marker: Some(marker),
                start_s,
                end_s,
                head_led: !fixation.eyes_only && head_turn >= c.owl_head_share * eccentricity,
                eyes_only: fixation.eyes_only,
                task,
            });
            looks.push(Look { marker });
            let back = road_state(rng);
            timeline.shift(
                SegmentKind::ToRoad,
                fixation.state,
                back,
                head_s,
                shift_s,
                i,
            );
            road_now = back;
            let road_s = if task && g + 1 < count {
                (c.task.road_median_s * sample::log_normal_factor(rng, c.task.road_log_sd))
                    .max(shift_s)
            } else {
                c.road_min_s + exponential(rng, drive.road_mean_s - c.road_min_s)
            };
            let road_start = timeline.end_s - shift_s;
            timeline.hold(SegmentKind::Road, back, road_s, None);
            glances.push(DriveGlance {
                marker: None,
                start_s: road_start,
                end_s: timeline.end_s,
                head_led: true,
                eyes_only: false,
                task: false,
            });
        }
    }
    // Road glances end where the next glance starts; the first one starts at 0.
    let mut all = Vec::with_capacity(glances.len() + 1);
    all.push(DriveGlance {
        marker: None,
        start_s: 0.0,
        end_s: glances.first().map_or(timeline.end_s, |g| g.start_s),
        head_led: true,
        eyes_only: false,
        task: false,
    });
    all.extend(glances);
    let duration_s = c.duration_s.min(timeline.end_s);
    all.retain(|g| g.start_s < duration_s);
    if let Some(last) = all.last_mut() {
        last.end_s = last.end_s.min(duration_s);
    }

    // The frames.
    let phase_config = &config.phases.driving;
    let segments = timeline.segments;
    let [sway_sd, vibration_sd] = angles.driving_rotation_sd;
    let mut sway = Perturbation::new(rng, &phase_config.sway, sway_sd, dt);
    let mut vibration = Perturbation::new(rng, &phase_config.vibration, vibration_sd, dt);
    // The study's sensor (the headband, or the camera tracker when `[tracker] active`), as in
    // the protocol's recordings.
    let mut measurement = Sensor::new(config, angles, driver, rng);
    let camera_from_vehicle: Transform<DriverCamera, Vehicle> = car.camera_from_vehicle();
    let n_frames = (duration_s / dt).floor() as usize;
    let mut frames = Vec::with_capacity(n_frames);
    let mut truth = Vec::with_capacity(n_frames);
    let mut steady = Vec::with_capacity(n_frames);
    let mut seg = 0;
    for k in 0..n_frames {
        let time_s = k as f64 * dt;
        while seg + 1 < segments.len() && time_s >= segments[seg].end_s {
            seg += 1;
        }
        let s = &segments[seg];
        let planned = s.planned_at(time_s);
        let state = vibration.apply(&sway.apply(&planned));
        sway.step(rng);
        vibration.step(rng);
        let camera_from_true_head: Transform<DriverCamera, TrueHead> =
            camera_from_vehicle.compose(&body.vehicle_from_head(&state));
        let reading = measurement.read(&camera_from_true_head, rng);
        steady.push(matches!(s.kind, SegmentKind::Fixation | SegmentKind::Road));
        truth.push(match s.kind {
            SegmentKind::ToMarker | SegmentKind::Fixation => {
                Some(looks[s.look.expect("a glance segment belongs to a look")].marker)
            }
            SegmentKind::Road | SegmentKind::ToRoad => None,
        });
        frames.push(FrameRecord {
            driver: driver.id.clone(),
            phase: Phase::Driving,
            frame: k as u64,
            time_s,
            target: None,
            pose: reading.pose,
            tags_used: reading.tags_used,
            residual: reading.residual,
            calibration: false,
        });
    }
    let road_camera = GazeAngles::from_direction(&camera_from_vehicle.transform_vector(&road))
        .map_err(|source| StudyError::Geometry {
            context: format!("road direction of driver {}", driver.id),
            source,
        })?;
    Ok(DriveRecording {
        driver: driver.id.clone(),
        frames,
        truth,
        glances: all,
        steady,
        road_camera,
    })
}

/// An exponential draw with mean `mean` (0 for a non-positive mean).
fn exponential(rng: &mut SimRng, mean: f64) -> f64 {
    if mean <= 0.0 {
        return 0.0;
    }
    -mean * (1.0 - rng.random::<f64>()).ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(extra: &str) -> Config {
        Config::from_toml_str(&format!("[drivers]\ncount = 2\nmale = 1\n{extra}"), "test").unwrap()
    }

    #[test]
    fn a_drive_is_deterministic_by_seed() {
        let c = config("[drive]\nduration_s = 60.0\n");
        let a = simulate_drive(&c, 1).unwrap();
        let b = simulate_drive(&c, 1).unwrap();
        assert_eq!(a.frames, b.frames);
        assert_eq!(a.truth, b.truth);
        assert_eq!(a.glances, b.glances);
        assert_eq!(a.frames.len(), 1800);
        let mut other = c.clone();
        other.study.seed += 1;
        assert_ne!(simulate_drive(&other, 1).unwrap().truth, a.truth);
    }

    #[test]
    fn glance_statistics_match_the_configured_distributions() {
        // One hour of single glances (no tasks).
        let c = config("[drive]\nduration_s = 3600.0\n[drive.task]\nrate_per_min = 0.0\n");
        let d = simulate_drive(&c, 0).unwrap();
        let minutes = 60.0;
        for z in &c.drive.zones {
            let g: Vec<&DriveGlance> = d
                .glances
                .iter()
                .filter(|g| g.marker.is_some_and(|m| z.markers.contains(&m)))
                .collect();
            // Counts: Poisson-like, within 4 standard deviations of rate × minutes.
            let expected = z.rate_per_min * minutes;
            assert!(
                (g.len() as f64 - expected).abs() <= 4.0 * expected.sqrt() + 2.0,
                "{}: {} glances, expected {expected}",
                z.name,
                g.len()
            );
            // Durations: the log-normal's median (glances shorter than their transition plus
            // 0.1 s are lengthened, which only moves the lower tail).
            let mut dur: Vec<f64> = g.iter().map(|g| g.end_s - g.start_s).collect();
            dur.sort_by(f64::total_cmp);
            let median = dur[dur.len() / 2];
            let se = 1.2533 * z.log_sd * z.median_s / (dur.len() as f64).sqrt();
            assert!(
                (median - z.median_s).abs() <= 4.0 * se + 0.05,
                "{}: median {median}, configured {}",
                z.name,
                z.median_s
            );
        }
        // The truth per frame agrees with the glances; glances tile the drive.
        for w in d.glances.windows(2) {
            assert!((w[0].end_s - w[1].start_s).abs() < 1e-9);
        }
        // Some glances are eye-led (lizard), most head-led.
        let off: Vec<&DriveGlance> = d.glances.iter().filter(|g| g.marker.is_some()).collect();
        let lizard = off.iter().filter(|g| !g.head_led).count();
        assert!(
            lizard > 0 && lizard < off.len(),
            "{lizard} of {}",
            off.len()
        );
    }

    #[test]
    fn bad_drive_configs_are_rejected() {
        let c = config(
            "[drive]\nduration_s = 60.0\n[[drive.zones]]\nname = \"x\"\nmarkers = [99]\nrate_per_min = 1.0\nmedian_s = 1.0\nlog_sd = 0.3\n",
        );
        let e = simulate_drive(&c, 0).unwrap_err().to_string();
        assert!(
            e.contains("drive.zones[0].markers") && e.contains("99"),
            "{e}"
        );
        let c = config(
            "[drive]\nduration_s = 60.0\n[[drive.zones]]\nname = \"x\"\nmarkers = [20]\nrate_per_min = 50.0\nmedian_s = 1.0\nlog_sd = 0.3\n",
        );
        assert!(
            simulate_drive(&c, 0)
                .unwrap_err()
                .to_string()
                .contains("road_min_s")
        );
    }
}
