//! The labels CSV of a video: for each frame of the video (`video_frame`, its 0-based index in
//! the stream or in the name order of an image directory), the driver, the phase, the frame
//! index of the recording, its time and the target marker. `gazemap simulate --video` writes
//! it beside the frames; `gazemap headpose --labels` and `gazemap import --labels` join poses to
//! it by `video_frame`, so a head-pose frames CSV can be made complete. Schema:
//! `docs/formats.md`, *Labels CSV*.

use std::collections::HashMap;
use std::path::Path;

use gazemap_geometry::HeadPose;

use crate::frames::{FrameRecord, Phase};
use crate::{FormatError, atomic};

/// The columns of a labels file, in order.
pub const LABEL_COLUMNS: [&str; 6] = [
    "video_frame",
    "driver",
    "phase",
    "frame",
    "time_s",
    "target",
];

/// One frame of a video and what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// 0-based index of the frame in the video.
    pub video_frame: u64,
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index in the driver's recording of that phase.
    pub frame: u64,
    /// Time in the recording, s.
    pub time_s: f64,
    /// The marker fixated, for labelled fixation frames.
    pub target: Option<u32>,
}

/// A labels file: the labels in file order and the malformed records skipped.
#[derive(Debug, Default)]
pub struct LabelsFile {
    /// The labels, in file order.
    pub labels: Vec<Label>,
    /// One error per skipped record.
    pub skipped: Vec<FormatError>,
}

/// Reads a labels CSV. The header must have exactly [`LABEL_COLUMNS`] (any order); a record that
/// does not parse, or repeats a `video_frame`, is skipped and reported.
pub fn read_labels(path: &Path) -> Result<LabelsFile, FormatError> {
    let file = std::fs::File::open(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot open",
        source,
    })?;
    read_labels_from(path, file)
}

/// [`read_labels`] from any reader (`path` names it in messages).
pub fn read_labels_from(
    path: &Path,
    reader: impl std::io::Read,
) -> Result<LabelsFile, FormatError> {
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(reader);
    let header = csv.headers().map_err(|e| csv_error(path, &e))?.clone();
    let index = crate::import::column_index(path, &header, &LABEL_COLUMNS, &[], false)?;
    let mut out = LabelsFile::default();
    let mut seen = HashMap::new();
    let mut record = csv::StringRecord::new();
    loop {
        match csv.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let err = csv_error(path, &e);
                if matches!(err, FormatError::Io { .. }) {
                    return Err(err);
                }
                out.skipped.push(err);
                continue;
            }
        }
        let line = record.position().map_or(0, |p| p.line());
        let field = |k: usize| record.get(index[k].unwrap_or(usize::MAX)).unwrap_or("");
        let bad = |k: usize, reason: &str| FormatError::BadField {
            path: path.to_path_buf(),
            line,
            column: LABEL_COLUMNS[k].to_owned(),
            value: field(k).to_owned(),
            reason: reason.to_owned(),
        };
        let parsed = (|| {
            let video_frame: u64 = field(0)
                .parse()
                .map_err(|_| bad(0, "not a non-negative integer"))?;
            let driver = field(1);
            if driver.is_empty() {
                return Err(bad(1, "the driver id is empty"));
            }
            let phase: Phase = field(2).parse().map_err(|e: String| bad(2, &e))?;
            let frame: u64 = field(3)
                .parse()
                .map_err(|_| bad(3, "not a non-negative integer"))?;
            let time_s: f64 = field(4)
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite())
                .ok_or_else(|| bad(4, "not a finite number"))?;
            let target =
                match field(5) {
                    "" => None,
                    t => Some(t.parse::<u32>().ok().filter(|&id| id > 0).ok_or_else(|| {
                        bad(5, "a marker id is a positive integer (empty for none)")
                    })?),
                };
            if let Some(first) = seen.insert(video_frame, line) {
                return Err(bad(
                    0,
                    &format!("video frame already labelled on line {first}"),
                ));
            }
            Ok(Label {
                video_frame,
                driver: driver.to_owned(),
                phase,
                frame,
                time_s,
                target,
            })
        })();
        match parsed {
            Ok(label) => out.labels.push(label),
            Err(e) => out.skipped.push(e),
        }
    }
    Ok(out)
}

fn csv_error(path: &Path, e: &csv::Error) -> FormatError {
    if let csv::ErrorKind::Io(io) = e.kind() {
        return FormatError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source: std::io::Error::new(io.kind(), io.to_string()),
        };
    }
    FormatError::CsvRecord {
        path: path.to_path_buf(),
        line: e.position().map_or(0, |p| p.line()),
        message: e.to_string(),
    }
}

/// Writes a labels CSV atomically.
pub fn write_labels<'a>(
    path: &Path,
    labels: impl IntoIterator<Item = &'a Label>,
) -> Result<(), FormatError> {
    atomic::write_atomic(path, |out| {
        let err = atomic::write_error(path);
        let mut csv = csv::Writer::from_writer(out);
        csv.write_record(LABEL_COLUMNS)
            .map_err(|e| err(std::io::Error::other(e)))?;
        for l in labels {
            csv.write_record([
                l.video_frame.to_string().as_str(),
                &l.driver,
                l.phase.as_str(),
                &l.frame.to_string(),
                &l.time_s.to_string(),
                &l.target.map(|t| t.to_string()).unwrap_or_default(),
            ])
            .map_err(|e| err(std::io::Error::other(e)))?;
        }
        csv.into_inner()
            .map_err(|e| err(std::io::Error::other(e.to_string())))?;
        Ok(())
    })
}

/// What was measured in one video frame (a head-pose estimate or a tracker's reading).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasuredPose {
    /// The head pose, or `None` when the frame has none.
    pub pose: Option<HeadPose>,
    /// Tags fused (0 for a camera-based tracker).
    pub tags_used: u32,
    /// Residual of the fusion, degrees.
    pub residual: Option<f64>,
}

/// The frames of a labelled video: one record per label, in the labels' order, with the pose
/// measured in its `video_frame` (`measured`), or missing when that frame has none. Returns the
/// records and the number of labels whose video frame was never measured (written as missing).
pub fn labelled_frames(
    labels: &[Label],
    mut measured: impl FnMut(u64) -> Option<MeasuredPose>,
) -> (Vec<FrameRecord>, usize) {
    let mut unmeasured = 0;
    let records = labels
        .iter()
        .map(|l| {
            let m = measured(l.video_frame).unwrap_or_else(|| {
                unmeasured += 1;
                MeasuredPose::default()
            });
            FrameRecord {
                driver: l.driver.clone(),
                phase: l.phase,
                frame: l.frame,
                time_s: l.time_s,
                target: l.target,
                pose: m.pose,
                tags_used: m.tags_used,
                residual: m.residual.filter(|_| m.pose.is_some()),
                calibration: false,
            }
        })
        .collect();
    (records, unmeasured)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_and_bad_rows_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.csv");
        let labels = vec![
            Label {
                video_frame: 0,
                driver: "d01".into(),
                phase: Phase::Parked,
                frame: 0,
                time_s: 0.0,
                target: Some(5),
            },
            Label {
                video_frame: 1,
                driver: "d01".into(),
                phase: Phase::Parked,
                frame: 1,
                time_s: 1.0 / 30.0,
                target: None,
            },
        ];
        write_labels(&path, &labels).unwrap();
        let back = read_labels(&path).unwrap();
        assert_eq!(back.labels, labels);
        assert!(back.skipped.is_empty());

        let text = "video_frame,driver,phase,frame,time_s,target\n0,d01,parked,0,0,\n0,d01,parked,1,0.1,\nx,d01,parked,2,0.2,\n2,d01,parked,2,0.2,3\n";
        let back = read_labels_from(Path::new("l.csv"), text.as_bytes()).unwrap();
        assert_eq!(back.labels.len(), 2);
        let messages: Vec<String> = back.skipped.iter().map(|e| e.to_string()).collect();
        assert!(
            messages[0].contains("l.csv:3") && messages[0].contains("line 2"),
            "{messages:?}"
        );
        assert!(messages[1].contains("l.csv:4"), "{messages:?}");
    }

    #[test]
    fn every_label_gives_one_record_in_order() {
        let labels: Vec<Label> = (0..4)
            .map(|k| Label {
                video_frame: 10 + k,
                driver: "d02".into(),
                phase: Phase::Driving,
                frame: k,
                time_s: k as f64 * 0.1,
                target: (k == 2).then_some(7),
            })
            .collect();
        let pose = HeadPose::from_array([0.0, 0.0, 0.7, 0.1, 0.2, 0.0]);
        let (records, unmeasured) = labelled_frames(&labels, |v| {
            (v != 11).then_some(MeasuredPose {
                pose: (v != 13).then_some(pose),
                tags_used: 5,
                residual: Some(0.3),
            })
        });
        assert_eq!(unmeasured, 1);
        assert_eq!(records.len(), 4);
        assert_eq!(
            records.iter().map(|r| r.frame).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert!(records[0].pose.is_some() && records[1].pose.is_none());
        assert_eq!(records[2].target, Some(7));
        assert!(records[3].pose.is_none() && records[3].residual.is_none());
    }
}
