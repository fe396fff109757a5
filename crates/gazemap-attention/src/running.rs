//! Zone filtering of `gazemap predict`'s records (running mode): per driver and phase the
//! causal HMM filter and the AttenD buffer, one predicted frame at a time, keeping no history
//! (a live stream of any length runs in constant memory), and the record's `"attention"`
//! object, written as text straight into the caller's buffer (nothing is allocated per frame).
//! The glances and the rating-style events need the whole causal sequence: they are
//! `gazemap attend --mode stream`'s.

use std::collections::HashMap;

use gazemap_formats::Phase;
use gazemap_study::model::TargetFrame;
use nalgebra::Point3;
use serde::ser::{Serialize, SerializeMap, Serializer};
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

/// One frame's zone filtering, borrowed from the [`RunningAttention`] that took it (valid
/// until its next frame; nothing is allocated per frame).
#[derive(Debug, Clone, Copy)]
pub struct RunningFrame<'a> {
    /// This frame's zone masses (`None` without a prediction).
    pub masses: Option<&'a [f64]>,
    /// Filtered zone probabilities (causal: the frames so far).
    pub posterior: &'a [f64],
    /// Their argmax.
    pub zone: usize,
    /// AttenD buffer, s, after the previous frame (which lasted until this one).
    pub buffer_s: f64,
    /// An empty-buffer event that ended with this frame.
    pub ended: Option<Event>,
    /// The zones and their indices in the order of their names (the JSON objects' key order).
    zones: &'a ZoneSet,
    by_name: &'a [usize],
}

/// Causal zone filtering of every driver and phase of a stream of predicted frames.
#[derive(Debug)]
pub struct RunningAttention<'z> {
    zones: &'z ZoneSet,
    hmm: &'z ZoneHmm,
    events: EventParams,
    work: MassWorkspace,
    emission: Vec<f64>,
    /// The current frame's zone masses.
    masses: Vec<f64>,
    /// The zones' indices sorted by name, one per name (the last zone of a name, as a JSON
    /// object built by inserting the zones in order keeps).
    by_name: Vec<usize>,
    /// Per driver (looked up by `&str`, no key built per frame), its phases' recordings.
    recordings: HashMap<String, Vec<(Phase, Recording<'z>)>>,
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
        let names = zones.zones();
        let mut by_name: Vec<usize> = (0..names.len()).collect();
        // Stable: among equal names the last index comes last, and is the one kept.
        by_name.sort_by(|&a, &b| names[a].name.cmp(&names[b].name));
        let mut kept: Vec<usize> = Vec::with_capacity(by_name.len());
        for i in by_name {
            match kept.last_mut() {
                Some(last) if names[*last].name == names[i].name => *last = i,
                _ => kept.push(i),
            }
        }
        Ok(Self {
            zones,
            hmm,
            events,
            work: MassWorkspace::default(),
            emission: vec![0.0; zones.len()],
            masses: vec![0.0; zones.len()],
            by_name: kept,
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
    ) -> Result<RunningFrame<'_>, AttentionError> {
        if !time_s.is_finite() {
            return Err(AttentionError::NoTimestamp {
                driver: driver.into(),
                phase,
                frame,
                time_s,
            });
        }
        let Self {
            zones,
            hmm,
            events,
            work,
            emission,
            masses,
            by_name,
            recordings,
        } = self;
        let (zones, hmm) = (*zones, *hmm);
        if !recordings.contains_key(driver) {
            recordings.insert(driver.to_owned(), Vec::new());
        }
        let phases = recordings
            .get_mut(driver)
            .expect("the driver's recordings were just inserted");
        let at = match phases.iter().position(|(p, _)| *p == phase) {
            Some(at) => at,
            None => {
                phases.push((
                    phase,
                    Recording {
                        filter: CausalFilter::new(hmm),
                        buffer: AttendBuffer::new(*events),
                        last: None,
                    },
                ));
                phases.len() - 1
            }
        };
        let rec = &mut phases[at].1;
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
        let predicted = prediction.is_some();
        if let Some(p) = prediction {
            zones.masses_of(&p.gaussian, p.frame, &p.head_camera, work, masses);
        }
        let masses: Option<&[f64]> = predicted.then_some(masses.as_slice());
        // The frame's duration is not known yet: the previous interval (or 1/30 s), as
        // `StreamAttention`.
        let dt = rec.last.map_or(1.0 / 30.0, |(t, _)| time_s - t);
        hmm.emission(masses, dt, emission);
        rec.filter.push(time_s, emission);
        let zone = argmax(rec.filter.posterior()) as usize;
        let ended = rec
            .last
            .and_then(|(t, z)| rec.buffer.step(zones, z, t, time_s));
        rec.last = Some((time_s, zone));
        let rec = &*rec;
        Ok(RunningFrame {
            masses,
            posterior: rec.filter.posterior(),
            zone,
            buffer_s: rec.buffer.value(),
            ended,
            zones,
            by_name,
        })
    }

    /// Ends the stream: the empty-buffer events still open, per driver and phase (ending at
    /// the last frame's time).
    pub fn finish(mut self) -> Vec<(String, Phase, Event)> {
        let mut open: Vec<(String, Phase, Event)> = self
            .recordings
            .iter_mut()
            .flat_map(|(d, phases)| phases.iter_mut().map(move |(p, r)| (d, *p, r)))
            .filter_map(|(d, p, r)| {
                let end = r.last?.0;
                r.buffer.finish(end).map(|e| (d.clone(), p, e))
            })
            .collect();
        open.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
        open
    }
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// Probabilities by zone name, in the names' order (a JSON object).
struct ByName<'a> {
    zones: &'a ZoneSet,
    by_name: &'a [usize],
    p: &'a [f64],
}

impl Serialize for ByName<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let zones = self.zones.zones();
        let mut m = s.serialize_map(Some(self.by_name.len()))?;
        for &i in self.by_name {
            m.serialize_entry(zones[i].name.as_str(), &round6(self.p[i]))?;
        }
        m.end()
    }
}

/// The empty-buffer event of the `"attention"` object.
struct Ended<'a>(&'a Event);

impl Serialize for Ended<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let e = self.0;
        let mut m = s.serialize_map(Some(3))?;
        m.serialize_entry("duration_s", &round6(e.end_s - e.start_s))?;
        m.serialize_entry("end_s", &e.end_s)?;
        m.serialize_entry("start_s", &e.start_s)?;
        m.end()
    }
}

/// The `"attention"` object, its keys in order (as a `serde_json` object sorts them, so that
/// the text is the one of [`RunningFrame::to_json`]'s value).
impl Serialize for RunningFrame<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let by_name = |p| ByName {
            zones: self.zones,
            by_name: self.by_name,
            p,
        };
        let mut m = s.serialize_map(Some(5))?;
        m.serialize_entry("buffer_empty", &self.ended.as_ref().map(Ended))?;
        m.serialize_entry("buffer_s", &round6(self.buffer_s))?;
        m.serialize_entry("p", &by_name(self.posterior))?;
        m.serialize_entry("p_frame", &self.masses.map(by_name))?;
        m.serialize_entry("zone", self.zones.zones()[self.zone].name.as_str())?;
        m.end()
    }
}

impl RunningFrame<'_> {
    /// Appends the record's `"attention"` object as JSON text to `out` (docs/formats.md,
    /// *predict with zones*): `zone`, `p` (filtered probabilities by zone name), `p_frame`
    /// (this frame's zone masses, null without a prediction), `buffer_s`, and `buffer_empty`
    /// (the empty-buffer event that ended with this frame, or null); probabilities and the
    /// buffer rounded to 1e-6. The text of [`RunningFrame::to_json`]'s value, written without
    /// building it.
    pub fn write_json(&self, out: &mut Vec<u8>) {
        serde_json::to_writer(out, self).expect("writing JSON into memory cannot fail");
    }

    /// The record's `"attention"` object as a JSON value (what [`RunningFrame::write_json`]
    /// writes).
    pub fn to_json(&self) -> Value {
        let zones = self.zones;
        let by_name = |p: &[f64]| {
            let mut o = Map::new();
            for (z, v) in zones.zones().iter().zip(p) {
                o.insert(z.name.clone(), round6(*v).into());
            }
            Value::Object(o)
        };
        json!({
            "zone": zones.zones()[self.zone].name,
            "p": by_name(self.posterior),
            "p_frame": self.masses.map(by_name),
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
                let expected = s.push(i, t, r.masses, &hmm).unwrap();
                assert_eq!(r.posterior, expected.posterior);
                assert_eq!(r.zone, expected.zone);
                assert!((r.buffer_s - expected.buffer_s).abs() < 1e-12);
                assert_eq!(r.ended, expected.ended);
                buffers_empty += r.ended.is_some() as usize;
                let json = r.to_json();
                let mut text = Vec::new();
                r.write_json(&mut text);
                assert_eq!(String::from_utf8(text).unwrap(), json.to_string());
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

    #[test]
    fn attention_text_is_pinned() {
        // One driver of the sequence above: the record's "attention" text of its first frame,
        // of a frame without a prediction, and of the frame that ends the empty buffer, as
        // `serde_json` wrote the object before `write_json` (pinned from `to_json`'s value,
        // the former writer, session 12); `write_json` must give the same bytes. Since session
        // 13 the polygons' masses are the contours' (the road's mass at the road frames is
        // 0.9998232 exactly, from Python's `math.erf`: the contours give 0.999823, the grid
        // gave 0.999822).
        let zones = zones();
        let params = AttentionParams::default();
        let hmm = ZoneHmm::new(&zones, &params.hmm);
        let mut running = RunningAttention::new(&zones, &hmm, params.events).unwrap();
        let frame = TargetFrame::Camera;
        let mut texts = Vec::new();
        for i in 0..120u64 {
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
                .push("a", Phase::Driving, i, i as f64 * 0.1, prediction)
                .unwrap();
            let mut text = Vec::new();
            r.write_json(&mut text);
            let text = String::from_utf8(text).unwrap();
            assert_eq!(text, r.to_json().to_string());
            if i == 0 || i == 3 || r.ended.is_some() {
                texts.push((i, text));
            }
        }
        let pinned = [
            (
                0,
                r#"{"buffer_empty":null,"buffer_s":2.0,"p":{"elsewhere":0.000511,"forward_road":0.998417,"infotainment":0.001072},"p_frame":{"elsewhere":0.000177,"forward_road":0.999823,"infotainment":0.0},"zone":"forward_road"}"#,
            ),
            (
                3,
                r#"{"buffer_empty":null,"buffer_s":2.0,"p":{"elsewhere":0.005545,"forward_road":0.983366,"infotainment":0.011089},"p_frame":null,"zone":"forward_road"}"#,
            ),
            (
                82,
                r#"{"buffer_empty":{"duration_s":2.2,"end_s":8.2,"start_s":6.0},"buffer_s":0.0,"p":{"elsewhere":0.00005,"forward_road":0.999572,"infotainment":0.000378},"p_frame":{"elsewhere":0.000177,"forward_road":0.999823,"infotainment":0.0},"zone":"forward_road"}"#,
            ),
        ];
        let texts: Vec<(u64, &str)> = texts.iter().map(|(i, t)| (*i, t.as_str())).collect();
        assert_eq!(texts, pinned);
    }
}
