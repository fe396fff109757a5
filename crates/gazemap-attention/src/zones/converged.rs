//! The converged reference of the column masses ([`ZoneSet::masses_converged_of`]): adaptive
//! Simpson over the Gaussian's mass coordinate t on dyadic nodes, run to a tolerance of 1e-9,
//! which the tests and the benchmark compare the fast pieces of `columns.rs` with.
//!
//! [`ZoneSet::masses_converged_of`]: super::ZoneSet::masses_converged_of

use std::sync::OnceLock;

use super::column::{ColumnScratch, Columns};
use super::columns::normal_cdf;

/// Levels of the dyadic nodes in t (`k / 2^LEVELS`).
pub(super) const LEVELS: u32 = 12;
/// Base intervals of t (a power of two).
const BASE: usize = 8;

/// Tolerance of the converged reference ([`ZoneSet::masses_converged_of`]).
pub(super) const CONVERGED: f64 = 1e-9;
/// A zone's weighted share of a column above which it counts as present in the column.
const ONSET: f64 = 1e-6;

/// The dyadic nodes `t = k / 2^LEVELS` of the θ quadrature: `u = 2 Φ⁻¹(t)` and the weight
/// `dp/dt = 2 e^{−3u²/8}` of the Gaussian's mass `p = Φ(u)` (0 at the ends).
pub(super) fn nodes() -> &'static [(f64, f64)] {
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

/// Adaptive Simpson over all of t from [`BASE`] intervals at tolerance `tol` (the converged
/// reference); adds the masses to `out`.
pub(super) fn simpson_all(
    c: &Columns<'_>,
    tol: f64,
    k: usize,
    (arena, q): (&mut Vec<f64>, &mut ColumnScratch),
    out: &mut [f64],
) {
    let u = nodes();
    let n = 1usize << LEVELS;
    let step = n / (2 * BASE);
    // Columns at the base intervals' ends and midpoints, then each interval's Simpson sum.
    arena.clear();
    arena.resize((2 * BASE + 1 + BASE) * k, 0.0);
    let (cols, wholes) = arena.split_at_mut((2 * BASE + 1) * k);
    for (i, g) in cols.chunks_exact_mut(k).enumerate() {
        c.weighted(u[i * step], q, g);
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
        simpson(c, tol, arena, q, k, (ks, offsets, whole), out);
    }
}

/// One interval of [`simpson`]: its dyadic nodes (start, middle, end), the offsets of their
/// columns in the arena, and the offset of its Simpson estimate.
type Interval = ((usize, usize, usize), (usize, usize, usize), usize);

/// Adaptive Simpson over t on an interval (its columns and Simpson estimate in `arena`, k
/// values each); adds the interval's masses to `out`.
#[allow(clippy::too_many_arguments)]
fn simpson(
    c: &Columns<'_>,
    tol: f64,
    arena: &mut Vec<f64>,
    q: &mut ColumnScratch,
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
    let tol = if onset { 0.1 * tol } else { tol };
    if err <= 15.0 * tol * 2.0 * half || kl - ks.0 < 2 {
        for (z, o) in out.iter_mut().enumerate() {
            let two = arena[sl + z] + arena[sr + z];
            *o += two + (two - arena[whole + z]) / 15.0;
        }
    } else {
        simpson(
            c,
            tol,
            arena,
            q,
            k,
            ((ks.0, kl, ks.1), (offsets.0, ol, offsets.1), sl),
            out,
        );
        simpson(
            c,
            tol,
            arena,
            q,
            k,
            ((ks.1, kr, ks.2), (offsets.1, or, offsets.2), sr),
            out,
        );
    }
    arena.truncate(m);
}
