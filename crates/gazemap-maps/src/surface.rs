//! The surfaces a gaze distribution is mapped onto, in the driver-camera frame C:
//!
//! - [`Surface::Sphere`]: the sphere of radius `R` around the head (the paper's Fig. 6: the
//!   target's distance). Every direction from the head meets it once, at `p + R d`.
//! - [`Surface::Plane`] of kind [`PlaneKind::Windshield`]: the least-squares plane of the
//!   windshield markers, bounded by their convex hull grown outwards by a margin (the markers
//!   do not reach the glass's edges); a point outside the outline is off the surface.
//! - [`Surface::Plane`] of kind [`PlaneKind::Road`]: the road plane `height` below the scene
//!   camera, whose `+y` axis is taken as the direction of gravity (the camera mounted level, as
//!   `examples/road_camera.json`), unbounded.
//!
//! A pixel's ray `o + t r` (from the scene camera) meets the surface at `X`; the gaze
//! direction that lands there is `d = (X − p)/|X − p|` from the head `p`. For a plane a gaze
//! ray from the head meets it only if `n·d` and `n·(q − p)` have the same sign (the plane is
//! ahead); a ray that misses gives no point: nothing is wrapped. The solid angle a pixel
//! subtends at the head follows from the one at the camera by the two obliquities and the two
//! distances (`docs/maps.md`):
//!
//! ```text
//! Ω_head = Ω_camera · (|X − o|² / |X − p|²) · (|n · d| / |n · r|)
//! ```
//!
//! which is the parallax between head and camera made explicit (on a sphere `n = d`).

use gazemap_formats::{MarkerGroup, MarkerSet};
use gazemap_geometry::{Plane, Ray, Sphere};
use nalgebra::{Matrix3, Point2, Point3, Unit, Vector3};

/// Height of the example car's road camera (`examples/road_camera.json`) above the road,
/// metres: the default of `gazemap render --surface road`.
pub const DEFAULT_ROAD_CAMERA_HEIGHT_M: f64 = 1.35;

/// The example car's forward road direction as gaze angles `[θ, φ]` in degrees in the
/// driver-camera frame (`docs/conventions.md`): the optical axis of its road camera
/// (`examples/road_camera.json`, mounted looking straight down the road), rounded to 0.01°.
/// The default of `gazemap render --road-direction-deg` and of the demo's map shares.
pub const DEFAULT_ROAD_DIRECTION_DEG: [f64; 2] = [-23.41, 14.51];

use crate::MapError;
use crate::scene::SceneCamera;

/// Margin by which the windshield outline extends beyond its markers' hull, metres.
pub const DEFAULT_WINDSHIELD_MARGIN_M: f64 = 0.12;

/// What a plane is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaneKind {
    /// The windshield (fitted to the windshield markers).
    Windshield,
    /// The road.
    Road,
}

/// A plane, optionally bounded by a convex outline in its own 2-D coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundedPlane {
    /// What it is.
    pub kind: PlaneKind,
    /// The plane (point and unit normal, in C).
    pub plane: Plane,
    /// In-plane unit axes (with the normal, a right-handed basis).
    pub axes: [Vector3<f64>; 2],
    /// Convex outline, counter-clockwise in `(axes[0], axes[1])` coordinates around
    /// `plane.point`; `None` for an unbounded plane.
    pub outline: Option<Vec<Point2<f64>>>,
}

impl BoundedPlane {
    /// In-plane coordinates of a point of the plane.
    pub fn coords(&self, p: &Point3<f64>) -> Point2<f64> {
        let v = p - self.plane.point;
        Point2::new(v.dot(&self.axes[0]), v.dot(&self.axes[1]))
    }

    /// The point of in-plane coordinates `c`.
    pub fn point_at(&self, c: &Point2<f64>) -> Point3<f64> {
        self.plane.point + c.x * self.axes[0] + c.y * self.axes[1]
    }

    /// Whether a point of the plane lies inside the outline (always, unbounded).
    pub fn within(&self, p: &Point3<f64>) -> bool {
        let Some(outline) = &self.outline else {
            return true;
        };
        let c = self.coords(p);
        let n = outline.len();
        (0..n).all(|k| {
            let (a, b) = (outline[k], outline[(k + 1) % n]);
            (b - a).perp(&(c - a)) >= 0.0
        })
    }

    /// The outline's corners in C (empty when unbounded).
    pub fn outline_points(&self) -> Vec<Point3<f64>> {
        self.outline
            .iter()
            .flatten()
            .map(|c| self.point_at(c))
            .collect()
    }
}

/// A surface in C (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub enum Surface {
    /// The sphere of this radius around the head, metres.
    Sphere {
        /// Radius, metres (> 0).
        radius_m: f64,
    },
    /// A plane.
    Plane(BoundedPlane),
}

/// Where a pixel's ray lands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// The point on the surface, C.
    pub point: Point3<f64>,
    /// The unit gaze direction from the head to it, C.
    pub direction: Vector3<f64>,
    /// The solid angle at the head per steradian at the camera:
    /// `(|X − o|² / |X − p|²) · (|n · d| / |n · r|)`.
    pub solid_angle_ratio: f64,
}

impl Surface {
    /// The sphere of radius `radius_m` around the head.
    pub fn sphere(radius_m: f64) -> Result<Self, MapError> {
        if !(radius_m.is_finite() && radius_m > 0.0) {
            return Err(MapError::InvalidParameter {
                what: "sphere radius (m)",
                value: radius_m,
                reason: "must be positive and finite",
            });
        }
        Ok(Surface::Sphere { radius_m })
    }

    /// The windshield: the least-squares plane of the windshield markers (the normal is the
    /// eigenvector of the smallest eigenvalue of their scatter matrix), bounded by their convex
    /// hull with each corner moved `margin_m` further from the centroid.
    pub fn windshield(markers: &MarkerSet, margin_m: f64) -> Result<Self, MapError> {
        let pts: Vec<Point3<f64>> = markers
            .iter()
            .filter(|m| m.group == MarkerGroup::Windshield)
            .map(|m| m.position_m)
            .collect();
        let too_few = MapError::TooFewWindshieldMarkers { count: pts.len() };
        if pts.len() < 3 {
            return Err(too_few);
        }
        let centroid =
            Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
        let scatter: Matrix3<f64> = pts
            .iter()
            .map(|p| (p - centroid) * (p - centroid).transpose())
            .sum();
        let eig = scatter.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        // Collinear markers: the middle eigenvalue vanishes too.
        if eig.eigenvalues[order[1]] <= 1e-9 * eig.eigenvalues[order[2]].max(f64::MIN_POSITIVE) {
            return Err(too_few);
        }
        let normal = Unit::new_normalize(eig.eigenvectors.column(order[0]).into_owned());
        let e0 = eig.eigenvectors.column(order[2]).into_owned().normalize();
        let e1 = normal.cross(&e0);
        let plane = Plane::new(centroid, normal);
        let mut bounded = BoundedPlane {
            kind: PlaneKind::Windshield,
            plane,
            axes: [e0, e1],
            outline: None,
        };
        let flat: Vec<Point2<f64>> = pts.iter().map(|p| bounded.coords(p)).collect();
        let hull = convex_hull(&flat);
        let grown = hull
            .iter()
            .map(|c| {
                let r = c.coords.norm();
                if r > 0.0 {
                    Point2::from(c.coords * (1.0 + margin_m / r))
                } else {
                    *c
                }
            })
            .collect();
        bounded.outline = Some(grown);
        Ok(Surface::Plane(bounded))
    }

    /// The road plane `height_m` below the scene camera along its `+y` axis (gravity, for a
    /// camera mounted level), unbounded. [`DEFAULT_ROAD_CAMERA_HEIGHT_M`] is the example car's.
    pub fn road(scene: &SceneCamera, height_m: f64) -> Result<Self, MapError> {
        if !(height_m.is_finite() && height_m > 0.0) {
            return Err(MapError::InvalidParameter {
                what: "road camera height above the road (m)",
                value: height_m,
                reason: "must be positive and finite",
            });
        }
        let down = scene.direction_in_driver_camera(&Vector3::y()).normalize();
        let forward = scene.direction_in_driver_camera(&Vector3::z()).normalize();
        let up = Unit::new_normalize(-down);
        let e0 = (forward - forward.dot(&up) * up.into_inner()).normalize();
        let e1 = up.cross(&e0);
        Ok(Surface::Plane(BoundedPlane {
            kind: PlaneKind::Road,
            plane: Plane::new(scene.origin() + height_m * down, up),
            axes: [e0, e1],
            outline: None,
        }))
    }

    /// A name for messages.
    pub fn describe(&self) -> String {
        match self {
            Surface::Sphere { radius_m } => {
                format!("sphere of radius {radius_m} m around the head")
            }
            Surface::Plane(p) => match p.kind {
                PlaneKind::Windshield => "windshield plane".to_owned(),
                PlaneKind::Road => "road plane".to_owned(),
            },
        }
    }

    /// The same surface with its bounds dropped (a superset, used to bound regions).
    pub fn unbounded(&self) -> Surface {
        match self {
            Surface::Plane(p) => Surface::Plane(BoundedPlane {
                outline: None,
                ..p.clone()
            }),
            s => s.clone(),
        }
    }

    /// Where the gaze ray from the head `head` along the unit direction `d` meets the surface,
    /// or `None` (parallel, behind the head, outside the outline).
    pub fn hit_from_head(&self, head: &Point3<f64>, d: &Vector3<f64>) -> Option<Point3<f64>> {
        match self {
            Surface::Sphere { radius_m } => Some(head + *radius_m * d),
            Surface::Plane(p) => {
                let ray = Ray::new(*head, Unit::new_unchecked(*d));
                let hit = ray.intersect_plane(&p.plane)?;
                (hit.t > 0.0 && p.within(&hit.point)).then_some(hit.point)
            }
        }
    }

    /// Where a camera ray `origin + t r` (unit `r`) lands, seen from the head (see
    /// [`SurfaceHit`]): the first hit, or `None` when it misses the surface, the point is off
    /// its outline, or the head is on the surface. See [`Surface::hits_from_camera`] for the
    /// second point of a sphere seen from outside.
    #[inline]
    pub fn hit_from_camera(
        &self,
        head: &Point3<f64>,
        origin: &Point3<f64>,
        r: &Vector3<f64>,
    ) -> Option<SurfaceHit> {
        let [a, b] = self.hits_from_camera(head, origin, r);
        a.or(b)
    }

    /// Every point where a camera ray lands. The sphere is a virtual, transparent surface: a
    /// camera inside it sees one point per ray; a camera outside it sees the near and the far
    /// point along the same ray, and the pixel holds the gaze probability of both. A plane
    /// gives at most one point, and only on the head's side of the plane (a camera on the other
    /// side does not see the surface the head looks at).
    #[inline]
    pub fn hits_from_camera(
        &self,
        head: &Point3<f64>,
        origin: &Point3<f64>,
        r: &Vector3<f64>,
    ) -> [Option<SurfaceHit>; 2] {
        match self {
            Surface::Sphere { radius_m } => {
                // |o + t r − p|² = R²: t² + 2 b t + c = 0, b = r·m, c = |m|² − R².
                let m = origin - head;
                let b = r.dot(&m);
                let c = m.norm_squared() - radius_m * radius_m;
                let disc = b * b - c;
                if disc.is_nan() || disc < 0.0 {
                    return [None, None];
                }
                let root = disc.sqrt();
                let at = |t: f64| -> Option<SurfaceHit> {
                    if !(t > 0.0 && t.is_finite()) {
                        return None;
                    }
                    let x = origin + t * r;
                    let d = (x - head) / *radius_m;
                    // n = d: |n·d| = 1, |n·r| = |d·r|.
                    let cos_cam = d.dot(r).abs();
                    (cos_cam > 0.0).then(|| SurfaceHit {
                        point: x,
                        direction: d,
                        solid_angle_ratio: t * t / (radius_m * radius_m) / cos_cam,
                    })
                };
                if c < 0.0 {
                    // Inside: only the far root is ahead.
                    [at(-b + root), None]
                } else {
                    [at(-b - root), at(-b + root)]
                }
            }
            Surface::Plane(p) => {
                let n = p.plane.normal.into_inner();
                let cos_cam = n.dot(r);
                if cos_cam.is_nan() || cos_cam.abs() <= gazemap_geometry::PARALLEL_TOLERANCE {
                    return [None, None];
                }
                let t = n.dot(&(p.plane.point - origin)) / cos_cam;
                if !(t > 0.0 && t.is_finite()) {
                    return [None, None];
                }
                // The camera must look at the side of the plane the head is on.
                let side_cam = p.plane.signed_distance(origin);
                let side_head = p.plane.signed_distance(head);
                if side_cam * side_head <= 0.0 {
                    return [None, None];
                }
                let x = origin + t * r;
                if !p.within(&x) {
                    return [None, None];
                }
                let v = x - head;
                let dist2 = v.norm_squared();
                let dist = dist2.sqrt();
                let d = v / dist;
                let cos_head = n.dot(&d).abs();
                if cos_head.is_nan() || cos_head <= 0.0 {
                    return [None, None];
                }
                [
                    Some(SurfaceHit {
                        point: x,
                        direction: d,
                        solid_angle_ratio: (t * t / dist2) * (cos_head / cos_cam.abs()),
                    }),
                    None,
                ]
            }
        }
    }

    /// The sphere's geometry type, for callers that want it (`None` for planes).
    pub fn sphere_at(&self, head: &Point3<f64>) -> Option<Sphere> {
        match self {
            Surface::Sphere { radius_m } => Sphere::new(*head, *radius_m).ok(),
            Surface::Plane(_) => None,
        }
    }
}

/// The convex hull of points in the plane, counter-clockwise (Andrew's monotone chain).
pub fn convex_hull(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p: Vec<Point2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| (a - o).perp(&(b - o));
    let mut lower: Vec<Point2<f64>> = Vec::new();
    for q in &p {
        while lower.len() >= 2 && cross(&lower[lower.len() - 2], &lower[lower.len() - 1], q) <= 0.0
        {
            lower.pop();
        }
        lower.push(*q);
    }
    let mut upper: Vec<Point2<f64>> = Vec::new();
    for q in p.iter().rev() {
        while upper.len() >= 2 && cross(&upper[upper.len() - 2], &upper[upper.len() - 1], q) <= 0.0
        {
            upper.pop();
        }
        upper.push(*q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}
