//! The headband file (`gazemap.headband/1`): the tag family and size, and each tag's fixed pose
//! on the head, `head_from_tag`. The head frame is the central tag's frame, so the central tag's
//! pose is the identity (`docs/conventions.md`, *Head frame*).

use std::collections::BTreeMap;
use std::path::Path;

use gazemap_geometry::{Head, Tag, Transform};
use serde::{Deserialize, Serialize};

use crate::json::{JsonDoc, RawArray, read_text};
use crate::pose_json::PoseJson;
use crate::{FormatError, atomic};

/// The schema tag of a headband file.
pub const HEADBAND_SCHEMA: &str = "gazemap.headband/1";

/// How far from the identity the central tag's pose may be: 1 µm and 1 µrad (rounding only).
const CENTRAL_TAG_TOLERANCE: f64 = 1e-6;

/// Tag families gazemap reads, with their number of codes.
pub(crate) const FAMILIES: &[(&str, u32)] = &[("tag36h11", 587)];

/// Checks a tag family name (returning its number of codes) and a tag size: the two keys a
/// headband file and a tag map share. `text` is the whole document, for the error's location.
pub(crate) fn check_family_and_size(
    doc: &JsonDoc<'_>,
    text: &str,
    tag_family: &str,
    tag_size_m: f64,
) -> Result<u32, FormatError> {
    let Some(&(_, ncodes)) = FAMILIES.iter().find(|(name, _)| *name == tag_family) else {
        let known: Vec<_> = FAMILIES.iter().map(|(n, _)| *n).collect();
        return Err(doc.invalid(
            text,
            "tag_family",
            format!(
                "unknown tag family {tag_family:?} (known: {})",
                known.join(", ")
            ),
        ));
    };
    if !(tag_size_m.is_finite() && tag_size_m > 0.0) {
        return Err(doc.invalid(
            text,
            "tag_size_m",
            format!("{tag_size_m} must be a finite, positive length"),
        ));
    }
    Ok(ncodes)
}

/// A headband: tag family, tag size and the tags' poses on the head.
#[derive(Debug, Clone, PartialEq)]
pub struct Headband {
    /// AprilTag family name (`tag36h11`).
    pub tag_family: String,
    /// Edge length of a tag's black border, metres.
    pub tag_size_m: f64,
    /// Id of the central tag, whose frame is the head frame.
    pub central_tag_id: u32,
    /// Each tag's pose in the head frame, by tag id.
    pub tags: BTreeMap<u32, Transform<Head, Tag>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile<'a> {
    schema: Option<String>,
    tag_family: String,
    tag_size_m: f64,
    central_tag_id: u32,
    #[serde(borrow)]
    tags: RawArray<'a>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TagJson {
    id: u32,
    head_from_tag: PoseJson,
}

#[derive(Serialize)]
struct FileOut<'a> {
    schema: &'a str,
    tag_family: &'a str,
    tag_size_m: f64,
    central_tag_id: u32,
    tags: Vec<TagJson>,
}

impl Headband {
    /// Reads and validates a headband file.
    pub fn read(path: &Path) -> Result<Self, FormatError> {
        let text = read_text(path)?;
        Self::parse(path, &text)
    }

    /// Parses and validates headband JSON text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, FormatError> {
        let doc = JsonDoc { path, text };
        let raw: RawFile<'_> = doc.parse(text, "")?;
        doc.check_schema(raw.schema.as_deref(), HEADBAND_SCHEMA)?;
        let ncodes = check_family_and_size(&doc, text, &raw.tag_family, raw.tag_size_m)?;
        let mut tags = BTreeMap::new();
        let mut first_index = BTreeMap::new();
        for (i, element) in raw.tags.iter().enumerate() {
            let slice = element.get();
            let pointer = format!("tags[{i}]");
            let t: TagJson = doc.parse(slice, &pointer)?;
            if t.id >= ncodes {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.id"),
                    format!(
                        "tag id {} does not exist in {} (0..{})",
                        t.id,
                        raw.tag_family,
                        ncodes - 1
                    ),
                ));
            }
            if let Some(first) = first_index.insert(t.id, i) {
                return Err(doc.invalid(
                    slice,
                    format!("{pointer}.id"),
                    format!("duplicate tag id {} (first at tags[{first}])", t.id),
                ));
            }
            let head_from_tag =
                t.head_from_tag
                    .to_transform(&doc, slice, &format!("{pointer}.head_from_tag"))?;
            if t.id == raw.central_tag_id {
                let offset = head_from_tag.translation().norm();
                let angle = head_from_tag.rotation().angle();
                if offset > CENTRAL_TAG_TOLERANCE || angle > CENTRAL_TAG_TOLERANCE {
                    return Err(doc.invalid(
                        slice,
                        format!("{pointer}.head_from_tag"),
                        format!(
                            "the central tag defines the head frame, so its pose must be the identity \
                             (found {offset:.3e} m, {angle:.3e} rad away)"
                        ),
                    ));
                }
            }
            tags.insert(t.id, head_from_tag);
        }
        if !tags.contains_key(&raw.central_tag_id) {
            return Err(doc.invalid(
                text,
                "central_tag_id",
                format!("central tag {} is not among the tags", raw.central_tag_id),
            ));
        }
        Ok(Self {
            tag_family: raw.tag_family,
            tag_size_m: raw.tag_size_m,
            central_tag_id: raw.central_tag_id,
            tags,
        })
    }

    /// The file's JSON text.
    pub fn to_json(&self) -> String {
        let out = FileOut {
            schema: HEADBAND_SCHEMA,
            tag_family: &self.tag_family,
            tag_size_m: self.tag_size_m,
            central_tag_id: self.central_tag_id,
            tags: self
                .tags
                .iter()
                .map(|(&id, t)| TagJson {
                    id,
                    head_from_tag: PoseJson::from_transform(t),
                })
                .collect(),
        };
        let mut text = serde_json::to_string_pretty(&out).expect("headband serializes");
        text.push('\n');
        text
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<(), FormatError> {
        atomic::write_text_atomic(path, &self.to_json())
    }
}
