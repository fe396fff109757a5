//! Polygon zones in the contour masses (module `super`): a zone drawn as an angular polygon of
//! the driver-camera frame (straight edges in θ, φ) is integrated along its edges, and the
//! marker cells give up what the polygons cover (the zones file's rule: polygons are cut out
//! of the marker cells).
//!
//! **The identity.** By Green's theorem a region's mass is the integral over its positively
//! oriented boundary, whatever the order of the boundary's pieces. A polygon P's zone takes
//! `∮∂P`; a cell C's zone takes `∮∂C − mass(C ∩ P)` for each polygon P it meets, with
//! `mass(C ∩ P) = ∫(∂C inside P) + ∫(∂P inside C)`: the cell's pieces are split where the
//! polygon's edges cross them, the polygon's edges where they cross the cell's pieces, and each
//! sub-piece is kept or left by the side of its middle. A polygon is taken counter-clockwise in
//! (θ, φ), the cells' orientation (`e_θ × e_φ` is the direction), and the parts of `C ∩ P` are
//! integrated in the cell's branch of θ, the polygon's own edges in a branch around its
//! centroid.
//!
//! **The crossings** are found along the polygon's edges: each edge is sampled at most every
//! 1/[`SAMPLES_PER_RAD`] radian (of θ, φ; the sphere's distance is never longer) with the
//! derivative, and a cell piece's function along it (`n·y` of a great-circle edge's plane,
//! `u·y − cos c` of the cut-off circle) is followed: a sign change between two samples brackets
//! a crossing, a sign change of its slope an extremum, which when it is across zero brackets two
//! (the edge grazes the piece); the Illinois method ends each. Three or more crossings of one
//! piece within a sample step (curves that wind about each other within 3°) are not looked
//! for. A sub-piece is then kept or left by its middle alone, so a missed crossing would cost
//! the whole sub-piece (`an_edge_grazing_a_cut_off_circle_crosses_it_twice` in the tests, the
//! defect of sign changes alone). The edges are integrated in parts over which their
//! model-space θ turns by at most [`MAX_TURN`] (many near a model pole).
//!
//! **Where it does not apply** (the reference grid takes the frame): a polygon that holds a
//! model pole or has a vertex within 0.1° of one, and a cell around a model pole that a polygon
//! may meet. A polygon whose image crosses its branch's seam falls back through the bisection
//! (`super::integrate`).

use std::f64::consts::{PI, TAU};

use gazemap_study::model::TargetFrame;
use nalgebra::Vector3;

use super::super::cells::{Edge, NONE, Piece};
use super::super::flux::{PLANES, Planes};
use super::super::{ZoneSet, point_in_polygon, to_camera};
use super::{
    Branch, ContourScratch, Curve, Fallback, ModelMap, NO_ZONE, Part, atan2_fast, cross, dot,
    shares_edge, wrap_near,
};

/// Samples per radian (of θ, φ) of a polygon's edge that bracket its crossings.
pub(super) const SAMPLES_PER_RAD: f64 = 20.0;

/// The largest turn of model-space θ (rad) along one part of a polygon's edge.
const MAX_TURN: f64 = 0.5;
/// The most parts of an edge (more: it winds too near a model pole; the grid).
const MAX_PARTS: usize = 256;

/// How far past a cell piece's end (in its parameter) a crossing still counts as on it.
const VERTEX_SLACK: f64 = 1e-9;

/// What the polygons' parts need of the frame.
pub(super) struct Frame<'a> {
    pub frame: &'a TargetFrame,
    pub map: &'a ModelMap,
    pub planes: &'a Planes,
    /// Unit directions from the head to the markers (camera frame).
    pub units: &'a [Vector3<f64>],
    /// cos c, sin c of the cut-off c.
    pub cutoff: (f64, f64),
    pub elsewhere: usize,
}

/// A polygon's edge: its start and its step in (θ, φ), and its samples (a range of
/// [`PolygonScratch::samples`]).
#[derive(Debug, Clone, Copy)]
struct EdgeSamples {
    a: [f64; 2],
    b: [f64; 2],
    /// Equal parts the edge is integrated in (one per [`MAX_TURN`] of its model-space θ).
    parts: usize,
    first: usize,
    len: usize,
}

/// Reusable buffers of the polygons' parts.
#[derive(Debug, Clone, Default)]
pub(super) struct PolygonScratch {
    /// The current polygon's vertices, counter-clockwise.
    vertices: Vec<[f64; 2]>,
    edges: Vec<EdgeSamples>,
    /// Edge samples: parameter, camera direction and its derivative along the edge.
    samples: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    /// Crossings of one cell with the polygon: (piece, parameter on the piece) and (edge,
    /// parameter on the edge).
    piece_cuts: Vec<(usize, f64)>,
    edge_cuts: Vec<(usize, f64)>,
    /// One curve's cut parameters, sorted.
    cuts: Vec<f64>,
    /// The cell's pieces.
    pieces: Vec<Piece>,
}

/// The camera direction of the angles `t = (θ, φ)`.
fn direction(t: [f64; 2]) -> Vector3<f64> {
    let (st, ct) = t[0].sin_cos();
    let (sp, cp) = t[1].sin_cos();
    Vector3::new(-cp * st, sp, -cp * ct)
}

/// The camera angles (θ, φ) of a direction.
fn angles(y: &Vector3<f64>) -> (f64, f64) {
    let n = y.norm();
    ((-y.x).atan2(-y.z), (y.y / n).clamp(-1.0, 1.0).asin())
}

/// The derivative of [`direction`] along `b`: `b_θ ∂v/∂θ + b_φ ∂v/∂φ` at `t`.
fn derivative(t: [f64; 2], b: [f64; 2]) -> Vector3<f64> {
    direction_and_derivative(t, b).1
}

/// [`direction`] and [`derivative`] at `t` (one `sin_cos` per angle).
fn direction_and_derivative(t: [f64; 2], b: [f64; 2]) -> (Vector3<f64>, Vector3<f64>) {
    let (st, ct) = t[0].sin_cos();
    let (sp, cp) = t[1].sin_cos();
    (
        Vector3::new(-cp * st, sp, -cp * ct),
        Vector3::new(-cp * ct, 0.0, cp * st) * b[0] + Vector3::new(sp * st, cp, sp * ct) * b[1],
    )
}

/// Where `f` vanishes between `lo` and `hi` (values `flo`, `fhi` of opposite signs): the
/// Illinois variant of regula falsi.
fn crossing(
    f: impl Fn(f64) -> f64,
    (mut lo, mut hi): (f64, f64),
    (mut flo, mut fhi): (f64, f64),
) -> f64 {
    let mut side = 0i8;
    for _ in 0..100 {
        if hi - lo <= 1e-15 {
            break;
        }
        let s = ((lo * fhi - hi * flo) / (fhi - flo)).clamp(lo, hi);
        let fs = f(s);
        if fs == 0.0 {
            return s;
        }
        if (fs > 0.0) == (fhi > 0.0) {
            hi = s;
            fhi = fs;
            if side == 1 {
                flo *= 0.5;
            }
            side = 1;
        } else {
            lo = s;
            flo = fs;
            if side == -1 {
                fhi *= 0.5;
            }
            side = -1;
        }
    }
    0.5 * (lo + hi)
}

/// Adds a part on `curve` over `range`, in the branch `cell`, for the zones `owner` (+) and
/// `other` (−), its ends evaluated.
fn add(
    s: &mut ContourScratch,
    curve: Curve,
    range: (f64, f64),
    cell: usize,
    zones: (usize, usize),
) {
    let branch = s.branches[cell];
    let (d, dd) = curve.at(range.0);
    let i0 = s.points.push(d, dd, branch);
    let (d, dd) = curve.at(range.1);
    let i1 = s.points.push(d, dd, branch);
    s.curves.push(curve);
    s.parts.push(Part {
        curve: s.curves.len() - 1,
        s: range,
        ends: (i0, i1),
        cell,
        owner: zones.0,
        other: zones.1,
        depth: 0,
    });
}

/// [`add`] of a polygon edge's range `r`, cut where it crosses the edge's `parts` equal parts.
fn add_edge(
    s: &mut ContourScratch,
    curve: Curve,
    r: (f64, f64),
    parts: usize,
    cell: usize,
    zones: (usize, usize),
) {
    let n = parts as f64;
    let (first, last) = ((r.0 * n).floor() as usize + 1, (r.1 * n).ceil() as usize);
    let mut from = r.0;
    for k in first..last {
        let to = k as f64 / n;
        if to > from {
            add(s, curve, (from, to), cell, zones);
            from = to;
        }
    }
    if r.1 > from {
        add(s, curve, (from, r.1), cell, zones);
    }
}

/// Adds the parts of the polygon zones to `s` (after the cells'): each polygon's edges for
/// its zone, and for each built cell a polygon may meet, `−mass(C ∩ P)` for the cell's zone
/// (module docs). `Err` where the method does not apply.
pub(super) fn add_parts(
    zones: &ZoneSet,
    f: &Frame<'_>,
    s: &mut ContourScratch,
) -> Result<(), Fallback> {
    let m = f.map.matrix();
    let to_model = |v: Vector3<f64>| f.map.apply(v);
    let (cos_c, sin_c) = f.cutoff;
    let d_theta = f.planes.planes[0].mu.0;
    // The model poles in the camera frame's angles.
    let poles = [-0.5 * PI, 0.5 * PI].map(|p| angles(&to_camera(f.frame, 0.0, p.sin(), 0.0)));
    let near_pole = (0.1f64).to_radians().cos();
    for (zone, polygon) in &zones.polygons {
        let mut ps = std::mem::take(&mut s.polygons);
        ps.vertices.clear();
        ps.vertices.extend_from_slice(polygon);
        // Counter-clockwise in (θ, φ): twice the signed area is positive.
        let n = ps.vertices.len();
        let area2: f64 = (0..n)
            .map(|k| {
                let (p, q) = (ps.vertices[k], ps.vertices[(k + 1) % n]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum();
        if area2 < 0.0 {
            ps.vertices.reverse();
        }
        if poles
            .iter()
            .any(|&(t, p)| point_in_polygon(&ps.vertices, t, p))
            || ps.vertices.iter().any(|&v| {
                let y = to_model(direction(v));
                y.y.abs() > near_pole * y.norm()
            })
        {
            s.polygons = ps;
            return Err(Fallback::Unsupported);
        }
        // The edges' samples, and the longest step between two (for the quick rejection).
        ps.edges.clear();
        ps.samples.clear();
        let mut step = 0.0f64;
        for k in 0..n {
            let (a, q) = (ps.vertices[k], ps.vertices[(k + 1) % n]);
            let b = [q[0] - a[0], q[1] - a[1]];
            let length = b[0].hypot(b[1]);
            let count = ((length * SAMPLES_PER_RAD).ceil() as usize).max(2);
            step = step.max(length / count as f64);
            let first = ps.samples.len();
            // The turn of model-space θ along the edge.
            let (mut turn, mut last) = (0.0f64, None);
            for j in 0..=count {
                let t = j as f64 / count as f64;
                let (y, dy) = direction_and_derivative([a[0] + t * b[0], a[1] + t * b[1]], b);
                let my = to_model(y);
                let theta = atan2_fast(-my.x, -my.z);
                if let Some(prev) = last {
                    turn += wrap_near(theta - prev, 0.0).abs();
                }
                last = Some(theta);
                ps.samples.push((t, y, dy));
            }
            // Parts of at most MAX_TURN of model θ (the far parts' chord bound, `super`, is for
            // nearly straight parts; near a model pole θ turns fast).
            let parts = (turn / MAX_TURN).ceil().max(1.0) as usize;
            if parts > MAX_PARTS {
                s.polygons = ps;
                return Err(Fallback::Unsupported);
            }
            ps.edges.push(EdgeSamples {
                a,
                b,
                parts,
                first,
                len: count + 1,
            });
        }
        // The polygon's own edges, in the branch of θ around its centroid's direction.
        let centroid = ps.vertices.iter().fold([0.0, 0.0], |acc, v| {
            [acc[0] + v[0] / n as f64, acc[1] + v[1] / n as f64]
        });
        let mc = to_model(direction(centroid));
        let centre = wrap_near(atan2_fast(-mc.x, -mc.z), d_theta);
        let mut means = [0.0; PLANES];
        for (mean, p) in means.iter_mut().zip(&f.planes.planes[..f.planes.n]) {
            *mean = wrap_near(p.mu.0, centre);
        }
        let branch: Branch = (centre, means);
        s.branches.push(branch);
        s.poles.push(None);
        let own = s.branches.len() - 1;
        for e in &ps.edges {
            let curve = Curve::Angular { a: e.a, b: e.b, m };
            add_edge(s, curve, (0.0, 1.0), e.parts, own, (*zone, NO_ZONE));
        }
        // The cells the polygon may meet.
        let reach = (cos_c * (0.5 * step).cos() - sin_c * (0.5 * step).sin()).max(-1.0);
        for i in 0..f.units.len() {
            if !s.near[i] || s.cells.cells[i].len == 0 {
                continue;
            }
            let u = s.cells.cells[i].u;
            let (ut, up) = angles(&u);
            // Every boundary point is within step/2 of a sample: beyond c + step/2 of all
            // samples the boundary misses the cap, which is then inside the polygon or out.
            let meets = point_in_polygon(&ps.vertices, ut, up)
                || ps.samples.iter().any(|(_, y, _)| y.dot(&u) >= reach);
            if !meets {
                continue;
            }
            if s.poles[i].is_some() {
                s.polygons = ps;
                return Err(Fallback::Unsupported);
            }
            cut_cell(zones, f, i, &mut ps, s);
        }
        s.polygons = ps;
    }
    Ok(())
}

/// The parts of `−mass(C ∩ P)` of cell `i` and the polygon of `ps` for the cell's zone.
fn cut_cell(
    zones: &ZoneSet,
    f: &Frame<'_>,
    i: usize,
    ps: &mut PolygonScratch,
    s: &mut ContourScratch,
) {
    let m = f.map.matrix();
    let to_model = |v: Vector3<f64>| f.map.apply(v);
    let (cos_c, sin_c) = f.cutoff;
    let zone_of = &zones.marker_zone;
    let cell = s.cells.cells[i];
    let (u, e1, e2) = (cell.u, cell.e1, cell.e2);
    ps.pieces.clear();
    ps.pieces
        .extend_from_slice(&s.cells.pieces[cell.first..cell.first + cell.len]);
    let pieces = std::mem::take(&mut ps.pieces);
    let np = pieces.len();
    let chart = |x: [f64; 2]| u + e1 * x[0] + e2 * x[1];
    // Each piece's function (normal, offset) and extent.
    ps.piece_cuts.clear();
    ps.edge_cuts.clear();
    for (p, piece) in pieces.iter().enumerate() {
        let (x0, x1) = (piece.x, pieces[(p + 1) % np].x);
        let (normal, c0) = match piece.edge {
            Edge::Shared(j) if j == NONE => continue,
            Edge::Shared(_) => (chart(x0).cross(&chart(x1)), 0.0),
            Edge::Cap | Edge::Circle => (u, cos_c),
        };
        for (k, e) in ps.edges.iter().enumerate() {
            let at = |s: f64| [e.a[0] + s * e.b[0], e.a[1] + s * e.b[1]];
            let f = |s: f64| normal.dot(&direction(at(s))) - c0;
            let slope = |s: f64| normal.dot(&derivative(at(s), e.b));
            let samples = &ps.samples[e.first..e.first + e.len];
            let (t0, y0, dy0) = samples[0];
            let mut prev = (t0, normal.dot(&y0) - c0, normal.dot(&dy0));
            for &(t, y, dy) in &samples[1..] {
                let (ft, gt) = (normal.dot(&y) - c0, normal.dot(&dy));
                let mut roots = [None, None];
                if (prev.1 < 0.0) != (ft < 0.0) {
                    roots[0] = Some(crossing(f, (prev.0, t), (prev.1, ft)));
                } else if (prev.2 < 0.0) != (gt < 0.0) {
                    // An extremum between the samples: the edge may graze the piece, crossing
                    // it twice there (one side of the extremum each).
                    let m = crossing(slope, (prev.0, t), (prev.2, gt));
                    let fm = f(m);
                    if (fm < 0.0) != (ft < 0.0) {
                        roots = [
                            Some(crossing(f, (prev.0, m), (prev.1, fm))),
                            Some(crossing(f, (m, t), (fm, ft))),
                        ];
                    }
                }
                for sc in roots.into_iter().flatten() {
                    let y = direction(at(sc));
                    if let Some(param) = on_piece(piece.edge, (x0, x1), (u, e1, e2), &y) {
                        ps.piece_cuts.push((p, param));
                        ps.edge_cuts.push((k, sc));
                    }
                }
                prev = (t, ft, gt);
            }
        }
    }
    let owner = zone_of[i];
    let zones_of_part = (f.elsewhere, owner);
    let (mu, me1, me2) = (to_model(u), to_model(e1), to_model(e2));
    // The cell's pieces inside the polygon.
    for (p, piece) in pieces.iter().enumerate() {
        let (x0, x1) = (piece.x, pieces[(p + 1) % np].x);
        let end = match piece.edge {
            Edge::Shared(j) if j == NONE => continue,
            // An edge within one zone is never integrated (both sides cancel).
            Edge::Shared(j)
                if zone_of[j] == owner && shares_edge((&s.near, &s.branches, &s.poles), i, j) =>
            {
                continue;
            }
            Edge::Shared(_) => 1.0,
            Edge::Cap => atan2_fast(cross(x0, x1), dot(x0, x1)).rem_euclid(TAU),
            Edge::Circle => TAU,
        };
        ps.cuts.clear();
        ps.cuts.push(0.0);
        ps.cuts
            .extend(ps.piece_cuts.iter().filter(|c| c.0 == p).map(|c| c.1));
        ps.cuts.push(end);
        ps.cuts.sort_by(f64::total_cmp);
        let tan_c = sin_c / cos_c;
        let start = (x0[1] / tan_c).atan2(x0[0] / tan_c);
        for w in 0..ps.cuts.len() - 1 {
            let (r0, r1) = (ps.cuts[w], ps.cuts[w + 1]);
            if r1 <= r0 {
                continue;
            }
            let mid = 0.5 * (r0 + r1);
            let y = match piece.edge {
                Edge::Shared(_) => {
                    chart([x0[0] + mid * (x1[0] - x0[0]), x0[1] + mid * (x1[1] - x0[1])])
                }
                _ => {
                    let (sa, ca) = (start + mid).sin_cos();
                    u * cos_c + (e1 * ca + e2 * sa) * sin_c
                }
            };
            let (yt, yp) = angles(&y);
            if !point_in_polygon(&ps.vertices, yt, yp) {
                continue;
            }
            match piece.edge {
                Edge::Shared(_) => {
                    let line = Curve::Line {
                        p: mu + me1 * x0[0] + me2 * x0[1],
                        q: me1 * (x1[0] - x0[0]) + me2 * (x1[1] - x0[1]),
                    };
                    add(s, line, (r0, r1), i, zones_of_part);
                }
                _ => {
                    // Arcs of at most a radian, each parameterized from its start.
                    let arcs = (r1 - r0).ceil().max(1.0) as usize;
                    let step = (r1 - r0) / arcs as f64;
                    for k in 0..arcs {
                        let (sa, ca) = (start + r0 + k as f64 * step).sin_cos();
                        let arc = Curve::Arc {
                            c: mu * cos_c,
                            a: (me1 * ca + me2 * sa) * sin_c,
                            b: (me2 * ca - me1 * sa) * sin_c,
                        };
                        add(s, arc, (0.0, step), i, zones_of_part);
                    }
                }
            }
        }
    }
    // The polygon's edges inside the cell.
    for (k, e) in ps.edges.iter().enumerate() {
        ps.cuts.clear();
        ps.cuts.push(0.0);
        ps.cuts
            .extend(ps.edge_cuts.iter().filter(|c| c.0 == k).map(|c| c.1));
        ps.cuts.push(1.0);
        ps.cuts.sort_by(f64::total_cmp);
        for w in 0..ps.cuts.len() - 1 {
            let (r0, r1) = (ps.cuts[w], ps.cuts[w + 1]);
            if r1 <= r0 {
                continue;
            }
            let mid = 0.5 * (r0 + r1);
            let y = direction([e.a[0] + mid * e.b[0], e.a[1] + mid * e.b[1]]);
            let du = y.dot(&u);
            let inside = du >= cos_c && f.units.iter().all(|v| y.dot(v) <= du);
            if inside {
                let curve = Curve::Angular { a: e.a, b: e.b, m };
                add_edge(s, curve, (r0, r1), e.parts, i, zones_of_part);
            }
        }
    }
    ps.pieces = pieces;
}

/// Where on the cell's piece (`edge` from chart point `x0` to `x1`) the direction `y` of its
/// curve lies: the chart segment's parameter in [0, 1], or the cut-off arc's angle from `x0`
/// within its span; `None` off the piece.
fn on_piece(
    edge: Edge,
    (x0, x1): ([f64; 2], [f64; 2]),
    (u, e1, e2): (Vector3<f64>, Vector3<f64>, Vector3<f64>),
    y: &Vector3<f64>,
) -> Option<f64> {
    let w = y.dot(&u);
    if w <= 0.0 {
        return None;
    }
    let x = [y.dot(&e1) / w, y.dot(&e2) / w];
    match edge {
        Edge::Shared(_) => {
            let dx = [x1[0] - x0[0], x1[1] - x0[1]];
            // A crossing at a vertex of the cell must be on one of its pieces at least (both
            // is harmless: the sub-piece between is empty).
            let t = dot([x[0] - x0[0], x[1] - x0[1]], dx) / dot(dx, dx);
            (-VERTEX_SLACK..=1.0 + VERTEX_SLACK)
                .contains(&t)
                .then_some(t.clamp(0.0, 1.0))
        }
        Edge::Cap | Edge::Circle => {
            let rel = (x[1].atan2(x[0]) - x0[1].atan2(x0[0])).rem_euclid(TAU);
            let span = match edge {
                Edge::Circle => TAU,
                _ => atan2_fast(cross(x0, x1), dot(x0, x1)).rem_euclid(TAU),
            };
            if rel <= span + VERTEX_SLACK {
                Some(rel.min(span))
            } else if rel >= TAU - VERTEX_SLACK {
                Some(0.0)
            } else {
                None
            }
        }
    }
}
