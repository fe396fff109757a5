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
//! **Quadrature.** In the normalized coordinates `u = (θ − μθ)/σθ`, `v = (φ − μφ)/σφ` the
//! square `[−4.5, 4.5]²` is cut into 12 × 12 cells whose weights are exact products of normal
//! probabilities (the outer cells reach to infinity, so the weights sum to 1 exactly). A cell
//! gives its whole weight to its corners' zone only when that is certain for marker cells: each
//! corner's margin (the angle it can move before another zone's marker is nearer, or before
//! the cut-off) is larger than half the cell's diagonal — the angle to a marker is 1-Lipschitz
//! in the direction — so a zone reaching into a cell between its corners is never missed
//! (corners alone missed up to 2e-3 of mass at σ = 6°). Other cells are split in four, down to
//! 4 levels (cells of 0.047 σ), where the weight is shared among the corners' zones. For zone
//! sets with polygons uniform corners are taken as a uniform cell. The result sums to 1 and
//! matches Monte Carlo sampling of the Gaussian to 1e-3 (tested, wide and narrow
//! distributions on zone boundaries).

use std::f64::consts::PI;
use std::sync::OnceLock;

use gazemap_formats::{MarkerGroup, MarkerSet, ZoneRole, ZonesFile};
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use crate::AttentionError;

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

    /// The probability mass of a predicted distribution in each zone (sums to 1), written into
    /// `out` (length [`ZoneSet::len`]). `head_camera` is the measured head position (apex of
    /// the marker cells), `frame` the map of the model's angle space to the camera frame.
    pub fn masses(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        out.iter_mut().for_each(|v| *v = 0.0);
        work.begin(self, d, frame, head_camera);
        for i in 0..COARSE {
            for j in 0..COARSE {
                self.cell(work, 0, i, j, out);
            }
        }
        // Rounding: make the sum exactly 1.
        let s: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= s);
    }

    fn cell(&self, w: &mut MassWorkspace, level: usize, i: usize, j: usize, out: &mut [f64]) {
        let span = 1 << (LEVELS - level);
        let (a0, a1, b0, b1) = (i * span, (i + 1) * span, j * span, (j + 1) * span);
        let c = [
            w.class(self, a0, b0),
            w.class(self, a1, b0),
            w.class(self, a0, b1),
            w.class(self, a1, b1),
        ];
        let t = cdf_table();
        let weight = (t[a1] - t[a0]) * (t[b1] - t[b0]);
        let uniform = c.iter().all(|&k| k == c[0]);
        if uniform && (!self.polygons.is_empty() || w.certified(a0, a1, b0, b1)) {
            out[c[0]] += weight;
            return;
        }
        if level == LEVELS {
            for k in c {
                out[k] += weight / 4.0;
            }
            return;
        }
        for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            self.cell(w, level + 1, 2 * i + di, 2 * j + dj, out);
        }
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

/// Coarse cells per axis.
const COARSE: usize = 12;
/// Refinement levels of mixed cells (the fine grid of the normal weights).
const LEVELS: usize = 4;
/// Finest cells per axis.
const FINE: usize = COARSE << LEVELS;
/// Half-width of the quadrature square, in standard deviations.
const RADIUS: f64 = 4.5;

/// Standard normal coordinate of fine grid line `k`.
fn grid_u(k: usize) -> f64 {
    -RADIUS + 2.0 * RADIUS * k as f64 / FINE as f64
}

/// Φ at the fine grid lines, with the ends at 0 and 1 (the outer cells reach to infinity).
fn cdf_table() -> &'static [f64] {
    static TABLE: OnceLock<Vec<f64>> = OnceLock::new();
    TABLE.get_or_init(|| {
        // Φ by composite Simpson integration of the density from −12 (Φ(−12) ≈ 2e-33), 64
        // sub-steps per grid line: accurate to ~1e-14.
        let density = |x: f64| (-0.5 * x * x).exp() / (2.0 * PI).sqrt();
        let simpson = |a: f64, b: f64, n: usize| {
            let h = (b - a) / n as f64;
            let mut s = density(a) + density(b);
            for k in 1..n {
                s += density(a + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
            }
            s * h / 3.0
        };
        let mut t = vec![0.0; FINE + 1];
        let mut acc = simpson(-12.0, grid_u(0), 4096);
        for (k, v) in t.iter_mut().enumerate().skip(1) {
            acc += simpson(grid_u(k - 1), grid_u(k), 64);
            *v = acc;
        }
        t[0] = 0.0;
        t[FINE] = 1.0;
        t
    })
}

/// Reusable buffers of [`ZoneSet::masses`] (classification cache of the grid points).
#[derive(Debug, Clone)]
pub struct MassWorkspace {
    generation: u32,
    stamp: Vec<u32>,
    class: Vec<u16>,
    deciding: Vec<Classified>,
    dirs: Vec<Vector3<f64>>,
    theta_stamp: Vec<u32>,
    theta_sc: Vec<(f64, f64)>,
    phi_stamp: Vec<u32>,
    phi_sc: Vec<(f64, f64)>,
    units: Vec<Vector3<f64>>,
    near_units: Vec<Vector3<f64>>,
    near_zones: Vec<usize>,
    dist: GazeDistribution,
    frame: TargetFrame,
}

impl Default for MassWorkspace {
    fn default() -> Self {
        let n = FINE + 1;
        Self {
            generation: 0,
            stamp: vec![0; n * n],
            class: vec![0; n * n],
            deciding: vec![
                Classified {
                    zone: 0,
                    margin: 0.0,
                };
                n * n
            ],
            dirs: vec![Vector3::zeros(); n * n],
            theta_stamp: vec![0; n],
            theta_sc: vec![(0.0, 1.0); n],
            phi_stamp: vec![0; n],
            phi_sc: vec![(0.0, 1.0); n],
            units: Vec::new(),
            near_units: Vec::new(),
            near_zones: Vec::new(),
            dist: GazeDistribution {
                theta: 0.0,
                phi: 0.0,
                sd_theta: 1.0,
                sd_phi: 1.0,
            },
            frame: TargetFrame::Camera,
        }
    }
}

impl MassWorkspace {
    fn begin(
        &mut self,
        zones: &ZoneSet,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head: &Point3<f64>,
    ) {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.theta_stamp.iter_mut().for_each(|s| *s = 0);
            self.phi_stamp.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
        self.dist = *d;
        self.frame = *frame;
        let mut units = std::mem::take(&mut self.units);
        zones.marker_directions(head, &mut units);
        // The markers that can own a direction of the quadrature square: the square lies within
        // ρ of the mean direction d0 (ρ from its mapped corners and edge midpoints, with a
        // margin); a direction's nearest marker is within ρ + (ρ + a0) of d0 (a0: the nearest
        // marker to d0) and a cell reaches at most the cut-off from its marker, so markers
        // farther than min(2ρ + a0, ρ + cut-off) never win: the result is exact.
        let dir = |u: f64, v: f64| {
            let (st, ct) = (d.theta + d.sd_theta * u).sin_cos();
            let (sp, cp) = (d.phi + d.sd_phi * v).sin_cos();
            to_camera(frame, -cp * st, sp, -cp * ct)
        };
        let d0 = dir(0.0, 0.0);
        let mut rho = 0.0f64;
        for (u, v) in [
            (1.0, 1.0),
            (1.0, -1.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 1.0),
            (0.0, -1.0),
        ] {
            rho = rho.max(d0.angle(&dir(RADIUS * u, RADIUS * v)));
        }
        let rho = 1.25 * rho + 1e-3;
        self.near_units.clear();
        self.near_zones.clear();
        if rho < 1.0 {
            let a0 = units
                .iter()
                .map(|u| d0.angle(u))
                .fold(f64::INFINITY, f64::min);
            let reach = (2.0 * rho + a0).min(rho + zones.cutoff_rad);
            for (u, z) in units.iter().zip(&zones.marker_zone) {
                if d0.angle(u) <= reach {
                    self.near_units.push(*u);
                    self.near_zones.push(*z);
                }
            }
        } else {
            self.near_units.extend_from_slice(&units);
            self.near_zones.extend_from_slice(&zones.marker_zone);
        }
        self.units = units;
    }

    fn class(&mut self, zones: &ZoneSet, a: usize, b: usize) -> usize {
        let idx = a * (FINE + 1) + b;
        if self.stamp[idx] == self.generation {
            return self.class[idx] as usize;
        }
        if self.theta_stamp[a] != self.generation {
            self.theta_sc[a] = (self.dist.theta + self.dist.sd_theta * grid_u(a)).sin_cos();
            self.theta_stamp[a] = self.generation;
        }
        if self.phi_stamp[b] != self.generation {
            self.phi_sc[b] = (self.dist.phi + self.dist.sd_phi * grid_u(b)).sin_cos();
            self.phi_stamp[b] = self.generation;
        }
        let (st, ct) = self.theta_sc[a];
        let (sp, cp) = self.phi_sc[b];
        let d = to_camera(&self.frame, -cp * st, sp, -cp * ct);
        let c = if zones.polygons.is_empty() {
            zones.classify_with_margin(&d, &self.near_units, &self.near_zones)
        } else {
            // Polygon zones: no margin is computed; uniform corners are taken as uniform.
            Classified {
                zone: zones.classify_among(&d, &self.near_units, &self.near_zones),
                margin: f64::INFINITY,
            }
        };
        self.stamp[idx] = self.generation;
        self.class[idx] = c.zone as u16;
        self.deciding[idx] = c;
        self.dirs[idx] = d;
        c.zone
    }

    /// Whether a cell whose corners share a zone certainly has that zone throughout: every
    /// point of the cell is within half its longer diagonal (chord, with 10% for the cell's
    /// curvature) of a corner, and each corner's margin is larger than that.
    fn certified(&self, a0: usize, a1: usize, b0: usize, b1: usize) -> bool {
        let at = |a: usize, b: usize| a * (FINE + 1) + b;
        let (p00, p10, p01, p11) = (at(a0, b0), at(a1, b0), at(a0, b1), at(a1, b1));
        let diagonal = (self.dirs[p00] - self.dirs[p11])
            .norm()
            .max((self.dirs[p10] - self.dirs[p01]).norm());
        let needed = 0.55 * diagonal;
        [p00, p10, p01, p11]
            .iter()
            .all(|&p| self.deciding[p].margin > needed)
    }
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
