//! Sparse approximations with m inducing points Z: FITC (Snelson & Ghahramani 2006) and VFE
//! (Titsias 2009), their (approximate) log marginal likelihoods with analytic gradients, the
//! inducing-point choice (seeded k-means++ and Lloyd, or given), and fitting.
//!
//! **Memory.** The n×m cross-correlation is never stored: the data are streamed in row blocks
//! that accumulate the m×m sufficient statistics (forward pass) and contract the gradient
//! weights (backward pass). Memory is O(m² + block·m), time O(n·m²) per evaluation.
//!
//! **Formulas** (unit amplitude, as in [`crate::exact`]; K_m = R_mm + jitter, Q = R_nm K_m⁻¹ R_mn):
//!
//! ```text
//! C̃ = Q + Λ,   Λ = λI (VFE)   or   Λᵢ = λ + 1 − Qᵢᵢ (FITC)
//! Φ = R_mn Λ⁻¹ R_nm,  B = K_m + Φ,  B̂ = I + L_m⁻¹ Φ L_m⁻ᵀ = L_B L_Bᵀ
//! ln|C̃| = ln|B̂| + Σ ln Λᵢ,   uᵀC̃⁻¹v = uᵀΛ⁻¹v − (R_mnΛ⁻¹u)ᵀ B⁻¹ (R_mnΛ⁻¹v)
//! VFE bound: L_VFE = ln N(y | Hβ, s·C̃) − Σᵢ(1 − Qᵢᵢ)/(2λ)
//! ```
//!
//! β is plugged in by GLS with C̃, or marginalized (then −½ ln|HᵀC̃⁻¹H| joins L and the
//! exponent of s is n − p, as in [`crate::exact`]). With α = C̃⁻¹r, γ = B⁻¹R_mnΛ⁻¹r and
//! w = K_m⁻¹R_mnα, the gradient is a contraction of ∂R_nm with G_nm and of ∂R_mm with G_mm,
//! where G_nm = α wᵀ/s − Λ⁻¹R_nmB⁻¹ + diag(c) R_nm K_m⁻¹ and
//! G_mm = −wwᵀ/(2s) + ½(K_m⁻¹ − B⁻¹) − ½ Σᵢ cᵢ WᵢWᵢᵀ (Wᵢ = K_m⁻¹R_mn,ᵢ),
//! with cᵢ = 1/λ for VFE (from the trace term) and cᵢ = dᵢ − αᵢ²/s for FITC
//! (dᵢ = (C̃⁻¹)ᵢᵢ, from ∂Λᵢ = −∂Qᵢᵢ). Marginal β adds the same terms for each column tₖ of
//! T = C̃⁻¹H L_A⁻ᵀ (L_A L_Aᵀ = HᵀC̃⁻¹H) with weight 1 instead of 1/s. The 1/s part and the rest
//! are contracted separately, so one pass gives ∂L/∂θ = A/s + B for every s (σf² profiled).
//! Kernels must have unit diagonal (all built-ins do).
//!
//! **Round-off.** q = rᵀC̃⁻¹r is re-evaluated in the backward pass as
//! min_u ‖r − R_nm u‖²_Λ⁻¹ + uᵀK_m u at u = γ: stationary in γ, so the errors of γ (B is often
//! ill-conditioned) enter only to second order; the Woodbury difference S − ΞᵀΞ cancels two
//! numbers ~50× larger than q and made the objective noisy at 1e-8 relative, which stalled line
//! searches. tr(K_m⁻¹Φ) comes from the triangular solves, not from an explicit inverse.

use faer::linalg::matmul::triangular::BlockStructure;
use faer::{Accum, Par};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::data::TrainingData;
use crate::error::{GpError, Result};
use crate::exact::CoreEval;
use crate::fit::{
    Chosen, Evaluator, choose_hyperparameters, finish_report, make_kernel, warm_start_subset,
};
use crate::kernel::{AnyKernel, Cols, Kernel, sq_dist_column, to_columns};
use crate::linalg::{self, Rows, view, view_mut};
use crate::model::{GpModel, Predictor};
use crate::observer::{FitEvent, FitObserver};
use crate::params::{BetaMode, GpParams, Inducing, Method};

/// Rows per streamed block.
const BLOCK: usize = 256;
/// The data are split into this many contiguous chunks, reduced in order: the sums do not
/// depend on the number of threads.
const CHUNKS: usize = 16;

/// Points per parallel task of the k-means scans.
const KMEANS_CHUNK: usize = 4096;

/// Seeded k-means++ seeding followed by `iters` Lloyd iterations; returns m row-major centres.
/// The distance scans run over points in the vectorized column layout; ties go to the lower
/// centre index.
///
/// Returns no centres when there are no points, no dimensions or `m = 0`.
pub fn kmeans_pp(x: &[f64], dim: usize, m: usize, iters: usize, seed: u64) -> Vec<f64> {
    let n = x.len().checked_div(dim).unwrap_or(0);
    let m = m.min(n);
    if m == 0 {
        return Vec::new();
    }
    let rows = Rows::new(x, dim);
    let xt = to_columns(x, dim);
    let xc = Cols::new(&xt, dim);
    let chunks: Vec<(usize, usize)> = (0..n)
        .step_by(KMEANS_CHUNK)
        .map(|s| (s, KMEANS_CHUNK.min(n - s)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centers: Vec<f64> = Vec::with_capacity(m * dim);
    let first = rng.random_range(0..n);
    centers.extend_from_slice(rows.row(first));
    let mut d2 = vec![0.0; n];
    d2.par_chunks_mut(KMEANS_CHUNK)
        .zip(&chunks)
        .for_each(|(d, &(s, len))| sq_dist_column(xc.range(s, len), rows.row(first), d));
    while centers.len() < m * dim {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let mut t = rng.random::<f64>() * total;
            let mut idx = n - 1;
            for (i, &v) in d2.iter().enumerate() {
                if t < v {
                    idx = i;
                    break;
                }
                t -= v;
            }
            idx
        } else {
            rng.random_range(0..n)
        };
        let c = rows.row(pick).to_vec();
        d2.par_chunks_mut(KMEANS_CHUNK)
            .zip(&chunks)
            .for_each(|(d, &(s, len))| {
                let mut buf = vec![0.0; len];
                sq_dist_column(xc.range(s, len), &c, &mut buf);
                for (v, b) in d.iter_mut().zip(&buf) {
                    *v = v.min(*b);
                }
            });
        centers.extend_from_slice(&c);
    }
    for _ in 0..iters {
        let mut assign = vec![0usize; n];
        assign
            .par_chunks_mut(KMEANS_CHUNK)
            .zip(&chunks)
            .for_each(|(a, &(s, len))| {
                let mut best = vec![f64::INFINITY; len];
                let mut buf = vec![0.0; len];
                for k in 0..m {
                    sq_dist_column(xc.range(s, len), &centers[k * dim..(k + 1) * dim], &mut buf);
                    for ((b, ak), &v) in best.iter_mut().zip(a.iter_mut()).zip(&buf) {
                        if v < *b {
                            *b = v;
                            *ak = k;
                        }
                    }
                }
            });
        let mut sums = vec![0.0; m * dim];
        let mut counts = vec![0usize; m];
        for (i, &k) in assign.iter().enumerate() {
            counts[k] += 1;
            for (s, v) in sums[k * dim..(k + 1) * dim].iter_mut().zip(rows.row(i)) {
                *s += v;
            }
        }
        for k in 0..m {
            if counts[k] > 0 {
                for j in 0..dim {
                    centers[k * dim + j] = sums[k * dim + j] / counts[k] as f64;
                }
            }
        }
    }
    centers
}

/// A sparse problem: data, design, inducing points.
pub(crate) struct SparseProblem<'a> {
    pub x: Rows<'a>,
    /// The same points dimension-major (for the vectorized kernel columns).
    pub xc: Cols<'a>,
    pub y: &'a [f64],
    /// n×p column-major.
    pub h: &'a [f64],
    pub p: usize,
    pub z: Rows<'a>,
    pub fitc: bool,
    /// Plug-in or marginal β (marginal only matters with a basis).
    pub beta_mode: BetaMode,
}

/// m×m column-major symmetric inverse from a factor.
fn inv(l: &[f64], m: usize) -> Vec<f64> {
    linalg::inverse_from_factor(l, m, Par::Seq)
}

/// dst (r×c) (+)= αᵀ-free product `a (r×k) · b (k×c)` with optional transposes, sequential.
#[allow(clippy::too_many_arguments)]
fn gemm(
    dst: &mut [f64],
    accum: Accum,
    a: &[f64],
    a_rows: usize,
    a_cols: usize,
    ta: bool,
    b: &[f64],
    b_rows: usize,
    b_cols: usize,
    tb: bool,
    alpha: f64,
) {
    let av = view(a, a_rows, a_cols);
    let bv = view(b, b_rows, b_cols);
    let av = if ta { av.transpose() } else { av };
    let bv = if tb { bv.transpose() } else { bv };
    if av.nrows() == 0 || bv.ncols() == 0 {
        return;
    }
    faer::linalg::matmul::matmul(
        view_mut(dst, av.nrows(), bv.ncols()),
        accum,
        av,
        bv,
        alpha,
        Par::Seq,
    );
}

/// What a sparse model predicts from: L_m, L_B and the weights γ.
pub(crate) struct SparseFactors {
    l_m: Vec<f64>,
    l_b: Vec<f64>,
    gamma: Vec<f64>,
    /// (G m×p, L_A p×p) for marginal β.
    marginal: Option<(Vec<f64>, Vec<f64>)>,
}

/// Forward statistics of one chunk.
struct Forward {
    phi: Vec<f64>,
    psi: Vec<f64>,
    s: Vec<f64>,
    sum_log_lambda: f64,
}

impl<'a> SparseProblem<'a> {
    /// The problem of `data` for `params`: its design `h` (n×p), its points dimension-major
    /// in `xt` ([`to_columns`]) and the inducing points `z` (row-major).
    fn new(
        params: &GpParams,
        data: &'a TrainingData,
        xt: &'a [f64],
        h: &'a [f64],
        p: usize,
        z: &'a [f64],
    ) -> Self {
        SparseProblem {
            x: data.rows(),
            xc: Cols::new(xt, data.dim()),
            y: data.y(),
            h,
            p,
            z: Rows::new(z, data.dim()),
            fitc: params.method == Method::Fitc,
            beta_mode: params.beta,
        }
    }

    fn n(&self) -> usize {
        self.x.len()
    }
    fn m(&self) -> usize {
        self.z.len()
    }

    /// R_blk (b×m, column-major) for rows `start..start+b`.
    fn block_corr<K: Kernel>(&self, kernel: &K, start: usize, b: usize, out: &mut [f64]) {
        let xb = self.xc.range(start, b);
        for (j, col) in out[..b * self.m()].chunks_exact_mut(b).enumerate() {
            kernel.corr_column(xb, self.z.row(j), col);
        }
    }

    /// R_blk and ∂R_blk/∂ηₖ (`dr[(k·m + j)·b + i]`) for rows `start..start+b`.
    fn block_corr_grad<K: Kernel>(
        &self,
        kernel: &K,
        start: usize,
        b: usize,
        out: &mut [f64],
        dr: &mut [f64],
        tmp: &mut [f64],
    ) {
        let m = self.m();
        let np = kernel.n_params();
        let xb = self.xc.range(start, b);
        for (j, col) in out[..b * m].chunks_exact_mut(b).enumerate() {
            kernel.corr_grad_column(xb, self.z.row(j), col, &mut tmp[..np * b]);
            for k in 0..np {
                dr[(k * m + j) * b..(k * m + j + 1) * b].copy_from_slice(&tmp[k * b..(k + 1) * b]);
            }
        }
    }

    /// Λᵢ for a block given R_blk: λ (VFE) or λ + 1 − ‖L_m⁻¹R_i‖² (FITC).
    fn block_lambda(&self, lambda: f64, l_m: &[f64], r_blk: &[f64], b: usize, out: &mut [f64]) {
        if !self.fitc {
            out.fill(lambda);
            return;
        }
        let m = self.m();
        let mut v = r_blk.to_vec();
        // rows of R_blk are the columns of R_blkᵀ (m×b): solve L_m Vᵀ = R_blkᵀ.
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            view(l_m, m, m),
            view_mut(&mut v, b, m).transpose_mut(),
            Par::Seq,
        );
        for i in 0..b {
            let q: f64 = (0..m).map(|j| v[j * b + i] * v[j * b + i]).sum();
            // Qᵢᵢ ≤ 1 up to round-off; keep Λᵢ ≥ λ.
            out[i] = lambda + (1.0 - q).max(0.0);
        }
    }

    /// Chunk ranges.
    fn chunks(&self) -> Vec<(usize, usize)> {
        let n = self.n();
        let per = n.div_ceil(CHUNKS).max(1);
        (0..n).step_by(per).map(|s| (s, (s + per).min(n))).collect()
    }

    /// [H y] row values for row i into `out` (p+1).
    fn hy_row(&self, i: usize, out: &mut [f64]) {
        let n = self.n();
        for (k, o) in out[..self.p].iter_mut().enumerate() {
            *o = self.h[k * n + i];
        }
        out[self.p] = self.y[i];
    }

    fn forward<K: Kernel>(&self, kernel: &K, lambda: f64, l_m: &[f64]) -> Forward {
        let m = self.m();
        let q = self.p + 1;
        let parts: Vec<Forward> = self
            .chunks()
            .into_par_iter()
            .map(|(lo, hi)| {
                let mut f = Forward {
                    phi: vec![0.0; m * m],
                    psi: vec![0.0; m * q],
                    s: vec![0.0; q * q],
                    sum_log_lambda: 0.0,
                };
                let mut r = vec![0.0; BLOCK * m];
                let mut rs = vec![0.0; BLOCK * m];
                let mut lam = vec![0.0; BLOCK];
                let mut hy = vec![0.0; BLOCK * q];
                let mut hys = vec![0.0; BLOCK * q];
                let mut row = vec![0.0; q];
                let mut start = lo;
                while start < hi {
                    let b = BLOCK.min(hi - start);
                    let (r, rs, lam) = (&mut r[..b * m], &mut rs[..b * m], &mut lam[..b]);
                    let (hy, hys) = (&mut hy[..b * q], &mut hys[..b * q]);
                    self.block_corr(kernel, start, b, r);
                    self.block_lambda(lambda, l_m, r, b, lam);
                    for i in 0..b {
                        self.hy_row(start + i, &mut row);
                        for k in 0..q {
                            hy[k * b + i] = row[k];
                            hys[k * b + i] = row[k] / lam[i];
                        }
                        f.sum_log_lambda += lam[i].ln();
                    }
                    for j in 0..m {
                        for i in 0..b {
                            rs[j * b + i] = r[j * b + i] / lam[i];
                        }
                    }
                    // Φ is symmetric: accumulate its lower triangle only (half the flops).
                    faer::linalg::matmul::triangular::matmul(
                        view_mut(&mut f.phi, m, m),
                        BlockStructure::TriangularLower,
                        Accum::Add,
                        view(r, b, m).transpose(),
                        BlockStructure::Rectangular,
                        view(rs, b, m),
                        BlockStructure::Rectangular,
                        1.0,
                        Par::Seq,
                    );
                    gemm(&mut f.psi, Accum::Add, r, b, m, true, hys, b, q, false, 1.0);
                    gemm(&mut f.s, Accum::Add, hy, b, q, true, hys, b, q, false, 1.0);
                    start += b;
                }
                f
            })
            .collect();
        let mut tot = Forward {
            phi: vec![0.0; m * m],
            psi: vec![0.0; m * q],
            s: vec![0.0; q * q],
            sum_log_lambda: 0.0,
        };
        for f in parts {
            for (a, b) in tot.phi.iter_mut().zip(&f.phi) {
                *a += b;
            }
            for (a, b) in tot.psi.iter_mut().zip(&f.psi) {
                *a += b;
            }
            for (a, b) in tot.s.iter_mut().zip(&f.s) {
                *a += b;
            }
            tot.sum_log_lambda += f.sum_log_lambda;
        }
        linalg::symmetrize_from_lower(&mut tot.phi, m);
        tot
    }

    /// Evaluates the likelihood pieces (and, with `factors`, the predictor parts
    /// (L_m, L_B, γ)).
    pub fn eval<K: Kernel>(
        &self,
        kernel: &K,
        lambda: f64,
        grad: bool,
        factors: bool,
    ) -> Result<(CoreEval, Option<SparseFactors>)> {
        let n = self.n();
        let m = self.m();
        let p = self.p;
        let q = p + 1;
        let (l_m, jitter) = linalg::cholesky_with_jitter(m, 1.0, Par::Seq, |a, jit| {
            linalg::gram_lower(kernel, self.z, a);
            for i in 0..m {
                a[i * m + i] += jit;
            }
        })?;
        let mut l_m = l_m;
        linalg::zero_upper(&mut l_m, m);
        let fw = self.forward(kernel, lambda, &l_m);
        // B̂ = I + L_m⁻¹ Φ L_m⁻ᵀ
        let mut bh = fw.phi.clone();
        linalg::solve_lower(&l_m, m, &mut bh, m, Par::Seq);
        let mut bh_t = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                bh_t[j * m + i] = bh[i * m + j];
            }
        }
        linalg::solve_lower(&l_m, m, &mut bh_t, m, Par::Seq);
        // tr(K_m⁻¹Φ) = tr(L_m⁻¹ΦL_m⁻ᵀ), from the triangular solves rather than an explicit
        // inverse of the (often ill-conditioned) K_m.
        let tr_km_phi: f64 = (0..m).map(|i| bh_t[i * m + i]).sum();
        for i in 0..m {
            bh_t[i * m + i] += 1.0;
        }
        let mut l_b = bh_t;
        linalg::cholesky_in_place(&mut l_b, m, Par::Seq).map_err(|minor| {
            GpError::NotPositiveDefinite {
                minor,
                size: m,
                jitter,
            }
        })?;
        linalg::zero_upper(&mut l_b, m);
        // Ξ = L_B⁻¹ L_m⁻¹ Ψ; M = S − ΞᵀΞ = [H y]ᵀ C̃⁻¹ [H y].
        let mut xi = fw.psi.clone();
        linalg::solve_lower(&l_m, m, &mut xi, q, Par::Seq);
        linalg::solve_lower(&l_b, m, &mut xi, q, Par::Seq);
        let mut mm = fw.s.clone();
        gemm(&mut mm, Accum::Add, &xi, m, q, true, &xi, m, q, false, -1.0);
        let at = |i: usize, j: usize| mm[j * q + i];
        let (beta, l_a, half_logdet_a) = if p > 0 {
            let a0: Vec<f64> = (0..p * p).map(|k| at(k % p, k / p)).collect();
            let a = linalg::cholesky_basis(&a0, p)?;
            let mut beta: Vec<f64> = (0..p).map(|k| at(k, p)).collect();
            linalg::solve_lower(&a, p, &mut beta, 1, Par::Seq);
            linalg::solve_lower_t(&a, p, &mut beta, 1, Par::Seq);
            let hld = linalg::half_logdet(&a, p);
            (beta, a, hld)
        } else {
            (Vec::new(), Vec::new(), 0.0)
        };
        let qv = at(p, p) - (0..p).map(|k| beta[k] * at(k, p)).sum::<f64>();
        let half_logdet_c = linalg::half_logdet(&l_b, m) + 0.5 * fw.sum_log_lambda;
        // ψ_r = Ψ_y − Ψ_H β; γ = B⁻¹ ψ_r = L_m⁻ᵀ L_B⁻ᵀ L_B⁻¹ L_m⁻¹ ψ_r.
        let psi_r: Vec<f64> = (0..m)
            .map(|j| fw.psi[p * m + j] - (0..p).map(|k| fw.psi[k * m + j] * beta[k]).sum::<f64>())
            .collect();
        let mut gamma = psi_r.clone();
        linalg::solve_lower(&l_m, m, &mut gamma, 1, Par::Seq);
        linalg::solve_lower(&l_b, m, &mut gamma, 1, Par::Seq);
        linalg::solve_lower_t(&l_b, m, &mut gamma, 1, Par::Seq);
        linalg::solve_lower_t(&l_m, m, &mut gamma, 1, Par::Seq);
        let km_inv = inv(&l_m, m);
        // VFE trace term P = (n − tr(K_m⁻¹ R_mn R_nm))/(2λ) = (n − λ tr(K_m⁻¹Φ))/(2λ).
        let penalty = if self.fitc {
            0.0
        } else {
            (n as f64 - lambda * tr_km_phi) / (2.0 * lambda)
        };
        if !qv.is_finite() || !half_logdet_c.is_finite() || qv <= 0.0 {
            return Err(GpError::NonFiniteObjective {
                theta: kernel.log_params(),
            });
        }
        // Marginal β: Γ_H = B⁻¹Ψ_H and M₁ = R_mnC̃⁻¹H = Ψ_H − ΦΓ_H (m×p).
        let marginal = self.beta_mode == BetaMode::Marginal && p > 0;
        let (gamma_h, m1) = if marginal {
            let mut gh = fw.psi[..p * m].to_vec();
            linalg::solve_lower(&l_m, m, &mut gh, p, Par::Seq);
            linalg::solve_lower(&l_b, m, &mut gh, p, Par::Seq);
            linalg::solve_lower_t(&l_b, m, &mut gh, p, Par::Seq);
            linalg::solve_lower_t(&l_m, m, &mut gh, p, Par::Seq);
            let mut m1 = fw.psi[..p * m].to_vec();
            gemm(
                &mut m1,
                Accum::Add,
                &fw.phi,
                m,
                m,
                false,
                &gh,
                m,
                p,
                false,
                -1.0,
            );
            (gh, m1)
        } else {
            (Vec::new(), Vec::new())
        };
        let mut core = CoreEval {
            n,
            p,
            beta_mode: if marginal {
                BetaMode::Marginal
            } else {
                BetaMode::Plugin
            },
            q: qv,
            half_logdet_c,
            half_logdet_a,
            beta,
            jitter,
            grad_a: Vec::new(),
            grad_b: Vec::new(),
            penalty,
            factors: None,
        };
        if grad {
            let g = self.gradient(&Backward {
                kernel,
                lambda,
                l_m: &l_m,
                l_b: &l_b,
                km_inv: &km_inv,
                fw: &fw,
                beta: &core.beta,
                gamma: &gamma,
                psi_r: &psi_r,
                penalty,
                marginal: marginal.then_some((&gamma_h[..], &m1[..], &l_a[..])),
            });
            // ∂L/∂θ = A/s + B, stored as ½(a/s − b) with a = 2A, b = −2B.
            core.grad_a = g.a.iter().map(|v| 2.0 * v).collect();
            core.grad_b = g.b.iter().map(|v| -2.0 * v).collect();
            // q = rᵀC̃⁻¹r = min_u ‖r − R_nm u‖²_Λ⁻¹ + uᵀK_m u, attained at u = γ: evaluated there,
            // errors in γ (from the ill-conditioned B) enter only to second order, unlike the
            // Woodbury difference S − ΞᵀΞ of two large numbers.
            let mut lt_gamma = gamma.clone();
            gemm(
                &mut lt_gamma,
                Accum::Replace,
                &l_m,
                m,
                m,
                true,
                &gamma,
                m,
                1,
                false,
                1.0,
            );
            let q_stationary = g.sum_lam_alpha2 + linalg::dot(&lt_gamma, &lt_gamma);
            if q_stationary.is_finite() && q_stationary > 0.0 {
                core.q = q_stationary;
            }
        }
        let fac = factors.then(|| SparseFactors {
            marginal: marginal.then(|| {
                // G = L_m⁻¹ R_mn C̃⁻¹ H, so that h* − HᵀC̃⁻¹Q_n* = h* − Gᵀ L_m⁻¹ρ*.
                let mut g = m1.clone();
                linalg::solve_lower(&l_m, m, &mut g, p, Par::Seq);
                (g, l_a.clone())
            }),
            l_m,
            l_b,
            gamma,
        });
        Ok((core, fac))
    }

    /// The gradient of L = −q/(2s) − … − P as ∂L/∂θ = A/s + B over (η…, ln λ), and
    /// Σ Λᵢαᵢ² (see [`SparseProblem::eval`]). Each "½uᵀ∂C̃u" term (u = α with weight 1/s; for
    /// marginal β the columns tₖ of T = C̃⁻¹H L_A⁻ᵀ with weight 1, from −½ ln|HᵀC̃⁻¹H|)
    /// contributes u wᵤᵀ to G_nm and −wᵤwᵤᵀ/2 to G_mm (wᵤ = K_m⁻¹R_mn u), and for FITC −uᵢ² to cᵢ.
    fn gradient<K: Kernel>(&self, bw: &Backward<'_, K>) -> Gradient {
        let Backward {
            kernel,
            lambda,
            l_m,
            l_b,
            km_inv,
            fw,
            beta,
            gamma,
            psi_r,
            penalty,
            marginal,
        } = *bw;
        let n = self.n();
        let m = self.m();
        let p = self.p;
        let np = kernel.n_params();
        let pm = if marginal.is_some() { p } else { 0 };
        // B⁻¹ = L_m⁻ᵀ B̂⁻¹ L_m⁻¹
        let mut b_inv = inv(l_b, m);
        // tr(B⁻¹K_m) = tr(B̂⁻¹) with the K_m of the factorization (jitter included).
        let tr_bhat_inv: f64 = (0..m).map(|i| b_inv[i * m + i]).sum();
        linalg::solve_lower_t(l_m, m, &mut b_inv, m, Par::Seq);
        let mut t = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                t[j * m + i] = b_inv[i * m + j];
            }
        }
        linalg::solve_lower_t(l_m, m, &mut t, m, Par::Seq);
        let b_inv = t;
        // w = K_m⁻¹ (ψ_r − Φγ)
        let mut rm_alpha = psi_r.to_vec();
        gemm(
            &mut rm_alpha,
            Accum::Add,
            &fw.phi,
            m,
            m,
            false,
            gamma,
            m,
            1,
            false,
            -1.0,
        );
        let mut w = vec![0.0; m];
        gemm(
            &mut w,
            Accum::Replace,
            km_inv,
            m,
            m,
            false,
            &rm_alpha,
            m,
            1,
            false,
            1.0,
        );
        // W_T = K_m⁻¹ M₁ L_A⁻ᵀ (m×p), the wᵤ of the columns of T.
        let w_t = marginal.map(|(_, m1, l_a)| {
            let mut wt = vec![0.0; m * p];
            gemm(
                &mut wt,
                Accum::Replace,
                km_inv,
                m,
                m,
                false,
                m1,
                m,
                p,
                false,
                1.0,
            );
            right_solve_lower_t(l_a, p, &mut wt, m);
            wt
        });
        // VFE: G_nm = α wᵀ/s + R_blk T with T = (K_m⁻¹ − B⁻¹)/λ.
        let t_vfe: Vec<f64> = km_inv
            .iter()
            .zip(&b_inv)
            .map(|(a, b)| (a - b) / lambda)
            .collect();

        struct Back {
            a: Vec<f64>,
            b: Vec<f64>,
            sum_alpha2: f64,
            sum_lam_alpha2: f64,
            sum_t2: f64,
            sum_d: f64,
            /// Σ cᵢ WᵢWᵢᵀ split into its 1/s part and the rest (FITC only).
            wcw_a: Vec<f64>,
            wcw_b: Vec<f64>,
        }
        let parts: Vec<Back> = self
            .chunks()
            .into_par_iter()
            .map(|(lo, hi)| {
                let fitc_mm = if self.fitc { m * m } else { 0 };
                let mut bk = Back {
                    a: vec![0.0; np],
                    b: vec![0.0; np],
                    sum_alpha2: 0.0,
                    sum_lam_alpha2: 0.0,
                    sum_t2: 0.0,
                    sum_d: 0.0,
                    wcw_a: vec![0.0; fitc_mm],
                    wcw_b: vec![0.0; fitc_mm],
                };
                let mut r = vec![0.0; BLOCK * m];
                let mut dr = vec![0.0; BLOCK * m * np];
                let mut ga = vec![0.0; BLOCK * m];
                let mut gb = vec![0.0; BLOCK * m];
                let mut wb = vec![0.0; BLOCK * m];
                let mut cw = vec![0.0; BLOCK * m];
                let mut lam = vec![0.0; BLOCK];
                let mut alpha = vec![0.0; BLOCK];
                let mut rg = vec![0.0; BLOCK];
                let mut tt = vec![0.0; BLOCK * pm];
                let mut gtmp = vec![0.0; BLOCK * np];
                let mut start = lo;
                while start < hi {
                    let b = BLOCK.min(hi - start);
                    let (r, ga, gb, wb) = (
                        &mut r[..b * m],
                        &mut ga[..b * m],
                        &mut gb[..b * m],
                        &mut wb[..b * m],
                    );
                    let (dr, tt, rg) = (&mut dr[..b * m * np], &mut tt[..b * pm], &mut rg[..b]);
                    self.block_corr_grad(kernel, start, b, r, dr, &mut gtmp);
                    self.block_lambda(lambda, l_m, r, b, &mut lam[..b]);
                    // α_i = (r_i − R_i γ)/Λ_i
                    gemm(rg, Accum::Replace, r, b, m, false, gamma, m, 1, false, 1.0);
                    for i in 0..b {
                        let row = start + i;
                        let mut res = self.y[row];
                        for (k, bk) in beta.iter().enumerate() {
                            res -= self.h[k * n + row] * bk;
                        }
                        alpha[i] = (res - rg[i]) / lam[i];
                        bk.sum_alpha2 += alpha[i] * alpha[i];
                        bk.sum_lam_alpha2 += lam[i] * alpha[i] * alpha[i];
                    }
                    // T rows: tᵢ = L_A⁻¹ (C̃⁻¹H)ᵢᵀ, (C̃⁻¹H)ᵢ = (hᵢ − RᵢΓ_H)/Λᵢ.
                    if let Some((gamma_h, _, l_a)) = marginal {
                        for k in 0..p {
                            for i in 0..b {
                                tt[k * b + i] = self.h[k * n + start + i];
                            }
                        }
                        gemm(tt, Accum::Add, r, b, m, false, gamma_h, m, p, false, -1.0);
                        for k in 0..p {
                            for i in 0..b {
                                tt[k * b + i] /= lam[i];
                            }
                        }
                        right_solve_lower_t(l_a, p, tt, b);
                        bk.sum_t2 += linalg::dot(tt, tt);
                    }
                    for j in 0..m {
                        for i in 0..b {
                            ga[j * b + i] = alpha[i] * w[j];
                        }
                    }
                    if self.fitc {
                        // RB = R B⁻¹ (into gb), W = R K_m⁻¹ (into wb)
                        gemm(gb, Accum::Replace, r, b, m, false, &b_inv, m, m, false, 1.0);
                        gemm(wb, Accum::Replace, r, b, m, false, km_inv, m, m, false, 1.0);
                        let mut ca = vec![0.0; b];
                        let mut cb = vec![0.0; b];
                        for i in 0..b {
                            let rbr: f64 = (0..m).map(|j| gb[j * b + i] * r[j * b + i]).sum();
                            let d = 1.0 / lam[i] - rbr / (lam[i] * lam[i]);
                            bk.sum_d += d;
                            let t2: f64 = (0..pm).map(|k| tt[k * b + i] * tt[k * b + i]).sum();
                            ca[i] = -alpha[i] * alpha[i];
                            cb[i] = d - t2;
                        }
                        for j in 0..m {
                            for i in 0..b {
                                let wij = wb[j * b + i];
                                gb[j * b + i] = -gb[j * b + i] / lam[i] + cb[i] * wij;
                                ga[j * b + i] += ca[i] * wij;
                            }
                        }
                        // Σ cᵢ WᵢWᵢᵀ += Wᵀ diag(c) W, for both parts of c
                        for (c, acc) in [(&ca, &mut bk.wcw_a), (&cb, &mut bk.wcw_b)] {
                            let cw = &mut cw[..b * m];
                            for j in 0..m {
                                for i in 0..b {
                                    cw[j * b + i] = wb[j * b + i] * c[i];
                                }
                            }
                            gemm(acc, Accum::Add, wb, b, m, true, cw, b, m, false, 1.0);
                        }
                    } else {
                        gemm(gb, Accum::Replace, r, b, m, false, &t_vfe, m, m, false, 1.0);
                    }
                    if let Some(wt) = &w_t {
                        // Σₖ tₖ wₖᵀ
                        gemm(gb, Accum::Add, tt, b, p, false, wt, m, p, true, 1.0);
                    }
                    for k in 0..np {
                        let drk = &dr[k * m * b..(k + 1) * m * b];
                        bk.a[k] += linalg::dot(ga, drk);
                        bk.b[k] += linalg::dot(gb, drk);
                    }
                    start += b;
                }
                bk
            })
            .collect();
        let mut a = vec![0.0; np + 1];
        let mut bsum = vec![0.0; np + 1];
        let (mut sum_alpha2, mut sum_lam_alpha2, mut sum_t2, mut sum_d) = (0.0, 0.0, 0.0, 0.0);
        let mut wcw_a = vec![0.0; m * m];
        let mut wcw_b = vec![0.0; m * m];
        for bk in parts {
            for k in 0..np {
                a[k] += bk.a[k];
                bsum[k] += bk.b[k];
            }
            sum_alpha2 += bk.sum_alpha2;
            sum_lam_alpha2 += bk.sum_lam_alpha2;
            sum_t2 += bk.sum_t2;
            sum_d += bk.sum_d;
            if self.fitc {
                for (x, y) in wcw_a.iter_mut().zip(&bk.wcw_a) {
                    *x += y;
                }
                for (x, y) in wcw_b.iter_mut().zip(&bk.wcw_b) {
                    *x += y;
                }
            }
        }
        if !self.fitc {
            // Σ WᵢWᵢᵀ/λ = K_m⁻¹ Φ K_m⁻¹; λ Σ dᵢ = n − m + tr(B̂⁻¹) = n − m + tr(B⁻¹K_m).
            let mut tmp = vec![0.0; m * m];
            gemm(
                &mut tmp,
                Accum::Replace,
                &fw.phi,
                m,
                m,
                false,
                km_inv,
                m,
                m,
                false,
                1.0,
            );
            gemm(
                &mut wcw_b,
                Accum::Replace,
                km_inv,
                m,
                m,
                false,
                &tmp,
                m,
                m,
                false,
                1.0,
            );
            sum_d = (n as f64 - m as f64 + tr_bhat_inv) / lambda;
        }
        // G_mm (1/s part) = −wwᵀ/2 − ½ Σ cᵃᵢ WᵢWᵢᵀ;
        // G_mm (rest) = ½(K_m⁻¹ − B⁻¹) − ½ Σ cᵇᵢ WᵢWᵢᵀ − ½ W_T W_Tᵀ; contracted with ∂R_mm.
        let mut wtw = vec![0.0; m * m];
        if let Some(wt) = &w_t {
            gemm(
                &mut wtw,
                Accum::Replace,
                wt,
                m,
                p,
                false,
                wt,
                m,
                p,
                true,
                1.0,
            );
        }
        let mut gk = vec![0.0; np];
        for j in 0..m {
            for i in 0..m {
                let ij = j * m + i;
                let g_a = -0.5 * w[i] * w[j] - 0.5 * wcw_a[ij];
                let g_b = 0.5 * (km_inv[ij] - b_inv[ij]) - 0.5 * wcw_b[ij] - 0.5 * wtw[ij];
                kernel.eval_grad(self.z.row(i), self.z.row(j), &mut gk);
                for k in 0..np {
                    a[k] += g_a * gk[k];
                    bsum[k] += g_b * gk[k];
                }
            }
        }
        a[np] = 0.5 * lambda * sum_alpha2;
        bsum[np] = 0.5 * lambda * (sum_t2 - sum_d) + penalty;
        Gradient {
            a,
            b: bsum,
            sum_lam_alpha2,
        }
    }
}

/// What the backward pass needs from the forward pass and the small solves.
struct Backward<'a, K> {
    kernel: &'a K,
    lambda: f64,
    l_m: &'a [f64],
    l_b: &'a [f64],
    km_inv: &'a [f64],
    fw: &'a Forward,
    beta: &'a [f64],
    gamma: &'a [f64],
    psi_r: &'a [f64],
    penalty: f64,
    /// Marginal β: (Γ_H, M₁, L_A).
    marginal: Option<(&'a [f64], &'a [f64], &'a [f64])>,
}

/// ∂L/∂θ = a/s + b over (η…, ln λ), and Σ Λᵢαᵢ².
struct Gradient {
    a: Vec<f64>,
    b: Vec<f64>,
    sum_lam_alpha2: f64,
}

/// X ← X L⁻ᵀ for an r×p column-major X and a p×p lower factor L (i.e. L Xᵀ ← Xᵀ solved).
fn right_solve_lower_t(l: &[f64], p: usize, x: &mut [f64], r: usize) {
    if p == 0 || r == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        view(l, p, p),
        view_mut(x, r, p).transpose_mut(),
        Par::Seq,
    );
}

/// The inducing points for `params` on `data` (row-major).
pub(crate) fn inducing_points(params: &GpParams, data: &TrainingData) -> Result<Vec<f64>> {
    match &params.inducing {
        Inducing::KMeans(m) => Ok(kmeans_pp(data.x_rows(), data.dim(), *m, 5, params.seed)),
        Inducing::Given(z) => {
            if z.is_empty() || z.len() % data.dim() != 0 {
                return Err(GpError::DimensionMismatch {
                    what: "length of the given inducing points (a non-zero multiple of dim)",
                    expected: data.dim(),
                    actual: z.len(),
                });
            }
            if let Some((i, v)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(GpError::NonFiniteInput {
                    row: i / data.dim(),
                    column: i % data.dim(),
                    value: *v,
                });
            }
            Ok(z.clone())
        }
    }
}

/// Likelihood pieces at (kernel, λ) with the gradient (for `log_marginal_likelihood`).
pub(crate) fn evaluate_at(
    params: &GpParams,
    data: &TrainingData,
    kernel: &AnyKernel,
    lambda: f64,
) -> Result<CoreEval> {
    let (h, p) = data.design(params.basis)?;
    let z = inducing_points(params, data)?;
    let xt = to_columns(data.x_rows(), data.dim());
    let prob = SparseProblem::new(params, data, &xt, &h, p, &z);
    Ok(prob.eval(kernel, lambda, true, false)?.0)
}

/// Fits FITC or VFE.
pub(crate) fn fit_sparse(
    params: &GpParams,
    data: &TrainingData,
    observer: &mut dyn FitObserver,
) -> Result<GpModel> {
    let (h, p) = data.design(params.basis)?;
    observer.on_event(&FitEvent::Stage("inducing points"));
    let z = inducing_points(params, data)?;
    let xt = to_columns(data.x_rows(), data.dim());
    let prob = SparseProblem::new(params, data, &xt, &h, p, &z);
    let eval = |k: &AnyKernel, lam: f64, g: bool| prob.eval(k, lam, g, false).map(|r| r.0);
    // Warm start: the same inducing points, a subset of the rows.
    let sub = warm_start_subset(params, data, Some(prob.m()));
    // A subset whose design the basis rejects (e.g. a column constant on the subset only)
    // just means no warm start.
    let sub_design = sub.as_ref().and_then(|d| d.design(params.basis).ok());
    let sub_xt = sub.as_ref().map(|d| to_columns(d.x_rows(), d.dim()));
    let sub_prob = sub
        .as_ref()
        .zip(sub_design.as_ref())
        .zip(sub_xt.as_ref())
        .map(|((d, (h, p)), xt)| SparseProblem::new(params, d, xt, h, *p, &z));
    let sub_eval = |k: &AnyKernel, lam: f64, g: bool| {
        let pr = sub_prob.as_ref().expect("only called with a subset");
        pr.eval(k, lam, g, false).map(|r| r.0)
    };
    let warm = sub_prob
        .as_ref()
        .map(|pr| (&sub_eval as &Evaluator<'_>, pr.y.len()));
    let Chosen {
        hyper,
        mut report,
        bounds,
        core: searched,
    } = choose_hyperparameters(params, data, &eval, warm, observer)?;
    observer.on_event(&FitEvent::Stage("final factorization"));
    let kernel = make_kernel(params, &hyper, data.dim())?;
    let s = hyper.sigma_f * hyper.sigma_f;
    let lambda = hyper.sigma_n * hyper.sigma_n / s;
    // The gradient at the optimum is known from the search; only the factors are new.
    let (core, fac) = prob.eval(&kernel, lambda, searched.is_none(), true)?;
    finish_report(
        &mut report,
        searched.as_ref().unwrap_or(&core),
        &hyper,
        bounds.as_ref(),
    );
    report.jitter = core.jitter;
    let SparseFactors {
        l_m,
        l_b,
        gamma,
        marginal,
    } = fac.expect("factors were requested");
    let predictor = Predictor {
        kernel,
        centers_cols: Predictor::columns(&z, data.dim()),
        centers: z,
        dim: data.dim(),
        weights: gamma,
        sigma_f2: s,
        noise_var: hyper.sigma_n * hyper.sigma_n,
        basis: params.basis,
        beta: core.beta.clone(),
        l: l_m,
        l_b: Some(l_b),
        marginal,
    };
    Ok(GpModel {
        method: params.method,
        beta_mode: params.beta,
        lml: report.log_marginal_likelihood,
        hyper,
        n_train: data.n(),
        report,
        predictor,
    })
}
