//! A generic 6-DoF head-pose CSV whose convention is declared by the user ([`Convention`]:
//! Euler order, angle and length units, camera and head axes): columns `frame`, `tx`, `ty`,
//! `tz` (the head's position in the tool's camera frame), `rx`, `ry`, `rz` (the angles about the
//! x, y and z axes, composed in the declared order), optionally `time_s`, `confidence` and
//! `missing` (0/1); other columns are ignored. [`write_generic`] writes frames back in any
//! convention, so a file can be converted both ways. Schema: `docs/formats.md`, *Generic 6-DoF
//! CSV*.

use std::io::Read;
use std::path::Path;

use crate::import::convention::Convention;
use crate::import::{CsvRows, Fields, MissingReason, TrackerFrame, TrackerRow, column_index};
use crate::{FormatError, FrameRecord, atomic};

const NAMES: [&str; 10] = [
    "frame",
    "tx",
    "ty",
    "tz",
    "rx",
    "ry",
    "rz",
    "time_s",
    "confidence",
    "missing",
];
const TIME: usize = 7;
const CONFIDENCE: usize = 8;
const MISSING: usize = 9;

/// Settings of the generic reader.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenericOptions {
    /// The convention of the numbers.
    pub convention: Convention,
    /// With a `confidence` column: frames below this are missing.
    pub min_confidence: Option<f64>,
}

/// A streaming reader of a generic 6-DoF CSV.
pub struct GenericReader<R: Read> {
    rows: CsvRows<R>,
    index: Vec<Option<usize>>,
    options: GenericOptions,
}

impl<R: Read> GenericReader<R> {
    /// Reads the header and checks the convention.
    pub fn new(path: &Path, reader: R, options: GenericOptions) -> Result<Self, FormatError> {
        options
            .convention
            .check()
            .map_err(|reason| FormatError::UnknownKind {
                path: path.to_path_buf(),
                reason,
            })?;
        let (rows, header) = CsvRows::new(path, reader)?;
        let index = column_index(path, &header, &NAMES[..7], &NAMES[7..], true)?;
        Ok(Self {
            rows,
            index,
            options,
        })
    }
}

/// One record of a generic CSV.
fn parse(
    path: &Path,
    index: &[Option<usize>],
    options: &GenericOptions,
    record: &csv::StringRecord,
) -> TrackerRow {
    let f = Fields::new(path, record, index, &NAMES);
    let frame = match f.index_value(0) {
        Ok(v) => v,
        Err(error) => return TrackerRow::Rejected { frame: None, error },
    };
    let rejected = |error| TrackerRow::Rejected {
        frame: Some(frame),
        error,
    };
    let time_s = if f.has(TIME) {
        match f.finite(TIME) {
            Ok(t) => Some(t),
            Err(e) => return rejected(e),
        }
    } else {
        None
    };
    let missing = if f.has(MISSING) {
        match f.text(MISSING) {
            "0" | "false" | "" => false,
            "1" | "true" => true,
            _ => return rejected(f.bad(MISSING, "must be 0 or 1 (or false/true)")),
        }
    } else {
        false
    };
    let confidence = if f.has(CONFIDENCE) && !f.text(CONFIDENCE).is_empty() {
        match f.finite(CONFIDENCE) {
            Ok(c) => Some(c),
            Err(e) => return rejected(e),
        }
    } else {
        None
    };
    let pose = if missing {
        Err(MissingReason::Failed)
    } else if let (Some(c), Some(min)) = (confidence, options.min_confidence)
        && c < min
    {
        Err(MissingReason::LowConfidence(c))
    } else {
        let mut v = [0.0; 6];
        for (k, slot) in v.iter_mut().enumerate() {
            match f.finite(k + 1) {
                Ok(x) => *slot = x,
                Err(e) => return rejected(e),
            }
        }
        Ok(options
            .convention
            .camera_from_head([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
    };
    TrackerRow::Frame(TrackerFrame {
        frame,
        time_s,
        pose,
    })
}

impl<R: Read> Iterator for GenericReader<R> {
    type Item = Result<TrackerRow, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        let (index, options) = (&self.index, &self.options);
        self.rows
            .next_parsed(|path, record| parse(path, index, options, record))
    }
}

/// Writes head-pose frames as a generic 6-DoF CSV in `convention` (`frame`, `time_s`, `tx`…`rz`,
/// `missing`; the pose fields of a missing frame are empty), atomically.
pub fn write_generic<'a>(
    path: &Path,
    records: impl IntoIterator<Item = &'a FrameRecord>,
    convention: &Convention,
) -> Result<(), FormatError> {
    convention
        .check()
        .map_err(|reason| FormatError::UnknownKind {
            path: path.to_path_buf(),
            reason,
        })?;
    atomic::write_atomic(path, |out| {
        let err = atomic::write_error(path);
        let mut csv = csv::Writer::from_writer(out);
        let io = |e: csv::Error| err(std::io::Error::other(e));
        csv.write_record([
            "frame", "time_s", "tx", "ty", "tz", "rx", "ry", "rz", "missing",
        ])
        .map_err(io)?;
        for r in records {
            let mut fields = vec![r.frame.to_string(), r.time_s.to_string()];
            match &r.pose {
                Some(p) => {
                    let (t, a) = convention.to_theirs(&p.camera_from_head());
                    fields.extend(t.iter().chain(&a).map(|v| v.to_string()));
                    fields.push("0".into());
                }
                None => {
                    fields.extend(std::iter::repeat_n(String::new(), 6));
                    fields.push("1".into());
                }
            }
            csv.write_record(&fields).map_err(io)?;
        }
        csv.into_inner()
            .map_err(|e| err(std::io::Error::other(e.to_string())))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::convention::{AngleUnit, Axes, EulerOrder, LengthUnit};
    use crate::import::{ImportOptions, to_frame_records};
    use crate::{Phase, read_frames, write_frames};

    fn import(text: &str, convention: Convention) -> crate::import::ImportOutcome {
        let reader = GenericReader::new(
            Path::new("g.csv"),
            text.as_bytes(),
            GenericOptions {
                convention,
                min_confidence: Some(0.5),
            },
        )
        .unwrap();
        to_frame_records(
            reader,
            &ImportOptions {
                driver: "d07".into(),
                phase: Phase::Driving,
                fps: 10.0,
                labels: None,
            },
        )
        .unwrap()
    }

    /// Records are parsed in parallel batches ([`crate::import::CsvRows`]): across batch
    /// boundaries the rows keep their order, a malformed field and a record the CSV reader
    /// rejects are reported at their lines, and the frames after them are kept; an
    /// out-of-order frame and a repeated one (the indices stop increasing) are sorted and
    /// counted as before.
    #[test]
    fn batches_keep_the_order_and_the_lines_of_rejected_records() {
        let mut text = String::from("frame,tx,ty,tz,rx,ry,rz\n");
        for k in 0..20_000u64 {
            match k {
                8_191 => text.push_str("8191,0,0,0.7,x,0,0\n"),
                8_192 => text.push_str("8192,0,0\n"),
                16_000 => text.push_str("15999,0,0,0.7,1,2,3\n"),
                _ => text.push_str(&format!("{k},0,0,0.7,{},0,0\n", k % 90)),
            }
        }
        text.push_str("16000,0,0,0.7,1,2,3\n");
        let out = import(&text, Convention::GAZEMAP);
        let s = &out.summary;
        assert_eq!((s.read, s.rejected, s.duplicates), (20_001, 2, 1));
        // Line 8193 holds frame 8191 (header on line 1): a bad field, its frame kept missing;
        // line 8194 is short, so its frame is unknown.
        assert!(
            out.errors[0].to_string().contains("g.csv:8193:"),
            "{}",
            out.errors[0]
        );
        assert!(
            out.errors[1].to_string().contains("8194"),
            "{}",
            out.errors[1]
        );
        assert_eq!(out.records.len(), 19_999);
        assert!(out.records.windows(2).all(|w| w[0].frame < w[1].frame));
        assert!(out.records[8_191].pose.is_none() && out.records[8_191].frame == 8_191);
        // Frame 8192 is gone (its record unreadable): from there, frame f is record f − 1.
        assert_eq!(out.records[8_192].frame, 8_193);
        let (first, last) = (&out.records[15_998], &out.records[15_999]);
        assert_eq!((first.frame, last.frame), (15_999, 16_000));
        let pitch = first.pose.unwrap().angles.to_degrees()[0];
        assert!(
            (pitch - 69.0).abs() < 1e-9,
            "the first frame 15999 kept: {pitch}"
        );
        let roll = last.pose.unwrap().angles.to_degrees()[2];
        assert!(
            (roll - 3.0).abs() < 1e-9,
            "frame 16000, from the end: {roll}"
        );
    }

    /// gazemap's own convention through the generic reader is the identity.
    #[test]
    fn gazemap_convention_is_the_identity() {
        let out = import(
            "frame,tx,ty,tz,rx,ry,rz\n0,0.01,0.02,0.7,10,-20,5\n",
            Convention::GAZEMAP,
        );
        let p = out.records[0].pose.unwrap();
        let [pitch, yaw, roll] = p.angles.to_degrees();
        assert!(
            (pitch - 10.0).abs() < 1e-9 && (yaw + 20.0).abs() < 1e-9 && (roll - 5.0).abs() < 1e-9
        );
        assert!((p.position_m.z - 0.7).abs() < 1e-15);
        assert_eq!(out.records[0].time_s, 0.0);
    }

    /// A tool with OpenGL's camera axes (x right, y up, z towards the viewer) and MediaPipe-like
    /// head axes (x to the person's left, y up, z out of the nose), so that a frontal face is
    /// R = I. A turn to the person's right swings the nose (+z, towards the viewer) to image
    /// left: a rotation of −30° about the camera's up (+y). Degrees, millimetres, extrinsic xyz.
    #[test]
    fn an_opengl_tool_in_degrees_and_millimetres() {
        let convention = Convention {
            euler: "xyz".parse().unwrap(),
            angle_unit: AngleUnit::Degrees,
            length_unit: LengthUnit::Millimetres,
            camera_axes: Axes::OPENGL_CAMERA,
            head_axes: Axes::MEDIAPIPE_HEAD,
        };
        let out = import(
            "frame,time_s,tx,ty,tz,rx,ry,rz,confidence\n\
             3,0.3,50,30,-600,0,-30,0,0.9\n\
             4,0.4,50,30,-600,0,0,0,0.1\n\
             5,0.5,50,30,-600,20,0,0,0.9\n",
            convention,
        );
        assert_eq!(out.records.len(), 3);
        let p = out.records[0].pose.unwrap();
        let [pitch, yaw, roll] = p.angles.to_degrees();
        assert!((yaw - 30.0).abs() < 1e-9 && pitch.abs() < 1e-9 && roll.abs() < 1e-9);
        assert!((p.position_m - nalgebra::Vector3::new(0.05, -0.03, 0.6)).norm() < 1e-12);
        assert!(out.records[1].pose.is_none());
        assert_eq!(out.summary.low_confidence, 1);
        // Rotating the face about the camera's x (right) by +20°: the nose (+z, towards the
        // viewer) turns towards −y, i.e. down in OpenGL's y-up frame: looking down.
        let [pitch, ..] = out.records[2].pose.unwrap().angles.to_degrees();
        assert!((pitch - 20.0).abs() < 1e-9);
        assert_eq!(out.records[2].time_s, 0.5);
    }

    #[test]
    fn rejected_rows_keep_their_frame_as_missing() {
        let out = import(
            "frame,tx,ty,tz,rx,ry,rz,missing\n0,0,0,0.7,0,0,0,0\n1,0,0,x,0,0,0,0\n2,,,,,,,1\nbad,0,0,0,0,0,0,0\n1,0,0,0.7,0,0,0,0\n",
            Convention::GAZEMAP,
        );
        assert_eq!(out.summary.read, 5);
        assert_eq!(out.summary.rejected, 2);
        assert_eq!(out.summary.duplicates, 1);
        assert_eq!(out.summary.written, 3);
        assert_eq!(out.summary.failed, 1);
        assert_eq!(out.summary.missing(), 2);
        assert_eq!(
            out.records.iter().map(|r| r.frame).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert!(
            out.errors[0]
                .to_string()
                .starts_with("g.csv:3: column \"tz\"")
        );
        assert_eq!(out.records[1].time_s, 0.1);
    }

    /// generic CSV → frames CSV → generic CSV gives the same numbers back, for a non-trivial
    /// convention.
    #[test]
    fn generic_to_frames_to_generic_round_trips() {
        let convention = Convention {
            euler: EulerOrder::OPENFACE,
            angle_unit: AngleUnit::Radians,
            length_unit: LengthUnit::Centimetres,
            camera_axes: "x-left,y-up,z-forward".parse().unwrap(),
            head_axes: "x-down,y-right,z-backward".parse().unwrap(),
        };
        convention.check().unwrap();
        let mut text = String::from("frame,time_s,tx,ty,tz,rx,ry,rz,missing\n");
        let mut expected = Vec::new();
        for k in 0..50u32 {
            let f = f64::from(k);
            let row = [
                (f * 0.37).sin() * 10.0,
                (f * 0.11).cos() * 5.0,
                60.0 + f,
                (f * 0.2).sin() * 0.5,
                (f * 0.3).cos() * 1.2,
                (f * 0.05).sin() * 0.3,
            ];
            let missing = k % 7 == 3;
            if missing {
                text.push_str(&format!("{k},{},,,,,,,1\n", f / 30.0));
            } else {
                text.push_str(&format!(
                    "{k},{},{},{},{},{},{},{},0\n",
                    f / 30.0,
                    row[0],
                    row[1],
                    row[2],
                    row[3],
                    row[4],
                    row[5]
                ));
            }
            expected.push((missing, row));
        }
        let out = import(&text, convention);
        assert_eq!(out.summary.written, 50);
        let dir = tempfile::tempdir().unwrap();
        let frames = dir.path().join("frames.csv");
        write_frames(&frames, &out.records).unwrap();
        let back = read_frames(&frames, None).unwrap();
        assert!(back.skipped.is_empty());
        let generic = dir.path().join("again.csv");
        write_generic(&generic, &back.records, &convention).unwrap();
        let again = import(&std::fs::read_to_string(&generic).unwrap(), convention);
        for (k, (missing, row)) in expected.iter().enumerate() {
            let r = &again.records[k];
            assert_eq!(r.frame, k as u64);
            assert_eq!(r.pose.is_none(), *missing);
            if !missing {
                let (t, a) = convention.to_theirs(&r.pose.unwrap().camera_from_head());
                for i in 0..3 {
                    assert!((t[i] - row[i]).abs() < 1e-9, "frame {k}: {t:?} vs {row:?}");
                    assert!(
                        (a[i] - row[3 + i]).abs() < 1e-9,
                        "frame {k}: {a:?} vs {row:?}"
                    );
                }
            }
        }
    }
}
