//! Confidence-region contours in a scene camera's image: the boundary of a region (the joint
//! ellipse or the per-axis rectangle, `gazemap_study::region`) traced in the model's angle
//! space, mapped to directions of C, onto the surface from the head and through the camera, as
//! polylines of pixels. Where the boundary leaves the surface or goes behind the camera the
//! polyline is broken (never joined across the gap).

use nalgebra::{Point2, Point3};

use crate::density::DirectionDensity;
use crate::map::MapSceneRef;
use gazemap_study::ConfidenceRegion;

/// Boundary points per contour.
pub const CONTOUR_POINTS: usize = 720;

/// A region's boundary in the image.
#[derive(Debug, Clone, PartialEq)]
pub struct Contour {
    /// The region's level.
    pub level: f64,
    /// Polylines of pixels.
    pub polylines: Vec<Vec<Point2<f64>>>,
    /// True when the whole boundary projected: one closed polygon.
    pub closed: bool,
}

impl Contour {
    /// The boundary of `region` for the head at `head`.
    pub fn of_region(
        scene: &MapSceneRef<'_>,
        head: &Point3<f64>,
        density: &DirectionDensity,
        region: &ConfidenceRegion,
        points: usize,
    ) -> Self {
        let angles = DirectionDensity::boundary_angles(region, points);
        let pixels: Vec<Option<Point2<f64>>> = angles
            .iter()
            .map(|&(t, p)| {
                let d = density.camera_direction(t, p);
                scene
                    .pixel_of_direction(head, &d)
                    .filter(|q| q.x.is_finite() && q.y.is_finite())
            })
            .collect();
        let closed = pixels.iter().all(Option::is_some);
        let mut polylines: Vec<Vec<Point2<f64>>> = Vec::new();
        if closed {
            let mut line: Vec<Point2<f64>> = pixels.into_iter().flatten().collect();
            line.push(line[0]);
            polylines.push(line);
        } else {
            // Start after a gap so that a run crossing the end of the list stays in one piece.
            let n = pixels.len();
            let first_gap = pixels.iter().position(Option::is_none).unwrap_or(0);
            let mut current: Vec<Point2<f64>> = Vec::new();
            for k in 1..=n {
                match pixels[(first_gap + k) % n] {
                    Some(p) => current.push(p),
                    None => {
                        if current.len() >= 2 {
                            polylines.push(std::mem::take(&mut current));
                        }
                        current.clear();
                    }
                }
            }
            if current.len() >= 2 {
                polylines.push(current);
            }
        }
        Self {
            level: region.level,
            polylines,
            closed,
        }
    }

    /// Whether a pixel lies inside the closed contour (even–odd rule; false when open).
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        self.closed && point_in_polygon(&self.polylines[0], p)
    }
}

/// Even–odd point-in-polygon test (the polygon's last vertex may repeat the first).
pub fn point_in_polygon(poly: &[Point2<f64>], p: &Point2<f64>) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}
