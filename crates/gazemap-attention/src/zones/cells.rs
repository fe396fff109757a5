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

use nalgebra::Vector3;

use super::contour::Fallback;
use super::kinks::CellGeometry;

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
            clip(poly, next, [e1.dot(v), e2.dot(v)], 1.0 - cij, j);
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
fn clip(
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

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
