//! The zone masses by columns of the predicted Gaussian (the method of [`ZoneSet::masses`] for
//! marker cells; the reference grid of [`super::quadrature`] checks it).
//!
//! For a fixed θ the model-space directions `d(φ) = cos φ·a + sin φ·b`
//! (`a = (−sin θ, 0, −cos θ)`, `b = (0, 1, 0)`) run along a great circle at unit speed, and on
//! it every test of the marker cells is closed form. With the marker vectors in model space
//! (`w = u` in the camera frame, `Rᵀu` in the mean-head frame, `S u` in Eq. 1 space, where
//! `d_camera ∝ S d`) the cosine to a marker is `e·p` with `e = (cos φ, sin φ)` and
//! `p = (a·w, b·w)`, up to the positive factor `1/|S d|`, and `|S d|² = eᵀ D e` with
//! `D = diag(σx² sin²θ + σz² cos²θ, σy²)` (`D = I` without scaling). In `f = D^{1/2} e` (angle
//! γ, an orientation-preserving map of the circle) the nearest marker is the point of
//! `q = D^{−1/2} p` farthest in the direction f, so the cells along the column are the normal
//! cones of the convex hull of the q's, walked by gift wrapping (a tie of markers i, j at the
//! γ of the normal of `q_j − q_i`), and the cut-off `d_camera·u ≥ cos c` is the arc
//! `|γ − ∠q| ≤ acos(cos c / |q|)`. The column's mass in a zone is therefore a sum of
//! differences of the normal CDF in φ at these closed-form boundaries: exact, with no
//! truncation (the window of ±6 σφ ends with the tails' mass in its end zones). Over θ the
//! columns are integrated by adaptive Simpson's rule in `p = Φ((θ − μθ)/σθ)` (so the weight is
//! the interval's length) on dyadic nodes, whose normal quantiles are tabulated once, from 4
//! base intervals, split while Richardson's estimate of an interval's error exceeds its share
//! of the tolerance. A frame whose mean's certified margin exceeds the angular radius of the
//! r = 5.26 disk (mass beyond 1e-6) takes one classification.

use std::f64::consts::PI;
use std::sync::OnceLock;

use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use super::quadrature::GridWorkspace;
use super::{ZoneSet, to_camera};

/// Half-width of a column's window, in σφ (Φ(−6) ≈ 1e-9 goes to the end zones).
const WINDOW: f64 = 6.0;
/// Radius, in σ, of the disk whose single zone skips the quadrature (mass beyond: 1e-6).
const DISK: f64 = 5.26;
/// Levels of the dyadic nodes in p (`k / 2^LEVELS`).
const LEVELS: u32 = 12;
/// Base intervals of p (a power of two).
const BASE: usize = 4;
/// Tolerance of the θ quadrature: an interval of width w in p is accepted when Richardson's
/// estimate of its error is below `TOL · w` in every zone.
const TOL: f64 = 5e-5;

/// Reusable buffers of [`ZoneSet::masses`].
#[derive(Debug, Clone, Default)]
pub struct MassWorkspace {
    units: Vec<Vector3<f64>>,
    model: Vec<Vector3<f64>>,
    q: Vec<[f64; 2]>,
    arena: Vec<f64>,
    grid: Option<Box<GridWorkspace>>,
}

/// The dyadic nodes `t = k / 2^LEVELS` of the θ quadrature: `u = 2 Φ⁻¹(t)` and the weight
/// `dp/dt = 2 e^{−3u²/8}` of the Gaussian's mass `p = Φ(u)` (0 at the ends).
fn nodes() -> &'static [(f64, f64)] {
    static TABLE: OnceLock<Vec<(f64, f64)>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << LEVELS;
        (0..=n)
            .map(|k| {
                if k == 0 || k == n {
                    return (0.0, 0.0);
                }
                let t = k as f64 / n as f64;
                // Bisection on Φ (monotone), 60 halvings of [−8, 8].
                let (mut lo, mut hi) = (-8.0f64, 8.0f64);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if normal_cdf(mid) < t {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let u = lo + hi;
                (u, 2.0 * (-0.375 * u * u).exp())
            })
            .collect()
    })
}

/// The standard normal CDF, absolute error below 1e-7: `Φ(x) = (1 + erf(x/√2))/2` with
/// Abramowitz & Stegun 7.1.26 for erf (|error| ≤ 1.5e-7).
pub(crate) fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// One frame's columns.
struct Columns<'a> {
    zones: &'a ZoneSet,
    d: GazeDistribution,
    /// Marker vectors in model space.
    model: &'a [Vector3<f64>],
    /// σ of the Eq. 1 scaling, if any.
    scale: Option<Vector3<f64>>,
    /// The zone of directions beyond every cut-off.
    beyond: usize,
}

/// The running sum of one column: the zone since the last boundary and Φ there.
struct Walk<'o> {
    zone: usize,
    cdf: f64,
    out: &'o mut [f64],
}

impl Walk<'_> {
    /// The zone changes to `z` at `φ`.
    fn cross(&mut self, z: usize, phi: f64, d: &GazeDistribution) {
        if self.zone == usize::MAX {
            // The window's start: the mass before it goes to the first zone.
            self.zone = z;
        } else if z != self.zone {
            let c = normal_cdf((phi - d.phi) / d.sd_phi);
            self.out[self.zone] += c - self.cdf;
            self.cdf = c;
            self.zone = z;
        }
    }
}

/// `x + 2πk` for the integer k that puts it in `[from, from + 2π)`.
fn unwrap_from(x: f64, from: f64) -> f64 {
    x + 2.0 * PI * ((from - x) / (2.0 * PI)).ceil()
}

impl Columns<'_> {
    /// The column at the node `(u, weight)`, times the weight (0 at the ends: no column).
    fn weighted(&self, (u, weight): (f64, f64), q: &mut Vec<[f64; 2]>, out: &mut [f64]) {
        if weight == 0.0 {
            out.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        self.column(u, q, out);
        out.iter_mut().for_each(|v| *v *= weight);
    }

    /// The column at `θ = μθ + σθ u`: `out[z]` its share of zone `z` (summing to 1).
    fn column(&self, u: f64, q: &mut Vec<[f64; 2]>, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let d = &self.d;
        let (st, ct) = (d.theta + d.sd_theta * u).sin_cos();
        // √D11, √D22.
        let (k1, k2) = match self.scale {
            None => (1.0, 1.0),
            Some(s) => ((s.x * s.x * st * st + s.z * s.z * ct * ct).sqrt(), s.y),
        };
        q.clear();
        q.extend(
            self.model
                .iter()
                .map(|w| [(-st * w.x - ct * w.z) / k1, w.y / k2]),
        );
        let isotropic = k1 == k2;
        // φ ↔ γ (the angle of f = D^{1/2} e), both unwrapped: |φ − γ| < π/2.
        let to_gamma = |phi: f64| {
            if isotropic {
                return phi;
            }
            let (s, c) = phi.sin_cos();
            let g = (k2 * s).atan2(k1 * c);
            g + 2.0 * PI * ((phi - g) / (2.0 * PI)).round()
        };
        let to_phi = |gamma: f64| {
            if isotropic {
                return gamma;
            }
            let (s, c) = gamma.sin_cos();
            let p = (k1 * s).atan2(k2 * c);
            p + 2.0 * PI * ((gamma - p) / (2.0 * PI)).round()
        };
        let (g_start, g_end) = (
            to_gamma(d.phi - WINDOW * d.sd_phi),
            to_gamma(d.phi + WINDOW * d.sd_phi),
        );
        // The support of q in the direction of the window's start.
        let (sg, cg) = g_start.sin_cos();
        let mut i = 0;
        let mut best = f64::NEG_INFINITY;
        for (k, p) in q.iter().enumerate() {
            let c = cg * p[0] + sg * p[1];
            if c > best {
                best = c;
                i = k;
            }
        }
        let zones = self.zones;
        let mut walk = Walk {
            zone: usize::MAX,
            cdf: 0.0,
            out,
        };
        let mut at = g_start;
        let c0 = zones.cutoff_cos;
        for _ in 0..=2 * q.len() + 2 {
            // The next hull vertex counter-clockwise (every other point left of i → j; of
            // collinear ones the farther).
            let qi = q[i];
            let mut next: Option<(usize, [f64; 2])> = None;
            for (k, qk) in q.iter().enumerate() {
                let v = [qk[0] - qi[0], qk[1] - qi[1]];
                if k == i || (v[0] == 0.0 && v[1] == 0.0) {
                    continue;
                }
                match next {
                    None => next = Some((k, v)),
                    Some((_, c)) => {
                        let cross = c[0] * v[1] - c[1] * v[0];
                        if cross < 0.0
                            || (cross == 0.0 && v[0] * v[0] + v[1] * v[1] > c[0] * c[0] + c[1] * c[1])
                        {
                            next = Some((k, v));
                        }
                    }
                }
            }
            // The tie with it: f along the outward normal (v_y, −v_x) of the edge.
            let tie = next.map_or(f64::INFINITY, |(_, v)| {
                unwrap_from((-v[0]).atan2(v[1]), at - 1e-12)
            });
            let end = tie.min(g_end);
            // Marker i's cut-off arcs within [at, end].
            let zone = zones.marker_zone[i];
            let r = qi[0].hypot(qi[1]);
            if c0 <= -r {
                walk.cross(zone, to_phi(at), d);
            } else if c0 >= r {
                walk.cross(self.beyond, to_phi(at), d);
            } else {
                let half = (c0 / r).acos();
                let centre = unwrap_from(qi[1].atan2(qi[0]) + half, at) - half;
                let (mut lo, mut hi) = (centre - half, centre + half);
                let mut x = at;
                loop {
                    if x < lo {
                        walk.cross(self.beyond, to_phi(x), d);
                        if lo >= end {
                            break;
                        }
                        x = lo;
                    }
                    walk.cross(zone, to_phi(x), d);
                    if hi >= end {
                        break;
                    }
                    walk.cross(self.beyond, to_phi(hi), d);
                    x = hi;
                    lo += 2.0 * PI;
                    hi += 2.0 * PI;
                    if lo >= end {
                        break;
                    }
                }
            }
            match next {
                Some((j, _)) if tie < g_end => {
                    at = tie;
                    i = j;
                }
                _ => break,
            }
        }
        walk.out[walk.zone] += 1.0 - walk.cdf;
    }
}

impl ZoneSet {
    /// The probability mass of a predicted distribution in each zone (sums to 1), written into
    /// `out` (length [`ZoneSet::len`]). `head_camera` is the measured head position (apex of
    /// the marker cells), `frame` the map of the model's angle space to the camera frame.
    /// Columns with closed-form cell boundaries (module `zones::columns`); zone sets with
    /// polygons, and distributions wider than σφ = 30°, use the reference grid
    /// ([`ZoneSet::masses_reference`]).
    pub fn masses(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        if !self.polygons.is_empty()
            || self.marker_positions.is_empty()
            || WINDOW * d.sd_phi >= 0.95 * PI
        {
            self.masses_reference(d, frame, head_camera, work, out);
            return;
        }
        out.iter_mut().for_each(|v| *v = 0.0);
        self.marker_directions(head_camera, &mut work.units);
        // The mean's zone and certified margin against the disk's angular radius.
        let (st, ct) = d.theta.sin_cos();
        let (sp, cp) = d.phi.sin_cos();
        let centre = self.classify_with_margin(
            &to_camera(frame, -cp * st, sp, -cp * ct),
            &work.units,
            &self.marker_zone,
        );
        let lipschitz = match frame {
            TargetFrame::Camera | TargetFrame::Rotated(_) => 1.0,
            // x ↦ Sx/|Sx| on unit vectors: |(I − ŷŷᵀ) S t| / |Sx| ≤ s_max / s_min.
            TargetFrame::Scaled(s) => s.abs().max() / s.abs().min(),
        };
        if centre.margin > lipschitz * DISK * d.sd_theta.max(d.sd_phi) {
            out[centre.zone] = 1.0;
            return;
        }
        let (scale, model) = (
            match frame {
                TargetFrame::Scaled(s) => Some(*s),
                _ => None,
            },
            &mut work.model,
        );
        model.clear();
        let inverse = match frame {
            TargetFrame::Rotated(r) => r.inverse(),
            _ => nalgebra::Rotation3::identity(),
        };
        model.extend(work.units.iter().map(|u| match frame {
            TargetFrame::Camera => *u,
            TargetFrame::Rotated(_) => inverse * u,
            TargetFrame::Scaled(s) => u.component_mul(s),
        }));
        let c = Columns {
            zones: self,
            d: *d,
            model,
            scale,
            beyond: self.elsewhere.unwrap_or(self.road),
        };
        let k = self.len();
        let u = nodes();
        let n = 1usize << LEVELS;
        let step = n / (2 * BASE);
        // Columns at the base intervals' ends and midpoints, then each interval's Simpson sum.
        let arena = &mut work.arena;
        arena.clear();
        arena.resize((2 * BASE + 1 + BASE) * k, 0.0);
        let (cols, wholes) = arena.split_at_mut((2 * BASE + 1) * k);
        for (i, g) in cols.chunks_exact_mut(k).enumerate() {
            c.weighted(u[i * step], &mut work.q, g);
        }
        let w = 2.0 * step as f64 / n as f64;
        for (b, whole) in wholes.chunks_exact_mut(k).enumerate() {
            for (z, s) in whole.iter_mut().enumerate() {
                let at = |i: usize| cols[(2 * b + i) * k + z];
                *s = w / 6.0 * (at(0) + 4.0 * at(1) + at(2));
            }
        }
        for b in 0..BASE {
            let ks = (2 * b * step, (2 * b + 1) * step, (2 * b + 2) * step);
            let offsets = (2 * b * k, (2 * b + 1) * k, (2 * b + 2) * k);
            let whole = (2 * BASE + 1 + b) * k;
            simpson(&c, arena, &mut work.q, k, (ks, offsets, whole), out);
        }
        // Richardson's correction can leave a zone a rounding below zero.
        out.iter_mut().for_each(|v| *v = v.max(0.0));
        let s: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= s);
    }

    /// The zone masses by the reference adaptive grid of the normalized square (the reference
    /// of [`ZoneSet::masses`]' tests, and the method of zone sets with polygons). Sums to 1.
    pub fn masses_reference(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let grid = work.grid.get_or_insert_with(Box::default);
        self.masses_grid(d, frame, head_camera, grid, out);
    }
}

/// One interval of [`simpson`]: its dyadic nodes (start, middle, end), the offsets of their
/// columns in the arena, and the offset of its Simpson estimate.
type Interval = ((usize, usize, usize), (usize, usize, usize), usize);

/// Adaptive Simpson over p on an interval (its columns and Simpson estimate in `arena`, k
/// values each); adds the interval's masses to `out`.
fn simpson(
    c: &Columns<'_>,
    arena: &mut Vec<f64>,
    q: &mut Vec<[f64; 2]>,
    k: usize,
    (ks, offsets, whole): Interval,
    out: &mut [f64],
) {
    let u = nodes();
    let n = 1usize << LEVELS;
    let m = arena.len();
    let (kl, kr) = ((ks.0 + ks.1) / 2, (ks.1 + ks.2) / 2);
    // Layout from m: left column, right column, left estimate, right estimate.
    let (ol, or, sl, sr) = (m, m + k, m + 2 * k, m + 3 * k);
    arena.resize(m + 4 * k, 0.0);
    c.weighted(u[kl], q, &mut arena[ol..ol + k]);
    c.weighted(u[kr], q, &mut arena[or..or + k]);
    let half = (ks.2 - ks.0) as f64 / n as f64 / 2.0;
    let mut err = 0.0f64;
    for z in 0..k {
        let left = half / 6.0 * (arena[offsets.0 + z] + 4.0 * arena[ol + z] + arena[offsets.1 + z]);
        let right =
            half / 6.0 * (arena[offsets.1 + z] + 4.0 * arena[or + z] + arena[offsets.2 + z]);
        arena[sl + z] = left;
        arena[sr + z] = right;
        err = err.max((left + right - arena[whole + z]).abs());
    }
    if err <= 15.0 * TOL * 2.0 * half || kl - ks.0 < 2 {
        for (z, o) in out.iter_mut().enumerate() {
            let two = arena[sl + z] + arena[sr + z];
            *o += two + (two - arena[whole + z]) / 15.0;
        }
    } else {
        simpson(c, arena, q, k, ((ks.0, kl, ks.1), (offsets.0, ol, offsets.1), sl), out);
        simpson(c, arena, q, k, ((ks.1, kr, ks.2), (offsets.1, or, offsets.2), sr), out);
    }
    arena.truncate(m);
}
