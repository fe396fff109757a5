//! Zone filtering of `gazemap predict`'s records (running mode): per driver and phase the
//! causal HMM filter and the AttenD buffer, one predicted frame at a time, keeping no history
//! (a live stream of any length runs in constant memory). The glances and the rating-style
//! events need the whole causal sequence: they are `gazemap attend --mode stream`'s.

use std::collections::HashMap;

use gazemap_formats::Phase;
use gazemap_study::model::TargetFrame;
use nalgebra::Point3;
use serde_json::{Map, Value, json};

use crate::events::{AttendBuffer, Event, EventParams};
use crate::hmm::{CausalFilter, ZoneHmm};
use crate::zones::{AngleGaussian, MassWorkspace, ZoneSet};
use crate::{AttentionError, argmax};

/// One prediction's inputs to the zone masses: the distribution in the model's angle space,
/// the map of that space to the camera frame, and the head position (driver-camera frame, m).
#[derive(Debug, Clone, Copy)]
pub struct Prediction<'a> {
    /// The predicted Gaussian of the angles ([`AngleGaussian::of_prediction`]: a calibrated
    /// model's correlated angles).
    pub gaussian: AngleGaussian,
    /// The model's angle space in the driver-camera frame.
    pub frame: &'a TargetFrame,
    /// The head position, m (apex of the marker cells).
    pub head_camera: Point3<f64>,
}

/// One recording's causal state.
#[derive(Debug, Clone)]
struct Recording<'z> {
    filter: CausalFilter<'z>,
    buffer: AttendBuffer,
    /// The previous frame's time and filtered zone.
    last: Option<(f64, usize)>,
}

/// One frame's zone filtering.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningFrame {
    /// This frame's zone masses (`None` without a prediction).
    pub masses: Option<Vec<f64>>,
    /// Filtered zone probabilities (causal: the frames so far).
    pub posterior: Vec<f64>,
    /// Their argmax.
    pub zone: usize,
    /// AttenD buffer, s, after the previous frame (which lasted until this one).
    pub buffer_s: f64,
    /// An empty-buffer event that ended with this frame.
    pub ended: Option<Event>,
}

/// Causal zone filtering of every driver and phase of a stream of predicted frames.
#[derive(Debug)]
pub struct RunningAttention<'z> {
    zones: &'z ZoneSet,
    hmm: &'z ZoneHmm,
    events: EventParams,
    work: MassWorkspace,
    emission: Vec<f64>,
    recordings: HashMap<(String, Phase), Recording<'z>>,
}

impl<'z> RunningAttention<'z> {
    /// Zone filtering with the zones `zones`, the HMM `hmm` (built on them) and the AttenD
    /// parameters `events`.
    pub fn new(
        zones: &'z ZoneSet,
        hmm: &'z ZoneHmm,
        events: EventParams,
    ) -> Result<Self, AttentionError> {
        events.check()?;
        Ok(Self {
            zones,
            hmm,
            events,
            work: MassWorkspace::default(),
            emission: vec![0.0; zones.len()],
            recordings: HashMap::new(),
        })
    }

    /// The zones.
    pub fn zones(&self) -> &ZoneSet {
        self.zones
    }

    /// Takes the next frame of a driver and phase (its index, time, and the prediction if
    /// there is one). Errors: a time that is not finite or not after the recording's previous
    /// one (the frame is then not taken).
    pub fn push(
        &mut self,
        driver: &str,
        phase: Phase,
        frame: u64,
        time_s: f64,
        prediction: Option<Prediction<'_>>,
    ) -> Result<RunningFrame, AttentionError> {
        if !time_s.is_finite() {
            return Err(AttentionError::NoTimestamp {
                driver: driver.into(),
                phase,
                frame,
                time_s,
            });
        }
        let (hmm, events) = (self.hmm, self.events);
        let rec = self
            .recordings
            .entry((driver.to_owned(), phase))
            .or_insert_with(|| Recording {
                filter: CausalFilter::new(hmm),
                buffer: AttendBuffer::new(events),
                last: None,
            });
        if let Some((last, _)) = rec.last
            && time_s <= last
        {
            return Err(AttentionError::TimeNotIncreasing {
                driver: driver.into(),
                phase,
                frame,
                time_s,
                previous_s: last,
            });
        }
        let masses = prediction.map(|p| {
            let mut m = vec![0.0; self.zones.len()];
            self.zones
                .masses_of(&p.gaussian, p.frame, &p.head_camera, &mut self.work, &mut m);
            m
        });
        // The frame's duration is not known yet: the previous interval (or 1/30 s), as
        // `StreamAttention`.
        let dt = rec.last.map_or(1.0 / 30.0, |(t, _)| time_s - t);
        self.hmm.emission(masses.as_deref(), dt, &mut self.emission);
        rec.filter.push(time_s, &self.emission);
        let posterior = rec.filter.posterior().to_vec();
        let zone = argmax(&posterior) as usize;
        let ended = rec
            .last
            .and_then(|(t, z)| rec.buffer.step(self.zones, z, t, time_s));
        rec.last = Some((time_s, zone));
        Ok(RunningFrame {
            masses,
            posterior,
            zone,
            buffer_s: rec.buffer.value(),
            ended,
        })
    }

    /// Ends the stream: the empty-buffer events still open, per driver and phase (ending at
    /// the last frame's time).
    pub fn finish(mut self) -> Vec<(String, Phase, Event)> {
        let mut open: Vec<(String, Phase, Event)> = self
            .recordings
            .iter_mut()
            .filter_map(|((d, p), r)| {
                let end = r.last?.0;
                r.buffer.finish(end).map(|e| (d.clone(), *p, e))
            })
            .collect();
        open.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
        open
    }
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

impl RunningFrame {
    /// The record's `"attention"` object (docs/formats.md, *predict with zones*): `zone`,
    /// `p` (filtered probabilities by zone name), `p_frame` (this frame's zone masses, null
    /// without a prediction), `buffer_s`, and `buffer_empty` (the empty-buffer event that
    /// ended with this frame, or null).
    pub fn to_json(&self, zones: &ZoneSet) -> Value {
        let by_name = |p: &[f64]| {
            let mut o = Map::new();
            for (z, v) in zones.zones().iter().zip(p) {
                o.insert(z.name.clone(), round6(*v).into());
            }
            Value::Object(o)
        };
        json!({
            "zone": zones.zones()[self.zone].name,
            "p": by_name(&self.posterior),
            "p_frame": self.masses.as_deref().map(by_name),
            "buffer_s": round6(self.buffer_s),
            "buffer_empty": self.ended.as_ref().map(|e| json!({
                "start_s": e.start_s,
                "end_s": e.end_s,
                "duration_s": round6(e.end_s - e.start_s),
            })),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AttentionParams, StreamAttention};
    use gazemap_formats::ZonesFile;
    use gazemap_study::GazeDistribution;
    use std::path::Path;

    fn zones() -> ZoneSet {
        let f = ZonesFile::parse(
            Path::new("zones.json"),
            r#"{"schema": "gazemap.zones/1", "frame": "driver_camera", "zones": [
            {"name": "forward_road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]},
            {"name": "infotainment", "role": "off_road", "polygon_deg": [[-40,-40],[-10,-40],[-10,-15],[-40,-15]]}]}"#,
        )
        .unwrap();
        ZoneSet::from_file(&f, None).unwrap()
    }

    #[test]
    fn running_filtering_equals_the_stream_mode_and_checks_time() {
        // Two interleaved drivers: the road, 4 s on the radio, the road, with frames missing.
        let zones = zones();
        let params = AttentionParams::default();
        let hmm = ZoneHmm::new(&zones, &params.hmm);
        let mut running = RunningAttention::new(&zones, &hmm, params.events).unwrap();
        let mut streams: Vec<StreamAttention<'_>> = ["a", "b"]
            .iter()
            .map(|d| StreamAttention::new(&zones, &hmm, params, d, Phase::Driving).unwrap())
            .collect();
        let frame = TargetFrame::Camera;
        let mut buffers_empty = 0;
        for i in 0..120u64 {
            for (s, driver) in streams.iter_mut().zip(["a", "b"]) {
                let t = i as f64 * 0.1;
                let radio = (40..80).contains(&i);
                let d = GazeDistribution {
                    theta: if radio { -25f64 } else { 0.0 }.to_radians(),
                    phi: if radio { -27f64 } else { 5.0 }.to_radians(),
                    sd_theta: 4f64.to_radians(),
                    sd_phi: 4f64.to_radians(),
                };
                let prediction = (i % 7 != 3).then_some(Prediction {
                    gaussian: AngleGaussian::independent(d),
                    frame: &frame,
                    head_camera: Point3::origin(),
                });
                let r = running
                    .push(driver, Phase::Driving, i, t, prediction)
                    .unwrap();
                let expected = s.push(i, t, r.masses.as_deref(), &hmm).unwrap();
                assert_eq!(r.posterior, expected.posterior);
                assert_eq!(r.zone, expected.zone);
                assert!((r.buffer_s - expected.buffer_s).abs() < 1e-12);
                assert_eq!(r.ended, expected.ended);
                buffers_empty += r.ended.is_some() as usize;
                let json = r.to_json(&zones);
                assert_eq!(json["zone"], zones.zones()[r.zone].name.as_str());
                assert_eq!(json["p_frame"].is_null(), prediction.is_none());
            }
        }
        // 4 s off the road empty the 2 s buffer once per driver.
        assert_eq!(buffers_empty, 2);
        let e = running
            .push("a", Phase::Driving, 120, 11.9, None)
            .unwrap_err();
        assert!(matches!(e, AttentionError::TimeNotIncreasing { .. }), "{e}");
        let e = running
            .push("a", Phase::Driving, 120, f64::NAN, None)
            .unwrap_err();
        assert!(matches!(e, AttentionError::NoTimestamp { .. }), "{e}");
        assert!(running.finish().is_empty());
    }
}
