//! Zones (areas of interest) and the probability mass of a predicted gaze distribution in each.
//!
//! A [`ZoneSet`] is built from the markers file (each marker's cell: the directions, seen from
//! the head in that frame, closer in angle to that marker than to any other and within the
//! angular cut-off, merged by group into the areas of the standards: forward road, each mirror,
//! instrument cluster, infotainment, side windows, gear/lap, elsewhere) or from a zones file
//! (`gazemap.zones/1`: zones of marker cells and angular polygons in the driver-camera frame;
//! polygons are cut out of the marker cells). [`ZoneSet::masses`] integrates the model's
//! Gaussian (independent θ, φ in the model's angle space) over every zone: the Gaussian is
//! mapped to the driver-camera frame point by point through the frame's [`TargetFrame`], so the
//! cells are exact in the space they are defined in, whatever the marker mapping.
//!
//! **Masses.** [`ZoneSet::masses`] integrates by contours (module `contour`): by Green's
//! theorem a zone's mass is a sum of line integrals over its marker cells' boundaries
//! (great-circle arcs between cells of different zones and cut-off arcs, closed form on the
//! sphere) in the Gaussian's whitened plane, with the Gaussian reflected across a model pole
//! where it reaches past one. Where that does not apply (no "elsewhere", a cell winding around
//! a pole, very wide σ) it integrates column by column (module `columns`): for a fixed
//! θ the model-space directions run along a great circle, on which the marker cells (the
//! normal cones of the convex hull of the markers projected on the circle's plane) and the
//! cut-off are closed form, so a column's mass in each zone is a sum of normal-CDF differences
//! in φ; the columns are integrated over θ by Gauss–Lobatto on the smooth pieces between the
//! closed-form kinks of the cells (module `kinks`). Both are several times faster in CPU
//! time than the adaptive grid kept as [`ZoneSet::masses_reference`] (module `quadrature`: the
//! tests' reference and the fallback of polygon zones; BENCHMARKS.md), with which they agree to
//! 3e-3, the grid's own error (tested on random distributions and head positions); the
//! columns converged to 1e-9 ([`ZoneSet::masses_converged_of`]) are the reference of both.
//! Zone sets with polygons take the contours too (module `contour::polygons`: each polygon
//! along its edges, cut out of the cells it meets), checked against the midpoint lattice
//! [`ZoneSet::masses_lattice_of`] (the grid, which takes uniform corners as uniform cells
//! with polygons, misses up to 3e-2 of a polygon's mass on the study's frames).
//! They sum to 1 and match Monte Carlo sampling of the Gaussian to 1e-3 (tested, wide and narrow
//! distributions on zone boundaries). A classification's margin (the angle a direction can
//! move before another zone's marker is nearer, or before the cut-off) is a lower bound: the
//! angle to a marker is 1-Lipschitz in the direction.

use std::borrow::Borrow;
use std::f64::consts::PI;

use gazemap_formats::{MarkerGroup, MarkerSet, ZoneRole, ZonesFile};
use gazemap_study::model::TargetFrame;
use gazemap_study::stream::{Outcome, PredictedFrame};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::AttentionError;

mod cells;
mod column;
mod columns;
mod contour;
mod converged;
mod flux;
mod kinks;
mod quadrature;

pub use columns::MassWorkspace;

/// The Gaussian of model angles whose zone masses are taken: `θ ~ N(μθ, σθ²)`,
/// `φ ~ N(μφ, σφ²)` (the mean and marginal σ of `dist`) with correlation `rho` of θ and φ
/// (0: the model's independent angles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleGaussian {
    /// Mean and marginal standard deviations (model space, radians).
    pub dist: gazemap_study::GazeDistribution,
    /// Correlation of θ and φ, in (−1, 1).
    pub rho: f64,
}

impl AngleGaussian {
    /// Independent angles: the model's own prediction.
    pub fn independent(dist: gazemap_study::GazeDistribution) -> Self {
        Self { dist, rho: 0.0 }
    }

    /// A frame's predictive Gaussian: a calibrated model's `N(μ, cΣ)` (preset `calibrated`:
    /// correlated angles, the zone's density scale `c`), or the model's independent angles.
    pub fn of_prediction(p: &gazemap_study::stream::FramePrediction) -> Self {
        match &p.calibrated {
            Some(c) => {
                let [s_tt, s_tp, s_pp] = c.covariance;
                Self {
                    dist: gazemap_study::GazeDistribution {
                        sd_theta: (c.density_scale * s_tt).sqrt(),
                        sd_phi: (c.density_scale * s_pp).sqrt(),
                        ..p.distribution
                    },
                    rho: (s_tp / (s_tt * s_pp).sqrt()).clamp(-0.999, 0.999),
                }
            }
            None => Self::independent(p.distribution),
        }
    }
}

/// Default angular cut-off of a marker's cell, degrees: beyond it a direction is "elsewhere".
/// An assumption: about the half-spacing of the windshield markers plus the model's typical
/// error, so that the cells of neighbouring markers touch (docs/attention.md).
pub const DEFAULT_CUTOFF_DEG: f64 = 20.0;

/// The name of the zone of directions in no other zone.
pub const ELSEWHERE: &str = "elsewhere";

/// Default mean dwell time (s) and glance rate (glances per minute of driving) of the zones
/// `gazemap` names itself (sources and which values are assumptions: docs/attention.md).
pub const DEFAULT_ZONE_TIMING: [(&str, f64, f64); 10] = [
    ("forward_road", 6.0, 0.0),
    ("left_mirror", 1.0, 1.5),
    ("rear_view_mirror", 0.8, 2.0),
    ("right_mirror", 1.0, 0.5),
    ("instrument_cluster", 0.8, 2.0),
    ("infotainment", 1.3, 1.0),
    ("left_window", 1.0, 0.5),
    ("right_window", 1.0, 0.3),
    ("gear_lap", 1.0, 0.3),
    (ELSEWHERE, 1.0, 0.5),
];

fn default_timing(name: &str, role: ZoneRole) -> (f64, f64) {
    DEFAULT_ZONE_TIMING
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|&(_, d, r)| (d, r))
        .unwrap_or(match role {
            ZoneRole::ForwardRoad => (6.0, 0.0),
            ZoneRole::DrivingRelated => (0.9, 1.0),
            ZoneRole::OffRoad => (1.2, 0.5),
        })
}

/// One zone.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Zone {
    /// Name (`forward_road`, `left_mirror`, …, `elsewhere`).
    pub name: String,
    /// Role for the distraction rules.
    pub role: ZoneRoleName,
    /// Mean dwell time of a glance to it, s (the HMM's self-transition).
    pub dwell_mean_s: f64,
    /// Glances to it per minute of driving (the HMM's destination shares).
    pub glance_rate_per_min: f64,
    /// Its share of the gaze model's training targets (the divisor of the scaled likelihood).
    pub training_prior: f64,
    /// Markers whose cells belong to it.
    pub markers: Vec<u32>,
}

/// A serializable [`ZoneRole`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ZoneRoleName {
    /// Forward road.
    ForwardRoad,
    /// Driving-related, off the road (mirrors, cluster).
    DrivingRelated,
    /// Off the road.
    OffRoad,
}

impl From<ZoneRole> for ZoneRoleName {
    fn from(r: ZoneRole) -> Self {
        match r {
            ZoneRole::ForwardRoad => ZoneRoleName::ForwardRoad,
            ZoneRole::DrivingRelated => ZoneRoleName::DrivingRelated,
            ZoneRole::OffRoad => ZoneRoleName::OffRoad,
        }
    }
}

impl ZoneRoleName {
    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            ZoneRoleName::ForwardRoad => "forward_road",
            ZoneRoleName::DrivingRelated => "driving_related",
            ZoneRoleName::OffRoad => "off_road",
        }
    }
}

/// The zones of a car, and how a direction is assigned to one.
#[derive(Debug, Clone)]
pub struct ZoneSet {
    zones: Vec<Zone>,
    marker_positions: Vec<Point3<f64>>,
    marker_zone: Vec<usize>,
    polygons: Vec<(usize, Vec<[f64; 2]>)>,
    cutoff_cos: f64,
    cutoff_rad: f64,
    elsewhere: Option<usize>,
    road: usize,
}

/// The default zone of a marker: its name and role.
fn default_zone_of(id: u32, name: &str, group: MarkerGroup) -> (String, ZoneRole) {
    let lower = name.to_lowercase();
    let side = |kind: &str| {
        if lower.contains("left") {
            format!("left_{kind}")
        } else if lower.contains("right") {
            format!("right_{kind}")
        } else if lower.contains("rear") {
            format!("rear_view_{kind}")
        } else {
            format!("{kind}_{id}")
        }
    };
    match group {
        MarkerGroup::Windshield => ("forward_road".into(), ZoneRole::ForwardRoad),
        MarkerGroup::Mirror => (side("mirror"), ZoneRole::DrivingRelated),
        MarkerGroup::SideWindow => (side("window"), ZoneRole::OffRoad),
        MarkerGroup::Speedometer => ("instrument_cluster".into(), ZoneRole::DrivingRelated),
        MarkerGroup::Radio => ("infotainment".into(), ZoneRole::OffRoad),
        MarkerGroup::Gear => ("gear_lap".into(), ZoneRole::OffRoad),
        MarkerGroup::Other => (format!("other_{id}"), ZoneRole::OffRoad),
    }
}

impl ZoneSet {
    /// The default zones of a markers file: marker cells merged by group, with the default
    /// cut-off, and "elsewhere". The markers file must have at least one windshield marker (the
    /// forward road).
    pub fn from_markers(markers: &MarkerSet) -> Result<Self, AttentionError> {
        let mut specs: Vec<(String, ZoneRole, Vec<u32>)> = Vec::new();
        for m in markers.iter() {
            let (name, role) = default_zone_of(m.id, &m.name, m.group);
            match specs.iter_mut().find(|(n, _, _)| *n == name) {
                Some(s) => s.2.push(m.id),
                None => specs.push((name, role, vec![m.id])),
            }
        }
        if !specs.iter().any(|s| s.1 == ZoneRole::ForwardRoad) {
            return Err(AttentionError::Unassigned {
                detail: "the markers file has no windshield marker to make the forward road of; \
                         give a zones file with a \"forward_road\" zone"
                    .into(),
            });
        }
        // Forward road first, then in order of the markers.
        specs.sort_by_key(|s| s.1 != ZoneRole::ForwardRoad);
        let file = ZonesFile {
            cutoff_rad: None,
            elsewhere: true,
            zones: specs
                .into_iter()
                .map(|(name, role, markers)| gazemap_formats::ZoneSpec {
                    name,
                    role,
                    markers,
                    polygon: Vec::new(),
                    dwell_mean_s: None,
                })
                .collect(),
        };
        Self::from_file(&file, Some(markers))
    }

    /// The zones of a zones file, with the markers its marker zones name. Errors: a zone naming
    /// an unknown marker, a marker in two zones, overlapping polygons, a markers file with a
    /// marker in no zone, directions left unassigned without "elsewhere".
    pub fn from_file(
        file: &ZonesFile,
        markers: Option<&MarkerSet>,
    ) -> Result<Self, AttentionError> {
        let cutoff_rad = file.cutoff_rad.unwrap_or(DEFAULT_CUTOFF_DEG.to_radians());
        let mut zones = Vec::new();
        let mut marker_positions = Vec::new();
        let mut marker_zone = Vec::new();
        let mut marker_ids: Vec<(u32, usize)> = Vec::new();
        let mut polygons = Vec::new();
        let mut road = 0;
        let uses_markers = file.zones.iter().any(|z| !z.markers.is_empty());
        for spec in &file.zones {
            let index = zones.len();
            if spec.role == ZoneRole::ForwardRoad {
                road = index;
            }
            for &id in &spec.markers {
                let set = markers.ok_or_else(|| AttentionError::MarkersNeeded {
                    zone: spec.name.clone(),
                })?;
                let m = set.get(id).ok_or_else(|| AttentionError::UnknownMarker {
                    zone: spec.name.clone(),
                    marker: id,
                    known: set
                        .iter()
                        .map(|m| m.id.to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?;
                if let Some(&(_, other)) = marker_ids.iter().find(|(i, _)| *i == id) {
                    return Err(AttentionError::Overlap {
                        first: file.zones[other].name.clone(),
                        second: spec.name.clone(),
                        detail: format!("both hold the cell of marker {id} ({})", m.name),
                    });
                }
                marker_ids.push((id, index));
                marker_positions.push(m.position_m);
                marker_zone.push(index);
            }
            if !spec.polygon.is_empty() {
                polygons.push((index, spec.polygon.clone()));
            }
            let (dwell, rate) = default_timing(&spec.name, spec.role);
            zones.push(Zone {
                name: spec.name.clone(),
                role: spec.role.into(),
                dwell_mean_s: spec.dwell_mean_s.unwrap_or(dwell),
                glance_rate_per_min: rate,
                training_prior: spec.markers.len().max(1) as f64,
                markers: spec.markers.clone(),
            });
        }
        if uses_markers && let Some(set) = markers {
            for m in set.iter() {
                if !marker_ids.iter().any(|(i, _)| *i == m.id) {
                    return Err(AttentionError::Unassigned {
                        detail: format!(
                            "marker {} ({}) is in no zone, so its cell is unassigned; add it to a zone",
                            m.id, m.name
                        ),
                    });
                }
            }
        }
        for (a, (za, pa)) in polygons.iter().enumerate() {
            for (zb, pb) in &polygons[a + 1..] {
                if let Some(p) = polygons_overlap(pa, pb) {
                    return Err(AttentionError::Overlap {
                        first: zones[*za].name.clone(),
                        second: zones[*zb].name.clone(),
                        detail: format!(
                            "both contain θ {:.1}°, φ {:.1}°",
                            p[0].to_degrees(),
                            p[1].to_degrees()
                        ),
                    });
                }
            }
        }
        let elsewhere = if file.elsewhere {
            let (dwell, rate) = default_timing(ELSEWHERE, ZoneRole::OffRoad);
            zones.push(Zone {
                name: ELSEWHERE.into(),
                role: ZoneRoleName::OffRoad,
                dwell_mean_s: dwell,
                glance_rate_per_min: rate,
                training_prior: 1.0,
                markers: Vec::new(),
            });
            Some(zones.len() - 1)
        } else {
            if uses_markers && cutoff_rad < PI {
                return Err(AttentionError::Unassigned {
                    detail: format!(
                        "directions farther than the cut-off {:.1}° from every marker",
                        cutoff_rad.to_degrees()
                    ),
                });
            }
            if !uses_markers {
                // Polygons only: they must cover the sphere (checked on a 1° grid).
                for i in 0..=180 {
                    let phi = (-90.0 + i as f64).to_radians();
                    for j in 0..=360 {
                        let theta = (-180.0 + j as f64).to_radians();
                        if !polygons
                            .iter()
                            .any(|(_, p)| point_in_polygon(p, theta, phi))
                        {
                            return Err(AttentionError::Unassigned {
                                detail: format!(
                                    "θ {:.0}°, φ {:.0}° is in no zone",
                                    theta.to_degrees(),
                                    phi.to_degrees()
                                ),
                            });
                        }
                    }
                }
            }
            None
        };
        let total: f64 = zones.iter().map(|z| z.training_prior).sum();
        for z in &mut zones {
            z.training_prior /= total;
        }
        Ok(Self {
            zones,
            marker_positions,
            marker_zone,
            polygons,
            cutoff_cos: cutoff_rad.cos(),
            cutoff_rad,
            elsewhere,
            road,
        })
    }

    /// The zones, in order (the order of every per-zone vector).
    pub fn zones(&self) -> &[Zone] {
        &self.zones
    }

    /// Number of zones.
    pub fn len(&self) -> usize {
        self.zones.len()
    }

    /// Always false: a zone set has a forward road.
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty()
    }

    /// Index of the forward road.
    pub fn road(&self) -> usize {
        self.road
    }

    /// Index of "elsewhere", if the set has it.
    pub fn elsewhere(&self) -> Option<usize> {
        self.elsewhere
    }

    /// Index of a zone by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.zones.iter().position(|z| z.name == name)
    }

    /// The zone a marker's cell belongs to.
    pub fn zone_of_marker(&self, id: u32) -> Option<usize> {
        self.zones.iter().position(|z| z.markers.contains(&id))
    }

    /// The zone masses of a predicted frame ([`ZoneSet::masses`] at its distribution, target
    /// frame and head position; `None` for a frame without a prediction).
    pub fn masses_of_frame(
        &self,
        f: &PredictedFrame,
        work: &mut MassWorkspace,
    ) -> Option<Vec<f64>> {
        match &f.outcome {
            Outcome::Predicted(p) => {
                let mut m = vec![0.0; self.len()];
                let head = Point3::from(p.pose.position_m);
                let g = AngleGaussian::of_prediction(p);
                self.masses_of(&g, &p.target_frame, &head, work, &mut m);
                Some(m)
            }
            _ => None,
        }
    }

    /// [`ZoneSet::masses_of_frame`] of every frame, in their order, on all threads (chunks of
    /// 2048 frames, one workspace each).
    pub fn masses_of_frames<F: Borrow<PredictedFrame> + Sync>(
        &self,
        frames: &[F],
    ) -> Vec<Option<Vec<f64>>> {
        frames
            .par_chunks(2048)
            .flat_map_iter(|chunk| {
                let mut work = MassWorkspace::default();
                chunk
                    .iter()
                    .map(|f| self.masses_of_frame(f.borrow(), &mut work))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The angular cut-off of the marker cells, radians.
    pub fn cutoff_rad(&self) -> f64 {
        self.cutoff_rad
    }

    /// Unit directions from a head position to every marker of the cells (driver-camera frame).
    pub fn marker_directions(&self, head_camera: &Point3<f64>, out: &mut Vec<Vector3<f64>>) {
        out.clear();
        out.extend(self.marker_positions.iter().map(|m| {
            (m - head_camera)
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::z)
        }));
    }

    /// The zone of a unit direction in the driver-camera frame, given the unit directions from
    /// the head to the markers ([`ZoneSet::marker_directions`]).
    pub fn classify(&self, d: &Vector3<f64>, units: &[Vector3<f64>]) -> usize {
        self.classify_among(d, units, &self.marker_zone)
    }

    /// [`ZoneSet::classify`] among a subset of the markers (`units[i]` of zone `zone_of[i]`).
    fn classify_among(&self, d: &Vector3<f64>, units: &[Vector3<f64>], zone_of: &[usize]) -> usize {
        if !self.polygons.is_empty() {
            let theta = (-d.x).atan2(-d.z);
            let phi = d.y.clamp(-1.0, 1.0).asin();
            for (zone, p) in &self.polygons {
                if point_in_polygon(p, theta, phi) {
                    return *zone;
                }
            }
        }
        let mut best = f64::NEG_INFINITY;
        let mut best_k = usize::MAX;
        for (k, u) in units.iter().enumerate() {
            let c = d.dot(u);
            if c > best {
                best = c;
                best_k = k;
            }
        }
        if best_k != usize::MAX && best >= self.cutoff_cos {
            return zone_of[best_k];
        }
        match self.elsewhere {
            Some(e) => e,
            // Unreachable when the set was built (coverage is checked); a direction in a gap
            // of the 1° coverage check goes to the road.
            None => self.road,
        }
    }

    /// [`ZoneSet::classify_among`] for marker cells (no polygons), with the margin (the angle by
    /// which the direction can move without changing zone: to the cut-off circle, or half the
    /// difference of its angles to the best marker and to the best marker of another zone).
    fn classify_with_margin(
        &self,
        d: &Vector3<f64>,
        units: &[Vector3<f64>],
        zone_of: &[usize],
    ) -> Classified {
        // The best cosine, its zone, and the best cosine of a marker of any other zone.
        let (mut c1, mut z1, mut c2) = (f64::NEG_INFINITY, usize::MAX, -2.0f64);
        for (u, &z) in units.iter().zip(zone_of) {
            let c = d.dot(u);
            if c > c1 {
                if z != z1 {
                    c2 = c1.max(c2);
                }
                c1 = c;
                z1 = z;
            } else if c > c2 && z != z1 {
                c2 = c;
            }
        }
        let unclassified = |zone| Classified { zone, margin: 0.0 };
        if z1 == usize::MAX {
            return unclassified(self.elsewhere.unwrap_or(self.road));
        }
        // Margins as angles (the angle to a marker is 1-Lipschitz in the direction): the cut-off
        // circle is `cutoff − α1` away; the boundary with the other zone at least
        // `(α2 − α1) / 2`.
        let a1 = c1.clamp(-1.0, 1.0).acos();
        let a2 = c2.clamp(-1.0, 1.0).acos();
        let (to_cutoff, to_zone) = (self.cutoff_rad - a1, 0.5 * (a2 - a1));
        match self.elsewhere {
            Some(e) if c1 < self.cutoff_cos => Classified {
                zone: e,
                margin: -to_cutoff,
            },
            Some(_) => Classified {
                zone: z1,
                margin: to_cutoff.min(to_zone),
            },
            // No "elsewhere": the coverage check found no gap; an unforeseen one goes to the road
            // (as classify_among decides), uncertified.
            None if c1 < self.cutoff_cos => unclassified(self.road),
            None => Classified {
                zone: z1,
                margin: to_zone,
            },
        }
    }

    /// The markers that can own a direction within `rho` (radians) of the direction `d0`, into
    /// `near_units` / `near_zones` (all of them when `rho` ≥ 1 rad). A direction's nearest
    /// marker is within ρ + (ρ + a0) of d0 (a0: the nearest marker to d0) and a cell reaches at
    /// most the cut-off from its marker, so markers farther than min(2ρ + a0, ρ + cut-off)
    /// never win: classification among them is exact.
    fn near_markers(
        &self,
        d0: &Vector3<f64>,
        rho: f64,
        units: &[Vector3<f64>],
        near_units: &mut Vec<Vector3<f64>>,
        near_zones: &mut Vec<usize>,
    ) {
        near_units.clear();
        near_zones.clear();
        if rho < 1.0 {
            let a0 = units
                .iter()
                .map(|u| d0.angle(u))
                .fold(f64::INFINITY, f64::min);
            let reach = (2.0 * rho + a0).min(rho + self.cutoff_rad);
            for (u, z) in units.iter().zip(&self.marker_zone) {
                if d0.angle(u) <= reach {
                    near_units.push(*u);
                    near_zones.push(*z);
                }
            }
        } else {
            near_units.extend_from_slice(units);
            near_zones.extend_from_slice(&self.marker_zone);
        }
    }

    /// The zone of model-space angles (θ, φ) for a frame whose angle space maps to the camera by
    /// `frame`, with marker directions `units`.
    pub fn classify_model_angles(
        &self,
        theta: f64,
        phi: f64,
        frame: &TargetFrame,
        units: &[Vector3<f64>],
    ) -> usize {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        self.classify(&to_camera(frame, -cp * st, sp, -cp * ct), units)
    }
}

/// A model-space direction `(x, y, z)` in the driver-camera frame (unit).
fn to_camera(frame: &TargetFrame, x: f64, y: f64, z: f64) -> Vector3<f64> {
    let d = Vector3::new(x, y, z);
    match frame {
        TargetFrame::Camera => d,
        TargetFrame::Rotated(r) => r * d,
        TargetFrame::Scaled(s) => d.component_mul(s).normalize(),
    }
}

/// A grid point's zone and its margin: the angle by which the direction can move without
/// changing zone.
#[derive(Debug, Clone, Copy)]
struct Classified {
    zone: usize,
    margin: f64,
}

/// Whether a point lies on a polygon's boundary (within 1e-12 rad).
fn on_boundary(poly: &[[f64; 2]], v: [f64; 2]) -> bool {
    let n = poly.len();
    (0..n).any(|i| {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 {
            (((v[0] - p[0]) * dx + (v[1] - p[1]) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (x, y) = (p[0] + t * dx - v[0], p[1] + t * dy - v[1]);
        x * x + y * y < 1e-24
    })
}

/// Whether `(θ, φ)` lies inside a polygon (even–odd rule, edges straight in θ, φ).
pub fn point_in_polygon(poly: &[[f64; 2]], theta: f64, phi: f64) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let [x1, y1] = poly[i];
        let [x2, y2] = poly[(i + 1) % n];
        if (y1 > phi) != (y2 > phi) {
            let x = x1 + (phi - y1) * (x2 - x1) / (y2 - y1);
            if theta < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// A point both polygons contain, if their interiors overlap (edge crossings or containment).
fn polygons_overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<[f64; 2]> {
    // Vertices strictly inside the other polygon (a shared edge or vertex is no overlap), and
    // each polygon's centroid (identical polygons share no proper crossing).
    let centroid = |p: &[[f64; 2]]| {
        let n = p.len() as f64;
        [
            p.iter().map(|v| v[0]).sum::<f64>() / n,
            p.iter().map(|v| v[1]).sum::<f64>() / n,
        ]
    };
    for (p, q) in [(a, b), (b, a)] {
        let c = centroid(p);
        let candidates = p
            .iter()
            .copied()
            .chain(point_in_polygon(p, c[0], c[1]).then_some(c));
        for v in candidates {
            if !on_boundary(q, v) && point_in_polygon(q, v[0], v[1]) {
                return Some(v);
            }
        }
    }
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    for i in 0..a.len() {
        let (p1, p2) = (a[i], a[(i + 1) % a.len()]);
        for j in 0..b.len() {
            let (q1, q2) = (b[j], b[(j + 1) % b.len()]);
            let (d1, d2) = (cross(q1, q2, p1), cross(q1, q2, p2));
            let (d3, d4) = (cross(p1, p2, q1), cross(p1, p2, q2));
            if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                let t = d1 / (d1 - d2);
                return Some([p1[0] + t * (p2[0] - p1[0]), p1[1] + t * (p2[1] - p1[1])]);
            }
        }
    }
    None
}
