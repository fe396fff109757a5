//! Gaze targets: θ and φ of the unit vector from the head position to the marker
//! (`docs/conventions.md`, *Gaze angles*), for every labelled frame.
//!
//! The head position is the **measured** one, the translation of the frame's
//! `camera_from_head` (the headband's central tag), because that is all a recording has; the
//! true gaze starts at the eyes, a few centimetres away, and that offset is part of what the
//! model learns. Frames without a head pose have no target. (With the normalization of
//! Sec. V-B the marker positions can also be mapped; see [`crate::normalize`].)

use gazemap_formats::{FrameRecord, Marker, MarkerSet, Phase};
use gazemap_geometry::{GazeAngles, HeadPose};
use nalgebra::Point3;

use crate::StudyError;

/// The gaze target of one labelled frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// The marker.
    pub marker: u32,
    /// The measured head pose.
    pub pose: HeadPose,
    /// θ, φ from the measured head position to the marker, radians.
    pub gaze: GazeAngles,
}

/// θ, φ of the direction from `head_position` to `marker_position` (both in the driver-camera
/// frame).
pub fn gaze_target(
    head_position: &Point3<f64>,
    marker_position: &Point3<f64>,
) -> Result<GazeAngles, StudyError> {
    GazeAngles::between(head_position, marker_position).map_err(|source| StudyError::Geometry {
        context: format!(
            "gaze target from the head at {:?} to a marker at {:?}",
            head_position.coords.as_slice(),
            marker_position.coords.as_slice()
        ),
        source,
    })
}

/// The marker and head pose of a labelled frame that has a pose; `None` for an unlabelled or
/// missing frame; an error for a target that is not in `markers`.
pub(crate) fn labelled<'m>(
    r: &FrameRecord,
    markers: &'m MarkerSet,
) -> Result<Option<(u32, &'m Marker, HeadPose)>, StudyError> {
    let Some(marker) = r.target else {
        return Ok(None);
    };
    let m = markers
        .get(marker)
        .ok_or_else(|| StudyError::UnknownMarker {
            driver: r.driver.clone(),
            phase: r.phase,
            frame: r.frame,
            marker,
        })?;
    Ok(r.pose.map(|pose| (marker, m, pose)))
}

/// The targets of every labelled frame that has a head pose, in input order. A target id that
/// is not in `markers` is an error.
pub fn labelled_targets<'a>(
    records: impl IntoIterator<Item = &'a FrameRecord>,
    markers: &MarkerSet,
) -> Result<Vec<Target>, StudyError> {
    let mut out = Vec::new();
    for r in records {
        let Some((marker, m, pose)) = labelled(r, markers)? else {
            continue;
        };
        out.push(Target {
            driver: r.driver.clone(),
            phase: r.phase,
            frame: r.frame,
            marker,
            pose,
            gaze: gaze_target(&Point3::from(pose.position_m), &m.position_m)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_formats::{Marker, MarkerGroup};
    use gazemap_geometry::EulerAngles;
    use nalgebra::Vector3;

    fn record(target: Option<u32>, pose: Option<HeadPose>) -> FrameRecord {
        FrameRecord {
            driver: "d01".into(),
            phase: Phase::Parked,
            frame: 3,
            time_s: 0.1,
            target,
            pose,
            tags_used: 5,
            residual: None,
            calibration: false,
        }
    }

    #[test]
    fn targets_follow_the_written_convention() {
        // Head at (0, 0, 0.8); a marker 0.5 m to the driver's right (−x), 0.2 m down (+y) and
        // 0.8 m forward (−z). Reference degrees from Python's math module:
        // degrees(atan2(0.5, 0.8)) = 32.005383208083494,
        // degrees(asin(0.2 / sqrt(0.5² + 0.2² + 0.8²))) = 11.969463124607309.
        let markers = MarkerSet::new([Marker {
            id: 7,
            name: "m".into(),
            group: MarkerGroup::Windshield,
            position_m: Point3::new(-0.5, 0.2, 0.0),
            sigma_m: None,
            table_group: None,
        }])
        .unwrap();
        let pose = HeadPose::new(Vector3::new(0.0, 0.0, 0.8), EulerAngles::default());
        let records = [
            record(Some(7), Some(pose)),
            record(None, Some(pose)),
            record(Some(7), None),
        ];
        let t = labelled_targets(&records, &markers).unwrap();
        assert_eq!(t.len(), 1, "only labelled frames with a pose have targets");
        let d = Vector3::new(-0.5f64, 0.2, -0.8);
        let theta = 0.5f64.atan2(0.8);
        let phi = (0.2 / d.norm()).asin();
        assert!((t[0].gaze.theta - theta).abs() < 1e-15);
        assert!((t[0].gaze.phi - phi).abs() < 1e-15);
        assert!((t[0].gaze.theta.to_degrees() - 32.005_383_208_083_494).abs() < 1e-12);
        assert!((t[0].gaze.phi.to_degrees() - 11.969_463_124_607_309).abs() < 1e-12);
    }

    #[test]
    fn an_unknown_marker_is_an_error_with_the_frame() {
        let markers = MarkerSet::new([]).unwrap();
        let pose = HeadPose::default();
        let err = labelled_targets(&[record(Some(4), Some(pose))], &markers).unwrap_err();
        assert!(
            matches!(
                err,
                StudyError::UnknownMarker {
                    marker: 4,
                    frame: 3,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("d01"));
    }
}
