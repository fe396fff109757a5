//! The truth of a drive, as `gazemap simulate --drive` and `gazemap demo` write it and
//! `gazemap evaluate-attention` reads it: `truth_frames.csv` (per frame the marker looked at
//! or shifted toward, empty for the forward road) and `truth_glances.jsonl` (the true glances,
//! each head-led `owl`, eye-led `lizard`, or a `road` glance). A hand-labelled real drive in
//! these two files is scored the same way. Schema: `docs/formats.md`, *Drive truth*.

use std::io::BufRead;
use std::path::Path;

use crate::FormatError;
use crate::frames::Phase;

/// The columns of a truth-frames file that are read (`time_s` and `zone` may be present and are
/// not read: the zone of a frame is its marker's cell in the zone set of the evaluation).
pub const TRUTH_FRAME_COLUMNS: [&str; 4] = ["driver", "phase", "frame", "marker"];

/// The columns a truth-frames file may have beside [`TRUTH_FRAME_COLUMNS`].
pub const TRUTH_FRAME_OPTIONAL: [&str; 2] = ["time_s", "zone"];

/// What one frame of a drive shows.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthFrame {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index in the drive's frames CSV.
    pub frame: u64,
    /// The marker looked at (or shifted toward); `None` for the forward road.
    pub marker: Option<u32>,
    /// Time of the frame, s, when the file has it (informative).
    pub time_s: Option<f64>,
    /// The zone's name, when the file has it (informative: the evaluation maps the marker).
    pub zone: Option<String>,
}

/// How a true glance was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlanceKind {
    /// A glance at the forward road.
    Road,
    /// Head-led: the head turns with the eyes.
    Owl,
    /// Eye-led: mostly the eyes.
    Lizard,
}

impl GlanceKind {
    /// The name in files.
    pub fn as_str(self) -> &'static str {
        match self {
            GlanceKind::Road => "road",
            GlanceKind::Owl => "owl",
            GlanceKind::Lizard => "lizard",
        }
    }
}

/// One true glance.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthGlance {
    /// Driver id.
    pub driver: String,
    /// The marker glanced at; `None` for the forward road.
    pub marker: Option<u32>,
    /// Start, s (the start of the move toward the area, ISO 15007).
    pub start_s: f64,
    /// End, s (the start of the move away).
    pub end_s: f64,
    /// How it was made.
    pub kind: GlanceKind,
    /// The zone's name, when the file has it (informative).
    pub zone: Option<String>,
    /// Whether the eyes alone made the shift (the head did not turn), when known.
    pub eyes_only: Option<bool>,
    /// Whether the glance belongs to a secondary task, when known.
    pub task: Option<bool>,
}

/// A truth file's records in file order and the malformed records skipped.
#[derive(Debug)]
pub struct TruthFile<T> {
    /// The records, in file order.
    pub records: Vec<T>,
    /// One error per skipped record.
    pub skipped: Vec<FormatError>,
}

fn open(path: &Path) -> Result<std::fs::File, FormatError> {
    std::fs::File::open(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot open",
        source,
    })
}

fn marker_id(s: &str) -> Result<Option<u32>, &'static str> {
    match s {
        "" => Ok(None),
        t => t
            .parse::<u32>()
            .ok()
            .filter(|&id| id > 0)
            .map(Some)
            .ok_or("a marker id is a positive integer (empty for the forward road)"),
    }
}

/// Reads a truth-frames CSV. The header must have [`TRUTH_FRAME_COLUMNS`] (any order, the
/// optional columns allowed); a record that does not parse is skipped and reported.
pub fn read_truth_frames(path: &Path) -> Result<TruthFile<TruthFrame>, FormatError> {
    read_truth_frames_from(path, open(path)?)
}

/// [`read_truth_frames`] from any reader (`path` names it in messages).
pub fn read_truth_frames_from(
    path: &Path,
    reader: impl std::io::Read,
) -> Result<TruthFile<TruthFrame>, FormatError> {
    let (records, skipped) = crate::labels::read_csv_records(
        path,
        reader,
        &TRUTH_FRAME_COLUMNS,
        &TRUTH_FRAME_OPTIONAL,
        |record, index, line| {
            let field = |k: usize| record.get(index[k].unwrap_or(usize::MAX)).unwrap_or("");
            let column = |k: usize| {
                TRUTH_FRAME_COLUMNS
                    .iter()
                    .chain(&TRUTH_FRAME_OPTIONAL)
                    .nth(k)
                    .copied()
                    .unwrap_or_default()
            };
            let bad = |k: usize, reason: &str| FormatError::BadField {
                path: path.to_path_buf(),
                line,
                column: column(k).to_owned(),
                value: field(k).to_owned(),
                reason: reason.to_owned(),
            };
            let driver = field(0);
            if driver.is_empty() {
                return Err(bad(0, "the driver id is empty"));
            }
            let phase: Phase = field(1).parse().map_err(|e: String| bad(1, &e))?;
            let frame: u64 = field(2)
                .parse()
                .map_err(|_| bad(2, "not a non-negative integer"))?;
            let marker = marker_id(field(3)).map_err(|e| bad(3, e))?;
            let time_s = match field(4) {
                "" => None,
                t => Some(
                    t.parse::<f64>()
                        .ok()
                        .filter(|t| t.is_finite())
                        .ok_or_else(|| bad(4, "not a finite number"))?,
                ),
            };
            let zone = Some(field(5)).filter(|z| !z.is_empty()).map(str::to_owned);
            Ok(TruthFrame {
                driver: driver.to_owned(),
                phase,
                frame,
                marker,
                time_s,
                zone,
            })
        },
    )?;
    Ok(TruthFile { records, skipped })
}

/// Reads a truth-glances JSON Lines file: per line an object with `driver` (text), `marker`
/// (a positive integer, or `null`/absent for the forward road), `start_s` and `end_s` (finite,
/// `end_s > start_s`) and `kind` (`road`, `owl` or `lizard`); other keys are ignored. Blank lines
/// are skipped; a malformed line is skipped and reported.
pub fn read_truth_glances(path: &Path) -> Result<TruthFile<TruthGlance>, FormatError> {
    read_truth_glances_from(path, std::io::BufReader::new(open(path)?))
}

/// [`read_truth_glances`] from any buffered reader (`path` names it in messages).
pub fn read_truth_glances_from(
    path: &Path,
    reader: impl BufRead,
) -> Result<TruthFile<TruthGlance>, FormatError> {
    let mut out = TruthFile {
        records: Vec::new(),
        skipped: Vec::new(),
    };
    for (k, line) in reader.split(b'\n').enumerate() {
        let line_no = k as u64 + 1;
        let bytes = line.map_err(|source| FormatError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source,
        })?;
        let text = String::from_utf8_lossy(&bytes);
        let text = text.trim();
        if text.is_empty() {
            continue;
        }
        match parse_glance(path, line_no, text) {
            Ok(g) => out.records.push(g),
            Err(e) => out.skipped.push(e),
        }
    }
    Ok(out)
}

fn parse_glance(path: &Path, line: u64, text: &str) -> Result<TruthGlance, FormatError> {
    let bad = |key: &str, value: &serde_json::Value, reason: &str| FormatError::BadField {
        path: path.to_path_buf(),
        line,
        column: key.to_owned(),
        value: value.to_string(),
        reason: reason.to_owned(),
    };
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| FormatError::CsvRecord {
            path: path.to_path_buf(),
            line,
            message: format!("not a JSON object: {e}"),
        })?;
    let null = serde_json::Value::Null;
    let get = |key: &str| value.get(key).unwrap_or(&null);
    let driver = match get("driver") {
        serde_json::Value::String(s) if !s.is_empty() => s.clone(),
        v => return Err(bad("driver", v, "a non-empty text")),
    };
    let marker = match get("marker") {
        serde_json::Value::Null => None,
        v => Some(
            v.as_u64()
                .filter(|&id| id > 0 && id <= u64::from(u32::MAX))
                .ok_or_else(|| {
                    bad(
                        "marker",
                        v,
                        "a marker id is a positive integer (null for the forward road)",
                    )
                })? as u32,
        ),
    };
    let time = |key: &str| {
        let v = get(key);
        v.as_f64()
            .filter(|t| t.is_finite())
            .ok_or_else(|| bad(key, v, "a finite number of seconds"))
    };
    let start_s = time("start_s")?;
    let end_s = time("end_s")?;
    if end_s <= start_s {
        return Err(bad(
            "end_s",
            get("end_s"),
            "the glance must end after it starts",
        ));
    }
    let kind = match get("kind").as_str() {
        Some("road") => GlanceKind::Road,
        Some("owl") => GlanceKind::Owl,
        Some("lizard") => GlanceKind::Lizard,
        _ => return Err(bad("kind", get("kind"), "one of road, owl, lizard")),
    };
    if (kind == GlanceKind::Road) != marker.is_none() {
        return Err(bad(
            "kind",
            get("kind"),
            "a road glance has no marker, an owl or lizard glance has one",
        ));
    }
    let flag = |key: &str| match get(key) {
        serde_json::Value::Null => Ok(None),
        serde_json::Value::Bool(b) => Ok(Some(*b)),
        v => Err(bad(key, v, "true or false")),
    };
    Ok(TruthGlance {
        driver,
        marker,
        start_s,
        end_s,
        kind,
        zone: get("zone").as_str().map(str::to_owned),
        eyes_only: flag("eyes_only")?,
        task: flag("task")?,
    })
}

/// The text of a truth-frames CSV (`driver,phase,frame,time_s,marker,zone`), which
/// [`read_truth_frames`] reads back.
pub fn truth_frames_csv<'a>(rows: impl IntoIterator<Item = &'a TruthFrame>) -> String {
    let mut s = String::from("driver,phase,frame,time_s,marker,zone\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.driver,
            r.phase.as_str(),
            r.frame,
            r.time_s.map(|t| t.to_string()).unwrap_or_default(),
            r.marker.map(|m| m.to_string()).unwrap_or_default(),
            r.zone.as_deref().unwrap_or("")
        ));
    }
    s
}

/// The text of a truth-glances JSON Lines file (with `duration_s` for readers), which
/// [`read_truth_glances`] reads back.
pub fn truth_glances_jsonl<'a>(glances: impl IntoIterator<Item = &'a TruthGlance>) -> String {
    let mut s = String::new();
    for g in glances {
        let mut line = serde_json::json!({
            "driver": g.driver,
            "marker": g.marker,
            "start_s": g.start_s,
            "end_s": g.end_s,
            "duration_s": g.end_s - g.start_s,
            "kind": g.kind.as_str(),
        });
        if let Some(z) = &g.zone {
            line["zone"] = z.as_str().into();
        }
        if let Some(e) = g.eyes_only {
            line["eyes_only"] = e.into();
        }
        if let Some(t) = g.task {
            line["task"] = t.into();
        }
        s.push_str(&line.to_string());
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_truth_reads_back_as_written() {
        let frames = vec![
            TruthFrame {
                driver: "d01".into(),
                phase: Phase::Driving,
                frame: 3,
                marker: Some(20),
                time_s: Some(0.1),
                zone: Some("infotainment".into()),
            },
            TruthFrame {
                driver: "d02".into(),
                phase: Phase::Driving,
                frame: 4,
                marker: None,
                time_s: None,
                zone: None,
            },
        ];
        let text = truth_frames_csv(&frames);
        let back = read_truth_frames_from(Path::new("t.csv"), text.as_bytes()).unwrap();
        assert!(back.skipped.is_empty());
        assert_eq!(back.records, frames);
        let glances = vec![
            TruthGlance {
                driver: "d01".into(),
                marker: Some(20),
                start_s: 1.25,
                end_s: 2.0 / 3.0,
                kind: GlanceKind::Lizard,
                zone: Some("infotainment".into()),
                eyes_only: Some(true),
                task: Some(false),
            },
            TruthGlance {
                driver: "d01".into(),
                marker: None,
                start_s: 0.0,
                end_s: 0.1,
                kind: GlanceKind::Road,
                zone: None,
                eyes_only: None,
                task: None,
            },
        ];
        // The first glance ends before it starts: written as given, refused on reading.
        let text = truth_glances_jsonl(&glances);
        let back = read_truth_glances_from(Path::new("g.jsonl"), text.as_bytes()).unwrap();
        assert_eq!(back.skipped.len(), 1);
        assert_eq!(back.records, glances[1..]);
        let mut ok = glances.clone();
        ok[0].end_s = 1.25 + 2.0 / 3.0;
        let back =
            read_truth_glances_from(Path::new("g.jsonl"), truth_glances_jsonl(&ok).as_bytes())
                .unwrap();
        assert_eq!(back.records, ok);
    }

    #[test]
    fn truth_frames_are_read_and_bad_rows_skipped_with_their_line() {
        let text = "driver,phase,frame,time_s,marker,zone\n\
                    d01,driving,0,0,,forward road\n\
                    d01,driving,1,0.033,14,rear-view mirror\n\
                    d01,driving,2,0.067,0,x\n\
                    d01,flying,3,0.1,,x\n\
                    ,driving,4,0.13,,x\n";
        let f = read_truth_frames_from(Path::new("t.csv"), text.as_bytes()).unwrap();
        assert_eq!(
            f.records,
            vec![
                TruthFrame {
                    driver: "d01".into(),
                    phase: Phase::Driving,
                    frame: 0,
                    marker: None,
                    time_s: Some(0.0),
                    zone: Some("forward road".into()),
                },
                TruthFrame {
                    driver: "d01".into(),
                    phase: Phase::Driving,
                    frame: 1,
                    marker: Some(14),
                    time_s: Some(0.033),
                    zone: Some("rear-view mirror".into()),
                },
            ]
        );
        let msgs: Vec<String> = f.skipped.iter().map(|e| e.to_string()).collect();
        assert_eq!(msgs.len(), 3, "{msgs:?}");
        assert!(
            msgs[0].contains("t.csv:4") && msgs[0].contains("marker"),
            "{msgs:?}"
        );
        assert!(
            msgs[1].contains("t.csv:5") && msgs[1].contains("flying"),
            "{msgs:?}"
        );
        assert!(
            msgs[2].contains("t.csv:6") && msgs[2].contains("driver"),
            "{msgs:?}"
        );
    }

    #[test]
    fn a_truth_frames_header_without_the_marker_is_refused() {
        let e = read_truth_frames_from(Path::new("t.csv"), "driver,phase,frame\n".as_bytes())
            .unwrap_err();
        assert!(e.to_string().contains("marker"), "{e}");
    }

    #[test]
    fn truth_glances_are_read_and_bad_lines_skipped_with_their_line() {
        let text = r#"{"driver":"d01","zone":"forward road","marker":null,"start_s":0,"end_s":2.5,"kind":"road"}
{"driver":"d01","marker":14,"start_s":2.5,"end_s":3.1,"kind":"owl","task":false}

{"driver":"d01","marker":19,"start_s":4,"end_s":3,"kind":"lizard"}
{"driver":"d01","marker":19,"start_s":4,"end_s":5,"kind":"cat"}
{"driver":"d01","start_s":4,"end_s":5,"kind":"lizard"}
not json
{"driver":"d02","marker":20,"start_s":1,"end_s":2,"kind":"lizard"}
"#;
        let f = read_truth_glances_from(Path::new("g.jsonl"), text.as_bytes()).unwrap();
        let kinds: Vec<(Option<u32>, GlanceKind)> =
            f.records.iter().map(|g| (g.marker, g.kind)).collect();
        assert_eq!(
            kinds,
            vec![
                (None, GlanceKind::Road),
                (Some(14), GlanceKind::Owl),
                (Some(20), GlanceKind::Lizard)
            ]
        );
        assert_eq!(f.records[1].start_s, 2.5);
        assert_eq!(f.records[1].end_s, 3.1);
        let msgs: Vec<String> = f.skipped.iter().map(|e| e.to_string()).collect();
        assert_eq!(msgs.len(), 4, "{msgs:?}");
        for (m, line) in msgs
            .iter()
            .zip(["g.jsonl:4", "g.jsonl:5", "g.jsonl:6", "g.jsonl:7"])
        {
            assert!(m.contains(line), "{m} should name {line}");
        }
        assert!(msgs[0].contains("end after"), "{msgs:?}");
        assert!(msgs[1].contains("cat"), "{msgs:?}");
        assert!(msgs[2].contains("road glance"), "{msgs:?}");
    }
}
