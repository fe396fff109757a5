//! The protocol of one phase for one driver (paper, Sec. III): every marker `looks_per_marker`
//! times in random order; each look is road → transition (saccade and minimum-jerk head
//! movement) → fixation (the only labelled frames) → transition back → road. Frames are sampled
//! at the camera rate; postural sway and vehicle vibration perturb the head throughout, and the
//! headband measures it.

use gazemap_formats::{FrameRecord, Phase};
use gazemap_geometry::{DriverCamera, HeadPose, Transform};
use rand::seq::SliceRandom;

use crate::StudyError;
use crate::simulator::angles::Angles;
use crate::simulator::body::{Body, HeadState, TrueHead};
use crate::simulator::car::{Car, Vehicle};
use crate::simulator::config::{Config, MotionNoise, PhaseConfig, TimingConfig};
use crate::simulator::coordination::{Coordination, FixationPlan};
use crate::simulator::drivers::DriverProfile;
use crate::simulator::measurement::Dropout;
use crate::simulator::sample::{self, OrnsteinUhlenbeck, SimRng};
use crate::simulator::tracker::Sensor;

/// The part of a look a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentKind {
    /// Looking at the road (driving) or straight ahead (parked), between looks.
    Road,
    /// The gaze shift from the road to the marker.
    ToMarker,
    /// The fixation of the marker: labelled.
    Fixation,
    /// The gaze shift back to the road.
    ToRoad,
}

/// The truth behind one frame (what the simulator knows and a recording does not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// The true (anatomical) head pose, `camera_from_true_head` as a 6-D pose.
    pub true_head: HeadPose,
    /// The headband's central-tag pose without measurement noise.
    pub exact_head: HeadPose,
    /// The part of the look.
    pub segment: SegmentKind,
    /// Index of the look in [`Recording::looks`], for frames of a look.
    pub look: Option<usize>,
    /// Why the frame has no pose, if it has none.
    pub dropout: Dropout,
}

/// One look at a marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LookTruth {
    /// The marker.
    pub marker: u32,
    /// The planned fixation (head state, eye-in-head angles, …).
    pub plan: FixationPlan,
    /// Start of the fixation, s.
    pub fixation_start_s: f64,
    /// End of the fixation, s.
    pub fixation_end_s: f64,
}

/// One driver's recording of one phase, with its truth.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// The frames, as the frames file holds them.
    pub frames: Vec<FrameRecord>,
    /// The truth of each frame (same order).
    pub truth: Vec<FrameTruth>,
    /// The looks, in order.
    pub looks: Vec<LookTruth>,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Segment {
    pub(crate) start_s: f64,
    pub(crate) end_s: f64,
    pub(crate) kind: SegmentKind,
    pub(crate) from: HeadState,
    pub(crate) to: HeadState,
    pub(crate) head_duration_s: f64,
    pub(crate) look: Option<usize>,
}

impl Segment {
    /// The planned head state at `time_s` within the segment: held during road and fixation
    /// segments, a minimum-jerk move from `from` to `to` during transitions.
    pub(crate) fn planned_at(&self, time_s: f64) -> HeadState {
        match self.kind {
            SegmentKind::Road | SegmentKind::Fixation => self.from,
            SegmentKind::ToMarker | SegmentKind::ToRoad => {
                let progress = if self.head_duration_s > 0.0 {
                    (time_s - self.start_s) / self.head_duration_s
                } else {
                    1.0
                };
                self.from.lerp(&self.to, minimum_jerk(progress))
            }
        }
    }
}

/// The segments of a recording, end to end.
pub(crate) struct Timeline {
    pub(crate) segments: Vec<Segment>,
    pub(crate) end_s: f64,
}

impl Timeline {
    pub(crate) fn with_capacity(n: usize) -> Self {
        Self {
            segments: Vec::with_capacity(n),
            end_s: 0.0,
        }
    }

    /// A segment where the head holds `state` for `duration_s`.
    pub(crate) fn hold(
        &mut self,
        kind: SegmentKind,
        state: HeadState,
        duration_s: f64,
        look: Option<usize>,
    ) {
        self.push(kind, state, state, 0.0, duration_s, look);
    }

    /// A gaze shift of `duration_s` whose head movement takes `head_s`.
    pub(crate) fn shift(
        &mut self,
        kind: SegmentKind,
        from: HeadState,
        to: HeadState,
        head_s: f64,
        duration_s: f64,
        look: usize,
    ) {
        self.push(kind, from, to, head_s, duration_s, Some(look));
    }

    fn push(
        &mut self,
        kind: SegmentKind,
        from: HeadState,
        to: HeadState,
        head_duration_s: f64,
        duration_s: f64,
        look: Option<usize>,
    ) {
        self.segments.push(Segment {
            start_s: self.end_s,
            end_s: self.end_s + duration_s,
            kind,
            from,
            to,
            head_duration_s,
            look,
        });
        self.end_s += duration_s;
    }
}

/// The minimum-jerk profile `10s³ − 15s⁴ + 6s⁵` (Flash & Hogan 1985), `s` clamped to [0, 1].
pub fn minimum_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// Durations (head movement, whole transition) of a gaze shift with these amplitudes (radians);
/// `head_moves` is false when the head stays still (eyes-only glance without lean).
pub(crate) fn transition_durations(
    timing: &TimingConfig,
    angles: &Angles,
    head_moves: bool,
    head_amplitude: f64,
    gaze_amplitude: f64,
) -> (f64, f64) {
    let head = if head_moves {
        timing.head_base_s + angles.head_per_rad_s * head_amplitude
    } else {
        0.0
    };
    let saccade = timing.saccade_base_s + angles.saccade_per_rad_s * gaze_amplitude;
    (head, head.max(saccade))
}

/// The driver's context for simulating phases.
pub struct DriverContext<'a> {
    /// The study.
    pub config: &'a Config,
    /// The study's angles in radians.
    pub angles: &'a Angles,
    /// The car.
    pub car: &'a Car,
    /// The coordination model.
    pub coordination: &'a Coordination,
    /// The driver.
    pub driver: &'a DriverProfile,
    /// The driver's body.
    pub body: Body,
}

impl DriverContext<'_> {
    /// Simulates one phase with `rng` (the driver's stream for this phase).
    pub fn record(&self, phase: Phase, rng: &mut SimRng) -> Result<Recording, StudyError> {
        let config = self.config;
        let phase_config: &PhaseConfig = match phase {
            Phase::Parked => &config.phases.parked,
            Phase::Driving => &config.phases.driving,
        };
        let dt = 1.0 / config.study.frame_rate_hz;

        // The order of the looks: every marker looks_per_marker times, shuffled.
        let mut order: Vec<u32> = self
            .car
            .markers()
            .iter()
            .flat_map(|m| std::iter::repeat_n(m.id, config.study.looks_per_marker as usize))
            .collect();
        order.shuffle(rng);

        // The timeline.
        let rest = HeadState::default();
        let rest_eye = self.body.eye_vehicle(&rest);
        let road = self.body.road_direction_vehicle();
        let mut timeline = Timeline::with_capacity(4 * order.len() + 1);
        let mut looks = Vec::with_capacity(order.len());
        let road_s = sample::uniform(rng, phase_config.between_looks_s);
        timeline.hold(SegmentKind::Road, rest, road_s, None);
        for (i, &marker) in order.iter().enumerate() {
            let target = self
                .car
                .marker_in_vehicle(marker)
                .expect("the order holds the car's markers");
            let plan =
                self.coordination
                    .plan_fixation(self.driver, &self.body, marker, &target, rng)?;
            let gaze_amplitude = road.angle(&(target - rest_eye));
            let (head_s, shift_s) = transition_durations(
                self.coordination.timing(),
                self.angles,
                plan.state != rest,
                rest.rotation_angle_to(&plan.state),
                gaze_amplitude,
            );
            let fixation_s = sample::uniform(rng, phase_config.fixation_s);
            let road_s = sample::uniform(rng, phase_config.between_looks_s);
            timeline.shift(SegmentKind::ToMarker, rest, plan.state, head_s, shift_s, i);
            let fixation_start_s = timeline.end_s;
            timeline.hold(SegmentKind::Fixation, plan.state, fixation_s, Some(i));
            looks.push(LookTruth {
                marker,
                plan,
                fixation_start_s,
                fixation_end_s: timeline.end_s,
            });
            timeline.shift(SegmentKind::ToRoad, plan.state, rest, head_s, shift_s, i);
            timeline.hold(SegmentKind::Road, rest, road_s, None);
        }
        let total_s = timeline.end_s;
        let segments = timeline.segments;

        // The frames.
        let [sway_sd, vibration_sd] = match phase {
            Phase::Parked => self.angles.parked_rotation_sd,
            Phase::Driving => self.angles.driving_rotation_sd,
        };
        let mut sway = Perturbation::new(rng, &phase_config.sway, sway_sd, dt);
        let mut vibration = Perturbation::new(rng, &phase_config.vibration, vibration_sd, dt);
        let mut measurement = Sensor::new(config, self.angles, self.driver, rng);
        let camera_from_vehicle: Transform<DriverCamera, Vehicle> = self.car.camera_from_vehicle();
        let n_frames = (total_s / dt).ceil() as usize;
        let mut frames = Vec::with_capacity(n_frames);
        let mut truth = Vec::with_capacity(n_frames);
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
                camera_from_vehicle.compose(&self.body.vehicle_from_head(&state));
            let reading = measurement.read(&camera_from_true_head, rng);
            let target = (s.kind == SegmentKind::Fixation)
                .then(|| looks[s.look.expect("a fixation belongs to a look")].marker);
            frames.push(FrameRecord {
                driver: self.driver.id.clone(),
                phase,
                frame: k as u64,
                time_s,
                target,
                pose: reading.pose,
                tags_used: reading.tags_used,
                residual: reading.residual,
                calibration: false,
            });
            truth.push(FrameTruth {
                true_head: pose_of(&camera_from_true_head),
                exact_head: HeadPose::from_camera_from_head(
                    &measurement.exact_pose(&camera_from_true_head),
                ),
                segment: s.kind,
                look: s.look,
                dropout: reading.dropout,
            });
        }
        Ok(Recording {
            driver: self.driver.id.clone(),
            phase,
            frames,
            truth,
            looks,
        })
    }
}

pub(crate) fn pose_of(camera_from_true_head: &Transform<DriverCamera, TrueHead>) -> HeadPose {
    // The 6-D parametrization does not depend on which head frame it describes.
    HeadPose::from_camera_from_head(&camera_from_true_head.relabel())
}

/// Sway or vibration: Ornstein–Uhlenbeck perturbations of the head angles and pivot position.
pub(crate) struct Perturbation {
    rotation: OrnsteinUhlenbeck<3>,
    translation: OrnsteinUhlenbeck<3>,
}

impl Perturbation {
    /// `rotation_sd`: `noise.rotation_sd_deg` in radians.
    pub(crate) fn new(rng: &mut SimRng, noise: &MotionNoise, rotation_sd: f64, dt: f64) -> Self {
        Self {
            rotation: OrnsteinUhlenbeck::new(rng, rotation_sd, noise.time_constant_s, dt),
            translation: OrnsteinUhlenbeck::new(
                rng,
                noise.translation_sd_mm * 1e-3,
                noise.time_constant_s,
                dt,
            ),
        }
    }

    pub(crate) fn apply(&self, state: &HeadState) -> HeadState {
        let [pitch, yaw, roll] = self.rotation.value();
        let mut out = *state;
        out.rotation.pitch += pitch;
        out.rotation.yaw += yaw;
        out.rotation.roll += roll;
        out.translation_vehicle_m += nalgebra::Vector3::from(self.translation.value());
        out
    }

    pub(crate) fn step(&mut self, rng: &mut SimRng) {
        self.rotation.step(rng);
        self.translation.step(rng);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_jerk_has_the_textbook_shape() {
        assert_eq!(minimum_jerk(0.0), 0.0);
        assert_eq!(minimum_jerk(1.0), 1.0);
        assert!((minimum_jerk(0.5) - 0.5).abs() < 1e-15);
        // Peak velocity 15/8 at the midpoint (d/ds of the polynomial), zero at the ends.
        let h = 1e-6;
        let v = |s: f64| (minimum_jerk(s + h) - minimum_jerk(s - h)) / (2.0 * h);
        assert!((v(0.5) - 1.875).abs() < 1e-6);
        assert!(v(h) < 1e-9 && v(1.0 - h) < 1e-9);
        // Monotonic.
        let mut last = 0.0;
        for i in 1..=100 {
            let y = minimum_jerk(i as f64 / 100.0);
            assert!(y > last);
            last = y;
        }
    }
}
