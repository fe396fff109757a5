//! The four normalizations of issue 16 on synthetic drivers with a known road-ahead pose:
//! recovery of that pose, independence of the road-anchored input from the glance mix (and
//! Eq. 1's dependence, documented), streaming against whole-input at the end of a stream, the
//! driver state's bit-for-bit reload, and the model file's new field (older files read as
//! Eq. 1).

use std::collections::BTreeMap;
use std::sync::OnceLock;

use gazemap_formats::{FrameRecord, Phase};
use gazemap_geometry::HeadPose;
use gazemap_study::driver_state::{CalibrationSegment, states_from_json, states_to_json};
use gazemap_study::stream::{Outcome, PredictedFrame};
use gazemap_study::{
    GazeModel, GazeModelParams, Normalization, NormalizationOptions, Normalizer, PoseNormalization,
    PredictOptions, Preset, RegionKind, StreamPredictor, StreamSetup,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::evaluation::small_study;
use crate::support::assert_close;

/// The road-ahead pose of the synthetic drivers: `[x, y, z, pitch, yaw, roll]`.
const ROAD: [f64; 6] = [0.05, -0.02, 0.75, -0.05, 0.10, 0.01];
/// Head poses of the glance targets relative to the road pose (pitch, yaw), radians: mirrors,
/// cluster, radio.
const GLANCES: [[f64; 2]; 4] = [[0.0, 0.55], [-0.05, -0.45], [-0.35, 0.0], [-0.40, 0.30]];

/// A synthetic driver at 30 frames/s: road segments (the share `road_share` of the frames,
/// head noise 1° and 3 mm), glances of 20 frames to the four targets with 6-frame transitions
/// each way.
fn synthetic_driver(id: &str, road_share: f64, n: usize, seed: u64) -> Vec<FrameRecord> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = |sd: f64| -> f64 {
        sd * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut rng)
    };
    let mut poses: Vec<[f64; 6]> = Vec::with_capacity(n);
    let glance_frames = 32.0;
    let road_mean = glance_frames * road_share / (1.0 - road_share);
    let mut k = 0usize;
    while poses.len() < n {
        let road_len = (road_mean * (0.5 + (k % 5) as f64 / 4.0)).round() as usize;
        poses.extend(std::iter::repeat_n(ROAD, road_len));
        let t = GLANCES[k % GLANCES.len()];
        let at = |s: f64| {
            let mut p = ROAD;
            p[3] += s * t[0];
            p[4] += s * t[1];
            p
        };
        for i in 1..=6 {
            poses.push(at(i as f64 / 7.0));
        }
        poses.extend(std::iter::repeat_n(at(1.0), 20));
        for i in (1..=6).rev() {
            poses.push(at(i as f64 / 7.0));
        }
        k += 1;
    }
    poses.truncate(n);
    poses
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let noise = [
                g(0.003),
                g(0.003),
                g(0.003),
                g(1f64.to_radians()),
                g(1f64.to_radians()),
                g(0.5f64.to_radians()),
            ];
            FrameRecord {
                driver: id.to_owned(),
                phase: Phase::Driving,
                frame: i as u64,
                time_s: i as f64 / 30.0,
                target: None,
                pose: Some(HeadPose::from_array(std::array::from_fn(|j| {
                    p[j] + noise[j]
                }))),
                tags_used: 5,
                residual: None,
                calibration: false,
            }
        })
        .collect()
}

fn road_share(frames: &[FrameRecord]) -> f64 {
    let road = frames
        .iter()
        .filter(|r| {
            let p = r.pose.unwrap().to_array();
            (p[4] - ROAD[4]).abs() < 5f64.to_radians() && (p[3] - ROAD[3]).abs() < 5f64.to_radians()
        })
        .count();
    road as f64 / frames.len() as f64
}

/// The stated tolerances of the road-ahead pose: 0.3° in yaw and pitch, 0.2° in roll, 1 mm in
/// position (about 10 standard errors of the road frames' mean; the kernel's pull toward the
/// transitions is below 0.1°).
fn assert_road_pose(what: &str, got: &[f64; 6]) {
    for (i, tol) in [
        1e-3,
        1e-3,
        1e-3,
        0.3f64.to_radians(),
        0.3f64.to_radians(),
        0.2f64.to_radians(),
    ]
    .iter()
    .enumerate()
    {
        assert_close(&format!("{what}, parameter {i}"), got[i], ROAD[i], *tol);
    }
}

fn scales() -> BTreeMap<Phase, [f64; 6]> {
    BTreeMap::from([(Phase::Driving, [0.01, 0.01, 0.01, 0.1, 0.2, 0.02])])
}

#[test]
fn each_normalization_recovers_the_road_ahead_pose() {
    let mostly_road = synthetic_driver("a", 0.9, 6000, 1);
    let half_road = synthetic_driver("b", 0.5, 6000, 2);
    assert_close("road share of a", road_share(&mostly_road), 0.9, 0.03);
    assert_close("road share of b", road_share(&half_road), 0.5, 0.05);
    let both: Vec<&FrameRecord> = mostly_road.iter().chain(&half_road).collect();
    let options = NormalizationOptions::paper();
    let road = HeadPose::from_array(ROAD);
    for method in [PoseNormalization::RoadAnchored, PoseNormalization::Offset] {
        let n = Normalizer::fit_method(both.iter().copied(), options, method, &scales()).unwrap();
        for d in ["a", "b"] {
            let s = n.stats(d, Phase::Driving).unwrap();
            assert_road_pose(&format!("{} location of {d}", method.as_str()), &s.mean);
            // The road pose normalizes to (about) zero.
            let x = n.normalize(d, Phase::Driving, &road).unwrap();
            for (i, v) in x.iter().enumerate() {
                assert!(
                    v.abs() <= 0.03 || (i < 3 && v.abs() < 1e-3),
                    "{method:?} {d} {i}: {v}"
                );
            }
            let want_sd = match method {
                PoseNormalization::Offset => [1.0; 6],
                _ => scales()[&Phase::Driving],
            };
            assert_eq!(
                s.sd, want_sd,
                "{method:?}: the scale is not the driver's own"
            );
        }
    }
    // Calibration segment: the first road segment (the first 100 frames are road for both
    // drivers) as the segment recovers the road pose; its statistics are the segment's.
    let model = driving_model(PoseNormalization::Eq1);
    for frames in [&mostly_road, &half_road] {
        let setup = StreamSetup {
            method: Some(PoseNormalization::Calibration),
            calibration_segment: Some(CalibrationSegment::Frames { start: 0, end: 16 }),
            ..StreamSetup::default()
        };
        let (_, states) = run_with(model, Normalization::Whole, setup, frames);
        let c = states.values().next().unwrap().calibration.unwrap();
        // 16 frames of noise 1°: 4 standard errors is 1°.
        for (i, tol) in [0.003, 0.003, 0.003, 0.017, 0.017, 0.009]
            .iter()
            .enumerate()
        {
            assert_close(
                &format!("calibration location {i}"),
                c.mean[i],
                ROAD[i],
                *tol,
            );
        }
        let want = gazemap_study::PoseStats::of(
            frames[..16]
                .iter()
                .map(|r| r.pose.as_ref().unwrap())
                .collect::<Vec<_>>(),
        )
        .unwrap();
        for i in 0..6 {
            assert_close("segment mean", c.mean[i], want.mean[i], 1e-12);
            assert_close("segment sd", c.sd[i], want.sd[i], 1e-9 * want.sd[i]);
        }
    }
    // Eq. 1 documents the problem: its location is the mean over all frames, which the glances
    // pull away from the road pose (by several degrees for the driver on the road half the
    // time).
    let eq1 = Normalizer::fit(both.iter().copied(), options).unwrap();
    let b = eq1.stats("b", Phase::Driving).unwrap();
    assert!(
        (b.mean[3] - ROAD[3]).abs() > 3f64.to_radians(),
        "Eq. 1's pitch location {} is the road's",
        b.mean[3].to_degrees()
    );
}

#[test]
fn road_anchored_input_does_not_depend_on_the_glance_mix_and_eq1_does() {
    let a = synthetic_driver("a", 0.9, 6000, 3);
    let b = synthetic_driver("b", 0.5, 6000, 4);
    let both: Vec<&FrameRecord> = a.iter().chain(&b).collect();
    let options = NormalizationOptions::paper();
    // The same pose: 5° to the right of the road and 3° down.
    let mut probe = ROAD;
    probe[4] += 5f64.to_radians();
    probe[3] -= 3f64.to_radians();
    let probe = HeadPose::from_array(probe);
    let anchored = Normalizer::fit_method(
        both.iter().copied(),
        options,
        PoseNormalization::RoadAnchored,
        &scales(),
    )
    .unwrap();
    let xa = anchored.normalize("a", Phase::Driving, &probe).unwrap();
    let xb = anchored.normalize("b", Phase::Driving, &probe).unwrap();
    for i in 0..6 {
        // The location's tolerance over the pooled scale: 0.3°/0.1 rad ≈ 0.05, 1 mm/1 cm = 0.1.
        assert_close(&format!("road-anchored input {i}"), xa[i], xb[i], 0.1);
    }
    // Eq. 1 gives the same pose a different input: the glance mix moves the mean and the
    // standard deviation (b's σ of pitch is far larger than a's).
    let eq1 = Normalizer::fit(both.iter().copied(), options).unwrap();
    let ea = eq1.normalize("a", Phase::Driving, &probe).unwrap();
    let eb = eq1.normalize("b", Phase::Driving, &probe).unwrap();
    let gap = (0..6).map(|i| (ea[i] - eb[i]).abs()).fold(0.0, f64::max);
    assert!(
        gap > 0.5,
        "Eq. 1 inputs of the same pose differ by only {gap}"
    );
}

/// A small model of the small study's driving phase under a normalization (fitted once).
fn driving_model(method: PoseNormalization) -> &'static GazeModel {
    static MODELS: OnceLock<std::sync::Mutex<BTreeMap<PoseNormalization, &'static GazeModel>>> =
        OnceLock::new();
    let cache = MODELS.get_or_init(Default::default);
    let mut cache = cache.lock().unwrap();
    cache.entry(method).or_insert_with(|| {
        let (records, markers) = small_study();
        let train: Vec<&FrameRecord> = records
            .iter()
            .filter(|r| r.phase == Phase::Driving && r.driver != "d02")
            .collect();
        let m = GazeModelParams::new(Preset::Full)
            .inducing(16)
            .search_frames(400)
            .pose_normalization(method)
            .check()
            .unwrap()
            .fit(train.iter().copied(), markers, &mut |_, _, _| {})
            .unwrap();
        Box::leak(Box::new(m))
    })
}

fn run_with(
    model: &GazeModel,
    normalization: Normalization,
    setup: StreamSetup,
    frames: &[FrameRecord],
) -> (
    Vec<PredictedFrame>,
    gazemap_study::driver_state::DriverStates,
) {
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization,
    }
    .check()
    .unwrap();
    let mut p = StreamPredictor::with_setup(model, options, setup).unwrap();
    let mut out = Vec::new();
    for r in frames {
        out.extend(p.push(r.clone()).unwrap());
    }
    let (last, states) = p.finish_with_states().unwrap();
    out.extend(last);
    (out, states)
}

fn held_out_drive() -> Vec<FrameRecord> {
    small_study()
        .0
        .iter()
        .filter(|r| r.driver == "d02" && r.phase == Phase::Driving)
        .cloned()
        .collect()
}

fn predicted(f: &PredictedFrame) -> ([f64; 6], [f64; 4]) {
    let Outcome::Predicted(p) = &f.outcome else {
        panic!("frame {} not predicted: {:?}", f.frame, f.outcome);
    };
    let d = &p.distribution;
    (p.input, [d.theta, d.phi, d.sd_theta, d.sd_phi])
}

fn first_posed(frames: &[FrameRecord]) -> usize {
    frames.iter().position(|r| r.pose.is_some()).unwrap()
}

#[test]
fn streaming_and_whole_input_agree_at_the_end_of_a_stream() {
    let frames = held_out_drive();
    let last = frames.iter().rposition(|r| r.pose.is_some()).unwrap();
    for method in [PoseNormalization::RoadAnchored, PoseNormalization::Offset] {
        let model = driving_model(method);
        let setup = || StreamSetup {
            warmup_s: 10.0,
            ..StreamSetup::default()
        };
        let running = run_with(
            model,
            Normalization::Running { warmup: 150 },
            setup(),
            &frames,
        );
        let whole = run_with(model, Normalization::Whole, setup(), &frames);
        assert_eq!(running.0.len(), frames.len());
        // The same state at the end (the cells; the stream also kept the pose it tracked).
        assert_eq!(running.1.len(), whole.1.len());
        for ((kr, r), (kw, w)) in running.1.iter().zip(&whole.1) {
            assert_eq!(kr, kw);
            assert!(
                r.road.same_cells(&w.road),
                "{kr:?}: the same road-pose cells"
            );
            assert!(r.road.tracked().is_some() && w.road.tracked().is_none());
            assert_eq!(
                (r.seconds, r.last_time_s, &r.running, &r.calibration),
                (w.seconds, w.last_time_s, &w.running, &w.calibration)
            );
        }
        // Running: emitted at once, in order, the first 10 s calibrating.
        let t0 = frames[first_posed(&frames)].time_s;
        let mut last_posed = t0;
        for (r, f) in frames.iter().zip(&running.0) {
            assert_eq!(r.frame, f.frame);
            if r.pose.is_some() {
                last_posed = r.time_s;
            }
            assert_eq!(
                f.calibrating,
                last_posed - t0 < 10.0 - 1e-9,
                "at {} s",
                r.time_s
            );
        }
        assert!(whole.0.iter().all(|f| !f.calibrating));
        // The stream follows the road pose by mean shift from the last one between full
        // searches: at the end it is the whole input's to within the mean shift's tolerance
        // (10⁻³ of the 2° bandwidth, about 3.5e-5 rad; in the input, divided by the scale).
        let (xr, dr) = predicted(&running.0[last]);
        let (xw, dw) = predicted(&whole.0[last]);
        let scale = match method {
            PoseNormalization::RoadAnchored => model.pose_scale()[&Phase::Driving],
            _ => [1.0; 6],
        };
        for k in 0..6 {
            assert_close(
                &format!("{method:?}: the last frame's input {k}"),
                xr[k] * scale[k],
                xw[k] * scale[k],
                2e-4,
            );
        }
        for k in 0..4 {
            assert_close("last frame's distribution", dr[k], dw[k], 1e-3);
        }
        // An early frame was normalized with the road pose of the frames so far, not the end's.
        let first = first_posed(&frames);
        assert_ne!(
            predicted(&running.0[first + 5]).0,
            predicted(&whole.0[first + 5]).0
        );
    }
}

/// A calibration segment marked in the frames' `calibration` column is the same segment as the
/// frames range it marks: the same statistics, the same records (held back, then calibrating),
/// in running and whole mode. A segment that starts later holds the frames before it too.
#[test]
fn a_calibration_column_marks_the_same_segment_as_a_frames_range() {
    let model = driving_model(PoseNormalization::Eq1);
    let frames = held_out_drive();
    let (start, end) = (frames[40].frame, frames[340].frame);
    let marked: Vec<FrameRecord> = frames
        .iter()
        .map(|r| FrameRecord {
            calibration: (start..end).contains(&r.frame),
            ..r.clone()
        })
        .collect();
    let setup = |segment| StreamSetup {
        method: Some(PoseNormalization::Calibration),
        calibration_segment: Some(segment),
        ..StreamSetup::default()
    };
    for normalization in [Normalization::Running { warmup: 150 }, Normalization::Whole] {
        let by_range = run_with(
            model,
            normalization,
            setup(CalibrationSegment::Frames { start, end }),
            &frames,
        );
        let by_column = run_with(
            model,
            normalization,
            setup(CalibrationSegment::Column),
            &marked,
        );
        assert_eq!(
            by_range.1, by_column.1,
            "{normalization:?}: the same states"
        );
        let c = by_column.1.values().next().unwrap().calibration.unwrap();
        let want = gazemap_study::PoseStats::of(
            frames[40..340]
                .iter()
                .filter_map(|r| r.pose.as_ref())
                .collect::<Vec<_>>(),
        )
        .unwrap();
        for i in 0..6 {
            // Welford's running mean against the two-pass one.
            assert_close("the segment's mean", c.mean[i], want.mean[i], 1e-12);
        }
        assert_eq!(by_range.0.len(), frames.len());
        assert_eq!(
            by_range.0, by_column.0,
            "{normalization:?}: the same records"
        );
        if let Normalization::Running { .. } = normalization {
            // Every frame up to the segment's end came held back (calibrating); the rest not.
            for f in &by_column.0 {
                assert_eq!(f.calibrating, f.frame < end, "frame {}", f.frame);
            }
        }
    }
}

#[test]
fn a_saved_driver_state_reloads_bit_for_bit_and_continues_the_stream() {
    let frames = held_out_drive();
    let half = frames.len() / 2;
    let model = driving_model(PoseNormalization::RoadAnchored);
    let running = Normalization::Running { warmup: 150 };
    let keep = || StreamSetup {
        keep_states: true,
        ..StreamSetup::default()
    };
    let (whole_run, _) = run_with(model, running, keep(), &frames);
    let (_, saved) = run_with(model, running, keep(), &frames[..half]);
    let json = states_to_json(&saved);
    let loaded = states_from_json(&json, PoseNormalization::RoadAnchored).unwrap();
    assert_eq!(loaded, saved, "the state reloads bit for bit");
    assert_eq!(states_to_json(&loaded), json, "and writes the same bytes");
    let (second, _) = run_with(
        model,
        running,
        StreamSetup {
            states: loaded,
            keep_states: true,
            ..StreamSetup::default()
        },
        &frames[half..],
    );
    assert_eq!(
        second.as_slice(),
        &whole_run[half..],
        "a reloaded driver continues as if never stopped"
    );
    // A state of another normalization is refused.
    let e = states_from_json(&json, PoseNormalization::Offset).unwrap_err();
    assert!(e.to_string().contains("road_anchored"), "{e}");
}

#[test]
fn the_model_file_stores_the_normalization_and_older_files_read_as_eq1() {
    let model = driving_model(PoseNormalization::RoadAnchored);
    let bytes = model.to_bytes();
    let back = GazeModel::from_bytes(&bytes).unwrap();
    assert_eq!(back.pose_normalization(), PoseNormalization::RoadAnchored);
    assert_eq!(back.pose_scale(), model.pose_scale());
    assert_eq!(&back, model);
    // The same file without the field (as written before issue 16) reads as Eq. 1.
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[24..24 + len]).unwrap();
    header.as_object_mut().unwrap().remove("pose_normalization");
    let json = serde_json::to_vec(&header).unwrap();
    let mut old = bytes[..16].to_vec();
    old.extend_from_slice(&(json.len() as u64).to_le_bytes());
    old.extend_from_slice(&json);
    old.extend_from_slice(&bytes[24 + len..bytes.len() - 4]);
    let crc = crc32(&old);
    old.extend_from_slice(&crc.to_le_bytes());
    let read = GazeModel::from_bytes(&old).unwrap();
    assert_eq!(read.pose_normalization(), PoseNormalization::Eq1);
    assert!(read.pose_scale().is_empty());
    // A road-anchored model without its scale is refused.
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[24..24 + len]).unwrap();
    header["pose_normalization"]["scale"] = serde_json::json!({});
    let json = serde_json::to_vec(&header).unwrap();
    let mut bad = bytes[..16].to_vec();
    bad.extend_from_slice(&(json.len() as u64).to_le_bytes());
    bad.extend_from_slice(&json);
    bad.extend_from_slice(&bytes[24 + len..bytes.len() - 4]);
    let crc = crc32(&bad);
    bad.extend_from_slice(&crc.to_le_bytes());
    let e = GazeModel::from_bytes(&bad).unwrap_err().to_string();
    assert!(e.contains("pooled scale"), "{e}");
}

/// CRC-32 (IEEE), bitwise: the model file's checksum, written out so the test needs no crate.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}
