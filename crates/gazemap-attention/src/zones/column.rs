//! One column of the zone masses (the integrand of module `columns`' θ quadrature): the
//! closed-form walk along the great circle of constant θ, and its replay.
//!
//! A column's cells are the normal cones of the convex hull of the marker points `q` projected
//! on the column's plane (module `columns` says how), visited from the window's start to its
//! end: the *chain* of hull vertices whose cones meet the window. [`Columns::column`] finds the
//! chain by gift wrapping (one scan of all markers per step) and then walks it: each vertex's
//! cut-off arc, and the normal-CDF difference in φ at every change of zone. Between the θ at
//! which the cells' combinatorics change (Voronoi vertices, the window's ends sweeping over a
//! cell edge) the chain is the same in every column, so [`Columns::column_replayed`] first tries
//! the chain of the column before it: it recomputes the ties of consecutive vertices of that
//! chain in this column and *verifies* that they are still the hull's (every marker on the inner
//! side of each tie's edge, to 1e-12 of the edge's length; the first vertex the support at the
//! window's start and the last at its end; the ties in order within the window). A chain that
//! passes is the one gift wrapping would find (up to cells of zero width), so the masses are the
//! walk's; where a link fails, the links before it are kept and gift wrapping goes on from the
//! last of them. Where the first vertex is not the support at the window's start any more, the
//! support is taken as the new first vertex (the links before it dropped when it is further on
//! in the chain, else put in front of it) and verified as the others. Both then share the same
//! walk of the chain (cut-off arcs and CDF differences), so a replayed column equals the walked
//! one (tested, `a_replayed_chain_gives_the_walks_masses`).

use std::f64::consts::PI;

/// 1/(2π).
const FRAC_1_2PI: f64 = 0.5 * std::f64::consts::FRAC_1_PI;

use gazemap_study::GazeDistribution;
use nalgebra::Vector3;

use super::ZoneSet;
use super::columns::normal_cdf;

/// One frame's columns.
pub(super) struct Columns<'a> {
    pub(super) zones: &'a ZoneSet,
    pub(super) d: GazeDistribution,
    /// Correlation of θ and φ: a column's φ is `N(μφ + ρσφu, σφ²(1 − ρ²))` (the window then
    /// moves with the column).
    pub(super) rho: f64,
    /// Marker vectors in model space.
    pub(super) model: &'a [Vector3<f64>],
    /// σ of the Eq. 1 scaling, if any.
    pub(super) scale: Option<Vector3<f64>>,
    /// The zone of directions beyond every cut-off.
    pub(super) beyond: usize,
    /// (sin, cos) of φ at the window's start and end.
    pub(super) window: ((f64, f64), (f64, f64)),
    /// Half-width of the window in (conditional) σφ.
    pub(super) half: f64,
    /// (sin, cos) of μθ: a column's θ = μθ + σθu by the sum formulas.
    pub(super) theta_sc: (f64, f64),
}

/// One vertex of a column's chain: the marker, and where its cone begins (the pseudo-angle
/// from the window's start, and the f-space direction there).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Link {
    marker: usize,
    p: f64,
    f: [f64; 2],
}

/// Buffers of the columns, reused across columns and frames: the markers' projections and
/// the last column's chain (the next column's first guess).
#[derive(Debug, Clone, Default)]
pub(crate) struct ColumnScratch {
    q: Vec<[f64; 2]>,
    chain: Vec<Link>,
    /// Columns whose chain was found by gift wrapping, and replayed (counters of the benchmark).
    pub(super) walks: usize,
    pub(super) replays: usize,
    /// Columns whose chain was replayed in part and completed by gift wrapping.
    pub(super) repairs: usize,
    /// Gift wrapping in every column (the tests' comparison).
    pub(super) no_replay: bool,
    /// Replayed columns whose chain began at another vertex (the window's start passed a
    /// tie; a counter of the tests).
    pub(super) restarts: usize,
}

impl ColumnScratch {
    /// Forget the last chain (a new frame: another Gaussian, head position or map).
    pub(super) fn forget(&mut self) {
        self.chain.clear();
    }
}

/// A column's quantities: `√D11, √D22` (f = D^{1/2} e), the window's ends in f-space and the
/// pseudo-angle of its end from its start, and φ's distribution there.
struct At {
    k: (f64, f64),
    fs: [f64; 2],
    fe: [f64; 2],
    p_end: f64,
    phi_start: f64,
    mean: f64,
    sd: f64,
}

impl At {
    /// The pseudo-angle of `v` counted counter-clockwise from the window's start.
    fn rel(&self, v: [f64; 2]) -> f64 {
        let fs = self.fs;
        pseudo_angle(v[0] * fs[0] + v[1] * fs[1], fs[0] * v[1] - fs[1] * v[0])
    }
}

/// The running sum of one column: the zone since the last boundary and Φ there.
struct Walk<'o> {
    zone: usize,
    cdf: f64,
    out: &'o mut [f64],
    /// φ at the window's start, μφ, 1/σφ.
    phi_start: f64,
    mean: f64,
    inv_sd: f64,
    /// 1/√D11, 1/√D22 (e ∝ D^{−1/2} f).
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
            let a = atan2_fast(f[1] * self.k.1, f[0] * self.k.0);
            let phi = a + 2.0 * PI * ((self.phi_start - 1e-9 - a) * FRAC_1_2PI).ceil();
            let c = normal_cdf((phi - self.mean) * self.inv_sd);
            self.out[self.zone] += c - self.cdf;
            self.cdf = c;
            self.zone = z;
        }
    }
}

/// `atan2(y, x)` within 1e-9 rad, in `[−π, π]` (±π where std's is ∓π for `y = −0`; 0 for
/// the zero vector): atan on [0, 1] by an odd polynomial of degree 19, fitted by iteratively
/// reweighted least squares to NumPy's `arctan` at 4 000 Chebyshev nodes (largest error
/// 8.9e-10 on 200 001 points), and the octant's symmetries. About a third of std's cost; the
/// column's φ at a zone change needs no more (a CDF argument off by 1e-9/σφ).
///
/// Branch-free (selects only), so that loops over it vectorize (the contours' boundary points).
#[inline(always)]
pub(super) fn atan2_fast(y: f64, x: f64) -> f64 {
    const C: [f64; 10] = [
        9.999_999_805_614_915e-1,
        -3.333_318_038_107_441e-1,
        1.999_643_686_113_202e-1,
        -1.424_722_293_868_837e-1,
        1.087_801_068_804_767e-1,
        -8.213_762_934_477_192e-2,
        5.502_811_178_372_602e-2,
        -2.849_077_983_650_872e-2,
        9.567_339_648_343_859e-3,
        -1.509_302_602_937_787e-3,
    ];
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ay > ax;
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    let a = if hi == 0.0 { 0.0 } else { lo / hi };
    let s = a * a;
    let mut p = C[9];
    for c in C[..9].iter().rev() {
        p = p * s + c;
    }
    let r = a * p;
    let r = if steep {
        std::f64::consts::FRAC_PI_2 - r
    } else {
        r
    };
    let r = if x < 0.0 { PI - r } else { r };
    if y < 0.0 { -r } else { r }
}

/// `(sin x, cos x)` within 1e-15 for `|x| ≤ 1` by their Taylor polynomials to degree 17 and 18
/// (remainders below 1/18! and 1/19! ≈ 8e-18), std's `sin_cos` beyond: a column's
/// `θ = μθ + σθu` from the sum formulas (σθu is within 1 rad for every column but the
/// farthest tails of wide distributions), at about a third of std's cost.
pub(super) fn sin_cos_near(x: f64) -> (f64, f64) {
    if x.abs() > 1.0 {
        return x.sin_cos();
    }
    let s = x * x;
    // 1/n! for n = 2 … 18.
    const F: [f64; 17] = [
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
        1.0 / 87_178_291_200.0,
        1.0 / 1_307_674_368_000.0,
        1.0 / 20_922_789_888_000.0,
        1.0 / 355_687_428_096_000.0,
        1.0 / 6_402_373_705_728_000.0,
    ];
    // sin x = x (1 − s/3! + s²/5! − …), cos x = 1 − s/2! + s²/4! − … (Horner in s).
    let mut sin = F[15];
    let mut cos = F[16];
    for k in (0..8).rev() {
        if k < 7 {
            sin = F[2 * k + 1] - s * sin;
        }
        cos = F[2 * k] - s * cos;
    }
    (x * (1.0 - s * sin), 1.0 - s * cos)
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
    /// The column at the node `(u, weight)`, times the weight (0 at the ends: no column); by
    /// gift wrapping (the converged reference).
    pub(super) fn weighted(&self, (u, weight): (f64, f64), s: &mut ColumnScratch, out: &mut [f64]) {
        if weight == 0.0 {
            out.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        self.column(u, s, out);
        out.iter_mut().for_each(|v| *v *= weight);
    }

    /// The column at `θ = μθ + σθ u`: `out[z]` its share of zone `z` (summing to 1), its chain
    /// found by gift wrapping.
    pub(super) fn column(&self, u: f64, s: &mut ColumnScratch, out: &mut [f64]) {
        let at = self.at(u, &mut s.q);
        self.wrap(&at, &s.q, &mut s.chain);
        s.walks += 1;
        self.walk(&at, &s.q, &s.chain, out);
    }

    /// [`Columns::column`], replaying the last column's chain where it is still the hull's.
    pub(super) fn column_replayed(&self, u: f64, s: &mut ColumnScratch, out: &mut [f64]) {
        let at = self.at(u, &mut s.q);
        let found = if s.no_replay || s.chain.is_empty() {
            Replay::Wrap
        } else {
            let (found, restarted) = replay(&at, &s.q, &mut s.chain);
            s.restarts += usize::from(restarted);
            found
        };
        match found {
            Replay::Done => s.replays += 1,
            Replay::Extend => {
                self.extend(&at, &s.q, &mut s.chain);
                s.repairs += 1;
            }
            Replay::Wrap => {
                self.wrap(&at, &s.q, &mut s.chain);
                s.walks += 1;
            }
        }
        self.walk(&at, &s.q, &s.chain, out);
    }

    /// The column's projections `q` of the markers and its [`At`].
    fn at(&self, u: f64, q: &mut Vec<[f64; 2]>) -> At {
        let d = &self.d;
        let (st, ct) = {
            let (sx, cx) = sin_cos_near(d.sd_theta * u);
            let (sm, cm) = self.theta_sc;
            (sm * cx + cm * sx, cm * cx - sm * sx)
        };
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
                (mean - self.half * sd).sin_cos(),
                (mean + self.half * sd).sin_cos(),
            )
        };
        // The window's ends in f-space, and pseudo-angles counted from its start.
        let ((ss, cs), (se, ce)) = window;
        let mut at = At {
            k: (k1, k2),
            fs: [k1 * cs, k2 * ss],
            fe: [k1 * ce, k2 * se],
            p_end: 0.0,
            phi_start: mean - self.half * sd,
            mean,
            sd,
        };
        at.p_end = at.rel(at.fe);
        at
    }

    /// The chain by gift wrapping: the support of q at the window's start, then the next hull
    /// vertex counter-clockwise while their tie lies within the window.
    fn wrap(&self, at: &At, q: &[[f64; 2]], chain: &mut Vec<Link>) {
        let fs = at.fs;
        let mut i = 0;
        let mut best = f64::NEG_INFINITY;
        for (k, p) in q.iter().enumerate() {
            let c = fs[0] * p[0] + fs[1] * p[1];
            if c > best {
                best = c;
                i = k;
            }
        }
        chain.clear();
        chain.push(Link {
            marker: i,
            p: 0.0,
            f: fs,
        });
        self.extend(at, q, chain);
    }

    /// Gift wrapping on from the chain's last vertex: the next hull vertex counter-clockwise
    /// while their tie lies within the window.
    fn extend(&self, at: &At, q: &[[f64; 2]], chain: &mut Vec<Link>) {
        let Some(last) = chain.last() else {
            return;
        };
        let (mut i, mut p_at) = (last.marker, last.p);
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
            if j == usize::MAX {
                return;
            }
            // The tie with it: f along the outward normal (v_y, −v_x) of the edge; a tie
            // "before" the current position lies a turn later, beyond the window.
            let n = [c[1], -c[0]];
            let p = at.rel(n);
            if !(p >= p_at && p < at.p_end) {
                return;
            }
            chain.push(Link { marker: j, p, f: n });
            p_at = p;
            i = j;
        }
    }

    /// The masses of a column along its chain: each vertex's cut-off arc within its cone, and
    /// the CDF difference at every change of zone.
    fn walk(&self, at: &At, q: &[[f64; 2]], chain: &[Link], out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let zones = self.zones;
        let mut walk = Walk {
            zone: usize::MAX,
            cdf: 0.0,
            out,
            phi_start: at.phi_start,
            mean: at.mean,
            inv_sd: 1.0 / at.sd,
            k: (1.0 / at.k.0, 1.0 / at.k.1),
        };
        let c0 = zones.cutoff_cos;
        for (a, link) in chain.iter().enumerate() {
            let (i, p_at, f_at) = (link.marker, link.p, link.f);
            let p_to = chain.get(a + 1).map_or(at.p_end, |l| l.p);
            // Marker i's cut-off arc within [p_at, p_to].
            let qi = q[i];
            let zone = zones.marker_zone[i];
            if c0 > 0.0 {
                // Both ends of the cone inside the cut-off (f·q ≥ cos c |f|, squared): so is
                // all of it (the cone is under π and the cut-off's arc a connected one under π).
                let f_to = chain.get(a + 1).map_or(at.fe, |l| l.f);
                let inside = |f: [f64; 2]| {
                    let d = f[0] * qi[0] + f[1] * qi[1];
                    d > 0.0 && d * d >= c0 * c0 * (f[0] * f[0] + f[1] * f[1])
                };
                if inside(f_at) && inside(f_to) {
                    walk.cross(zone, f_at);
                    continue;
                }
            }
            let r = (qi[0] * qi[0] + qi[1] * qi[1]).sqrt();
            if c0 <= -r {
                walk.cross(zone, f_at);
            } else if c0 >= r {
                walk.cross(self.beyond, f_at);
            } else {
                let cb = c0 / r;
                let sb = (1.0 - cb * cb).max(0.0).sqrt();
                let (hx, hy) = (qi[0] / r, qi[1] / r);
                let enter = [hx * cb + hy * sb, -hx * sb + hy * cb];
                let leave = [hx * cb - hy * sb, hx * sb + hy * cb];
                let (pl, ph) = (at.rel(enter), at.rel(leave));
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
        }
        walk.out[walk.zone] += 1.0 - walk.cdf;
    }
}

/// What [`replay`] found of the last column's chain in this one.
enum Replay {
    /// The chain is this column's.
    Done,
    /// Its verified start is (the chain is cut after it): gift wrapping goes on from there.
    Extend,
    /// No chain to replay (a frame's first column, or replay off): gift wrapping.
    Wrap,
}

/// Re-derives the ties of `chain` from this column's `q` and verifies, link by link, that it is
/// still the hull's chain of the window (the module's doc). The links verified hold this
/// column's ties; the chain is cut after the last of them. Also returns whether the chain's
/// first vertex changed.
fn replay(at: &At, q: &[[f64; 2]], chain: &mut Vec<Link>) -> (Replay, bool) {
    let (fs, fe) = (at.fs, at.fe);
    let dot = |f: [f64; 2], p: [f64; 2]| f[0] * p[0] + f[1] * p[1];
    let s0 = dot(fs, q[chain[0].marker]);
    let (mut start, mut best) = (chain[0].marker, s0);
    for (k, &p) in q.iter().enumerate() {
        let c = dot(fs, p);
        if c > best {
            (start, best) = (k, c);
        }
    }
    let restarted = start != chain[0].marker;
    if restarted {
        // The window's start has passed a tie: its support is a vertex further on in the chain
        // (the links before it are dropped) or one before it (put in front); the links are
        // then verified as any others.
        match chain.iter().position(|l| l.marker == start) {
            Some(at) => {
                chain.drain(..at);
            }
            None => chain.insert(
                0,
                Link {
                    marker: start,
                    p: 0.0,
                    f: fs,
                },
            ),
        }
    }
    chain[0].p = 0.0;
    chain[0].f = fs;
    let mut p_at = 0.0;
    for a in 1..chain.len() {
        let qi = q[chain[a - 1].marker];
        let qj = q[chain[a].marker];
        let c = [qj[0] - qi[0], qj[1] - qi[1]];
        // Every marker on the inner (left) side of the edge i → j, to rounding.
        let tol = -1e-12 * (c[0].abs() + c[1].abs());
        let mut bad = false;
        for qk in q {
            let v = [qk[0] - qi[0], qk[1] - qi[1]];
            bad |= c[0] * v[1] - c[1] * v[0] < tol;
        }
        if bad {
            chain.truncate(a);
            return (Replay::Extend, restarted);
        }
        let n = [c[1], -c[0]];
        let p = at.rel(n);
        if !(p >= p_at && p < at.p_end) {
            // A hull edge whose tie is beyond the window: the chain ends before it.
            chain.truncate(a);
            return (Replay::Done, restarted);
        }
        chain[a].p = p;
        chain[a].f = n;
        p_at = p;
    }
    // The last vertex must own the window's end (else the chain goes on).
    let last = chain[chain.len() - 1].marker;
    let s1 = dot(fe, q[last]);
    let found = if q.iter().any(|&p| dot(fe, p) > s1) {
        Replay::Extend
    } else {
        Replay::Done
    };
    (found, restarted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_near_sin_cos_matches_std() {
        // On [−1, 1] within 1e-15 (Taylor remainders below 1e-17, rounding of the Horner sums),
        // and std's own beyond (seeded random points and the ends).
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        let mut points: Vec<f64> = (0..20_000).map(|_| rng.random_range(-1.0..1.0)).collect();
        points.extend([0.0, -0.0, 1.0, -1.0, 1e-300, 0.5, 1.0 + 1e-12, -3.0, 7.0]);
        for x in points {
            let (s, c) = sin_cos_near(x);
            let (rs, rc) = x.sin_cos();
            assert!(
                (s - rs).abs() <= 1e-15 && (c - rc).abs() <= 1e-15,
                "{x}: {s} {c}"
            );
            if x.abs() > 1.0 {
                assert_eq!((s, c), (rs, rc));
            }
        }
    }

    #[test]
    fn the_fast_atan2_matches_std_within_1e_9() {
        // Against std's atan2 (the platform's libm) on the axes, the diagonals and 200 000
        // random points of every scale and quadrant.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut points = vec![
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1e-300, 1.0),
            (1.0, -1e-300),
        ];
        for _ in 0..200_000 {
            let r = 10f64.powf(rng.random_range(-8.0..8.0));
            let a = rng.random_range(-PI..PI);
            points.push((r * a.sin(), r * a.cos()));
        }
        let mut worst = 0.0f64;
        for (y, x) in points {
            let e = (atan2_fast(y, x) - y.atan2(x)).abs();
            worst = worst.max(e);
            assert!(
                e < 1e-9,
                "atan2({y}, {x}): {} vs {}",
                atan2_fast(y, x),
                y.atan2(x)
            );
        }
        assert!(worst > 0.0);
        assert_eq!(atan2_fast(0.0, 0.0), 0.0);
    }
}
