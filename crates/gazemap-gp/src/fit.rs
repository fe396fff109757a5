//! Fitting dispatch: [`ValidGpParams::fit`] sends each method to its likelihood engine
//! (exact, subset of data, or [`crate::sparse`]) through the one search driver
//! ([`crate::search::fit_likelihood`]) and assembles the fitted [`GpModel`]; the likelihood and
//! its gradient at given hyperparameters ([`ValidGpParams::log_marginal_likelihood`]); the
//! exact method's size limit and the subset-of-data active sets.

use faer::MatRef;

use crate::data::TrainingData;
use crate::error::{GpError, Result};
use crate::exact::{CoreEval, ExactFactors, ExactProblem, Workspace};
use crate::kernel::{AnyKernel, Kernel};
use crate::model::{GpModel, Predictor};
use crate::observer::{FitEvent, FitObserver, Silent};
use crate::params::{ActiveSet, BetaMode, GpParams, Hyperparameters, Method, ValidGpParams};
use crate::search::{
    Fitted, Likelihood, fit_likelihood, full_value_grad, make_kernel, noise_features,
    noise_template, random_subset, warm_start_subset,
};

pub use crate::search::default_initial;

impl ValidGpParams {
    /// Fits a model to `data` (see the crate docs for the pipeline).
    pub fn fit(&self, data: &TrainingData) -> Result<GpModel> {
        self.fit_observed(data, &mut Silent)
    }

    /// Fits a model, reporting progress to `observer`.
    pub fn fit_observed(
        &self,
        data: &TrainingData,
        observer: &mut dyn FitObserver,
    ) -> Result<GpModel> {
        let params = &self.0;
        match params.method {
            Method::Exact => fit_exact(params, data, observer),
            Method::SubsetOfData => fit_subset(params, data, observer),
            Method::Fitc | Method::Vfe => crate::sparse::fit_sparse(params, data, observer),
        }
    }
}

/// The most memory an exact fit may ask for its dense `n × n` matrices (the kernel matrix and
/// its factor), bytes: 16 GiB, so an exact GP of up to 32 768 points. Beyond it the fit is
/// refused with [`GpError::TooLarge`] before anything is allocated (an allocation the system
/// cannot satisfy aborts the process).
pub const EXACT_MEMORY_LIMIT_BYTES: u64 = 16 << 30;

/// Refuses an exact problem of `n` points whose dense matrices exceed
/// [`EXACT_MEMORY_LIMIT_BYTES`].
fn check_exact_size(n: usize) -> Result<()> {
    let bytes = 2u64
        .saturating_mul(n as u64)
        .saturating_mul(n as u64)
        .saturating_mul(8);
    if bytes > EXACT_MEMORY_LIMIT_BYTES {
        return Err(GpError::TooLarge {
            n,
            bytes,
            limit: EXACT_MEMORY_LIMIT_BYTES,
            max_points: ((EXACT_MEMORY_LIMIT_BYTES / 16) as f64).sqrt() as usize,
        });
    }
    Ok(())
}

impl Likelihood for ExactProblem<'_> {
    type Factors = ExactFactors;
    fn points(&self) -> usize {
        self.y.len()
    }
    fn evaluate(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
        grad: bool,
        factors: bool,
    ) -> Result<(CoreEval, Option<ExactFactors>)> {
        let mut core = self.eval(kernel, lambda, v, grad, factors)?;
        let f = core.factors.take();
        Ok((core, f))
    }
    /// The factorization only (Cholesky, GLS, q): the gradient's inverse waits for
    /// [`Likelihood::complete_gradient`], and the factors serve as the final ones.
    fn evaluate_value(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
    ) -> Result<(CoreEval, Option<ExactFactors>)> {
        self.evaluate(kernel, lambda, v, false, true)
    }
    fn complete_gradient(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
        core: &mut CoreEval,
        factors: Option<&ExactFactors>,
    ) -> Result<()> {
        let f = factors.expect("the exact value stage keeps its factors");
        let lam = crate::noise::point_ratios(lambda, self.psi, self.y.len(), v);
        let (a, b) = self.gradient_terms(
            kernel,
            &lam,
            f.l.as_ref(),
            &f.alpha,
            f.g.as_ref(),
            f.l_a.as_ref(),
        );
        core.grad_a = a;
        core.grad_b = b;
        Ok(())
    }
    /// The factor's n×n storage goes back to the problem's workspace.
    fn recycle(&self, factors: ExactFactors) {
        self.work.give(factors.l);
    }
}

/// The exact problem of `data`: its design `h` (n×p column-major, from
/// [`TrainingData::design`]), the β mode (plug-in without a basis) and the noise features
/// `psi` (n×K column-major, see [`noise_features`]).
fn exact_problem<'a>(
    params: &GpParams,
    data: &'a TrainingData,
    h: &'a [f64],
    p: usize,
    psi: &'a [f64],
) -> ExactProblem<'a> {
    ExactProblem {
        psi,
        x: data.rows(),
        y: data.y(),
        h: MatRef::from_column_major_slice(h, data.n(), p),
        beta_mode: if p == 0 {
            BetaMode::Plugin
        } else {
            params.beta
        },
        work: Workspace::default(),
    }
}

fn fit_exact(
    params: &GpParams,
    data: &TrainingData,
    observer: &mut dyn FitObserver,
) -> Result<GpModel> {
    check_exact_size(data.n())?;
    let (h, p) = data.design(params.basis)?;
    let template = noise_template(params, data);
    let psi = noise_features(template.as_ref(), data);
    let prob = exact_problem(params, data, &h, p, &psi);
    let sub = warm_start_subset(params, data, None);
    // A subset whose design the basis rejects (e.g. a column constant on the subset only)
    // just means no warm start.
    let sub_design = sub.as_ref().and_then(|d| d.design(params.basis).ok());
    let sub_psi = sub.as_ref().map(|d| noise_features(template.as_ref(), d));
    let sub_prob = sub
        .as_ref()
        .zip(sub_design.as_ref())
        .zip(sub_psi.as_ref())
        .map(|((d, (h, p)), psi)| exact_problem(params, d, h, *p, psi));
    let Fitted {
        hyper,
        kernel,
        report,
        core,
        factors: f,
    } = fit_likelihood(params, data, &prob, sub_prob.as_ref(), observer)?;
    let s = hyper.sigma_f * hyper.sigma_f;
    let ExactFactors { l, alpha, g, l_a } = f;
    let marginal = (prob.beta_mode == BetaMode::Marginal && p > 0).then_some((g, l_a));
    let predictor = Predictor {
        kernel,
        centers_cols: Predictor::columns(data.x_rows(), data.dim()),
        centers: data.x_rows().to_vec(),
        dim: data.dim(),
        weights: alpha,
        sigma_f2: s,
        noise_var: hyper.sigma_n * hyper.sigma_n,
        noise: hyper.noise.clone(),
        basis: params.basis,
        beta: core.beta.clone(),
        l,
        l_b: None,
        marginal,
    };
    predictor.assert_shapes();
    Ok(GpModel {
        method: Method::Exact,
        beta_mode: params.beta,
        lml: report.log_marginal_likelihood,
        hyper,
        n_train: data.n(),
        report,
        predictor,
    })
}

/// Greedy maximum-variance (differential-entropy) selection of `m` points: pivoted Cholesky of
/// C = R + λI over a seeded candidate pool of at most 4m points (time O(pool·m²), memory
/// O(pool·m)); each step takes the candidate with the largest remaining variance. Like
/// `fitrgp`'s random search set, the pool keeps the cost independent of n.
pub(crate) fn greedy_subset(
    kernel: &AnyKernel,
    lambda: f64,
    data: &TrainingData,
    m: usize,
    seed: u64,
) -> Vec<usize> {
    let n = data.n();
    let pool = random_subset(n, (4 * m).min(n), seed ^ 0x9e37_79b9_7f4a_7c15);
    let np = pool.len();
    let x = data.rows();
    let mut d: Vec<f64> = vec![1.0 + lambda; np];
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(m);
    let mut chosen = Vec::with_capacity(m);
    let mut taken = vec![false; np];
    for _ in 0..m.min(np) {
        let (piv, &dp) = d
            .iter()
            .enumerate()
            .filter(|(i, _)| !taken[*i])
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
            .expect("pool larger than selection");
        if dp <= 1e-12 {
            break;
        }
        taken[piv] = true;
        let xp = x.row(pool[piv]);
        let sq = dp.sqrt();
        let mut col: Vec<f64> = (0..np)
            .map(|i| {
                let mut v = kernel.eval(x.row(pool[i]), xp);
                if i == piv {
                    v += lambda;
                }
                v
            })
            .collect();
        for prev in &cols {
            let c = prev[piv];
            for (ci, pi) in col.iter_mut().zip(prev) {
                *ci -= c * pi;
            }
        }
        for (i, ci) in col.iter_mut().enumerate() {
            *ci /= sq;
            d[i] -= *ci * *ci;
        }
        cols.push(col);
        chosen.push(pool[piv]);
    }
    chosen.sort_unstable();
    chosen
}

fn fit_subset(
    params: &GpParams,
    data: &TrainingData,
    observer: &mut dyn FitObserver,
) -> Result<GpModel> {
    let m = params.subset_size;
    if data.n() <= m {
        let mut model = fit_exact(params, data, observer)?;
        model.method = Method::SubsetOfData;
        return Ok(model);
    }
    observer.on_event(&FitEvent::Stage("random subset"));
    let idx = random_subset(data.n(), m, params.seed);
    let sub = data.subset(&idx);
    let mut model = fit_exact(params, &sub, observer)?;
    if params.active_set == ActiveSet::Greedy {
        observer.on_event(&FitEvent::Stage("greedy active set"));
        let h = model.hyperparameters().clone();
        let kernel = make_kernel(params, &h, data.dim())?;
        let lambda = (h.sigma_n / h.sigma_f).powi(2);
        let idx = greedy_subset(&kernel, lambda, data, m, params.seed);
        let sub = data.subset(&idx);
        let mut p2 = params.clone();
        if p2.fixed.is_none() {
            p2.initial = Some(h);
        }
        model = fit_exact(&p2, &sub, observer)?;
    }
    model.method = Method::SubsetOfData;
    model.n_train = data.n();
    Ok(model)
}

/// The log marginal likelihood and its gradient at given hyperparameters.
#[derive(Debug, Clone, PartialEq)]
pub struct LmlEvaluation {
    /// log p(y | X, θ) (approximate for FITC; the VFE lower bound for VFE).
    pub value: f64,
    /// Gradient with respect to (ln σf, ln ℓ₁ … ln ℓ_k, ln σn, w₁ … w_K), w the weights of the
    /// noise function (none when homoscedastic).
    pub gradient: Vec<f64>,
    /// β̂ at these hyperparameters.
    pub beta: Vec<f64>,
    /// Relative jitter that the factorization needed.
    pub jitter: f64,
}

impl ValidGpParams {
    /// Evaluates the (approximate) log marginal likelihood of `data` and its analytic gradient
    /// at `h`, for this method, basis, kernel and β mode (the subset-of-data method evaluates
    /// the exact likelihood of the data it is given). No optimization, no model.
    pub fn log_marginal_likelihood(
        &self,
        data: &TrainingData,
        h: &Hyperparameters,
    ) -> Result<LmlEvaluation> {
        let params = &self.0;
        h.check(true)?;
        let kernel = make_kernel(params, h, data.dim())?;
        let s = h.sigma_f * h.sigma_f;
        let lambda = h.sigma_n * h.sigma_n / s;
        let mut with_noise = params.clone();
        with_noise.fixed = Some(h.clone());
        let template = noise_template(&with_noise, data);
        let v = template.as_ref().map_or(&[][..], |f| &f.weights[..]);
        let psi = noise_features(template.as_ref(), data);
        let core = match params.method {
            Method::Exact | Method::SubsetOfData => {
                let (hm, p) = data.design(params.basis)?;
                exact_problem(params, data, &hm, p, &psi).eval(&kernel, lambda, v, true, false)?
            }
            Method::Fitc | Method::Vfe => {
                crate::sparse::evaluate_at(params, data, &kernel, lambda, &psi, v)?
            }
        };
        let (value, gradient) = full_value_grad(&core, s);
        Ok(LmlEvaluation {
            value,
            gradient,
            beta: core.beta,
            jitter: core.jitter,
        })
    }
}

#[cfg(test)]
mod tests {
    use faer::Mat;

    use super::*;
    use crate::data::Basis;
    use crate::kernel::KernelKind;

    fn problem_data() -> TrainingData {
        // 400 scattered points in 2-D (a fixed formula, no RNG needed), so that the n×n buffers
        // are large enough for the process-wide cache
        let n = 400;
        let x: Vec<f64> = (0..2 * n)
            .map(|i| ((i * 7919 % 1009) as f64 / 1009.0 - 0.5) * 3.0)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| (x[2 * i]).sin() + 0.3 * x[2 * i + 1] + 0.05 * ((i * 13 % 7) as f64 - 3.0))
            .collect();
        TrainingData::from_rows(x, 2, y).unwrap()
    }

    /// The workspace's reused n×n buffers change no number: an evaluation after the pool was
    /// stocked with NaN-filled buffers (so that any read of stale content would show) equals a
    /// fresh problem's bit for bit, value, gradient and factors, with the marginal β (whose
    /// gradient writes the upper triangle of P) and without.
    #[test]
    fn reused_buffers_give_the_fresh_evaluation_bit_for_bit() {
        let data = problem_data();
        for beta in [BetaMode::Marginal, BetaMode::Plugin] {
            let params = GpParams::new()
                .basis(Basis::Linear)
                .beta(beta)
                .check()
                .unwrap()
                .0;
            let (h, p) = data.design(params.basis).unwrap();
            let kernel = AnyKernel::new(KernelKind::SquaredExponential, &[0.8]).unwrap();
            let fresh = exact_problem(&params, &data, &h, p, &[]);
            let (want, want_f) = fresh.evaluate(&kernel, 0.05, &[], true, true).unwrap();
            let reused = exact_problem(&params, &data, &h, p, &[]);
            // a first evaluation elsewhere, its factor handed back, then NaN-filled buffers
            let other = AnyKernel::new(KernelKind::SquaredExponential, &[2.0]).unwrap();
            // (the cache is process-wide, so which buffer serves which matrix depends on the
            // other tests running; every choice must give the same bits)
            let (_, f) = reused.evaluate(&other, 0.3, &[], true, true).unwrap();
            reused.work.give(Mat::from_fn(400, 400, |_, _| f64::NAN));
            reused.work.give(Mat::from_fn(400, 400, |_, _| f64::NAN));
            reused.recycle(f.unwrap());
            let (got, got_f) = reused.evaluate_value(&kernel, 0.05, &[]).unwrap();
            let mut got = got;
            reused
                .complete_gradient(&kernel, 0.05, &[], &mut got, got_f.as_ref())
                .unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(got.q.to_bits(), want.q.to_bits(), "{beta:?} q");
            assert_eq!(got.half_logdet_c.to_bits(), want.half_logdet_c.to_bits());
            assert_eq!(bits(&got.beta), bits(&want.beta), "{beta:?} β");
            assert_eq!(bits(&got.grad_a), bits(&want.grad_a), "{beta:?} aⱼ");
            assert_eq!(bits(&got.grad_b), bits(&want.grad_b), "{beta:?} bⱼ");
            let (gf, wf) = (got_f.unwrap(), want_f.unwrap());
            assert_eq!(
                gf.l, wf.l,
                "{beta:?} factor (strict upper triangle zero too)"
            );
            assert_eq!(bits(&gf.alpha), bits(&wf.alpha));
        }
    }
}
