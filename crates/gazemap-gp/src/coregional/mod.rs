//! A two-output Gaussian process on shared inputs: the intrinsic coregionalization model (ICM;
//! Bonilla, Chai & Williams 2008, "Multi-task Gaussian process prediction"; Álvarez, Rosasco &
//! Lawrence 2012, §4.2), exact.
//!
//! y_a(x) = h(x)ᵀβ_a + f_a(x) + ε_a, y_b(x) = h(x)ᵀβ_b + f_b(x) + ε_b, with
//! cov(f_a(x), f_b(x′)) = B_ab ρ(x, x′) (B = LLᵀ 2×2 positive definite, ρ a unit-amplitude
//! kernel of [`KernelKind`]) and (ε_a, ε_b) ~ N(0, Σ) per point, Σ a full 2×2 covariance or
//! diagonal ([`IcmNoise`]); both outputs are observed at every input. β of each output is
//! plugged in by generalized least squares with the joint covariance (as
//! [`crate::BetaMode::Plugin`]); (ℓ, B, Σ) maximize the joint log marginal likelihood by the
//! crate's bounded L-BFGS. Because the inputs are shared, the 2n×2n joint covariance
//! B ⊗ R + Σ ⊗ I is whitened by Σ^{-1/2} and diagonalized with one eigendecomposition of the
//! n×n kernel matrix R ([`likelihood`]'s derivation): O(n³) per kernel hyperparameter value,
//! and B and Σ in 2×2 algebra. A prediction is the bivariate Gaussian of (y_a, y_b) at each
//! input: the mean and the 2×2 covariance, noise included ([`IcmPrediction::cov`]) or latent.
//!
//! The search runs in θ = [ln ℓ…, ln L₁₁, L₂₁, ln L₂₂, ln S₁₁, S₂₁, ln S₂₂] (L, S the lower
//! Cholesky factors of B and Σ; no S₂₁ with diagonal noise), from B₀ = Σ₀ = ½ cov(y) and ℓ₀ the
//! mean column standard deviation of X, within ℓ₀·[1e-3, 1e3], L₁₁, S₁₁ within std(y_a)·[1e-4,
//! 1e3], L₂₂, S₂₂ within std(y_b)·[1e-4, 1e3] and |L₂₁|, |S₂₁| ≤ 1e3·std(y_b).
//!
//! With B and Σ diagonal it is two independent GPs with the same kernel (σf² = B_aa, σn² =
//! Σ_aa for output a; tested against [`crate::GpModel`]).

pub(crate) mod likelihood;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{Basis, TrainingData};
use crate::error::{GpError, Result};
use crate::kernel::{AnyKernel, Cols, Kernel, KernelKind, to_columns};
use crate::linalg::{self, Rows};
use crate::model::FitReport;
use crate::optim::{self, Objective, OptimOptions};
use likelihood::{IcmEval, IcmProblem, Rotation, Spectral, Sym2, chol2, full2};

/// The largest problem: two dense n×n matrices (the eigenvectors and a work matrix) of at most
/// 2 × 8 · 8000² bytes ≈ 1 GB.
pub const ICM_MAX_POINTS: usize = 8000;

/// Inputs per block of a batched prediction (one K*Q product each).
const PREDICT_BLOCK: usize = 128;

/// A prediction's variance needs Σⱼ zⱼ² wₖ(dⱼ) over the eigenvectors of the kernel matrix
/// (zⱼ = qⱼᵀk*), which is |k*|² − Σⱼ zⱼ² (1 − wₖ(dⱼ)) with 1 − wₖ(d) = λₖd/(λₖd + 1) ≤ λₖd:
/// the eigenvectors with λ_max dⱼ ≤ this cut change it by at most this share of |k*|² (round-
/// off), so only the others are kept (the SE kernel's spectrum decays fast: a fraction of n).
const PREDICT_EIGEN_CUT: f64 = 1e-13;

/// The noise covariance Σ of the two outputs at one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IcmNoise {
    /// A full 2×2 covariance (correlated noise).
    #[default]
    Full,
    /// One noise variance per output, uncorrelated.
    Diagonal,
}

/// The hyperparameters: kernel length scales, B and Σ (symmetric 2×2 as `[m₁₁, m₁₂, m₂₂]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcmHyperparameters {
    /// Length scales of the kernel (one, or one per input for ARD).
    pub length_scale: Vec<f64>,
    /// The coregionalization matrix B (covariance of the latent functions at one input).
    pub b: [f64; 3],
    /// The noise covariance Σ.
    pub noise: [f64; 3],
}

impl IcmHyperparameters {
    /// The correlation of the latent functions, B₁₂/√(B₁₁B₂₂).
    pub fn signal_correlation(&self) -> f64 {
        self.b[1] / (self.b[0] * self.b[2]).sqrt()
    }
    /// The correlation of the noise, Σ₁₂/√(Σ₁₁Σ₂₂).
    pub fn noise_correlation(&self) -> f64 {
        self.noise[1] / (self.noise[0] * self.noise[2]).sqrt()
    }
}

/// Two outputs observed at the same inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct IcmData {
    /// The inputs and the first output's targets.
    first: TrainingData,
    /// The second output's targets.
    second: Vec<f64>,
}

impl IcmData {
    /// X (n×d) and the targets of the two outputs (each of length n); errors as
    /// [`TrainingData::new`] for either output.
    pub fn new(x: MatRef<'_, f64>, y: [&[f64]; 2]) -> Result<Self> {
        let first = TrainingData::new(x, y[0])?;
        // the same checks of the second output's targets
        TrainingData::new(x, y[1])?;
        Ok(Self {
            first,
            second: y[1].to_vec(),
        })
    }
    /// Number of inputs.
    pub fn n(&self) -> usize {
        self.first.n()
    }
    fn y(&self) -> [&[f64]; 2] {
        [self.first.y(), &self.second]
    }
    fn cov_y(&self) -> Sym2 {
        let n = self.n() as f64;
        let [a, b] = self.y();
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let c = |u: &[f64], mu: f64, v: &[f64], mv: f64| {
            u.iter()
                .zip(v)
                .map(|(x, y)| (x - mu) * (y - mv))
                .sum::<f64>()
                / n
        };
        [c(a, ma, a, ma), c(a, ma, b, mb), c(b, mb, b, mb)]
    }
}

/// Options of an ICM fit.
#[derive(Debug, Clone, PartialEq)]
pub struct IcmParams {
    /// The kernel family.
    pub kernel: KernelKind,
    /// The basis of each output's mean (`Custom` is not supported).
    pub basis: Basis,
    /// Full or diagonal noise covariance.
    pub noise: IcmNoise,
    /// Skip the search and use these hyperparameters.
    pub fixed: Option<IcmHyperparameters>,
    /// Start of the search (default: the data's, see the module documentation).
    pub initial: Option<IcmHyperparameters>,
    /// Keep the kernel's length scales at the start's and search B and Σ only: one
    /// eigendecomposition of the kernel matrix for the whole search (each step O(n)).
    pub fix_length_scale: bool,
    /// Settings of the L-BFGS search.
    pub optim: OptimOptions,
}

impl Default for IcmParams {
    /// SE kernel, linear basis, full noise covariance, searched hyperparameters.
    fn default() -> Self {
        Self {
            kernel: KernelKind::SquaredExponential,
            basis: Basis::Linear,
            noise: IcmNoise::Full,
            fixed: None,
            initial: None,
            fix_length_scale: false,
            optim: OptimOptions::default(),
        }
    }
}

/// A fitted ICM: predicts the bivariate Gaussian of the two outputs.
#[derive(Debug, Clone)]
pub struct IcmModel {
    kernel: AnyKernel,
    hyper: IcmHyperparameters,
    basis: Basis,
    dim: usize,
    /// Training inputs, by columns (for the cross-correlations of a prediction).
    x_cols: Vec<f64>,
    beta: [Vec<f64>; 2],
    /// The eigenvectors of the kernel matrix whose eigenvalue matters to a prediction
    /// (λ_max dⱼ > [`PREDICT_EIGEN_CUT`]), and those eigenvalues.
    q: Mat<f64>,
    d: Vec<f64>,
    /// Training points.
    n: usize,
    rot: Rotation,
    alpha: Mat<f64>,
    report: FitReport,
}

/// Predictions at a batch of inputs: the mean of (y_a, y_b) and the 2×2 covariances
/// (`[c₁₁, c₁₂, c₂₂]`).
#[derive(Debug, Clone, PartialEq)]
pub struct IcmPrediction {
    /// Predictive means.
    pub mean: Vec<[f64; 2]>,
    /// Covariance of a new observation (the latent one plus Σ).
    pub cov: Vec<[f64; 3]>,
    /// Covariance of the latent functions (f_a, f_b).
    pub cov_latent: Vec<[f64; 3]>,
}

impl IcmParams {
    fn check(&self, data: &IcmData) -> Result<(Vec<f64>, usize)> {
        if self.basis == Basis::Custom {
            return Err(GpError::Unsupported(
                "a user-supplied basis in the coregionalized GP".into(),
            ));
        }
        if data.n() > ICM_MAX_POINTS {
            let bytes = 2 * 8 * (data.n() as u64).pow(2);
            return Err(GpError::TooLarge {
                n: data.n(),
                bytes,
                limit: 2 * 8 * (ICM_MAX_POINTS as u64).pow(2),
                max_points: ICM_MAX_POINTS,
            });
        }
        data.first.design(self.basis)
    }

    /// θ of `hyper` (the module documentation's order).
    pub fn to_log_params(&self, hyper: &IcmHyperparameters) -> Result<Vec<f64>> {
        let lb = chol2(hyper.b).ok_or(GpError::InvalidParameter {
            name: "B (coregionalization)".into(),
            value: hyper.b[0].min(hyper.b[2]),
            reason: "the 2×2 matrix must be positive definite",
        })?;
        if self.noise == IcmNoise::Diagonal && hyper.noise[1] != 0.0 {
            return Err(GpError::InvalidParameter {
                name: "noise covariance Σ₁₂".into(),
                value: hyper.noise[1],
                reason: "must be 0 with diagonal noise",
            });
        }
        let ls = chol2(hyper.noise).ok_or(GpError::InvalidParameter {
            name: "noise covariance".into(),
            value: hyper.noise[0].min(hyper.noise[2]),
            reason: "the 2×2 matrix must be positive definite",
        })?;
        let mut theta: Vec<f64> = hyper.length_scale.iter().map(|l| l.ln()).collect();
        theta.extend([lb[0][0].ln(), lb[1][0], lb[1][1].ln(), ls[0][0].ln()]);
        if self.noise == IcmNoise::Full {
            theta.push(ls[1][0]);
        }
        theta.push(ls[1][1].ln());
        Ok(theta)
    }

    /// The hyperparameters of θ (`n_eta` kernel parameters first).
    pub fn from_log_params(&self, theta: &[f64], n_eta: usize) -> IcmHyperparameters {
        let m = &theta[n_eta..];
        let (l11, l21, l22) = (m[0].exp(), m[1], m[2].exp());
        let (s11, s21, s22) = match self.noise {
            IcmNoise::Full => (m[3].exp(), m[4], m[5].exp()),
            IcmNoise::Diagonal => (m[3].exp(), 0.0, m[4].exp()),
        };
        IcmHyperparameters {
            length_scale: theta[..n_eta].iter().map(|v| v.exp()).collect(),
            b: [l11 * l11, l11 * l21, l21 * l21 + l22 * l22],
            noise: [s11 * s11, s11 * s21, s21 * s21 + s22 * s22],
        }
    }

    /// The joint log marginal likelihood (β plugged in) at `hyper` and its gradient with
    /// respect to θ ([`IcmParams::to_log_params`]).
    pub fn log_marginal_likelihood(
        &self,
        data: &IcmData,
        hyper: &IcmHyperparameters,
    ) -> Result<(f64, Vec<f64>)> {
        let (h, p) = self.check(data)?;
        let problem = problem(data, &h, p);
        let theta = self.to_log_params(hyper)?;
        let kernel = AnyKernel::new(self.kernel, &hyper.length_scale)?;
        let spec = problem.spectral(&kernel)?;
        let e = problem.evaluate(&spec, hyper.b, hyper.noise)?;
        let g = chain(self, &problem, &kernel, &spec, &theta, &e);
        Ok((e.lml, g))
    }

    /// Fits the model: the hyperparameters (fixed or searched), then the factors at them.
    pub fn fit(&self, data: &IcmData) -> Result<IcmModel> {
        let (h, p) = self.check(data)?;
        let problem = problem(data, &h, p);
        let dim = data.first.dim();
        let n_eta = self.kernel.n_length_scales(dim);
        let mut report = FitReport {
            optimized: false,
            converged: true,
            stop_reason: None,
            iterations: 0,
            evaluations: 1,
            runs: 0,
            log_marginal_likelihood: 0.0,
            gradient_norm: f64::NAN,
            jitter: 0.0,
            profiled: false,
            warm_start_points: 0,
            warm_start_evaluations: 0,
        };
        let mut cached = None;
        let hyper = match &self.fixed {
            Some(h) => h.clone(),
            None => {
                let start = self
                    .initial
                    .clone()
                    .unwrap_or_else(|| self.default_start(data));
                let x0 = self.to_log_params(&start)?;
                let (mut lo, mut hi) = self.bounds(data, &x0, n_eta);
                if self.fix_length_scale {
                    lo[..n_eta].copy_from_slice(&x0[..n_eta]);
                    hi[..n_eta].copy_from_slice(&x0[..n_eta]);
                }
                let mut objective = Search {
                    params: self,
                    problem: &problem,
                    n_eta,
                    cached: None,
                    last: None,
                };
                let found = optim::minimize_objective(
                    &mut objective,
                    &x0,
                    &lo,
                    &hi,
                    &self.optim,
                    &[],
                    |_, _, _| {},
                )?;
                report.optimized = true;
                report.runs = 1;
                report.iterations = found.iterations;
                report.evaluations = found.evaluations;
                report.converged = found.reason != optim::StopReason::MaxIterations;
                report.stop_reason = Some(found.reason);
                cached = objective
                    .cached
                    .take()
                    .filter(|(eta, _, _)| eta[..] == found.x[..n_eta]);
                self.from_log_params(&found.x, n_eta)
            }
        };
        let kernel = AnyKernel::new(self.kernel, &hyper.length_scale)?;
        // The search's last spectrum when it is that of the final length scales (always with
        // fixed length scales), else one more eigendecomposition.
        let spec = match cached {
            Some((_, _, spec)) => spec,
            None => problem.spectral(&kernel)?,
        };
        let e = problem.evaluate(&spec, hyper.b, hyper.noise)?;
        report.log_marginal_likelihood = e.lml;
        let IcmEval {
            beta, rot, alpha, ..
        } = e;
        let n = spec.d.len();
        let top = rot.lam[0].max(rot.lam[1]);
        let kept: Vec<usize> = (0..n)
            .filter(|&j| top * spec.d[j] > PREDICT_EIGEN_CUT)
            .collect();
        let q = Mat::from_fn(n, kept.len(), |i, k| spec.q[(i, kept[k])]);
        let d = kept.iter().map(|&j| spec.d[j]).collect();
        Ok(IcmModel {
            kernel,
            hyper,
            basis: self.basis,
            dim,
            x_cols: to_columns(data.first.x_rows(), dim),
            beta,
            q,
            d,
            n,
            rot,
            alpha,
            report,
        })
    }

    fn default_start(&self, data: &IcmData) -> IcmHyperparameters {
        let std = data.first.column_std();
        let l0 = std.iter().sum::<f64>() / std.len() as f64;
        let l0 = if l0 > 0.0 { l0 } else { 1.0 };
        let c = data.cov_y();
        let mut half = [0.5 * c[0], 0.5 * c[1], 0.5 * c[2]];
        // keep the start positive definite (|corr| ≤ 0.95)
        let lim = 0.95 * (half[0] * half[2]).sqrt();
        half[1] = half[1].clamp(-lim, lim);
        IcmHyperparameters {
            length_scale: vec![l0; self.kernel.n_length_scales(data.first.dim())],
            b: half,
            noise: match self.noise {
                IcmNoise::Full => half,
                IcmNoise::Diagonal => [half[0], 0.0, half[2]],
            },
        }
    }

    fn bounds(&self, data: &IcmData, x0: &[f64], n_eta: usize) -> (Vec<f64>, Vec<f64>) {
        let c = data.cov_y();
        let (sa, sb) = (c[0].sqrt(), c[2].sqrt());
        let std = data.first.column_std();
        let l0 = std.iter().sum::<f64>() / std.len() as f64;
        let l0 = if l0 > 0.0 { l0 } else { 1.0 };
        let (lo_k, hi_k) = (1e-4f64.ln(), 1e3f64.ln());
        let mut lo = vec![(l0 * 1e-3).ln(); n_eta];
        let mut hi = vec![(l0 * 1e3).ln(); n_eta];
        let diag = |s: f64| (s.ln() + lo_k, s.ln() + hi_k);
        let off = 1e3 * sb;
        let mut push = |(l, h): (f64, f64)| {
            lo.push(l);
            hi.push(h);
        };
        push(diag(sa));
        push((-off, off));
        push(diag(sb));
        push(diag(sa));
        if self.noise == IcmNoise::Full {
            push((-off, off));
        }
        push(diag(sb));
        // a start outside the box (user-given) widens it
        for ((l, h), x) in lo.iter_mut().zip(hi.iter_mut()).zip(x0) {
            *l = l.min(*x);
            *h = h.max(*x);
        }
        (lo, hi)
    }
}

fn problem<'a>(data: &'a IcmData, h: &'a [f64], p: usize) -> IcmProblem<'a> {
    let n = data.n();
    IcmProblem {
        x: Rows::new(data.first.x_rows(), data.first.dim()),
        y: data.y(),
        h: MatRef::from_column_major_slice(h, n, p),
    }
}

/// ∂L/∂θ from the matrix derivatives: ∂L/∂L = 2 (∂L/∂B) L for B = LLᵀ (same for Σ = SSᵀ), and
/// the log of the diagonal entries.
fn chain(
    params: &IcmParams,
    problem: &IcmProblem<'_>,
    kernel: &AnyKernel,
    spec: &Spectral,
    theta: &[f64],
    e: &IcmEval,
) -> Vec<f64> {
    let n_eta = kernel.n_params();
    let hyper = params.from_log_params(theta, n_eta);
    let g = problem.gradient(kernel, spec, hyper.b, e);
    let factor = |m: Sym2| chol2(m).expect("positive definite by construction");
    let dl = |gm: [[f64; 2]; 2], l: [[f64; 2]; 2]| {
        // 2 (G L)ᵢⱼ for the lower entries
        let gl = |i: usize, j: usize| 2.0 * (gm[i][0] * l[0][j] + gm[i][1] * l[1][j]);
        [gl(0, 0) * l[0][0], gl(1, 0), gl(1, 1) * l[1][1]]
    };
    let mut out = g.eta;
    out.extend(dl(g.b, factor(hyper.b)));
    let s = dl(g.sigma, factor(hyper.noise));
    match params.noise {
        IcmNoise::Full => out.extend(s),
        IcmNoise::Diagonal => out.extend([s[0], s[2]]),
    }
    out
}

/// The search's objective −L(θ), reusing the spectrum while only B and Σ change.
struct Search<'a> {
    params: &'a IcmParams,
    problem: &'a IcmProblem<'a>,
    n_eta: usize,
    /// The kernel parameters and the spectrum of the last kernel matrix.
    cached: Option<(Vec<f64>, AnyKernel, Spectral)>,
    /// θ and the evaluation of the last value.
    last: Option<(Vec<f64>, IcmEval)>,
}

impl Objective for Search<'_> {
    fn value(&mut self, theta: &[f64]) -> Result<f64> {
        let eta = &theta[..self.n_eta];
        if self
            .cached
            .as_ref()
            .is_none_or(|(c, _, _)| c.as_slice() != eta)
        {
            self.cached = None;
            let ls: Vec<f64> = eta.iter().map(|v| v.exp()).collect();
            let kernel = AnyKernel::new(self.params.kernel, &ls)?;
            let spec = self.problem.spectral(&kernel)?;
            self.cached = Some((eta.to_vec(), kernel, spec));
        }
        let (_, _, spec) = self.cached.as_ref().expect("just set");
        let hyper = self.params.from_log_params(theta, self.n_eta);
        let e = self.problem.evaluate(spec, hyper.b, hyper.noise)?;
        let v = -e.lml;
        self.last = Some((theta.to_vec(), e));
        Ok(v)
    }

    fn gradient(&mut self) -> Result<Vec<f64>> {
        let (theta, e) = self.last.as_ref().expect("gradient after a value");
        let (_, kernel, spec) = self.cached.as_ref().expect("a spectrum");
        let g = chain(self.params, self.problem, kernel, spec, theta, e);
        Ok(g.iter().map(|v| -v).collect())
    }
}

impl IcmModel {
    /// The fitted hyperparameters.
    pub fn hyperparameters(&self) -> &IcmHyperparameters {
        &self.hyper
    }
    /// β̂ of each output.
    pub fn beta(&self) -> &[Vec<f64>; 2] {
        &self.beta
    }
    /// The search's report (`log_marginal_likelihood` at the final hyperparameters).
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// The bivariate predictive distribution at each row of `x` (m×d).
    pub fn predict(&self, x: MatRef<'_, f64>) -> Result<IcmPrediction> {
        if x.ncols() != self.dim {
            return Err(GpError::DimensionMismatch {
                what: "input columns",
                expected: self.dim,
                actual: x.ncols(),
            });
        }
        crate::data::check_finite_x(x.nrows(), x.ncols(), |i, j| x[(i, j)])?;
        let (n, kept) = (self.n, self.d.len());
        let p = self.beta[0].len();
        let cols = Cols::new(&self.x_cols, self.dim);
        let b = full2(self.hyper.b);
        let bp: [[f64; 2]; 2] = std::array::from_fn(|k| {
            std::array::from_fn(|a| b[a][0] * self.rot.p[0][k] + b[a][1] * self.rot.p[1][k])
        });
        let weights: Vec<[f64; 2]> = self
            .d
            .iter()
            .map(|&d| {
                // 1 − wₖ(d) = λₖd/(λₖd + 1), without the cancellation of 1 − w
                let l = self.rot.lam;
                [l[0] * d / (l[0] * d + 1.0), l[1] * d / (l[1] * d + 1.0)]
            })
            .collect();
        // Blocks of inputs: K* (block × n) by the kernel's columns, then Z = K*Q and K*A by
        // matrix products (the O(n²) per input of the variance as one GEMM per block).
        let m = x.nrows();
        let starts: Vec<usize> = (0..m).step_by(PREDICT_BLOCK).collect();
        let rows: Vec<([f64; 2], [f64; 3])> = starts
            .into_par_iter()
            .flat_map_iter(|start| {
                let len = PREDICT_BLOCK.min(m - start);
                let mut kstar = Mat::<f64>::zeros(len, n);
                let mut column = vec![0.0; n];
                let mut point = vec![0.0; self.dim];
                let mut hrow = vec![0.0; p];
                let mut out = Vec::with_capacity(len);
                let mut points = Vec::with_capacity(len);
                for r in 0..len {
                    for (j, v) in point.iter_mut().enumerate() {
                        *v = x[(start + r, j)];
                    }
                    self.kernel.corr_column(cols, &point, &mut column);
                    for (j, &v) in column.iter().enumerate() {
                        kstar[(r, j)] = v;
                    }
                    points.push(point.clone());
                }
                let mut z = Mat::<f64>::zeros(len, kept);
                matmul(
                    z.as_mut(),
                    Accum::Replace,
                    kstar.as_ref(),
                    self.q.as_ref(),
                    1.0,
                    Par::Seq,
                );
                let mut ak = Mat::<f64>::zeros(len, 2);
                matmul(
                    ak.as_mut(),
                    Accum::Replace,
                    kstar.as_ref(),
                    self.alpha.as_ref(),
                    1.0,
                    Par::Seq,
                );
                for (r, point) in points.iter().enumerate() {
                    // sₖ = |k*|² − Σⱼ zⱼ² (1 − wₖⱼ) over the kept eigenvectors
                    let norm2: f64 = (0..n).map(|j| kstar[(r, j)] * kstar[(r, j)]).sum();
                    let mut s = [norm2; 2];
                    for (j, w) in weights.iter().enumerate() {
                        let zj = z[(r, j)];
                        s[0] -= zj * zj * w[0];
                        s[1] -= zj * zj * w[1];
                    }
                    self.basis.eval_into(point, &[], &mut hrow);
                    let a = [ak[(r, 0)], ak[(r, 1)]];
                    let mean = std::array::from_fn(|o| {
                        linalg::dot(&hrow, &self.beta[o]) + b[o][0] * a[0] + b[o][1] * a[1]
                    });
                    let rho = self.kernel.eval(point, point);
                    let c = |o: usize, c: usize| {
                        b[o][c] * rho - (0..2).map(|k| s[k] * bp[k][o] * bp[k][c]).sum::<f64>()
                    };
                    out.push((mean, [c(0, 0), c(0, 1), c(1, 1)]));
                }
                out
            })
            .collect();
        let noise = self.hyper.noise;
        Ok(IcmPrediction {
            mean: rows.iter().map(|r| r.0).collect(),
            cov: rows
                .iter()
                .map(|r| [r.1[0] + noise[0], r.1[1] + noise[1], r.1[2] + noise[2]])
                .collect(),
            cov_latent: rows.into_iter().map(|r| r.1).collect(),
        })
    }
}
