//! Evaluation of the attention layer against a truth (the simulator's drive mode): per-frame
//! zone accuracy (top-1, top-3) per true zone and overall, calibration of the zone
//! probabilities (multi-class Brier score, reliability diagram), glance detection (a detected
//! glance matches a true glance of the same zone when they overlap by at least half of the
//! longer one; precision and recall over glances away from the forward road), recall of
//! head-led (owl) and eye-led (lizard) glances separately, and event precision, recall and
//! onset latency per kind — for each [`Method`]. Counts are summed over recordings (the folds
//! of a leave-one-driver-out evaluation) before ratios are taken.

use crate::events::{Event, EventKind};
use crate::glances::Glance;
use crate::zones::{ZoneRoleName, ZoneSet};
use crate::{AttentionParams, Method, RecordingAttention, decode_labels};

/// A true glance, with how it was made.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrueGlance {
    /// The glance.
    pub glance: Glance,
    /// Head-led ("owl": the head turns) rather than eye-led ("lizard": mostly the eyes).
    pub head_led: bool,
}

/// The truth of one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The true zone of each frame.
    pub labels: Vec<u16>,
    /// The true glances.
    pub glances: Vec<TrueGlance>,
}

/// Number of bins of the reliability diagram.
pub const RELIABILITY_BINS: usize = 10;

/// Counts of one method, summed over recordings.
#[derive(Debug, Clone, PartialEq, Default)]
struct MethodTally {
    frames: usize,
    top1: usize,
    top3: usize,
    zone_frames: Vec<usize>,
    zone_top1: Vec<usize>,
    zone_top3: Vec<usize>,
    brier_sum: f64,
    bins: [(usize, f64, f64); RELIABILITY_BINS],
    detected_glances: usize,
    detected_matched: usize,
    true_glances: usize,
    true_matched: usize,
    owl: (usize, usize),
    lizard: (usize, usize),
    events: Vec<EventTally>,
}

#[derive(Debug, Clone, PartialEq, Default)]
struct EventTally {
    truth: usize,
    truth_found: usize,
    detected: usize,
    detected_matched: usize,
    latencies: Vec<f64>,
}

/// Accumulates the evaluation over recordings.
#[derive(Debug, Clone, PartialEq)]
pub struct Tally {
    methods: Vec<MethodTally>,
    zones: usize,
}

/// The accuracy for one true zone.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ZoneAccuracy {
    /// Zone name.
    pub zone: String,
    /// Frames whose true zone it is.
    pub frames: usize,
    /// Top-1 accuracy.
    pub top1: f64,
    /// Top-3 accuracy.
    pub top3: f64,
}

/// One bin of the reliability diagram.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ReliabilityBin {
    /// Lower edge of the predicted probability.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// (frame, zone) pairs in the bin.
    pub count: usize,
    /// Mean predicted probability.
    pub mean_predicted: f64,
    /// Share of the pairs whose zone is the true one.
    pub observed: f64,
}

/// Detection scores of one event kind.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EventScores {
    /// Kind.
    pub kind: EventKind,
    /// True events.
    pub truth: usize,
    /// Detected events.
    pub detected: usize,
    /// Precision (detected events overlapping a true one); NaN without detections.
    pub precision: f64,
    /// Recall (true events overlapped by a detection); NaN without true events.
    pub recall: f64,
    /// Mean onset latency of the found events (detected onset − true onset), s.
    pub mean_latency_s: f64,
    /// Median onset latency, s.
    pub median_latency_s: f64,
}

/// The scores of one method.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MethodScores {
    /// The method.
    pub method: Method,
    /// Frames evaluated.
    pub frames: usize,
    /// Top-1 accuracy over all frames.
    pub top1: f64,
    /// Top-3 accuracy.
    pub top3: f64,
    /// Per true zone.
    pub per_zone: Vec<ZoneAccuracy>,
    /// Mean multi-class Brier score `Σ_k (p_k − y_k)²` per frame (0 is perfect, 2 the worst).
    pub brier: f64,
    /// Reliability diagram.
    pub reliability: Vec<ReliabilityBin>,
    /// Glances away from the road: detected.
    pub glances_detected: usize,
    /// True glances away from the road.
    pub glances_true: usize,
    /// Glance precision.
    pub glance_precision: f64,
    /// Glance recall.
    pub glance_recall: f64,
    /// Head-led (owl) true glances and the recall among them.
    pub owl_glances: usize,
    /// Recall of owl glances.
    pub owl_recall: f64,
    /// Eye-led (lizard) true glances.
    pub lizard_glances: usize,
    /// Recall of lizard glances.
    pub lizard_recall: f64,
    /// Lizard glances missed.
    pub lizard_missed: usize,
    /// Per event kind.
    pub events: Vec<EventScores>,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

impl Tally {
    /// An empty tally for a zone set.
    pub fn new(zones: &ZoneSet) -> Self {
        let k = zones.len();
        let m = MethodTally {
            zone_frames: vec![0; k],
            zone_top1: vec![0; k],
            zone_top3: vec![0; k],
            events: vec![EventTally::default(); EventKind::ALL.len()],
            ..MethodTally::default()
        };
        Self {
            methods: vec![m; Method::ALL.len()],
            zones: k,
        }
    }

    /// Adds a recording and its truth (same frames).
    pub fn add(
        &mut self,
        zones: &ZoneSet,
        params: &AttentionParams,
        a: &RecordingAttention,
        truth: &Truth,
    ) {
        let k = self.zones;
        let (_, true_events, _) = decode_labels(zones, params, &a.times, &a.ends, &truth.labels);
        let road = zones.road();
        let off_road = |g: &Glance| zones.zones()[g.zone].role != ZoneRoleName::ForwardRoad;
        for (mi, method) in Method::ALL.iter().enumerate() {
            let decoded = match method {
                Method::Frame => &a.frame,
                Method::Filter => &a.filtered,
                Method::Smoother => match &a.smoothed {
                    Some(s) => s,
                    None => continue,
                },
            };
            let t = &mut self.methods[mi];
            for (i, &y) in truth.labels.iter().enumerate() {
                let p = &decoded.posterior[i * k..(i + 1) * k];
                let y = y as usize;
                let py = p[y];
                let rank = p.iter().filter(|&&q| q > py).count();
                t.frames += 1;
                t.zone_frames[y] += 1;
                if rank == 0 {
                    t.top1 += 1;
                    t.zone_top1[y] += 1;
                }
                if rank < 3 {
                    t.top3 += 1;
                    t.zone_top3[y] += 1;
                }
                for (z, &q) in p.iter().enumerate() {
                    let hit = if z == y { 1.0 } else { 0.0 };
                    t.brier_sum += (q - hit) * (q - hit);
                    let b = ((q * RELIABILITY_BINS as f64) as usize).min(RELIABILITY_BINS - 1);
                    t.bins[b].0 += 1;
                    t.bins[b].1 += q;
                    t.bins[b].2 += hit;
                }
            }
            let _ = road;
            let detected: Vec<&Glance> = decoded.glances.iter().filter(|g| off_road(g)).collect();
            let true_off: Vec<&TrueGlance> = truth
                .glances
                .iter()
                .filter(|g| off_road(&g.glance))
                .collect();
            t.detected_glances += detected.len();
            t.true_glances += true_off.len();
            t.detected_matched += detected
                .iter()
                .filter(|d| true_off.iter().any(|g| g.glance.matches(d)))
                .count();
            for g in &true_off {
                let found = detected.iter().any(|d| d.matches(&g.glance));
                let slot = if g.head_led {
                    &mut t.owl
                } else {
                    &mut t.lizard
                };
                slot.0 += 1;
                if found {
                    slot.1 += 1;
                    t.true_matched += 1;
                }
            }
            for (ei, kind) in EventKind::ALL.iter().enumerate() {
                let det: Vec<&Event> = decoded.events.iter().filter(|e| e.kind == *kind).collect();
                let tru: Vec<&Event> = true_events.iter().filter(|e| e.kind == *kind).collect();
                let et = &mut t.events[ei];
                et.truth += tru.len();
                et.detected += det.len();
                et.detected_matched += det
                    .iter()
                    .filter(|d| tru.iter().any(|e| e.overlaps(d)))
                    .count();
                for e in &tru {
                    if let Some(d) = det.iter().find(|d| d.overlaps(e)) {
                        et.truth_found += 1;
                        et.latencies.push(d.onset_s - e.onset_s);
                    }
                }
            }
        }
    }

    /// The scores of every method that was seen.
    pub fn finish(&self, zones: &ZoneSet) -> Vec<MethodScores> {
        Method::ALL
            .iter()
            .zip(&self.methods)
            .filter(|(_, t)| t.frames > 0)
            .map(|(&method, t)| MethodScores {
                method,
                frames: t.frames,
                top1: ratio(t.top1, t.frames),
                top3: ratio(t.top3, t.frames),
                per_zone: zones
                    .zones()
                    .iter()
                    .enumerate()
                    .map(|(z, zone)| ZoneAccuracy {
                        zone: zone.name.clone(),
                        frames: t.zone_frames[z],
                        top1: ratio(t.zone_top1[z], t.zone_frames[z]),
                        top3: ratio(t.zone_top3[z], t.zone_frames[z]),
                    })
                    .collect(),
                brier: t.brier_sum / t.frames as f64,
                reliability: t
                    .bins
                    .iter()
                    .enumerate()
                    .map(|(b, &(count, p, hit))| ReliabilityBin {
                        lo: b as f64 / RELIABILITY_BINS as f64,
                        hi: (b + 1) as f64 / RELIABILITY_BINS as f64,
                        count,
                        mean_predicted: if count > 0 {
                            p / count as f64
                        } else {
                            f64::NAN
                        },
                        observed: if count > 0 {
                            hit / count as f64
                        } else {
                            f64::NAN
                        },
                    })
                    .collect(),
                glances_detected: t.detected_glances,
                glances_true: t.true_glances,
                glance_precision: ratio(t.detected_matched, t.detected_glances),
                glance_recall: ratio(t.true_matched, t.true_glances),
                owl_glances: t.owl.0,
                owl_recall: ratio(t.owl.1, t.owl.0),
                lizard_glances: t.lizard.0,
                lizard_recall: ratio(t.lizard.1, t.lizard.0),
                lizard_missed: t.lizard.0 - t.lizard.1,
                events: EventKind::ALL
                    .iter()
                    .zip(&t.events)
                    .map(|(&kind, e)| {
                        let mut l = e.latencies.clone();
                        l.sort_by(f64::total_cmp);
                        EventScores {
                            kind,
                            truth: e.truth,
                            detected: e.detected,
                            precision: ratio(e.detected_matched, e.detected),
                            recall: ratio(e.truth_found, e.truth),
                            mean_latency_s: if l.is_empty() {
                                f64::NAN
                            } else {
                                l.iter().sum::<f64>() / l.len() as f64
                            },
                            median_latency_s: if l.is_empty() {
                                f64::NAN
                            } else {
                                l[l.len() / 2]
                            },
                        }
                    })
                    .collect(),
            })
            .collect()
    }
}

/// The per-true-zone accuracy of one method as a Markdown list (`- zone: frames, top-1 / top-3`),
/// zones without frames left out.
pub fn per_zone_markdown(scores: &[MethodScores], method: Method) -> String {
    scores
        .iter()
        .find(|s| s.method == method)
        .map(|s| {
            s.per_zone
                .iter()
                .filter(|z| z.frames > 0)
                .map(|z| {
                    format!(
                        "- {}: {} frames, {:.1}% / {:.1}%\n",
                        z.zone,
                        z.frames,
                        100.0 * z.top1,
                        100.0 * z.top3
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The attention table (Markdown): one row per method.
pub fn table_markdown(scores: &[MethodScores]) -> String {
    let pct = |v: f64| {
        if v.is_nan() {
            "–".to_owned()
        } else {
            format!("{:.1}%", 100.0 * v)
        }
    };
    let mut s = String::from(
        "| method | top-1 | top-3 | Brier | glance P | glance R | owl R | lizard R (missed) | long distr. P / R | time sharing P / R | AttenD P / R | long distr. onset latency |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for m in scores {
        let ev = |k: EventKind| {
            let e = m.events.iter().find(|e| e.kind == k).expect("every kind");
            format!(
                "{} / {} ({}/{})",
                pct(e.precision),
                pct(e.recall),
                e.detected,
                e.truth
            )
        };
        let lat = m
            .events
            .iter()
            .find(|e| e.kind == EventKind::LongDistraction)
            .map(|e| e.median_latency_s)
            .unwrap_or(f64::NAN);
        s.push_str(&format!(
            "| {} | {} | {} | {:.3} | {} | {} | {} | {} ({} of {}) | {} | {} | {} | {} |\n",
            m.method.as_str(),
            pct(m.top1),
            pct(m.top3),
            m.brier,
            pct(m.glance_precision),
            pct(m.glance_recall),
            pct(m.owl_recall),
            pct(m.lizard_recall),
            m.lizard_missed,
            m.lizard_glances,
            ev(EventKind::LongDistraction),
            ev(EventKind::TimeSharing),
            ev(EventKind::AttendBufferEmpty),
            if lat.is_nan() {
                "–".to_owned()
            } else {
                format!("{lat:+.2} s")
            },
        ));
    }
    s
}
