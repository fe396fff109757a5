//! The simulated car: the vehicle frame (a frame of the simulator only), the driver camera's
//! mounting (`camera_from_vehicle`) and the markers, expressed in the driver-camera frame as the
//! markers file of a real recording.

use gazemap_formats::{Marker, MarkerSet};
use gazemap_geometry::{DriverCamera, Frame, Transform};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use crate::StudyError;
use crate::simulator::config::CarConfig;

/// The vehicle frame `V` of the simulator: x forward, y to the driver's left, z up; origin at
/// the nominal head origin (the forehead tag of the average driver looking at the road).
///
/// The model (`docs/conventions.md`) has no vehicle frame; the simulator needs one to state
/// physical facts (gravity is −z, the neck turns about z, the road is ahead along +x). Nothing
/// the simulator writes is in this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vehicle {}
impl Frame for Vehicle {
    const NAME: &'static str = "vehicle";
}

/// Marker positions are written rounded to 1 µm (this many per metre): far below calibration
/// accuracy, and it keeps the markers file readable. The simulator uses the rounded positions,
/// so what it simulates is exactly what the file says.
const MARKER_POSITION_STEPS_PER_M: f64 = 1e6;

/// The car of a study.
#[derive(Debug, Clone)]
pub struct Car {
    camera_from_vehicle: Transform<DriverCamera, Vehicle>,
    markers: MarkerSet,
}

impl Car {
    /// Builds the car of a (checked) configuration.
    pub fn new(config: &CarConfig) -> Result<Self, StudyError> {
        let camera_from_vehicle = look_at(
            Point3::from(config.camera_position_vehicle_m),
            Point3::from(config.camera_look_at_vehicle_m),
        );
        let markers = config.markers.iter().map(|m| {
            let p = camera_from_vehicle.transform_point(&Point3::from(m.position_vehicle_m));
            Marker {
                id: m.id,
                name: m.name.clone(),
                group: m.group,
                position_m: p.map(|v| {
                    let r = (v * MARKER_POSITION_STEPS_PER_M).round() / MARKER_POSITION_STEPS_PER_M;
                    // Normalize −0 so the file never shows "-0.0".
                    if r == 0.0 { 0.0 } else { r }
                }),
                sigma_m: Some(config.marker_sigma_m),
                table_group: None,
            }
        });
        let markers = MarkerSet::new(markers).map_err(|id| StudyError::InvalidConfig {
            key: "car.markers".to_owned(),
            value: id.to_string(),
            reason: "duplicate marker id".to_owned(),
        })?;
        Ok(Self {
            camera_from_vehicle,
            markers,
        })
    }

    /// The driver camera's pose: maps vehicle coordinates to driver-camera coordinates.
    pub fn camera_from_vehicle(&self) -> Transform<DriverCamera, Vehicle> {
        self.camera_from_vehicle
    }

    /// The markers, in the driver-camera frame (the markers file).
    pub fn markers(&self) -> &MarkerSet {
        &self.markers
    }

    /// A marker's position in the vehicle frame (from its rounded camera-frame position).
    pub fn marker_in_vehicle(&self, id: u32) -> Option<Point3<f64>> {
        let m = self.markers.get(id)?;
        Some(
            self.camera_from_vehicle
                .inverse_transform_point(&m.position_m),
        )
    }
}

/// The pose of a camera at `eye` whose optical axis (+z) goes through `target`, with its image
/// x axis horizontal (perpendicular to the vehicle's z) and image y pointing downwards.
fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Transform<DriverCamera, Vehicle> {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    // Rows of camera_from_vehicle's rotation are the camera axes in vehicle coordinates.
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]));
    let translation = -(rotation * eye.coords);
    Transform::from_rotation_translation(rotation, translation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    #[test]
    fn the_camera_looks_at_the_head_and_keeps_the_image_upright() {
        let car = Car::new(&Config::default().car).unwrap();
        let c = car.camera_from_vehicle();
        // The nominal head (vehicle origin) is on the optical axis, in front of the lens.
        let head = c.transform_point(&Point3::origin());
        assert!(
            head.x.abs() < 1e-12 && head.y.abs() < 1e-12 && head.z > 0.5,
            "{head:?}"
        );
        // The driver's left (+y of the vehicle) is image right (+x of the camera).
        let left = c.transform_vector(&Vector3::y());
        assert!(left.x > 0.9, "{left:?}");
        // Up in the car is up in the image (−y of the camera), and image x is horizontal.
        let up = c.transform_vector(&Vector3::z());
        assert!(up.y < -0.9 && up.x.abs() < 1e-12, "{up:?}");
        // The camera is at its configured place.
        let cam = c.inverse_transform_point(&Point3::origin());
        assert!((cam - Point3::new(0.72, -0.30, 0.22)).norm() < 1e-12);
    }

    #[test]
    fn marker_positions_are_the_configured_ones_to_a_micrometre() {
        let config = Config::default().car;
        let car = Car::new(&config).unwrap();
        assert_eq!(car.markers().len(), 21);
        for m in &config.markers {
            let back = car.marker_in_vehicle(m.id).unwrap();
            assert!(
                (back - Point3::from(m.position_vehicle_m)).norm() < 1e-6,
                "marker {}: {back:?} vs {:?}",
                m.id,
                m.position_vehicle_m
            );
        }
    }
}
