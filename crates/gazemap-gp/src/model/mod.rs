//! The fitted model [`GpModel`]: prediction (batched and parallel, or one point with low
//! latency) and the [`FitReport`]. The shared prediction state is in `predictor`, the versioned
//! serialization to JSON and to compact binary (postcard, as strings and bytes, never files) in
//! `wire`, the normal quantile of the intervals in `quantile`.
//!
//! Every method predicts through the same [`Predictor`] form. With ρ* = ρ(Z, x*) for the
//! model's centres Z (training points for exact, the subset for SoD, inducing points for FITC /
//! VFE) and s = σf²:
//!
//! ```text
//! mean       = h(x*)ᵀβ + ρ*ᵀw
//! v          = L⁻¹ρ*                           (L: the `l` factor)
//! var_latent = s·(1 − |v|² + |L_B⁻¹v|² + |L_A⁻¹(h* − Gᵀv)|²)
//! var        = var_latent + σn²(x*)
//! ```
//!
//! with σn²(x*) = σn² for one noise level, σn²·exp(wᵀψ(x*)) with an input-dependent noise
//! function ([`crate::noise`]).
//!
//! where the L_B term is present only for FITC / VFE and the L_A term only for marginalized β.
//! Round-off can make 1 − |v|² + … slightly negative far inside the data; the latent variance
//! is clamped at 0 (never NaN).

use faer::MatRef;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::Basis;
use crate::error::{GpError, Result};
use crate::kernel::KernelKind;
use crate::linalg::Rows;
use crate::optim::StopReason;
use crate::params::{BetaMode, Hyperparameters, Method};

mod predictor;
mod quantile;
mod wire;

pub(crate) use predictor::{BLOCK, Predictor};
pub use quantile::{DEFAULT_INTERVAL_ALPHA, interval_z, normal_quantile};
pub use wire::FORMAT_VERSION;

/// How a fit went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Whether the hyperparameters were optimized (`false` for fixed hyperparameters).
    pub optimized: bool,
    /// Whether the best optimizer run met a convergence criterion.
    pub converged: bool,
    /// Why the best run stopped (`None` when not optimized).
    pub stop_reason: Option<StopReason>,
    /// Iterations of the best run.
    pub iterations: usize,
    /// Objective evaluations over all runs.
    pub evaluations: usize,
    /// Number of optimizer runs (1 + restarts).
    pub runs: usize,
    /// Final (approximate, for sparse methods) log marginal likelihood.
    pub log_marginal_likelihood: f64,
    /// ∞-norm of the gradient of the log marginal likelihood with respect to the free
    /// log-hyperparameters at the end (projected at active bounds).
    pub gradient_norm: f64,
    /// Relative diagonal jitter that the final factorization needed (0 if none).
    pub jitter: f64,
    /// Whether σf² was profiled out in closed form during the search.
    pub profiled: bool,
    /// Points of the warm-start subset the search started from (0: no warm start).
    pub warm_start_points: usize,
    /// Objective evaluations of the warm start (on the subset; not in `evaluations`).
    pub warm_start_evaluations: usize,
}

/// Predictions at a batch of points.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Predictive mean.
    pub mean: Vec<f64>,
    /// Variance of the latent function f(x*) (plus the β uncertainty with marginal β).
    pub var_latent: Vec<f64>,
    /// Variance of a new observation y* = f(x*) + ε: `var_latent + σn²`.
    pub var: Vec<f64>,
}

impl Prediction {
    /// Standard deviations of the latent function.
    pub fn sd_latent(&self) -> Vec<f64> {
        self.var_latent.iter().map(|v| v.sqrt()).collect()
    }
    /// Standard deviations of a new observation.
    pub fn sd(&self) -> Vec<f64> {
        self.var.iter().map(|v| v.sqrt()).collect()
    }
    /// The central 100(1 − α)% interval of a new observation, `(lower, upper)`.
    pub fn interval(&self, alpha: f64) -> Result<(Vec<f64>, Vec<f64>)> {
        let z = interval_z(alpha)?;
        Ok(self
            .mean
            .iter()
            .zip(&self.var)
            .map(|(m, v)| (m - z * v.sqrt(), m + z * v.sqrt()))
            .unzip())
    }
}

/// Prediction at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPrediction {
    /// Predictive mean.
    pub mean: f64,
    /// Latent variance.
    pub var_latent: f64,
    /// Variance of a new observation.
    pub var: f64,
}

/// A fitted Gaussian-process regression model.
#[derive(Debug, Clone, PartialEq)]
pub struct GpModel {
    pub(crate) method: Method,
    pub(crate) beta_mode: BetaMode,
    pub(crate) hyper: Hyperparameters,
    pub(crate) lml: f64,
    pub(crate) n_train: usize,
    pub(crate) report: FitReport,
    pub(crate) predictor: Predictor,
}

impl GpModel {
    /// Method used.
    pub fn method(&self) -> Method {
        self.method
    }
    /// Basis of the mean.
    pub fn basis(&self) -> Basis {
        self.predictor.basis
    }
    /// Kernel family.
    pub fn kernel(&self) -> KernelKind {
        self.predictor.kernel.kind()
    }
    /// β handling.
    pub fn beta_mode(&self) -> BetaMode {
        self.beta_mode
    }
    /// Fitted (or fixed) hyperparameters.
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }
    /// Basis coefficients β̂ (empty without a basis).
    pub fn beta(&self) -> &[f64] {
        &self.predictor.beta
    }
    /// Log marginal likelihood at the fitted hyperparameters (the approximate one — the VFE
    /// bound or the FITC likelihood — for sparse methods; of the subset for SoD).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }
    /// Number of training points given to the fit.
    pub fn n_train(&self) -> usize {
        self.n_train
    }
    /// Input dimension d.
    pub fn dim(&self) -> usize {
        self.predictor.dim
    }
    /// Number of centres the predictor uses (n, the subset size, or the inducing points).
    pub fn n_centers(&self) -> usize {
        self.predictor.m()
    }
    /// The fit report.
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    fn check_x(&self, nrows: usize, ncols: usize, get: impl Fn(usize, usize) -> f64) -> Result<()> {
        if ncols != self.dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of test X vs training X",
                expected: self.dim(),
                actual: ncols,
            });
        }
        crate::data::check_finite_x(nrows, ncols, get)
    }

    /// Predicts at the rows of X (n*×d), in parallel blocks. For a user-supplied basis use
    /// [`GpModel::predict_with_basis`].
    pub fn predict(&self, x: MatRef<'_, f64>) -> Result<Prediction> {
        if self.basis() == Basis::Custom {
            return Err(GpError::BasisRowsRequired {
                columns: self.predictor.p(),
            });
        }
        self.predict_impl(x, None)
    }

    /// Predicts at the rows of X with the user basis rows H* (n*×p).
    pub fn predict_with_basis(&self, x: MatRef<'_, f64>, h: MatRef<'_, f64>) -> Result<Prediction> {
        if h.nrows() != x.nrows() || h.ncols() != self.predictor.p() {
            return Err(GpError::DimensionMismatch {
                what: "shape of test H (rows of X × basis columns)",
                expected: self.predictor.p(),
                actual: h.ncols(),
            });
        }
        self.predict_impl(x, Some(h))
    }

    fn predict_impl(&self, x: MatRef<'_, f64>, h: Option<MatRef<'_, f64>>) -> Result<Prediction> {
        self.check_x(x.nrows(), x.ncols(), |i, j| x[(i, j)])?;
        let n = x.nrows();
        let d = self.dim();
        let p = self.predictor.p();
        let mut rows = vec![0.0; n * d];
        for i in 0..n {
            for j in 0..d {
                rows[i * d + j] = x[(i, j)];
            }
        }
        let mut hrows = Vec::new();
        if let Some(h) = h {
            hrows = vec![0.0; n * p];
            for i in 0..n {
                for k in 0..p {
                    let v = h[(i, k)];
                    if !v.is_finite() {
                        return Err(GpError::NonFiniteBasis {
                            row: i,
                            column: k,
                            value: v,
                        });
                    }
                    hrows[i * p + k] = v;
                }
            }
        }
        Ok(self.predict_rows(&rows, &hrows))
    }

    /// Predicts at row-major points (`x.len() = n*·d`, already validated).
    pub(crate) fn predict_rows(&self, x: &[f64], h: &[f64]) -> Prediction {
        let d = self.dim();
        let p = self.predictor.p();
        let n = x.len() / d;
        let mut mean = vec![0.0; n];
        let mut var_latent = vec![0.0; n];
        mean.par_chunks_mut(BLOCK)
            .zip(var_latent.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(blk, (mc, vc))| {
                let start = blk * BLOCK;
                let end = start + mc.len();
                let hb = if h.is_empty() {
                    &[][..]
                } else {
                    &h[start * p..end * p]
                };
                self.predictor
                    .predict_block(Rows::new(&x[start * d..end * d], d), hb, (mc, vc));
            });
        let var = var_latent
            .iter()
            .enumerate()
            .map(|(i, v)| v + self.predictor.noise_var_at(&x[i * d..(i + 1) * d]))
            .collect();
        Prediction {
            mean,
            var_latent,
            var,
        }
    }

    /// Predicts one point with low latency (no thread pool, one small allocation).
    pub fn predict_point(&self, x: &[f64]) -> Result<PointPrediction> {
        if self.basis() == Basis::Custom {
            return Err(GpError::BasisRowsRequired {
                columns: self.predictor.p(),
            });
        }
        self.predict_point_with_basis(x, &[])
    }

    /// Predicts one point with its user basis row `h` (only for [`Basis::Custom`]).
    pub fn predict_point_with_basis(&self, x: &[f64], h: &[f64]) -> Result<PointPrediction> {
        self.check_x(1, x.len(), |_, j| x[j])?;
        if self.basis() == Basis::Custom && h.len() != self.predictor.p() {
            return Err(GpError::DimensionMismatch {
                what: "length of the test point's basis row",
                expected: self.predictor.p(),
                actual: h.len(),
            });
        }
        let (mut m, mut v) = ([0.0], [0.0]);
        self.predictor
            .predict_block(Rows::new(x, x.len()), h, (&mut m, &mut v));
        Ok(PointPrediction {
            mean: m[0],
            var_latent: v[0],
            var: v[0] + self.predictor.noise_var_at(x),
        })
    }
}
