//! OpenFace 2.x's CSV (`FeatureExtraction`, `FaceLandmarkVidMulti`, `FaceLandmarkImg`): the
//! columns `frame`, `face_id` (absent in older versions), `timestamp`, `confidence`, `success`,
//! `pose_Tx`, `pose_Ty`, `pose_Tz`, `pose_Rx`, `pose_Ry`, `pose_Rz`; every other column (gaze,
//! landmarks, action units) is ignored. OpenFace writes its header with a space after each comma,
//! which is accepted.
//!
//! Convention (OpenFace wiki, *Output Format*; `Euler2RotationMatrix` in
//! `lib/local/Utilities/include/RotationHelpers.h`): `pose_T` is the head's position in the
//! camera frame in millimetres (x right, y down, z away from the camera: OpenCV's axes);
//! `pose_R` are radians about the camera's x, y, z axes composed as `R = Rx · Ry · Rz`; the head
//! model's axes at `R = I` are the camera's, i.e. x towards the person's left, y down, z into the
//! head. `frame` is 1-based: frame 1 is video frame 0. Derivation: `docs/conventions.md`.

use std::io::Read;
use std::path::Path;

use crate::FormatError;
use crate::import::convention::{AngleUnit, Axes, Convention, EulerOrder, LengthUnit};
use crate::import::{CsvRows, Fields, MissingReason, TrackerFrame, TrackerRow, column_index};

/// OpenFace's convention: `XYZ` (`R = Rx·Ry·Rz`), radians, millimetres, OpenCV camera, head
/// axes x-left, y-down, z-backward (the same as gazemap's head frame).
pub const OPENFACE_CONVENTION: Convention = Convention {
    euler: EulerOrder::OPENFACE,
    angle_unit: AngleUnit::Radians,
    length_unit: LengthUnit::Millimetres,
    camera_axes: Axes::OPENCV_CAMERA,
    head_axes: Axes::GAZEMAP_HEAD,
};

const REQUIRED: [&str; 10] = [
    "frame",
    "timestamp",
    "confidence",
    "success",
    "pose_Tx",
    "pose_Ty",
    "pose_Tz",
    "pose_Rx",
    "pose_Ry",
    "pose_Rz",
];
const OPTIONAL: [&str; 1] = ["face_id"];
const NAMES: [&str; 11] = [
    "frame",
    "timestamp",
    "confidence",
    "success",
    "pose_Tx",
    "pose_Ty",
    "pose_Tz",
    "pose_Rx",
    "pose_Ry",
    "pose_Rz",
    "face_id",
];
const FRAME: usize = 0;
const TIMESTAMP: usize = 1;
const CONFIDENCE: usize = 2;
const SUCCESS: usize = 3;
const POSE: [usize; 6] = [4, 5, 6, 7, 8, 9];
const FACE_ID: usize = 10;

/// Settings of the OpenFace reader.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenFaceOptions {
    /// Frames whose `confidence` is below this are missing.
    pub min_confidence: f64,
    /// The face imported from a multi-face file (`face_id`); other faces are ignored.
    pub face_id: u64,
}

impl Default for OpenFaceOptions {
    fn default() -> Self {
        Self {
            min_confidence: 0.8,
            face_id: 0,
        }
    }
}

/// A streaming reader of an OpenFace CSV.
pub struct OpenFaceReader<R: Read> {
    rows: CsvRows<R>,
    index: Vec<Option<usize>>,
    options: OpenFaceOptions,
}

impl<R: Read> OpenFaceReader<R> {
    /// Reads the header; `path` names the input in messages.
    pub fn new(path: &Path, reader: R, options: OpenFaceOptions) -> Result<Self, FormatError> {
        let (rows, header) = CsvRows::new(path, reader)?;
        let index = column_index(path, &header, &REQUIRED, &OPTIONAL, true)?;
        Ok(Self {
            rows,
            index,
            options,
        })
    }
}

/// One record of an OpenFace CSV.
fn parse(
    path: &Path,
    index: &[Option<usize>],
    options: &OpenFaceOptions,
    record: &csv::StringRecord,
) -> TrackerRow {
    let f = Fields::new(path, record, index, &NAMES);
    if f.has(FACE_ID) {
        match f.index_value(FACE_ID) {
            Ok(id) if id != options.face_id => return TrackerRow::OtherFace,
            Ok(_) => {}
            Err(error) => return TrackerRow::Rejected { frame: None, error },
        }
    }
    let frame = match f.index_value(FRAME) {
        Ok(0) => {
            return TrackerRow::Rejected {
                frame: None,
                error: f.bad(FRAME, "OpenFace numbers frames from 1"),
            };
        }
        Ok(n) => n - 1,
        Err(error) => return TrackerRow::Rejected { frame: None, error },
    };
    let rejected = |error| TrackerRow::Rejected {
        frame: Some(frame),
        error,
    };
    let time_s = match f.finite(TIMESTAMP) {
        Ok(t) => t,
        Err(e) => return rejected(e),
    };
    let success = match f.text(SUCCESS) {
        "1" => true,
        "0" => false,
        _ => return rejected(f.bad(SUCCESS, "must be 0 or 1")),
    };
    let confidence = match f.finite(CONFIDENCE) {
        Ok(c) => c,
        Err(e) => return rejected(e),
    };
    let pose = if !success {
        Err(MissingReason::Failed)
    } else if confidence < options.min_confidence {
        Err(MissingReason::LowConfidence(confidence))
    } else {
        let mut v = [0.0; 6];
        for (slot, &k) in v.iter_mut().zip(&POSE) {
            match f.finite(k) {
                Ok(x) => *slot = x,
                Err(e) => return rejected(e),
            }
        }
        Ok(OPENFACE_CONVENTION.camera_from_head([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
    };
    TrackerRow::Frame(TrackerFrame {
        frame,
        time_s: Some(time_s),
        pose,
    })
}

impl<R: Read> Iterator for OpenFaceReader<R> {
    type Item = Result<TrackerRow, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        let (index, options) = (&self.index, &self.options);
        self.rows
            .next_parsed(|path, record| parse(path, index, options, record))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_geometry::HeadPose;

    /// The header OpenFace 2.2 FeatureExtraction writes (with `-pose` only its pose columns
    /// follow the first five), a space after each comma.
    const HEADER: &str = "frame, face_id, timestamp, confidence, success, pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz";

    fn read(rows: &str) -> Vec<TrackerRow> {
        let text = format!("{HEADER}\n{rows}");
        OpenFaceReader::new(
            Path::new("of.csv"),
            text.as_bytes(),
            OpenFaceOptions::default(),
        )
        .unwrap()
        .map(|r| r.unwrap())
        .collect()
    }

    fn pose(row: &TrackerRow) -> HeadPose {
        match row {
            TrackerRow::Frame(TrackerFrame { pose: Ok(t), .. }) => {
                HeadPose::from_camera_from_head(t)
            }
            other => panic!("not a pose: {other:?}"),
        }
    }

    fn deg(p: &HeadPose) -> [f64; 3] {
        p.angles.to_degrees()
    }

    /// Hand-derived cases. A frontal face: R = I. Turned 30° to the person's right: the nose
    /// (−z of the head) must point to the person's right, which faces the camera on the image's
    /// left (−x); R = Ry(b) maps −z to (−sin b, 0, −cos b), so b = +30° (0.5236 rad), and
    /// OpenFace's own users report a positive pose_Ry for a turn to the right (issue #966).
    /// Pitched down 20°: the nose towards +y (image down); Rx(a) maps −z to (0, sin a, −cos a),
    /// so a = +20°. Rolled: Rz(c) turns the head's +y (towards the chin) to (−sin c, cos c, 0):
    /// the chin goes to image left = the person's right, the top of the head to the person's
    /// left — a tilt towards the left shoulder, gazemap's positive roll. A translation: 600 mm
    /// in front of the camera, 50 mm to the image right, 30 mm up.
    #[test]
    fn hand_derived_cases_come_out_with_gazemap_signs() {
        let rows = read(
            "1, 0, 0.000, 0.98, 1, 0.0, 0.0, 600.0, 0.0, 0.0, 0.0\n\
             2, 0, 0.033, 0.98, 1, 0.0, 0.0, 600.0, 0.0, 0.523598776, 0.0\n\
             3, 0, 0.067, 0.98, 1, 0.0, 0.0, 600.0, 0.34906585, 0.0, 0.0\n\
             4, 0, 0.100, 0.98, 1, 0.0, 0.0, 600.0, 0.0, 0.0, 0.26179939\n\
             5, 0, 0.133, 0.98, 1, 50.0, -30.0, 600.0, 0.0, 0.0, 0.0\n",
        );
        let frontal = pose(&rows[0]);
        assert!(deg(&frontal).iter().all(|a| a.abs() < 1e-9));
        assert!((frontal.position_m.z - 0.6).abs() < 1e-12);
        let right = deg(&pose(&rows[1]));
        assert!((right[1] - 30.0).abs() < 1e-6 && right[0].abs() < 1e-9 && right[2].abs() < 1e-9);
        let down = deg(&pose(&rows[2]));
        assert!((down[0] - 20.0).abs() < 1e-6 && down[1].abs() < 1e-9);
        let rolled = deg(&pose(&rows[3]));
        assert!((rolled[2] - 15.0).abs() < 1e-6 && rolled[0].abs() < 1e-9);
        let moved = pose(&rows[4]);
        assert!((moved.position_m - nalgebra::Vector3::new(0.05, -0.03, 0.6)).norm() < 1e-12);
        match &rows[1] {
            TrackerRow::Frame(f) => {
                assert_eq!(f.frame, 1);
                assert_eq!(f.time_s, Some(0.033));
            }
            _ => unreachable!(),
        }
    }

    #[test]
    fn failed_and_unconfident_frames_are_kept_missing_and_bad_rows_rejected() {
        let rows = read(
            "1, 0, 0.000, 0.98, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0\n\
             2, 0, 0.033, 0.30, 1, 0.0, 0.0, 600.0, 0.0, 0.1, 0.0\n\
             3, 0, 0.067, 0.98, 1, 0.0, 0.0, oops, 0.0, 0.0, 0.0\n\
             4, 1, 0.100, 0.98, 1, 0.0, 0.0, 600.0, 0.0, 0.0, 0.0\n\
             x, 0, 0.100, 0.98, 1, 0.0, 0.0, 600.0, 0.0, 0.0, 0.0\n",
        );
        assert!(matches!(
            &rows[0],
            TrackerRow::Frame(TrackerFrame {
                frame: 0,
                pose: Err(MissingReason::Failed),
                ..
            })
        ));
        assert!(matches!(
            &rows[1],
            TrackerRow::Frame(TrackerFrame { pose: Err(MissingReason::LowConfidence(c)), .. }) if (*c - 0.3).abs() < 1e-12
        ));
        match &rows[2] {
            TrackerRow::Rejected { frame, error } => {
                assert_eq!(*frame, Some(2));
                let text = error.to_string();
                assert!(text.starts_with("of.csv:4: column \"pose_Tz\""), "{text}");
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(rows[3], TrackerRow::OtherFace));
        assert!(matches!(rows[4], TrackerRow::Rejected { frame: None, .. }));
    }

    #[test]
    fn a_file_without_pose_columns_is_refused_with_the_column() {
        let err = OpenFaceReader::new(
            Path::new("of.csv"),
            "frame, timestamp, confidence, success, gaze_0_x\n".as_bytes(),
            OpenFaceOptions::default(),
        )
        .err()
        .unwrap();
        assert!(
            err.to_string().contains("missing column \"pose_Tx\""),
            "{err}"
        );
    }
}
