//! The forward pass of the sparse likelihoods and their posterior: the streamed sufficient
//! statistics (B̂ − I = Σ A Aᵀ, L_m⁻¹Ψ, [H y]ᵀΛ⁻¹[H y], Σ ln Λᵢ), the factors L_m and L_B, β̂,
//! q and the log determinant, and the weights γ a model predicts from (formulas in
//! [`super`]).

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use super::gradient::Backward;
use super::{BLOCK, SparseFactors, SparseProblem};
use crate::error::{GpError, Result};
use crate::exact::CoreEval;
use crate::kernel::Kernel;
use crate::linalg;
use crate::params::BetaMode;

/// Forward statistics (of one chunk, then of all data).
pub(super) struct Forward {
    /// B̂ − I = Σ A Aᵀ (m×m; lower triangle while accumulating, then symmetric).
    pub aat: Mat<f64>,
    /// L_m⁻¹Ψ = Σ V Λ⁻¹ [H y] (m×q, q = p + 1).
    pub psi: Mat<f64>,
    /// [H y]ᵀ Λ⁻¹ [H y] (q×q).
    pub s: Mat<f64>,
    pub sum_log_lambda: f64,
}

impl Forward {
    fn zeros(m: usize, q: usize) -> Self {
        Forward {
            aat: Mat::zeros(m, m),
            psi: Mat::zeros(m, q),
            s: Mat::zeros(q, q),
            sum_log_lambda: 0.0,
        }
    }

    fn add(&mut self, other: &Forward) {
        self.aat += &other.aat;
        self.psi += &other.psi;
        self.s += &other.s;
        self.sum_log_lambda += other.sum_log_lambda;
    }
}

/// The sum of the diagonal.
pub(super) fn trace(a: MatRef<'_, f64>) -> f64 {
    (0..a.nrows().min(a.ncols())).map(|i| a[(i, i)]).sum()
}

/// Solves (L Lᵀ) X = B in place for a lower factor L.
pub(super) fn solve_llt(l: MatRef<'_, f64>, mut b: faer::MatMut<'_, f64>) {
    if b.ncols() == 0 {
        return;
    }
    solve_lower_triangular_in_place(l, b.as_mut(), Par::Seq);
    solve_upper_triangular_in_place(l.transpose(), b, Par::Seq);
}

impl SparseProblem<'_> {
    /// Streams the rows in chunks (reduced in chunk order) and blocks, given L_m.
    fn forward<K: Kernel>(&self, kernel: &K, lam_pt: &[f64], l_m: MatRef<'_, f64>) -> Forward {
        let m = self.m();
        let p = self.p();
        let q = p + 1;
        let parts: Vec<Forward> = self
            .chunks()
            .into_par_iter()
            .map(|(lo, hi)| {
                let mut f = Forward::zeros(m, q);
                let mut v = Mat::<f64>::zeros(m, BLOCK);
                let mut lam = vec![0.0; BLOCK];
                let mut hy = Mat::<f64>::zeros(BLOCK, q);
                let mut hys = Mat::<f64>::zeros(BLOCK, q);
                let mut start = lo;
                while start < hi {
                    let b = BLOCK.min(hi - start);
                    let mut vb = v.as_mut().subcols_mut(0, b);
                    let lam = &mut lam[..b];
                    self.block_corr_t(kernel, start, vb.as_mut());
                    self.whiten(&lam_pt[start..start + b], l_m, vb.as_mut(), lam);
                    for (i, &li) in lam.iter().enumerate() {
                        for k in 0..p {
                            hy[(i, k)] = self.h[(start + i, k)];
                        }
                        hy[(i, p)] = self.y[start + i];
                        for k in 0..q {
                            hys[(i, k)] = hy[(i, k)] / li;
                        }
                        f.sum_log_lambda += li.ln();
                    }
                    let (hyb, hysb) = (hy.as_ref().subrows(0, b), hys.as_ref().subrows(0, b));
                    matmul(f.psi.as_mut(), Accum::Add, vb.as_ref(), hysb, 1.0, Par::Seq);
                    matmul(
                        f.s.as_mut(),
                        Accum::Add,
                        hyb.transpose(),
                        hysb,
                        1.0,
                        Par::Seq,
                    );
                    // A = V Λ^{-1/2}; B̂ − I accumulates A Aᵀ, lower triangle only (half the
                    // flops), positive semi-definite by construction.
                    for (i, &li) in lam.iter().enumerate() {
                        let sc = li.sqrt().recip();
                        vb.as_mut().col_mut(i).iter_mut().for_each(|x| *x *= sc);
                    }
                    triangular::matmul(
                        f.aat.as_mut(),
                        BlockStructure::TriangularLower,
                        Accum::Add,
                        vb.as_ref(),
                        BlockStructure::Rectangular,
                        vb.as_ref().transpose(),
                        BlockStructure::Rectangular,
                        1.0,
                        Par::Seq,
                    );
                    start += b;
                }
                f
            })
            .collect();
        let mut tot = Forward::zeros(m, q);
        for f in &parts {
            tot.add(f);
        }
        for j in 0..m {
            for i in j + 1..m {
                tot.aat[(j, i)] = tot.aat[(i, j)];
            }
        }
        tot
    }

    /// Evaluates the likelihood pieces (and, with `factors`, the predictor parts
    /// (L_m, L_B, γ)).
    pub(super) fn eval<K: Kernel>(
        &self,
        kernel: &K,
        lambda: f64,
        v: &[f64],
        grad: bool,
        factors: bool,
    ) -> Result<(CoreEval, Option<SparseFactors>)> {
        let n = self.n();
        let lam_pt = crate::noise::point_ratios(lambda, self.psi, n, v);
        let m = self.m();
        let p = self.p();
        let (l_m, jitter) = linalg::cholesky_with_jitter(m, 1.0, Par::Seq, |mut a, jit| {
            linalg::gram_lower(kernel, self.z, a.as_mut());
            for i in 0..m {
                a[(i, i)] += jit;
            }
        })?;
        let fw = self.forward(kernel, &lam_pt, l_m.as_ref());
        // tr(K_m⁻¹Φ) = tr(B̂ − I) = ‖A‖²_F.
        let tr_km_phi = trace(fw.aat.as_ref());
        let mut l_b = Mat::from_fn(m, m, |i, j| fw.aat[(i, j)] + if i == j { 1.0 } else { 0.0 });
        linalg::cholesky_in_place(l_b.as_mut(), Par::Seq).map_err(|minor| {
            GpError::NotPositiveDefinite {
                minor,
                size: m,
                jitter,
            }
        })?;
        linalg::zero_upper(l_b.as_mut());
        // Ξ = L_B⁻¹ L_m⁻¹ Ψ; M = S − ΞᵀΞ = [H y]ᵀ C̃⁻¹ [H y].
        let mut xi = fw.psi.clone();
        solve_lower_triangular_in_place(l_b.as_ref(), xi.as_mut(), Par::Seq);
        let mut mm = fw.s.clone();
        matmul(
            mm.as_mut(),
            Accum::Add,
            xi.as_ref().transpose(),
            xi.as_ref(),
            -1.0,
            Par::Seq,
        );
        let (beta, l_a, half_logdet_a) = if p > 0 {
            let a = linalg::cholesky_basis(mm.as_ref().submatrix(0, 0, p, p))?;
            let mut beta = mm.as_ref().submatrix(0, p, p, 1).to_owned();
            linalg::solve_lower(a.as_ref(), beta.as_mut(), Par::Seq);
            linalg::solve_lower_t(a.as_ref(), beta.as_mut(), Par::Seq);
            let hld = linalg::half_logdet(a.as_ref());
            (linalg::col(beta.as_ref(), 0).to_vec(), a, hld)
        } else {
            (Vec::new(), Mat::zeros(0, 0), 0.0)
        };
        let qv = mm[(p, p)] - (0..p).map(|k| beta[k] * mm[(k, p)]).sum::<f64>();
        let half_logdet_c = (0..m).map(|i| l_b[(i, i)].ln()).sum::<f64>() + 0.5 * fw.sum_log_lambda;
        // L_m⁻¹ψ_r = L_m⁻¹(Ψ_y − Ψ_H β); u = B̂⁻¹ L_m⁻¹ψ_r = L_mᵀγ; γ = B⁻¹ψ_r = L_m⁻ᵀu.
        let mut u = Mat::from_fn(m, 1, |j, _| {
            fw.psi[(j, p)] - (0..p).map(|k| fw.psi[(j, k)] * beta[k]).sum::<f64>()
        });
        solve_llt(l_b.as_ref(), u.as_mut());
        let mut gamma = u.clone();
        solve_upper_triangular_in_place(l_m.as_ref().transpose(), gamma.as_mut(), Par::Seq);
        let gamma: Vec<f64> = gamma.col_as_slice(0).to_vec();
        // VFE trace term P = (n − tr(K_m⁻¹ R_mn R_nm))/(2λ) = (n − λ tr(K_m⁻¹Φ))/(2λ).
        // Per-point noise: Σᵢ(1 − Qᵢᵢ)/(2λᵢ) = (Σᵢ 1/λᵢ − tr(K_m⁻¹Φ))/2.
        let penalty = if self.fitc {
            0.0
        } else if v.is_empty() {
            (n as f64 - lambda * tr_km_phi) / (2.0 * lambda)
        } else {
            0.5 * (lam_pt.iter().map(|l| l.recip()).sum::<f64>() - tr_km_phi)
        };
        if !qv.is_finite() || !half_logdet_c.is_finite() || qv <= 0.0 {
            return Err(GpError::NonFiniteObjective {
                theta: kernel.log_params(),
            });
        }
        // Marginal β: G = B̂⁻¹L_m⁻¹Ψ_H = L_m⁻¹R_mnC̃⁻¹H (the predictor's) and Γ_H = B⁻¹Ψ_H =
        // L_m⁻ᵀG (m×p).
        let marginal = self.beta_mode == BetaMode::Marginal && p > 0;
        let (g_pred, gamma_h) = if marginal {
            let mut g = fw.psi.as_ref().subcols(0, p).to_owned();
            solve_llt(l_b.as_ref(), g.as_mut());
            let mut gh = g.clone();
            solve_upper_triangular_in_place(l_m.as_ref().transpose(), gh.as_mut(), Par::Seq);
            (g, gh)
        } else {
            (Mat::zeros(0, 0), Mat::zeros(0, 0))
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
            noise_params: v.len(),
        };
        if grad {
            let g = self.gradient(&Backward {
                kernel,
                lambda,
                lam_pt: &lam_pt,
                noise_params: v.len(),
                l_m: l_m.as_ref(),
                l_b: l_b.as_ref(),
                fw: &fw,
                beta: &core.beta,
                gamma: &gamma,
                penalty,
                marginal: marginal.then_some((gamma_h.as_ref(), l_a.as_ref())),
            });
            // ∂L/∂θ = A/s + B, stored as ½(a/s − b) with a = 2A, b = −2B.
            core.grad_a = g.a.iter().map(|v| 2.0 * v).collect();
            core.grad_b = g.b.iter().map(|v| -2.0 * v).collect();
            // q = rᵀC̃⁻¹r = min_u ‖r − R_nm u‖²_Λ⁻¹ + uᵀK_m u, attained at u = γ: evaluated there
            // (γᵀK_mγ = ‖L_mᵀγ‖²), errors in γ (from the ill-conditioned B) enter only to
            // second order, unlike the Woodbury difference S − ΞᵀΞ of two large numbers.
            let mut lt_gamma = Mat::<f64>::zeros(m, 1);
            matmul(
                lt_gamma.as_mut(),
                Accum::Replace,
                l_m.as_ref().transpose(),
                MatRef::from_column_major_slice(&gamma, m, 1),
                1.0,
                Par::Seq,
            );
            let q_stationary = g.sum_lam_alpha2 + lt_gamma.col(0).squared_norm_l2();
            if q_stationary.is_finite() && q_stationary > 0.0 {
                core.q = q_stationary;
            }
        }
        let fac = factors.then(|| SparseFactors {
            marginal: marginal.then_some((g_pred, l_a)),
            l_m,
            l_b,
            gamma,
        });
        Ok((core, fac))
    }
}
