//! The hyperparameter search every method shares: default initialization and bounds from the
//! data, maximization of the (approximate) log marginal likelihood over log-hyperparameters —
//! with σf² profiled out in closed form when possible — with seeded restarts, the warm start
//! from a subset, and the final evaluation with the factors a model predicts from. A method
//! supplies a [`Likelihood`] (exact or sparse); [`fit_likelihood`] is the one driver.
//!
//! **Profiling σf².** Every likelihood here has the form L(s) = −q/(2s) − (m/2) ln s − c(θ)
//! in s = σf² once the noise is parametrized by the ratio λ = σn²/σf² (see [`crate::exact`]),
//! so s* = q/m exactly and the search runs over (ℓ, λ) only. This is exact for the
//! unconstrained optimum in s; when s* or σn = √(λs*) ends outside its bounds, a short
//! unprofiled search (σf, ℓ, σn) continues from the clamped point so that the bounds hold.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::TrainingData;
use crate::error::{GpError, Result};
use crate::exact::CoreEval;
use crate::kernel::{AnyKernel, Kernel};
use crate::model::FitReport;
use crate::noise::{NoiseBasis, NoiseFunction};
use crate::observer::{FitEvent, FitObserver};
use crate::optim::{self, OptimOptions, StopReason};
use crate::params::{Bounds, GpParams, Hyperparameters, WarmStart};

/// A likelihood engine on one data set: what the search evaluates (exact or sparse).
pub(crate) trait Likelihood {
    /// What a fitted model predicts from (the factors of the final evaluation).
    type Factors;
    /// Number of training points (the warm start's curvature scale).
    fn points(&self) -> usize;
    /// The likelihood pieces at (kernel, λ, v) — v the noise-function weights, empty when
    /// homoscedastic: with `grad` the gradient contractions, with `factors` the predictor's
    /// factors.
    fn evaluate(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
        grad: bool,
        factors: bool,
    ) -> Result<(CoreEval, Option<Self::Factors>)>;
    /// The value stage of a search evaluation: the likelihood pieces and what
    /// [`Likelihood::complete_gradient`] needs to add the gradient (the search asks for it only
    /// at the points its line search accepts). The default evaluates value and gradient at once
    /// and keeps no factors.
    fn evaluate_value(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
    ) -> Result<(CoreEval, Option<Self::Factors>)> {
        self.evaluate(kernel, lambda, v, true, false)
    }
    /// Adds the gradient contractions to `core`, an evaluation by
    /// [`Likelihood::evaluate_value`] at the same (kernel, λ) with its `factors` (default:
    /// nothing to add). When `evaluate_value` returns factors, they are the predictor's factors
    /// at that point, so the search's best evaluation also serves as the final one.
    fn complete_gradient(
        &self,
        _kernel: &AnyKernel,
        _lambda: f64,
        _v: &[f64],
        _core: &mut CoreEval,
        _factors: Option<&Self::Factors>,
    ) -> Result<()> {
        Ok(())
    }
    /// Takes back factors the search no longer needs (a rejected or superseded evaluation's),
    /// so that the next evaluation can reuse their storage (default: dropped).
    fn recycle(&self, factors: Self::Factors) {
        drop(factors);
    }
}

/// The result of [`fit_likelihood`]: hyperparameters, their kernel, the finished report and
/// the final evaluation with its factors.
pub(crate) struct Fitted<F> {
    pub hyper: Hyperparameters,
    pub kernel: AnyKernel,
    pub report: FitReport,
    /// The final evaluation (β̂, jitter; no gradient unless the hyperparameters were fixed).
    pub core: CoreEval,
    pub factors: F,
}

/// The one fitting driver: chooses the hyperparameters of `problem` (fixed, or searched; with
/// `subset`, the same likelihood on a subset of the rows, the search starts from a looser
/// search there), then evaluates the factors at them and finishes the report.
pub(crate) fn fit_likelihood<P: Likelihood>(
    params: &GpParams,
    data: &TrainingData,
    problem: &P,
    subset: Option<&P>,
    observer: &mut dyn FitObserver,
) -> Result<Fitted<P::Factors>> {
    let Chosen {
        hyper,
        mut report,
        bounds,
        core: searched,
        factors: searched_factors,
    } = choose_hyperparameters(params, data, problem, subset, observer)?;
    let kernel = make_kernel(params, &hyper, data.dim())?;
    let (core, factors) = match (searched, searched_factors) {
        // The search's best evaluation kept its factors (exact and sparse likelihoods): they are
        // the final ones, at the optimum's (ℓ, λ) as the search held them.
        (Some(core), Some(factors)) => {
            observer.on_event(&FitEvent::Stage(FACTORS_FROM_SEARCH));
            finish_report(&mut report, &core, &hyper, bounds.as_ref());
            (core, factors)
        }
        (searched, _) => {
            observer.on_event(&FitEvent::Stage("final factorization"));
            let s = hyper.sigma_f * hyper.sigma_f;
            let lambda = hyper.sigma_n * hyper.sigma_n / s;
            // The gradient at the optimum is known from the search; only the factors are new.
            let (core, factors) = problem.evaluate(
                &kernel,
                lambda,
                hyper.noise_weights(),
                searched.is_none(),
                true,
            )?;
            finish_report(
                &mut report,
                searched.as_ref().unwrap_or(&core),
                &hyper,
                bounds.as_ref(),
            );
            (core, factors.expect("factors were requested"))
        }
    };
    report.jitter = core.jitter;
    Ok(Fitted {
        hyper,
        kernel,
        report,
        core,
        factors,
    })
}

/// The stage reported when the search's best evaluation supplies the final factors (exact and
/// sparse likelihoods), instead of "final factorization".
pub(crate) const FACTORS_FROM_SEARCH: &str = "final factors from the search";

/// Noise-to-signal ratio below which duplicate training points are an error for fixed
/// hyperparameters (the covariance is singular up to jitter).
const DUPLICATE_NOISE_RATIO: f64 = 1e-6;

/// Warm start ([`WarmStart::Auto`]) of exact fits: a subset of this many points, used when the
/// data have at least `WARM_EXACT_MIN_RATIO` times as many (an exact evaluation costs O(n³), so
/// the subset's search costs 1/27 or less of the full one).
const WARM_EXACT_POINTS: usize = 500;
const WARM_EXACT_MIN_RATIO: usize = 3;
/// Warm start of sparse fits: max(10·m, n/10) points, used when n is at least 4 times that.
const WARM_SPARSE_PER_INDUCING: usize = 10;
const WARM_SPARSE_FRACTION: usize = 10;
const WARM_SPARSE_MIN_RATIO: usize = 4;
/// The warm start's search stops earlier than the final one (it only has to land near the
/// optimum).
const WARM_FTOL: f64 = 1e-6;
const WARM_GTOL_REL: f64 = 1e-4;
/// Makes the warm-start subset independent of the subset-of-data and k-means draws.
const WARM_SEED_SALT: u64 = 0x5741_524d;

/// MATLAB `fitrgp`-like defaults: ℓ₀ = mean of the column standard deviations of X (per
/// column for ARD; a constant column gets 1), σf₀ = σn₀ = std(y)/√2.
pub fn default_initial(data: &TrainingData, params: &GpParams) -> Result<Hyperparameters> {
    let sy = data.y_std();
    if sy == 0.0 {
        return Err(GpError::ConstantTarget { value: data.y()[0] });
    }
    let stds = data.column_std();
    let mean_std = stds.iter().sum::<f64>() / stds.len() as f64;
    let l0 = if mean_std > 0.0 { mean_std } else { 1.0 };
    let length_scale = match params.kernel.n_length_scales(data.dim()) {
        1 => vec![l0],
        _ => stds.iter().map(|&s| if s > 0.0 { s } else { l0 }).collect(),
    };
    Ok(Hyperparameters {
        sigma_f: sy / 2f64.sqrt(),
        length_scale,
        sigma_n: sy / 2f64.sqrt(),
        noise: None,
    })
}

/// Absolute log-space bounds.
#[derive(Debug, Clone)]
struct LogBounds {
    pub log_sf: (f64, f64),
    pub log_l: Vec<(f64, f64)>,
    pub log_sn: (f64, f64),
    /// Bounds of the noise-function weights (one per weight).
    pub noise: Vec<(f64, f64)>,
}

impl LogBounds {
    fn new(b: &Bounds, l0: &[f64], sy: f64, noise_weights: usize) -> Self {
        let lnb = |(lo, hi): (f64, f64), base: f64| (base.ln() + lo.ln(), base.ln() + hi.ln());
        Self {
            log_sf: lnb(b.sigma_f, sy),
            log_l: l0.iter().map(|&l| lnb(b.length_scale, l)).collect(),
            log_sn: lnb(b.sigma_n, sy),
            noise: vec![(-b.noise_weight, b.noise_weight); noise_weights],
        }
    }
}

/// The noise function a fit of `data` starts from: the fixed or initial hyperparameters' one,
/// else, for a non-constant basis, zero weights on the standardization of `data`.
pub(crate) fn noise_template(params: &GpParams, data: &TrainingData) -> Option<NoiseFunction> {
    let given = params
        .fixed
        .as_ref()
        .or(params.initial.as_ref())
        .and_then(|h| h.noise.clone());
    given.or_else(|| {
        (params.noise != NoiseBasis::Constant)
            .then(|| NoiseFunction::standardized(params.noise, data.x_rows(), data.dim()))
    })
}

/// The noise features ψ(xᵢ) of `data` under `noise` (n×K column-major; empty without).
pub(crate) fn noise_features(noise: Option<&NoiseFunction>, data: &TrainingData) -> Vec<f64> {
    noise.map_or_else(Vec::new, |f| f.feature_matrix(data.rows()))
}

/// Full (σf, ℓ, σn) value and gradient of L from the pieces at s = σf².
/// The layout is (ln σf, η…, ln σn, v…), v the noise-function weights.
pub(crate) fn full_value_grad(core: &CoreEval, s: f64) -> (f64, Vec<f64>) {
    let gc = core.grad_c_at(s);
    let k = gc.len() - 1 - core.noise_params;
    let gs = core.grad_log_s(s);
    let mut g = Vec::with_capacity(gc.len() + 1);
    g.push(2.0 * gs - 2.0 * gc[k]);
    g.extend_from_slice(&gc[..k]);
    g.push(2.0 * gc[k]);
    g.extend_from_slice(&gc[k + 1..]);
    (core.lml_at(s), g)
}

/// The result of a search: the hyperparameters, the report (without final LML / jitter, filled
/// in by the caller) and the evaluation at the optimum (with its gradient, and the factors the
/// likelihood kept), so that the caller does not evaluate the optimum again.
struct Optimum<F> {
    pub hyper: Hyperparameters,
    pub report: FitReport,
    pub core: Option<CoreEval>,
    pub factors: Option<F>,
    /// The best run's final L-BFGS correction pairs (s, y) in its search variables.
    pub history: Vec<(Vec<f64>, Vec<f64>)>,
}

/// The best evaluation seen so far by one search (with its gradient), keyed by its search
/// vector.
struct Best<F> {
    u: Vec<f64>,
    f: f64,
    core: CoreEval,
    factors: Option<F>,
}

/// A value-stage evaluation waiting for its gradient.
struct Pending<F> {
    u: Vec<f64>,
    kernel: AnyKernel,
    lambda: f64,
    v: Vec<f64>,
    /// σf² of the unprofiled layout (the profiled one uses s*).
    s: Option<f64>,
    f: f64,
    core: CoreEval,
    factors: Option<F>,
}

/// The search's objective −L over the search vector u, as an [`optim::Objective`]: the value
/// stage evaluates the likelihood, the gradient stage completes it and remembers the best
/// completed evaluation.
struct SearchObjective<'a, P: Likelihood> {
    problem: &'a P,
    kernel0: &'a AnyKernel,
    profiled: bool,
    pending: Option<Pending<P::Factors>>,
    best: Option<Best<P::Factors>>,
}

impl<P: Likelihood> optim::Objective for SearchObjective<'_, P> {
    fn value(&mut self, u: &[f64]) -> Result<f64> {
        self.discard_pending();
        let k = self.kernel0.n_params();
        let mut kernel = self.kernel0.clone();
        // profiled u = [η, ln λ, v], full u = [ln σf, η, ln σn, v]
        let (lambda, s, v) = if self.profiled {
            kernel.set_log_params(&u[..k]);
            (u[k].exp(), None, u[k + 1..].to_vec())
        } else {
            kernel.set_log_params(&u[1..=k]);
            (
                (2.0 * (u[k + 1] - u[0])).exp(),
                Some((2.0 * u[0]).exp()),
                u[k + 2..].to_vec(),
            )
        };
        let (core, factors) = self.problem.evaluate_value(&kernel, lambda, &v)?;
        let f = -core.lml_at(s.unwrap_or_else(|| core.s_opt()));
        self.pending = Some(Pending {
            u: u.to_vec(),
            kernel,
            lambda,
            v,
            s,
            f,
            core,
            factors,
        });
        Ok(f)
    }

    fn gradient(&mut self) -> Result<Vec<f64>> {
        let Pending {
            u,
            kernel,
            lambda,
            v,
            s,
            f,
            mut core,
            factors,
        } = self
            .pending
            .take()
            .expect("the gradient is asked for after a value");
        self.problem
            .complete_gradient(&kernel, lambda, &v, &mut core, factors.as_ref())?;
        let g: Vec<f64> = match s {
            None => core.grad_c_at(core.s_opt()),
            Some(s) => full_value_grad(&core, s).1,
        };
        if self.best.as_ref().is_none_or(|b| f < b.f) {
            let old = self.best.replace(Best {
                u,
                f,
                core,
                factors,
            });
            if let Some(f) = old.and_then(|b| b.factors) {
                self.problem.recycle(f);
            }
        } else if let Some(f) = factors {
            self.problem.recycle(f);
        }
        Ok(g.iter().map(|v| -v).collect())
    }
}

impl<P: Likelihood> SearchObjective<'_, P> {
    /// Drops the pending evaluation (its gradient was not asked for), recycling its factors.
    fn discard_pending(&mut self) {
        if let Some(f) = self.pending.take().and_then(|p| p.factors) {
            self.problem.recycle(f);
        }
    }
}

/// Maximizes the likelihood of `problem`. `history` seeds the first run's curvature pairs
/// (ignored when its vectors do not have the length of the search variables).
fn optimize<P: Likelihood>(
    problem: &P,
    kernel0: &AnyKernel,
    init: &Hyperparameters,
    bounds: &LogBounds,
    params: &GpParams,
    history: &[(Vec<f64>, Vec<f64>)],
    observer: &mut dyn FitObserver,
) -> Result<Optimum<P::Factors>> {
    let k = kernel0.n_params();
    let profiled = params.profile_sigma_f;
    let opts: OptimOptions = params.optim;
    // Variable layouts: profiled u = [η, ln λ]; full u = [ln σf, η, ln σn].
    let (lo, hi): (Vec<f64>, Vec<f64>) = if profiled {
        let mut lo: Vec<f64> = bounds.log_l.iter().map(|b| b.0).collect();
        let mut hi: Vec<f64> = bounds.log_l.iter().map(|b| b.1).collect();
        lo.push(2.0 * (bounds.log_sn.0 - bounds.log_sf.1));
        hi.push(2.0 * (bounds.log_sn.1 - bounds.log_sf.0));
        lo.extend(bounds.noise.iter().map(|b| b.0));
        hi.extend(bounds.noise.iter().map(|b| b.1));
        (lo, hi)
    } else {
        full_bounds(bounds)
    };
    let to_u = |h: &Hyperparameters| -> Vec<f64> {
        let eta: Vec<f64> = h.length_scale.iter().map(|l| l.ln()).collect();
        if profiled {
            let mut u = eta;
            u.push(2.0 * (h.sigma_n.ln() - h.sigma_f.ln()));
            u.extend_from_slice(h.noise_weights());
            u
        } else {
            full_u(h)
        }
    };
    let mut objective = SearchObjective {
        problem,
        kernel0,
        profiled,
        pending: None,
        best: None,
    };
    let runs = 1 + params.restarts;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<optim::OptimResult> = None;
    let mut evaluations = 0;
    let mut first_err = None;
    for run in 0..runs {
        observer.on_event(&FitEvent::RunStarted { run, runs });
        let u0 = if run == 0 {
            to_u(init)
        } else {
            lo.iter()
                .zip(&hi)
                .map(|(&a, &b)| rng.random_range(a..=b))
                .collect()
        };
        let seed_history = if run == 0 && history.iter().all(|h| h.0.len() == lo.len()) {
            history
        } else {
            &[]
        };
        let res = optim::minimize_objective(
            &mut objective,
            &u0,
            &lo,
            &hi,
            &opts,
            seed_history,
            |it, f, g| {
                observer.on_event(&FitEvent::Iteration {
                    run,
                    iteration: it,
                    max_iterations: opts.max_iter,
                    log_marginal_likelihood: -f,
                    gradient_norm: g,
                })
            },
        );
        match res {
            Ok(r) => {
                evaluations += r.evaluations;
                if best.as_ref().is_none_or(|b| r.f < b.f) {
                    best = Some(r);
                }
            }
            // A random restart may start where the matrix is singular; the first run may not.
            Err(e) => {
                if first_err.is_none() {
                    first_err = Some(e);
                }
            }
        }
    }
    let Some(mut best) = best else {
        return Err(first_err.expect("no run succeeded, so one failed"));
    };
    // The optimizer's best point was evaluated during the search: reuse that evaluation.
    objective.discard_pending();
    let (mut best_core, mut best_factors) = match objective.best.take() {
        Some(b) if b.u == best.x => (Some(b.core), b.factors),
        Some(b) => {
            if let Some(f) = b.factors {
                problem.recycle(f);
            }
            (None, None)
        }
        None => (None, None),
    };
    let mut hyper = if profiled {
        let lambda = best.x[k].exp();
        let s = match &best_core {
            Some(core) => core.s_opt(),
            None => {
                let mut kern = kernel0.clone();
                kern.set_log_params(&best.x[..k]);
                // with the gradient: sparse methods then use the same (stationary) q as the
                // search did
                problem
                    .evaluate(&kern, lambda, &best.x[k + 1..], true, false)?
                    .0
                    .s_opt()
            }
        };
        Hyperparameters {
            sigma_f: s.sqrt(),
            length_scale: best.x[..k].iter().map(|e| e.exp()).collect(),
            sigma_n: (lambda * s).sqrt(),
            noise: with_weights(init.noise.as_ref(), &best.x[k + 1..]),
        }
    } else {
        from_full_u(&best.x, k, init.noise.as_ref())
    };
    if profiled {
        // Enforce the σf / σn bounds by a short unprofiled continuation if violated.
        let (flo, fhi) = full_bounds(bounds);
        let u = full_u(&hyper);
        let violated = u
            .iter()
            .zip(flo.iter().zip(&fhi))
            .any(|(v, (a, b))| v < a || v > b);
        if violated {
            let mut p2 = params.clone();
            p2.profile_sigma_f = false;
            p2.restarts = 0;
            let clamped: Vec<f64> = u
                .iter()
                .zip(flo.iter().zip(&fhi))
                .map(|(v, (a, b))| v.clamp(*a, *b))
                .collect();
            let cont = optimize(
                problem,
                kernel0,
                &from_full_u(&clamped, k, init.noise.as_ref()),
                bounds,
                &p2,
                &[],
                observer,
            )?;
            hyper = cont.hyper;
            best_core = cont.core;
            if let Some(f) = std::mem::replace(&mut best_factors, cont.factors) {
                problem.recycle(f);
            }
            best.iterations += cont.report.iterations;
            evaluations += cont.report.evaluations;
            best.reason = cont.report.stop_reason.unwrap_or(StopReason::MaxIterations);
        }
    }
    let report = FitReport {
        optimized: true,
        converged: best.reason != StopReason::MaxIterations,
        stop_reason: Some(best.reason),
        iterations: best.iterations,
        evaluations: evaluations.max(best.evaluations),
        runs,
        log_marginal_likelihood: -best.f,
        gradient_norm: f64::NAN,
        jitter: 0.0,
        profiled,
        warm_start_points: 0,
        warm_start_evaluations: 0,
    };
    Ok(Optimum {
        hyper,
        report,
        core: best_core,
        factors: best_factors,
        history: std::mem::take(&mut best.history),
    })
}

fn full_bounds(b: &LogBounds) -> (Vec<f64>, Vec<f64>) {
    let mut lo = vec![b.log_sf.0];
    let mut hi = vec![b.log_sf.1];
    lo.extend(b.log_l.iter().map(|x| x.0));
    hi.extend(b.log_l.iter().map(|x| x.1));
    lo.push(b.log_sn.0);
    hi.push(b.log_sn.1);
    lo.extend(b.noise.iter().map(|x| x.0));
    hi.extend(b.noise.iter().map(|x| x.1));
    (lo, hi)
}

fn full_u(h: &Hyperparameters) -> Vec<f64> {
    let mut u = vec![h.sigma_f.ln()];
    u.extend(h.length_scale.iter().map(|l| l.ln()));
    u.push(h.sigma_n.ln());
    u.extend_from_slice(h.noise_weights());
    u
}

/// The noise function `template` with the weights `w` (`None` without a template).
fn with_weights(template: Option<&NoiseFunction>, w: &[f64]) -> Option<NoiseFunction> {
    template.map(|t| NoiseFunction {
        weights: w.to_vec(),
        ..t.clone()
    })
}

fn from_full_u(u: &[f64], k: usize, noise: Option<&NoiseFunction>) -> Hyperparameters {
    Hyperparameters {
        sigma_f: u[0].exp(),
        length_scale: u[1..=k].iter().map(|e| e.exp()).collect(),
        sigma_n: u[k + 1].exp(),
        noise: with_weights(noise, &u[k + 2..]),
    }
}

/// Final evaluation at the chosen hyperparameters: LML, gradient norm (projected at active
/// bounds when optimized) and jitter into the report.
fn finish_report(
    report: &mut FitReport,
    core: &CoreEval,
    hyper: &Hyperparameters,
    bounds: Option<&LogBounds>,
) {
    let s = hyper.sigma_f * hyper.sigma_f;
    let (v, g) = full_value_grad(core, s);
    let g = match bounds {
        Some(b) => {
            let (lo, hi) = full_bounds(b);
            let u = full_u(hyper);
            g.iter()
                .enumerate()
                .map(|(i, &gi)| {
                    // ascent direction for L: blocked if it points out of the box
                    let at_lo = u[i] <= lo[i] + 1e-12 && gi < 0.0;
                    let at_hi = u[i] >= hi[i] - 1e-12 && gi > 0.0;
                    if at_lo || at_hi { 0.0 } else { gi }
                })
                .collect()
        }
        None => g,
    };
    report.log_marginal_likelihood = v;
    report.gradient_norm = g.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
    report.jitter = core.jitter;
}

/// Kernel from hyperparameters with a dimension check.
pub(crate) fn make_kernel(params: &GpParams, h: &Hyperparameters, dim: usize) -> Result<AnyKernel> {
    let need = params.kernel.n_length_scales(dim);
    if h.length_scale.len() != need {
        return Err(GpError::DimensionMismatch {
            what: "number of length scales for this kernel and input dimension",
            expected: need,
            actual: h.length_scale.len(),
        });
    }
    if let Some(f) = &h.noise {
        f.check(dim)?;
    }
    AnyKernel::new(params.kernel, &h.length_scale)
}

/// What [`choose_hyperparameters`] decided.
struct Chosen<F> {
    pub hyper: Hyperparameters,
    pub report: FitReport,
    pub bounds: Option<LogBounds>,
    /// The evaluation at `hyper` made during the search (gradient included).
    pub core: Option<CoreEval>,
    /// Its factors, when the likelihood keeps them in the search (exact).
    pub factors: Option<F>,
}

/// A seeded random subset of the training data for the warm start, or `None` when `params`
/// asks for none (see [`WarmStart`]). `m` is the number of inducing points of a sparse method.
pub(crate) fn warm_start_subset(
    params: &GpParams,
    data: &TrainingData,
    m: Option<usize>,
) -> Option<TrainingData> {
    if params.fixed.is_some() || params.initial.is_some() {
        return None;
    }
    let n = data.n();
    let size = match (params.warm_start, m) {
        (WarmStart::Off, _) => return None,
        (WarmStart::Subset(k), _) => k,
        (WarmStart::Auto, None) => WARM_EXACT_POINTS,
        (WarmStart::Auto, Some(m)) => (WARM_SPARSE_PER_INDUCING * m).max(n / WARM_SPARSE_FRACTION),
    };
    let worth_it = match (params.warm_start, m) {
        (WarmStart::Auto, None) => n >= WARM_EXACT_MIN_RATIO * size,
        (WarmStart::Auto, Some(_)) => n >= WARM_SPARSE_MIN_RATIO * size,
        _ => size < n,
    };
    (worth_it && size >= 2)
        .then(|| data.subset(&random_subset(n, size, params.seed ^ WARM_SEED_SALT)))
}

/// Hyperparameters and report, fitted or fixed, for `problem` on `data`. With `warm` (the
/// same likelihood on a subset of the data, see [`warm_start_subset`]), the search on all data
/// starts from the optimum of a looser search on the subset.
fn choose_hyperparameters<P: Likelihood>(
    params: &GpParams,
    data: &TrainingData,
    problem: &P,
    warm: Option<&P>,
    observer: &mut dyn FitObserver,
) -> Result<Chosen<P::Factors>> {
    let template = noise_template(params, data);
    let mut defaults = default_initial(data, params)?;
    defaults.noise = template.clone();
    if let Some(h) = &params.fixed {
        let mut h = h.clone();
        h.noise = template;
        let h = &h;
        make_kernel(params, h, data.dim())?;
        if h.sigma_n / h.sigma_f < DUPLICATE_NOISE_RATIO
            && let Some((first, second)) = data.first_duplicate()
        {
            return Err(GpError::DuplicatePoints {
                first,
                second,
                noise_ratio: h.sigma_n / h.sigma_f,
            });
        }
        let report = FitReport {
            optimized: false,
            converged: false,
            stop_reason: None,
            iterations: 0,
            evaluations: 1,
            runs: 0,
            log_marginal_likelihood: f64::NAN,
            gradient_norm: f64::NAN,
            jitter: 0.0,
            profiled: false,
            warm_start_points: 0,
            warm_start_evaluations: 0,
        };
        return Ok(Chosen {
            hyper: h.clone(),
            report,
            bounds: None,
            core: None,
            factors: None,
        });
    }
    let mut init = params.initial.clone().unwrap_or_else(|| defaults.clone());
    init.noise = template;
    let kernel0 = make_kernel(params, &init, data.dim())?;
    let n_weights = init.noise_weights().len();
    let bounds = LogBounds::new(
        &params.bounds,
        &defaults.length_scale,
        data.y_std(),
        n_weights,
    );
    let mut warm_points = 0;
    let mut warm_evaluations = 0;
    let mut history = Vec::new();
    if let Some(warm_problem) = warm {
        let points = warm_problem.points();
        observer.on_event(&FitEvent::Stage("warm start on a subset"));
        let mut loose = params.clone();
        loose.restarts = 0;
        loose.optim.ftol = loose.optim.ftol.max(WARM_FTOL);
        loose.optim.gtol_rel = loose.optim.gtol_rel.max(WARM_GTOL_REL);
        // A failed warm start (e.g. a singular subset) only costs its time: start from the
        // defaults as without it.
        if let Ok(w) = optimize(
            warm_problem,
            &kernel0,
            &init,
            &bounds,
            &loose,
            &[],
            observer,
        ) {
            init = w.hyper;
            warm_points = points;
            warm_evaluations = w.report.evaluations;
            // The likelihood is a sum over the points: its curvature grows like n, so the
            // subset's curvature pairs, with y scaled by n / n_subset, seed the full search.
            let scale = data.n() as f64 / points as f64;
            history = w
                .history
                .into_iter()
                .map(|(s, y)| (s, y.iter().map(|v| v * scale).collect()))
                .collect();
        }
        observer.on_event(&FitEvent::Stage("search on all data"));
    }
    let mut opt = optimize(
        problem, &kernel0, &init, &bounds, params, &history, observer,
    )?;
    opt.report.warm_start_points = warm_points;
    opt.report.warm_start_evaluations = warm_evaluations;
    Ok(Chosen {
        hyper: opt.hyper,
        report: opt.report,
        bounds: Some(bounds),
        core: opt.core,
        factors: opt.factors,
    })
}

/// Seeded random subset of `m` of `n` indices (sorted).
pub(crate) fn random_subset(n: usize, m: usize, seed: u64) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx: Vec<usize> = (0..n).collect();
    // partial Fisher–Yates
    for i in 0..m.min(n) {
        let j = rng.random_range(i..n);
        idx.swap(i, j);
    }
    idx.truncate(m.min(n));
    idx.sort_unstable();
    idx
}
