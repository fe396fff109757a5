//! Evaluation on simulated naturalistic drives (the simulator's drive mode), with held-out
//! drivers as Table I: one gaze model is fitted on the labelled study frames of the drivers
//! not evaluated (so no evaluated driver reaches training), each evaluated driver's drive is
//! predicted (whole-input normalization on the
//! drive's own frames), its attention analysed, and compared with the drive's truth
//! ([`crate::evaluate`]); and the same leave-one-driver-out with one model per held-out
//! driver, on simulated drives or on recorded drives with their truth files
//! ([`evaluate_drives_lodo`], `gazemap evaluate-attention`). No I/O.

use std::collections::HashMap;

use gazemap_formats::{FrameRecord, GlanceKind, MarkerSet, Phase, TruthFrame, TruthGlance};
use gazemap_study::simulator::drive::{DriveRecording, simulate_drive};
use gazemap_study::stream::PredictedFrame;
use gazemap_study::{
    Config, GazeModel, Normalization, PredictOptions, RegionKind, StreamPredictor,
    ValidGazeModelParams,
};

use crate::evaluate::{MethodScores, Tally, TrueGlance, Truth};
use crate::glances::Glance;
use crate::zones::ZoneSet;
use crate::{
    AttentionError, AttentionParams, RecordingAttention, RecordingInput, ZoneHmm, analyse,
};

/// One evaluated drive.
#[derive(Debug, Clone)]
pub struct DriveFold {
    /// The simulated drive.
    pub drive: DriveRecording,
    /// Its attention.
    pub attention: RecordingAttention,
    /// Its truth in zones.
    pub truth: Truth,
    /// Frame indices of the analysed frames.
    pub frames: Vec<u64>,
}

/// The zone of a truth's marker: its cell's zone (or "elsewhere" when the zones leave it out),
/// the forward road for `None`.
fn truth_zone(zones: &ZoneSet, marker: Option<u32>) -> usize {
    match marker {
        None => zones.road(),
        Some(m) => zones
            .zone_of_marker(m)
            .or(zones.elsewhere())
            .unwrap_or(zones.road()),
    }
}

/// The truth of a drive in the zones of `zones` (a marker's glance is its cell's zone, the
/// road glances the forward road).
pub fn drive_truth(zones: &ZoneSet, drive: &DriveRecording) -> Truth {
    Truth {
        labels: drive
            .truth
            .iter()
            .map(|m| truth_zone(zones, *m) as u16)
            .collect(),
        glances: drive
            .glances
            .iter()
            .map(|g| true_glance(zones, g.marker, g.start_s, g.end_s, g.head_led))
            .collect(),
    }
}

fn true_glance(
    zones: &ZoneSet,
    marker: Option<u32>,
    start_s: f64,
    end_s: f64,
    head_led: bool,
) -> TrueGlance {
    TrueGlance {
        glance: Glance {
            zone: truth_zone(zones, marker),
            start_s,
            end_s,
            first_frame: 0,
            last_frame: 0,
            probability: 1.0,
        },
        head_led,
    }
}

/// One driver's drive (its head-pose frames, in time order) with its truth, as evaluated.
#[derive(Debug, Clone)]
pub struct LabelledDrive {
    /// Driver id (the study's frames of this driver are held out when it is evaluated).
    pub driver: String,
    /// The drive's frames.
    pub frames: Vec<FrameRecord>,
    /// The truth per frame and the true glances.
    pub truth: Truth,
}

impl LabelledDrive {
    /// A simulated drive with its truth in the zones of `zones`.
    pub fn simulated(zones: &ZoneSet, drive: DriveRecording) -> Self {
        let truth = drive_truth(zones, &drive);
        LabelledDrive {
            driver: drive.driver,
            frames: drive.frames,
            truth,
        }
    }
}

/// The drives of `frames` (one per driver, in order of first appearance; a driver with frames in
/// two phases is an error, since the true glances name the driver only) joined
/// with their truth files' records: every frame needs a truth row (driver, phase, frame), and a
/// driver's true glances are those of `glances` with its id. A marker is mapped to its cell's
/// zone in `zones`, an empty marker to the forward road.
pub fn labelled_drives(
    zones: &ZoneSet,
    frames: Vec<FrameRecord>,
    truth_frames: &[TruthFrame],
    glances: &[TruthGlance],
) -> Result<Vec<LabelledDrive>, AttentionError> {
    let truth: HashMap<(&str, Phase, u64), Option<u32>> = truth_frames
        .iter()
        .map(|t| ((t.driver.as_str(), t.phase, t.frame), t.marker))
        .collect();
    let mut order: Vec<(String, Phase)> = Vec::new();
    let mut grouped: HashMap<(String, Phase), Vec<FrameRecord>> = HashMap::new();
    for f in frames {
        let key = (f.driver.clone(), f.phase);
        if !grouped.contains_key(&key) {
            // The true glances carry no phase: one drive per driver.
            if let Some((_, other)) = order.iter().find(|(d, _)| *d == f.driver) {
                return Err(AttentionError::InvalidParameter {
                    key: format!("drive frames of driver {}", f.driver),
                    value: format!("{other} and {}", f.phase),
                    reason:
                        "one drive (one phase) per driver: the true glances name the driver only"
                            .to_owned(),
                });
            }
            order.push(key.clone());
        }
        grouped.entry(key).or_default().push(f);
    }
    order
        .into_iter()
        .map(|key| {
            let frames = grouped.remove(&key).unwrap_or_default();
            let labels = frames
                .iter()
                .map(|f| {
                    truth
                        .get(&(f.driver.as_str(), f.phase, f.frame))
                        .map(|m| truth_zone(zones, *m) as u16)
                        .ok_or_else(|| AttentionError::MissingTruth {
                            driver: f.driver.clone(),
                            phase: f.phase,
                            frame: f.frame,
                        })
                })
                .collect::<Result<Vec<u16>, _>>()?;
            let glances = glances
                .iter()
                .filter(|g| g.driver == key.0)
                .map(|g| {
                    true_glance(
                        zones,
                        g.marker,
                        g.start_s,
                        g.end_s,
                        g.kind == GlanceKind::Owl,
                    )
                })
                .collect();
            Ok(LabelledDrive {
                driver: key.0,
                frames,
                truth: Truth { labels, glances },
            })
        })
        .collect()
}

fn study(context: &str) -> impl FnOnce(gazemap_study::StudyError) -> AttentionError + '_ {
    move |source| AttentionError::Study {
        context: context.to_owned(),
        source: Box::new(source),
    }
}

/// Evaluates the drives of the study's drivers `drivers` (indices) with one model fitted on the
/// frames of `records` of every other driver (every `train_step`-th frame), and returns the
/// folds and the scores summed over them. One fit for all evaluated drivers keeps the demo fast;
/// [`evaluate_drives_lodo`] fits one model per held-out driver.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_drives(
    config: &Config,
    records: &[FrameRecord],
    markers: &MarkerSet,
    zones: &ZoneSet,
    drivers: &[u32],
    model: &ValidGazeModelParams,
    train_step: usize,
    params: &AttentionParams,
) -> Result<(Vec<DriveFold>, Vec<MethodScores>), AttentionError> {
    let hmm = ZoneHmm::new(zones, &params.hmm);
    let mut folds = Vec::new();
    let mut tally = Tally::new(zones);
    let drives = drivers
        .iter()
        .map(|&i| simulate_drive(config, i).map_err(study("simulating the drive")))
        .collect::<Result<Vec<_>, _>>()?;
    let held_out: Vec<&str> = drives.iter().map(|d| d.driver.as_str()).collect();
    let training: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| !held_out.contains(&r.driver.as_str()))
        .step_by(train_step.max(1))
        .collect();
    let fitted = model
        .fit(training.iter().copied(), markers, &mut |_, _, _| {})
        .map_err(study("fitting the drives' model"))?;
    for drive in drives {
        let truth = drive_truth(zones, &drive);
        let (attention, frames) =
            attend_drive(&fitted, zones, &hmm, params, &drive.driver, &drive.frames)?;
        tally.add(zones, params, &attention, &truth);
        folds.push(DriveFold {
            frames,
            drive,
            attention,
            truth,
        });
    }
    let scores = tally.finish(zones);
    Ok((folds, scores))
}

/// The attention of one drive under a fitted model: predicted with whole-input normalization,
/// masses, decoding; and the frame indices analysed.
fn attend_drive(
    fitted: &GazeModel,
    zones: &ZoneSet,
    hmm: &ZoneHmm,
    params: &AttentionParams,
    driver: &str,
    frames: &[FrameRecord],
) -> Result<(RecordingAttention, Vec<u64>), AttentionError> {
    let predicted = predict_whole(fitted, frames)?;
    let masses = zones.masses_of_frames(&predicted);
    let input = RecordingInput {
        driver: driver.to_owned(),
        phase: frames.first().map_or(Phase::Driving, |f| f.phase),
        times: predicted.iter().map(|f| f.time_s).collect(),
        masses,
    };
    let attention = analyse(zones, hmm, params, &input)?;
    Ok((attention, predicted.iter().map(|f| f.frame).collect()))
}

/// One held-out driver of [`evaluate_drives_lodo`].
#[derive(Debug, Clone)]
pub struct LodoFold {
    /// The held-out driver.
    pub driver: String,
    /// Frames of its drive.
    pub frames: usize,
    /// Training frames of its model (the study frames of the other drivers, in the drives'
    /// phases).
    pub training_frames: usize,
    /// The scores of its drive alone, per method.
    pub scores: Vec<MethodScores>,
}

/// Leave-one-driver-out evaluation of the attention layer, as Table I: for each drive, a gaze
/// model is fitted on the study frames `records` of every other driver (in the phases of the
/// drives; a driver without study frames is predicted by a model of all of them), the drive is predicted (whole-input normalization on its own frames), its
/// attention analysed and scored against its truth. Returns each fold's scores and the scores
/// of the counts summed over the folds. `progress(done, total)` is called after each fold.
pub fn evaluate_drives_lodo(
    records: &[FrameRecord],
    markers: &MarkerSet,
    zones: &ZoneSet,
    drives: &[LabelledDrive],
    model: &ValidGazeModelParams,
    params: &AttentionParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<LodoFold>, Vec<MethodScores>), AttentionError> {
    let hmm = ZoneHmm::new(zones, &params.hmm);
    let phases: Vec<Phase> = drives
        .iter()
        .flat_map(|d| d.frames.iter().map(|f| f.phase))
        .fold(Vec::new(), |mut v, p| {
            if !v.contains(&p) {
                v.push(p);
            }
            v
        });
    let mut total = Tally::new(zones);
    let mut folds = Vec::with_capacity(drives.len());
    for (k, drive) in drives.iter().enumerate() {
        if drive.truth.labels.len() != drive.frames.len() {
            return Err(AttentionError::InvalidParameter {
                key: format!("truth of driver {}", drive.driver),
                value: drive.truth.labels.len().to_string(),
                reason: format!(
                    "one label per frame is needed ({} frames)",
                    drive.frames.len()
                ),
            });
        }
        let training: Vec<&FrameRecord> = records
            .iter()
            .filter(|r| r.driver != drive.driver && phases.contains(&r.phase))
            .collect();
        let fitted = model
            .fit(training.iter().copied(), markers, &mut |_, _, _| {})
            .map_err(|source| AttentionError::Study {
                context: format!("fitting the model without driver {}", drive.driver),
                source: Box::new(source),
            })?;
        let (attention, _) =
            attend_drive(&fitted, zones, &hmm, params, &drive.driver, &drive.frames)?;
        let mut fold = Tally::new(zones);
        fold.add(zones, params, &attention, &drive.truth);
        total.add(zones, params, &attention, &drive.truth);
        folds.push(LodoFold {
            driver: drive.driver.clone(),
            frames: drive.frames.len(),
            training_frames: training.len(),
            scores: fold.finish(zones),
        });
        progress(k + 1, drives.len());
    }
    Ok((folds, total.finish(zones)))
}

/// The predictions of a model for frames of one recording, with whole-input normalization on
/// the frames themselves (95% ellipses), as `gazemap attend` offline does.
pub fn predict_whole<'a>(
    model: &GazeModel,
    frames: impl IntoIterator<Item = &'a FrameRecord>,
) -> Result<Vec<PredictedFrame>, AttentionError> {
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization: Normalization::Whole,
    }
    .check()
    .map_err(study("prediction options"))?;
    let mut predictor = StreamPredictor::new(model, options);
    for r in frames {
        predictor
            .push(r.clone())
            .map_err(study("predicting the frames"))?;
    }
    predictor.finish().map_err(study("predicting the frames"))
}

/// The truth files' records of a simulated drive: per frame the marker looked at or shifted
/// toward (with its zone's name in `zones`), and the true glances with how they were made —
/// what `gazemap_formats::truth_frames_csv` and `truth_glances_jsonl` write.
pub fn truth_records(
    zones: &ZoneSet,
    drive: &DriveRecording,
    truth: &Truth,
) -> (Vec<TruthFrame>, Vec<TruthGlance>) {
    let name = |z: usize| Some(zones.zones()[z].name.clone());
    let frames = drive
        .frames
        .iter()
        .zip(&drive.truth)
        .zip(&truth.labels)
        .map(|((f, m), z)| TruthFrame {
            driver: f.driver.clone(),
            phase: f.phase,
            frame: f.frame,
            marker: *m,
            time_s: Some(f.time_s),
            zone: name(*z as usize),
        })
        .collect();
    let glances = drive
        .glances
        .iter()
        .zip(&truth.glances)
        .map(|(g, t)| TruthGlance {
            driver: drive.driver.clone(),
            marker: g.marker,
            start_s: g.start_s,
            end_s: g.end_s,
            kind: match (g.marker, g.head_led) {
                (None, _) => GlanceKind::Road,
                (Some(_), true) => GlanceKind::Owl,
                (Some(_), false) => GlanceKind::Lizard,
            },
            zone: name(t.glance.zone),
            eyes_only: Some(g.eyes_only),
            task: Some(g.task),
        })
        .collect();
    (frames, glances)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use gazemap_formats::{read_truth_frames_from, read_truth_glances_from};

    use super::*;

    /// The truth files written for a simulated drive read back into the truth the simulator
    /// gave (zones per frame, glances with their kind), and a frame without a truth row is an
    /// error naming it.
    #[test]
    fn truth_files_round_trip_to_the_drives_truth() {
        let config = Config::from_toml_str(
            "[drivers]\ncount = 2\nmale = 1\n[drive]\nduration_s = 60.0\n",
            "test",
        )
        .unwrap();
        let car = gazemap_study::simulator::car::Car::new(&config.car).unwrap();
        let markers = car.markers().clone();
        let zones = ZoneSet::from_markers(&markers).unwrap();
        let drives: Vec<DriveRecording> = (0..2)
            .map(|i| simulate_drive(&config, i).unwrap())
            .collect();
        let (mut frames, mut glances) = (Vec::new(), Vec::new());
        for d in &drives {
            let (f, g) = truth_records(&zones, d, &drive_truth(&zones, d));
            frames.extend(f);
            glances.extend(g);
        }
        let frames_csv = gazemap_formats::truth_frames_csv(&frames);
        let glances_jsonl = gazemap_formats::truth_glances_jsonl(&glances);
        let rows = read_truth_frames_from(Path::new("t.csv"), frames_csv.as_bytes()).unwrap();
        let glances =
            read_truth_glances_from(Path::new("g.jsonl"), glances_jsonl.as_bytes()).unwrap();
        assert!(rows.skipped.is_empty() && glances.skipped.is_empty());
        assert_eq!(rows.records, frames);
        let all: Vec<FrameRecord> = drives.iter().flat_map(|d| d.frames.clone()).collect();
        let joined = labelled_drives(&zones, all.clone(), &rows.records, &glances.records).unwrap();
        assert_eq!(joined.len(), 2);
        for (j, d) in joined.iter().zip(&drives) {
            let want = drive_truth(&zones, d);
            assert_eq!(j.driver, d.driver);
            assert_eq!(j.truth.labels, want.labels);
            assert_eq!(j.truth.glances.len(), want.glances.len());
            for (a, b) in j.truth.glances.iter().zip(&want.glances) {
                assert_eq!(a.glance.zone, b.glance.zone);
                assert_eq!(a.glance.start_s, b.glance.start_s);
                assert_eq!(a.glance.end_s, b.glance.end_s);
                // Road glances are neither owl nor lizard in the files.
                if a.glance.zone != zones.road() {
                    assert_eq!(a.head_led, b.head_led);
                }
            }
            assert!(want.labels.iter().any(|&z| z as usize != zones.road()));
        }
        let missing = &rows.records[1..];
        let e = labelled_drives(&zones, all, missing, &glances.records).unwrap_err();
        assert!(
            matches!(&e, AttentionError::MissingTruth { driver, frame, .. } if driver == &drives[0].driver && *frame == rows.records[0].frame),
            "{e}"
        );
    }
}
