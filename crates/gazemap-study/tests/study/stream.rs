//! Stream prediction (`gazemap predict`): whole-input normalization reproduces the
//! evaluation's normalized inputs and test predictions of a held-out driver; running
//! normalization uses exactly the statistics of the frames seen so far and ends at the
//! whole-input statistics.

use gazemap_formats::{FrameRecord, Phase};
use gazemap_study::normalize::{PoseStats, Sample};
use gazemap_study::region::TABLE_LEVELS;
use gazemap_study::stream::{Outcome, PredictedFrame};
use gazemap_study::{
    GazeModel, Normalization, Normalizer, PredictOptions, RegionKind, StreamPredictor,
};

use crate::evaluation::{small_evaluation, small_options, small_study};
use crate::support::assert_close;

/// The held-out driver of the tests.
const DRIVER: &str = "d02";

/// The model of the evaluation's folds that hold out `DRIVER` (every phase): the same
/// options, fitted on every other driver's frames.
fn fold_model() -> GazeModel {
    let (records, markers) = small_study();
    let train: Vec<&FrameRecord> = records.iter().filter(|r| r.driver != DRIVER).collect();
    small_options()
        .model
        .fit(train.iter().copied(), markers, &mut |_, _, _| {})
        .unwrap()
}

fn driver_frames() -> Vec<FrameRecord> {
    small_study()
        .0
        .iter()
        .filter(|r| r.driver == DRIVER)
        .cloned()
        .collect()
}

fn run(
    model: &GazeModel,
    normalization: Normalization,
    frames: &[FrameRecord],
) -> Vec<PredictedFrame> {
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization,
    }
    .check()
    .unwrap();
    let mut p = StreamPredictor::new(model, options);
    let mut out = Vec::new();
    for r in frames {
        out.extend(p.push(r.clone()).unwrap());
    }
    out.extend(p.finish().unwrap());
    out
}

fn input_of(f: &PredictedFrame) -> Option<[f64; 6]> {
    match &f.outcome {
        Outcome::Predicted(p) => Some(p.input),
        _ => None,
    }
}

#[test]
fn whole_input_normalization_reproduces_the_evaluation_of_a_held_out_driver() {
    let (records, markers) = small_study();
    let model = fold_model();
    let frames = driver_frames();
    let out = run(&model, Normalization::Whole, &frames);
    assert_eq!(out.len(), frames.len(), "one record per frame");
    for (r, o) in frames.iter().zip(&out) {
        assert_eq!((r.phase, r.frame), (o.phase, o.frame), "in input order");
        assert_eq!(r.pose.is_none(), matches!(o.outcome, Outcome::Missing));
    }
    // The evaluation normalizes the held-out driver with their own frames: the same inputs.
    let normalizer =
        Normalizer::fit(records.iter(), small_options().model.params().normalization).unwrap();
    for (r, o) in frames.iter().zip(&out) {
        if let Some(pose) = &r.pose {
            let expect = normalizer.normalize(DRIVER, r.phase, pose).unwrap();
            assert_eq!(input_of(o), Some(expect), "{} frame {}", r.phase, r.frame);
        }
    }
    // The evaluation's test split of the folds holding out DRIVER: the same coverage counts
    // and NLPD from the predicted distributions of the labelled frames.
    let samples: Vec<Sample> = normalizer.samples(records.iter(), markers).unwrap();
    let evaluation = small_evaluation();
    for phase in Phase::ALL {
        let fold = evaluation
            .phases
            .iter()
            .find(|p| p.phase == phase)
            .and_then(|p| p.folds.iter().find(|f| f.test_driver == DRIVER))
            .expect("a fold holds out the driver");
        let mut inside = [0usize; 3];
        let (mut n, mut nlpd) = (0usize, 0.0);
        for s in samples
            .iter()
            .filter(|s| s.driver == DRIVER && s.phase == phase)
        {
            let o = out
                .iter()
                .find(|o| o.phase == phase && o.frame == s.frame)
                .unwrap();
            let Outcome::Predicted(p) = &o.outcome else {
                panic!("a labelled frame is predicted: {o:?}");
            };
            assert_eq!(p.input, s.input);
            for (k, level) in TABLE_LEVELS.iter().enumerate() {
                let region = p.distribution.region(RegionKind::Ellipse, *level).unwrap();
                inside[k] += usize::from(region.contains(s.target.theta, s.target.phi));
            }
            nlpd += p.distribution.neg_log_density(s.target.theta, s.target.phi);
            n += 1;
        }
        assert_eq!(n, fold.n_test, "{phase}: the test split");
        assert_eq!(
            inside, fold.test.groups[0].inside,
            "{phase}: coverage counts"
        );
        assert_close(
            &format!("{phase}: NLPD"),
            nlpd / n as f64,
            fold.test.nlpd,
            1e-12,
        );
    }
}

#[test]
fn running_normalization_uses_the_frames_so_far_and_ends_at_the_whole_input() {
    let model = fold_model();
    let frames: Vec<FrameRecord> = driver_frames()
        .into_iter()
        .filter(|r| r.phase == Phase::Parked)
        .collect();
    let warmup = 150;
    let running = run(&model, Normalization::Running { warmup }, &frames);
    let whole = run(&model, Normalization::Whole, &frames);
    assert_eq!(running.len(), frames.len());
    // One driver and phase: the running records are in input order too.
    let poses: Vec<_> = frames.iter().filter_map(|r| r.pose).collect();
    let mut seen = 0usize;
    let mut checked = 0;
    for (k, (r, o)) in frames.iter().zip(&running).enumerate() {
        assert_eq!(r.frame, o.frame);
        let Some(pose) = &r.pose else {
            assert!(matches!(o.outcome, Outcome::Missing));
            continue;
        };
        seen += 1;
        // The reference: the two-pass statistics of the poses up to this frame (the warm-up's
        // for the frames held back during it).
        if seen <= warmup + 2 || k % 97 == 0 || k + 1 == frames.len() {
            let reference = PoseStats::of(&poses[..seen.max(warmup)]).unwrap();
            let expect = reference.normalize(pose);
            let got = input_of(o).expect("predicted");
            for i in 0..6 {
                assert_close(&format!("frame {k}, input {i}"), got[i], expect[i], 1e-9);
            }
            checked += 1;
        }
    }
    assert!(checked > warmup, "{checked} frames checked");
    // At the end of the stream the running statistics are those of the whole input.
    let last = |v: &[PredictedFrame]| v.iter().rev().find_map(input_of).unwrap();
    let (a, b) = (last(&running), last(&whole));
    for i in 0..6 {
        assert_close(&format!("last frame, input {i}"), a[i], b[i], 1e-9);
    }
    // And the difference to the whole-input inputs shrinks along the stream.
    let gap = |range: std::ops::Range<usize>| {
        let d: Vec<f64> = range
            .filter_map(|k| Some((input_of(&running[k])?, input_of(&whole[k])?)))
            .map(|(a, b)| (0..6).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    };
    let n = frames.len();
    let (early, late) = (gap(0..n / 10), gap(n - n / 10..n));
    assert!(
        late < 0.2 * early,
        "mean input gap: first tenth {early}, last tenth {late}"
    );
}
