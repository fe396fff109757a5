//! Evaluation on simulated naturalistic drives (the simulator's drive mode), with held-out
//! drivers as Table I: one gaze model is fitted on the labelled study frames of the drivers
//! not evaluated (so no evaluated driver reaches training), each evaluated driver's drive is
//! predicted (whole-input normalization on the
//! drive's own frames), its attention analysed, and compared with the drive's truth
//! ([`crate::evaluate`]). No I/O.

use gazemap_formats::{FrameRecord, MarkerSet, Phase};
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

/// The truth of a drive in the zones of `zones` (a marker's glance is its cell's zone, the
/// road glances the forward road).
pub fn drive_truth(zones: &ZoneSet, drive: &DriveRecording) -> Truth {
    let zone = |m: Option<u32>| match m {
        None => zones.road(),
        Some(m) => zones
            .zone_of_marker(m)
            .or(zones.elsewhere())
            .unwrap_or(zones.road()),
    };
    Truth {
        labels: drive.truth.iter().map(|m| zone(*m) as u16).collect(),
        glances: drive
            .glances
            .iter()
            .map(|g| TrueGlance {
                glance: Glance {
                    zone: zone(g.marker),
                    start_s: g.start_s,
                    end_s: g.end_s,
                    first_frame: 0,
                    last_frame: 0,
                    probability: 1.0,
                },
                head_led: g.head_led,
            })
            .collect(),
    }
}

fn study(context: &str) -> impl FnOnce(gazemap_study::StudyError) -> AttentionError + '_ {
    move |source| AttentionError::Study {
        context: context.to_owned(),
        source: Box::new(source),
    }
}

/// Evaluates the drives of the study's drivers `drivers` (indices) with one model fitted on the
/// frames of `records` of every other driver (every `train_step`-th frame), and returns the
/// folds and the scores summed over them.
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
        let predicted = predict_whole(&fitted, &drive.frames)?;
        let masses = zones.masses_of_frames(&predicted);
        let input = RecordingInput {
            driver: drive.driver.clone(),
            phase: Phase::Driving,
            times: predicted.iter().map(|f| f.time_s).collect(),
            masses,
        };
        let attention = analyse(zones, &hmm, params, &input)?;
        let truth = drive_truth(zones, &drive);
        tally.add(zones, params, &attention, &truth);
        folds.push(DriveFold {
            frames: predicted.iter().map(|f| f.frame).collect(),
            drive,
            attention,
            truth,
        });
    }
    let scores = tally.finish(zones);
    Ok((folds, scores))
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

/// The truth per frame as CSV: `driver,phase,frame,time_s,marker,zone` (empty marker: the
/// forward road).
pub fn truth_frames_csv(zones: &ZoneSet, drive: &DriveRecording, truth: &Truth) -> String {
    let mut s = String::from("driver,phase,frame,time_s,marker,zone\n");
    for ((f, m), z) in drive.frames.iter().zip(&drive.truth).zip(&truth.labels) {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            f.driver,
            f.phase.as_str(),
            f.frame,
            f.time_s,
            m.map(|m| m.to_string()).unwrap_or_default(),
            zones.zones()[*z as usize].name
        ));
    }
    s
}

/// The true glances as JSON Lines.
pub fn truth_glances_jsonl(zones: &ZoneSet, drive: &DriveRecording, truth: &Truth) -> String {
    let mut s = String::new();
    for (g, t) in drive.glances.iter().zip(&truth.glances) {
        s.push_str(
            &serde_json::json!({
                "driver": drive.driver,
                "zone": zones.zones()[t.glance.zone].name,
                "marker": g.marker,
                "start_s": g.start_s,
                "end_s": g.end_s,
                "duration_s": g.end_s - g.start_s,
                "kind": if g.marker.is_none() { "road" } else if g.head_led { "owl" } else { "lizard" },
                "eyes_only": g.eyes_only,
                "task": g.task,
            })
            .to_string(),
        );
        s.push('\n');
    }
    s
}
