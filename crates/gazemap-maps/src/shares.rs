//! Where the probability of an accumulated map lies: the share on each marker group, on the
//! forward road, elsewhere in the image, and outside it.
//!
//! Each pixel is labelled once, by the direction from the drive's mean head position to the
//! point where the pixel's ray meets the surface: the nearest of the markers and the road
//! direction (by angle) when it is within `radius` — the marker's group, or "forward road";
//! otherwise "elsewhere". The shares are the accumulated probability of each
//! label divided by the number of frames, so with "outside the image" (the probability that
//! did not land on the surface inside the image) they sum to 1.

use gazemap_formats::{MarkerGroup, MarkerSet};
use nalgebra::{Point3, Vector3};

use crate::map::MapSceneRef;

/// Default angular radius around a marker or the road direction, degrees.
pub const DEFAULT_SHARE_RADIUS_DEG: f64 = 10.0;

/// A pixel's label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Area {
    /// Within the radius of a marker of this group.
    Group(MarkerGroup),
    /// Within the radius of the road direction.
    ForwardRoad,
    /// Anywhere else on the surface in the image.
    Elsewhere,
}

impl Area {
    /// A name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Area::Group(g) => match g {
                MarkerGroup::Windshield => "windshield markers",
                MarkerGroup::Mirror => "mirrors",
                MarkerGroup::SideWindow => "side windows",
                MarkerGroup::Speedometer => "speedometer",
                MarkerGroup::Radio => "radio",
                MarkerGroup::Gear => "gear lever",
                MarkerGroup::Other => "other markers",
            },
            Area::ForwardRoad => "forward road",
            Area::Elsewhere => "elsewhere in the image",
        }
    }
}

/// Shares of an accumulated map.
#[derive(Debug, Clone, PartialEq)]
pub struct Shares {
    /// Each area that holds probability, with its share of the frames' total probability.
    pub areas: Vec<(Area, f64)>,
    /// The share that did not land on the surface in the image.
    pub outside: f64,
}

/// Labels every pixel and sums the accumulated map `acc` (of `frames` frames) by label.
pub fn shares(
    scene: &MapSceneRef<'_>,
    acc: &[f64],
    frames: usize,
    mean_head: &Point3<f64>,
    markers: &MarkerSet,
    road_direction: &Vector3<f64>,
    radius_rad: f64,
) -> Shares {
    let cos_r = radius_rad.cos();
    let road = road_direction.normalize();
    let dirs: Vec<(MarkerGroup, Vector3<f64>)> = markers
        .iter()
        .filter_map(|m| {
            let v = m.position_m - mean_head;
            (v.norm() > 0.0).then(|| (m.group, v.normalize()))
        })
        .collect();
    let mut sums: std::collections::BTreeMap<Area, f64> = Default::default();
    let (w, h) = (scene.rays.width(), scene.rays.height());
    let mut in_image = 0.0;
    for j in 0..h {
        for i in 0..w {
            let v = acc[j * w + i];
            if v == 0.0 {
                continue;
            }
            in_image += v;
            let r = scene.rays.direction(i, j);
            let area = match scene
                .surface
                .hit_from_camera(mean_head, &scene.rays.origin(), &r)
            {
                None => Area::Elsewhere,
                Some(hit) => {
                    let best = dirs
                        .iter()
                        .map(|(g, d)| (*g, d.dot(&hit.direction)))
                        .max_by(|a, b| a.1.total_cmp(&b.1));
                    // The road direction competes with the markers: nearest wins.
                    let road_cos = road.dot(&hit.direction);
                    match best {
                        Some((g, c)) if c >= cos_r && c > road_cos => Area::Group(g),
                        _ if road_cos >= cos_r => Area::ForwardRoad,
                        _ => Area::Elsewhere,
                    }
                }
            };
            *sums.entry(area).or_default() += v;
        }
    }
    let n = frames.max(1) as f64;
    Shares {
        areas: sums.into_iter().map(|(a, v)| (a, v / n)).collect(),
        outside: (1.0 - in_image / n).max(0.0),
    }
}
