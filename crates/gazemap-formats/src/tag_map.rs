//! The tag map (`gazemap.tag_map/1`): which AprilTag marks which gaze target, for
//! `gazemap calibrate markers`. Each marker's position is its tag's centre; every other tag seen
//! in the photos is a helper. Schema and example: `docs/formats.md`,
//! `examples/calibration/tag_map.json`.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::headband::check_family_and_size;
use crate::json::{JsonDoc, RawArray, read_text};
use crate::markers::{MarkerGroup, TableGroup};
use crate::{FormatError, atomic};

/// The schema tag of a tag map.
pub const TAG_MAP_SCHEMA: &str = "gazemap.tag_map/1";

/// A marker of the tag map: the gaze target's id, name and group (as in `gazemap.markers/1`)
/// and the id of the tag that marks it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagMapMarker {
    /// Marker id (≥ 1, unique).
    pub id: u32,
    /// The tag's id in the family (unique among markers).
    pub tag_id: u32,
    /// Human-readable name.
    pub name: String,
    /// Where in the car it is.
    pub group: MarkerGroup,
    /// Its group in Table I, if the tag map declares one (copied to the markers file's
    /// `table_group`).
    pub table_group: Option<TableGroup>,
}

/// A tag map.
#[derive(Debug, Clone, PartialEq)]
pub struct TagMap {
    /// AprilTag family name (`tag36h11`).
    pub tag_family: String,
    /// Edge of a tag's black border, metres, for tags not in `tag_sizes_m`.
    pub tag_size_m: f64,
    /// The markers, in file order.
    pub markers: Vec<TagMapMarker>,
    /// Sizes of single tags (helpers printed larger, say), metres.
    pub tag_sizes_m: BTreeMap<u32, f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile<'a> {
    schema: Option<String>,
    tag_family: String,
    tag_size_m: f64,
    #[serde(borrow)]
    markers: RawArray<'a>,
    #[serde(default)]
    tag_sizes_m: BTreeMap<String, f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerJson {
    id: u32,
    tag_id: u32,
    name: String,
    group: MarkerGroup,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    table_group: Option<TableGroup>,
}

#[derive(Serialize)]
struct FileOut<'a> {
    schema: &'a str,
    tag_family: &'a str,
    tag_size_m: f64,
    markers: Vec<MarkerJson>,
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    tag_sizes_m: BTreeMap<String, f64>,
}

impl TagMap {
    /// The size of a tag, metres.
    pub fn size_of(&self, tag_id: u32) -> f64 {
        self.tag_sizes_m
            .get(&tag_id)
            .copied()
            .unwrap_or(self.tag_size_m)
    }

    /// The marker a tag marks, if any.
    pub fn marker_of_tag(&self, tag_id: u32) -> Option<&TagMapMarker> {
        self.markers.iter().find(|m| m.tag_id == tag_id)
    }

    /// Reads and validates a tag map.
    pub fn read(path: &Path) -> Result<Self, FormatError> {
        let text = read_text(path)?;
        Self::parse(path, &text)
    }

    /// Parses and validates tag-map JSON text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, FormatError> {
        let doc = JsonDoc { path, text };
        let raw: RawFile<'_> = doc.parse(text, "")?;
        doc.check_schema(raw.schema.as_deref(), TAG_MAP_SCHEMA)?;
        let ncodes = check_family_and_size(&doc, text, &raw.tag_family, raw.tag_size_m)?;
        if raw.markers.is_empty() {
            return Err(doc.invalid(text, "markers", "the tag map has no markers"));
        }
        let mut markers = Vec::new();
        let mut ids: BTreeMap<u32, usize> = BTreeMap::new();
        let mut tag_ids: BTreeMap<u32, usize> = BTreeMap::new();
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
            if let Some(first) = ids.insert(m.id, i) {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.id"),
                    format!("duplicate marker id {} (first at markers[{first}])", m.id),
                ));
            }
            if m.tag_id >= ncodes {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.tag_id"),
                    format!(
                        "tag id {} does not exist in {} (0..{})",
                        m.tag_id,
                        raw.tag_family,
                        ncodes - 1
                    ),
                ));
            }
            if let Some(first) = tag_ids.insert(m.tag_id, i) {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.tag_id"),
                    format!(
                        "duplicate tag id {} (first at markers[{first}]): one tag marks one marker",
                        m.tag_id
                    ),
                ));
            }
            if m.name.trim().is_empty() {
                return Err(doc.invalid(slice, format!("{pointer}.name"), "name is empty"));
            }
            markers.push(TagMapMarker {
                id: m.id,
                tag_id: m.tag_id,
                name: m.name,
                group: m.group,
                table_group: m.table_group,
            });
        }
        let mut tag_sizes_m = BTreeMap::new();
        for (key, size) in &raw.tag_sizes_m {
            let pointer = format!("tag_sizes_m.{key:?}");
            let id: u32 = key.parse().map_err(|_| {
                doc.invalid(
                    text,
                    pointer.clone(),
                    format!("{key:?} is not a tag id (keys are tag ids, like \"200\")"),
                )
            })?;
            if id >= ncodes {
                return Err(doc.invalid(
                    text,
                    pointer,
                    format!(
                        "tag id {id} does not exist in {} (0..{})",
                        raw.tag_family,
                        ncodes - 1
                    ),
                ));
            }
            if !(size.is_finite() && *size > 0.0) {
                return Err(doc.invalid(
                    text,
                    pointer,
                    format!("{size} must be a finite, positive length"),
                ));
            }
            tag_sizes_m.insert(id, *size);
        }
        Ok(Self {
            tag_family: raw.tag_family,
            tag_size_m: raw.tag_size_m,
            markers,
            tag_sizes_m,
        })
    }

    /// The file's JSON text.
    pub fn to_json(&self) -> String {
        let out = FileOut {
            schema: TAG_MAP_SCHEMA,
            tag_family: &self.tag_family,
            tag_size_m: self.tag_size_m,
            markers: self
                .markers
                .iter()
                .map(|m| MarkerJson {
                    id: m.id,
                    tag_id: m.tag_id,
                    name: m.name.clone(),
                    group: m.group,
                    table_group: m.table_group,
                })
                .collect(),
            tag_sizes_m: self
                .tag_sizes_m
                .iter()
                .map(|(k, v)| (k.to_string(), *v))
                .collect(),
        };
        let mut text = serde_json::to_string_pretty(&out).expect("tag map serializes");
        text.push('\n');
        text
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<(), FormatError> {
        atomic::write_text_atomic(path, &self.to_json())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{ "schema": "gazemap.tag_map/1", "tag_family": "tag36h11", "tag_size_m": 0.05,
  "markers": [
    { "id": 1, "tag_id": 101, "name": "windshield, top row, 1st from left", "group": "windshield" },
    { "id": 2, "tag_id": 102, "name": "windshield, top row, 2nd from left", "group": "windshield",
      "table_group": "right_windshield" }
  ],
  "tag_sizes_m": { "200": 0.08 } }"#;

    #[test]
    fn a_tag_map_round_trips() {
        let map = TagMap::parse(Path::new("m.json"), GOOD).unwrap();
        assert_eq!(map.markers.len(), 2);
        assert_eq!(map.size_of(200), 0.08);
        assert_eq!(map.size_of(101), 0.05);
        assert_eq!(map.marker_of_tag(102).unwrap().id, 2);
        assert_eq!(map.markers[0].table_group, None);
        assert_eq!(
            map.markers[1].table_group,
            Some(TableGroup::RightWindshield)
        );
        let again = TagMap::parse(Path::new("m.json"), &map.to_json()).unwrap();
        assert_eq!(again, map);
    }

    #[test]
    fn bad_tag_maps_are_located_errors() {
        let cases = [
            (
                GOOD.replace("tag36h11", "tag25h9"),
                "unknown tag family \"tag25h9\"",
            ),
            (
                GOOD.replace("\"tag_id\": 102", "\"tag_id\": 101"),
                "markers[1].tag_id: duplicate tag id 101",
            ),
            (
                GOOD.replace("\"id\": 2,", "\"id\": 1,"),
                "markers[1].id: duplicate marker id 1",
            ),
            (
                GOOD.replace("\"tag_id\": 102", "\"tag_id\": 600"),
                "does not exist in tag36h11",
            ),
            (GOOD.replace("\"200\": 0.08", "\"200\": -1"), "positive"),
            (GOOD.replace("\"200\"", "\"big\""), "not a tag id"),
            (GOOD.replace("tag_map/1", "tag_map/2"), "schema is"),
            (GOOD.replace("right_windshield", "roof"), "unknown variant"),
        ];
        for (text, expected) in cases {
            let err = TagMap::parse(Path::new("m.json"), &text).unwrap_err();
            assert!(err.is_bad_input());
            let message = err.to_string();
            assert!(message.contains(expected), "{message}");
            assert!(message.starts_with("m.json"), "{message}");
        }
        // The duplicate is located at its line.
        let err = TagMap::parse(
            Path::new("m.json"),
            &GOOD.replace("\"tag_id\": 102", "\"tag_id\": 101"),
        )
        .unwrap_err();
        assert!(err.to_string().starts_with("m.json:4:"), "{err}");
    }
}
