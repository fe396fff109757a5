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
//! by a disk (built per frame by module `cells`), so its boundary is a cycle of great-circle arcs (an edge shared with marker j)
//! and cut-off arcs, counter-clockwise about `u`. Each is a curve `d(s) = C + cos s·A + sin s·B`
//! that stays one under the linear map to model space (the frame's map of angles); then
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
//! **The quadrature.** Each curve is bisected (in s) while the whitened length of a part,
//! estimated by the chord through its middle, exceeds [`LEAF`]; a part takes five-point
//! Gauss–Lobatto (its ends are the neighbours', its middle the length estimate's: two new
//! points). A part that stays farther than [`FAR`] from the mean (its ends, or its ends and
//! middle) takes the angle Δα it subtends times one minus the mean of `e^{−r²/2}` (trapezoid on
//! its ends, Simpson with its middle; the term is below 1.1e-2 there). Against the columns
//! converged to 1e-9 on the study's frames the largest error is 4e-5 (docs/attention.md).
//!
//! **Where it does not apply** (the caller falls back to the columns, counted by reason): no
//! "elsewhere" zone, markers closer than 1e-6 rad, a cut-off of 60° or more, σθ above 40° (the
//! mass past θ = μθ ± π would be lost), a boundary whose bisection does not end (a cell that
//! winds around a model pole or crosses its branch's seam), a cell's boundary that is not a
//! proper cycle, a shared edge outside the other cell's branch, and any zone out of
//! [−1e-6, 1 + 1e-6]. A cell certainly farther than [`SKIP`] from the mean (its marker's angle
//! less the cut-off, over the σ and the map's Lipschitz constant, in the camera frame and in
//! model space) is not built.

use std::f64::consts::{PI, TAU};

use gazemap_study::model::TargetFrame;
use nalgebra::{Rotation3, Vector3};

use super::cells::{Cells, Edge, NONE};
use super::column::{atan2_fast, sin_cos_near};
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
    /// A boundary's bisection did not end (it crosses the chart's seam or pole).
    Bisection,
    /// A cell's boundary with the disk was not a proper cycle, or a zone's mass out of range.
    Topology,
}

/// Reusable buffers and counters of the contour masses.
#[derive(Debug, Clone, Default)]
pub(crate) struct ContourScratch {
    cells: Cells,
    vertices: Vec<Option<(Vector3<f64>, At)>>,
    near: Vec<bool>,
    branches: Vec<(f64, [f64; PLANES])>,
    /// Frames whose masses the contours gave.
    pub(crate) frames: usize,
    /// Frames handed to the columns, by [`Fallback`].
    pub(crate) fallbacks: [usize; 4],
    /// Points of the boundaries evaluated.
    pub(crate) evaluations: usize,
    /// The Delaunay triangulation of the marker directions (kept across frames).
    geometry: CellGeometry,
}

/// One Gaussian of the model-angle plane, whitened: `z1 = (θ − μθ)/σθ`,
/// `z2 = k((φ − μφ)/σφ − ρ z1)`, `k = 1/√(1 − ρ²)`.
#[derive(Debug, Clone, Copy)]
struct Plane {
    mu: (f64, f64),
    inv_sd: (f64, f64),
    rho: f64,
    k: f64,
}

/// Most Gaussians integrated at once: the prediction and its reflections across both poles.
const PLANES: usize = 3;

/// The Gaussians integrated over the cells (the prediction, and its reflections across the
/// model poles where they carry mass) and the branch of θ of the cell being integrated:
/// `(centre − π, centre + π]`.
struct Whitening {
    planes: [Plane; PLANES],
    n: usize,
    centre: f64,
}

/// A curve of model-space directions (not unit): `d(s) = c + cos s·a + sin s·b`.
struct Curve {
    c: Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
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
}

/// A whitened point (one per Gaussian) with what its slope along a curve needs: θ in the
/// cell's branch, the model direction and the slopes' denominators.
#[derive(Debug, Clone, Copy)]
struct At {
    z: [[f64; 2]; PLANES],
    theta: f64,
    d: Vector3<f64>,
    /// `|d_xz|²`, `1/|d_xz|²` and `1/(|d_xz| |d|²)` (the slopes' denominators).
    xz2: f64,
    inv_xz2: f64,
    inv_phi: f64,
}

/// A point of a curve: where it is (in each Gaussian's whitened plane), and the integrand
/// there (summed over the Gaussians).
#[derive(Debug, Clone, Copy)]
struct Node {
    z: [[f64; 2]; PLANES],
    flux: f64,
}

/// `a + 2πk` nearest to `centre`.
fn wrap_near(a: f64, centre: f64) -> f64 {
    // round(k) by a truncating cast (no libm call).
    let k = (a - centre) / TAU;
    a - TAU * ((k + 0.5f64.copysign(k)) as i64 as f64)
}

impl Whitening {
    /// Integrates the next cell in the branch of θ around `centre`.
    /// `means`: each Gaussian's μθ in that branch, as the cells' sharing of edges was decided
    /// with (computed once: re-wrapping a mean exactly π from the centre could pick the other
    /// copy).
    fn set_centre(&mut self, (centre, means): (f64, [f64; PLANES])) {
        self.centre = centre;
        for (p, mean) in self.planes[..self.n].iter_mut().zip(means) {
            p.mu.0 = mean;
        }
    }

    /// The whitened points of the model direction `d` (not unit).
    fn point(&self, d: Vector3<f64>) -> At {
        let xz2 = d.x * d.x + d.z * d.z;
        let xz = xz2.sqrt();
        let mut theta = atan2_fast(-d.x, -d.z);
        if theta - self.centre > PI {
            theta -= TAU;
        } else if theta - self.centre <= -PI {
            theta += TAU;
        }
        let phi = atan2_fast(d.y, xz);
        let mut z = [[0.0; 2]; PLANES];
        for (z, p) in z.iter_mut().zip(&self.planes[..self.n]) {
            let z1 = (theta - p.mu.0) * p.inv_sd.0;
            *z = [z1, p.k * ((phi - p.mu.1) * p.inv_sd.1 - p.rho * z1)];
        }
        // One division for both slopes' denominators.
        let r2 = xz2 + d.y * d.y;
        let inv = 1.0 / (xz2 * xz * r2);
        At {
            z,
            theta,
            d,
            xz2,
            inv_xz2: inv * xz * r2,
            inv_phi: inv * xz2,
        }
    }

    /// The integrand at `at` along the model-direction derivative `dd`.
    fn node(&self, at: &At, dd: Vector3<f64>) -> Node {
        let d = &at.d;
        // dθ = (d_z d'_x − d_x d'_z)/|d_xz|², dφ = (|d_xz|² d'_y − d_y (d_xz·d'_xz))/(|d_xz| |d|²).
        let t1 = (d.z * dd.x - d.x * dd.z) * at.inv_xz2;
        let p1 = (at.xz2 * dd.y - d.y * (d.x * dd.x + d.z * dd.z)) * at.inv_phi;
        let mut total = 0.0;
        for (z, p) in at.z.iter().zip(&self.planes[..self.n]) {
            let dz1 = t1 * p.inv_sd.0;
            total += flux(*z, [dz1, p.k * (p1 * p.inv_sd.1 - p.rho * dz1)]);
        }
        Node {
            z: at.z,
            flux: total,
        }
    }

    /// The node of curve `k` at the parameter whose (cos, sin) is `(cs, sn)`.
    fn at(&self, k: &Curve, (cs, sn): (f64, f64)) -> Node {
        let at = self.point(k.c + k.a * cs + k.b * sn);
        self.node(&at, k.b * cs - k.a * sn)
    }

    /// A far part's `∫ (1 − e^{−|z|²/2}) dα`: the angle Δα it subtends, less `e^{−r²/2} Δα`
    /// by the trapezoid rule on its ends, or Simpson's with its middle `nm`.
    fn far_part(&self, n0: &Node, n1: &Node, nm: Option<&Node>) -> f64 {
        let tail = |z: [f64; 2]| (-0.5 * dot(z, z)).exp();
        (0..self.n)
            .map(|p| {
                let (z0, z1) = (n0.z[p], n1.z[p]);
                let angle = atan2_fast(cross(z0, z1), dot(z0, z1));
                let ends = tail(z0) + tail(z1);
                let mean = match nm {
                    Some(m) => (ends + 4.0 * tail(m.z[p])) / 6.0,
                    None => 0.5 * ends,
                };
                angle * (1.0 - mean)
            })
            .sum()
    }

    /// `∫ (1 − e^{−|z|²/2}) dα` along `k` from `s0` to `s1` (nodes `n0`, `n1` there),
    /// bisected while a part is longer than [`LEAF`]; `None` where the bisection does not end.
    fn integral(
        &self,
        k: &Curve,
        (s0, s1): (f64, f64),
        (n0, n1): (Node, Node),
        depth: u32,
        evaluations: &mut usize,
    ) -> Option<f64> {
        // A part whose ends are far apart less than from the mean (a chord of an arc of at
        // most a quarter turn: the arc bulges by at most a quarter of its chord).
        if (0..self.n).all(|p| {
            let (z0, z1) = (n0.z[p], n1.z[p]);
            norm(z0).min(norm(z1)) - 0.75 * dist(z0, z1) > FAR
        }) {
            return Some(self.far_part(&n0, &n1, None));
        }
        let sm = 0.5 * (s0 + s1);
        let (sn, cs) = sin_cos_small(sm);
        let nm = self.at(k, (cs, sn));
        *evaluations += 1;
        // The part's whitened length and nearest approach, the worst over the Gaussians.
        let (mut length, mut far) = (0.0f64, true);
        for p in 0..self.n {
            let (z0, zm, z1) = (n0.z[p], nm.z[p], n1.z[p]);
            let l = dist(z0, zm) + dist(zm, z1);
            length = length.max(l);
            far &= norm(z0).min(norm(zm)).min(norm(z1)) - 0.5 * l > FAR;
        }
        if far {
            // Δα: the part subtends less than π (it stays farther than its length).
            return Some(self.far_part(&n0, &n1, Some(&nm)));
        }
        if length > LEAF {
            if depth >= MAX_DEPTH {
                return None;
            }
            let left = self.integral(k, (s0, sm), (n0, nm), depth + 1, evaluations)?;
            let right = self.integral(k, (sm, s1), (nm, n1), depth + 1, evaluations)?;
            return Some(left + right);
        }
        // Five-point Lobatto: the ends, the middle and ±√(3/7) of the half-width.
        let h = 0.5 * (s1 - s0);
        let (sx, cx) = sin_cos_small(LOBATTO_X * h);
        let left = self.at(k, (cs * cx + sn * sx, sn * cx - cs * sx));
        let right = self.at(k, (cs * cx - sn * sx, sn * cx + cs * sx));
        *evaluations += 2;
        let v = h
            * (LOBATTO_W[0] * (n0.flux + n1.flux)
                + LOBATTO_W[1] * (left.flux + right.flux)
                + LOBATTO_W[2] * nm.flux);
        v.is_finite().then_some(v)
    }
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

/// The integrand `g(|z|²) (z × z')`, `g(t) = (1 − e^{−t/2}) / t` (its series near 0).
fn flux(z: [f64; 2], dz: [f64; 2]) -> f64 {
    let t = z[0] * z[0] + z[1] * z[1];
    let g = if t < 1e-4 {
        0.5 - t / 8.0 + t * t / 48.0
    } else if t < 0.5 {
        -(-0.5 * t).exp_m1() / t
    } else {
        (1.0 - (-0.5 * t).exp()) / t
    };
    g * cross(z, dz)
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
    let mut w = Whitening {
        planes: [plane((d.theta, d.phi), g.rho); PLANES],
        n: 1,
        centre: d.theta,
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
    s.geometry.update(units);
    s.cells.build(units, c, &s.near, &s.geometry)?;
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

    out.iter_mut().for_each(|v| *v = 0.0);
    let zone_of = &zones.marker_zone;
    let mut evaluations = 0;
    for (i, cell) in s.cells.cells.iter().enumerate() {
        if !s.near[i] {
            continue;
        }
        w.set_centre(s.branches[i]);
        let pieces = &s.cells.pieces[cell.first..cell.first + cell.len];
        // Each vertex's camera direction and whitened point once (a piece's end is the next
        // one's start).
        let n = pieces.len();
        s.vertices.clear();
        s.vertices.resize(n, None);
        let on_sphere = |x: [f64; 2]| (cell.u + cell.e1 * x[0] + cell.e2 * x[1]).normalize();
        let cap = Curve {
            c: to_model(cell.u * cos_c),
            a: to_model(cell.e1 * sin_c),
            b: to_model(cell.e2 * sin_c),
        };
        for (p, piece) in pieces.iter().enumerate() {
            let owner = zone_of[i];
            // An edge shared with a built cell of the same branches is integrated once: by
            // the lower marker, for both zones (never within one zone). Otherwise (marker j's
            // cell not built, or integrated in another branch of θ) each cell integrates it
            // for itself.
            let (bi, branches) = (s.branches[i], &s.branches);
            let shared = |j: usize| {
                s.near[j] && branches[j].1 == bi.1 && (branches[j].0 - bi.0).abs() < 0.5 * PI
            };
            let other = match piece.edge {
                Edge::Shared(j) if j == NONE || (shared(j) && (zone_of[j] == owner || j < i)) => {
                    continue;
                }
                Edge::Shared(j) => shared(j).then_some(zone_of[j]),
                Edge::Cap | Edge::Circle => None,
            };
            let q = (p + 1) % n;
            for v in [p, q] {
                if s.vertices[v].is_none() {
                    let at = on_sphere(pieces[v].x);
                    s.vertices[v] = Some((at, w.point(to_model(at))));
                    evaluations += 1;
                }
            }
            let ((p0, v0), (p1, v1)) = (s.vertices[p].unwrap(), s.vertices[q].unwrap());
            // An edge counted for marker j's zone too must be in j's branch of θ as well.
            if let (Edge::Shared(j), Some(_)) = (piece.edge, other)
                && [v0.theta, v1.theta]
                    .iter()
                    .any(|t| (t - s.branches[j].0).abs() >= PI)
            {
                return Err(Fallback::Topology);
            }
            let value = match piece.edge {
                Edge::Shared(_) => {
                    // The great-circle arc cos s·p0 + sin s·dir, s ∈ [0, Ω].
                    let along = p1 - p0 * p0.dot(&p1);
                    let (sin_o, cos_o) = (along.norm(), p0.dot(&p1));
                    let Some(dir) = along.try_normalize(1e-15) else {
                        continue;
                    };
                    let k = Curve {
                        c: Vector3::zeros(),
                        a: to_model(p0),
                        b: to_model(dir),
                    };
                    let ends = (w.node(&v0, k.b), w.node(&v1, k.b * cos_o - k.a * sin_o));
                    let omega = atan2_fast(sin_o, cos_o);
                    w.integral(&k, (0.0, omega), ends, 0, &mut evaluations)
                }
                Edge::Cap | Edge::Circle => {
                    // The cut-off circle cos c·u + sin c (cos s·e1 + sin s·e2), in parts of at
                    // most a radian, each parameterized from its start.
                    let (x0, x1) = (piece.x, pieces[q].x);
                    let span = match piece.edge {
                        Edge::Circle => TAU,
                        _ => atan2_fast(cross(x0, x1), dot(x0, x1)).rem_euclid(TAU),
                    };
                    let parts = span.ceil().max(1.0) as usize;
                    let step = span / parts as f64;
                    let (sin_step, cos_step) = sin_cos_small(step);
                    let mut dir = (x0[0] / tan_c, x0[1] / tan_c);
                    let mut start = w.node(&v0, cap.b * dir.0 - cap.a * dir.1);
                    let mut total = Some(0.0);
                    for part in 0..parts {
                        let k = Curve {
                            c: cap.c,
                            a: cap.a * dir.0 + cap.b * dir.1,
                            b: cap.b * dir.0 - cap.a * dir.1,
                        };
                        let end = if part + 1 == parts {
                            w.node(&v1, k.b * cos_step - k.a * sin_step)
                        } else {
                            evaluations += 1;
                            w.at(&k, (cos_step, sin_step))
                        };
                        total = total
                            .zip(w.integral(&k, (0.0, step), (start, end), 0, &mut evaluations))
                            .map(|(t, v)| t + v);
                        start = end;
                        dir = (
                            dir.0 * cos_step - dir.1 * sin_step,
                            dir.1 * cos_step + dir.0 * sin_step,
                        );
                    }
                    total
                }
            }
            .ok_or(Fallback::Bisection)?;
            out[owner] += value;
            if let Some(o) = other {
                out[o] -= value;
            }
        }
    }
    s.evaluations += evaluations;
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
