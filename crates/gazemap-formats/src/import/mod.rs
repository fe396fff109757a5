//! Importers of the head poses other trackers write — OpenFace 2.x's CSV ([`openface`]),
//! MediaPipe face landmarker's facial transformation matrices ([`mediapipe`]) and a generic
//! 6-DoF CSV whose convention is declared ([`generic`]) — each converted to gazemap's
//! `camera_from_head` through a [`Convention`] and turned into head-pose frames
//! ([`to_frame_records`]). The conversions and their sources are in `docs/conventions.md`,
//! *Head pose from other trackers*; the input schemas in `docs/formats.md`.
//!
//! Every reader streams [`TrackerRow`]s: a frame with a pose, a frame the tracker marks failed or
//! not confident enough (kept, as a missing frame: never dropped), or a rejected record (a
//! malformed field) carrying its error and, when it could be read, its frame index, so that
//! frame is kept as missing too.

pub mod convention;
pub mod generic;
pub mod mediapipe;
mod mediapipe_scan;
pub mod openface;

use std::collections::HashMap;
use std::path::Path;

use gazemap_geometry::{DriverCamera, Head, HeadPose, Transform};

use crate::labels::{Label, MeasuredPose, labelled_frames};
use crate::{FormatError, FrameRecord, Phase};

pub use convention::{AngleUnit, Axes, Convention, Direction, EulerOrder, LengthUnit};

/// Why a tracker frame has no pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MissingReason {
    /// The tracker says it failed (OpenFace `success = 0`, no face in MediaPipe's output, a
    /// generic `missing = 1`).
    Failed,
    /// The tracker's confidence is below the threshold.
    LowConfidence(f64),
}

/// One frame read from a tracker's file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerFrame {
    /// 0-based index of the frame in the video.
    pub frame: u64,
    /// Time of the frame, s, when the file has it.
    pub time_s: Option<f64>,
    /// The head pose, or why there is none.
    pub pose: Result<Transform<DriverCamera, Head>, MissingReason>,
}

/// What a reader returns per record.
#[derive(Debug)]
pub enum TrackerRow {
    /// A frame (with or without a pose).
    Frame(TrackerFrame),
    /// A record that could not be used; `frame` is its frame index when that could be read
    /// (the frame is then kept as missing).
    Rejected {
        /// The frame index, if readable.
        frame: Option<u64>,
        /// What is wrong, with file, line, column and value.
        error: FormatError,
    },
    /// A record of another face than the one imported (OpenFace's multi-face output).
    OtherFace,
}

/// How tracker frames become head-pose frames.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Driver id, when there are no labels.
    pub driver: String,
    /// Phase, when there are no labels.
    pub phase: Phase,
    /// Frame rate for `time_s` when the file has no time, Hz.
    pub fps: f64,
    /// Labels of the video: with them every label gives one frame (joined by `video_frame`),
    /// with its driver, phase, frame, time and target.
    pub labels: Option<Vec<Label>>,
}

impl Default for ImportOptions {
    /// Driver `d01`, parked, 30 frames/s (the study's cameras), no labels: `gazemap import`'s
    /// defaults.
    fn default() -> Self {
        Self {
            driver: "d01".to_owned(),
            phase: Phase::Parked,
            fps: 30.0,
            labels: None,
        }
    }
}

/// Counts of an import.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImportSummary {
    /// Records read (every data row of the input, rejected ones included).
    pub read: usize,
    /// Frames written.
    pub written: usize,
    /// Frames written with a pose.
    pub with_pose: usize,
    /// Frames written as missing because the tracker failed.
    pub failed: usize,
    /// Frames written as missing because of low confidence.
    pub low_confidence: usize,
    /// Records rejected (malformed); those whose frame index was readable are written as
    /// missing frames.
    pub rejected: usize,
    /// Records of other faces, ignored.
    pub other_faces: usize,
    /// Records repeating a frame index already read (the first is kept).
    pub duplicates: usize,
    /// With labels: tracker frames that no label names (not written).
    pub unlabelled: usize,
    /// With labels: labels whose frame the tracker file lacks (written as missing).
    pub labels_without_frame: usize,
}

impl ImportSummary {
    /// Frames written without a pose.
    pub fn missing(&self) -> usize {
        self.written - self.with_pose
    }
}

/// The frames of an import, its counts and the errors of the rejected records.
#[derive(Debug, Default)]
pub struct ImportOutcome {
    /// The head-pose frames, in video order (or in the labels' order).
    pub records: Vec<FrameRecord>,
    /// Counts.
    pub summary: ImportSummary,
    /// The errors of rejected records (and of duplicates), in file order.
    pub errors: Vec<FormatError>,
}

/// A frame's pose, or why it has none.
type PoseOrReason = Result<Transform<DriverCamera, Head>, MissingReason>;

/// One frame kept by an import: its index, its time when the file has one, and its pose or why
/// it has none (`None` for a rejected record whose frame index could be read).
type Entry = (u64, Option<f64>, Option<PoseOrReason>);

/// The frames of an import as its rows arrive: counts, errors, and the frames in file order
/// (the first of a repeated frame index kept).
#[derive(Default)]
struct Collector {
    frames: Vec<Entry>,
    /// Frame index → position in `frames`, built only once the indices stop increasing: a
    /// tracker's file is in frame order, and while it is, a frame cannot repeat, `frames` is
    /// sorted, and a binary search finds a frame.
    position: Option<HashMap<u64, usize>>,
    summary: ImportSummary,
    errors: Vec<FormatError>,
}

impl Collector {
    /// Takes one row.
    fn push(&mut self, row: TrackerRow) {
        self.summary.read += 1;
        let (frame, time, pose) = match row {
            TrackerRow::OtherFace => {
                self.summary.other_faces += 1;
                return;
            }
            TrackerRow::Rejected { frame, error } => {
                self.summary.rejected += 1;
                self.errors.push(error);
                match frame {
                    Some(f) => (f, None, None),
                    None => return,
                }
            }
            TrackerRow::Frame(f) => (f.frame, f.time_s, Some(f.pose)),
        };
        if self.position.is_none() && self.frames.last().is_some_and(|last| last.0 >= frame) {
            self.position = Some(
                self.frames
                    .iter()
                    .enumerate()
                    .map(|(k, f)| (f.0, k))
                    .collect(),
            );
        }
        if let Some(position) = &mut self.position {
            if position.contains_key(&frame) {
                self.summary.duplicates += 1;
                return;
            }
            position.insert(frame, self.frames.len());
        }
        self.frames.push((frame, time, pose));
    }

    /// True while every frame index so far is larger than the one before (the frames are then
    /// in video order, with no repeat).
    fn in_order(&self) -> bool {
        self.position.is_none()
    }

    /// The head-pose frames, in video order (or in the labels' order), and the counts.
    fn finish(mut self, options: &ImportOptions) -> ImportOutcome {
        let mut out = ImportOutcome {
            records: Vec::new(),
            summary: std::mem::take(&mut self.summary),
            errors: std::mem::take(&mut self.errors),
        };
        let (frames, position) = (self.frames, self.position);
        let find = |frame: u64| match &position {
            Some(position) => position.get(&frame).copied(),
            None => frames.binary_search_by_key(&frame, |f| f.0).ok(),
        };
        match &options.labels {
            Some(labels) => {
                let mut used = 0usize;
                let (records, without) = labelled_frames(labels, |video_frame| {
                    find(video_frame).map(|k| {
                        used += 1;
                        count(&mut out.summary, &frames[k].2);
                        MeasuredPose {
                            pose: head_pose(&frames[k].2),
                            tags_used: 0,
                            residual: None,
                        }
                    })
                });
                out.summary.labels_without_frame = without;
                out.summary.unlabelled = frames.len() - used;
                out.records = records;
            }
            None => {
                use rayon::prelude::*;
                let mut frames = frames;
                if position.is_some() {
                    frames.sort_by_key(|f| f.0);
                }
                for (_, _, pose) in &frames {
                    count(&mut out.summary, pose);
                }
                // The rotation to Euler angles (atan2s) and the records, in parallel: this loop
                // was a fifth of the import's sequential time.
                out.records = frames
                    .par_iter()
                    .with_min_len(4096)
                    .map(|(frame, time, pose)| FrameRecord {
                        driver: options.driver.clone(),
                        phase: options.phase,
                        frame: *frame,
                        time_s: time.unwrap_or(*frame as f64 / options.fps),
                        target: None,
                        pose: head_pose(pose),
                        tags_used: 0,
                        residual: None,
                        calibration: false,
                    })
                    .collect();
            }
        }
        out.summary.written = out.records.len();
        out.summary.with_pose = out.records.iter().filter(|r| r.pose.is_some()).count();
        out
    }
}

/// The head pose of a kept frame, if it has one.
fn head_pose(pose: &Option<PoseOrReason>) -> Option<HeadPose> {
    match pose {
        Some(Ok(t)) => Some(HeadPose::from_camera_from_head(t)),
        _ => None,
    }
}

/// Counts a written frame by its pose or the reason it has none.
fn count(summary: &mut ImportSummary, pose: &Option<PoseOrReason>) {
    match pose {
        Some(Ok(_)) => summary.with_pose += 1,
        Some(Err(MissingReason::Failed)) => summary.failed += 1,
        Some(Err(MissingReason::LowConfidence(_))) => summary.low_confidence += 1,
        None => {}
    }
}

/// Turns a tracker's rows into head-pose frames. An I/O error ends the import with that error;
/// every other problem is counted, reported in [`ImportOutcome::errors`], and the import goes
/// on.
pub fn to_frame_records(
    rows: impl Iterator<Item = Result<TrackerRow, FormatError>>,
    options: &ImportOptions,
) -> Result<ImportOutcome, FormatError> {
    let mut collector = Collector::default();
    for row in rows {
        collector.push(row?);
    }
    Ok(collector.finish(options))
}

/// Frames handed to the streaming writer at a time.
const STREAM_CHUNK: usize = 8192;
/// Bytes the streaming writer writes between two syncs of the temporary file.
const SYNC_EVERY_BYTES: usize = 32 << 20;

/// Why the streaming write of [`import_frames_file`] stopped early.
enum StreamStop {
    /// The frame indices stopped increasing: the frames must be sorted first.
    OutOfOrder,
    /// An I/O error (reading the input or writing the output).
    Failed(FormatError),
}

impl From<FormatError> for StreamStop {
    fn from(e: FormatError) -> Self {
        StreamStop::Failed(e)
    }
}

/// Imports a tracker's rows into the frames CSV at `path`, written atomically (temporary file,
/// then rename) — the same bytes as [`to_frame_records`] followed by
/// [`write_frames`](crate::write_frames), with its summary and errors (the returned
/// [`ImportOutcome::records`] is empty: the frames are in the file).
///
/// Without labels, while the file's frame indices increase (a tracker's file is in frame
/// order), the frames are formatted and written as they are read: a writer thread formats each
/// chunk in parallel (rayon), writes it and syncs the temporary file every 32 MB, so reading,
/// converting, writing and syncing overlap and the final sync has little left. When an index
/// repeats or goes back, the partial file is dropped and the frames, all kept, are sorted and
/// written as [`write_frames`](crate::write_frames) does; with labels the frames are joined
/// first and written then. An I/O error leaves `path` as it was. A special file (a pipe, a
/// device: written in place, where a partial write cannot be taken back) gets the frames only
/// once they are all read.
pub fn import_frames_file(
    rows: impl Iterator<Item = Result<TrackerRow, FormatError>>,
    options: &ImportOptions,
    path: &Path,
) -> Result<ImportOutcome, FormatError> {
    let special = std::fs::metadata(path).is_ok_and(|m| !m.is_file());
    if options.labels.is_some() || special {
        let outcome = to_frame_records(rows, options)?;
        crate::write_frames(path, &outcome.records)?;
        return Ok(ImportOutcome {
            records: Vec::new(),
            ..outcome
        });
    }
    let mut collector = Collector::default();
    let streamed = crate::atomic::write_atomic_file_with(path, |out| -> Result<(), StreamStop> {
        std::thread::scope(|scope| {
            let (chunks, received) = std::sync::mpsc::sync_channel::<Vec<Entry>>(4);
            let writer = scope.spawn(move || write_stream(out, received, options));
            let mut sent = 0;
            let mut failed = None;
            for row in rows {
                match row {
                    Ok(row) => collector.push(row),
                    Err(e) => {
                        failed = Some(e);
                        break;
                    }
                }
                if collector.in_order() && collector.frames.len() - sent >= STREAM_CHUNK {
                    // A send fails only when the writer stopped on an error, reported below.
                    let _ = chunks.send(collector.frames[sent..].to_vec());
                    sent = collector.frames.len();
                }
            }
            let in_order = collector.in_order();
            if in_order && failed.is_none() && sent < collector.frames.len() {
                let _ = chunks.send(collector.frames[sent..].to_vec());
            }
            drop(chunks);
            let written = writer.join().expect("the frames writer does not panic");
            if let Some(e) = failed {
                return Err(StreamStop::Failed(e));
            }
            if !in_order {
                return Err(StreamStop::OutOfOrder);
            }
            written.map_err(|e| StreamStop::Failed(crate::atomic::write_error(path)(e)))
        })
    });
    match streamed {
        Ok(()) => {
            let mut summary = std::mem::take(&mut collector.summary);
            for (_, _, pose) in &collector.frames {
                count(&mut summary, pose);
            }
            summary.written = collector.frames.len();
            Ok(ImportOutcome {
                records: Vec::new(),
                summary,
                errors: collector.errors,
            })
        }
        Err(StreamStop::Failed(e)) => Err(e),
        Err(StreamStop::OutOfOrder) => {
            let outcome = collector.finish(options);
            crate::write_frames(path, &outcome.records)?;
            Ok(ImportOutcome {
                records: Vec::new(),
                ..outcome
            })
        }
    }
}

/// The writer thread of [`import_frames_file`]: the header, then each chunk of frames formatted
/// in parallel and written in order, the file synced every [`SYNC_EVERY_BYTES`].
fn write_stream(
    out: &mut std::io::BufWriter<std::fs::File>,
    chunks: std::sync::mpsc::Receiver<Vec<Entry>>,
    options: &ImportOptions,
) -> std::io::Result<()> {
    use rayon::prelude::*;
    use std::io::Write;
    out.write_all(&crate::frames::header_line(false))?;
    let mut unsynced = 0usize;
    for chunk in chunks {
        let texts: Vec<Vec<u8>> = chunk
            .par_chunks(crate::frames::WRITE_CHUNK / 2)
            .map(|part| {
                let (mut floats, mut ints) = (zmij::Buffer::new(), itoa::Buffer::new());
                let mut text = Vec::with_capacity(128 * part.len());
                for (frame, time, pose) in part {
                    let row = crate::frames::RowFields {
                        driver: &options.driver,
                        phase: options.phase,
                        frame: *frame,
                        time_s: time.unwrap_or(*frame as f64 / options.fps),
                        target: None,
                        pose: head_pose(pose),
                        tags_used: 0,
                        residual: None,
                        calibration: false,
                    };
                    crate::frames::push_row(&mut text, &mut floats, &mut ints, &row, false);
                }
                text
            })
            .collect();
        for text in &texts {
            out.write_all(text)?;
            unsynced += text.len();
        }
        if unsynced >= SYNC_EVERY_BYTES {
            crate::atomic::sync_written(out)?;
            unsynced = 0;
        }
    }
    out.flush()
}

/// The position of each column of `required` then `optional` in `header` (`None` for an
/// absent optional column). A missing required column or a repeated one is an error; an
/// unknown column is an error unless `allow_extra`.
pub(crate) fn column_index(
    path: &Path,
    header: &csv::StringRecord,
    required: &[&str],
    optional: &[&str],
    allow_extra: bool,
) -> Result<Vec<Option<usize>>, FormatError> {
    let names: Vec<&str> = required.iter().chain(optional).copied().collect();
    let mut index = vec![None; names.len()];
    for (pos, name) in header.iter().enumerate() {
        match names.iter().position(|c| *c == name) {
            Some(k) => {
                if index[k].replace(pos).is_some() {
                    return Err(FormatError::DuplicateColumn {
                        path: path.to_path_buf(),
                        column: name.to_owned(),
                    });
                }
            }
            None if allow_extra => {}
            None => {
                return Err(FormatError::UnexpectedColumn {
                    path: path.to_path_buf(),
                    column: name.to_owned(),
                    expected: names.join(","),
                });
            }
        }
    }
    if let Some(k) = (0..required.len()).find(|&k| index[k].is_none()) {
        return Err(FormatError::MissingColumn {
            path: path.to_path_buf(),
            column: required[k].to_owned(),
            header: header.iter().collect::<Vec<_>>().join(","),
        });
    }
    Ok(index)
}

/// One CSV record with its columns located, for the readers' field parsing.
pub(crate) struct Fields<'a> {
    pub path: &'a Path,
    pub line: u64,
    pub record: &'a csv::StringRecord,
    pub index: &'a [Option<usize>],
    pub names: &'a [&'a str],
}

impl<'a> Fields<'a> {
    /// The fields of `record` (its line for messages), by the columns `index` found in the
    /// header for `names`.
    pub fn new(
        path: &'a Path,
        record: &'a csv::StringRecord,
        index: &'a [Option<usize>],
        names: &'a [&'a str],
    ) -> Self {
        Fields {
            path,
            line: record_line(record),
            record,
            index,
            names,
        }
    }
}

impl Fields<'_> {
    /// The text of column `k` (empty when the column is absent).
    pub fn text(&self, k: usize) -> &str {
        self.index[k]
            .and_then(|i| self.record.get(i))
            .map_or("", str::trim)
    }

    /// True when column `k` exists in the file.
    pub fn has(&self, k: usize) -> bool {
        self.index[k].is_some()
    }

    pub fn bad(&self, k: usize, reason: &str) -> FormatError {
        FormatError::BadField {
            path: self.path.to_path_buf(),
            line: self.line,
            column: self.names[k].to_owned(),
            value: self.text(k).to_owned(),
            reason: reason.to_owned(),
        }
    }

    /// Column `k` as a finite number.
    pub fn finite(&self, k: usize) -> Result<f64, FormatError> {
        self.text(k)
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.bad(k, "not a finite number"))
    }

    /// Column `k` as a non-negative integer (a float with no fraction, as some tools write
    /// frame numbers, is accepted).
    pub fn index_value(&self, k: usize) -> Result<u64, FormatError> {
        let text = self.text(k);
        if let Ok(v) = text.parse::<u64>() {
            return Ok(v);
        }
        match text.parse::<f64>() {
            Ok(v) if v >= 0.0 && v.fract() == 0.0 && v < 9.0e15 => Ok(v as u64),
            _ => Err(self.bad(k, "not a non-negative integer")),
        }
    }
}

/// Turns a csv crate error into a located error (I/O errors stay I/O errors).
pub(crate) fn csv_error(path: &Path, e: &csv::Error) -> FormatError {
    if let csv::ErrorKind::Io(io) = e.kind() {
        return FormatError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source: std::io::Error::new(io.kind(), io.to_string()),
        };
    }
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("record has {len} fields, the header has {expected_len}"),
        csv::ErrorKind::Utf8 { .. } => "record is not valid UTF-8".to_owned(),
        _ => e.to_string(),
    };
    FormatError::CsvRecord {
        path: path.to_path_buf(),
        line: e.position().map_or(0, |p| p.line()),
        message,
    }
}

/// How many CSV records [`CsvRows::next_parsed`] reads before parsing them in parallel: large
/// enough that the parallel parse pays (a few milliseconds of work), small enough that a
/// stream's memory stays small.
pub(crate) const PARSE_BATCH: usize = 8192;

/// A CSV input read record by record (trimmed fields, `#` comments), with the header, parsed
/// in batches: [`CsvRows::next_parsed`] reads up to [`PARSE_BATCH`] records, parses them in
/// parallel with the reader's parse function (rayon; the conversion of a pose is most of an
/// import's work) and hands them out in input order.
pub(crate) struct CsvRows<R: std::io::Read> {
    pub path: std::path::PathBuf,
    csv: csv::Reader<R>,
    /// The batch read and not parsed yet, and a spare one to read into.
    pending: Option<Batch>,
    spare: Batch,
    ready: std::collections::VecDeque<Result<TrackerRow, FormatError>>,
    done: bool,
}

impl<R: std::io::Read> CsvRows<R> {
    /// Opens the CSV and reads its header.
    pub fn new(path: &Path, reader: R) -> Result<(Self, csv::StringRecord), FormatError> {
        // Only the header is trimmed here; a field is trimmed when it is read (`Fields::text`),
        // in the parallel parse, rather than every record in the sequential read.
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::Headers)
            .comment(Some(b'#'))
            .from_reader(reader);
        let header = csv.headers().map_err(|e| csv_error(path, &e))?.clone();
        Ok((
            Self {
                path: path.to_path_buf(),
                csv,
                pending: None,
                spare: Batch::default(),
                ready: std::collections::VecDeque::new(),
                done: false,
            },
            header,
        ))
    }

    /// The next row: a record parsed by `parse(path, record)`, a record the CSV reader rejects
    /// (a [`TrackerRow::Rejected`] without a frame; the stream goes on), or a read error (the
    /// stream ends). Rows come in input order. While one batch is parsed (on rayon's threads),
    /// the next one is read on this thread.
    pub fn next_parsed<F>(&mut self, parse: F) -> Option<Result<TrackerRow, FormatError>>
    where
        F: Fn(&Path, &csv::StringRecord) -> TrackerRow + Sync,
    {
        if self.ready.is_empty() {
            if self.pending.is_none() && !self.done {
                let mut first = Batch::default();
                self.read_batch(&mut first);
                self.pending = Some(first);
            }
            if let Some(mut current) = self.pending.take() {
                let mut next = std::mem::take(&mut self.spare);
                let mut parsed = Vec::new();
                let path = self.path.clone();
                let more = !self.done;
                rayon::in_place_scope(|s| {
                    s.spawn(|_| parsed = current.parse(&path, &parse));
                    if more {
                        self.read_batch(&mut next);
                    }
                });
                current.merge(parsed, &mut self.ready);
                self.spare = current;
                if more {
                    self.pending = Some(next);
                }
            }
        }
        self.ready.pop_front()
    }

    /// Reads up to [`PARSE_BATCH`] records into `batch` (its records reused).
    fn read_batch(&mut self, batch: &mut Batch) {
        batch.filled = 0;
        batch.errors.clear();
        while batch.filled < PARSE_BATCH {
            if batch.filled == batch.records.len() {
                batch.records.push(csv::StringRecord::new());
            }
            match self.csv.read_record(&mut batch.records[batch.filled]) {
                Ok(true) => batch.filled += 1,
                Ok(false) => {
                    self.done = true;
                    break;
                }
                Err(e) => {
                    let err = csv_error(&self.path, &e);
                    if matches!(err, FormatError::Io { .. }) {
                        self.done = true;
                        batch.errors.push((batch.filled, Err(err)));
                        break;
                    }
                    batch.errors.push((
                        batch.filled,
                        Ok(TrackerRow::Rejected {
                            frame: None,
                            error: err,
                        }),
                    ));
                }
            }
        }
    }
}

/// Records read and not yet parsed, with the CSV reader's errors among them.
#[derive(Default)]
struct Batch {
    records: Vec<csv::StringRecord>,
    filled: usize,
    /// Each error before the record of its position.
    errors: Vec<(usize, Result<TrackerRow, FormatError>)>,
}

impl Batch {
    fn parse<F>(&self, path: &Path, parse: &F) -> Vec<TrackerRow>
    where
        F: Fn(&Path, &csv::StringRecord) -> TrackerRow + Sync,
    {
        use rayon::prelude::*;
        self.records[..self.filled]
            .par_iter()
            .with_min_len(256)
            .map(|record| parse(path, record))
            .collect()
    }

    /// Hands out the parsed rows and the errors in input order.
    fn merge(
        &mut self,
        parsed: Vec<TrackerRow>,
        ready: &mut std::collections::VecDeque<Result<TrackerRow, FormatError>>,
    ) {
        let mut errors = self.errors.drain(..).peekable();
        for (k, row) in parsed.into_iter().enumerate() {
            while let Some((_, e)) = errors.next_if(|(at, _)| *at == k) {
                ready.push_back(e);
            }
            ready.push_back(Ok(row));
        }
        ready.extend(errors.map(|(_, e)| e));
    }
}

/// The line of a CSV record (1-based; 0 when unknown), for messages.
pub(crate) fn record_line(record: &csv::StringRecord) -> u64 {
    record.position().map_or(0, |p| p.line())
}

/// Opens a file for an importer (`-` is standard input).
pub fn open_input(path: &Path) -> Result<Box<dyn std::io::Read>, FormatError> {
    if path == Path::new("-") {
        return Ok(Box::new(std::io::stdin().lock()));
    }
    let file = std::fs::File::open(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot open",
        source,
    })?;
    Ok(Box::new(std::io::BufReader::with_capacity(1 << 16, file)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::openface::{OpenFaceOptions, OpenFaceReader};

    /// An OpenFace CSV of `frames` (1-based frame numbers as OpenFace writes them), with some
    /// failed, low-confidence and malformed rows among them.
    fn openface_text(frames: impl Iterator<Item = u64>) -> String {
        let mut text = "frame, face_id, timestamp, confidence, success, pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz\n".to_owned();
        for k in frames {
            let t = k as f64 / 30.0;
            let (confidence, success) = match k % 97 {
                3 => (0.2, 1),
                5 => (0.9, 0),
                _ => (0.98, 1),
            };
            if k % 1009 == 7 {
                text += &format!("{k}, 0, {t:.3}, 0.98, 1, x, 2, 600, 0, 0, 0\n");
                continue;
            }
            text += &format!(
                "{k}, 0, {t:.3}, {confidence}, {success}, {:.1}, {:.1}, {:.1}, {:.3}, {:.3}, {:.3}\n",
                10.0 * t.sin(),
                -20.0 + 5.0 * t.cos(),
                600.0 + 30.0 * (t / 3.0).sin(),
                0.1 * (t / 2.0).sin(),
                0.5 * (t / 5.0).sin(),
                0.05 * t.cos()
            );
        }
        text
    }

    fn reader(text: &str) -> OpenFaceReader<&[u8]> {
        OpenFaceReader::new(
            Path::new("of.csv"),
            text.as_bytes(),
            OpenFaceOptions::default(),
        )
        .unwrap()
    }

    /// The streamed import writes the bytes of `to_frame_records` + `write_frames`, with the same
    /// counts and errors: on a file in frame order (several stream chunks), and on one whose
    /// indices repeat and go back (the fallback that sorts).
    #[test]
    fn the_streamed_import_writes_what_the_buffered_one_writes() {
        let dir = tempfile::tempdir().unwrap();
        let in_order: Vec<u64> = (1..=3 * STREAM_CHUNK as u64 + 123).collect();
        let mut shuffled = in_order.clone();
        shuffled.insert(20_000, 5); // a repeat
        shuffled.swap(21_000, 21_500); // out of order
        for (name, frames) in [("in order", in_order), ("out of order", shuffled)] {
            let text = openface_text(frames.into_iter());
            let options = ImportOptions::default();
            let reference = to_frame_records(reader(&text), &options).unwrap();
            let expected = dir.path().join("expected.csv");
            crate::write_frames(&expected, &reference.records).unwrap();
            let got = dir.path().join("got.csv");
            let streamed = import_frames_file(reader(&text), &options, &got).unwrap();
            assert!(streamed.records.is_empty());
            assert_eq!(streamed.summary, reference.summary, "{name}");
            assert_eq!(
                streamed
                    .errors
                    .iter()
                    .map(|e| e.to_string())
                    .collect::<Vec<_>>(),
                reference
                    .errors
                    .iter()
                    .map(|e| e.to_string())
                    .collect::<Vec<_>>(),
                "{name}"
            );
            assert!(reference.summary.rejected > 0 && reference.summary.low_confidence > 0);
            assert!(
                std::fs::read(&got).unwrap() == std::fs::read(&expected).unwrap(),
                "{name}: the files differ"
            );
            // A special file is written in place, once (the buffered path).
            #[cfg(unix)]
            {
                let null = import_frames_file(reader(&text), &options, Path::new("/dev/null"));
                assert_eq!(null.unwrap().summary, reference.summary, "{name}");
            }
        }
    }

    /// A read error in the middle of a streamed import leaves the output as it was (the
    /// partial temporary file is removed).
    #[test]
    fn a_read_error_mid_stream_leaves_the_output_untouched() {
        struct FailsAfter<'a>(&'a [u8]);
        impl std::io::Read for FailsAfter<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                if self.0.is_empty() {
                    return Err(std::io::Error::other("the disk went away"));
                }
                let n = buf.len().min(self.0.len()).min(4096);
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("frames.csv");
        std::fs::write(&out, "the old file\n").unwrap();
        let text = openface_text(1..=2 * STREAM_CHUNK as u64);
        let rows = OpenFaceReader::new(
            Path::new("of.csv"),
            FailsAfter(text.as_bytes()),
            OpenFaceOptions::default(),
        )
        .unwrap();
        let err = import_frames_file(rows, &ImportOptions::default(), &out).unwrap_err();
        assert!(matches!(err, FormatError::Io { .. }), "{err}");
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "the old file\n");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file is left");
    }
}
