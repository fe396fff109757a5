//! Bound-constrained minimization by projected L-BFGS, used to maximize log marginal
//! likelihoods in log-hyperparameter space.
//!
//! Why our own: `argmin`'s L-BFGS has no box constraints (bounds would have to be faked by a
//! transform or a penalty, which distorts the search near a bound where noise levels often sit),
//! and the `lbfgsb` crate wraps C code and its API returns `anyhow` errors. The problems here
//! have 2–10 variables and smooth objectives, for which a projected L-BFGS (the active set
//! fixed at bounds whose projected gradient points outwards, two-loop recursion on the free
//! variables, Armijo backtracking along the projected path) is the standard, well-understood
//! method (Bertsekas 1982; Kim, Sra & Dhillon 2010).

use crate::error::{GpError, Result};

/// Backtracking steps before a line search gives up (each shrinks the step 2–10×).
const MAX_BACKTRACKS: usize = 8;

/// Settings of the optimizer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimOptions {
    /// Maximum number of iterations.
    pub max_iter: usize,
    /// Number of stored correction pairs.
    pub memory: usize,
    /// Stop when the largest projected-gradient component is below `gtol·max(1, |f|)`.
    pub gtol: f64,
    /// Stop when the relative decrease of f in an iteration is below `ftol`.
    pub ftol: f64,
    /// Stop when the largest projected-gradient component has fallen below `gtol_rel` times
    /// its value at the start (a scale-free test that ends runs at the numerical noise floor).
    pub gtol_rel: f64,
}

impl Default for OptimOptions {
    fn default() -> Self {
        Self {
            max_iter: 200,
            memory: 10,
            gtol: 1e-8,
            ftol: 1e-10,
            gtol_rel: 1e-7,
        }
    }
}

/// Why the optimizer stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// Projected gradient below tolerance.
    Gradient,
    /// Relative decrease below tolerance.
    FunctionChange,
    /// The line search could not decrease f any more (at numerical precision).
    LineSearch,
    /// Iteration limit reached (not converged).
    MaxIterations,
}

/// Outcome of a minimization.
#[derive(Debug, Clone)]
pub(crate) struct OptimResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub reason: StopReason,
    /// The stored correction pairs (s, y) at the end, oldest first.
    pub history: Vec<(Vec<f64>, Vec<f64>)>,
}

fn project(x: &mut [f64], lo: &[f64], hi: &[f64]) {
    for ((v, l), h) in x.iter_mut().zip(lo).zip(hi) {
        *v = v.clamp(*l, *h);
    }
}

/// Projected gradient: components pushing against an active bound are zeroed.
fn projected_gradient(x: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(g)
        .zip(lo.iter().zip(hi))
        .map(|((&xi, &gi), (&l, &h))| {
            if (xi <= l && gi > 0.0) || (xi >= h && gi < 0.0) {
                0.0
            } else {
                gi
            }
        })
        .collect()
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimizes `f` over the box [lo, hi] from `x0`. `f` returns (value, gradient); an `Err` from
/// `f` at a trial point is treated as +∞ (the step is shortened), at the start it is returned.
/// `history` seeds the curvature pairs (s, y) (e.g. from a search on a related objective), so
/// that the first step is already a quasi-Newton step. `on_iter(iteration, f, pg_norm)` is
/// called after each accepted step.
#[cfg(test)]
pub(crate) fn minimize(
    f: impl FnMut(&[f64]) -> Result<(f64, Vec<f64>)>,
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    opts: &OptimOptions,
    history: &[(Vec<f64>, Vec<f64>)],
    on_iter: impl FnMut(usize, f64, f64),
) -> Result<OptimResult> {
    minimize_objective(
        &mut Joint { f, g: None },
        x0,
        lo,
        hi,
        opts,
        history,
        on_iter,
    )
}

/// An objective whose gradient can be asked for after its value: the Armijo line search needs
/// the gradient only at the point it accepts, so an objective whose gradient costs more than
/// its value (the exact GP's: an inverse after the Cholesky factor) skips it at rejected trials.
pub(crate) trait Objective {
    /// The value at `x` (it becomes the point [`Objective::gradient`] refers to).
    fn value(&mut self, x: &[f64]) -> Result<f64>;
    /// The gradient at the point of the last [`Objective::value`] call.
    fn gradient(&mut self) -> Result<Vec<f64>>;
}

/// A closure returning value and gradient together, as an [`Objective`].
#[cfg(test)]
struct Joint<F> {
    f: F,
    g: Option<Vec<f64>>,
}

#[cfg(test)]
impl<F: FnMut(&[f64]) -> Result<(f64, Vec<f64>)>> Objective for Joint<F> {
    fn value(&mut self, x: &[f64]) -> Result<f64> {
        let (v, g) = (self.f)(x)?;
        self.g = Some(g);
        Ok(v)
    }
    fn gradient(&mut self) -> Result<Vec<f64>> {
        Ok(self.g.take().expect("gradient asked for after a value"))
    }
}

/// [`minimize`] over an [`Objective`]: the gradient is computed at the start and at accepted
/// points only (a trial whose gradient fails or is not finite is shortened, as one whose value
/// is).
pub(crate) fn minimize_objective(
    f: &mut impl Objective,
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    opts: &OptimOptions,
    history: &[(Vec<f64>, Vec<f64>)],
    mut on_iter: impl FnMut(usize, f64, f64),
) -> Result<OptimResult> {
    let n = x0.len();
    let mut x = x0.to_vec();
    project(&mut x, lo, hi);
    let mut fx = f.value(&x)?;
    let mut g = f.gradient()?;
    let mut evaluations = 1;
    if !fx.is_finite() {
        return Err(GpError::NonFiniteObjective { theta: x });
    }
    let keep = history.len().saturating_sub(opts.memory);
    let mut s_hist: Vec<Vec<f64>> = history[keep..].iter().map(|h| h.0.clone()).collect();
    let mut y_hist: Vec<Vec<f64>> = history[keep..].iter().map(|h| h.1.clone()).collect();
    let mut reason = StopReason::MaxIterations;
    let mut iterations = 0;
    let mut pg = projected_gradient(&x, &g, lo, hi);
    let pg0 = inf_norm(&pg);
    while iterations < opts.max_iter {
        let pgn = inf_norm(&pg);
        if pgn <= opts.gtol * fx.abs().max(1.0) || pgn <= opts.gtol_rel * pg0 {
            reason = StopReason::Gradient;
            break;
        }
        let free: Vec<bool> = pg.iter().map(|v| *v != 0.0).collect();
        // Two-loop recursion on the free variables.
        let mut d: Vec<f64> = pg.iter().map(|v| -v).collect();
        let m = s_hist.len();
        let mut alphas = vec![0.0; m];
        let masked = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .zip(&free)
                .map(|(a, &fr)| if fr { *a } else { 0.0 })
                .collect()
        };
        let sm: Vec<Vec<f64>> = s_hist.iter().map(|s| masked(s)).collect();
        let ym: Vec<Vec<f64>> = y_hist.iter().map(|y| masked(y)).collect();
        let mut usable = vec![false; m];
        for i in (0..m).rev() {
            let sy = dot(&sm[i], &ym[i]);
            if sy > 1e-12 * (dot(&sm[i], &sm[i]) * dot(&ym[i], &ym[i])).sqrt() && sy > 0.0 {
                usable[i] = true;
                alphas[i] = dot(&sm[i], &d) / sy;
                for (dk, yk) in d.iter_mut().zip(&ym[i]) {
                    *dk -= alphas[i] * yk;
                }
            }
        }
        if let Some(last) = (0..m).rev().find(|&i| usable[i]) {
            let gamma = dot(&sm[last], &ym[last]) / dot(&ym[last], &ym[last]);
            for dk in d.iter_mut() {
                *dk *= gamma;
            }
        } else {
            // First step: scale to a unit step in the largest component.
            let gn = inf_norm(&d);
            if gn > 1.0 {
                for dk in d.iter_mut() {
                    *dk /= gn;
                }
            }
        }
        for i in 0..m {
            if usable[i] {
                let sy = dot(&sm[i], &ym[i]);
                let b = dot(&ym[i], &d) / sy;
                for (dk, sk) in d.iter_mut().zip(&sm[i]) {
                    *dk += (alphas[i] - b) * sk;
                }
            }
        }
        for (dk, &fr) in d.iter_mut().zip(&free) {
            if !fr {
                *dk = 0.0;
            }
        }
        if dot(&d, &pg) >= 0.0 {
            s_hist.clear();
            y_hist.clear();
            d = pg.iter().map(|v| -v).collect();
            let gn = inf_norm(&d);
            if gn > 1.0 {
                for dk in d.iter_mut() {
                    *dk /= gn;
                }
            }
        }
        // Converged when even the full step predicts an improvement below the tolerance
        // (searching further only probes the objective's round-off).
        let predicted: f64 = -dot(&g, &d);
        if iterations > 0 && predicted <= opts.ftol * fx.abs().max(1.0) {
            reason = StopReason::FunctionChange;
            break;
        }
        // Armijo backtracking along the projected path.
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..MAX_BACKTRACKS {
            let mut xt: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + t * b).collect();
            project(&mut xt, lo, hi);
            let step: Vec<f64> = xt.iter().zip(&x).map(|(a, b)| a - b).collect();
            let decrease = dot(&g, &step);
            if inf_norm(&step) == 0.0 {
                break;
            }
            evaluations += 1;
            match f.value(&xt) {
                Ok(ft) if ft.is_finite() => {
                    if ft <= fx + 1e-4 * decrease {
                        match f.gradient() {
                            Ok(gt) if gt.iter().all(|v| v.is_finite()) => {
                                accepted = Some((xt, ft, gt, step));
                                break;
                            }
                            _ => {
                                t *= 0.1;
                                continue;
                            }
                        }
                    }
                    // Minimizer of the quadratic through f(0), f'(0) and f(t), kept in
                    // [0.1t, 0.5t] (safeguarded backtracking, Nocedal & Wright §3.5).
                    let curv = ft - fx - decrease;
                    let tau = if curv > 0.0 {
                        -decrease / (2.0 * curv)
                    } else {
                        0.5
                    };
                    t *= tau.clamp(0.1, 0.5);
                }
                _ => t *= 0.1,
            }
        }
        let Some((xn, fnew, gnew, step)) = accepted else {
            reason = StopReason::LineSearch;
            break;
        };
        iterations += 1;
        let yk: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        s_hist.push(step);
        y_hist.push(yk);
        if s_hist.len() > opts.memory {
            s_hist.remove(0);
            y_hist.remove(0);
        }
        let rel = (fx - fnew) / fx.abs().max(fnew.abs()).max(1.0);
        x = xn;
        fx = fnew;
        g = gnew;
        pg = projected_gradient(&x, &g, lo, hi);
        on_iter(iterations, fx, inf_norm(&pg));
        if rel <= opts.ftol {
            reason = StopReason::FunctionChange;
            break;
        }
    }
    debug_assert_eq!(x.len(), n);
    Ok(OptimResult {
        x,
        f: fx,
        iterations,
        evaluations,
        reason,
        history: s_hist.into_iter().zip(y_hist).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock with and without an active bound.
    #[test]
    fn minimizes_rosenbrock_with_bounds() {
        let rosen = |x: &[f64]| -> Result<(f64, Vec<f64>)> {
            let (a, b) = (x[0], x[1]);
            let f = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
            let g = vec![
                -2.0 * (1.0 - a) - 400.0 * a * (b - a * a),
                200.0 * (b - a * a),
            ];
            Ok((f, g))
        };
        let opts = OptimOptions::default();
        let r = minimize(
            rosen,
            &[-1.2, 1.0],
            &[-5.0, -5.0],
            &[5.0, 5.0],
            &opts,
            &[],
            |_, _, _| {},
        )
        .unwrap();
        assert!(
            (r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 1.0).abs() < 1e-5,
            "{:?}",
            r
        );
        // With x₀ ≤ 0.5 the constrained optimum lies on the bound x₀ = 0.5, x₁ = 0.25.
        let r = minimize(
            rosen,
            &[-1.2, 1.0],
            &[-5.0, -5.0],
            &[0.5, 5.0],
            &opts,
            &[],
            |_, _, _| {},
        )
        .unwrap();
        assert!(
            (r.x[0] - 0.5).abs() < 1e-9 && (r.x[1] - 0.25).abs() < 1e-5,
            "{:?}",
            r
        );
    }
}
