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
//! `|γ − ∠q| ≤ acos(cos c / |q|)`. Both are walked with vectors and a pseudo-angle (no
//! trigonometry per step); φ is taken (one `atan2`) only where the zone changes. The column's
//! mass in a zone is therefore a sum of differences of the normal CDF in φ at closed-form
//! boundaries: exact, with no truncation (the window of ±6 σφ ends with the tails' mass in its
//! end zones). Over θ the columns are integrated by adaptive Simpson's rule in
//! `t = Φ(u/2)`, `u = (θ − μθ)/σθ` (weight `dp/dt = 2 e^{−3u²/8}` of the mass `p = Φ(u)`; wider
//! than p itself in the tails, so that a zone out there is not stepped over), on dyadic nodes
//! whose quantiles are tabulated once, from 8 base intervals, split while Richardson's estimate
//! of an interval's error exceeds 1e-4 of its width, or a tenth of that where a zone appears or
//! ends inside the interval (kinks, and steep onsets where a cell boundary runs nearly along the
//! columns). A frame whose mean's certified margin exceeds the angular radius of the r = 5.26
//! disk (mass beyond 1e-6) takes one classification.

use std::f64::consts::PI;
use std::sync::OnceLock;

use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use super::quadrature::GridWorkspace;
use super::{AngleGaussian, ZoneSet, to_camera};

/// Half-width of a column's window, in σφ (Φ(−6) ≈ 1e-9 goes to the end zones).
const WINDOW: f64 = 6.0;
/// Radius, in σ, of the disk whose single zone skips the quadrature (mass beyond: 1e-6).
const DISK: f64 = 5.26;
/// Levels of the dyadic nodes in t (`k / 2^LEVELS`).
const LEVELS: u32 = 12;
/// Base intervals of t (a power of two).
const BASE: usize = 8;
/// Tolerance of the θ quadrature: an interval of width w in t is accepted when Richardson's
/// estimate of its error is below `TOL · w` in every zone (a tenth of it where a zone appears
/// or ends in the interval).
const TOL: f64 = 1e-4;

/// A zone's weighted share of a column above which it counts as present in the column.
const ONSET: f64 = 1e-6;

/// Reusable buffers of [`ZoneSet::masses`].
#[derive(Debug, Clone, Default)]
pub struct MassWorkspace {
    /// No single-zone shortcut (the tests' unpruned masses).
    exhaustive: bool,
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
                let u = lo + hi; // 2 × the midpoint: u = 2 Φ⁻¹(t)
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
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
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
    /// Correlation of θ and φ: a column's φ is `N(μφ + ρσφu, σφ²(1 − ρ²))` (the window then
    /// moves with the column).
    rho: f64,
    /// Marker vectors in model space.
    model: &'a [Vector3<f64>],
    /// σ of the Eq. 1 scaling, if any.
    scale: Option<Vector3<f64>>,
    /// The zone of directions beyond every cut-off.
    beyond: usize,
    /// (sin, cos) of φ at the window's start and end.
    window: ((f64, f64), (f64, f64)),
}

/// The running sum of one column: the zone since the last boundary and Φ there.
struct Walk<'o> {
    zone: usize,
    cdf: f64,
    out: &'o mut [f64],
    /// φ at the window's start, μφ, σφ.
    phi_start: f64,
    mean: f64,
    sd: f64,
    /// √D11, √D22 (f = D^{1/2} e).
    k: (f64, f64),
}

impl Walk<'_> {
    /// The zone changes to `z` at the direction `f` (f-space, any length).
    fn cross(&mut self, z: usize, f: [f64; 2]) {
        if self.zone == usize::MAX {
            // The window's start: the mass before it goes to the first zone.
            self.zone = z;
        } else if z != self.zone {
            // φ of e ∝ D^{−1/2} f, unwrapped into the window (narrower than 2π).
            let a = (f[1] / self.k.1).atan2(f[0] / self.k.0);
            let phi = a + 2.0 * PI * ((self.phi_start - 1e-9 - a) / (2.0 * PI)).ceil();
            let c = normal_cdf((phi - self.mean) / self.sd);
            self.out[self.zone] += c - self.cdf;
            self.cdf = c;
            self.zone = z;
        }
    }
}

/// A pseudo-angle of `(x, y)` in `[0, 4)`: increasing with the angle `atan2(y, x)` taken in
/// `[0, 2π)` (0 for the zero vector).
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let s = x.abs() + y.abs();
    if s == 0.0 {
        return 0.0;
    }
    if y >= 0.0 {
        if x >= 0.0 { y / s } else { 1.0 - x / s }
    } else if x < 0.0 {
        2.0 - y / s
    } else {
        3.0 + x / s
    }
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
        let (r1, r2) = (1.0 / k1, 1.0 / k2);
        q.clear();
        q.extend(
            self.model
                .iter()
                .map(|w| [(-st * w.x - ct * w.z) * r1, w.y * r2]),
        );
        // φ given θ, and the window around it.
        let (mean, sd) = if self.rho == 0.0 {
            (d.phi, d.sd_phi)
        } else {
            (
                d.phi + self.rho * d.sd_phi * u,
                d.sd_phi * (1.0 - self.rho * self.rho).sqrt(),
            )
        };
        let window = if self.rho == 0.0 {
            self.window
        } else {
            (
                (mean - WINDOW * sd).sin_cos(),
                (mean + WINDOW * sd).sin_cos(),
            )
        };
        // The window's ends in f-space, and pseudo-angles counted from its start.
        let ((ss, cs), (se, ce)) = window;
        let fs = [k1 * cs, k2 * ss];
        let fe = [k1 * ce, k2 * se];
        let rel =
            |v: [f64; 2]| pseudo_angle(v[0] * fs[0] + v[1] * fs[1], fs[0] * v[1] - fs[1] * v[0]);
        let p_end = rel(fe);
        // The support of q in the direction of the window's start.
        let mut i = 0;
        let mut best = f64::NEG_INFINITY;
        for (k, p) in q.iter().enumerate() {
            let c = fs[0] * p[0] + fs[1] * p[1];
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
            phi_start: mean - WINDOW * sd,
            mean,
            sd,
            k: (k1, k2),
        };
        let (mut p_at, mut f_at) = (0.0, fs);
        let c0 = zones.cutoff_cos;
        for _ in 0..=2 * q.len() + 2 {
            // The next hull vertex counter-clockwise (every other point left of i → j; of
            // collinear ones the farther).
            let qi = q[i];
            let (mut j, mut c) = (usize::MAX, [0.0, 0.0]);
            for (k, qk) in q.iter().enumerate() {
                let v = [qk[0] - qi[0], qk[1] - qi[1]];
                let cross = c[0] * v[1] - c[1] * v[0];
                // (Against the zero vector of no candidate yet every cross product is 0: the
                // first point unlike q_i is taken by the length test.)
                if (cross < 0.0
                    || (cross == 0.0 && v[0] * v[0] + v[1] * v[1] > c[0] * c[0] + c[1] * c[1]))
                    && k != i
                {
                    j = k;
                    c = v;
                }
            }
            let next = (j != usize::MAX).then_some((j, c));
            // The tie with it: f along the outward normal (v_y, −v_x) of the edge; a tie
            // "before" the current position lies a turn later, beyond the window.
            let tie = next.and_then(|(j, v)| {
                let n = [v[1], -v[0]];
                let p = rel(n);
                (p >= p_at && p < p_end).then_some((j, p, n))
            });
            let p_to = tie.map_or(p_end, |(_, p, _)| p);
            // Marker i's cut-off arc within [p_at, p_to].
            let zone = zones.marker_zone[i];
            let r = (qi[0] * qi[0] + qi[1] * qi[1]).sqrt();
            if c0 <= -r {
                walk.cross(zone, f_at);
            } else if c0 >= r {
                walk.cross(self.beyond, f_at);
            } else {
                let (cb, sb) = (c0 / r, (1.0 - (c0 / r) * (c0 / r)).max(0.0).sqrt());
                let (hx, hy) = (qi[0] / r, qi[1] / r);
                let enter = [hx * cb + hy * sb, -hx * sb + hy * cb];
                let leave = [hx * cb - hy * sb, hx * sb + hy * cb];
                let (pl, ph) = (rel(enter), rel(leave));
                let inside = if pl <= ph {
                    pl <= p_at && p_at <= ph
                } else {
                    p_at <= ph || p_at >= pl
                };
                walk.cross(if inside { zone } else { self.beyond }, f_at);
                let mut events = [(pl, zone, enter), (ph, self.beyond, leave)];
                if ph < pl {
                    events.swap(0, 1);
                }
                for (p, z, f) in events {
                    if p > p_at && p < p_to {
                        walk.cross(z, f);
                    }
                }
            }
            match tie {
                Some((j, p, n)) => {
                    p_at = p;
                    f_at = n;
                    i = j;
                }
                None => break,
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
        self.masses_of(
            &AngleGaussian::independent(*d),
            frame,
            head_camera,
            work,
            out,
        );
    }

    /// [`ZoneSet::masses`] of a Gaussian of correlated angles (a calibrated prediction:
    /// [`AngleGaussian::of_prediction`]); with `rho = 0` exactly [`ZoneSet::masses`].
    pub fn masses_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let d = &g.dist;
        if !self.polygons.is_empty()
            || self.marker_positions.is_empty()
            || WINDOW * d.sd_phi >= 0.95 * PI
        {
            self.masses_reference_of(g, frame, head_camera, work, out);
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
        // The largest principal σ: at most max(σθ, σφ) for independent angles, √(σθ² + σφ²)
        // (the trace's root) otherwise.
        let sd_max = if g.rho == 0.0 {
            d.sd_theta.max(d.sd_phi)
        } else {
            d.sd_theta.hypot(d.sd_phi)
        };
        if !work.exhaustive && centre.margin > lipschitz * DISK * sd_max {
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
            rho: g.rho,
            model,
            scale,
            beyond: self.elsewhere.unwrap_or(self.road),
            window: (
                (d.phi - WINDOW * d.sd_phi).sin_cos(),
                (d.phi + WINDOW * d.sd_phi).sin_cos(),
            ),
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
        self.masses_reference_of(
            &AngleGaussian::independent(*d),
            frame,
            head_camera,
            work,
            out,
        );
    }

    /// [`ZoneSet::masses_reference`] of a Gaussian of correlated angles.
    pub fn masses_reference_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let grid = work.grid.get_or_insert_with(Box::default);
        self.masses_grid(g, frame, head_camera, grid, out);
    }
}

/// One interval of [`simpson`]: its dyadic nodes (start, middle, end), the offsets of their
/// columns in the arena, and the offset of its Simpson estimate.
type Interval = ((usize, usize, usize), (usize, usize, usize), usize);

/// Adaptive Simpson over t on an interval (its columns and Simpson estimate in `arena`, k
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
    // A zone present at some of the five columns and absent at others appears or ends inside
    // the interval (a kink, or the steep onset of a boundary nearly along the columns):
    // Richardson's estimate is unreliable there, so the interval takes a tenth of the tolerance.
    let mut onset = false;
    for z in 0..k {
        let present = [offsets.0, ol, offsets.1, or, offsets.2].map(|o| arena[o + z] > ONSET);
        onset |= present.iter().any(|&p| p) && !present.iter().all(|&p| p);
        let left = half / 6.0 * (arena[offsets.0 + z] + 4.0 * arena[ol + z] + arena[offsets.1 + z]);
        let right =
            half / 6.0 * (arena[offsets.1 + z] + 4.0 * arena[or + z] + arena[offsets.2 + z]);
        arena[sl + z] = left;
        arena[sr + z] = right;
        err = err.max((left + right - arena[whole + z]).abs());
    }
    let tol = if onset { 0.1 * TOL } else { TOL };
    if err <= 15.0 * tol * 2.0 * half || kl - ks.0 < 2 {
        for (z, o) in out.iter_mut().enumerate() {
            let two = arena[sl + z] + arena[sr + z];
            *o += two + (two - arena[whole + z]) / 15.0;
        }
    } else {
        simpson(
            c,
            arena,
            q,
            k,
            ((ks.0, kl, ks.1), (offsets.0, ol, offsets.1), sl),
            out,
        );
        simpson(
            c,
            arena,
            q,
            k,
            ((ks.1, kr, ks.2), (offsets.1, or, offsets.2), sr),
            out,
        );
    }
    arena.truncate(m);
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_study::Config;
    use gazemap_study::simulator::car::Car;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_normal_cdf_matches_pinned_values() {
        // Φ at 0, ±1, ±2, 3 (scipy.stats.norm.cdf, 16 digits).
        for (x, p) in [
            (0.0, 0.5),
            (1.0, 0.841_344_746_068_542_9),
            (-1.0, 0.158_655_253_931_457_05),
            (2.0, 0.977_249_868_051_820_8),
            (-2.0, 0.022_750_131_948_179_195),
            (3.0, 0.998_650_101_968_369_9),
        ] {
            assert!(
                (normal_cdf(x) - p).abs() < 1.5e-7,
                "Φ({x}) = {}",
                normal_cdf(x)
            );
        }
        // The nodes' weights integrate to the Gaussian's mass (trapezoid rule in t).
        let n = nodes();
        let total: f64 = n.iter().map(|(_, w)| w).sum::<f64>() / (n.len() - 1) as f64;
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }

    #[test]
    fn the_single_zone_shortcut_changes_no_mass() {
        // Narrow distributions (σ 0.5°–3°, where the shortcut fires) at random markers and head
        // positions, plus a mean on a cell boundary and one spanning three zones (where it must
        // not): the masses with the shortcut equal those without it to the tail it ignores
        // (1e-6) plus the quadrature's tolerance.
        let markers = Car::new(&Config::default().car).unwrap().markers().clone();
        let zones = ZoneSet::from_markers(&markers).unwrap();
        let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut work = MassWorkspace::default();
        let (mut a, mut b) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
        let angles = |d: Vector3<f64>| ((-d.x).atan2(-d.z), d.y.asin());
        let head = Point3::new(0.0, 0.05, 0.75);
        let dir = |id: u32| (markers.get(id).unwrap().position_m - head).normalize();
        let mut cases = Vec::new();
        for _ in 0..200 {
            let id = ids[rng.random_range(0..ids.len())];
            let (t, p) = angles(dir(id));
            let sd = rng.random_range(0.5f64..3.0).to_radians();
            cases.push(GazeDistribution {
                theta: t + rng.random_range(-4f64..4.0).to_radians(),
                phi: p + rng.random_range(-4f64..4.0).to_radians(),
                sd_theta: sd,
                sd_phi: sd * rng.random_range(0.5..2.0),
            });
        }
        // A mean on the boundary of the road (marker 1) and the left mirror (14), found by
        // bisection between them; and the centroid of a road marker, the speedometer and the
        // radio (7, 19, 20), wide enough to span the three zones.
        let mut units = Vec::new();
        zones.marker_directions(&head, &mut units);
        let (road, mirror) = (angles(dir(1)), angles(dir(14)));
        let at = |t: f64| {
            (
                road.0 + t * (mirror.0 - road.0),
                road.1 + t * (mirror.1 - road.1),
            )
        };
        let zone =
            |(t, p): (f64, f64)| zones.classify_model_angles(t, p, &TargetFrame::Camera, &units);
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if zone(at(mid)) == zone(at(0.0)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (theta, phi) = at(lo);
        cases.push(GazeDistribution {
            theta,
            phi,
            sd_theta: 0.02,
            sd_phi: 0.02,
        });
        let three: Vec<(f64, f64)> = [7, 19, 20].iter().map(|&i| angles(dir(i))).collect();
        cases.push(GazeDistribution {
            theta: three.iter().map(|a| a.0).sum::<f64>() / 3.0,
            phi: three.iter().map(|a| a.1).sum::<f64>() / 3.0,
            sd_theta: 0.15,
            sd_phi: 0.15,
        });
        let mut fired = 0;
        for (i, d) in cases.iter().enumerate() {
            let frame = if i % 2 == 0 {
                TargetFrame::Camera
            } else {
                TargetFrame::Rotated(nalgebra::Rotation3::from_euler_angles(0.05, -0.1, 0.02))
            };
            work.exhaustive = false;
            zones.masses(d, &frame, &head, &mut work, &mut a);
            work.exhaustive = true;
            zones.masses(d, &frame, &head, &mut work, &mut b);
            if a.contains(&1.0) {
                fired += 1;
            }
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-4, "{d:?}: {a:?} vs {b:?}");
            }
        }
        work.exhaustive = false;
        for (d, spans) in cases[cases.len() - 2..].iter().zip([2, 3]) {
            zones.masses(d, &TargetFrame::Camera, &head, &mut work, &mut a);
            assert!(
                a.iter().filter(|&&m| m > 0.01).count() >= spans,
                "{d:?}: {a:?}"
            );
        }
        assert!(fired >= 20, "the shortcut fired {fired} times");
    }
}
