//! The head-pose frames CSV: one row per camera frame with the driver, the phase, the target
//! marker (when the frame is a labelled fixation), the 6-D head pose and quality columns.
//! Schema: `docs/formats.md`; example: `examples/headpose.csv`.
//!
//! [`FramesReader`] streams records: a malformed record is returned as an error carrying the
//! file, line, column and value, and the next call goes on with the next record, so a caller
//! can report and skip. Only a bad header (or an I/O failure) ends the stream.

use std::collections::BTreeSet;
use std::fmt;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use gazemap_geometry::{EulerAngles, HeadPose};
use nalgebra::Vector3;

use crate::markers::MarkerSet;
use crate::{FormatError, atomic};

/// The columns of a frames file, in the order writers use. Readers accept any order.
pub const FRAME_COLUMNS: [&str; 14] = [
    "driver",
    "phase",
    "frame",
    "time_s",
    "target",
    "x_m",
    "y_m",
    "z_m",
    "pitch_deg",
    "yaw_deg",
    "roll_deg",
    "tags_used",
    "residual_deg",
    "missing",
];

// Indices into FRAME_COLUMNS.
const DRIVER: usize = 0;
const PHASE: usize = 1;
const FRAME: usize = 2;
const TIME: usize = 3;
const TARGET: usize = 4;
const POSE: [usize; 6] = [5, 6, 7, 8, 9, 10];
const TAGS_USED: usize = 11;
const RESIDUAL: usize = 12;
const MISSING: usize = 13;

/// The optional column of a frames file: `1` on the frames of the driver's calibration segment
/// (issue 16: e.g. an announced calibration period of a drive). Writers leave it out; a reader
/// without it reads every frame as outside the segment.
pub const CALIBRATION_COLUMN: &str = "calibration";

/// The phase of the study a frame belongs to (Section III of the paper).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Phase 1: the car is parked.
    Parked,
    /// Phase 2: the driver drives.
    Driving,
}

impl Phase {
    /// Both phases, in order.
    pub const ALL: [Phase; 2] = [Phase::Parked, Phase::Driving];

    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Parked => "parked",
            Phase::Driving => "driving",
        }
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Phase {
    type Err = String;
    /// `parked` or `driving`; the paper's numbers `1` and `2` are accepted too.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "parked" | "1" => Ok(Phase::Parked),
            "driving" | "2" => Ok(Phase::Driving),
            _ => Err("phase must be \"parked\" (or 1) or \"driving\" (or 2)".to_owned()),
        }
    }
}

/// One camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Driver id (any non-empty text, e.g. `d01`).
    pub driver: String,
    /// Phase of the study.
    pub phase: Phase,
    /// Frame index in the recording.
    pub frame: u64,
    /// Time of the frame, seconds from the start of the recording.
    pub time_s: f64,
    /// The marker the driver was asked to fixate, for labelled fixation frames.
    pub target: Option<u32>,
    /// The head pose, or `None` when the frame is marked missing (too few tags seen).
    pub pose: Option<HeadPose>,
    /// Number of tags fused into the pose.
    pub tags_used: u32,
    /// RMS angular spread of the per-tag head rotations around the fused one, radians (the
    /// `residual_deg` column, converted when read and written).
    pub residual: Option<f64>,
    /// The frame belongs to its driver's calibration segment (the optional
    /// [`CALIBRATION_COLUMN`]; false when the file has no such column).
    pub calibration: bool,
}

impl FrameRecord {
    /// True when the frame has no head pose.
    pub fn is_missing(&self) -> bool {
        self.pose.is_none()
    }
}

/// A streaming reader of a frames CSV.
pub struct FramesReader<R: Read> {
    path: PathBuf,
    csv: csv::Reader<R>,
    /// Position of each of FRAME_COLUMNS in the file's header.
    index: [usize; FRAME_COLUMNS.len()],
    /// Position of the optional [`CALIBRATION_COLUMN`], when the file has it.
    calibration: Option<usize>,
    known_markers: Option<BTreeSet<u32>>,
    record: csv::StringRecord,
    done: bool,
}

impl FramesReader<File> {
    /// Opens a frames file and checks its header.
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        let file = File::open(path).map_err(|source| FormatError::Io {
            path: path.to_path_buf(),
            action: "cannot open",
            source,
        })?;
        Self::from_reader(path, file)
    }
}

impl<R: Read> FramesReader<R> {
    /// Reads frames from any reader (`path` names it in messages, e.g. `-` for stdin) and checks
    /// the header: every column present once, no unknown column (the optional
    /// [`CALIBRATION_COLUMN`] at most once).
    pub fn from_reader(path: &Path, reader: R) -> Result<Self, FormatError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(reader);
        let header = csv.headers().map_err(|e| csv_error(path, &e))?.clone();
        let mut index = [usize::MAX; FRAME_COLUMNS.len()];
        let mut calibration = None;
        for (pos, name) in header.iter().enumerate() {
            if name == CALIBRATION_COLUMN {
                if calibration.replace(pos).is_some() {
                    return Err(FormatError::DuplicateColumn {
                        path: path.to_path_buf(),
                        column: name.to_owned(),
                    });
                }
                continue;
            }
            let Some(k) = FRAME_COLUMNS.iter().position(|c| *c == name) else {
                return Err(FormatError::UnexpectedColumn {
                    path: path.to_path_buf(),
                    column: name.to_owned(),
                    expected: format!(
                        "{} (and optionally {CALIBRATION_COLUMN})",
                        FRAME_COLUMNS.join(",")
                    ),
                });
            };
            if index[k] != usize::MAX {
                return Err(FormatError::DuplicateColumn {
                    path: path.to_path_buf(),
                    column: name.to_owned(),
                });
            }
            index[k] = pos;
        }
        if let Some(k) = index.iter().position(|&i| i == usize::MAX) {
            return Err(FormatError::MissingColumn {
                path: path.to_path_buf(),
                column: FRAME_COLUMNS[k].to_owned(),
                header: header.iter().collect::<Vec<_>>().join(","),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            csv,
            index,
            calibration,
            known_markers: None,
            record: csv::StringRecord::new(),
            done: false,
        })
    }

    /// Also rejects targets that are not in `markers` (as an error on that record).
    pub fn with_known_markers(mut self, markers: &MarkerSet) -> Self {
        self.known_markers = Some(markers.iter().map(|m| m.id).collect());
        self
    }

    /// The name of the input, as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn parse_record(&self) -> Result<FrameRecord, FormatError> {
        let line = self.record.position().map_or(0, |p| p.line());
        let field = |k: usize| self.record.get(self.index[k]).unwrap_or("");
        let bad = |k: usize, reason: String| FormatError::BadField {
            path: self.path.clone(),
            line,
            column: FRAME_COLUMNS[k].to_owned(),
            value: field(k).to_owned(),
            reason,
        };
        let finite = |k: usize| -> Result<f64, FormatError> {
            let text = field(k);
            let v: f64 = text
                .parse()
                .map_err(|_| bad(k, "not a number".to_owned()))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(k, "not a finite number".to_owned()))
            }
        };

        let driver = field(DRIVER);
        if driver.is_empty() {
            return Err(bad(DRIVER, "the driver id is empty".to_owned()));
        }
        let phase = field(PHASE).parse::<Phase>().map_err(|e| bad(PHASE, e))?;
        let frame = field(FRAME)
            .parse::<u64>()
            .map_err(|_| bad(FRAME, "not a non-negative integer".to_owned()))?;
        let time_s = finite(TIME)?;
        let target = match field(TARGET) {
            "" => None,
            text => {
                let id = text
                    .parse::<u32>()
                    .ok()
                    .filter(|&id| id > 0)
                    .ok_or_else(|| {
                        bad(
                            TARGET,
                            "a marker id is a positive integer (empty for none)".to_owned(),
                        )
                    })?;
                if let Some(known) = &self.known_markers
                    && !known.contains(&id)
                {
                    let ids: Vec<String> = known.iter().map(|i| i.to_string()).collect();
                    return Err(bad(
                        TARGET,
                        format!("unknown marker id (the markers file has {})", ids.join(",")),
                    ));
                }
                Some(id)
            }
        };
        let missing = match field(MISSING) {
            "0" | "false" => false,
            "1" | "true" => true,
            _ => return Err(bad(MISSING, "must be 0 or 1 (or false/true)".to_owned())),
        };
        let calibration = match self.calibration.map(|k| self.record.get(k).unwrap_or("")) {
            None | Some("" | "0" | "false") => false,
            Some("1" | "true") => true,
            Some(value) => {
                return Err(FormatError::BadField {
                    path: self.path.clone(),
                    line,
                    column: CALIBRATION_COLUMN.to_owned(),
                    value: value.to_owned(),
                    reason: "must be 0 or 1 (or false/true; empty for 0)".to_owned(),
                });
            }
        };
        let tags_used = match field(TAGS_USED) {
            "" if missing => 0,
            text => text
                .parse::<u32>()
                .map_err(|_| bad(TAGS_USED, "not a non-negative integer".to_owned()))?,
        };
        let residual = match field(RESIDUAL) {
            "" => None,
            _ => {
                let v = finite(RESIDUAL)?;
                if v < 0.0 {
                    return Err(bad(RESIDUAL, "a residual cannot be negative".to_owned()));
                }
                Some(v.to_radians())
            }
        };
        // The pose columns of a missing frame are ignored (writers leave them empty).
        let pose = if missing {
            None
        } else {
            let mut v = [0.0; 6];
            for (slot, &k) in v.iter_mut().zip(POSE.iter()) {
                *slot = finite(k)?;
            }
            Some(HeadPose::new(
                Vector3::new(v[0], v[1], v[2]),
                EulerAngles::from_degrees(v[3], v[4], v[5]),
            ))
        };
        Ok(FrameRecord {
            driver: driver.to_owned(),
            phase,
            frame,
            time_s,
            target,
            pose,
            tags_used,
            residual,
            calibration,
        })
    }
}

impl<R: Read> Iterator for FramesReader<R> {
    type Item = Result<FrameRecord, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.csv.read_record(&mut self.record) {
            Ok(true) => Some(self.parse_record()),
            Ok(false) => {
                self.done = true;
                None
            }
            Err(e) => {
                // An I/O error ends the stream; a malformed record is skipped.
                if matches!(e.kind(), csv::ErrorKind::Io(_)) {
                    self.done = true;
                }
                Some(Err(csv_error(&self.path, &e)))
            }
        }
    }
}

fn csv_error(path: &Path, e: &csv::Error) -> FormatError {
    let line = e.position().map_or(0, |p| p.line());
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => {
            format!("record has {len} fields, the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { .. } => "record is not valid UTF-8".to_owned(),
        _ => e.to_string(),
    };
    if let csv::ErrorKind::Io(io) = e.kind() {
        return FormatError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source: std::io::Error::new(io.kind(), io.to_string()),
        };
    }
    FormatError::CsvRecord {
        path: path.to_path_buf(),
        line,
        message,
    }
}

/// All good records of a frames file, and the errors of the records that were skipped.
#[derive(Debug, Default)]
pub struct FramesFile {
    /// The records that parsed, in file order.
    pub records: Vec<FrameRecord>,
    /// One error per skipped record.
    pub skipped: Vec<FormatError>,
}

/// Reads a whole frames file, skipping (and collecting) malformed records. A bad header or an
/// unreadable file is an error.
pub fn read_frames(path: &Path, markers: Option<&MarkerSet>) -> Result<FramesFile, FormatError> {
    let mut reader = FramesReader::open(path)?;
    if let Some(m) = markers {
        reader = reader.with_known_markers(m);
    }
    let mut out = FramesFile::default();
    for item in reader {
        match item {
            Ok(r) => out.records.push(r),
            Err(e @ FormatError::Io { .. }) => return Err(e),
            Err(e) => out.skipped.push(e),
        }
    }
    Ok(out)
}

/// Writes frames CSV rows to any writer, header first.
///
/// Each row is formatted into one reused line buffer (shortest round-trip floats through
/// `zmij`, integers through `itoa`): the same text as `f64`'s `Display`, at a few times its
/// speed, since this writer is the cost of every importer and of `headpose`. The driver id is
/// quoted as the CSV rules require (a comma, a quote or a line break in it).
pub struct FramesWriter<W: Write> {
    out: std::io::BufWriter<W>,
    /// Whether rows carry the optional [`CALIBRATION_COLUMN`] (last).
    calibration: bool,
    line: Vec<u8>,
    floats: zmij::Buffer,
    ints: itoa::Buffer,
}

impl<W: Write> FramesWriter<W> {
    /// Starts a frames CSV on `out` and writes the header (the fixed columns only).
    pub fn new(out: W) -> std::io::Result<Self> {
        Self::with_columns(out, false)
    }

    /// Starts a frames CSV whose rows also carry the [`CALIBRATION_COLUMN`] when
    /// `calibration` is true.
    pub fn with_columns(out: W, calibration: bool) -> std::io::Result<Self> {
        let mut out = std::io::BufWriter::with_capacity(1 << 16, out);
        out.write_all(&header_line(calibration))?;
        Ok(Self {
            out,
            calibration,
            line: Vec::with_capacity(256),
            floats: zmij::Buffer::new(),
            ints: itoa::Buffer::new(),
        })
    }

    /// Writes one record. Floats are written with the shortest text that reads back exactly.
    /// A record of the calibration segment on a writer without the column is an error
    /// (`InvalidInput`), not a silently dropped flag.
    pub fn write(&mut self, r: &FrameRecord) -> std::io::Result<()> {
        if r.calibration && !self.calibration {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "frame {} of driver {} is in the calibration segment, but the frames file \
                     has no {CALIBRATION_COLUMN} column",
                    r.frame, r.driver
                ),
            ));
        }
        self.line.clear();
        push_record(
            &mut self.line,
            &mut self.floats,
            &mut self.ints,
            r,
            self.calibration,
        );
        self.out.write_all(&self.line)
    }

    /// Writes rows already formatted by [`push_record`] (whole lines).
    fn write_formatted(&mut self, lines: &[u8]) -> std::io::Result<()> {
        self.out.write_all(lines)
    }

    /// Flushes and returns the writer.
    pub fn finish(self) -> std::io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

/// The header line of a frames CSV (with its line break), with the [`CALIBRATION_COLUMN`] last
/// when `calibration`.
pub(crate) fn header_line(calibration: bool) -> Vec<u8> {
    let mut line = FRAME_COLUMNS.join(",").into_bytes();
    if calibration {
        line.push(b',');
        line.extend_from_slice(CALIBRATION_COLUMN.as_bytes());
    }
    line.push(b'\n');
    line
}

/// The fields of one frames CSV row, borrowed: a [`FrameRecord`] without an owned driver id,
/// for writers that stream many rows of one driver (the importers) without a `String` per row.
pub(crate) struct RowFields<'a> {
    pub driver: &'a str,
    pub phase: Phase,
    pub frame: u64,
    pub time_s: f64,
    pub target: Option<u32>,
    pub pose: Option<HeadPose>,
    pub tags_used: u32,
    pub residual: Option<f64>,
    pub calibration: bool,
}

/// Appends one record's CSV line (with its line break) to `line`.
fn push_record(
    line: &mut Vec<u8>,
    floats: &mut zmij::Buffer,
    ints: &mut itoa::Buffer,
    r: &FrameRecord,
    calibration_column: bool,
) {
    let row = RowFields {
        driver: &r.driver,
        phase: r.phase,
        frame: r.frame,
        time_s: r.time_s,
        target: r.target,
        pose: r.pose,
        tags_used: r.tags_used,
        residual: r.residual,
        calibration: r.calibration,
    };
    push_row(line, floats, ints, &row, calibration_column);
}

/// Appends one row's CSV line (with its line break) to `line`: the text of [`push_record`].
pub(crate) fn push_row(
    line: &mut Vec<u8>,
    floats: &mut zmij::Buffer,
    ints: &mut itoa::Buffer,
    r: &RowFields<'_>,
    calibration_column: bool,
) {
    push_text_field(line, r.driver);
    line.push(b',');
    line.extend_from_slice(r.phase.as_str().as_bytes());
    line.push(b',');
    line.extend_from_slice(ints.format(r.frame).as_bytes());
    line.push(b',');
    push_float(line, floats, r.time_s);
    line.push(b',');
    if let Some(t) = r.target {
        line.extend_from_slice(ints.format(t).as_bytes());
    }
    match &r.pose {
        Some(p) => {
            let [pitch, yaw, roll] = p.angles.to_degrees();
            for v in [
                p.position_m.x,
                p.position_m.y,
                p.position_m.z,
                pitch,
                yaw,
                roll,
            ] {
                line.push(b',');
                push_float(line, floats, v);
            }
        }
        None => line.extend_from_slice(b",,,,,,"),
    }
    line.push(b',');
    line.extend_from_slice(ints.format(r.tags_used).as_bytes());
    line.push(b',');
    if let Some(v) = r.residual {
        push_float(line, floats, v.to_degrees());
    }
    line.extend_from_slice(if r.pose.is_none() { b",1" } else { b",0" });
    if calibration_column {
        line.extend_from_slice(if r.calibration { b",1" } else { b",0" });
    }
    line.push(b'\n');
}

/// Appends `v` as the writer always wrote it: `f64`'s `Display` (shortest round-trip digits, no
/// exponent) through `zmij` (which writes `1.0` for 1 and exponents outside about 1e-5..1e16, and
/// the digits `ryu`, the writer's former formatter, writes: a test checks both on 10⁶ values, a
/// few times faster).
fn push_float(line: &mut Vec<u8>, buffer: &mut zmij::Buffer, v: f64) {
    if !v.is_finite() {
        line.extend_from_slice(v.to_string().as_bytes());
        return;
    }
    let text = buffer.format_finite(v);
    if text.contains('e') {
        // Rare (|v| ≥ 1e16 or < 1e-5): the standard formatter, exactly as before.
        use std::io::Write as _;
        let _ = write!(line, "{v}");
    } else if let Some(integer) = text.strip_suffix(".0") {
        line.extend_from_slice(integer.as_bytes());
    } else {
        line.extend_from_slice(text.as_bytes());
    }
}

/// Appends a text field, quoted (with doubled quotes) when it holds a comma, a quote or a line
/// break, as the `csv` crate writes it.
fn push_text_field(line: &mut Vec<u8>, text: &str) {
    if text
        .bytes()
        .any(|b| matches!(b, b',' | b'"' | b'\n' | b'\r'))
    {
        line.push(b'"');
        for b in text.bytes() {
            if b == b'"' {
                line.push(b'"');
            }
            line.push(b);
        }
        line.push(b'"');
    } else {
        line.extend_from_slice(text.as_bytes());
    }
}

/// Writes a whole frames file atomically. The rows are formatted in parallel (rayon), a window
/// of [`WRITE_WINDOW`] records at a time in chunks of [`WRITE_CHUNK`], and written in order:
/// the same bytes as [`FramesWriter::write`] row by row, at about the cores' multiple of its
/// speed (the formatting of the floats is most of an import's writing). The
/// [`CALIBRATION_COLUMN`] is written when a record is in a calibration segment.
pub fn write_frames<'a>(
    path: &Path,
    records: impl IntoIterator<Item = &'a FrameRecord>,
) -> Result<(), FormatError> {
    use rayon::prelude::*;
    let records: Vec<&FrameRecord> = records.into_iter().collect();
    let calibration = records.iter().any(|r| r.calibration);
    atomic::write_atomic(path, |out| {
        let mut w =
            FramesWriter::with_columns(out, calibration).map_err(atomic::write_error(path))?;
        let mut records = records.into_iter().peekable();
        let mut window: Vec<&FrameRecord> = Vec::with_capacity(WRITE_WINDOW);
        while records.peek().is_some() {
            window.clear();
            window.extend(records.by_ref().take(WRITE_WINDOW));
            let chunks: Vec<Vec<u8>> = window
                .par_chunks(WRITE_CHUNK)
                .map(|chunk| {
                    let (mut floats, mut ints) = (zmij::Buffer::new(), itoa::Buffer::new());
                    let mut text = Vec::with_capacity(96 * chunk.len());
                    for r in chunk {
                        push_record(&mut text, &mut floats, &mut ints, r, calibration);
                    }
                    text
                })
                .collect();
            for text in &chunks {
                w.write_formatted(text).map_err(atomic::write_error(path))?;
            }
        }
        w.finish().map_err(atomic::write_error(path))?;
        Ok(())
    })
}

/// Records [`write_frames`] formats before it writes (bounds its memory: about 100 bytes each).
const WRITE_WINDOW: usize = 1 << 16;
/// Records one parallel task of [`write_frames`] formats.
pub(crate) const WRITE_CHUNK: usize = 4096;

#[cfg(test)]
mod tests {
    use super::*;

    /// The writer's former float text (through `ryu`), the reference of [`push_float`].
    fn push_float_ryu(line: &mut Vec<u8>, v: f64) {
        if !v.is_finite() {
            line.extend_from_slice(v.to_string().as_bytes());
            return;
        }
        let mut buffer = ryu::Buffer::new();
        let text = buffer.format_finite(v);
        if text.contains('e') {
            use std::io::Write as _;
            let _ = write!(line, "{v}");
        } else if let Some(integer) = text.strip_suffix(".0") {
            line.extend_from_slice(integer.as_bytes());
        } else {
            line.extend_from_slice(text.as_bytes());
        }
    }

    /// `zmij` writes the text `ryu` wrote, byte for byte, so files are unchanged: on 10⁶ seeded
    /// values — random bit patterns (every exponent, subnormals), the ranges of the frames
    /// columns (positions, angles, times with few digits), powers of ten around the switch to
    /// exponents (1e-5, 1e16), integers, and the special values.
    #[test]
    fn zmij_writes_the_text_ryu_wrote() {
        // SplitMix64, seeded.
        let mut state = 0x2017_u64;
        let mut next = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        let mut values = vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        values.extend((-30..30).flat_map(|e| {
            let p = 10f64.powi(e);
            [p, -p, p.next_up(), p.next_down(), 1.5 * p]
        }));
        for k in 0..1_000_000u64 {
            let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
            values.push(match k % 5 {
                0 => f64::from_bits(next()),
                1 => (u - 0.5) * 2.0,                       // metres
                2 => (u - 0.5) * 360.0,                     // degrees
                3 => (k as f64 / 30.0 * 1e3).round() / 1e3, // times written with 3 decimals
                _ => (next() % 100_000) as f64 - 50_000.0,  // integers
            });
        }
        let mut buffer = zmij::Buffer::new();
        let (mut got, mut want) = (Vec::new(), Vec::new());
        for v in values {
            got.clear();
            want.clear();
            push_float(&mut got, &mut buffer, v);
            push_float_ryu(&mut want, v);
            assert_eq!(got, want, "{v:e}");
        }
    }
}
