//! The zone masses by contour integrals over the marker cells' boundaries (the method of
//! [`ZoneSet::masses_of`] for marker cells; the columns of module `columns` are its fallback
//! and, converged, its reference).
//!
//! **The identity.** In the whitened plane `z = L⁻¹((θ, φ) − μ)` of the predicted Gaussian
//! (`LLᵀ` its covariance), the standard normal's mass in a region R is, by Green's theorem with
//! the radial field whose divergence is the density, `(1/2π) ∮_∂R (1 − e^{−|z|²/2}) dα`, α the
//! polar angle of z, over the positively oriented boundary. Along a boundary curve `z(s)` the
//! integrand is `g(|z|²) (z × z')` with `g(t) = (1 − e^{−t/2}) / t` (entire): smooth
//! everywhere, through the mean too.
//!
//! **The boundaries.** A marker's cell is the set of directions (driver-camera frame, seen
//! from the head) closer to it than to any other marker and within the cut-off c. In the
//! gnomonic chart at the marker's direction `u` (basis `e1, e2`, `e1 × e2 = u`) the half-spaces
//! of its Delaunay neighbours within 2c (module `kinks`' triangulation, kept across frames) are
//! half-planes and the cut-off is the disk of radius tan c: the cell is a convex polygon cut
//! by a disk (built per frame by module `cells`), so its boundary is a cycle of great-circle
//! arcs (an edge shared with marker j) and cut-off arcs, counter-clockwise about `u`. A
//! great-circle arc is the chart's straight segment, `d(t) = p + t·q` for t ∈ [0, 1] (the
//! chart's points are directions up to scale); a cut-off arc is `d(s) = C + cos s·A + sin s·B`.
//! Both keep their form under the linear map to model space (the frame's map of angles), and
//! the integrand needs directions only up to scale (module `flux`):
//! `θ = atan2(−d_x, −d_z)`, `φ = atan2(d_y, |d_xz|)` with their derivatives in closed form. The
//! chart and the maps preserve orientation, so a zone's mass is the sum of its cells' contour
//! integrals: an edge between two cells of one zone is not integrated, an edge between zones
//! once (+ to one, − to the other), "elsewhere" is the rest. A cell is integrated in the branch
//! of θ centred on its marker's, so its contour is closed unless it winds around a pole; two
//! cells share an edge's integral only when their branches agree.
//!
//! **Beyond the poles.** The plane's points past φ = ∓π/2 are the directions of
//! `(θ + π, ∓π − φ)`: their mass in a cell is that of the reflected Gaussian (mean
//! `(μθ + π, ∓π − μφ)`, correlation −ρ) over the cell's chart, integrated with the prediction
//! when the mean is within 4.5 σφ of a pole (the mass left beyond is below 3.4e-6).
//!
//! **Around a pole.** A cell that holds a model pole (the nearest marker to the pole's
//! direction, within the cut-off) winds around it: in its branch of θ its boundary crosses the
//! seam θ = centre ± π once. That part is split at the crossing (closed form along an edge's
//! line, bisection along an arc; a gap of 1e-9 of the part either side), and the cell's region
//! of the plane is closed by three straight segments of (θ, φ): from the crossing's first side
//! to the pole's line φ = ∓π/2, along it to the other side, and up to the crossing again
//! (straight in every whitened plane; five-point Lobatto on pieces of whitened length 1). Such
//! a cell shares no edge's integral with its neighbours (each integrates its own side).
//!
//! **The quadrature.** Each curve is bisected (in its parameter) while the whitened length of
//! a part, estimated by the chord through its middle, exceeds [`LEAF`]; a part takes five-point
//! Gauss–Lobatto (its ends, its middle the length estimate's, and two new points). A part that
//! stays farther than [`FAR`] from the mean (its ends, or its ends and middle) takes the angle
//! Δα it subtends times one minus the mean of `e^{−r²/2}` (trapezoid on its ends, Simpson with
//! its middle; the term is below 1.1e-2 there). The parts are integrated breadth first: all
//! parts' ends are evaluated in one batch, then each round evaluates in one batch the middles of
//! the parts not far by their ends and the Lobatto points of those found short enough, by the
//! vectorized kernel of module `flux` (a cut-off arc's parts share their ends; an edge's ends
//! are evaluated per piece, with its own derivative). Against the columns converged to 1e-9 on
//! the study's frames the largest error is 5.2e-5 (docs/attention.md).
//!
//! **Where it does not apply** (the caller falls back to the columns, counted by reason): no
//! "elsewhere" zone, markers closer than 1e-6 rad, a cut-off of 60° or more, σθ above 40° (the
//! mass past θ = μθ ± π would be lost), a boundary whose bisection does not end, a cell that
//! crosses its branch's seam without holding a pole or holding one and crossing it other than
//! once, a cell's boundary that is not a
//! proper cycle, a shared edge outside the other cell's branch, and any zone out of
//! [−1e-6, 1 + 1e-6]. A cell certainly farther than [`SKIP`] from the mean (its marker's angle
//! less the cut-off, over the σ and the map's Lipschitz constant, in the camera frame and in
//! model space) is not built.

mod polygons;

use std::f64::consts::{PI, TAU};

use gazemap_study::model::TargetFrame;
use nalgebra::{Matrix3, Rotation3, Vector3};

use super::cells::{Cells, Edge, NONE};
use super::column::{atan2_fast, sin_cos_near};
use super::flux::{PLANES, Plane, Planes, Points, g_of};
use super::kinks::CellGeometry;
use super::{AngleGaussian, ZoneSet, to_camera};

/// Whitened radius beyond which a part of a boundary takes `Δα (1 − e^{−r²/2})` with the
/// tail term by the trapezoid or Simpson's rule (the term is below e^{−4.5} = 1.1e-2 there).
const FAR: f64 = 3.0;
/// Whitened distance beyond which a cell is not built (its mass is below e^{−5.5²/2} = 2.7e-7).
const SKIP: f64 = 5.5;
/// Largest whitened length of a part integrated by one five-point Gauss–Lobatto rule.
const LEAF: f64 = 3.0;
/// Most bisections of a curve (a part still longer is a seam or pole crossing: fallback).
const MAX_DEPTH: u32 = 16;

/// Five-point Gauss–Lobatto on [−1, 1]: the interior nodes ±√(3/7) (and 0, ±1), and the
/// weights of the ends, of ±√(3/7) and of the centre (Abramowitz & Stegun 25.4.32).
const LOBATTO_X: f64 = 0.654_653_670_707_977_1;
const LOBATTO_W: [f64; 3] = [0.1, 49.0 / 90.0, 32.0 / 45.0];

/// Why a frame's masses were handed to the columns.
#[derive(Debug, Clone, Copy)]
pub(super) enum Fallback {
    /// No "elsewhere", a cut-off of 60° or more, coincident markers, a degenerate map.
    Unsupported,
    /// A spread beyond θ = μθ ± π (σθ over 40°).
    Wide,
    /// A boundary's bisection did not end, or it crosses its branch's seam where no pole
    /// explains it.
    Bisection,
    /// A cell's boundary with the disk was not a proper cycle, or a zone's mass out of range.
    Topology,
}

/// Reusable buffers and counters of the contour masses.
#[derive(Debug, Clone, Default)]
pub(crate) struct ContourScratch {
    cells: Cells,
    near: Vec<bool>,
    branches: Vec<Branch>,
    points: Points,
    curves: Vec<Curve>,
    parts: Vec<Part>,
    middles: Vec<Middle>,
    leaves: Vec<Leaf>,
    /// Per cell: the φ of the model pole it holds (±π/2), if any.
    poles: Vec<Option<f64>>,
    /// Parts split at their branch's seam, their ends to evaluate.
    split: Vec<Part>,
    /// Each seam crossing: the cell, the point before it and the point after it.
    crossings: Vec<(usize, usize, usize)>,
    /// Shared edges counted for two zones: their end points and the other marker.
    checks: Vec<(usize, usize, usize)>,
    /// Frames whose masses the contours gave.
    pub(crate) frames: usize,
    /// Frames handed to the columns, by [`Fallback`].
    pub(crate) fallbacks: [usize; 4],
    /// Points of the boundaries evaluated.
    pub(crate) evaluations: usize,
    /// Frames with a cell around a model pole (closed through the pole's line).
    pub(crate) pole_frames: usize,
    /// The Delaunay triangulation of the marker directions (kept across frames).
    geometry: CellGeometry,
    /// The polygon zones' buffers (module `polygons`).
    polygons: polygons::PolygonScratch,
}

/// A curve of model-space directions (not unit) with its derivative: a great-circle edge as
/// the straight segment of the gnomonic chart, `d(t) = p + t·q` (the chart's points are
/// directions up to scale, and the map to model space is linear), a cut-off arc
/// `d(s) = c + cos s·a + sin s·b`, or a polygon's edge, straight in the camera frame's angles:
/// `d(s) = M·v(a + s·b)`, `v(θ, φ)` the camera direction of `(θ, φ)` and `M` the map to model
/// space.
#[derive(Debug, Clone, Copy)]
enum Curve {
    Line {
        p: Vector3<f64>,
        q: Vector3<f64>,
    },
    Arc {
        c: Vector3<f64>,
        a: Vector3<f64>,
        b: Vector3<f64>,
    },
    Angular {
        a: [f64; 2],
        b: [f64; 2],
        m: Matrix3<f64>,
    },
}

impl Curve {
    /// The direction and its derivative at the parameter `s`.
    fn at(&self, s: f64) -> ([f64; 3], [f64; 3]) {
        match self {
            Curve::Line { p, q } => ((p + q * s).into(), (*q).into()),
            Curve::Arc { c, a, b } => {
                let (sn, cs) = sin_cos_small(s);
                ((c + a * cs + b * sn).into(), (b * cs - a * sn).into())
            }
            Curve::Angular { a, b, m } => {
                let (st, ct) = (a[0] + s * b[0]).sin_cos();
                let (sp, cp) = (a[1] + s * b[1]).sin_cos();
                let v = Vector3::new(-cp * st, sp, -cp * ct);
                let dv = Vector3::new(-cp * ct, 0.0, cp * st) * b[0]
                    + Vector3::new(sp * st, cp, sp * ct) * b[1];
                ((m * v).into(), (m * dv).into())
            }
        }
    }
}

impl Curve {
    /// The parameter in `(s0, s1)` where the curve crosses the half-plane of directions of
    /// θ = `seam` (`d_x cos θ − d_z sin θ = 0` on the side `(−d_x, −d_z) ∥ (sin θ, cos θ)`),
    /// if it does there once.
    fn seam_crossing(&self, seam: f64, (s0, s1): (f64, f64)) -> Option<f64> {
        let (sn, cs) = seam.sin_cos();
        let h = |s: f64| {
            let (d, _) = self.at(s);
            d[0] * cs - d[2] * sn
        };
        let (h0, h1) = (h(s0), h(s1));
        if h0 * h1 >= 0.0 {
            return None;
        }
        let t = match self {
            // h is linear along a line.
            Curve::Line { .. } => s0 + (s1 - s0) * h0 / (h0 - h1),
            Curve::Arc { .. } | Curve::Angular { .. } => {
                let (mut lo, mut hi) = (s0, s1);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if h(mid) * h0 > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                0.5 * (lo + hi)
            }
        };
        let (d, _) = self.at(t);
        (t > s0 && t < s1 && -d[0] * sn - d[2] * cs > 0.0).then_some(t)
    }
}

/// The `∫ (1 − e^{−|z|²/2}) dα` of the straight segment from `za` to `zb` of a whitened plane:
/// five-point Lobatto on pieces of whitened length at most 1 (the closure of a cell around a
/// pole, on few frames: scalar).
fn segment(za: [f64; 2], zb: [f64; 2]) -> f64 {
    let dz = [zb[0] - za[0], zb[1] - za[1]];
    let pieces = norm(dz).ceil().max(1.0) as usize;
    let h = 0.5 / pieces as f64;
    let at = |tau: f64| {
        let z = [za[0] + tau * dz[0], za[1] + tau * dz[1]];
        let t = dot(z, z);
        g_of(t, gazemap_gp::exp_neg(0.5 * t)) * cross(z, dz)
    };
    (0..pieces)
        .map(|k| {
            let m = (2 * k + 1) as f64 * h;
            h * (LOBATTO_W[0] * (at(m - h) + at(m + h))
                + LOBATTO_W[1] * (at(m - LOBATTO_X * h) + at(m + LOBATTO_X * h))
                + LOBATTO_W[2] * at(m))
        })
        .sum()
}

/// A cell's branch of θ: its centre, and each Gaussian's μθ in it.
type Branch = (f64, [f64; PLANES]);

/// No zone (a part counted for its owner only).
const NO_ZONE: usize = usize::MAX;

/// A part of a boundary curve to integrate: its curve (an index of
/// [`ContourScratch::curves`]) and parameter range, its end points (indices of
/// [`ContourScratch::points`], evaluated), the cell whose branch of θ it is integrated in,
/// the zones it counts for (+ `owner`, − `other`) and its depth of bisection.
#[derive(Debug, Clone, Copy)]
struct Part {
    curve: usize,
    s: (f64, f64),
    ends: (usize, usize),
    cell: usize,
    owner: usize,
    other: usize,
    depth: u32,
}

/// A part whose middle point `m` is being evaluated.
#[derive(Debug, Clone, Copy)]
struct Middle {
    part: Part,
    m: usize,
}

/// A part taking five-point Lobatto, its middle `m` and its points `±√(3/7)` (`left`,
/// `left + 1`) being evaluated.
#[derive(Debug, Clone, Copy)]
struct Leaf {
    part: Part,
    m: usize,
    left: usize,
}

/// The map of camera directions to model-space directions (not unit): the inverse of the
/// frame's map of angles.
enum ModelMap {
    Identity,
    Rotate(Rotation3<f64>),
    Scale(Vector3<f64>),
}

impl ModelMap {
    fn apply(&self, v: Vector3<f64>) -> Vector3<f64> {
        match self {
            ModelMap::Identity => v,
            ModelMap::Rotate(r) => r * v,
            ModelMap::Scale(inv) => v.component_mul(inv),
        }
    }

    /// The map as a matrix.
    fn matrix(&self) -> Matrix3<f64> {
        match self {
            ModelMap::Identity => Matrix3::identity(),
            ModelMap::Rotate(r) => *r.matrix(),
            ModelMap::Scale(inv) => Matrix3::from_diagonal(inv),
        }
    }
}

/// Whether the edge between the cells of markers `i` and `j` is integrated once for both (by
/// the lower marker; never within one zone): `j`'s cell is built, and both are integrated in
/// the same branches of θ, neither around a pole.
fn shares_edge(
    (near, branches, poles): (&[bool], &[Branch], &[Option<f64>]),
    i: usize,
    j: usize,
) -> bool {
    near[j]
        && branches[j].1 == branches[i].1
        && (branches[j].0 - branches[i].0).abs() < 0.5 * PI
        && poles[i].is_none()
        && poles[j].is_none()
}

/// `a + 2πk` nearest to `centre`.
fn wrap_near(a: f64, centre: f64) -> f64 {
    // round(k) by a truncating cast (no libm call).
    let k = (a - centre) / TAU;
    a - TAU * ((k + 0.5f64.copysign(k)) as i64 as f64)
}

/// Adds a part's `∫ (1 − e^{−|z|²/2}) dα` to its zones.
fn count(out: &mut [f64], part: &Part, value: f64) {
    out[part.owner] += value;
    if part.other != NO_ZONE {
        out[part.other] -= value;
    }
}

/// Whether a part stays farther than [`FAR`] from every Gaussian's mean by its ends alone (a
/// chord of an arc of at most a quarter turn: the arc bulges by at most a quarter of its chord).
fn far_by_ends(pts: &Points, n: usize, (i0, i1): (usize, usize)) -> bool {
    (0..n).all(|p| {
        let r = &pts.planes[p].r;
        r[i0].min(r[i1]) - 0.75 * dist(pts.z(p, i0), pts.z(p, i1)) > FAR
    })
}

/// A far part's `∫ (1 − e^{−|z|²/2}) dα`: the angle Δα it subtends, less `e^{−r²/2} Δα`
/// by the trapezoid rule on its ends, or Simpson's with its middle `m`.
fn far_part(pts: &Points, n: usize, (i0, i1): (usize, usize), m: Option<usize>) -> f64 {
    (0..n)
        .map(|p| {
            let (z0, z1) = (pts.z(p, i0), pts.z(p, i1));
            let tail = &pts.planes[p].tail;
            let angle = atan2_fast(cross(z0, z1), dot(z0, z1));
            let ends = tail[i0] + tail[i1];
            let mean = match m {
                Some(m) => (ends + 4.0 * tail[m]) / 6.0,
                None => 0.5 * ends,
            };
            angle * (1.0 - mean)
        })
        .sum()
}

/// Integrates the parts of `s.parts` (their ends evaluated) into `out`, breadth first: each
/// round evaluates, in one batch, the middles of the parts not far by their ends and the
/// Lobatto points of the parts found short enough; a part longer than [`LEAF`] is bisected into
/// the next round. `Err` where a bisection does not end or a value is not finite.
fn integrate(
    s: &mut ContourScratch,
    g: &Planes,
    zone_of: &[usize],
    out: &mut [f64],
) -> Result<(), Fallback> {
    let ContourScratch {
        points: pts,
        curves,
        parts,
        middles,
        leaves,
        branches,
        poles,
        split,
        crossings,
        ..
    } = s;
    let n = g.n;
    crossings.clear();
    loop {
        for part in parts.drain(..) {
            let (i0, i1) = part.ends;
            if (pts.theta[i1] - pts.theta[i0]).abs() > PI {
                // The part crosses its branch's seam: only a cell around a pole's boundary
                // does, and it is split there (closed through the pole below).
                let seam = branches[part.cell].0 + PI;
                let t = poles[part.cell]
                    .and_then(|_| curves[part.curve].seam_crossing(seam, part.s))
                    .ok_or(Fallback::Bisection)?;
                let gap = 1e-9 * (part.s.1 - part.s.0);
                let k = &curves[part.curve];
                let branch = branches[part.cell];
                let (d, dd) = k.at(t - gap);
                let before = pts.push(d, dd, branch);
                let (d, dd) = k.at(t + gap);
                let after = pts.push(d, dd, branch);
                crossings.push((part.cell, before, after));
                split.push(Part {
                    s: (part.s.0, t - gap),
                    ends: (i0, before),
                    ..part
                });
                split.push(Part {
                    s: (t + gap, part.s.1),
                    ends: (after, i1),
                    ..part
                });
                continue;
            }
            if far_by_ends(pts, n, part.ends) {
                count(out, &part, far_part(pts, n, part.ends, None));
                continue;
            }
            let (d, dd) = curves[part.curve].at(0.5 * (part.s.0 + part.s.1));
            let m = pts.push(d, dd, branches[part.cell]);
            middles.push(Middle { part, m });
        }
        if middles.is_empty() && leaves.is_empty() && split.is_empty() {
            return closures(pts, g, (branches, poles, zone_of), crossings, out);
        }
        pts.evaluate(g);
        parts.append(split);
        for Leaf { part, m, left } in leaves.drain(..) {
            let f = &pts.flux;
            let h = 0.5 * (part.s.1 - part.s.0);
            let v = h
                * (LOBATTO_W[0] * (f[part.ends.0] + f[part.ends.1])
                    + LOBATTO_W[1] * (f[left] + f[left + 1])
                    + LOBATTO_W[2] * f[m]);
            if !v.is_finite() {
                return Err(Fallback::Bisection);
            }
            count(out, &part, v);
        }
        for Middle { part, m } in middles.drain(..) {
            // The part's whitened length and nearest approach, the worst over the Gaussians.
            let (i0, i1) = part.ends;
            let (mut length, mut far) = (0.0f64, true);
            for p in 0..n {
                let (z0, zm, z1) = (pts.z(p, i0), pts.z(p, m), pts.z(p, i1));
                let r = &pts.planes[p].r;
                let l = dist(z0, zm) + dist(zm, z1);
                length = length.max(l);
                far &= r[i0].min(r[m]).min(r[i1]) - 0.5 * l > FAR;
            }
            if far {
                // Δα: the part subtends less than π (it stays farther than its length).
                count(out, &part, far_part(pts, n, part.ends, Some(m)));
            } else if length > LEAF {
                if part.depth >= MAX_DEPTH {
                    return Err(Fallback::Bisection);
                }
                let sm = 0.5 * (part.s.0 + part.s.1);
                let depth = part.depth + 1;
                parts.push(Part {
                    s: (part.s.0, sm),
                    ends: (i0, m),
                    depth,
                    ..part
                });
                parts.push(Part {
                    s: (sm, part.s.1),
                    ends: (m, i1),
                    depth,
                    ..part
                });
            } else {
                // Five-point Lobatto: the ends, the middle and ±√(3/7) of the half-width.
                let sm = 0.5 * (part.s.0 + part.s.1);
                let x = LOBATTO_X * 0.5 * (part.s.1 - part.s.0);
                let (k, branch) = (&curves[part.curve], branches[part.cell]);
                let (d, dd) = k.at(sm - x);
                let left = pts.push(d, dd, branch);
                let (d, dd) = k.at(sm + x);
                pts.push(d, dd, branch);
                leaves.push(Leaf { part, m, left });
            }
        }
    }
}

/// The closures of the cells around a pole into `out`: each such cell's boundary crosses its
/// branch's seam once (else `Err`), and its region of the plane is closed from the crossing's
/// far side down to the pole's line, along it, and up to the near side (straight segments in
/// (θ, φ), so in every whitened plane).
fn closures(
    pts: &Points,
    g: &Planes,
    (branches, poles, zone_of): (&[Branch], &[Option<f64>], &[usize]),
    crossings: &[(usize, usize, usize)],
    out: &mut [f64],
) -> Result<(), Fallback> {
    for (cell, pole) in poles.iter().enumerate() {
        let Some(pole) = *pole else { continue };
        let mut on_cell = crossings.iter().filter(|c| c.0 == cell);
        let (Some(&(_, before, after)), None) = (on_cell.next(), on_cell.next()) else {
            return Err(Fallback::Bisection);
        };
        let (ta, tb) = (pts.theta[before], pts.theta[after]);
        let path = [
            (ta, pts.phi[before]),
            (ta, pole),
            (tb, pole),
            (tb, pts.phi[after]),
        ];
        let mut total = 0.0;
        for (p, mean) in g.planes[..g.n].iter().zip(branches[cell].1) {
            let whiten = |(t, f): (f64, f64)| {
                let a = (t - mean) * p.inv_sd.0;
                [a, p.k * ((f - p.mu.1) * p.inv_sd.1 - p.rho * a)]
            };
            total += path
                .windows(2)
                .map(|w| segment(whiten(w[0]), whiten(w[1])))
                .sum::<f64>();
        }
        if !total.is_finite() {
            return Err(Fallback::Bisection);
        }
        out[zone_of[cell]] += total;
    }
    Ok(())
}

/// `(sin x, cos x)` for the curves' parameters (within 2 rad): the Taylor polynomials of
/// [`sin_cos_near`] within 1 rad, their double angle within 2, std's beyond.
fn sin_cos_small(x: f64) -> (f64, f64) {
    if x.abs() <= 1.0 {
        sin_cos_near(x)
    } else if x.abs() <= 2.0 {
        let (s, c) = sin_cos_near(0.5 * x);
        (2.0 * s * c, (c - s) * (c + s))
    } else {
        x.sin_cos()
    }
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn norm(a: [f64; 2]) -> f64 {
    dot(a, a).sqrt()
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    norm([a[0] - b[0], a[1] - b[1]])
}

impl ContourScratch {
    /// Counts a frame's outcome of [`masses`]: whether the contours gave its masses; if not,
    /// `out` is cleared for the columns.
    pub(super) fn record(&mut self, outcome: Result<(), Fallback>, out: &mut [f64]) -> bool {
        match outcome {
            Ok(()) => {
                self.frames += 1;
                true
            }
            Err(why) => {
                self.fallbacks[why as usize] += 1;
                out.iter_mut().for_each(|v| *v = 0.0);
                false
            }
        }
    }
}

/// The zone masses of `g` by the cells' contours into `out` (sums to 1), or why the method
/// does not apply (module docs; the caller takes the columns after
/// [`ContourScratch::record`]). `units`: the unit directions from the head to the markers
/// (camera frame); `spread`: the Lipschitz constant of the map from model to camera directions
/// and the largest principal σ.
pub(super) fn masses(
    zones: &ZoneSet,
    g: &AngleGaussian,
    frame: &TargetFrame,
    units: &[Vector3<f64>],
    spread: (f64, f64),
    s: &mut ContourScratch,
    out: &mut [f64],
) -> Result<(), Fallback> {
    let elsewhere = zones.elsewhere.ok_or(Fallback::Unsupported)?;
    let d = &g.dist;
    let c = zones.cutoff_rad;
    if c >= PI / 3.0 || units.len() != zones.marker_zone.len() {
        return Err(Fallback::Unsupported);
    }
    // The mass beyond θ = μθ ± π would be lost.
    if PI < 4.5 * d.sd_theta {
        return Err(Fallback::Wide);
    }
    let map = match frame {
        TargetFrame::Camera => ModelMap::Identity,
        TargetFrame::Rotated(r) => ModelMap::Rotate(r.inverse()),
        TargetFrame::Scaled(sc) if sc.min() > 0.0 => ModelMap::Scale(sc.map(|x| 1.0 / x)),
        TargetFrame::Scaled(_) => return Err(Fallback::Unsupported),
    };
    let to_model = |v: Vector3<f64>| map.apply(v);
    // Beyond a pole (φ = ∓π/2) the plane's directions are those of (θ + π, ∓π − φ): the mass
    // there is that of the reflected Gaussian (mean (μθ + π, ∓π − μφ), correlation −ρ) over
    // the chart, integrated with the prediction where its mean is within 4.5 σφ of the pole
    // (the mass left beyond is below 3.4e-6).
    let plane = |mu, rho: f64| Plane {
        mu,
        inv_sd: (1.0 / d.sd_theta, 1.0 / d.sd_phi),
        rho,
        k: 1.0 / (1.0 - rho * rho).sqrt(),
    };
    let mut w = Planes {
        planes: [plane((d.theta, d.phi), g.rho); PLANES],
        n: 1,
    };
    for pole in [-0.5 * PI, 0.5 * PI] {
        if (pole - d.phi).abs() < 4.5 * d.sd_phi {
            w.planes[w.n] = plane((d.theta + PI, 2.0 * pole - d.phi), -g.rho);
            w.n += 1;
        }
    }
    let (st, ct) = d.theta.sin_cos();
    let (sp, cp) = d.phi.sin_cos();
    let mean = to_camera(frame, -cp * st, sp, -cp * ct);
    let ((sin_c, cos_c), tan_c) = (c.sin_cos(), c.tan());
    // The cells that can carry mass: within SKIP·reach of the cut-off circle in the camera
    // frame (the marker's angle to the mean at most c + SKIP·reach), and in model space (the
    // cap maps into the cap of radius κc about the marker's model direction, κ the map's
    // Lipschitz constant, and the plane's distance is at least the model sphere's).
    let (lipschitz, sd_max) = spread;
    let reach = lipschitz * sd_max;
    let near_cos = (c + SKIP * reach).min(PI).cos();
    let model_mean = to_model(mean).normalize();
    let model_cos = (c * lipschitz + SKIP * sd_max).min(PI).cos();
    s.near.clear();
    s.near.extend(units.iter().map(|u| {
        mean.dot(u) >= near_cos && model_mean.dot(&to_model(*u).normalize()) >= model_cos
    }));
    if units.is_empty() {
        // Polygons only: no cells.
        s.cells.cells.clear();
        s.cells.pieces.clear();
    } else {
        s.geometry.update(units);
        s.cells.build(units, c, &s.near, &s.geometry)?;
    }
    // Each cell is integrated in the branch of θ around its marker's (nearest μθ): its
    // boundary then never crosses the branch's seam unless it winds around a pole.
    // Two cells share an edge's integral only if their branches agree: the same branch of
    // every Gaussian's mean, and centres within π/2.
    s.branches.clear();
    s.branches.extend(units.iter().map(|u| {
        let m = to_model(*u);
        let centre = wrap_near(atan2_fast(-m.x, -m.z), d.theta);
        let mut means = [0.0; PLANES];
        for (mean, p) in means.iter_mut().zip(&w.planes[..w.n]) {
            *mean = wrap_near(p.mu.0, centre);
        }
        (centre, means)
    }));

    // The cells that hold a model pole (their boundary winds around it: closed through the
    // pole's line in the plane, module docs), and, for the shared edges, whether a cell does.
    s.poles.clear();
    s.poles.resize(units.len(), None);
    for pole in [-0.5 * PI, 0.5 * PI] {
        let at = to_camera(frame, 0.0, pole.sin(), 0.0).normalize();
        let nearest = units
            .iter()
            .enumerate()
            .max_by(|a, b| at.dot(a.1).total_cmp(&at.dot(b.1)));
        if let Some((i, u)) = nearest
            && at.dot(u) >= cos_c
            && s.near[i]
        {
            s.poles[i] = Some(pole);
        }
    }
    s.pole_frames += usize::from(s.poles.iter().any(Option::is_some));
    out.iter_mut().for_each(|v| *v = 0.0);
    let zone_of = &zones.marker_zone;
    s.points.clear();
    s.curves.clear();
    s.parts.clear();
    s.checks.clear();
    for (i, cell) in s.cells.cells.iter().enumerate() {
        if !s.near[i] {
            continue;
        }
        let branch = s.branches[i];
        let pieces = &s.cells.pieces[cell.first..cell.first + cell.len];
        let n = pieces.len();
        // The chart's point x is the direction u + x1·e1 + x2·e2 (not unit): in model space
        // mu + x1·me1 + x2·me2.
        let (mu, me1, me2) = (to_model(cell.u), to_model(cell.e1), to_model(cell.e2));
        let owner = zone_of[i];
        for (p, piece) in pieces.iter().enumerate() {
            // An edge shared with a built cell of the same branches is integrated once: by
            // the lower marker, for both zones (never within one zone). Otherwise (marker j's
            // cell not built, or integrated in another branch of θ) each cell integrates it
            // for itself.
            let shared = |j: usize| shares_edge((&s.near, &s.branches, &s.poles), i, j);
            let other = match piece.edge {
                Edge::Shared(j) if j == NONE || (shared(j) && (zone_of[j] == owner || j < i)) => {
                    continue;
                }
                Edge::Shared(j) if shared(j) => zone_of[j],
                Edge::Shared(_) | Edge::Cap | Edge::Circle => NO_ZONE,
            };
            let (x0, x1) = (piece.x, pieces[(p + 1) % n].x);
            let part = |curve, s, ends| Part {
                curve,
                s,
                ends,
                cell: i,
                owner,
                other,
                depth: 0,
            };
            let mut add = |curve: Curve, span: f64, start: Option<usize>| {
                let i0 = start.unwrap_or_else(|| {
                    let (d, dd) = curve.at(0.0);
                    s.points.push(d, dd, branch)
                });
                let (d, dd) = curve.at(span);
                let i1 = s.points.push(d, dd, branch);
                s.curves.push(curve);
                s.parts
                    .push(part(s.curves.len() - 1, (0.0, span), (i0, i1)));
                (i0, i1)
            };
            match piece.edge {
                Edge::Shared(j) => {
                    // The chart's segment from x0 to x1.
                    let line = Curve::Line {
                        p: mu + me1 * x0[0] + me2 * x0[1],
                        q: me1 * (x1[0] - x0[0]) + me2 * (x1[1] - x0[1]),
                    };
                    let (i0, i1) = add(line, 1.0, None);
                    // An edge counted for marker j's zone too must be in j's branch of θ.
                    if other != NO_ZONE {
                        s.checks.push((i0, i1, j));
                    }
                }
                Edge::Cap | Edge::Circle => {
                    // The cut-off circle cos c·u + sin c (cos s·e1 + sin s·e2), in parts of at
                    // most a radian, each parameterized from its start.
                    let span = match piece.edge {
                        Edge::Circle => TAU,
                        _ => atan2_fast(cross(x0, x1), dot(x0, x1)).rem_euclid(TAU),
                    };
                    let arcs = span.ceil().max(1.0) as usize;
                    let step = span / arcs as f64;
                    let (sin_step, cos_step) = sin_cos_small(step);
                    let mut dir = (x0[0] / tan_c, x0[1] / tan_c);
                    let mut start = None;
                    for _ in 0..arcs {
                        let arc = Curve::Arc {
                            c: mu * cos_c,
                            a: (me1 * dir.0 + me2 * dir.1) * sin_c,
                            b: (me2 * dir.0 - me1 * dir.1) * sin_c,
                        };
                        start = Some(add(arc, step, start).1);
                        dir = (
                            dir.0 * cos_step - dir.1 * sin_step,
                            dir.1 * cos_step + dir.0 * sin_step,
                        );
                    }
                }
            }
        }
    }
    if !zones.polygons.is_empty() {
        let geometry = polygons::Frame {
            frame,
            map: &map,
            planes: &w,
            units,
            cutoff: (cos_c, sin_c),
            elsewhere,
        };
        polygons::add_parts(zones, &geometry, s)?;
    }
    s.points.evaluate(&w);
    let theta = &s.points.theta;
    if s.checks.iter().any(|&(i0, i1, j)| {
        [theta[i0], theta[i1]]
            .iter()
            .any(|t| (t - s.branches[j].0).abs() >= PI)
    }) {
        return Err(Fallback::Topology);
    }
    integrate(s, &w, zone_of, out)?;
    s.evaluations += s.points.len();
    let mut total = 0.0;
    for (z, v) in out.iter_mut().enumerate() {
        if z == elsewhere {
            continue;
        }
        *v /= TAU;
        if !(-1e-6..=1.0 + 1e-6).contains(v) {
            return Err(Fallback::Topology);
        }
        *v = v.max(0.0);
        total += *v;
    }
    if total > 1.0 + 1e-6 {
        return Err(Fallback::Topology);
    }
    out[elsewhere] = (1.0 - total).max(0.0);
    let sum: f64 = out.iter().sum();
    out.iter_mut().for_each(|v| *v /= sum);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The straight segments' integrals around rectangles of the whitened plane against the
    /// rectangles' standard normal mass (`(Φ(x1) − Φ(x0))(Φ(y1) − Φ(y0))`, pinned from
    /// Python's `math.erf`, the C library's, with `Φ(x) = (1 + erf(x/√2))/2`), with and without
    /// the origin inside, long sides included.
    #[test]
    fn segments_around_a_rectangle_give_its_mass() {
        for ([x0, x1, y0, y1], mass) in [
            ([-1.3, 1.3, -1.3, 1.3], 0.650_279_396_921_594_8),
            ([-0.2, 2.5, -3.0, 0.4], 0.374_815_898_816_055_65),
            ([1.0, 2.0, -0.5, 0.7], 0.061_089_190_475_406_14),
            ([-9.0, 7.0, 0.1, 0.3], 0.078_083_584_911_823_64),
            ([-40.0, 40.0, -2.0, -1.0], 0.135_905_121_983_277_87),
        ] {
            let corners = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]];
            let total: f64 = corners.windows(2).map(|w| segment(w[0], w[1])).sum();
            // Five-point Lobatto on pieces of whitened length ≤ 1: about 1e-10 here.
            assert!(
                (total / TAU - mass).abs() < 1e-9,
                "[{x0}, {x1}] × [{y0}, {y1}]: {} vs {mass}",
                total / TAU
            );
        }
    }

    /// A line's and an arc's crossing of a seam half-plane, against the direction's θ there.
    #[test]
    fn the_seam_crossing_is_where_theta_is_the_seams() {
        // The seam θ = ±π is the half-plane d_x = 0, d_z > 0.
        let line = Curve::Line {
            p: Vector3::new(0.3, -0.9, 0.5),
            q: Vector3::new(-0.6, 0.1, 0.2),
        };
        let arc = Curve::Arc {
            c: Vector3::new(0.0, -0.9, 0.0),
            a: Vector3::new(0.35, 0.0, 0.0),
            b: Vector3::new(0.0, 0.05, 0.35),
        };
        for (curve, range) in [(line, (0.0, 1.0)), (arc, (0.0, 3.0))] {
            // θ = atan2(−d_x, −d_z) at the ends straddles the seam θ = π (±π).
            let theta = |s: f64| {
                let (d, _) = curve.at(s);
                (-d[0]).atan2(-d[2])
            };
            let t = curve.seam_crossing(PI, range).expect("a crossing");
            let (before, after) = (theta(t - 1e-6), theta(t + 1e-6));
            assert!(
                before.abs() > 3.0 && after.abs() > 3.0 && before * after < 0.0,
                "θ {before} and {after} about {t}"
            );
            // The plane d_x = 0 there is the half-plane of θ = ±π, not θ = 0's.
            assert_eq!(curve.seam_crossing(0.0, range), None);
            // Two crossings of the plane in the range (the arc's turn): none is taken.
            if let Curve::Arc { .. } = curve {
                assert_eq!(curve.seam_crossing(PI, (0.0, 6.0)), None);
            }
        }
    }

    #[test]
    fn the_small_sin_cos_matches_std() {
        let mut worst = 0.0f64;
        for i in 0..=20_000 {
            let t = -2.0 + 4.0 * i as f64 / 20_000.0;
            let (s, c) = sin_cos_small(t);
            worst = worst.max((s - t.sin()).abs()).max((c - t.cos()).abs());
        }
        assert!(worst < 1e-15, "sin/cos: {worst}");
    }
}
