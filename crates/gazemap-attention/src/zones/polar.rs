//! The zone masses by polar integration in the normalized coordinates of the predicted
//! Gaussian (the method of [`ZoneSet::masses`]; the reference grid of [`super::quadrature`]
//! checks it).
//!
//! In `u = (θ − μθ)/σθ`, `v = (φ − μφ)/σφ` the Gaussian is the standard one, and along the ray
//! of angle α its mass between radii `r0 < r1` is exactly `(e^{−r0²/2} − e^{−r1²/2}) dα/2π`.
//! Along a ray a zone is therefore a sum of closed forms once the radii where the ray crosses
//! a zone boundary are known. They are found by sphere tracing with the classification's
//! margin (the camera-frame angle a direction can move without changing zone, turned into a
//! radius step by the ray's angular speed, a Lipschitz bound of the map to the camera frame),
//! probes of 0.25 σ where the margin is small (with the midpoint checked when the margins do
//! not certify a probe), and, where the zone changes, the root of the zone's continuous
//! boundary function (best cosine to one of its markers minus the best cosine to another
//! zone's marker or to the cut-off) by the Illinois method, to 1e-7 σ. The rays are integrated
//! over α by adaptive Simpson's rule from 8 base intervals, split while the midpoint ray
//! differs from the interpolation of its neighbours (per-interval estimate 4e-4, at most 8
//! levels: a boundary through the mean, where the per-ray masses jump, is resolved to 1/2048
//! of the circle). A frame whose mean's margin exceeds the whole disk's angular radius takes
//! one classification. Zone sets with polygons use the reference grid.

use std::f64::consts::PI;

use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use super::quadrature::GridWorkspace;
use super::{Classified, ZoneSet, to_camera};

/// Radius of the integration disk, in standard deviations (the mass beyond, e^{−18} ≈ 1.5e-8,
/// goes to the zone at the end of each ray).
const R_MAX: f64 = 6.0;
/// Base intervals of the ray angle α for a round Gaussian; an elongated one gets this many
/// times its axis ratio (up to 8 times): in the normalized coordinates its zones' features
/// are squeezed into narrow ranges of α.
const BASE_INTERVALS: usize = 8;
/// Most halvings of a base interval.
const MAX_DEPTH: usize = 8;
/// Largest accepted `w · max_z |F_z(mid) − (F_z(a) + F_z(b))/2|` of an interval of weight `w`.
const INTERVAL_TOL: f64 = 4e-4;
/// Probe step along a ray where the margin is small, in standard deviations.
const PROBE: f64 = 0.25;
/// Width of the bracket of a boundary crossing, in standard deviations.
const ROOT_TOL: f64 = 1e-7;
/// Most steps along one ray (a guard; a ray takes about 5–30).
const MAX_STEPS: usize = 400;

/// Reusable buffers of [`ZoneSet::masses`].
#[derive(Debug, Clone, Default)]
pub struct MassWorkspace {
    units: Vec<Vector3<f64>>,
    near_units: Vec<Vector3<f64>>,
    near_zones: Vec<usize>,
    arena: Vec<f64>,
    grid: Option<Box<GridWorkspace>>,
}

impl MassWorkspace {
    fn grid(&mut self) -> &mut GridWorkspace {
        self.grid.get_or_insert_with(Box::default)
    }
}

/// One frame's integration: the Gaussian, the frame map and the markers that can win.
struct Polar<'a> {
    zones: &'a ZoneSet,
    d: GazeDistribution,
    frame: TargetFrame,
    /// Lipschitz constant of the map from model directions to camera directions.
    lipschitz: f64,
    units: &'a [Vector3<f64>],
    zone_of: &'a [usize],
    centre: Classified,
}

impl Polar<'_> {
    fn dir(&self, r: f64, ca: f64, sa: f64) -> Vector3<f64> {
        let (st, ct) = (self.d.theta + self.d.sd_theta * r * ca).sin_cos();
        let (sp, cp) = (self.d.phi + self.d.sd_phi * r * sa).sin_cos();
        to_camera(&self.frame, -cp * st, sp, -cp * ct)
    }

    fn classify(&self, d: &Vector3<f64>) -> Classified {
        self.zones.classify_with_margin(d, self.units, self.zone_of)
    }

    /// The boundary function of zone `z`: positive inside, negative outside, continuous.
    fn boundary(&self, z: usize, d: &Vector3<f64>) -> f64 {
        let (mut inside, mut outside) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (u, &zu) in self.units.iter().zip(self.zone_of) {
            let c = d.dot(u);
            if zu == z {
                inside = inside.max(c);
            } else {
                outside = outside.max(c);
            }
        }
        if Some(z) == self.zones.elsewhere {
            // No marker belongs to "elsewhere": `outside` is the best of all.
            return self.zones.cutoff_cos - outside;
        }
        // Without "elsewhere" the cut-off is π (checked when the set is built): no constraint.
        (inside - outside).min(inside - self.zones.cutoff_cos)
    }

    /// The bracket `(a, b)` of the crossing out of zone `z` between radii `lo` (in `z`) and
    /// `hi` (not in `z`), narrower than [`ROOT_TOL`] (Illinois method on the boundary
    /// function).
    fn crossing(&self, z: usize, lo: f64, hi: f64, ca: f64, sa: f64) -> (f64, f64) {
        let (mut a, mut b) = (lo, hi);
        let mut ga = self.boundary(z, &self.dir(a, ca, sa));
        let mut gb = self.boundary(z, &self.dir(b, ca, sa));
        if ga < 0.0 || gb >= 0.0 {
            // A tie of the classification at an end: the bracket is as good as it gets.
            return if ga < 0.0 { (a, a) } else { (b, b) };
        }
        let mut side = 0i8;
        for _ in 0..60 {
            if b - a < ROOT_TOL {
                break;
            }
            let mut x = (a * gb - b * ga) / (gb - ga);
            if !(x > a && x < b) {
                x = 0.5 * (a + b);
            }
            let gx = self.boundary(z, &self.dir(x, ca, sa));
            if gx >= 0.0 {
                a = x;
                ga = gx;
                if side == 1 {
                    gb *= 0.5;
                }
                side = 1;
            } else {
                b = x;
                gb = gx;
                if side == -1 {
                    ga *= 0.5;
                }
                side = -1;
            }
            // Regula falsi pins one end; when the step is tiny, straddle the root.
            if b - a >= ROOT_TOL && (b - a) < 1e-3 {
                let probe = if side == 1 {
                    (a + ROOT_TOL).min(b)
                } else {
                    (b - ROOT_TOL).max(a)
                };
                let gp = self.boundary(z, &self.dir(probe, ca, sa));
                if gp >= 0.0 {
                    a = probe;
                    ga = gp;
                } else {
                    b = probe;
                    gb = gp;
                }
            }
        }
        (a, b)
    }

    /// The masses of the ray of angle α (`out[z]`: the ray's share of zone `z`, summing to 1).
    fn ray(&self, alpha: f64, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let (sa, ca) = alpha.sin_cos();
        // Camera-frame angle per unit of r along this ray.
        let speed =
            self.lipschitz * (self.d.sd_theta * ca).hypot(self.d.sd_phi * sa) * (1.0 + 1e-9);
        let mut r = 0.0;
        let mut c = self.centre;
        let mut e = 1.0; // e^{−r²/2}
        let tail = |r: f64| (-0.5 * r * r).exp();
        for _ in 0..MAX_STEPS {
            if r >= R_MAX {
                break;
            }
            let reach = c.margin.max(0.0) / speed;
            if reach >= PROBE {
                // No boundary within the margin.
                let r1 = (r + reach).min(R_MAX);
                let e1 = tail(r1);
                out[c.zone] += e - e1;
                e = e1;
                r = r1;
                if r < R_MAX {
                    let next = self.classify(&self.dir(r, ca, sa));
                    // Certified: the same zone (a tie on the boundary is taken as it).
                    c = Classified {
                        zone: c.zone,
                        margin: if next.zone == c.zone {
                            next.margin
                        } else {
                            0.0
                        },
                    };
                }
                continue;
            }
            let r1 = (r + PROBE).min(R_MAX);
            let c1 = self.classify(&self.dir(r1, ca, sa));
            let mut change = (c1.zone != c.zone).then_some(r1);
            if change.is_none() && c.margin.max(0.0) + c1.margin.max(0.0) < speed * (r1 - r) {
                // Not certified: the midpoint may be in another zone.
                let rm = 0.5 * (r + r1);
                if self.classify(&self.dir(rm, ca, sa)).zone != c.zone {
                    change = Some(rm);
                }
            }
            let Some(hi) = change else {
                let e1 = tail(r1);
                out[c.zone] += e - e1;
                e = e1;
                r = r1;
                c = c1;
                continue;
            };
            let (a, b) = self.crossing(c.zone, r, hi, ca, sa);
            let x = 0.5 * (a + b);
            let ex = tail(x);
            out[c.zone] += e - ex;
            e = ex;
            // Continue from the far side of the crossing.
            r = b.max(x);
            let next = self.classify(&self.dir(r, ca, sa));
            c = if next.zone == c.zone {
                // A tie at the bracket's end: step on past it.
                r = (r + ROOT_TOL).min(R_MAX);
                self.classify(&self.dir(r, ca, sa))
            } else {
                next
            };
        }
        out[c.zone] += e;
    }
}

impl ZoneSet {
    /// The probability mass of a predicted distribution in each zone (sums to 1), written into
    /// `out` (length [`ZoneSet::len`]). `head_camera` is the measured head position (apex of
    /// the marker cells), `frame` the map of the model's angle space to the camera frame.
    /// Polar integration with exact radial masses (module `zones::polar`); zone sets with
    /// polygons use the reference grid ([`ZoneSet::masses_reference`]).
    pub fn masses(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        if !self.polygons.is_empty() || self.marker_positions.is_empty() {
            self.masses_reference(d, frame, head_camera, work, out);
            return;
        }
        out.iter_mut().for_each(|v| *v = 0.0);
        let mut units = std::mem::take(&mut work.units);
        let mut near_units = std::mem::take(&mut work.near_units);
        let mut near_zones = std::mem::take(&mut work.near_zones);
        self.marker_directions(head_camera, &mut units);
        let dir = |u: f64, v: f64| {
            let (st, ct) = (d.theta + d.sd_theta * u).sin_cos();
            let (sp, cp) = (d.phi + d.sd_phi * v).sin_cos();
            to_camera(frame, -cp * st, sp, -cp * ct)
        };
        let d0 = dir(0.0, 0.0);
        // The disk's angular radius, from 16 points of its rim, with a margin.
        let rho = (0..16)
            .map(|i| {
                let (s, c) = (i as f64 * PI / 8.0).sin_cos();
                d0.angle(&dir(R_MAX * c, R_MAX * s))
            })
            .fold(0.0f64, f64::max);
        self.near_markers(
            &d0,
            1.25 * rho + 1e-3,
            &units,
            &mut near_units,
            &mut near_zones,
        );
        let lipschitz = match frame {
            TargetFrame::Camera | TargetFrame::Rotated(_) => 1.0,
            // x ↦ Sx/|Sx| on unit vectors: |(I − ŷŷᵀ) S t| / |Sx| ≤ s_max / s_min.
            TargetFrame::Scaled(s) => s.abs().max() / s.abs().min(),
        };
        let mut p = Polar {
            zones: self,
            d: *d,
            frame: *frame,
            lipschitz,
            units: &near_units,
            zone_of: &near_zones,
            centre: Classified {
                zone: 0,
                margin: 0.0,
            },
        };
        p.centre = p.classify(&d0);
        let disk = lipschitz * R_MAX * d.sd_theta.max(d.sd_phi);
        if p.centre.margin > disk {
            // The whole disk is in the mean's zone.
            out[p.centre.zone] = 1.0;
        } else {
            let k = self.len();
            let ratio = (d.sd_theta / d.sd_phi).max(d.sd_phi / d.sd_theta);
            let base = BASE_INTERVALS * (ratio.ceil() as usize).clamp(1, 8);
            let arena = &mut work.arena;
            arena.clear();
            arena.resize(base * k, 0.0);
            let step = 2.0 * PI / base as f64;
            for (i, f) in arena.chunks_exact_mut(k).enumerate() {
                p.ray(i as f64 * step, f);
            }
            for i in 0..base {
                let next = (i + 1) % base;
                let a0 = i as f64 * step;
                interval(&p, arena, k, (a0, a0 + step), (i * k, next * k), 0, out);
            }
            let s: f64 = out.iter().sum();
            out.iter_mut().for_each(|v| *v /= s);
        }
        work.units = units;
        work.near_units = near_units;
        work.near_zones = near_zones;
    }

    /// The zone masses by the reference adaptive grid of the normalized square (2.5–5 times
    /// slower than [`ZoneSet::masses`]; the reference of its tests, and the method of
    /// zone sets with polygons). Sums to 1.
    pub fn masses_reference(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        self.masses_grid(d, frame, head_camera, work.grid(), out);
    }
}

/// Adaptive Simpson over the ray angle on `[a.0, a.1]`, whose end rays are at `arena[ends.0..]`
/// and `arena[ends.1..]` (k values each); adds the interval's masses to `out`.
fn interval(
    p: &Polar<'_>,
    arena: &mut Vec<f64>,
    k: usize,
    a: (f64, f64),
    ends: (usize, usize),
    depth: usize,
    out: &mut [f64],
) {
    let m = arena.len();
    let mid = 0.5 * (a.0 + a.1);
    arena.resize(m + k, 0.0);
    p.ray(mid, &mut arena[m..m + k]);
    let w = (a.1 - a.0) / (2.0 * PI);
    let err = (0..k)
        .map(|z| (arena[m + z] - 0.5 * (arena[ends.0 + z] + arena[ends.1 + z])).abs())
        .fold(0.0f64, f64::max)
        * w;
    if err <= INTERVAL_TOL || depth >= MAX_DEPTH {
        for (z, o) in out.iter_mut().enumerate() {
            *o += w * (arena[ends.0 + z] + 4.0 * arena[m + z] + arena[ends.1 + z]) / 6.0;
        }
    } else {
        interval(p, arena, k, (a.0, mid), (ends.0, m), depth + 1, out);
        interval(p, arena, k, (mid, a.1), (m, ends.1), depth + 1, out);
    }
    arena.truncate(m);
}
