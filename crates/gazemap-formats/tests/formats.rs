//! Integration tests of the file formats: round trips, the shipped examples, and every kind of
//! bad input with the location and value it must report.

use std::path::{Path, PathBuf};

use gazemap_formats::{
    CameraFile, FRAME_COLUMNS, FormatError, FrameRecord, FramesReader, FramesWriter, Headband,
    Location, MarkerSet, Phase, check_file, read_frames, write_frames,
};
use gazemap_geometry::{EulerAngles, HeadPose};
use nalgebra::Vector3;
use proptest::prelude::*;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn header() -> String {
    FRAME_COLUMNS.join(",")
}

fn frames_errors(text: &str) -> Vec<Result<FrameRecord, FormatError>> {
    FramesReader::from_reader(Path::new("t.csv"), text.as_bytes())
        .expect("header is valid")
        .collect()
}

const GOOD_ROW: &str = "d01,parked,0,0.0,5,0.05,0.1,0.7,-2.0,10.0,1.0,9,0.4,0";

#[test]
fn the_shipped_examples_are_valid() {
    let markers = MarkerSet::read(&examples().join("markers.json")).unwrap();
    assert_eq!(markers.len(), 21);
    assert_eq!(
        markers.iter().map(|m| m.id).collect::<Vec<_>>(),
        (1..=21).collect::<Vec<_>>()
    );
    let frames = read_frames(&examples().join("headpose.csv"), Some(&markers)).unwrap();
    assert!(frames.skipped.is_empty(), "{:?}", frames.skipped);
    assert!(frames.records.iter().any(FrameRecord::is_missing));
    let headband = Headband::read(&examples().join("headband.json")).unwrap();
    assert_eq!(headband.tags.len(), 17);
    for name in ["driver_camera.json", "road_camera.json"] {
        CameraFile::read(&examples().join(name)).unwrap();
    }
}

#[test]
fn a_nan_in_row_7_names_file_line_column_and_value() {
    let mut text = header() + "\n";
    for i in 0..10 {
        let row = if i == 5 {
            GOOD_ROW.replace("10.0", "NaN")
        } else {
            GOOD_ROW.to_owned()
        };
        text += &(row + "\n");
    }
    let results = frames_errors(&text);
    assert_eq!(results.len(), 10, "the stream goes on past the bad record");
    let errors: Vec<_> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert_eq!(errors.len(), 1);
    assert_bad_field(errors[0], 7, "yaw_deg", "NaN");
    assert_eq!(
        errors[0].to_string(),
        "t.csv:7: column \"yaw_deg\": not a finite number (value \"NaN\")"
    );
}

#[test]
fn header_problems_are_errors_naming_the_column() {
    let cut = |skip: &str| {
        FRAME_COLUMNS
            .iter()
            .filter(|c| **c != skip)
            .copied()
            .collect::<Vec<_>>()
            .join(",")
    };
    let missing = FramesReader::from_reader(Path::new("t.csv"), cut("yaw_deg").as_bytes())
        .err()
        .unwrap();
    assert!(
        matches!(&missing, FormatError::MissingColumn { column, .. } if column == "yaw_deg"),
        "{missing}"
    );
    assert!(
        missing
            .to_string()
            .starts_with("t.csv:1: missing column \"yaw_deg\"")
    );

    let renamed = header().replace("yaw_deg", "yaw_rad");
    let unexpected = FramesReader::from_reader(Path::new("t.csv"), renamed.as_bytes())
        .err()
        .unwrap();
    assert!(
        matches!(&unexpected, FormatError::UnexpectedColumn { column, .. } if column == "yaw_rad")
    );

    let doubled = header() + ",driver";
    let dup = FramesReader::from_reader(Path::new("t.csv"), doubled.as_bytes())
        .err()
        .unwrap();
    assert!(matches!(&dup, FormatError::DuplicateColumn { column, .. } if column == "driver"));
}

/// The optional `calibration` column (issue 16): read when present (0/1/false/true/empty), every
/// frame outside the segment when absent, a bad value an error on its row only, written back by
/// `write_frames` when a record is in a segment, and refused by a writer without the column.
#[test]
fn the_optional_calibration_column_marks_the_segment() {
    let text = format!(
        "calibration,{}\n1,{GOOD_ROW}\n,{GOOD_ROW}\n0,{GOOD_ROW}\ntrue,{GOOD_ROW}\nyes,{GOOD_ROW}\n",
        header()
    );
    let results: Vec<_> = FramesReader::from_reader(Path::new("t.csv"), text.as_bytes())
        .unwrap()
        .collect();
    assert_eq!(results.len(), 5);
    let flags: Vec<Option<bool>> = results
        .iter()
        .map(|r| r.as_ref().ok().map(|r| r.calibration))
        .collect();
    assert_eq!(
        flags,
        [Some(true), Some(false), Some(false), Some(true), None]
    );
    assert_bad_field(results[4].as_ref().unwrap_err(), 6, "calibration", "yes");
    let plain = format!("{}\n{GOOD_ROW}\n", header());
    let r = read_frames_text(&plain);
    assert!(!r.calibration, "no column: outside the segment");

    let records: Vec<FrameRecord> = results.into_iter().filter_map(Result::ok).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.csv");
    write_frames(&path, &records).unwrap();
    let back = read_frames(&path, None).unwrap();
    assert_eq!(back.records, records, "the flag survives a round trip");
    let mut w = FramesWriter::new(Vec::new()).unwrap();
    let err = w.write(&records[0]).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput, "{err}");
    let doubled = format!("calibration,{},calibration\n", header());
    assert!(matches!(
        FramesReader::from_reader(Path::new("t.csv"), doubled.as_bytes()).err(),
        Some(FormatError::DuplicateColumn { .. })
    ));
}

/// `error` is a bad field at this line, column and value.
fn assert_bad_field(error: &FormatError, want_line: u64, want_column: &str, want_value: &str) {
    match error {
        FormatError::BadField {
            line,
            column,
            value,
            ..
        } => assert_eq!(
            (*line, column.as_str(), value.as_str()),
            (want_line, want_column, want_value)
        ),
        other => panic!("unexpected error {other:?}"),
    }
}

fn read_frames_text(text: &str) -> FrameRecord {
    FramesReader::from_reader(Path::new("t.csv"), text.as_bytes())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
}

#[test]
fn record_problems_are_reported_and_skipped() {
    let rows = [
        (GOOD_ROW.to_owned() + ",extra", "fields"),
        (GOOD_ROW.replace(",9,", ",nine,"), "tags_used"),
        (GOOD_ROW.replace("parked", "flying"), "phase"),
        (GOOD_ROW.replace(",5,", ",0,"), "target"),
        (GOOD_ROW.replace(",0.7,", ",inf,"), "z_m"),
        (GOOD_ROW.replace(",0.7,", ",,"), "z_m"),
        (GOOD_ROW.replace(",0.4,", ",-0.4,"), "residual_deg"),
        (GOOD_ROW.replace("d01,", ","), "driver"),
        (GOOD_ROW[..GOOD_ROW.len() - 1].to_owned() + "2", "missing"),
    ];
    let mut text = header() + "\n";
    for (row, _) in &rows {
        text += &(row.clone() + "\n");
    }
    text += GOOD_ROW;
    let results = frames_errors(&text);
    assert_eq!(results.len(), rows.len() + 1);
    for (i, ((_, what), result)) in rows.iter().zip(&results).enumerate() {
        let err = result.as_ref().expect_err(what);
        let message = err.to_string();
        assert!(
            message.starts_with(&format!("t.csv:{}:", i + 2)),
            "{message}"
        );
        assert!(message.contains(what), "{what}: {message}");
    }
    assert!(
        results.last().unwrap().is_ok(),
        "the good record after the bad ones is read"
    );
}

#[test]
fn unknown_targets_are_rejected_when_markers_are_known() {
    let markers = MarkerSet::read(&examples().join("markers.json")).unwrap();
    let text = header() + "\n" + &GOOD_ROW.replace(",5,", ",25,");
    let results: Vec<_> = FramesReader::from_reader(Path::new("t.csv"), text.as_bytes())
        .unwrap()
        .with_known_markers(&markers)
        .collect();
    let message = results[0].as_ref().unwrap_err().to_string();
    assert!(message.contains("unknown marker id"), "{message}");
    assert!(message.contains("\"25\""), "{message}");
}

#[test]
fn missing_frames_need_no_pose() {
    let text = header() + "\nd01,driving,3,0.1,,,,,,,,0,,1\nd01,driving,4,0.13,,NaN,,,,,,,,true\n";
    let results = frames_errors(&text);
    for r in results {
        let r = r.unwrap();
        assert!(r.is_missing());
        assert_eq!(r.phase, Phase::Driving);
    }
}

fn arb_record() -> impl Strategy<Value = FrameRecord> {
    (
        "[a-z][a-z0-9_]{0,6}",
        prop::bool::ANY,
        0u64..1_000_000,
        0.0f64..10_000.0,
        prop::option::of(1u32..30),
        prop::option::of((
            prop::array::uniform3(-1.0f64..1.0),
            prop::array::uniform3(-1.5f64..1.5),
        )),
        0u32..17,
        prop::option::of(0.0f64..10.0),
        prop::bool::weighted(0.1),
    )
        .prop_map(
            |(driver, parked, frame, time_s, target, pose, tags_used, residual, calibration)| {
                FrameRecord {
                    driver,
                    phase: if parked {
                        Phase::Parked
                    } else {
                        Phase::Driving
                    },
                    frame,
                    time_s,
                    target,
                    pose: pose.map(|(p, a)| {
                        HeadPose::new(Vector3::from(p), EulerAngles::new(a[0], a[1], a[2]))
                    }),
                    tags_used,
                    residual,
                    calibration,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn frames_round_trip_through_a_file(records in prop::collection::vec(arb_record(), 0..20)) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frames.csv");
        write_frames(&path, &records).unwrap();
        let back = read_frames(&path, None).unwrap();
        prop_assert!(back.skipped.is_empty());
        prop_assert_eq!(back.records.len(), records.len());
        for (a, b) in records.iter().zip(&back.records) {
            prop_assert_eq!(&a.driver, &b.driver);
            prop_assert_eq!((a.phase, a.frame, a.target, a.tags_used), (b.phase, b.frame, b.target, b.tags_used));
            prop_assert_eq!(a.calibration, b.calibration);
            prop_assert_eq!(a.time_s, b.time_s);
            // Radians → degrees → radians: a few ulps.
            match (a.residual, b.residual) {
                (None, None) => {}
                (Some(x), Some(y)) => prop_assert!((x - y).abs() <= 4.0 * f64::EPSILON * x.max(1.0)),
                _ => prop_assert!(false, "residual presence changed"),
            }
            match (&a.pose, &b.pose) {
                (None, None) => {}
                (Some(p), Some(q)) => {
                    prop_assert_eq!(p.position_m, q.position_m);
                    // Radians → degrees → radians: a few ulps.
                    for (x, y) in p.to_array().iter().zip(q.to_array()) {
                        prop_assert!((x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(1.0));
                    }
                }
                _ => prop_assert!(false, "missing flag changed"),
            }
        }
    }
}

fn markers_text(body: &str) -> String {
    format!(
        "{{\n  \"schema\": \"gazemap.markers/1\",\n  \"frame\": \"driver_camera\",\n  \"markers\": [\n{body}\n  ]\n}}\n"
    )
}

const M1: &str =
    r#"    {"id": 1, "name": "a", "group": "windshield", "position_m": [0.1, 0.2, 0.3]}"#;
const M2: &str = r#"    {"id": 2, "name": "b", "group": "mirror", "position_m": [0.1, 0.2, 0.3], "sigma_m": 0.01}"#;

fn parse_markers(body: &str) -> Result<MarkerSet, FormatError> {
    MarkerSet::parse(Path::new("m.json"), &markers_text(body))
}

#[test]
fn marker_errors_point_at_the_element() {
    // Duplicate id: reported on the line of the second marker (line 6), with both indices.
    let err = parse_markers(&format!("{M1},\n{}", M1.replace("\"a\"", "\"c\""))).unwrap_err();
    match &err {
        FormatError::InvalidValue {
            at,
            pointer,
            reason,
            ..
        } => {
            assert_eq!(
                *at,
                Location {
                    line: 6,
                    column: Some(5)
                }
            );
            assert_eq!(pointer, "markers[1].id");
            assert!(reason.contains("duplicate marker id 1"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    // Wrong type: the JSON path and the position inside the element.
    let err = parse_markers(&format!("{M1},\n{}", M2.replace("0.01", "\"small\""))).unwrap_err();
    let message = err.to_string();
    assert!(message.starts_with("m.json:6:"), "{message}");
    assert!(message.contains("markers[1].sigma_m"), "{message}");
    // Unknown field, unknown group, number out of range, syntax error.
    for (body, expect) in [
        (M1.replace("\"name\"", "\"nmae\""), "unknown field"),
        (M1.replace("windshield", "roof"), "unknown variant"),
        (M1.replace("0.3", "1e999"), "out of range"),
        (M1.replace('}', ""), "m.json:"),
    ] {
        let message = parse_markers(&body).unwrap_err().to_string();
        assert!(message.contains(expect), "{expect}: {message}");
    }
    // Semantic checks.
    assert!(parse_markers(&M1.replace("\"id\": 1", "\"id\": 0")).is_err());
    assert!(parse_markers(&M2.replace("0.01", "-0.01")).is_err());
    assert!(parse_markers("").is_err());
    let wrong_schema = markers_text(M1).replace("markers/1", "markers/9");
    assert!(matches!(
        MarkerSet::parse(Path::new("m.json"), &wrong_schema),
        Err(FormatError::WrongSchema { .. })
    ));
}

#[test]
fn markers_round_trip_through_a_file() {
    let set = parse_markers(&format!("{M1},\n{M2}")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("markers.json");
    set.write(&path).unwrap();
    assert_eq!(MarkerSet::read(&path).unwrap(), set);
}

#[test]
fn camera_and_headband_validation() {
    let camera = std::fs::read_to_string(examples().join("driver_camera.json")).unwrap();
    let parse = |t: &str| CameraFile::parse(Path::new("c.json"), t);
    assert!(parse(&camera.replace("\"fx\": 920.0", "\"fx\": -920.0")).is_err());
    assert!(parse(&camera.replace("\"width\": 1280", "\"width\": 0")).is_err());
    let unnormalized = camera.replace("[1, 0, 0, 0]", "[2, 0, 0, 0]");
    let message = parse(&unnormalized).unwrap_err().to_string();
    assert!(message.contains("quaternion_wxyz"), "{message}");
    let euler = camera.replace(
        "\"quaternion_wxyz\": [1, 0, 0, 0]",
        "\"euler_deg\": {\"pitch\": 0, \"yaw\": 90, \"roll\": 0}",
    );
    let cam = parse(&euler).unwrap();
    assert!(
        (cam.driver_camera_from_camera.rotation().angle() - std::f64::consts::FRAC_PI_2).abs()
            < 1e-12
    );
    let both = camera.replace(
        "\"quaternion_wxyz\": [1, 0, 0, 0]",
        "\"quaternion_wxyz\": [1, 0, 0, 0], \"euler_deg\": {\"pitch\": 0, \"yaw\": 0, \"roll\": 0}",
    );
    assert!(parse(&both).unwrap_err().to_string().contains("not both"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.json");
    let original = parse(&camera).unwrap();
    original.write(&path).unwrap();
    assert_eq!(CameraFile::read(&path).unwrap(), original);

    let headband = std::fs::read_to_string(examples().join("headband.json")).unwrap();
    let parse = |t: &str| Headband::parse(Path::new("h.json"), t);
    let original = parse(&headband).unwrap();
    assert!(parse(&headband.replace("\"central_tag_id\": 0", "\"central_tag_id\": 40")).is_err());
    assert!(
        parse(&headband.replace("\"id\": 1,", "\"id\": 2,"))
            .unwrap_err()
            .to_string()
            .contains("duplicate tag id 2")
    );
    assert!(parse(&headband.replace("\"id\": 1,", "\"id\": 600,")).is_err());
    assert!(parse(&headband.replace("tag36h11", "tag25h9")).is_err());
    let moved_centre = headband.replacen("[0.0, 0.0, 0.0]", "[0.01, 0.0, 0.0]", 1);
    assert!(
        parse(&moved_centre)
            .unwrap_err()
            .to_string()
            .contains("identity")
    );
    let path = dir.path().join("headband.json");
    original.write(&path).unwrap();
    let back = Headband::read(&path).unwrap();
    for (id, t) in &original.tags {
        let u = back.tags[id];
        assert!((t.translation() - u.translation()).norm() < 1e-15);
        assert!(t.angle_to(&u) < 1e-12);
    }
}

#[test]
fn check_file_recognises_every_kind() {
    for (name, prefix) in [
        ("markers.json", "markers"),
        ("driver_camera.json", "camera"),
        ("headband.json", "headband"),
        ("headpose.csv", "frames"),
    ] {
        let checked = check_file(&examples().join(name), None).unwrap();
        assert!(
            checked.summary().starts_with(prefix),
            "{name}: {}",
            checked.summary()
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.json");
    std::fs::write(&path, "{\"schema\": \"gazemap.nothing/1\"}").unwrap();
    assert!(matches!(
        check_file(&path, None),
        Err(FormatError::UnknownKind { .. })
    ));
    let path = dir.path().join("x.txt");
    std::fs::write(&path, "").unwrap();
    assert!(matches!(
        check_file(&path, None),
        Err(FormatError::UnknownKind { .. })
    ));
}

/// The frames CSV as the `csv` crate writes it with `f64`'s `Display` for every number: the
/// writer's former implementation, kept here as the reference of its fast one.
fn reference_frames_csv(records: &[FrameRecord]) -> Vec<u8> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(gazemap_formats::FRAME_COLUMNS).unwrap();
    for r in records {
        let pose: Vec<String> = match &r.pose {
            Some(p) => {
                let [pitch, yaw, roll] = p.angles.to_degrees();
                [
                    p.position_m.x,
                    p.position_m.y,
                    p.position_m.z,
                    pitch,
                    yaw,
                    roll,
                ]
                .iter()
                .map(|v| v.to_string())
                .collect()
            }
            None => vec![String::new(); 6],
        };
        let mut fields = vec![
            r.driver.clone(),
            r.phase.as_str().to_owned(),
            r.frame.to_string(),
            r.time_s.to_string(),
            r.target.map(|t| t.to_string()).unwrap_or_default(),
        ];
        fields.extend(pose);
        fields.push(r.tags_used.to_string());
        fields.push(
            r.residual
                .map(|v| v.to_degrees().to_string())
                .unwrap_or_default(),
        );
        fields.push(if r.is_missing() { "1" } else { "0" }.to_owned());
        w.write_record(&fields).unwrap();
    }
    w.into_inner().unwrap()
}

fn any_float() -> impl Strategy<Value = f64> {
    prop_oneof![
        prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
        -1e3f64..1e3,
        (-20i32..20).prop_map(|e| 10f64.powi(e)),
        (-1_000_000i64..1_000_000).prop_map(|i| i as f64 / 8.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn the_fast_writer_writes_what_the_csv_crate_wrote(
        records in prop::collection::vec(arb_record(), 0..8),
        drivers in prop::collection::vec("[a-z,\" \\n]{0,5}", 8),
        floats in prop::collection::vec(any_float(), 64),
    ) {
        // Arbitrary drivers (commas, quotes, line breaks) and floats over the whole range.
        let mut records = records;
        let mut f = floats.iter().cycle().copied();
        for (r, d) in records.iter_mut().zip(&drivers) {
            r.driver = d.clone();
            r.calibration = false;
            r.time_s = f.next().unwrap();
            r.residual = r.residual.map(|_| f.next().unwrap());
            if let Some(p) = &mut r.pose {
                p.position_m = Vector3::new(f.next().unwrap(), f.next().unwrap(), f.next().unwrap());
            }
        }
        let mut w = FramesWriter::new(Vec::new()).unwrap();
        for r in &records {
            w.write(r).unwrap();
        }
        let fast = w.finish().unwrap();
        let reference = reference_frames_csv(&records);
        // Field by field: the same text, except where the exact binary value lies halfway
        // between two shortest decimals (only for large numbers with few fraction bits, e.g.
        // 824037341204652.25): `ryu` rounds the tie to even, `Display` up; both read back to
        // the same number with the same number of digits.
        let read = |bytes: &[u8]| -> Vec<csv::StringRecord> {
            csv::Reader::from_reader(bytes).records().map(|r| r.unwrap()).collect()
        };
        let (a, b) = (read(&fast), read(&reference));
        prop_assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            prop_assert_eq!(x.len(), y.len());
            for (u, v) in x.iter().zip(y) {
                if u != v {
                    let (p, q): (f64, f64) = (u.parse().unwrap(), v.parse().unwrap());
                    prop_assert_eq!(p.to_bits(), q.to_bits(), "{} vs {}", u, v);
                    prop_assert_eq!(u.len(), v.len(), "{} vs {}", u, v);
                }
            }
        }
        let header = FRAME_COLUMNS.join(",") + "\n";
        prop_assert!(fast.starts_with(header.as_bytes()) && reference.starts_with(header.as_bytes()));
    }
}

/// `write_frames` formats in parallel windows and chunks: over chunk and window boundaries
/// (and a last partial window) it writes the bytes `FramesWriter::write` writes row by row.
#[test]
fn write_frames_in_parallel_writes_what_the_row_writer_writes() {
    let records: Vec<FrameRecord> = (0..70_001u64)
        .map(|k| FrameRecord {
            driver: if k % 7 == 0 {
                "d,\"1\"".into()
            } else {
                "d02".into()
            },
            phase: if k % 2 == 0 {
                Phase::Parked
            } else {
                Phase::Driving
            },
            frame: k,
            time_s: k as f64 / 30.0,
            target: (k % 5 != 0).then_some(1 + (k % 21) as u32),
            pose: (k % 11 != 0).then(|| {
                let t = k as f64 * 1e-3;
                HeadPose::new(
                    Vector3::new(t.sin() * 0.1, -0.02, 0.7 + t.cos() * 0.01),
                    EulerAngles::from_degrees(10.0 * t.sin(), -30.0 * t.cos(), 2.0 * t),
                )
            }),
            tags_used: (k % 4) as u32,
            residual: (k % 3 == 0).then_some(k as f64 * 1e-7),
            calibration: false,
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.csv");
    write_frames(&path, &records).unwrap();
    let mut w = FramesWriter::new(Vec::new()).unwrap();
    for r in &records {
        w.write(r).unwrap();
    }
    let rows = w.finish().unwrap();
    assert!(std::fs::read(&path).unwrap() == rows, "the same bytes");
}
