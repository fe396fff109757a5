//! The θ at which a frame's column masses are not smooth (the "kinks" of module `columns`'
//! integrand), in closed form from the marker cells' geometry.
//!
//! A column (constant model θ) crosses the cells' boundaries: arcs of the bisector great circles
//! of two markers, and arcs of the cut-off circles. Its zone masses are smooth in θ except where
//! the pieces a column crosses change: at a Voronoi vertex (three markers tie), where a cut-off
//! circle meets a bisector (a marker's cut-off meets its neighbour's cell), and where a column
//! is tangent to a visible cut-off circle (a square-root onset). The vertices are the outward
//! normals of the Delaunay triangles of the marker directions (the faces of their convex hull),
//! which depend only on the head position: they are kept in a [`CellGeometry`] and re-verified
//! each frame (every triangle's circumcircle still empty, at least `2n − 4` of them); only when
//! that fails is the triangulation searched again (all triples). The cut-off points of a
//! Delaunay edge are checked against the two triangles beside it (the Voronoi edge is the arc of
//! the bisector between their ties), a tangency against the marker's Delaunay neighbours (its
//! cell is their half-spaces' intersection). Since the columns themselves are computed from the
//! exact marker directions, a kink only decides where the θ quadrature breaks its pieces.

use nalgebra::Vector3;

use gazemap_study::model::TargetFrame;

/// Tolerance of the empty-circumcircle test (of the triple product, unit vectors).
const EMPTY_TOL: f64 = 1e-13;
/// Most edge flips tried before all triples are searched again.
const FLIPS: usize = 8;

/// The Delaunay triangles of a head position's marker directions and what follows from them.
#[derive(Debug, Clone, Default)]
pub(crate) struct CellGeometry {
    /// Triangles `(i, j, k)` oriented so that `(u_j − u_i) × (u_k − u_i)` points outward (to
    /// the Voronoi vertex).
    triangles: Vec<[usize; 3]>,
    /// For each triangle (when every edge has exactly two triangles), the far corners of the
    /// triangles beside its three edges; empty for a degenerate (cocircular) configuration.
    opposite: Vec<[usize; 3]>,
    /// Delaunay edges `(i, j)`, `i < j`, with the third corner of each triangle beside them.
    edges: Vec<(usize, usize, usize, usize)>,
    /// Delaunay neighbours of each marker, flattened: `neighbours[offsets[i]..offsets[i + 1]]`.
    neighbours: Vec<usize>,
    offsets: Vec<usize>,
    /// How often the triangulation was searched again (all triples).
    pub(crate) searches: usize,
}

/// A kink: a point on the unit sphere of the camera frame, and whether it is a tangency of a
/// column with a cut-off circle (a square-root end of the pieces beside it).
pub(crate) type Kink = (Vector3<f64>, bool);

impl CellGeometry {
    /// The number of triangles (2n − 4 for markers in general position).
    #[cfg(test)]
    pub(crate) fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The Delaunay triangles `(i, j, k)`, `(u_j − u_i) × (u_k − u_i)` pointing outward (to
    /// their Voronoi vertex) ([`CellGeometry::update`] must have been called).
    pub(crate) fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// The Delaunay neighbours of marker `i` ([`CellGeometry::update`] must have been called):
    /// its Voronoi cell is the intersection of their half-spaces.
    pub(crate) fn neighbours(&self, i: usize) -> &[usize] {
        &self.neighbours[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Whether the cached triangles are still the Delaunay triangulation of `units`.
    fn valid(&self, units: &[Vector3<f64>]) -> bool {
        let n = units.len();
        if n < 4 || self.offsets.len() != n + 1 || self.triangles.len() < 2 * n - 4 {
            return false;
        }
        if self.opposite.len() == self.triangles.len() {
            // Every edge locally Delaunay (the far corner of the triangle beside each edge
            // outside the circumcircle) makes a triangulation of points in convex position
            // Delaunay.
            return self
                .triangles
                .iter()
                .zip(&self.opposite)
                .all(|(&[i, j, k], far)| {
                    let v = (units[j] - units[i]).cross(&(units[k] - units[i]));
                    far.iter()
                        .all(|&m| v.dot(&(units[m] - units[i])) <= EMPTY_TOL)
                });
        }
        self.triangles.iter().all(|&[i, j, k]| {
            let v = (units[j] - units[i]).cross(&(units[k] - units[i]));
            units.iter().all(|m| v.dot(&(m - units[i])) <= EMPTY_TOL)
        })
    }

    /// Brings the triangulation up to date with `units` (searching all triples when the cached
    /// one fails its check).
    pub(crate) fn update(&mut self, units: &[Vector3<f64>]) {
        if self.valid(units) || self.flipped(units) {
            return;
        }
        self.searches += 1;
        let n = units.len();
        self.triangles.clear();
        for i in 0..n {
            for j in i + 1..n {
                let a = units[j] - units[i];
                for k in j + 1..n {
                    let v = a.cross(&(units[k] - units[i]));
                    if v.norm_squared() < 1e-24 {
                        continue;
                    }
                    let (mut above, mut below) = (false, false);
                    for (m, um) in units.iter().enumerate() {
                        if m == i || m == j || m == k {
                            continue;
                        }
                        let s = v.dot(&(um - units[i]));
                        above |= s > EMPTY_TOL;
                        below |= s < -EMPTY_TOL;
                        if above && below {
                            break;
                        }
                    }
                    if !above {
                        self.triangles.push([i, j, k]);
                    }
                    if !below {
                        self.triangles.push([i, k, j]);
                    }
                }
            }
        }
        self.derive(n);
    }

    /// Restores the cached triangulation by edge flips (Lawson's: an edge whose far corner is
    /// above the triangle's plane is replaced by the other diagonal of its two triangles),
    /// at most [`FLIPS`] of them; whether it is then Delaunay (every edge locally, then every
    /// triangle's plane with all markers below it). A head that moves a little flips one or two edges of nearly cocircular markers:
    /// cheaper than searching all triples.
    fn flipped(&mut self, units: &[Vector3<f64>]) -> bool {
        let n = units.len();
        if n < 5 || self.offsets.len() != n + 1 || self.opposite.len() != self.triangles.len() {
            return false;
        }
        for _ in 0..FLIPS {
            let failing = self
                .triangles
                .iter()
                .zip(&self.opposite)
                .enumerate()
                .find_map(|(t, (&[i, j, k], far))| {
                    let v = (units[j] - units[i]).cross(&(units[k] - units[i]));
                    (0..3)
                        .find(|&e| v.dot(&(units[far[e]] - units[i])) > EMPTY_TOL)
                        .map(|e| (t, e))
                });
            let Some((t, e)) = failing else {
                // Locally Delaunay everywhere; flips can fold the surface, so the global test
                // decides (every marker below every triangle's plane).
                return self.triangles.iter().all(|&[i, j, k]| {
                    let v = (units[j] - units[i]).cross(&(units[k] - units[i]));
                    units.iter().all(|m| v.dot(&(m - units[i])) <= EMPTY_TOL)
                });
            };
            // Triangle t is (a, b, c) with the edge (a, b); the other one is (b, a, m): the
            // quadrilateral a → m → b → c keeps its orientation in (a, m, c) and (m, b, c).
            let [i, j, k] = self.triangles[t];
            let (a, b, c) = [(i, j, k), (j, k, i), (k, i, j)][e];
            let m = self.opposite[t][e];
            let other = self
                .triangles
                .iter()
                .position(|tr| tr.contains(&a) && tr.contains(&b) && tr.contains(&m));
            let Some(t2) = other.filter(|&t2| t2 != t && m != c) else {
                return false;
            };
            self.triangles[t] = [a, m, c];
            self.triangles[t2] = [m, b, c];
            self.derive(n);
            if self.opposite.len() != self.triangles.len() {
                return false;
            }
        }
        false
    }

    /// The edges with their opposite corners, the far corners and the neighbour lists of the
    /// triangles of `n` markers.
    fn derive(&mut self, n: usize) {
        // Edges with their opposite corners, and the neighbour lists.
        self.edges.clear();
        let mut pairs: Vec<(usize, usize, usize)> = Vec::with_capacity(3 * self.triangles.len());
        for &[i, j, k] in &self.triangles {
            for (a, b, c) in [(i, j, k), (j, k, i), (k, i, j)] {
                pairs.push((a.min(b), a.max(b), c));
            }
        }
        pairs.sort_unstable();
        self.opposite.clear();
        if self.triangles.len() == 2 * n - 4 {
            self.opposite.resize(self.triangles.len(), [usize::MAX; 3]);
            let mut ok = true;
            for (t, &[i, j, k]) in self.triangles.iter().enumerate() {
                for (e, (a, b, c)) in [(i, j, k), (j, k, i), (k, i, j)].into_iter().enumerate() {
                    let key = (a.min(b), a.max(b));
                    let at = pairs.partition_point(|p| (p.0, p.1) < key);
                    let group: Vec<usize> = pairs[at..]
                        .iter()
                        .take_while(|p| (p.0, p.1) == key)
                        .map(|p| p.2)
                        .collect();
                    match group.as_slice() {
                        [x, y] if *x == c => self.opposite[t][e] = *y,
                        [x, y] if *y == c => self.opposite[t][e] = *x,
                        _ => ok = false,
                    }
                }
            }
            if !ok {
                self.opposite.clear();
            }
        }
        for group in pairs.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
            let (i, j) = (group[0].0, group[0].1);
            // A degenerate (cocircular) configuration gives an edge more than two triangles:
            // every pair of their corners is kept (spare kinks only cost columns).
            for a in 0..group.len() {
                for b in a + 1..group.len() {
                    self.edges.push((i, j, group[a].2, group[b].2));
                }
            }
            if group.len() == 1 {
                self.edges.push((i, j, group[0].2, group[0].2));
            }
        }
        if n == 2 {
            // Two markers: no triangle, and their bisector is one whole cell edge (the far
            // corner i itself makes the edge test pass everywhere on it).
            self.edges.push((0, 1, 0, 0));
        }
        let mut adj: Vec<(usize, usize)> = self
            .edges
            .iter()
            .flat_map(|&(i, j, _, _)| [(i, j), (j, i)])
            .collect();
        adj.sort_unstable();
        adj.dedup();
        self.neighbours.clear();
        self.offsets.clear();
        self.offsets.push(0);
        let mut at = 0;
        for i in 0..n {
            while at < adj.len() && adj[at].0 == i {
                self.neighbours.push(adj[at].1);
                at += 1;
            }
            self.offsets.push(self.neighbours.len());
        }
    }

    /// The kinks of the marker cells (camera frame) for a frame whose model space maps to the
    /// camera by `frame`: Voronoi vertices within the cut-off (not inside one zone), cut-off
    /// points on Voronoi edges, and tangencies of columns with visible cut-off circles.
    /// [`CellGeometry::update`] must have been called with `units`.
    pub(crate) fn kinks(
        &self,
        units: &[Vector3<f64>],
        zone_of: &[usize],
        cutoff_cos: f64,
        frame: &TargetFrame,
        out: &mut Vec<Kink>,
    ) {
        out.clear();
        for &[i, j, k] in &self.triangles {
            if zone_of[i] == zone_of[j] && zone_of[j] == zone_of[k] {
                continue;
            }
            let v = (units[j] - units[i])
                .cross(&(units[k] - units[i]))
                .normalize();
            if v.dot(&units[i]) >= cutoff_cos {
                out.push((v, false));
            }
        }
        let sin2 = 1.0 - cutoff_cos * cutoff_cos;
        for &(i, j, k1, k2) in &self.edges {
            let (ui, uj) = (&units[i], &units[j]);
            let c = ui.dot(uj);
            if c <= -1.0 + 1e-12 {
                continue;
            }
            // p = α(u_i + u_j) + β (u_i × u_j): p·u_i = p·u_j = cos c, |p| = 1.
            let alpha = cutoff_cos / (1.0 + c);
            let cross = ui.cross(uj);
            let n2 = cross.norm_squared();
            let b2 = (1.0 - alpha * alpha * 2.0 * (1.0 + c)) / n2;
            if n2 < 1e-24 || b2 <= 0.0 {
                continue;
            }
            let m = (ui + uj) * alpha;
            for sign in [-1.0, 1.0] {
                let p = m + cross * (sign * b2.sqrt());
                if p.dot(&(ui - units[k1])) >= -1e-12 && p.dot(&(ui - units[k2])) >= -1e-12 {
                    out.push((p, false));
                }
            }
        }
        // Column planes: model normal n(θ) = (cos θ, 0, −sin θ), in the camera frame
        // m(θ) = M⁻ᵀ n(θ) = cos θ m1 + sin θ m2 (d_camera ∝ M d_model). The plane is tangent
        // to marker i's cut-off circle where (u·m)² = sin²c |m|².
        let (m1, m2) = match frame {
            TargetFrame::Camera => (Vector3::x(), -Vector3::z()),
            TargetFrame::Rotated(r) => (r * Vector3::x(), -(r * Vector3::z())),
            TargetFrame::Scaled(s) => (
                Vector3::new(1.0 / s.x, 0.0, 0.0),
                Vector3::new(0.0, 0.0, -1.0 / s.z),
            ),
        };
        let (g11, g12, g22) = (m1.norm_squared(), m1.dot(&m2), m2.norm_squared());
        for (i, u) in units.iter().enumerate() {
            let (a1, a2) = (u.dot(&m1), u.dot(&m2));
            let a = a1 * a1 - sin2 * g11;
            let b = a1 * a2 - sin2 * g12;
            let cc = a2 * a2 - sin2 * g22;
            let disc = b * b - a * cc;
            if disc < 0.0 {
                continue;
            }
            let r = disc.sqrt();
            for sign in [-1.0, 1.0] {
                // Null directions (cos θ, sin θ) of [a b; b cc], in the better-conditioned form.
                let d1 = (cc, -b + sign * r);
                let d2 = (-b + sign * r, a);
                let (x, y) = if d1.0.hypot(d1.1) >= d2.0.hypot(d2.1) {
                    d1
                } else {
                    d2
                };
                let m = m1 * x + m2 * y;
                let mn = m.norm_squared();
                if mn < 1e-24 {
                    continue;
                }
                let p = u - m * (u.dot(&m) / mn);
                let Some(p) = p.try_normalize(1e-12) else {
                    continue;
                };
                let cu = p.dot(u);
                let visible = self.neighbours[self.offsets[i]..self.offsets[i + 1]]
                    .iter()
                    .all(|&k| p.dot(&units[k]) <= cu + 1e-12);
                if visible {
                    out.push((p, true));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The triangles as a set of triples, each rotated to start at its least corner.
    fn canonical(g: &CellGeometry) -> Vec<[usize; 3]> {
        let mut t: Vec<[usize; 3]> = g
            .triangles
            .iter()
            .map(|&[i, j, k]| match i.min(j).min(k) {
                m if m == i => [i, j, k],
                m if m == j => [j, k, i],
                _ => [k, i, j],
            })
            .collect();
        t.sort_unstable();
        t
    }

    /// Markers moving a little at every step (as the head does between frames): the
    /// triangulation kept by flips is the one a search of all triples finds, at every step,
    /// and the flips spare most searches.
    #[test]
    fn flips_keep_the_triangulation_a_search_finds() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut kept = CellGeometry::default();
        let mut flips_used = 0;
        for case in 0..20 {
            // 21 directions in front of the camera (a car's markers' spread).
            let mut units: Vec<Vector3<f64>> = (0..21)
                .map(|_| {
                    let (t, f) = (rng.random_range(-1.2..1.2), rng.random_range(-0.9..0.5));
                    Vector3::new(
                        -f64::cos(f) * f64::sin(t),
                        f64::sin(f),
                        -f64::cos(f) * f64::cos(t),
                    )
                })
                .collect();
            for _ in 0..200 {
                for u in &mut units {
                    let step = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    );
                    *u = (*u + step * 4e-3).normalize();
                }
                let (searches, valid) = (kept.searches, kept.valid(&units));
                kept.update(&units);
                if !valid && kept.searches == searches {
                    flips_used += 1;
                }
                let mut fresh = CellGeometry::default();
                fresh.update(&units);
                assert_eq!(canonical(&kept), canonical(&fresh), "case {case}");
                assert_eq!(kept.neighbours, fresh.neighbours, "case {case}");
            }
        }
        assert!(
            flips_used > 10 * kept.searches,
            "flips {flips_used}, searches {}",
            kept.searches
        );
    }
}
