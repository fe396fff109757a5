//! File formats of gazemap: the head-pose frames CSV, and the markers, camera and headband JSON
//! files. Readers validate everything and report the file, line, column and offending value of
//! each problem; writers write atomically (temporary file, then rename). Schemas are documented
//! in `docs/formats.md`, with an example of each under `examples/`.
//!
//! # Overview
//!
//! - [`FramesReader`] streams [`FrameRecord`]s from a CSV; a malformed record comes out as an
//!   error and the stream goes on. [`read_frames`] collects a whole file.
//! - [`MarkerSet`], [`CameraFile`], [`Headband`], [`TagMap`]: `read` / `parse` / `write`.
//! - [`import`]: readers of other trackers' head poses (OpenFace, MediaPipe, a declared
//!   generic convention) into frames; [`read_labels`] / [`write_labels`] for the labels of a
//!   video.
//! - [`check_file`] recognises any of them and validates it (`gazemap formats check`).
//! - [`write_atomic`] for any other output (the rules of how outputs are written are in its
//!   module); [`check_output`] before a command overwrites one of its inputs.
//!
//! ```
//! use gazemap_formats::{FramesReader, FormatError};
//! use std::path::Path;
//!
//! let csv = "driver,phase,frame,time_s,target,x_m,y_m,z_m,pitch_deg,yaw_deg,roll_deg,tags_used,residual_deg,missing\n\
//!            d01,parked,0,0.0,5,0.05,0.1,0.7,-2.0,10.0,1.0,9,0.4,0\n\
//!            d01,parked,1,0.033,5,0.05,0.1,NaN,-2.0,10.0,1.0,9,0.4,0\n\
//!            d01,parked,2,0.067,,,,,,,,0,,1\n";
//! let records: Vec<_> = FramesReader::from_reader(Path::new("drive.csv"), csv.as_bytes())?.collect();
//! assert!(records[0].as_ref().unwrap().pose.is_some());
//! // The NaN is reported with file, line and column, and reading goes on.
//! let err = records[1].as_ref().unwrap_err().to_string();
//! assert!(err.starts_with("drive.csv:3: column \"z_m\""), "{err}");
//! assert!(records[2].as_ref().unwrap().is_missing());
//! # Ok::<(), FormatError>(())
//! ```

mod atomic;
mod camera;
mod check;
mod error;
mod frames;
mod headband;
pub mod import;
mod json;
mod labels;
mod markers;
mod pose_json;
mod table;
mod tag_map;
mod truth;
mod zones;

pub use atomic::{
    check_output, remove_temporary_files, write_atomic, write_atomic_with, write_bytes_atomic,
    write_error, write_text_atomic, write_together,
};
pub use camera::{CAMERA_SCHEMA, CameraFile};
pub use check::{CheckedFile, check_file};
pub use error::{FormatError, Location};
pub use frames::{
    CALIBRATION_COLUMN, FRAME_COLUMNS, FrameRecord, FramesFile, FramesReader, FramesWriter, Phase,
    read_frames, write_frames,
};
pub use headband::{HEADBAND_SCHEMA, Headband};
pub use json::{create_output_dir, open_input, read_bytes, read_text};
pub use labels::{
    JoinCounts, LABEL_COLUMNS, Label, LabelJoin, LabelsFile, MeasuredPose, labelled_frames,
    read_labels, read_labels_from, write_labels,
};
pub use markers::{MARKERS_SCHEMA, Marker, MarkerGroup, MarkerSet, TableGroup};
pub use table::{NumericTable, numeric_columns_from_reader, read_numeric_columns};
pub use tag_map::{TAG_MAP_SCHEMA, TagMap, TagMapMarker};
pub use truth::{
    GlanceKind, TRUTH_FRAME_COLUMNS, TRUTH_FRAME_OPTIONAL, TruthFile, TruthFrame, TruthGlance,
    read_truth_frames, read_truth_frames_from, read_truth_glances, read_truth_glances_from,
    truth_frames_csv, truth_glances_jsonl,
};
pub use zones::{ZONES_SCHEMA, ZoneRole, ZoneSpec, ZonesFile};
