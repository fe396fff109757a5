//! The marker cells' boundaries of one frame (for the contour masses of module `contour`): each
//! near marker's Voronoi cell on the sphere, cut by the angular cut-off, as a cycle of pieces
//! in the gnomonic chart at the marker's direction.
//!
//! In the chart at `u` (basis `e1, e2`, `e1 × e2 = u`) the half-spaces of its Delaunay
//! neighbours within 2c (module `kinks`' triangulation) are half-planes and the cut-off is the
//! disk of radius tan c: the cell is a convex polygon cut by a disk, so its boundary is a cycle
//! of great-circle arcs (an edge shared with marker j, [`Edge::Shared`]) and cut-off arcs
//! ([`Edge::Cap`], or the whole [`Edge::Circle`]), counter-clockwise about `u`. A piece is
//! stored by where it starts; it ends where the next piece of its cycle starts.
//!
//! **How a cell is built** (session 12). Its polygon's vertices are the Voronoi vertices, the
//! outward normals of the Delaunay triangles around the marker (its *fan*, kept per
//! triangulation; each normal computed once per frame for the three cells that share it),
//! projected into the chart; a vertex behind the chart (a hull marker's) sends its edges to
//! infinity. Where an edge meets the circle is computed from the edge's line (the bisector of
//! the two markers), the vertices only saying which part of the line the edge is; an edge with
//! both ends inside the disk is taken whole. The cycle starts where the former construction's
//! started (the square of half-width 1.5 tan c clipped by the neighbours' half-planes in
//! index order, Sutherland–Hodgman): at the first edge meeting the disk from that polygon's
//! first vertex, which is followed through the half-planes without building the polygon
//! (module tests: the same cycles from the same starts as that construction, kept as their
//! reference). A cell whose fan does not close (a degenerate triangulation) or has a sliver
//! triangle (a normal not precise) is built by that clipping.

use nalgebra::Vector3;

use super::contour::Fallback;
use super::kinks::CellGeometry;

/// Where a Voronoi vertex is in a cell's chart: behind it (or at its horizon), in front and
/// outside the disk, or inside the disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    Behind,
    Outside,
    Inside,
}

/// A line `n·x = β` of a cell's chart (the bisector with a neighbour).
type Line = ([f64; 2], f64);

/// No Voronoi neighbour (an edge of the chart's initial square).
pub(super) const NONE: usize = usize::MAX;

/// A piece of a cell's boundary: what it is, and where it starts in the cell's gnomonic chart
/// (it ends where the next piece of the cycle starts).
#[derive(Debug, Clone, Copy)]
pub(super) struct Piece {
    pub(super) edge: Edge,
    pub(super) x: [f64; 2],
}

/// A marker's cell: its pieces (a range of [`Cells::pieces`]) and its gnomonic chart.
#[derive(Debug, Clone, Copy)]
pub(super) struct Cell {
    pub(super) first: usize,
    pub(super) len: usize,
    pub(super) u: Vector3<f64>,
    pub(super) e1: Vector3<f64>,
    pub(super) e2: Vector3<f64>,
}

/// The cells' boundaries of one frame (and the clipping's buffers).
#[derive(Debug, Clone, Default)]
pub(super) struct Cells {
    pub(super) cells: Vec<Cell>,
    pub(super) pieces: Vec<Piece>,
    poly: Vec<([f64; 2], usize)>,
    next: Vec<([f64; 2], usize)>,
    /// The half-plane's function at each vertex of `poly` (the clipping's).
    side: Vec<f64>,
    /// The triangles around each marker, and the frame's triangles' normals (not unit).
    fans: Fans,
    normals: Vec<Vector3<f64>>,
    /// The half-planes the start of a cell's cycle was followed through, and its pieces
    /// before they are turned to that start.
    lines: Vec<Line>,
    ring: Vec<Piece>,
    /// Where each vertex of a cell built from its vertices is (see [`Place`]).
    front: Vec<Place>,
    /// The current cell's line `n·x = β` with each neighbour (β NaN beyond 2c).
    line_of: Vec<Line>,
    /// The cut-off c of the last frame with its cos 2c and tan c.
    trig: (f64, f64, f64),
    /// Cells built by clipping (their fan not closed, or a Voronoi vertex behind or beyond
    /// the chart's square).
    pub(super) clipped: usize,
}

/// The Delaunay triangles around each marker, counter-clockwise, for the triangulation they
/// were built from: `around[offsets[i]..offsets[i + 1]]` holds (triangle, the neighbour of the
/// Voronoi edge that starts at its vertex), empty where the fan does not close.
#[derive(Debug, Clone, Default)]
struct Fans {
    triangles: Vec<[usize; 3]>,
    around: Vec<(usize, usize)>,
    offsets: Vec<usize>,
    /// How often they were built again (a new triangulation).
    rebuilds: usize,
}

impl Fans {
    /// Brings the fans up to date with the triangulation `triangles` of `n` markers. Only a
    /// triangulation of `2n − 4` triangles (markers in general position) has fans: around
    /// marker i, triangle `(i, j, k)` is followed by the one `(i, k, ·)`, and the walk must come
    /// back to its first after every triangle of i, once each.
    fn update(&mut self, n: usize, triangles: &[[usize; 3]]) {
        if self.offsets.len() == n + 1 && self.triangles == triangles {
            return;
        }
        self.rebuilds += 1;
        self.triangles.clear();
        self.triangles.extend_from_slice(triangles);
        self.around.clear();
        self.offsets.clear();
        self.offsets.push(0);
        let general = n >= 4 && triangles.len() == 2 * n - 4;
        let mut corners: Vec<Vec<(usize, usize, usize)>> = vec![vec![]; n];
        for (t, &[a, b, c]) in triangles.iter().enumerate() {
            for (i, j, k) in [(a, b, c), (b, c, a), (c, a, b)] {
                corners[i].push((j, k, t));
            }
        }
        for fan in &corners {
            let start = self.around.len();
            let mut closed = general && !fan.is_empty();
            if closed {
                let mut at = fan[0];
                for step in 0..fan.len() {
                    self.around.push((at.2, at.1));
                    let mut next = fan.iter().filter(|x| x.0 == at.1);
                    match (next.next(), next.next()) {
                        (Some(&x), None) => at = x,
                        _ => {
                            closed = false;
                            break;
                        }
                    }
                    // Back at the first triangle exactly after the last.
                    if (at == fan[0]) != (step + 1 == fan.len()) {
                        closed = false;
                        break;
                    }
                }
            }
            if !closed {
                self.around.truncate(start);
            }
            self.offsets.push(self.around.len());
        }
    }

    /// The fan of marker `i` (empty where it does not close).
    fn of(&self, i: usize) -> &[(usize, usize)] {
        &self.around[self.offsets[i]..self.offsets[i + 1]]
    }
}

impl Cells {
    /// The boundaries of the `near` markers' cells for unit directions `units` and cut-off
    /// `c` (the others empty), or why the contours cannot take them.
    pub(super) fn build(
        &mut self,
        units: &[Vector3<f64>],
        c: f64,
        near: &[bool],
        geometry: &CellGeometry,
    ) -> Result<(), Fallback> {
        build_cells(units, c, near, geometry, self)
    }
}

/// What a piece of a cell's boundary is: an edge shared with a marker (or the chart's
/// initial square, [`NONE`]), or an arc of the cut-off circle.
#[derive(Debug, Clone, Copy)]
pub(super) enum Edge {
    Shared(usize),
    Cap,
    /// The whole cut-off circle (a cell the disk is inside of).
    Circle,
}

/// The boundaries of the `near` markers' cells for unit directions `units` and cut-off `c`
/// into `cells` (the others empty): in the gnomonic chart at each marker (basis `e1, e2`,
/// `e1 × e2 = u`) the square of half-width 1.5 tan c clipped by the half-planes of its
/// Delaunay neighbours within 2c (its Voronoi cell is their intersection), then
/// cut by the disk of radius tan c into a cycle of pieces (counter-clockwise): the polygon's
/// edges inside the disk and the cut-off arcs from where it leaves the disk to where it
/// enters again, or the whole circle when the polygon holds the disk.
fn build_cells(
    units: &[Vector3<f64>],
    c: f64,
    near: &[bool],
    geometry: &CellGeometry,
    cells: &mut Cells,
) -> Result<(), Fallback> {
    let Cells {
        cells,
        pieces,
        poly,
        next,
        side,
        fans,
        normals,
        lines,
        ring,
        front,
        line_of,
        trig,
        clipped,
    } = cells;
    if trig.0 != c {
        *trig = (c, (2.0 * c).cos(), c.tan());
    }
    let (_, cos_2c, tan_c) = *trig;
    let big = 1.5 * tan_c;
    cells.clear();
    pieces.clear();
    fans.update(units.len(), geometry.triangles());
    normals.clear();
    if !fans.around.is_empty() {
        // A sliver's normal is not precise (relative error ≈ ε (|a| + |b|)/|a × b|): its
        // cells are clipped (a NaN normal).
        normals.extend(geometry.triangles().iter().map(|&[i, j, k]| {
            let (a, b) = (units[j] - units[i], units[k] - units[i]);
            let w = a.cross(&b);
            if 2.0 * (a.norm_squared() + b.norm_squared()) < 1e6 * w.norm_squared() {
                w
            } else {
                Vector3::repeat(f64::NAN)
            }
        }));
    }
    line_of.resize(units.len(), ([0.0; 2], f64::NAN));
    for (i, u) in units.iter().enumerate() {
        if !near[i] {
            cells.push(Cell {
                first: 0,
                len: 0,
                u: *u,
                e1: *u,
                e2: *u,
            });
            continue;
        }
        let (e1, e2) = chart(u);
        let first = pieces.len();
        let chart = (u, &e1, &e2);
        if fan_polygon(fans.of(i), normals, chart, tan_c, (poly, front)) {
            // The Voronoi cell from its vertices; the cycle starts where the clipping's would.
            let neighbours = geometry.neighbours(i);
            let buffers = (&mut *lines, &mut line_of[..]);
            let s = clipping_start(units, chart, neighbours, (cos_2c, big), buffers)?;
            ring.clear();
            cut_lines((poly, front), line_of, tan_c, ring)?;
            turn_to(ring, s, pieces);
        } else {
            *clipped += 1;
            poly.clear();
            poly.extend([
                ([-big, -big], NONE),
                ([big, -big], NONE),
                ([big, big], NONE),
                ([-big, big], NONE),
            ]);
            for &j in geometry.neighbours(i) {
                let v = &units[j];
                let cij = u.dot(v);
                if cij <= cos_2c {
                    continue;
                }
                if 1.0 - cij < 1e-12 {
                    return Err(Fallback::Unsupported);
                }
                // (u + x1 e1 + x2 e2)·(u − v) ≥ 0.
                let half_plane = ([e1.dot(v), e2.dot(v)], 1.0 - cij);
                clip(poly, next, side, half_plane, j);
            }
            cut(poly, tan_c, pieces)?;
        }
        cells.push(Cell {
            first,
            len: pieces.len() - first,
            u: *u,
            e1,
            e2,
        });
    }
    Ok(())
}

/// The Voronoi cell of a marker (direction `u`, chart `e1, e2`) in its chart into `poly`:
/// the gnomonic images of its triangles' normals `normals` around its fan, each with the
/// neighbour of the edge that starts there, and where each is (`front`; a vertex behind the
/// chart, or at its horizon, is where the cell's edges go to infinity in the chart); false (and the caller clips) where the fan is empty or a normal is not
/// precise (NaN).
fn fan_polygon(
    fan: &[(usize, usize)],
    normals: &[Vector3<f64>],
    (u, e1, e2): (&Vector3<f64>, &Vector3<f64>, &Vector3<f64>),
    tan_c: f64,
    (poly, front): (&mut Vec<([f64; 2], usize)>, &mut Vec<Place>),
) -> bool {
    poly.clear();
    front.clear();
    for &(t, j) in fan {
        let w = &normals[t];
        let d = u.dot(w);
        if d.is_nan() {
            return false;
        }
        let inv = 1.0 / d;
        let x = [e1.dot(w) * inv, e2.dot(w) * inv];
        poly.push((x, j));
        front.push(if !(d > 0.0 && x[0].abs().max(x[1].abs()) < 1e100) {
            Place::Behind
        } else if dot(x, x) < tan_c * tan_c {
            Place::Inside
        } else {
            Place::Outside
        });
    }
    !fan.is_empty()
}

/// Appends the cycle of pieces of the Voronoi cell `poly` (from [`fan_polygon`]) cut by the
/// disk of radius tan c to `pieces`, as [`cut`] does for a polygon, with each crossing of the
/// circle computed from the edge's line (`(u + x1 e1 + x2 e2)·(u − v) = 0`, v the neighbour):
/// the edges' ends only say where on the line an edge starts and ends (at infinity beyond a
/// vertex behind the chart). An edge with a neighbour beyond 2c cannot meet the disk.
fn cut_lines(
    (poly, front): (&[([f64; 2], usize)], &[Place]),
    line_of: &[Line],
    tan_c: f64,
    pieces: &mut Vec<Piece>,
) -> Result<(), Fallback> {
    let first = pieces.len();
    let r2 = tan_c * tan_c;
    let cap = |from: [f64; 2]| Piece {
        edge: Edge::Cap,
        x: from,
    };
    let m = poly.len();
    let (mut exit, mut first_entry): (Option<[f64; 2]>, bool) = (None, false);
    for e in 0..m {
        let e_next = if e + 1 == m { 0 } else { e + 1 };
        let ((a, j), (b, _)) = (poly[e], poly[e_next]);
        let (a_at, b_at) = (front[e], front[e_next]);
        if a_at == Place::Inside && b_at == Place::Inside {
            // The whole edge is inside the disk.
            if exit.is_some() {
                return Err(Fallback::Topology);
            }
            pieces.push(Piece {
                edge: Edge::Shared(j),
                x: a,
            });
            continue;
        }
        let (a_front, b_front) = (a_at != Place::Behind, b_at != Place::Behind);
        if !(a_front || b_front) || j == NONE {
            continue;
        }
        // The line n·x = β: its point nearest the origin f = β n/|n|², the boundary's
        // direction t = (−n2, n1) (counter-clockwise), along which x = f + σ t/|n|² has
        // t·x = σ; the disk is σ ∈ (−h, h), h = √(tan²c |n|² − β²). (β is NaN for a
        // neighbour beyond 2c.)
        let (n, beta) = line_of[j];
        let nn = dot(n, n);
        let h2 = r2 * nn - beta * beta;
        if h2.is_nan() || h2 <= 0.0 {
            continue;
        }
        let h = h2.sqrt();
        let inv = 1.0 / nn;
        let t = [-n[1], n[0]];
        let f = [n[0] * beta * inv, n[1] * beta * inv];
        let sa = if a_front {
            dot(t, a)
        } else {
            f64::NEG_INFINITY
        };
        let sb = if b_front { dot(t, b) } else { f64::INFINITY };
        if sa.max(-h) >= sb.min(h) {
            continue;
        }
        let on = |s: f64| [f[0] + s * inv * t[0], f[1] + s * inv * t[1]];
        let enters = sa < -h;
        if enters {
            match exit.take() {
                Some(from) => pieces.push(cap(from)),
                None if !first_entry => first_entry = true,
                None => return Err(Fallback::Topology),
            }
        } else if exit.is_some() {
            return Err(Fallback::Topology);
        }
        pieces.push(Piece {
            edge: Edge::Shared(j),
            x: if enters { on(-h) } else { a },
        });
        if sb > h {
            exit = Some(on(h));
        }
    }
    match (exit, first_entry) {
        (Some(from), true) => pieces.push(cap(from)),
        (None, false) => {}
        _ => return Err(Fallback::Topology),
    }
    if pieces.len() == first {
        pieces.push(Piece {
            edge: Edge::Circle,
            x: [tan_c, 0.0],
        });
    }
    Ok(())
}

/// Where the clipping construction's polygon starts (its first vertex), which fixes where
/// its cycle of pieces starts: the square's corner `(−big, −big)`, moved, by each half-plane
/// of a neighbour within 2c (in the order the clipping takes them) that cuts it off, to where
/// the clipped boundary enters that half-plane again (the far end, along `(−n2, n1)`, of the
/// half-plane's line in the polygon so far: the square and the half-planes before). Also the
/// clipping's check of markers closer than the contours take.
fn clipping_start(
    units: &[Vector3<f64>],
    (u, e1, e2): (&Vector3<f64>, &Vector3<f64>, &Vector3<f64>),
    neighbours: &[usize],
    (cos_2c, big): (f64, f64),
    (lines, line_of): (&mut Vec<Line>, &mut [Line]),
) -> Result<[f64; 2], Fallback> {
    let mut s = [-big, -big];
    lines.clear();
    for &j in neighbours {
        let v = &units[j];
        let cij = u.dot(v);
        if cij <= cos_2c {
            line_of[j].1 = f64::NAN;
            continue;
        }
        if 1.0 - cij < 1e-12 {
            return Err(Fallback::Unsupported);
        }
        let (n, b) = ([e1.dot(v), e2.dot(v)], 1.0 - cij);
        if dot(n, s) - b > 0.0 {
            // The line f + σ t, f its point nearest the origin; the least bound on σ kept as
            // a fraction (num, den), den > 0 (one division at the end).
            let t = [-n[1], n[0]];
            let k = b / dot(n, n);
            let f = [n[0] * k, n[1] * k];
            let (mut num, mut den) = (f64::INFINITY, 1.0);
            for a in 0..2 {
                if t[a] != 0.0 {
                    let (nk, dk) = (big - f[a] * t[a].signum(), t[a].abs());
                    if nk * den < num * dk {
                        (num, den) = (nk, dk);
                    }
                }
            }
            for &(m, c) in lines.iter() {
                let dk = dot(m, t);
                if dk > 0.0 {
                    let nk = c - dot(m, f);
                    if nk * den < num * dk {
                        (num, den) = (nk, dk);
                    }
                }
            }
            let sigma = num / den;
            s = [f[0] + sigma * t[0], f[1] + sigma * t[1]];
        }
        lines.push((n, b));
        line_of[j] = (n, b);
    }
    Ok(s)
}

/// Appends the cycle `ring` to `pieces` from its first shared edge counter-clockwise from
/// `s` (a vertex of the clipping's polygon: from the edge that starts there; an edge starting
/// within 1e-9 rad before it counts as starting there).
fn turn_to(ring: &[Piece], s: [f64; 2], pieces: &mut Vec<Piece>) {
    let r = [s[0] + 1e-9 * s[1], s[1] - 1e-9 * s[0]];
    let mut best = (f64::INFINITY, 0);
    for (k, p) in ring.iter().enumerate() {
        if let Edge::Shared(_) = p.edge {
            let a = pseudo_angle(dot(r, p.x), r[0] * p.x[1] - r[1] * p.x[0]);
            if a < best.0 {
                best = (a, k);
            }
        }
    }
    pieces.extend_from_slice(&ring[best.1..]);
    pieces.extend_from_slice(&ring[..best.1]);
}

/// A monotone stand-in in [0, 4) for the angle of `(x, y)` in [0, 2π) (the L1 "diamond"
/// angle).
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let p = y / (x.abs() + y.abs());
    match (x >= 0.0, y >= 0.0) {
        (true, true) => p,
        (true, false) => 4.0 + p,
        (false, _) => 2.0 - p,
    }
}

/// The gnomonic chart's basis at `u`: `e1 = u × h / |u × h|` (h the x axis, or the y axis
/// when u is within 26° of it), `e2 = u × e1`. The cross product with an axis written out
/// (the same numbers as nalgebra's `cross` and `normalize`).
fn chart(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let w = if u.x.abs() < 0.9 {
        // u × x = (0, u_z, −u_y).
        Vector3::new(0.0, u.z, -u.y)
    } else {
        // u × y = (−u_z, 0, u_x).
        Vector3::new(-u.z, 0.0, u.x)
    };
    let e1 = w / w.norm();
    (e1, u.cross(&e1))
}

/// Appends the cycle of pieces of the convex polygon `poly` (vertices with the neighbour of
/// the edge that starts at each) cut by the disk of radius `tan_c` to `pieces`: the polygon's
/// edges inside the disk from the first (in `poly`'s order), the cut-off arcs between them,
/// or the whole circle when the polygon holds the disk.
fn cut(poly: &[([f64; 2], usize)], tan_c: f64, pieces: &mut Vec<Piece>) -> Result<(), Fallback> {
    let first = pieces.len();
    let r2 = tan_c * tan_c;
    let cap = |from: [f64; 2]| Piece {
        edge: Edge::Cap,
        x: from,
    };
    let m = poly.len();
    let (mut exit, mut first_entry): (Option<[f64; 2]>, bool) = (None, false);
    for e in 0..m {
        let (a, j) = poly[e];
        let (b, _) = poly[if e + 1 == m { 0 } else { e + 1 }];
        let dv = [b[0] - a[0], b[1] - a[1]];
        let (qa, qb, qc) = (dot(dv, dv), dot(a, dv), dot(a, a) - r2);
        // From outside the disk and going away: no crossing (the test below would say so,
        // exactly: √fl(qb²) = qb).
        if qc >= 0.0 && qb >= 0.0 {
            continue;
        }
        let (l0, l1) = if qc < 0.0 && dot(b, b) < r2 && qa > 0.0 {
            // Both ends inside: the whole edge.
            (0.0, 1.0)
        } else {
            let disc = qb * qb - qa * qc;
            if qa <= 0.0 || disc <= 0.0 {
                continue;
            }
            let root = disc.sqrt();
            (((-qb - root) / qa).max(0.0), ((-qb + root) / qa).min(1.0))
        };
        if l0 >= l1 {
            continue;
        }
        let at = |t: f64| [a[0] + t * dv[0], a[1] + t * dv[1]];
        if l0 > 0.0 {
            match exit.take() {
                Some(from) => pieces.push(cap(from)),
                None if !first_entry => first_entry = true,
                None => return Err(Fallback::Topology),
            }
        } else if exit.is_some() {
            return Err(Fallback::Topology);
        }
        pieces.push(Piece {
            edge: Edge::Shared(j),
            x: at(l0),
        });
        if l1 < 1.0 {
            exit = Some(at(l1));
        }
    }
    // The arc from the last exit ends where the first edge inside the disk starts.
    match (exit, first_entry) {
        (Some(from), true) => pieces.push(cap(from)),
        (None, false) => {}
        _ => return Err(Fallback::Topology),
    }
    if pieces.len() == first && poly.iter().all(|(x, _)| dot(*x, *x) > r2) {
        pieces.push(Piece {
            edge: Edge::Circle,
            x: [tan_c, 0.0],
        });
    }
    Ok(())
}

/// Clips the convex polygon `poly` (vertices with the neighbour of the edge that starts at
/// each) by the half-plane `n·x ≤ b`, whose line is an edge shared with marker `j` (`side`:
/// a buffer). A half-plane that holds the polygon leaves it as it is.
fn clip(
    poly: &mut Vec<([f64; 2], usize)>,
    next: &mut Vec<([f64; 2], usize)>,
    side: &mut Vec<f64>,
    (n, b): ([f64; 2], f64),
    j: usize,
) {
    side.clear();
    side.extend(poly.iter().map(|(v, _)| dot(n, *v) - b));
    if side.iter().all(|&f| f <= 0.0) {
        return;
    }
    next.clear();
    let m = poly.len();
    for k in 0..m {
        let k1 = if k + 1 == m { 0 } else { k + 1 };
        let ((v, tag), (w, _)) = (poly[k], poly[k1]);
        let (fv, fw) = (side[k], side[k1]);
        let at = |t: f64| [v[0] + t * (w[0] - v[0]), v[1] + t * (w[1] - v[1])];
        match (fv <= 0.0, fw <= 0.0) {
            (true, true) => next.push((v, tag)),
            (true, false) => {
                next.push((v, tag));
                next.push((at(fv / (fv - fw)), j));
            }
            (false, true) => next.push((at(fv / (fv - fw)), tag)),
            (false, false) => {}
        }
    }
    std::mem::swap(poly, next);
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;
    use std::mem::discriminant;
    use std::time::Instant;

    use gazemap_study::{Config, simulate};
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::zones::ZoneSet;

    /// The construction of the cells before session 12 (the square clipped by every
    /// neighbour's half-plane by Sutherland–Hodgman, then cut by the disk), verbatim: the
    /// reference of [`build_cells`].
    fn reference_build(
        units: &[Vector3<f64>],
        c: f64,
        near: &[bool],
        geometry: &CellGeometry,
        cells: &mut Cells,
    ) -> Result<(), Fallback> {
        let Cells {
            cells,
            pieces,
            poly,
            next,
            ..
        } = cells;
        let (cos_2c, tan_c) = ((2.0 * c).cos(), c.tan());
        cells.clear();
        pieces.clear();
        for (i, u) in units.iter().enumerate() {
            if !near[i] {
                cells.push(Cell {
                    first: 0,
                    len: 0,
                    u: *u,
                    e1: *u,
                    e2: *u,
                });
                continue;
            }
            let helper = if u.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let e1 = u.cross(&helper).normalize();
            let e2 = u.cross(&e1);
            let big = 1.5 * tan_c;
            poly.clear();
            poly.extend([
                ([-big, -big], NONE),
                ([big, -big], NONE),
                ([big, big], NONE),
                ([-big, big], NONE),
            ]);
            for &j in geometry.neighbours(i) {
                let v = &units[j];
                let cij = u.dot(v);
                if cij <= cos_2c {
                    continue;
                }
                if 1.0 - cij < 1e-12 {
                    return Err(Fallback::Unsupported);
                }
                // (u + x1 e1 + x2 e2)·(u − v) ≥ 0.
                reference_clip(poly, next, [e1.dot(v), e2.dot(v)], 1.0 - cij, j);
            }
            let first = pieces.len();
            let cap = |from: [f64; 2]| Piece {
                edge: Edge::Cap,
                x: from,
            };
            let m = poly.len();
            let (mut exit, mut first_entry): (Option<[f64; 2]>, bool) = (None, false);
            for e in 0..m {
                let (a, j) = poly[e];
                let (b, _) = poly[(e + 1) % m];
                let dv = [b[0] - a[0], b[1] - a[1]];
                let (qa, qb, qc) = (dot(dv, dv), dot(a, dv), dot(a, a) - tan_c * tan_c);
                let disc = qb * qb - qa * qc;
                if qa <= 0.0 || disc <= 0.0 {
                    continue;
                }
                let root = disc.sqrt();
                let (l0, l1) = (((-qb - root) / qa).max(0.0), ((-qb + root) / qa).min(1.0));
                if l0 >= l1 {
                    continue;
                }
                let at = |t: f64| [a[0] + t * dv[0], a[1] + t * dv[1]];
                if l0 > 0.0 {
                    match exit.take() {
                        Some(from) => pieces.push(cap(from)),
                        None if !first_entry => first_entry = true,
                        None => return Err(Fallback::Topology),
                    }
                } else if exit.is_some() {
                    return Err(Fallback::Topology);
                }
                pieces.push(Piece {
                    edge: Edge::Shared(j),
                    x: at(l0),
                });
                if l1 < 1.0 {
                    exit = Some(at(l1));
                }
            }
            // The arc from the last exit ends where the first edge inside the disk starts.
            match (exit, first_entry) {
                (Some(from), true) => pieces.push(cap(from)),
                (None, false) => {}
                _ => return Err(Fallback::Topology),
            }
            if pieces.len() == first && poly.iter().all(|(x, _)| dot(*x, *x) > tan_c * tan_c) {
                pieces.push(Piece {
                    edge: Edge::Circle,
                    x: [tan_c, 0.0],
                });
            }
            cells.push(Cell {
                first,
                len: pieces.len() - first,
                u: *u,
                e1,
                e2,
            });
        }
        Ok(())
    }

    /// Clips the convex polygon `poly` (vertices with the neighbour of the edge that starts at
    /// each) by the half-plane `n·x ≤ b`, whose line is an edge shared with marker `j`.
    fn reference_clip(
        poly: &mut Vec<([f64; 2], usize)>,
        next: &mut Vec<([f64; 2], usize)>,
        n: [f64; 2],
        b: f64,
        j: usize,
    ) {
        next.clear();
        let m = poly.len();
        for k in 0..m {
            let (v, tag) = poly[k];
            let (w, _) = poly[(k + 1) % m];
            let (fv, fw) = (dot(n, v) - b, dot(n, w) - b);
            let at = |t: f64| [v[0] + t * (w[0] - v[0]), v[1] + t * (w[1] - v[1])];
            match (fv <= 0.0, fw <= 0.0) {
                (true, true) => next.push((v, tag)),
                (true, false) => {
                    next.push((v, tag));
                    next.push((at(fv / (fv - fw)), j));
                }
                (false, true) => next.push((at(fv / (fv - fw)), tag)),
                (false, false) => {}
            }
        }
        std::mem::swap(poly, next);
    }

    /// What the cells of the frames compared have (and how they compared).
    #[derive(Debug, Default)]
    struct Seen {
        cells: usize,
        shared: usize,
        caps: usize,
        circles: usize,
        errors: [usize; 4],
        /// Cells built by clipping (no fan) in this construction.
        clipped: usize,
        /// Cells whose cycle starts elsewhere than the reference's (the same cycle turned).
        turned: usize,
        /// Frames whose outcome or cells differ (only where `exact` is off: degenerate
        /// configurations, a Voronoi vertex on the cut-off circle).
        differ: usize,
    }

    /// Both constructions on one frame: the same outcome, the same charts (to the bit), the
    /// same cycles of pieces (the same edges), vertices within 1e-12 (scaled by tan c over
    /// the shorter of the two pieces beside a vertex, which is how far rounding moves where a
    /// line nearly tangent to the circle crosses it), counting the cycles that start elsewhere
    /// (and, unless `exact`, the frames that differ). Returns the largest vertex difference
    /// over its tolerance.
    fn compare(
        units: &[Vector3<f64>],
        c: f64,
        near: &[bool],
        geometry: &CellGeometry,
        (new, old): (&mut Cells, &mut Cells),
        seen: &mut Seen,
        exact: bool,
    ) -> f64 {
        let clipped = new.clipped;
        let a = build_cells(units, c, near, geometry, new);
        let b = reference_build(units, c, near, geometry, old);
        seen.clipped += new.clipped - clipped;
        match (a, b) {
            (Err(x), Err(y)) if discriminant(&x) == discriminant(&y) => {
                seen.errors[x as usize] += 1;
                return 0.0;
            }
            (Ok(()), Ok(())) => {}
            _ if !exact => {
                seen.differ += 1;
                return 0.0;
            }
            _ => panic!("outcomes {a:?} against {b:?}"),
        }
        assert_eq!(new.cells.len(), old.cells.len());
        let tan_c = c.tan();
        let mut worst = 0.0f64;
        for (i, (x, y)) in new.cells.iter().zip(&old.cells).enumerate() {
            assert_eq!((x.u, x.e1, x.e2), (y.u, y.e1, y.e2), "cell {i}'s chart");
            let (p, q) = (
                &new.pieces[x.first..x.first + x.len],
                &old.pieces[y.first..y.first + y.len],
            );
            if p.len() != q.len() && !exact {
                seen.differ += 1;
                continue;
            }
            assert_eq!(p.len(), q.len(), "cell {i}");
            seen.cells += usize::from(near[i]);
            let same = |a: &Piece, b: &Piece| match (a.edge, b.edge) {
                (Edge::Shared(j), Edge::Shared(k)) => j == k,
                (Edge::Cap, Edge::Cap) | (Edge::Circle, Edge::Circle) => true,
                _ => false,
            };
            let n = p.len();
            let Some(turn) = (0..n.max(1)).find(|&t| (0..n).all(|k| same(&p[(k + t) % n], &q[k])))
            else {
                if !exact {
                    seen.differ += 1;
                    continue;
                }
                panic!("cell {i}: {p:?} against {q:?}");
            };
            seen.turned += usize::from(turn != 0);
            for (k, b) in q.iter().enumerate() {
                let a = &p[(k + turn) % n];
                match b.edge {
                    Edge::Shared(_) => seen.shared += 1,
                    Edge::Cap => seen.caps += 1,
                    Edge::Circle => seen.circles += 1,
                }
                let length = |k: usize| {
                    let (u, v) = (q[k % n].x, q[(k + 1) % n].x);
                    ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2)).sqrt()
                };
                let shorter = length(k).min(length(k + n - 1));
                let tol = 1e-12 * (tan_c / shorter).max(1.0);
                let d = (a.x[0] - b.x[0]).abs().max((a.x[1] - b.x[1]).abs());
                worst = worst.max(d / tol);
            }
        }
        assert!(
            worst <= 1.0,
            "vertices differ by {worst:e} of the tolerance"
        );
        worst
    }

    /// A unit vector at angle `r` from `centre` (unit), at azimuth `a` about it.
    fn around(centre: &Vector3<f64>, r: f64, a: f64) -> Vector3<f64> {
        let (e1, e2) = chart(centre);
        (centre * r.cos() + (e1 * a.cos() + e2 * a.sin()) * r.sin()).normalize()
    }

    #[test]
    fn the_construction_matches_the_clipping_one_on_random_markers() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (mut new, mut old) = (Cells::default(), Cells::default());
        let mut seen = Seen::default();
        let mut geometry = CellGeometry::default();
        let forward = -Vector3::z();
        for case in 0..3000 {
            let n = rng.random_range(4..=30);
            let spread = rng.random_range(0.3..1.5);
            let mut units: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    let r = spread * rng.random::<f64>().sqrt();
                    around(&forward, r, rng.random_range(0.0..TAU))
                })
                .collect();
            // Every 10th case: two markers closer than the contours take (1e-7 rad).
            if case % 10 == 0 {
                let close = around(&units[0], 1e-7, 1.0);
                units.push(close);
            }
            let c = rng.random_range(0.05..1.0);
            let near: Vec<bool> = units.iter().map(|_| rng.random::<f64>() < 0.85).collect();
            geometry.update(&units);
            compare(
                &units,
                c,
                &near,
                &geometry,
                (&mut new, &mut old),
                &mut seen,
                true,
            );
        }
        println!("{seen:?}");
        // The cases cover caps, whole circles (a cell inside the disk), hull markers (every set
        // has its hull, whose cells have Voronoi vertices behind their charts) and coincident
        // markers; few cells are clipped (those beside a close pair's sliver triangles) and
        // every cycle starts where the clipping's does.
        assert!(seen.cells > 30_000 && seen.shared > 50_000, "{seen:?}");
        assert!(seen.caps > 20_000 && seen.circles > 100, "{seen:?}");
        assert!(
            seen.errors[Fallback::Unsupported as usize] > 100
                && seen.clipped < seen.cells / 20
                && seen.turned == 0,
            "{seen:?}"
        );
    }

    /// Voronoi vertices on the cut-off circle and bisectors tangent to it (within rounding):
    /// where the cycle can fail to close (`Fallback::Topology`), both constructions decide
    /// alike.
    #[test]
    fn the_construction_matches_the_clipping_one_where_the_cut_off_touches_the_cell() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut new, mut old) = (Cells::default(), Cells::default());
        let mut seen = Seen::default();
        let mut geometry = CellGeometry::default();
        for case in 0..4000 {
            let c = rng.random_range(0.05..0.9);
            let p = around(
                &-Vector3::z(),
                rng.random_range(0.0..0.5),
                rng.random_range(0.0..TAU),
            );
            let a0 = rng.random_range(0.0..TAU);
            let mut units: Vec<Vector3<f64>> = if case % 2 == 0 {
                // Three markers at c from p: their Voronoi vertex p on each one's circle.
                (0..3)
                    .map(|k| {
                        around(
                            &p,
                            c,
                            a0 + (k as f64 + rng.random_range(-0.3..0.3)) * TAU / 3.0,
                        )
                    })
                    .collect()
            } else {
                // Two markers 2c apart (to rounding): their bisector tangent to both circles.
                let q = around(&p, 2.0 * c * (1.0 + rng.random_range(-1e-15..1e-15)), a0);
                vec![p, q]
            };
            units.extend((0..rng.random_range(2..8)).map(|_| {
                around(
                    &p,
                    rng.random_range(0.5..1.5) * c,
                    rng.random_range(0.0..TAU),
                )
            }));
            let near = vec![true; units.len()];
            geometry.update(&units);
            compare(
                &units,
                c,
                &near,
                &geometry,
                (&mut new, &mut old),
                &mut seen,
                false,
            );
        }
        println!("{seen:?}");
        assert!(seen.cells > 10_000 && seen.caps > 10_000, "{seen:?}");
        // Both fall back for lack of a proper cycle, and they differ (a cell's outcome or its
        // pieces) in at most 3% of these degenerate frames.
        assert!(seen.errors[Fallback::Topology as usize] > 10, "{seen:?}");
        assert!(seen.differ < 120, "{seen:?}");
    }

    #[test]
    fn the_construction_matches_the_clipping_one_on_the_study_car() {
        let car = gazemap_study::simulator::car::Car::new(&Config::default().car).unwrap();
        let zones = ZoneSet::from_markers(car.markers()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut new, mut old) = (Cells::default(), Cells::default());
        let (mut seen, mut geometry, mut units) =
            (Seen::default(), CellGeometry::default(), vec![]);
        for _ in 0..2000 {
            let head = Point3::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(0.0..0.1),
                rng.random_range(0.65..0.85),
            );
            zones.marker_directions(&head, &mut units);
            let near: Vec<bool> = units.iter().map(|_| rng.random::<f64>() < 0.9).collect();
            geometry.update(&units);
            // The study's cut-off, and narrower and wider ones.
            for c in [zones.cutoff_rad(), 0.1, 0.3, 0.8] {
                compare(
                    &units,
                    c,
                    &near,
                    &geometry,
                    (&mut new, &mut old),
                    &mut seen,
                    true,
                );
            }
        }
        println!("{seen:?}");
        assert!(
            seen.cells > 100_000 && seen.errors.iter().sum::<usize>() == 0,
            "{seen:?}"
        );
        // Every cell of the car is built from its Voronoi vertices, from the clipping's start.
        assert!(seen.clipped == 0 && seen.turned == 0, "{seen:?}");
    }

    /// The building's time per frame on the default study's head positions (2000 consecutive
    /// frames of each of the first 3 drivers, as a recording streams them; every cell built), this construction against the reference,
    /// alternating, the least of 5 runs each, in the thread's CPU time: a measurement, not a test of speed (run with
    /// `cargo test --release -p gazemap-attention --lib cells -- --ignored --nocapture`).
    #[test]
    #[ignore = "a timing: run it with --release --ignored --nocapture"]
    fn time_the_building_on_the_study() {
        let study = simulate(&Config::default()).unwrap();
        let zones = ZoneSet::from_markers(study.markers()).unwrap();
        let c = zones.cutoff_rad();
        let drivers = ["d01", "d02", "d03"];
        let mut frames: Vec<(Vec<Vector3<f64>>, CellGeometry)> = vec![];
        let mut geometry = CellGeometry::default();
        let records = drivers.iter().flat_map(|d| {
            study
                .frames()
                .filter(move |r| r.driver == *d && !r.calibration)
                .take(2000)
        });
        for r in records {
            let Some(pose) = &r.pose else { continue };
            let mut units = vec![];
            zones.marker_directions(&Point3::from(pose.position_m), &mut units);
            geometry.update(&units);
            frames.push((units, geometry.clone()));
        }
        let near = vec![true; frames[0].0.len()];
        let (mut new, mut old, mut seen) = (Cells::default(), Cells::default(), Seen::default());
        for (units, g) in &frames {
            compare(units, c, &near, g, (&mut new, &mut old), &mut seen, true);
        }
        // The thread's time on a CPU, ns (Linux; the wall clock elsewhere).
        let started = Instant::now();
        let cpu_ns = || {
            std::fs::read_to_string("/proc/thread-self/schedstat")
                .ok()
                .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
                .unwrap_or_else(|| started.elapsed().as_secs_f64() * 1e9)
        };
        let mut best = [f64::INFINITY; 2];
        for _ in 0..5 {
            for (k, best) in best.iter_mut().enumerate() {
                let t = cpu_ns();
                for _ in 0..10 {
                    for (units, g) in &frames {
                        let r = if k == 0 {
                            build_cells(units, c, &near, g, &mut new)
                        } else {
                            reference_build(units, c, &near, g, &mut old)
                        };
                        std::hint::black_box(r).unwrap();
                    }
                }
                *best = best.min((cpu_ns() - t) * 1e-9 / (10 * frames.len()) as f64);
            }
        }
        println!(
            "cells of {} markers, {} frames (fans built {} times): {:.0} ns CPU per frame (this construction), {:.0} ns (the reference), ratio {:.3}; {seen:?}",
            near.len(),
            frames.len(),
            new.fans.rebuilds,
            best[0] * 1e9,
            best[1] * 1e9,
            best[0] / best[1]
        );
        assert!(seen.cells == frames.len() * near.len(), "{seen:?}");
    }
}
