//! MediaPipe face landmarker's facial transformation matrices (`facial_transformation_matrixes`
//! of `FaceLandmarkerResult`, the face geometry module's `pose_transform_matrix`), one 4×4 matrix
//! per frame, as a user's script writes them: JSON Lines (one object per frame) or CSV (columns
//! `m00`…`m33`, row-major). Schemas: `docs/formats.md`, *MediaPipe facial transformation
//! matrices*.
//!
//! Convention (MediaPipe `mediapipe/modules/face_geometry`: `protos/face_geometry.proto`,
//! `libs/geometry_pipeline.cc`, `data/canonical_face_model.obj`): the matrix maps the canonical
//! face model to the runtime face in the *metric 3D space* — right-handed, a virtual camera at
//! the origin looking along −z, y up (the screen's y is flipped from the top-left origin), x
//! right — in centimetres (the canonical model's unit); it holds a uniform scale, a rotation and
//! a translation, and its last row is `0 0 0 1`. The canonical model's axes: x towards the
//! person's left, y up, z out of the face (the nose tip at z ≈ +7.6 cm); its origin lies inside
//! the head, about 7.6 cm behind the nose tip. Derivation: `docs/conventions.md`.

use std::collections::VecDeque;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4};

use crate::FormatError;
use crate::error::Location;
use crate::import::convention::{AngleUnit, Axes, Convention, EulerOrder, LengthUnit};
use crate::import::mediapipe_scan::{CommonRecord, scan_common};
use crate::import::{
    CsvRows, Fields, MissingReason, PARSE_BATCH, TrackerFrame, TrackerRow, column_index,
};

/// MediaPipe's convention: centimetres, OpenGL camera axes, canonical face model axes
/// (`x-left,y-up,z-forward`). The Euler order is unused (the input is a matrix).
pub const MEDIAPIPE_CONVENTION: Convention = Convention {
    euler: EulerOrder::GAZEMAP,
    angle_unit: AngleUnit::Radians,
    length_unit: LengthUnit::Centimetres,
    camera_axes: Axes::OPENGL_CAMERA,
    head_axes: Axes::MEDIAPIPE_HEAD,
};

/// Largest deviation of the scaled rotation block from orthonormality that is accepted (float32
/// matrices of MediaPipe are orthonormal to ~1e-6).
const ORTHONORMAL_TOLERANCE: f64 = 1e-3;

/// How a flat list of 16 numbers is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlatLayout {
    /// Column after column: MediaPipe's `MatrixData` default and what the JavaScript API's
    /// `Matrix.data` holds.
    #[default]
    ColumnMajor,
    /// Row after row (`numpy.ndarray.flatten()`).
    RowMajor,
}

/// Why a matrix is refused.
fn check_matrix(m: &Matrix4<f64>, layout_hint: bool) -> Result<(Matrix3<f64>, [f64; 3]), String> {
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if (last[0].abs() + last[1].abs() + last[2].abs()) > 1e-6 || (last[3] - 1.0).abs() > 1e-6 {
        let hint = if layout_hint {
            " (is the flat list in the other layout? see --flat-layout)"
        } else {
            ""
        };
        return Err(format!("the last row is {last:?}, not [0, 0, 0, 1]{hint}"));
    }
    let block = m.fixed_view::<3, 3>(0, 0).into_owned();
    let det = block.determinant();
    if !(det.is_finite() && det > 0.0) {
        return Err(format!(
            "the 3×3 block has determinant {det}; a scaled rotation has a positive one"
        ));
    }
    let scale = det.cbrt();
    let r = block / scale;
    let error = (r.transpose() * r - Matrix3::identity()).abs().max();
    if error > ORTHONORMAL_TOLERANCE {
        return Err(format!(
            "the 3×3 block is not a uniform scale times a rotation (RᵀR − I up to {error:.2e})"
        ));
    }
    Ok((r, [m[(0, 3)], m[(1, 3)], m[(2, 3)]]))
}

/// A streaming reader of MediaPipe matrices written as JSON Lines: one object per line,
/// `{"frame": 12, "timestamp_ms": 400.0, "matrix": [[…4…], [...], [...], [...]]}` (rows), or
/// `"matrix": [16 numbers]` (see [`FlatLayout`]); `"matrix": null`, `[]` or an absent key is a
/// frame without a face. Empty lines are skipped.
pub struct MediaPipeJsonlReader<R: BufRead> {
    path: PathBuf,
    reader: R,
    line: u64,
    layout: FlatLayout,
    done: bool,
    /// The batch read and not parsed yet, and a spare one to read into.
    pending: Option<LineBatch>,
    spare: LineBatch,
    /// Rows parsed and not yet handed out (lines are parsed in parallel batches).
    ready: VecDeque<Result<TrackerRow, FormatError>>,
}

/// Up to [`PARSE_BATCH`] lines read into one buffer (no allocation per line), to parse.
#[derive(Default)]
struct LineBatch {
    bytes: Vec<u8>,
    /// Each line's number and its range in `bytes` (line break excluded).
    lines: Vec<(u64, std::ops::Range<usize>)>,
    /// A read error after the last line: the stream ends with it.
    error: Option<FormatError>,
}

/// What parsing one line needs: where it is, and the flat-matrix layout.
struct LineContext<'a> {
    path: &'a Path,
    line: u64,
    layout: FlatLayout,
}

impl<R: BufRead> MediaPipeJsonlReader<R> {
    /// A reader of `reader` (`path` names it in messages).
    pub fn new(path: &Path, reader: R, layout: FlatLayout) -> Self {
        Self {
            path: path.to_path_buf(),
            reader,
            line: 0,
            layout,
            done: false,
            pending: None,
            spare: LineBatch::default(),
            ready: VecDeque::new(),
        }
    }

    /// Reads up to [`PARSE_BATCH`] lines into `batch` (its buffers reused).
    fn read_batch(&mut self, batch: &mut LineBatch) {
        batch.bytes.clear();
        batch.lines.clear();
        batch.error = None;
        while batch.lines.len() < PARSE_BATCH && !self.done {
            let start = batch.bytes.len();
            match self.reader.read_until(b'\n', &mut batch.bytes) {
                Ok(0) => self.done = true,
                Ok(_) => {
                    self.line += 1;
                    let mut end = batch.bytes.len();
                    if batch.bytes[end - 1] == b'\n' {
                        end -= 1;
                    }
                    batch.lines.push((self.line, start..end));
                }
                Err(source) => {
                    self.done = true;
                    batch.error = Some(FormatError::Io {
                        path: self.path.clone(),
                        action: "cannot read",
                        source,
                    });
                }
            }
        }
    }

    /// Parses the batch read before (in parallel, on rayon's threads) while this thread reads
    /// the next one, and queues its rows in input order.
    fn fill(&mut self) {
        if self.pending.is_none() && !self.done {
            let mut first = std::mem::take(&mut self.spare);
            self.read_batch(&mut first);
            self.pending = Some(first);
        }
        let Some(current) = self.pending.take() else {
            return;
        };
        let mut next = std::mem::take(&mut self.spare);
        let mut parsed = Vec::new();
        let more = !self.done;
        let (path, layout) = (self.path.clone(), self.layout);
        rayon::in_place_scope(|s| {
            s.spawn(|_| parsed = current.parse(&path, layout));
            if more {
                self.read_batch(&mut next);
            }
        });
        self.ready.extend(parsed.into_iter().map(Ok));
        let mut current = current;
        if let Some(e) = current.error.take() {
            self.ready.push_back(Err(e));
        }
        self.spare = current;
        if more {
            self.pending = Some(next);
        }
    }
}

impl LineBatch {
    /// The rows of the batch's lines, in order (blank lines give none).
    fn parse(&self, path: &Path, layout: FlatLayout) -> Vec<TrackerRow> {
        use rayon::prelude::*;
        self.lines
            .par_iter()
            .with_min_len(256)
            .filter_map(|(line, range)| {
                let at = LineContext {
                    path,
                    line: *line,
                    layout,
                };
                match std::str::from_utf8(&self.bytes[range.clone()]) {
                    Ok(text) => {
                        let text = text.trim();
                        (!text.is_empty()).then(|| at.parse(text))
                    }
                    Err(_) => Some(TrackerRow::Rejected {
                        frame: None,
                        error: at.json_error(None, "the line is not valid UTF-8".into()),
                    }),
                }
            })
            .collect()
    }
}

impl LineContext<'_> {
    fn json_error(&self, column: Option<u64>, message: String) -> FormatError {
        FormatError::Json {
            path: self.path.to_path_buf(),
            at: Location {
                line: self.line,
                column,
            },
            message,
        }
    }

    fn parse(&self, text: &str) -> TrackerRow {
        // The common line (a frame, a time, 4 rows of 4 finite numbers) read by the scanner,
        // straight from the text; with other keys, by serde into types, without building a
        // `serde_json::Value` of 20 numbers. Any other line (no face, a flat list, an error)
        // takes the general path below, which words every message.
        let common = scan_common(text).or_else(|| {
            serde_json::from_str::<FastLine>(text)
                .ok()
                .filter(|l| {
                    l.timestamp_ms.is_none_or(f64::is_finite)
                        && l.matrix.iter().flatten().all(|x| x.is_finite())
                })
                .map(|l| CommonRecord {
                    frame: l.frame,
                    timestamp_ms: l.timestamp_ms,
                    matrix: l.matrix,
                })
        });
        if let Some(line) = common {
            let m = Matrix4::from_fn(|i, j| line.matrix[i][j]);
            if let Ok((r, t)) = check_matrix(&m, false) {
                return TrackerRow::Frame(TrackerFrame {
                    frame: line.frame,
                    time_s: line.timestamp_ms.map(|t| t / 1000.0),
                    pose: Ok(MEDIAPIPE_CONVENTION.camera_from_head_of_matrix(t, &r)),
                });
            }
        }
        self.parse_value(text)
    }

    /// The general path: the line as a `serde_json::Value`, every problem worded.
    fn parse_value(&self, text: &str) -> TrackerRow {
        let value: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => {
                return TrackerRow::Rejected {
                    frame: None,
                    error: self.json_error(Some(e.column() as u64), e.to_string()),
                };
            }
        };
        let Some(object) = value.as_object() else {
            return TrackerRow::Rejected {
                frame: None,
                error: self.json_error(None, "a line must be a JSON object".into()),
            };
        };
        let frame = match object.get("frame").and_then(serde_json::Value::as_u64) {
            Some(f) => f,
            None => {
                return TrackerRow::Rejected {
                    frame: None,
                    error: self.json_error(
                        None,
                        format!(
                            "frame: expected a non-negative integer, found {}",
                            object
                                .get("frame")
                                .map_or("nothing".to_owned(), |v| v.to_string())
                        ),
                    ),
                };
            }
        };
        let rejected = |message: String| TrackerRow::Rejected {
            frame: Some(frame),
            error: self.json_error(None, message),
        };
        let time_s = match object.get("timestamp_ms") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => match v.as_f64().filter(|t| t.is_finite()) {
                Some(t) => Some(t / 1000.0),
                None => return rejected(format!("timestamp_ms: not a finite number: {v}")),
            },
        };
        let matrix = match object.get("matrix") {
            None | Some(serde_json::Value::Null) => None,
            Some(serde_json::Value::Array(a)) if a.is_empty() => None,
            Some(v) => match matrix_of_json(v, self.layout) {
                Ok(m) => Some(m),
                Err(e) => return rejected(format!("matrix: {e}")),
            },
        };
        let pose = match matrix {
            None => Err(MissingReason::Failed),
            Some((m, flat)) => match check_matrix(&m, flat) {
                Ok((r, t)) => Ok(MEDIAPIPE_CONVENTION.camera_from_head_of_matrix(t, &r)),
                Err(e) => return rejected(format!("matrix: {e}")),
            },
        };
        TrackerRow::Frame(TrackerFrame {
            frame,
            time_s,
            pose,
        })
    }
}

/// The common JSON Lines record, typed (other keys are ignored, as in the general path).
#[derive(serde::Deserialize)]
struct FastLine {
    frame: u64,
    #[serde(default)]
    timestamp_ms: Option<f64>,
    matrix: [[f64; 4]; 4],
}

/// A 4×4 matrix from JSON: 4 rows of 4 numbers, or 16 numbers in `layout`. The flag says the
/// layout was a guess from a flat list.
fn matrix_of_json(
    v: &serde_json::Value,
    layout: FlatLayout,
) -> Result<(Matrix4<f64>, bool), String> {
    let number = |x: &serde_json::Value| {
        x.as_f64()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{x} is not a finite number"))
    };
    let array = v
        .as_array()
        .ok_or("expected 4 rows of 4 numbers or 16 numbers")?;
    if array.len() == 4 && array.iter().all(serde_json::Value::is_array) {
        let mut m = Matrix4::zeros();
        for (i, row) in array.iter().enumerate() {
            let row = row.as_array().expect("checked");
            if row.len() != 4 {
                return Err(format!("row {i} has {} numbers, not 4", row.len()));
            }
            for (j, x) in row.iter().enumerate() {
                m[(i, j)] = number(x)?;
            }
        }
        return Ok((m, false));
    }
    if array.len() == 16 {
        let values: Vec<f64> = array.iter().map(number).collect::<Result<_, _>>()?;
        let m = match layout {
            FlatLayout::ColumnMajor => Matrix4::from_column_slice(&values),
            FlatLayout::RowMajor => Matrix4::from_row_slice(&values),
        };
        return Ok((m, true));
    }
    Err(format!(
        "expected 4 rows of 4 numbers or 16 numbers, found {} items",
        array.len()
    ))
}

impl<R: BufRead> Iterator for MediaPipeJsonlReader<R> {
    type Item = Result<TrackerRow, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.ready.is_empty() && (self.pending.is_some() || !self.done) {
            self.fill();
        }
        self.ready.pop_front()
    }
}

const CSV_NAMES: [&str; 18] = [
    "frame",
    "m00",
    "m01",
    "m02",
    "m03",
    "m10",
    "m11",
    "m12",
    "m13",
    "m20",
    "m21",
    "m22",
    "m23",
    "m30",
    "m31",
    "m32",
    "m33",
    "timestamp_ms",
];

/// A streaming reader of MediaPipe matrices written as CSV: `frame`, `m00` … `m33` (`mRC` is row
/// R, column C), and optionally `timestamp_ms`; a frame whose 16 matrix fields are all empty has
/// no face.
pub struct MediaPipeCsvReader<R: Read> {
    rows: CsvRows<R>,
    index: Vec<Option<usize>>,
}

impl<R: Read> MediaPipeCsvReader<R> {
    /// Reads the header.
    pub fn new(path: &Path, reader: R) -> Result<Self, FormatError> {
        let (rows, header) = CsvRows::new(path, reader)?;
        let index = column_index(path, &header, &CSV_NAMES[..17], &CSV_NAMES[17..], false)?;
        Ok(Self { rows, index })
    }
}

/// One record of a MediaPipe matrices CSV.
fn parse_csv(path: &Path, index: &[Option<usize>], record: &csv::StringRecord) -> TrackerRow {
    let f = Fields::new(path, record, index, &CSV_NAMES);
    let frame = match f.index_value(0) {
        Ok(v) => v,
        Err(error) => return TrackerRow::Rejected { frame: None, error },
    };
    let rejected = |error| TrackerRow::Rejected {
        frame: Some(frame),
        error,
    };
    let time_s = if f.has(17) && !f.text(17).is_empty() {
        match f.finite(17) {
            Ok(t) => Some(t / 1000.0),
            Err(e) => return rejected(e),
        }
    } else {
        None
    };
    let pose = if (1..17).all(|k| f.text(k).is_empty()) {
        Err(MissingReason::Failed)
    } else {
        let mut m = Matrix4::zeros();
        for k in 1..17 {
            match f.finite(k) {
                Ok(v) => m[((k - 1) / 4, (k - 1) % 4)] = v,
                Err(e) => return rejected(e),
            }
        }
        match check_matrix(&m, false) {
            Ok((r, t)) => Ok(MEDIAPIPE_CONVENTION.camera_from_head_of_matrix(t, &r)),
            Err(reason) => return rejected(f.bad(1, &format!("matrix: {reason}"))),
        }
    };
    TrackerRow::Frame(TrackerFrame {
        frame,
        time_s,
        pose,
    })
}

impl<R: Read> Iterator for MediaPipeCsvReader<R> {
    type Item = Result<TrackerRow, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        let index = &self.index;
        self.rows
            .next_parsed(|path, record| parse_csv(path, index, record))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_geometry::HeadPose;
    use nalgebra::Vector3;

    fn pose_of(row: TrackerRow) -> HeadPose {
        match row {
            TrackerRow::Frame(TrackerFrame { pose: Ok(t), .. }) => {
                HeadPose::from_camera_from_head(&t)
            }
            other => panic!("not a pose: {other:?}"),
        }
    }

    fn jsonl(lines: &str) -> Vec<TrackerRow> {
        MediaPipeJsonlReader::new(
            Path::new("mp.jsonl"),
            lines.as_bytes(),
            FlatLayout::ColumnMajor,
        )
        .map(|r| r.unwrap())
        .collect()
    }

    /// A row-major JSON matrix `s·R | t` from its three columns (the canonical model's x, y, z
    /// axes in the metric space).
    fn line(frame: u64, cols: [[f64; 3]; 3], t: [f64; 3], s: f64) -> String {
        let r = |i: usize| [s * cols[0][i], s * cols[1][i], s * cols[2][i], t[i]];
        format!(
            "{{\"frame\": {frame}, \"timestamp_ms\": {}, \"matrix\": [{:?}, {:?}, {:?}, [0.0, 0.0, 0.0, 1.0]]}}\n",
            frame as f64 * 33.3,
            r(0),
            r(1),
            r(2)
        )
    }

    /// Hand-derived cases, reasoned in MediaPipe's own frames: the metric space has x right,
    /// y up, z towards the viewer (the camera looks along −z); the canonical face has x to the
    /// person's left, y up, z out of the nose.
    ///
    /// - Frontal: the face looks into the camera, so its nose axis (+z) is the metric +z, its
    ///   left (+x) is image right (+x), up is up: the identity, 60 cm in front (z = −60).
    /// - Turned 30° to the person's right: the nose points to image left, away from the camera's
    ///   axis: nose = (−sin 30°, 0, cos 30°); the person's left = (cos 30°, 0, sin 30°).
    /// - Pitched down 20°: nose = (0, −sin 20°, cos 20°), up = (0, cos 20°, sin 20°).
    /// - Rolled towards the left shoulder by 15°: the top of the head goes to the person's left
    ///   (image right): up = (sin 15°, cos 15°, 0), left = (cos 15°, −sin 15°, 0).
    /// - Translation: 5 cm to image right, 3 cm up, 60 cm in front, with a scale of 1.1 in the
    ///   block (MediaPipe's matrices carry a uniform scale).
    #[test]
    fn hand_derived_cases_come_out_with_gazemap_signs() {
        let (s30, c30) = 30f64.to_radians().sin_cos();
        let (s20, c20) = 20f64.to_radians().sin_cos();
        let (s15, c15) = 15f64.to_radians().sin_cos();
        let t = [0.0, 0.0, -60.0];
        let text = [
            line(
                0,
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                t,
                1.0,
            ),
            line(
                1,
                [[c30, 0.0, s30], [0.0, 1.0, 0.0], [-s30, 0.0, c30]],
                t,
                1.0,
            ),
            line(
                2,
                [[1.0, 0.0, 0.0], [0.0, c20, s20], [0.0, -s20, c20]],
                t,
                1.0,
            ),
            line(
                3,
                [[c15, -s15, 0.0], [s15, c15, 0.0], [0.0, 0.0, 1.0]],
                t,
                1.0,
            ),
            line(
                4,
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [5.0, 3.0, -60.0],
                1.1,
            ),
        ]
        .concat();
        let mut rows = jsonl(&text).into_iter();
        let frontal = pose_of(rows.next().unwrap());
        assert!(frontal.angles.to_degrees().iter().all(|a| a.abs() < 1e-9));
        assert!((frontal.position_m - Vector3::new(0.0, 0.0, 0.6)).norm() < 1e-12);
        let right = pose_of(rows.next().unwrap()).angles.to_degrees();
        assert!(
            (right[1] - 30.0).abs() < 1e-9 && right[0].abs() < 1e-9 && right[2].abs() < 1e-9,
            "{right:?}"
        );
        let down = pose_of(rows.next().unwrap()).angles.to_degrees();
        assert!(
            (down[0] - 20.0).abs() < 1e-9 && down[1].abs() < 1e-9,
            "{down:?}"
        );
        let rolled = pose_of(rows.next().unwrap()).angles.to_degrees();
        assert!(
            (rolled[2] - 15.0).abs() < 1e-9 && rolled[0].abs() < 1e-9,
            "{rolled:?}"
        );
        let moved = pose_of(rows.next().unwrap());
        assert!((moved.position_m - Vector3::new(0.05, -0.03, 0.6)).norm() < 1e-12);
        assert!(moved.angles.to_degrees().iter().all(|a| a.abs() < 1e-9));
    }

    /// The typed fast path gives exactly what the general `Value` path gives, on the lines it
    /// takes (other keys, a null time, integers and exponents among the numbers), and leaves
    /// every other line to it.
    #[test]
    fn the_fast_path_agrees_with_the_general_one() {
        let ctx = LineContext {
            path: Path::new("m.jsonl"),
            line: 3,
            layout: FlatLayout::ColumnMajor,
        };
        let taken = [
            r#"{"frame": 7, "timestamp_ms": 233.3, "matrix": [[0.98, 0.0, 0.2, 1.5], [0, 1, 0, -2.0], [-0.2, 0.0, 0.98, -6e1], [0, 0, 0, 1]]}"#,
            r#"{"extra": {"a": [1, 2]}, "frame": 0, "timestamp_ms": null, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -50.5], [0, 0, 0, 1.0]]}"#,
            r#"{"frame": 12, "matrix": [[0.0, -1.0, 0.0, 3.25E0], [1.0, 0.0, 0.0, 0], [0, 0, 1, -40], [0, 0, 0, 1]]}"#,
        ];
        for text in taken {
            assert!(serde_json::from_str::<FastLine>(text).is_ok(), "{text}");
            let (fast, general) = (ctx.parse(text), ctx.parse_value(text));
            match (&fast, &general) {
                (TrackerRow::Frame(a), TrackerRow::Frame(b)) => assert_eq!(a, b, "{text}"),
                _ => panic!("{text}: {fast:?} vs {general:?}"),
            }
        }
        let general_only = [
            r#"{"frame": 1, "matrix": null}"#,
            r#"{"frame": 1, "matrix": []}"#,
            r#"{"frame": 1, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1]]}"#,
            r#"{"frame": -1, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
            r#"{"frame": 1, "frame": 2, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
            r#"[1, 2]"#,
        ];
        for text in general_only {
            let (a, b) = (ctx.parse(text), ctx.parse_value(text));
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "{text}");
        }
    }

    #[test]
    fn flat_lists_no_face_and_bad_matrices() {
        // Column-major flat identity with translation (0, 0, −60): the translation is in
        // elements 12..15.
        let flat = "[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,-60,1]";
        let rows = jsonl(&format!(
            "{{\"frame\": 0, \"matrix\": {flat}}}\n\n{{\"frame\": 1, \"matrix\": null}}\n{{\"frame\": 2}}\n\
             {{\"frame\": 3, \"matrix\": [1,0,0,0, 0,1,0,0, 0,0,1,-60, 0,0,0,1]}}\n\
             {{\"frame\": 4, \"matrix\": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}\nnot json\n"
        ));
        assert_eq!(rows.len(), 6);
        let mut rows = rows.into_iter();
        let p = pose_of(rows.next().unwrap());
        assert!((p.position_m.z - 0.6).abs() < 1e-12);
        for _ in 0..2 {
            assert!(matches!(
                rows.next().unwrap(),
                TrackerRow::Frame(TrackerFrame {
                    pose: Err(MissingReason::Failed),
                    ..
                })
            ));
        }
        match rows.next().unwrap() {
            TrackerRow::Rejected {
                frame: Some(3),
                error,
            } => {
                let text = error.to_string();
                assert!(
                    text.contains("mp.jsonl:5") && text.contains("other layout"),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
        match rows.next().unwrap() {
            TrackerRow::Rejected {
                frame: Some(4),
                error,
            } => {
                assert!(error.to_string().contains("uniform scale"), "{error}");
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            rows.next().unwrap(),
            TrackerRow::Rejected { frame: None, .. }
        ));
    }

    /// A line that is not UTF-8 is rejected with its line number, and the lines after it are
    /// read (blank lines skipped, a last line without a line break read too), across batches.
    #[test]
    fn a_line_that_is_not_utf8_is_rejected_and_the_next_one_read() {
        let good = |frame: u64| {
            format!(
                "{{\"frame\": {frame}, \"matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,-60],[0,0,0,1]]}}\n"
            )
        };
        let mut bytes = Vec::new();
        for frame in 0..PARSE_BATCH as u64 + 10 {
            if frame == 3 {
                bytes.extend_from_slice(b"{\"frame\": 3, \"matrix\": \xff}\n\n");
            }
            bytes.extend_from_slice(good(frame).as_bytes());
        }
        bytes.pop(); // no line break after the last line
        let rows: Vec<TrackerRow> =
            MediaPipeJsonlReader::new(Path::new("mp.jsonl"), &bytes[..], FlatLayout::default())
                .map(|r| r.unwrap())
                .collect();
        assert_eq!(rows.len(), PARSE_BATCH + 11);
        match &rows[3] {
            TrackerRow::Rejected { frame: None, error } => {
                let text = error.to_string();
                assert!(
                    text.contains("mp.jsonl:4") && text.contains("UTF-8"),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
        let frames: Vec<u64> = rows
            .iter()
            .filter_map(|r| match r {
                TrackerRow::Frame(f) => Some(f.frame),
                _ => None,
            })
            .collect();
        assert_eq!(frames, (0..PARSE_BATCH as u64 + 10).collect::<Vec<_>>());
    }

    #[test]
    fn csv_matrices_read_row_major() {
        let text = "frame,timestamp_ms,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23,m30,m31,m32,m33\n\
                    0,0,1,0,0,5,0,1,0,3,0,0,1,-60,0,0,0,1\n\
                    1,33,,,,,,,,,,,,,,,,\n";
        let rows: Vec<TrackerRow> = MediaPipeCsvReader::new(Path::new("mp.csv"), text.as_bytes())
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        let mut rows = rows.into_iter();
        let p = pose_of(rows.next().unwrap());
        assert!((p.position_m - Vector3::new(0.05, -0.03, 0.6)).norm() < 1e-12);
        match rows.next().unwrap() {
            TrackerRow::Frame(f) => {
                assert_eq!(f.pose, Err(MissingReason::Failed));
                assert_eq!(f.time_s, Some(0.033));
            }
            other => panic!("{other:?}"),
        }
    }
}
