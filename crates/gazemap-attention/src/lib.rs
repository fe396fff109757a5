//! Where the attention goes: gaze-zone probabilities, temporal smoothing, glances and
//! distraction events on top of the gaze model (docs/attention.md).
//!
//! # Overview
//!
//! - [`zones`]: the areas of interest ([`ZoneSet`]: marker cells merged by group, or a zones
//!   file with polygons) and the mass of a predicted gaze distribution in each
//!   ([`ZoneSet::masses`], sums to 1).
//! - [`hmm`]: the hidden Markov model over zones ([`ZoneHmm`]): dwell-time transitions,
//!   scaled-likelihood emissions, causal filter, forward–backward smoother, path sampling.
//! - [`glances`]: ISO 15007 glances of a zone sequence and their statistics.
//! - [`events`]: the AttenD buffer, long distractions and visual-attention time sharing.
//! - [`analyse`] (recordings: every decoding, with the uncertainty of counts and durations from
//!   sampled paths) and [`StreamAttention`] (live streams: causal, one frame at a time).
//! - [`running`]: [`RunningAttention`], the zone filter of `gazemap predict`'s records (every
//!   driver and phase of a stream, causal, no history kept).
//! - [`evaluate`]: zone accuracy, calibration, glance and event detection against a truth.
//! - [`timeline`]: the timeline figure (PNG bytes).
//!
//! The crate does no I/O: the binary reads frames, models and zones files and writes the
//! outputs through `gazemap-formats`.
//!
//! ```
//! use gazemap_attention::{analyse, AttentionParams, RecordingInput, ZoneSet, ZoneHmm};
//! use gazemap_formats::{ZonesFile, Phase};
//! use std::path::Path;
//!
//! // Two polygon zones (road straight ahead, radio low to the right) and "elsewhere".
//! let zones = ZonesFile::parse(Path::new("zones.json"), r#"{"schema": "gazemap.zones/1",
//!   "frame": "driver_camera", "zones": [
//!   {"name": "forward_road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]},
//!   {"name": "infotainment", "role": "off_road", "polygon_deg": [[-40,-40],[-10,-40],[-10,-15],[-40,-15]]}]}"#)?;
//! let zones = ZoneSet::from_file(&zones, None)?;
//! // 12 s at 10 Hz: the model puts all mass on the road, except 4 s on the radio.
//! let k = zones.len();
//! let mut masses = Vec::new();
//! for i in 0..120 {
//!     let mut m = vec![0.0; k];
//!     m[if (40..80).contains(&i) { 1 } else { 0 }] = 1.0;
//!     masses.push(Some(m));
//! }
//! let input = RecordingInput {
//!     driver: "d01".into(),
//!     phase: Phase::Driving,
//!     times: (0..120).map(|i| i as f64 * 0.1).collect(),
//!     masses,
//! };
//! let params = AttentionParams::default();
//! let hmm = ZoneHmm::new(&zones, &params.hmm);
//! let a = analyse(&zones, &hmm, &params, &input)?;
//! let s = a.smoothed.as_ref().unwrap();
//! assert_eq!(s.glances.len(), 3);
//! assert_eq!(s.events.iter().filter(|e| e.kind.as_str() == "long_distraction").count(), 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod drives;
mod error;
pub mod evaluate;
pub mod events;
pub mod glances;
pub mod hmm;
pub mod output;
pub mod running;
pub mod timeline;
pub mod zones;

pub use error::AttentionError;
pub use events::{AttendBuffer, Event, EventKind, EventParams};
pub use glances::{Glance, MIN_GLANCE_S, ZoneGlanceStats};
pub use hmm::{CausalFilter, EmissionPrior, HmmParams, ZoneHmm};
pub use running::{Prediction, RunningAttention, RunningFrame};
pub use zones::{AngleGaussian, MassWorkspace, Zone, ZoneRoleName, ZoneSet};

use gazemap_formats::Phase;

/// Parameters of the attention analysis.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AttentionParams {
    /// The HMM.
    pub hmm: HmmParams,
    /// The distraction rules.
    pub events: EventParams,
    /// Shortest glance, s.
    pub min_glance_s: f64,
    /// Posterior zone paths drawn for the uncertainty (0: none).
    pub samples: usize,
    /// Seed of the path sampling.
    pub seed: u64,
    /// Window of the per-window statistics, s.
    pub window_s: f64,
}

impl Default for AttentionParams {
    fn default() -> Self {
        Self {
            hmm: HmmParams::default(),
            events: EventParams::default(),
            min_glance_s: MIN_GLANCE_S,
            samples: 100,
            seed: 0,
            window_s: 60.0,
        }
    }
}

impl AttentionParams {
    /// Checks every parameter.
    pub fn check(&self) -> Result<(), AttentionError> {
        self.hmm.check()?;
        self.events.check()?;
        if !(self.min_glance_s.is_finite() && self.min_glance_s >= 0.0) {
            return Err(AttentionError::InvalidParameter {
                key: "min_glance_s".into(),
                value: self.min_glance_s.to_string(),
                reason: "must be a non-negative number of seconds".into(),
            });
        }
        if !(self.window_s.is_finite() && self.window_s > 0.0) {
            return Err(AttentionError::InvalidParameter {
                key: "window_s".into(),
                value: self.window_s.to_string(),
                reason: "must be a positive number of seconds".into(),
            });
        }
        Ok(())
    }
}

/// The frames of one recording (one driver and phase), in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInput {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame times, s (increasing).
    pub times: Vec<f64>,
    /// Zone masses per frame ([`ZoneSet::masses`]), `None` for a frame without a prediction.
    pub masses: Vec<Option<Vec<f64>>>,
}

/// Checks that times exist and increase.
pub fn check_times(
    driver: &str,
    phase: Phase,
    frames: &[u64],
    times: &[f64],
) -> Result<(), AttentionError> {
    for (i, &t) in times.iter().enumerate() {
        if !t.is_finite() {
            return Err(AttentionError::NoTimestamp {
                driver: driver.into(),
                phase,
                frame: frames.get(i).copied().unwrap_or(i as u64),
                time_s: t,
            });
        }
        if i > 0 && t <= times[i - 1] {
            return Err(AttentionError::TimeNotIncreasing {
                driver: driver.into(),
                phase,
                frame: frames.get(i).copied().unwrap_or(i as u64),
                time_s: t,
                previous_s: times[i - 1],
            });
        }
    }
    Ok(())
}

/// How a zone sequence was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The argmax of each frame's zone masses alone (a frame without a prediction keeps the
    /// previous frame's).
    Frame,
    /// The argmax of the causal filter.
    Filter,
    /// The argmax of the forward–backward smoother.
    Smoother,
}

impl Method {
    /// All methods.
    pub const ALL: [Method; 3] = [Method::Frame, Method::Filter, Method::Smoother];

    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Frame => "frame",
            Method::Filter => "filter",
            Method::Smoother => "smoother",
        }
    }
}

/// One decoding of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The method.
    pub method: Method,
    /// Zone probabilities per frame, row-major T × K.
    pub posterior: Vec<f64>,
    /// Zone per frame (argmax).
    pub labels: Vec<u16>,
    /// The glances.
    pub glances: Vec<Glance>,
    /// The events, by start.
    pub events: Vec<Event>,
    /// AttenD buffer at the end of each frame, s.
    pub buffer: Vec<f64>,
}

/// Mean, standard deviation and 5–95% interval of a quantity over the sampled paths.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub sd: f64,
    /// 5th percentile.
    pub q05: f64,
    /// 95th percentile.
    pub q95: f64,
}

impl Spread {
    /// The spread of values.
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        let mut s = values.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| s[((p * (n - 1.0)).round() as usize).min(s.len() - 1)];
        Self {
            mean,
            sd,
            q05: q(0.05),
            q95: q(0.95),
        }
    }
}

/// Per-zone glance statistics over the sampled paths.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct ZoneSpread {
    /// Number of glances.
    pub count: Spread,
    /// Mean glance duration, s.
    pub mean_duration_s: Spread,
    /// Total glance time, s.
    pub total_duration_s: Spread,
}

/// The uncertainty of the recording's statistics, from sampled posterior paths.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Uncertainty {
    /// Paths drawn.
    pub paths: usize,
    /// Per zone (zone order).
    pub zones: Vec<ZoneSpread>,
    /// Eyes-off-road time, s.
    pub off_road_s: Spread,
    /// Events per kind ([`EventKind::ALL`] order).
    pub events: Vec<Spread>,
    /// Probability per frame that the AttenD buffer is empty.
    pub p_buffer_empty: Vec<f64>,
}

/// The attention of one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingAttention {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame times, s.
    pub times: Vec<f64>,
    /// Frame ends, s.
    pub ends: Vec<f64>,
    /// Whether each frame had a prediction.
    pub predicted: Vec<bool>,
    /// Per-frame argmax.
    pub frame: Decoded,
    /// Causal filter.
    pub filtered: Decoded,
    /// Smoother (offline only).
    pub smoothed: Option<Decoded>,
    /// Uncertainty from sampled paths of the smoother (offline, `samples > 0`).
    pub uncertainty: Option<Uncertainty>,
}

impl RecordingAttention {
    /// The primary decoding: the smoother offline, the filter in stream mode.
    pub fn primary(&self) -> &Decoded {
        self.smoothed.as_ref().unwrap_or(&self.filtered)
    }
}

fn argmax(row: &[f64]) -> u16 {
    let mut best = 0;
    for (i, v) in row.iter().enumerate() {
        if *v > row[best] {
            best = i;
        }
    }
    best as u16
}

/// The glances, events and AttenD buffer of one zone sequence.
type PathDecoding = (Vec<Glance>, Vec<Event>, Vec<f64>);

/// Glances, events and the AttenD buffer of a zone sequence (the rules applied to any sequence:
/// a decoding, a sampled path, or the truth).
pub fn decode_labels(
    zones: &ZoneSet,
    params: &AttentionParams,
    times: &[f64],
    ends: &[f64],
    labels: &[u16],
) -> (Vec<Glance>, Vec<Event>, Vec<f64>) {
    let glances = glances::glances(times, ends, labels, params.min_glance_s);
    let (buffer, mut events) = events::attend(zones, &params.events, times, ends, labels);
    let intervals = events::off_road_intervals(&glances, zones);
    events.extend(events::long_distractions(&intervals, &params.events));
    events.extend(events::time_sharing(&intervals, &params.events));
    events.sort_by(|a, b| a.start_s.total_cmp(&b.start_s).then(a.kind.cmp(&b.kind)));
    (glances, events, buffer)
}

/// A decoding from per-frame probabilities; glance probabilities are the mean probability of
/// the glance's zone over its frames.
fn decode(
    zones: &ZoneSet,
    params: &AttentionParams,
    method: Method,
    times: &[f64],
    ends: &[f64],
    posterior: Vec<f64>,
) -> Decoded {
    let k = zones.len();
    let labels: Vec<u16> = posterior.chunks_exact(k).map(argmax).collect();
    let (mut glances, events, buffer) = decode_labels(zones, params, times, ends, &labels);
    for g in &mut glances {
        let n = (g.last_frame - g.first_frame + 1) as f64;
        g.probability = (g.first_frame..=g.last_frame)
            .map(|i| posterior[i * k + g.zone])
            .sum::<f64>()
            / n;
    }
    Decoded {
        method,
        posterior,
        labels,
        glances,
        events,
        buffer,
    }
}

/// The per-frame masses as a T × K matrix (a frame without a prediction holds the previous
/// frame's masses; before the first prediction, the road).
fn frame_masses(zones: &ZoneSet, input: &RecordingInput) -> Vec<f64> {
    let k = zones.len();
    let mut out = Vec::with_capacity(input.masses.len() * k);
    let mut last: Vec<f64> = (0..k)
        .map(|i| if i == zones.road() { 1.0 } else { 0.0 })
        .collect();
    for m in &input.masses {
        if let Some(m) = m {
            last.clone_from(m);
        }
        out.extend_from_slice(&last);
    }
    out
}

/// Analyses a whole recording: every decoding (per-frame, filter, smoother), glances, events,
/// and (with `params.samples > 0`) the probability of each smoothed glance and event and the
/// uncertainty of the statistics from posterior paths.
pub fn analyse(
    zones: &ZoneSet,
    hmm: &ZoneHmm,
    params: &AttentionParams,
    input: &RecordingInput,
) -> Result<RecordingAttention, AttentionError> {
    params.check()?;
    let frames: Vec<u64> = (0..input.times.len() as u64).collect();
    check_times(&input.driver, input.phase, &frames, &input.times)?;
    let k = zones.len();
    let n = input.times.len();
    let times = &input.times;
    let ends = glances::frame_ends(times);
    let mut emissions = vec![0.0; n * k];
    for (i, (m, e)) in input
        .masses
        .iter()
        .zip(emissions.chunks_exact_mut(k))
        .enumerate()
    {
        hmm.emission(m.as_deref(), ends[i] - times[i], e);
    }
    let (filtered_p, _) = hmm.filter(times, &emissions);
    let smoothed_p = hmm.smooth(times, &emissions, &filtered_p);
    let frame = decode(
        zones,
        params,
        Method::Frame,
        times,
        &ends,
        frame_masses(zones, input),
    );
    let mut smoothed = decode(zones, params, Method::Smoother, times, &ends, smoothed_p);
    let uncertainty = (params.samples > 0 && n > 0).then(|| {
        let paths = hmm.sample_paths(times, &filtered_p, params.samples, params.seed);
        use rayon::prelude::*;
        let decoded: Vec<PathDecoding> = paths
            .par_iter()
            .map(|p| decode_labels(zones, params, times, &ends, p))
            .collect();
        let share = |hit: &dyn Fn(&PathDecoding) -> bool| {
            decoded.iter().filter(|d| hit(d)).count() as f64 / decoded.len() as f64
        };
        for g in &mut smoothed.glances {
            g.probability = share(&|d| {
                let i = d.0.partition_point(|x| x.end_s <= g.start_s);
                d.0[i..]
                    .iter()
                    .take_while(|x| x.start_s < g.end_s)
                    .any(|x| x.matches(g))
            });
        }
        for e in &mut smoothed.events {
            e.probability = share(&|d| d.1.iter().any(|x| x.overlaps(e)));
        }
        let (start, end) = (times[0], *ends.last().expect("n > 0"));
        let stats: Vec<(Vec<ZoneGlanceStats>, f64)> = decoded
            .iter()
            .map(|d| glances::glance_stats(&d.0, zones, start, end))
            .collect();
        let zone_spread = (0..k)
            .map(|z| ZoneSpread {
                count: Spread::of(
                    &stats
                        .iter()
                        .map(|s| s.0[z].count as f64)
                        .collect::<Vec<_>>(),
                ),
                mean_duration_s: Spread::of(
                    &stats
                        .iter()
                        .filter(|s| s.0[z].count > 0)
                        .map(|s| s.0[z].mean_duration_s)
                        .collect::<Vec<_>>(),
                ),
                total_duration_s: Spread::of(
                    &stats
                        .iter()
                        .map(|s| s.0[z].total_duration_s)
                        .collect::<Vec<_>>(),
                ),
            })
            .collect();
        let mut p_empty = vec![0.0; n];
        for d in &decoded {
            for (p, b) in p_empty.iter_mut().zip(&d.2) {
                if *b <= 0.0 {
                    *p += 1.0;
                }
            }
        }
        p_empty.iter_mut().for_each(|p| *p /= decoded.len() as f64);
        Uncertainty {
            paths: decoded.len(),
            zones: zone_spread,
            off_road_s: Spread::of(&stats.iter().map(|s| s.1).collect::<Vec<_>>()),
            events: EventKind::ALL
                .iter()
                .map(|kind| {
                    Spread::of(
                        &decoded
                            .iter()
                            .map(|d| d.1.iter().filter(|e| e.kind == *kind).count() as f64)
                            .collect::<Vec<_>>(),
                    )
                })
                .collect(),
            p_buffer_empty: p_empty,
        }
    });
    let filtered = decode(zones, params, Method::Filter, times, &ends, filtered_p);
    Ok(RecordingAttention {
        driver: input.driver.clone(),
        phase: input.phase,
        times: times.clone(),
        ends,
        predicted: input.masses.iter().map(Option::is_some).collect(),
        frame,
        filtered,
        smoothed: Some(smoothed),
        uncertainty,
    })
}

/// One frame's causal result.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamFrame {
    /// Filtered zone probabilities.
    pub posterior: Vec<f64>,
    /// Their argmax.
    pub zone: usize,
    /// AttenD buffer after the frame, s (the frame lasts until the next one; the buffer is
    /// stepped over the previous frame when this one arrives).
    pub buffer_s: f64,
    /// An empty-buffer event that ended with this frame.
    pub ended: Option<Event>,
}

/// Causal attention of one live recording: the filter and the AttenD buffer, one frame at a
/// time; glances and the rating-style events of the causal zone sequence at the end.
#[derive(Debug, Clone)]
pub struct StreamAttention<'z> {
    zones: &'z ZoneSet,
    params: AttentionParams,
    filter: CausalFilter<'z>,
    buffer: AttendBuffer,
    emission: Vec<f64>,
    driver: String,
    phase: Phase,
    times: Vec<f64>,
    frames: Vec<u64>,
    posteriors: Vec<f64>,
    labels: Vec<u16>,
    predicted: Vec<bool>,
    raw: Vec<f64>,
    last_raw: Vec<f64>,
    buffer_events: Vec<Event>,
    buffers: Vec<f64>,
}

impl<'z> StreamAttention<'z> {
    /// A stream of one driver and phase.
    pub fn new(
        zones: &'z ZoneSet,
        hmm: &'z ZoneHmm,
        params: AttentionParams,
        driver: &str,
        phase: Phase,
    ) -> Result<Self, AttentionError> {
        params.check()?;
        let k = zones.len();
        Ok(Self {
            zones,
            params,
            filter: CausalFilter::new(hmm),
            buffer: AttendBuffer::new(params.events),
            emission: vec![0.0; k],
            driver: driver.into(),
            phase,
            times: Vec::new(),
            frames: Vec::new(),
            posteriors: Vec::new(),
            labels: Vec::new(),
            predicted: Vec::new(),
            raw: Vec::new(),
            last_raw: (0..k)
                .map(|i| if i == zones.road() { 1.0 } else { 0.0 })
                .collect(),
            buffer_events: Vec::new(),
            buffers: Vec::new(),
        })
    }

    /// Takes the next frame (its index, time and zone masses, `None` without a prediction).
    pub fn push(
        &mut self,
        frame: u64,
        time_s: f64,
        masses: Option<&[f64]>,
        hmm: &ZoneHmm,
    ) -> Result<StreamFrame, AttentionError> {
        if !time_s.is_finite() {
            return Err(AttentionError::NoTimestamp {
                driver: self.driver.clone(),
                phase: self.phase,
                frame,
                time_s,
            });
        }
        if let Some(&last) = self.times.last()
            && time_s <= last
        {
            return Err(AttentionError::TimeNotIncreasing {
                driver: self.driver.clone(),
                phase: self.phase,
                frame,
                time_s,
                previous_s: last,
            });
        }
        // The frame's duration is not known yet: the previous interval (or 1/30 s).
        let dt = match self.times.last() {
            Some(&last) => time_s - last,
            None => 1.0 / 30.0,
        };
        hmm.emission(masses, dt, &mut self.emission);
        self.filter.push(time_s, &self.emission);
        let posterior = self.filter.posterior().to_vec();
        let zone = argmax(&posterior) as usize;
        // The previous frame lasted until now: step the buffer over it.
        let ended = match (self.times.last(), self.labels.last()) {
            (Some(&t), Some(&l)) => self.buffer.step(self.zones, l as usize, t, time_s),
            _ => None,
        };
        if let Some(b) = self.buffers.last_mut() {
            *b = self.buffer.value();
        }
        self.buffer_events.extend(ended);
        if let Some(m) = masses {
            self.last_raw.clear();
            self.last_raw.extend_from_slice(m);
        }
        self.raw.extend_from_slice(&self.last_raw);
        self.times.push(time_s);
        self.frames.push(frame);
        self.posteriors.extend_from_slice(&posterior);
        self.labels.push(zone as u16);
        self.predicted.push(masses.is_some());
        self.buffers.push(self.buffer.value());
        Ok(StreamFrame {
            posterior,
            zone,
            buffer_s: self.buffer.value(),
            ended,
        })
    }

    /// Ends the stream: the causal decoding (filter) with its glances and events, and the
    /// per-frame argmax, as a [`RecordingAttention`] without smoother.
    pub fn finish(self) -> RecordingAttention {
        let ends = glances::frame_ends(&self.times);
        let filtered = decode(
            self.zones,
            &self.params,
            Method::Filter,
            &self.times,
            &ends,
            self.posteriors,
        );
        let frame = decode(
            self.zones,
            &self.params,
            Method::Frame,
            &self.times,
            &ends,
            self.raw,
        );
        RecordingAttention {
            driver: self.driver,
            phase: self.phase,
            times: self.times,
            ends,
            predicted: self.predicted,
            frame,
            filtered,
            smoothed: None,
            uncertainty: None,
        }
    }
}
