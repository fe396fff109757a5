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
    /// The half-plane's function at each vertex of `poly` (the clipping's).
    side: Vec<f64>,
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
        let (e1, e2) = chart(u);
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
            let half_plane = ([e1.dot(v), e2.dot(v)], 1.0 - cij);
            clip(poly, next, side, half_plane, j);
        }
        let first = pieces.len();
        cut(poly, tan_c, pieces)?;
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

    /// What the cells of one frame have: per cell (kind, neighbour) of each piece.
    #[derive(Debug, Default)]
    struct Seen {
        cells: usize,
        shared: usize,
        caps: usize,
        circles: usize,
        errors: [usize; 4],
    }

    /// Both constructions on one frame: the same outcome, the same cells (charts to the bit),
    /// the same cycles of pieces from the same start, vertices within 1e-12. Returns the
    /// largest vertex difference.
    fn compare(
        units: &[Vector3<f64>],
        c: f64,
        near: &[bool],
        geometry: &CellGeometry,
        (new, old): (&mut Cells, &mut Cells),
        seen: &mut Seen,
    ) -> f64 {
        let a = build_cells(units, c, near, geometry, new);
        let b = reference_build(units, c, near, geometry, old);
        match (a, b) {
            (Err(x), Err(y)) => {
                assert_eq!(discriminant(&x), discriminant(&y), "{x:?} against {y:?}");
                seen.errors[x as usize] += 1;
                return 0.0;
            }
            (Ok(()), Ok(())) => {}
            _ => panic!("outcomes {a:?} against {b:?}"),
        }
        assert_eq!(new.cells.len(), old.cells.len());
        let mut worst = 0.0f64;
        for (i, (x, y)) in new.cells.iter().zip(&old.cells).enumerate() {
            assert_eq!((x.first, x.len), (y.first, y.len), "cell {i}");
            assert_eq!((x.u, x.e1, x.e2), (y.u, y.e1, y.e2), "cell {i}'s chart");
            seen.cells += usize::from(near[i]);
            for (p, q) in new.pieces[x.first..x.first + x.len]
                .iter()
                .zip(&old.pieces[y.first..y.first + y.len])
            {
                match (p.edge, q.edge) {
                    (Edge::Shared(j), Edge::Shared(k)) => {
                        assert_eq!(j, k, "cell {i}");
                        seen.shared += 1;
                    }
                    (Edge::Cap, Edge::Cap) => seen.caps += 1,
                    (Edge::Circle, Edge::Circle) => seen.circles += 1,
                    (e, f) => panic!("cell {i}: {e:?} against {f:?}"),
                }
                worst = worst
                    .max((p.x[0] - q.x[0]).abs())
                    .max((p.x[1] - q.x[1]).abs());
            }
        }
        assert!(worst <= 1e-12, "vertices differ by {worst:e}");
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
            compare(&units, c, &near, &geometry, (&mut new, &mut old), &mut seen);
        }
        println!("{seen:?}");
        // The cases cover caps, whole circles (a cell inside the disk) and coincident markers.
        assert!(seen.cells > 30_000 && seen.shared > 50_000, "{seen:?}");
        assert!(seen.caps > 20_000 && seen.circles > 100, "{seen:?}");
        assert!(
            seen.errors[Fallback::Unsupported as usize] > 100,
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
            compare(&units, c, &near, &geometry, (&mut new, &mut old), &mut seen);
        }
        println!("{seen:?}");
        assert!(seen.cells > 10_000 && seen.caps > 10_000, "{seen:?}");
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
                compare(&units, c, &near, &geometry, (&mut new, &mut old), &mut seen);
            }
        }
        assert!(
            seen.cells > 100_000 && seen.errors.iter().sum::<usize>() == 0,
            "{seen:?}"
        );
    }

    /// The building's time per frame on the default study's head positions (every 50th frame
    /// of the first 3 drivers, every cell built), this construction against the reference,
    /// alternating, the least of 5 runs each: a measurement, not a test of speed (run with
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
        for r in study
            .frames()
            .filter(|r| drivers.contains(&r.driver.as_str()))
            .step_by(50)
        {
            let Some(pose) = &r.pose else { continue };
            let mut units = vec![];
            zones.marker_directions(&Point3::from(pose.position_m), &mut units);
            geometry.update(&units);
            frames.push((units, geometry.clone()));
        }
        let near = vec![true; frames[0].0.len()];
        let (mut new, mut old, mut seen) = (Cells::default(), Cells::default(), Seen::default());
        for (units, g) in &frames {
            compare(units, c, &near, g, (&mut new, &mut old), &mut seen);
        }
        let mut best = [f64::INFINITY; 2];
        for _ in 0..5 {
            for (k, best) in best.iter_mut().enumerate() {
                let t = Instant::now();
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
                *best = best.min(t.elapsed().as_secs_f64() / (10 * frames.len()) as f64);
            }
        }
        println!(
            "cells of {} markers, {} frames: {:.0} ns per frame (this construction), {:.0} ns (the reference), ratio {:.3}; {seen:?}",
            near.len(),
            frames.len(),
            best[0] * 1e9,
            best[1] * 1e9,
            best[0] / best[1]
        );
        assert!(seen.cells == frames.len() * near.len(), "{seen:?}");
    }
}
