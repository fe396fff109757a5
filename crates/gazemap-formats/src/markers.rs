//! The markers file (`gazemap.markers/1`): the gaze targets of a car, each with its 3-D position
//! in the driver-camera frame. Schema and example: `docs/formats.md`, `examples/markers.json`.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::json::{JsonDoc, RawArray, finite, read_text};
use crate::{FormatError, atomic};

/// The schema tag of a markers file.
pub const MARKERS_SCHEMA: &str = "gazemap.markers/1";

/// Where in the car a marker is. Table I's left/right-windshield split is by marker id and
/// belongs to the evaluation, not to the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerGroup {
    /// On the windshield (markers 1–13 of the paper).
    Windshield,
    /// A mirror (14 left, 15 rear-view, 16 right).
    Mirror,
    /// A side window (17 left, 18 right).
    SideWindow,
    /// The speedometer panel (19).
    Speedometer,
    /// The radio (20).
    Radio,
    /// The gear lever (21).
    Gear,
    /// Anything else a recording uses.
    Other,
}

/// The group of a marker in the paper's Table I, declared in the markers file (`table_group`).
/// Without the key, the evaluation applies its default rule (the paper's ids for a
/// paper-numbered car, otherwise a rule from [`MarkerGroup`]; see `docs/model.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableGroup {
    /// Windshield near the frontal gaze (the paper's 1, 2, 5, 6, 10, 11).
    LeftWindshield,
    /// Windshield to the driver's right (the paper's 3, 4, 7, 8, 9, 12, 13).
    RightWindshield,
    /// Mirrors, side windows, instruments, console (the paper's 14–21).
    OutsideWindshield,
}

impl TableGroup {
    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            TableGroup::LeftWindshield => "left_windshield",
            TableGroup::RightWindshield => "right_windshield",
            TableGroup::OutsideWindshield => "outside_windshield",
        }
    }
}

/// One gaze target.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Positive integer id, unique in the file (the paper numbers 1–21).
    pub id: u32,
    /// Human-readable name.
    pub name: String,
    /// Where in the car it is.
    pub group: MarkerGroup,
    /// Position in the driver-camera frame, metres.
    pub position_m: Point3<f64>,
    /// Isotropic 1-σ uncertainty of the position from calibration, metres, if known.
    pub sigma_m: Option<f64>,
    /// Its group in Table I, if the file declares one (`table_group`).
    pub table_group: Option<TableGroup>,
}

/// All markers of a car, by id.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerSet {
    markers: BTreeMap<u32, Marker>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile<'a> {
    schema: Option<String>,
    frame: String,
    #[serde(borrow)]
    markers: RawArray<'a>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerJson {
    id: u32,
    name: String,
    group: MarkerGroup,
    position_m: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    sigma_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    table_group: Option<TableGroup>,
}

#[derive(Serialize)]
struct FileOut<'a> {
    schema: &'a str,
    frame: &'a str,
    markers: Vec<MarkerJson>,
}

impl MarkerSet {
    /// Builds a set, rejecting duplicate ids.
    pub fn new(markers: impl IntoIterator<Item = Marker>) -> Result<Self, u32> {
        let mut map = BTreeMap::new();
        for m in markers {
            let id = m.id;
            if map.insert(id, m).is_some() {
                return Err(id);
            }
        }
        Ok(Self { markers: map })
    }

    /// The marker with this id.
    pub fn get(&self, id: u32) -> Option<&Marker> {
        self.markers.get(&id)
    }

    /// True when a marker has this id.
    pub fn contains(&self, id: u32) -> bool {
        self.markers.contains_key(&id)
    }

    /// The markers in increasing id order.
    pub fn iter(&self) -> impl Iterator<Item = &Marker> {
        self.markers.values()
    }

    /// Number of markers.
    pub fn len(&self) -> usize {
        self.markers.len()
    }

    /// True when there are no markers.
    pub fn is_empty(&self) -> bool {
        self.markers.is_empty()
    }

    /// Reads and validates a markers file.
    pub fn read(path: &Path) -> Result<Self, FormatError> {
        let text = read_text(path)?;
        Self::parse(path, &text)
    }

    /// Parses and validates markers JSON text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, FormatError> {
        let doc = JsonDoc { path, text };
        let raw: RawFile<'_> = doc.parse(text, "")?;
        doc.check_schema(raw.schema.as_deref(), MARKERS_SCHEMA)?;
        if raw.frame != "driver_camera" {
            return Err(doc.invalid(
                text,
                "frame",
                format!(
                    "{:?}: marker positions must be in the \"driver_camera\" frame",
                    raw.frame
                ),
            ));
        }
        if raw.markers.is_empty() {
            return Err(doc.invalid(text, "markers", "the file has no markers"));
        }
        let mut markers: BTreeMap<u32, (Marker, usize)> = BTreeMap::new();
        for (i, element) in raw.markers.iter().enumerate() {
            let slice = element.get();
            let pointer = format!("markers[{i}]");
            let m: MarkerJson = doc.parse(slice, &pointer)?;
            if m.id == 0 {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.id"),
                    "ids start at 1 (0 is not a marker id)",
                ));
            }
            for v in m.position_m {
                finite(&doc, slice, &format!("{pointer}.position_m"), v)?;
            }
            if let Some(s) = m.sigma_m
                && !(s.is_finite() && s >= 0.0)
            {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.sigma_m"),
                    format!("{s} is not a finite, non-negative length"),
                ));
            }
            if m.name.trim().is_empty() {
                return Err(doc.invalid(slice, format!("{pointer}.name"), "name is empty"));
            }
            if let Some((_, first)) = markers.get(&m.id) {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.id"),
                    format!("duplicate marker id {} (first at markers[{first}])", m.id),
                ));
            }
            let marker = Marker {
                id: m.id,
                name: m.name,
                group: m.group,
                position_m: Point3::from(m.position_m),
                sigma_m: m.sigma_m,
                table_group: m.table_group,
            };
            markers.insert(marker.id, (marker, i));
        }
        Ok(Self {
            markers: markers.into_iter().map(|(id, (m, _))| (id, m)).collect(),
        })
    }

    /// The file's JSON text.
    pub fn to_json(&self) -> String {
        let out = FileOut {
            schema: MARKERS_SCHEMA,
            frame: "driver_camera",
            markers: self
                .iter()
                .map(|m| MarkerJson {
                    id: m.id,
                    name: m.name.clone(),
                    group: m.group,
                    position_m: m.position_m.coords.into(),
                    sigma_m: m.sigma_m,
                    table_group: m.table_group,
                })
                .collect(),
        };
        let mut text = serde_json::to_string_pretty(&out).expect("markers serialize");
        text.push('\n');
        text
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<(), FormatError> {
        atomic::write_text_atomic(path, &self.to_json())
    }
}
