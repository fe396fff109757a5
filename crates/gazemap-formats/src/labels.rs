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
    let mut seen = HashMap::new();
    let (labels, skipped) =
        read_csv_records(path, reader, &LABEL_COLUMNS, &[], |record, index, line| {
            let field = |k: usize| record.get(index[k].unwrap_or(usize::MAX)).unwrap_or("");
            let bad = |k: usize, reason: &str| FormatError::BadField {
                path: path.to_path_buf(),
                line,
                column: LABEL_COLUMNS[k].to_owned(),
                value: field(k).to_owned(),
                reason: reason.to_owned(),
            };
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
        })?;
    Ok(LabelsFile { labels, skipped })
}

/// Reads the records of a CSV whose header has the `required` columns (and may have the
/// `optional` ones, any order, nothing else): each record goes to `parse` with the columns'
/// positions (required, then optional; `None` for an absent optional column) and its line.
/// A record that does not parse is skipped and its error kept; a read failure ends the read.
pub(crate) fn read_csv_records<T>(
    path: &Path,
    reader: impl std::io::Read,
    required: &[&str],
    optional: &[&str],
    mut parse: impl FnMut(&csv::StringRecord, &[Option<usize>], u64) -> Result<T, FormatError>,
) -> Result<(Vec<T>, Vec<FormatError>), FormatError> {
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(reader);
    let header = csv.headers().map_err(|e| csv_error(path, &e))?.clone();
    let index = crate::import::column_index(path, &header, required, optional, false)?;
    let (mut records, mut skipped) = (Vec::new(), Vec::new());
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
                skipped.push(err);
                continue;
            }
        }
        let line = record.position().map_or(0, |p| p.line());
        match parse(&record, &index, line) {
            Ok(r) => records.push(r),
            Err(e) => skipped.push(e),
        }
    }
    Ok((records, skipped))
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

/// The record of `label` with what was measured in its video frame.
fn labelled_record(l: &Label, m: MeasuredPose) -> FrameRecord {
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
            labelled_record(l, m)
        })
        .collect();
    (records, unmeasured)
}

/// The join of [`labelled_frames`] done as the measurements arrive, in increasing video-frame
/// order (the order of a head-pose pipeline's output): when the labels' video frames do not
/// decrease (what `gazemap simulate --video` writes), each label's record is handed out as soon
/// as its video frame has been measured or passed, so nothing but the labels is held; otherwise
/// the measured poses (not the records) are kept and joined by [`LabelJoin::finish`]. Either
/// way the records come out in the labels' order and equal [`labelled_frames`]'s.
pub struct LabelJoin<'a> {
    labels: &'a [Label],
    /// The labels' video frames do not decrease: join while streaming.
    streaming: bool,
    /// Streaming: the first label not handed out yet.
    next: usize,
    /// Streaming: the last video frame pushed.
    last: Option<u64>,
    /// Not streaming: the video frames the labels name, and what was measured in them.
    named: std::collections::HashSet<u64>,
    kept: std::collections::HashMap<u64, MeasuredPose>,
    unmeasured: usize,
    unlabelled: usize,
}

/// What a finished [`LabelJoin`] did not join.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JoinCounts {
    /// Labels whose video frame was never measured (written as missing).
    pub unmeasured: usize,
    /// Measured video frames no label names (not written).
    pub unlabelled: usize,
}

impl<'a> LabelJoin<'a> {
    /// A join onto `labels`.
    pub fn new(labels: &'a [Label]) -> Self {
        let streaming = labels
            .windows(2)
            .all(|w| w[0].video_frame <= w[1].video_frame);
        let named = if streaming {
            Default::default()
        } else {
            labels.iter().map(|l| l.video_frame).collect()
        };
        Self {
            labels,
            streaming,
            named,
            next: 0,
            last: None,
            kept: std::collections::HashMap::new(),
            unmeasured: 0,
            unlabelled: 0,
        }
    }

    /// What was measured in `video_frame`; `emit` receives the records this completes. Frames
    /// must come in increasing order; a frame not after the previous one (or a second
    /// measurement of one) is counted as unlabelled and not used.
    pub fn push(&mut self, video_frame: u64, m: MeasuredPose, mut emit: impl FnMut(FrameRecord)) {
        if self.last.is_some_and(|last| video_frame <= last) {
            self.unlabelled += 1;
            return;
        }
        self.last = Some(video_frame);
        if !self.streaming {
            if self.named.contains(&video_frame) {
                self.kept.insert(video_frame, m);
            } else {
                self.unlabelled += 1;
            }
            return;
        }
        while let Some(l) = self.labels.get(self.next)
            && l.video_frame < video_frame
        {
            self.unmeasured += 1;
            emit(labelled_record(l, MeasuredPose::default()));
            self.next += 1;
        }
        let mut named = false;
        while let Some(l) = self.labels.get(self.next)
            && l.video_frame == video_frame
        {
            named = true;
            emit(labelled_record(l, m));
            self.next += 1;
        }
        if !named {
            self.unlabelled += 1;
        }
    }

    /// Hands out the remaining records (every record when not streaming) and the counts.
    pub fn finish(mut self, mut emit: impl FnMut(FrameRecord)) -> JoinCounts {
        let rest = &self.labels[self.next..];
        for l in rest {
            let m = if self.streaming {
                None
            } else {
                self.kept.get(&l.video_frame).copied()
            };
            if m.is_none() {
                self.unmeasured += 1;
            }
            emit(labelled_record(l, m.unwrap_or_default()));
        }
        self.next = self.labels.len();
        JoinCounts {
            unmeasured: self.unmeasured,
            unlabelled: self.unlabelled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The streaming join gives [`labelled_frames`]'s records and counts, labels sorted
    /// (streamed) or not (kept), with gaps, repeated labels and frames no label names.
    #[test]
    fn the_streaming_join_equals_the_whole_join() {
        let label = |video_frame: u64, frame: u64| Label {
            video_frame,
            driver: "d01".into(),
            phase: Phase::Driving,
            frame,
            time_s: frame as f64 / 30.0,
            target: Some((frame % 21 + 1) as u32),
        };
        let measured = |v: u64| MeasuredPose {
            pose: (v % 4 != 1)
                .then(|| HeadPose::from_array([v as f64, 2.0, 600.0, 0.01 * v as f64, 0.2, -0.1])),
            tags_used: (v % 5) as u32,
            residual: Some(0.1 * v as f64),
        };
        // Video frames 0..12 measured except 5; labels name 0..15 (13–15 beyond the video).
        let video: Vec<u64> = (0..12).filter(|&v| v != 5).collect();
        let sorted: Vec<Label> = [0, 1, 1, 2, 4, 5, 7, 8, 8, 11, 13, 15]
            .iter()
            .enumerate()
            .map(|(k, &v)| label(v, k as u64))
            .collect();
        let mut shuffled = sorted.clone();
        shuffled.swap(1, 6);
        shuffled.swap(3, 10);
        for labels in [&sorted, &shuffled] {
            let (expected, unmeasured) =
                labelled_frames(labels, |v| video.contains(&v).then(|| measured(v)));
            let mut join = LabelJoin::new(labels);
            let mut got = Vec::new();
            for &v in &video {
                join.push(v, measured(v), |r| got.push(r));
            }
            // A frame out of order is refused, not joined.
            join.push(3, measured(3), |r| got.push(r));
            let counts = join.finish(|r| got.push(r));
            assert_eq!(got, expected);
            // Unlabelled: video frames 3, 6, 9 and 10, and the repeated 3.
            assert_eq!(
                counts,
                JoinCounts {
                    unmeasured,
                    unlabelled: 5
                }
            );
            assert_eq!(unmeasured, 3, "frames 5, 13 and 15");
        }
    }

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
