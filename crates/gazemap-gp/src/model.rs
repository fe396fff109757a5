//! The fitted model [`GpModel`]: prediction (batched and parallel, or one point with low
//! latency), the [`FitReport`], and versioned serialization to JSON and to compact binary
//! (postcard) — as strings and bytes, never files.
//!
//! Every method predicts through the same [`Predictor`] form. With ρ* = ρ(Z, x*) for the
//! model's centres Z (training points for exact, the subset for SoD, inducing points for FITC /
//! VFE) and s = σf²:
//!
//! ```text
//! mean       = h(x*)ᵀβ + ρ*ᵀw
//! v          = L⁻¹ρ*                           (L: the `l` factor)
//! var_latent = s·(1 − |v|² + |L_B⁻¹v|² + |L_A⁻¹(h* − Gᵀv)|²)
//! var        = var_latent + σn²
//! ```
//!
//! where the L_B term is present only for FITC / VFE and the L_A term only for marginalized β.
//! Round-off can make 1 − |v|² + … slightly negative far inside the data; the latent variance
//! is clamped at 0 (never NaN).

use faer::{MatRef, Par};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::Basis;
use crate::error::{GpError, Result};
use crate::kernel::{AnyKernel, Cols, Kernel, KernelKind, to_columns};
use crate::linalg::{self, Rows};
use crate::optim::StopReason;
use crate::params::{BetaMode, Hyperparameters, Method};

/// Version of the serialized model layout written by this build.
pub const FORMAT_VERSION: u32 = 2;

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

/// z with P(|Z| ≤ z) = 1 − α for a standard normal Z.
pub fn interval_z(alpha: f64) -> Result<f64> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(GpError::InvalidParameter {
            name: "alpha".into(),
            value: alpha,
            reason: "must be in (0, 1)",
        });
    }
    // Through the lower tail: 1 − α/2 rounds to 1 for α < 1e-16 (the quantile was NaN then).
    Ok(-normal_quantile(alpha / 2.0))
}

/// Standard normal quantile Φ⁻¹(p), p ∈ (0, 1): Acklam's rational approximation (relative error
/// < 1.2e-9) refined by one Halley step on an accurate Φ (series / continued fraction; std has
/// no `erf`). Accurate to ~1e-12 (tested against SciPy's `norm.ppf`).
pub fn normal_quantile(p: f64) -> f64 {
    if p > 0.5 {
        // 1 − p is exact here (Sterbenz), and the lower tail of Φ is computed accurately.
        return -normal_quantile(1.0 - p);
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let plow = 0.02425;
    let x = if p < plow {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - plow {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step: e = Φ(x) − p.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Standard normal CDF by the Taylor series of erf for |x| < 3 and the continued fraction of
/// the Mills ratio beyond (each accurate to ~1e-14 relative in its range).
fn normal_cdf(x: f64) -> f64 {
    if x.abs() < 3.0 {
        // Φ(x) = ½ + φ(x)·Σ x^(2k+1)/(1·3·…·(2k+1))
        let mut term = x;
        let mut sum = x;
        let x2 = x * x;
        let mut k = 1.0;
        while term.abs() > 1e-17 * sum.abs() {
            term *= x2 / (2.0 * k + 1.0);
            sum += term;
            k += 1.0;
        }
        0.5 + sum * (-x2 / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt()
    } else {
        // Lentz continued fraction for the Mills ratio.
        let t = x.abs();
        let mut f = t;
        for k in (1..200).rev() {
            f = t + k as f64 / f;
        }
        let tail = (-t * t / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt() / f;
        if x > 0.0 { 1.0 - tail } else { tail }
    }
}

/// The prediction state shared by every method (see the module docs for the formulas).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Predictor {
    pub kernel: AnyKernel,
    /// Row-major centres Z (m·d).
    pub centers: Vec<f64>,
    /// The centres dimension-major (for [`Kernel::corr_column`]); see [`Predictor::columns`].
    pub centers_cols: Vec<f64>,
    pub dim: usize,
    pub weights: Vec<f64>,
    pub sigma_f2: f64,
    pub noise_var: f64,
    pub basis: Basis,
    pub beta: Vec<f64>,
    /// m×m lower factor L.
    pub l: Vec<f64>,
    /// m×m lower factor L_B (sparse methods).
    pub l_b: Option<Vec<f64>>,
    /// (G m×p, L_A p×p) for marginal β.
    pub marginal: Option<(Vec<f64>, Vec<f64>)>,
}

impl Predictor {
    /// The dimension-major copy of row-major centres, for `centers_cols`.
    pub fn columns(centers: &[f64], dim: usize) -> Vec<f64> {
        to_columns(centers, dim)
    }
    fn m(&self) -> usize {
        self.weights.len()
    }
    fn p(&self) -> usize {
        self.beta.len()
    }

    /// Predicts a block of points (row-major), sequential inside; `h_custom` is the block's
    /// b×p user basis (row-major) for `Basis::Custom`.
    fn predict_block(&self, x: Rows<'_>, h_custom: &[f64], out: (&mut [f64], &mut [f64])) {
        let m = self.m();
        let p = self.p();
        let b = x.len();
        // ρ: m×b column-major (column t = ρ(Z, x_t)), vectorized over the centres.
        let zc = Cols::new(&self.centers_cols, self.dim);
        let mut v = vec![0.0; m * b];
        for (t, col) in v.chunks_exact_mut(m).enumerate() {
            self.kernel.corr_column(zc, x.row(t), col);
        }
        let (mean, var_latent) = out;
        let mut hrow = vec![0.0; p];
        for t in 0..b {
            let hc = if self.basis == Basis::Custom {
                &h_custom[t * p..(t + 1) * p]
            } else {
                &[][..]
            };
            self.basis.eval_into(x.row(t), hc, &mut hrow);
            mean[t] =
                linalg::dot(&hrow, &self.beta) + linalg::dot(&v[t * m..(t + 1) * m], &self.weights);
        }
        linalg::solve_lower(&self.l, m, &mut v, b, Par::Seq);
        let mut acc: Vec<f64> = (0..b)
            .map(|t| {
                let c = &v[t * m..(t + 1) * m];
                1.0 - linalg::dot(c, c)
            })
            .collect();
        if let Some((g, l_a)) = &self.marginal {
            // R = h* − Gᵀv, then |L_A⁻¹R|².
            let mut r = linalg::at_b(g, &v, m, p, b, Par::Seq);
            for t in 0..b {
                let hc = if self.basis == Basis::Custom {
                    &h_custom[t * p..(t + 1) * p]
                } else {
                    &[][..]
                };
                self.basis.eval_into(x.row(t), hc, &mut hrow);
                for k in 0..p {
                    r[t * p + k] = hrow[k] - r[t * p + k];
                }
            }
            linalg::solve_lower(l_a, p, &mut r, b, Par::Seq);
            for t in 0..b {
                let c = &r[t * p..(t + 1) * p];
                acc[t] += linalg::dot(c, c);
            }
        }
        if let Some(l_b) = &self.l_b {
            linalg::solve_lower(l_b, m, &mut v, b, Par::Seq);
            for t in 0..b {
                let c = &v[t * m..(t + 1) * m];
                acc[t] += linalg::dot(c, c);
            }
        }
        for (vl, a) in var_latent.iter_mut().zip(acc) {
            *vl = (self.sigma_f2 * a).max(0.0);
        }
    }
}

/// Block size of batched prediction.
const BLOCK: usize = 128;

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
        let noise = self.predictor.noise_var;
        let var = var_latent.iter().map(|v| v + noise).collect();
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
            var: v[0] + self.predictor.noise_var,
        })
    }

    /// Serializes to JSON (see [`GpModel::from_json`]). Floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string(&Wire::from(self)).expect("a model always serializes to JSON")
    }

    /// Loads a model from JSON written by [`GpModel::to_json`].
    pub fn from_json(s: &str) -> Result<Self> {
        let w: Wire = serde_json::from_str(s).map_err(|e| GpError::Decode {
            format: "json",
            message: e.to_string(),
        })?;
        w.try_into()
    }

    /// Serializes to the compact binary form: postcard, followed by the CRC-32 (IEEE,
    /// little-endian) of the postcard bytes, so a corrupted file is refused on load.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out =
            postcard::to_stdvec(&Wire::from(self)).expect("a model always serializes to postcard");
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Loads a model from bytes written by [`GpModel::to_bytes`]: the checksum first, then the
    /// fields (every number finite, shapes consistent, factors with a positive diagonal).
    pub fn from_bytes(b: &[u8]) -> Result<Self> {
        let decode = |message: String| GpError::Decode {
            format: "postcard",
            message,
        };
        let (payload, crc) = b
            .split_last_chunk::<4>()
            .ok_or_else(|| decode("truncated: shorter than its checksum".into()))?;
        let (expected, found) = (u32::from_le_bytes(*crc), crc32fast::hash(payload));
        if expected != found {
            return Err(decode(format!(
                "checksum mismatch (stored {expected:08x}, computed {found:08x}): the file is \
                 corrupted or truncated, or was written before checksums (re-fit it)"
            )));
        }
        let w: Wire = postcard::from_bytes(payload).map_err(|e| decode(e.to_string()))?;
        w.try_into()
    }
}

/// Packs the lower triangle of an m×m column-major matrix, column by column.
fn pack_lower(a: &[f64], m: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(m * (m + 1) / 2);
    for j in 0..m {
        out.extend_from_slice(&a[j * m + j..(j + 1) * m]);
    }
    out
}

/// [`unpack_lower`] of a Cholesky factor, whose diagonal must be positive.
fn unpack_factor(p: &[f64], m: usize) -> Result<Vec<f64>> {
    let a = unpack_lower(p, m)?;
    if let Some(j) = (0..m).find(|&j| a[j * m + j].is_nan() || a[j * m + j] <= 0.0) {
        return Err(GpError::Decode {
            format: "model",
            message: format!(
                "the Cholesky factor's diagonal entry {j} is {}, not positive",
                a[j * m + j]
            ),
        });
    }
    Ok(a)
}

fn unpack_lower(p: &[f64], m: usize) -> Result<Vec<f64>> {
    if p.len() != m * (m + 1) / 2 {
        return Err(GpError::Decode {
            format: "model",
            message: format!(
                "packed factor has {} values, expected {}",
                p.len(),
                m * (m + 1) / 2
            ),
        });
    }
    let mut a = vec![0.0; m * m];
    let mut k = 0;
    for j in 0..m {
        let len = m - j;
        a[j * m + j..(j + 1) * m].copy_from_slice(&p[k..k + len]);
        k += len;
    }
    Ok(a)
}

/// Length scales as a number (isotropic) or an array (ARD) in JSON; always a sequence in
/// binary formats (postcard cannot decode self-describing unions).
mod length_scale_serde {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either {
        One(f64),
        Many(Vec<f64>),
    }

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() && v.len() == 1 {
            v[0].serialize(s)
        } else {
            v.serialize(s)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        if d.is_human_readable() {
            Ok(match Either::deserialize(d)? {
                Either::One(x) => vec![x],
                Either::Many(v) => v,
            })
        } else {
            Vec::deserialize(d)
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireHyper {
    sigma_f: f64,
    #[serde(with = "length_scale_serde")]
    length_scale: Vec<f64>,
    sigma_n: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WirePredictor {
    dim: usize,
    /// Row-major centres.
    centers: Vec<f64>,
    weights: Vec<f64>,
    /// Packed lower triangle of L.
    l: Vec<f64>,
    l_b: Option<Vec<f64>>,
    marginal_g: Option<Vec<f64>>,
    marginal_l_a: Option<Vec<f64>>,
}

/// The serialized layout (format version 2: version 1 had no warm-start fields in the report).
/// Unknown keys are errors (usually typos), as in gazemap's other JSON files.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Wire {
    format_version: u32,
    method: Method,
    basis: Basis,
    kernel: KernelKind,
    beta_mode: BetaMode,
    n_train: usize,
    hyperparameters: WireHyper,
    beta: Vec<f64>,
    log_marginal_likelihood: f64,
    fit: FitReport,
    predictor: WirePredictor,
}

impl From<&GpModel> for Wire {
    fn from(m: &GpModel) -> Self {
        let pr = &m.predictor;
        let c = pr.m();
        Wire {
            format_version: FORMAT_VERSION,
            method: m.method,
            basis: pr.basis,
            kernel: pr.kernel.kind(),
            beta_mode: m.beta_mode,
            n_train: m.n_train,
            hyperparameters: WireHyper {
                sigma_f: m.hyper.sigma_f,
                length_scale: m.hyper.length_scale.clone(),
                sigma_n: m.hyper.sigma_n,
            },
            beta: pr.beta.clone(),
            log_marginal_likelihood: m.lml,
            fit: m.report.clone(),
            predictor: WirePredictor {
                dim: pr.dim,
                centers: pr.centers.clone(),
                weights: pr.weights.clone(),
                l: pack_lower(&pr.l, c),
                l_b: pr.l_b.as_ref().map(|l| pack_lower(l, c)),
                marginal_g: pr.marginal.as_ref().map(|(g, _)| g.clone()),
                marginal_l_a: pr.marginal.as_ref().map(|(_, l)| l.clone()),
            },
        }
    }
}

impl TryFrom<Wire> for GpModel {
    type Error = GpError;
    fn try_from(w: Wire) -> Result<Self> {
        if w.format_version != FORMAT_VERSION {
            return Err(GpError::FormatVersion {
                found: w.format_version,
                supported: FORMAT_VERSION,
            });
        }
        let hyper = Hyperparameters {
            sigma_f: w.hyperparameters.sigma_f,
            length_scale: w.hyperparameters.length_scale,
            sigma_n: w.hyperparameters.sigma_n,
        };
        hyper.check(true)?;
        let kernel = AnyKernel::new(w.kernel, &hyper.length_scale)?;
        let wp = w.predictor;
        let m = wp.weights.len();
        let p = w.beta.len();
        if m == 0 {
            return Err(GpError::Decode {
                format: "model",
                message: "the model has no centres".into(),
            });
        }
        if wp.dim == 0 || wp.centers.len() != m * wp.dim {
            return Err(GpError::Decode {
                format: "model",
                message: "centres do not match weights and dimension".into(),
            });
        }
        if w.kernel == KernelKind::ArdSquaredExponential && hyper.length_scale.len() != wp.dim {
            return Err(GpError::Decode {
                format: "model",
                message: "ARD length scales do not match the dimension".into(),
            });
        }
        let marginal = match (wp.marginal_g, wp.marginal_l_a) {
            (Some(g), Some(l_a)) if g.len() == m * p && l_a.len() == p * p => Some((g, l_a)),
            (None, None) => None,
            _ => {
                return Err(GpError::Decode {
                    format: "model",
                    message: "inconsistent marginal-beta factors".into(),
                });
            }
        };
        // Every stored number must be finite, and the triangular factors' diagonals positive:
        // a corrupted value would otherwise predict nonsense without a word.
        let fields: [(&str, &[f64]); 5] = [
            ("centres", &wp.centers),
            ("weights", &wp.weights),
            ("beta", &w.beta),
            ("factor", &wp.l),
            ("basis factor", wp.l_b.as_deref().unwrap_or(&[])),
        ];
        for (name, values) in fields {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(GpError::Decode {
                    format: "model",
                    message: format!("{name}[{i}] = {} is not a finite number", values[i]),
                });
            }
        }
        if let Some((g, l_a)) = &marginal
            && g.iter().chain(l_a).any(|v| !v.is_finite())
        {
            return Err(GpError::Decode {
                format: "model",
                message: "the marginal-beta factors hold a non-finite number".into(),
            });
        }
        let expected_p = w.basis.n_functions(wp.dim, p);
        if expected_p != p {
            return Err(GpError::Decode {
                format: "model",
                message: format!(
                    "basis {:?} needs {expected_p} coefficients, found {p}",
                    w.basis
                ),
            });
        }
        let predictor = Predictor {
            kernel,
            centers_cols: Predictor::columns(&wp.centers, wp.dim),
            centers: wp.centers,
            dim: wp.dim,
            weights: wp.weights,
            sigma_f2: hyper.sigma_f * hyper.sigma_f,
            noise_var: hyper.sigma_n * hyper.sigma_n,
            basis: w.basis,
            beta: w.beta,
            l: unpack_factor(&wp.l, m)?,
            l_b: wp.l_b.map(|l| unpack_factor(&l, m)).transpose()?,
            marginal,
        };
        Ok(GpModel {
            method: w.method,
            beta_mode: w.beta_mode,
            hyper,
            lml: w.log_marginal_likelihood,
            n_train: w.n_train,
            report: w.fit,
            predictor,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned standard normal quantiles (scipy.stats.norm.ppf, SciPy 1.17).
    #[test]
    fn normal_quantile_matches_scipy() {
        for (p, z) in [
            (0.975, 1.959963984540054),
            (0.5, 0.0),
            (0.995, 2.5758293035489004),
            (0.01, -2.3263478740408408),
            (0.999999, 4.753424308817087),
        ] {
            let q = normal_quantile(p);
            assert!(
                (q - z).abs() <= 1e-12 * z.abs().max(1.0),
                "p={p}: {q} vs {z}"
            );
        }
    }

    /// Regression, issue 17 defect 6: `gpr predict --alpha 1e-17` wrote NaN bounds, because
    /// 1 − α/2 rounds to 1. Pinned: `scipy.stats.norm.isf(p)`, SciPy 1.17.1.
    #[test]
    fn interval_z_is_accurate_in_the_far_tails() {
        for (alpha, z) in [
            (1e-17, 8.573944076720883),
            (2e-300, 37.0470962993612),
            (2e-10, 6.361340902404056),
        ] {
            let q = interval_z(alpha).unwrap();
            assert!((q - z).abs() <= 1e-11 * z, "alpha={alpha}: {q} vs {z}");
        }
    }

    #[test]
    fn pack_roundtrip() {
        let a = vec![1.0, 2.0, 3.0, 0.0, 4.0, 5.0, 0.0, 0.0, 6.0];
        assert_eq!(unpack_lower(&pack_lower(&a, 3), 3).unwrap(), a);
    }
}
