//! The scene camera, the camera whose image a map is drawn in (the road camera, the driver
//! camera, a photo's camera, or the virtual cabin camera behind the driver), and its per-pixel
//! ray table.
//!
//! A [`SceneCamera`] is a [`PinholeCamera`] (intrinsics, Brown–Conrady distortion) with its
//! mounting pose `driver_camera_from_camera`. Its [`RayTable`] holds, for the centre
//! `(i + 0.5, j + 0.5)` of every pixel, the unit direction of the pixel's ray in the
//! driver-camera frame C and the solid angle the pixel subtends at the camera,
//!
//! ```text
//! Ω_pixel = 1 / (fx · fy · |det J_d(x, y)|) · (1 + x² + y²)^(−3/2)
//! ```
//!
//! with `(x, y)` the undistorted normalized coordinates of the pixel centre and `J_d` the
//! Jacobian of the distortion (a pixel is `1/(fx fy)` of distorted normalized area, `1/|det J_d|`
//! of undistorted area on the plane `z = 1`, seen at distance `r = √(1 + x² + y²)` under the
//! obliquity `cos = 1/r`). Pixels the lens model cannot produce (beyond the radius where the
//! distortion folds back) have no ray: their solid angle is 0 and their direction NaN. The
//! table is computed once per camera and shared by every frame.

use gazemap_geometry::{Camera, DriverCamera, PinholeCamera, Transform};
use nalgebra::{Point2, Point3, Vector3};

/// A camera whose image a map is drawn in.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneCamera {
    /// A name for messages ("road", "cabin").
    pub name: String,
    /// Intrinsics and distortion.
    pub camera: PinholeCamera,
    /// The camera's pose in the driver-camera frame.
    pub driver_camera_from_camera: Transform<DriverCamera, Camera>,
}

impl SceneCamera {
    /// A scene camera.
    pub fn new(
        name: impl Into<String>,
        camera: PinholeCamera,
        driver_camera_from_camera: Transform<DriverCamera, Camera>,
    ) -> Self {
        Self {
            name: name.into(),
            camera,
            driver_camera_from_camera,
        }
    }

    /// Image width and height, pixels.
    pub fn size(&self) -> (u32, u32) {
        let s = self.camera.image_size();
        (s.width, s.height)
    }

    /// The camera's optical centre, in C.
    pub fn origin(&self) -> Point3<f64> {
        Point3::from(self.driver_camera_from_camera.translation())
    }

    /// The pixel of a point given in C, or `None` when it is behind the camera or beyond the
    /// lens model (see [`PinholeCamera::project`]); the pixel may lie outside the image.
    pub fn project(&self, point_in_driver_camera: &Point3<f64>) -> Option<Point2<f64>> {
        let p = self
            .driver_camera_from_camera
            .inverse_transform_point(point_in_driver_camera);
        self.camera.project(&p)
    }

    /// A direction of the camera's own frame, in C.
    pub fn direction_in_driver_camera(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.driver_camera_from_camera.transform_vector(v)
    }
}

/// Per-pixel rays of a scene camera (see the module documentation), row-major.
#[derive(Debug, Clone)]
pub struct RayTable {
    width: usize,
    height: usize,
    origin: Point3<f64>,
    /// Unit directions in C, `[x, y, z]` per pixel (NaN for pixels without a ray).
    dirs: Vec<[f64; 3]>,
    /// Solid angle of each pixel at the camera, steradians (0 without a ray).
    omega: Vec<f64>,
}

impl RayTable {
    /// The table of a camera.
    pub fn new(scene: &SceneCamera) -> Self {
        let (w, h) = scene.size();
        let (width, height) = (w as usize, h as usize);
        let k = scene.camera.intrinsics();
        let distortion = scene.camera.distortion();
        let mut dirs = Vec::with_capacity(width * height);
        let mut omega = Vec::with_capacity(width * height);
        for j in 0..height {
            for i in 0..width {
                let pixel = Point2::new(i as f64 + 0.5, j as f64 + 0.5);
                match scene.camera.unproject(&pixel) {
                    Ok(d) => {
                        let (x, y) = (d.x / d.z, d.y / d.z);
                        let det = distortion.jacobian(&Point2::new(x, y)).determinant().abs();
                        let r2 = 1.0 + x * x + y * y;
                        omega.push(1.0 / (k.fx * k.fy * det * r2 * r2.sqrt()));
                        let c = scene.direction_in_driver_camera(&d.into_inner());
                        dirs.push([c.x, c.y, c.z]);
                    }
                    Err(_) => {
                        omega.push(0.0);
                        dirs.push([f64::NAN; 3]);
                    }
                }
            }
        }
        Self {
            width,
            height,
            origin: scene.origin(),
            dirs,
            omega,
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The camera's optical centre in C (every ray starts there).
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    /// The ray direction of pixel `(i, j)` in C (NaN without a ray).
    #[inline]
    pub fn direction(&self, i: usize, j: usize) -> Vector3<f64> {
        let d = self.dirs[j * self.width + i];
        Vector3::new(d[0], d[1], d[2])
    }

    /// The solid angle of pixel `(i, j)` at the camera, steradians.
    #[inline]
    pub fn solid_angle(&self, i: usize, j: usize) -> f64 {
        self.omega[j * self.width + i]
    }

    /// The solid angle of the whole image at the camera, steradians.
    pub fn total_solid_angle(&self) -> f64 {
        self.omega.iter().sum()
    }
}

/// A virtual camera behind the driver's head looking forward (the schematic cabin view):
/// `back_m` behind and `up_m` above the head, its optical axis along `forward` pitched down by
/// `pitch_down` radians, its `+y` axis towards `down` (gravity), pinhole without distortion,
/// `width × height` pixels with focal length `focal_px`. `forward` and `down` are directions of
/// C (e.g. the road camera's `+z` and `+y` axes).
pub fn camera_behind_head(
    head: &Point3<f64>,
    forward: &Vector3<f64>,
    down: &Vector3<f64>,
    geometry: CabinGeometry,
) -> Result<SceneCamera, gazemap_geometry::GeometryError> {
    let f = forward.normalize();
    let g = (down - down.dot(&f) * f).normalize();
    let (s, c) = geometry.pitch_down.sin_cos();
    let z = (c * f + s * g).normalize();
    let y = (g - g.dot(&z) * z).normalize();
    let x = y.cross(&z);
    let rotation =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    let origin = head - geometry.back_m * f - geometry.up_m * g;
    let camera = PinholeCamera::new(
        gazemap_geometry::ImageSize {
            width: geometry.width,
            height: geometry.height,
        },
        gazemap_geometry::Intrinsics {
            fx: geometry.focal_px,
            fy: geometry.focal_px,
            cx: f64::from(geometry.width) / 2.0,
            cy: f64::from(geometry.height) / 2.0,
        },
        gazemap_geometry::Distortion::NONE,
    )?;
    Ok(SceneCamera::new(
        "cabin",
        camera,
        Transform::from_rotation_translation(rotation, origin.coords),
    ))
}

/// Placement and optics of [`camera_behind_head`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CabinGeometry {
    /// Distance behind the head, metres.
    pub back_m: f64,
    /// Height above the head, metres.
    pub up_m: f64,
    /// Downward pitch of the optical axis, radians.
    pub pitch_down: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length, pixels.
    pub focal_px: f64,
}

impl Default for CabinGeometry {
    /// 0.45 m behind and 0.10 m above the head, pitched down 8°, 1280×720 at 400 px (a
    /// horizontal field of view of 116°: both side mirrors and the gear lever are in view).
    fn default() -> Self {
        Self {
            back_m: 0.45,
            up_m: 0.10,
            pitch_down: 8f64.to_radians(),
            width: 1280,
            height: 720,
            focal_px: 400.0,
        }
    }
}
