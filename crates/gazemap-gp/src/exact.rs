//! Exact GP regression: the log marginal likelihood with the basis coefficients β either
//! plugged in by generalized least squares or marginalized under a vague prior, its analytic
//! gradient, and the factors a fitted exact model predicts from.
//!
//! Everything is computed on the unit-amplitude matrix C = R + λI (+ jitter), where R is the
//! kernel correlation matrix and λ = σn²/σf², so that K_y = σf² C. With r = y − Hβ̂,
//! q = rᵀC⁻¹r, the likelihood for a given s = σf² is
//!
//! ```text
//! L(s) = −q/(2s) − (m/2) ln s − ½ ln|C| − [½ ln|HᵀC⁻¹H|] − (m/2) ln 2π
//! ```
//!
//! with m = n for no basis or plug-in β (the bracket absent), and m = n − p with the bracket for
//! marginalized β (Rasmussen & Williams eq. 2.45). Maximizing over s gives s* = q/m in closed
//! form. The gradient with respect to a parameter θⱼ of C is ½(aⱼ/s − bⱼ) with
//! aⱼ = αᵀ(∂C/∂θⱼ)α, α = C⁻¹r, and bⱼ = tr(P ∂C/∂θⱼ), P = C⁻¹ (plug-in; by the envelope
//! theorem β̂ does not contribute) or P = C⁻¹ − C⁻¹H(HᵀC⁻¹H)⁻¹HᵀC⁻¹ (marginal).

use std::sync::Mutex;

use faer::{Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::error::{GpError, Result};
use crate::kernel::{Cols, Kernel, to_columns};
use crate::linalg::{self, Rows};
use crate::params::BetaMode;

/// The pieces of the likelihood at one (kernel, λ), independent of σf².
#[derive(Debug, Clone)]
pub(crate) struct CoreEval {
    pub n: usize,
    pub p: usize,
    pub beta_mode: BetaMode,
    /// q = rᵀC⁻¹r.
    pub q: f64,
    /// ½ ln|C|.
    pub half_logdet_c: f64,
    /// ½ ln|HᵀC⁻¹H| (0 without basis).
    pub half_logdet_a: f64,
    /// β̂ (GLS).
    pub beta: Vec<f64>,
    /// Relative jitter used.
    pub jitter: f64,
    /// aⱼ for the kernel's η then ln λ (empty when no gradient was asked for): ∂L/∂θⱼ =
    /// ½(aⱼ/s − bⱼ) for every s. Exact: aⱼ = αᵀ∂Cα; sparse methods fill aⱼ, bⱼ with their own
    /// contractions (including the VFE trace term's derivative in bⱼ), see [`crate::sparse`].
    pub grad_a: Vec<f64>,
    /// bⱼ, same layout (exact: tr(P ∂C/∂θⱼ)).
    pub grad_b: Vec<f64>,
    /// A term subtracted from L that does not scale with s (VFE's trace term; 0 otherwise).
    pub penalty: f64,
    /// Factors for prediction, if requested.
    pub factors: Option<ExactFactors>,
    /// Number K of noise-function weights: `grad_a` / `grad_b` are laid out as
    /// [η…, ln λ, v₁ … v_K] (see [`crate::noise`]).
    pub noise_params: usize,
}

/// What an exact model keeps to predict.
#[derive(Debug, Clone)]
pub(crate) struct ExactFactors {
    /// L with LLᵀ = C (n×n lower, strict upper triangle zero).
    pub l: Mat<f64>,
    /// α = C⁻¹r (n).
    pub alpha: Vec<f64>,
    /// G = L⁻¹H (n×p).
    pub g: Mat<f64>,
    /// Cholesky factor of A = HᵀC⁻¹H = GᵀG (p×p lower).
    pub l_a: Mat<f64>,
}

impl CoreEval {
    /// The exponent m of s (n, or n − p for marginal β).
    pub fn m(&self) -> f64 {
        match self.beta_mode {
            BetaMode::Marginal => (self.n - self.p) as f64,
            BetaMode::Plugin => self.n as f64,
        }
    }

    fn basis_term(&self) -> f64 {
        match self.beta_mode {
            BetaMode::Marginal => self.half_logdet_a,
            BetaMode::Plugin => 0.0,
        }
    }

    /// L(s) for signal variance `s = σf²`.
    pub fn lml_at(&self, s: f64) -> f64 {
        let m = self.m();
        -self.q / (2.0 * s)
            - 0.5 * m * s.ln()
            - self.half_logdet_c
            - self.basis_term()
            - self.penalty
            - 0.5 * m * (2.0 * std::f64::consts::PI).ln()
    }

    /// s* = q/m, the σf² that maximizes L.
    pub fn s_opt(&self) -> f64 {
        self.q / self.m()
    }

    /// ∂L/∂θⱼ at `s` for the C-parameters [η…, ln λ].
    pub fn grad_c_at(&self, s: f64) -> Vec<f64> {
        self.grad_a
            .iter()
            .zip(&self.grad_b)
            .map(|(a, b)| 0.5 * (a / s - b))
            .collect()
    }

    /// ∂L/∂ ln s.
    pub fn grad_log_s(&self, s: f64) -> f64 {
        self.q / (2.0 * s) - 0.5 * self.m()
    }
}

/// The n×n buffers one exact problem reuses across the likelihood evaluations of a fit: the
/// factors the search no longer holds (handed back by [`crate::search::Likelihood::recycle`]),
/// the gradient's P, and faer's scratch (the inverse's n×n temporary), drawn from and returned
/// to the process-wide cache of [`linalg::take_square`] (so a finished fit's buffers serve the
/// next). Without it every evaluation allocated and zeroed two or three fresh n×n matrices
/// (32 MB each at n = 2000, just under glibc's mmap threshold, so freed ones stayed resident:
/// the `paper` preset's peak RSS doubled). Reuse changes no floating-point operation: every
/// buffer's content is overwritten before it is read.
#[derive(Default)]
pub(crate) struct Workspace {
    scratch: Mutex<linalg::Scratch>,
}

impl Workspace {
    /// An n×n buffer of arbitrary content (zeros when none is cached).
    fn take(&self, n: usize) -> Mat<f64> {
        linalg::take_square(n)
    }

    /// Hands an n×n buffer back for the next evaluation.
    pub(crate) fn give(&self, m: Mat<f64>) {
        linalg::give_square(m);
    }

    fn scratch(&self) -> std::sync::MutexGuard<'_, linalg::Scratch> {
        self.scratch.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The problem: data, design matrix (n×p) and β handling.
pub(crate) struct ExactProblem<'a> {
    pub x: Rows<'a>,
    pub y: &'a [f64],
    pub h: MatRef<'a, f64>,
    pub beta_mode: BetaMode,
    /// The noise features ψ(xᵢ), n×K column-major (K = 0: homoscedastic).
    pub psi: &'a [f64],
    /// The n×n buffers reused across evaluations.
    pub work: Workspace,
}

impl ExactProblem<'_> {
    /// Evaluates the likelihood pieces at (kernel, λ, v): C = R + diag(λᵢ), λᵢ = λ·exp(vᵀψᵢ).
    /// `grad` asks for aⱼ, bⱼ; `factors` keeps what prediction needs.
    pub fn eval<K: Kernel>(
        &self,
        kernel: &K,
        lambda: f64,
        v: &[f64],
        grad: bool,
        factors: bool,
    ) -> Result<CoreEval> {
        let n = self.x.len();
        let lam = crate::noise::point_ratios(lambda, self.psi, n, v);
        let lam_max = lam.iter().fold(0.0f64, |a, &b| a.max(b));
        let p = self.h.ncols();
        assert_eq!(self.h.nrows(), n, "design rows vs points");
        assert_eq!(self.y.len(), n, "targets vs points");
        let par = linalg::par();
        // C = R + λI + jitter·I, lower triangle.
        let diag = if v.is_empty() { lambda } else { lam_max };
        let buffer = self.work.take(n);
        let built = linalg::cholesky_with_jitter_into(
            buffer,
            1.0 + diag,
            par,
            &mut self.work.scratch(),
            |mut a, jit| {
                linalg::gram_lower(kernel, self.x, a.as_mut());
                for i in 0..n {
                    a[(i, i)] += lam[i] + jit;
                }
            },
        );
        let (l, jitter) = match built {
            Ok(done) => done,
            Err((e, buffer)) => {
                self.work.give(buffer);
                return Err(e);
            }
        };
        let half_logdet_c = linalg::half_logdet(l.as_ref());

        // GLS: G = L⁻¹H, A = GᵀG, β = A⁻¹ Gᵀ L⁻¹ y.
        let mut w = Mat::from_fn(n, 1, |i, _| self.y[i]);
        linalg::solve_lower(l.as_ref(), w.as_mut(), par);
        let mut g = self.h.to_owned();
        linalg::solve_lower(l.as_ref(), g.as_mut(), par);
        let (beta, l_a, half_logdet_a) = if p > 0 {
            let a = linalg::cholesky_basis(linalg::at_b(g.as_ref(), g.as_ref(), par).as_ref())?;
            let mut beta = linalg::at_b(g.as_ref(), w.as_ref(), par);
            linalg::solve_lower(a.as_ref(), beta.as_mut(), Par::Seq);
            linalg::solve_lower_t(a.as_ref(), beta.as_mut(), Par::Seq);
            let hld = linalg::half_logdet(a.as_ref());
            (linalg::col(beta.as_ref(), 0).to_vec(), a, hld)
        } else {
            (Vec::new(), Mat::zeros(0, 0), 0.0)
        };
        // w ← L⁻¹r = L⁻¹y − Gβ.
        let mut w: Vec<f64> = linalg::col(w.as_ref(), 0).to_vec();
        for (k, bk) in beta.iter().enumerate() {
            for (wi, gi) in w.iter_mut().zip(linalg::col(g.as_ref(), k)) {
                *wi -= gi * bk;
            }
        }
        let q = linalg::dot(&w, &w);
        let mut alpha = w;
        linalg::solve_lower_t(
            l.as_ref(),
            MatMut::from_column_major_slice_mut(&mut alpha, n, 1),
            par,
        );

        let (grad_a, grad_b) = if grad {
            self.gradient_terms(kernel, &lam, l.as_ref(), &alpha, g.as_ref(), l_a.as_ref())
        } else {
            (Vec::new(), Vec::new())
        };
        if !q.is_finite() || !half_logdet_c.is_finite() {
            self.work.give(l);
            return Err(GpError::NonFiniteObjective {
                theta: kernel.log_params(),
            });
        }
        let factors = if factors {
            Some(ExactFactors { l, alpha, g, l_a })
        } else {
            self.work.give(l);
            None
        };
        Ok(CoreEval {
            n,
            p,
            beta_mode: self.beta_mode,
            q,
            half_logdet_c,
            half_logdet_a,
            beta,
            jitter,
            grad_a,
            grad_b,
            penalty: 0.0,
            factors,
            noise_params: v.len(),
        })
    }

    /// aⱼ = αᵀ∂Cα and bⱼ = tr(P ∂C) for η, ln λ and the noise weights v, from the per-point
    /// noise ratios λᵢ, the factor L (n×n), α (n), G (n×p) and L_A (p×p).
    pub(crate) fn gradient_terms<K: Kernel>(
        &self,
        kernel: &K,
        lam: &[f64],
        l: MatRef<'_, f64>,
        alpha: &[f64],
        g: MatRef<'_, f64>,
        l_a: MatRef<'_, f64>,
    ) -> (Vec<f64>, Vec<f64>) {
        let n = self.x.len();
        let p = self.h.ncols();
        assert_eq!(alpha.len(), n, "α vs points");
        let par = linalg::par();
        // Only the lower triangle of P is read below (the contraction runs down each column
        // from the diagonal), so the inverse is not symmetrized.
        let mut pm = self.work.take(n);
        linalg::inverse_lower_into(pm.as_mut(), l, par, &mut self.work.scratch());
        if self.beta_mode == BetaMode::Marginal && p > 0 {
            // P = C⁻¹ − T Tᵀ with T = L⁻ᵀ G L_A⁻ᵀ (n×p).
            let mut t = g.to_owned();
            linalg::solve_lower_t(l, t.as_mut(), par);
            // right-multiply by L_A⁻ᵀ: L_A Tᵀ ← Tᵀ solved.
            linalg::solve_lower(l_a, t.as_mut().transpose_mut(), faer::Par::Seq);
            faer::linalg::matmul::matmul(
                pm.as_mut(),
                faer::Accum::Add,
                t.as_ref(),
                t.as_ref().transpose(),
                -1.0,
                par,
            );
        }
        let np = kernel.n_params();
        let xt = to_columns(self.x.data, self.x.dim);
        let xc = Cols::new(&xt, self.x.dim);
        // Per-column partial sums, then a sequential total: deterministic regardless of threads.
        let parts: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            // one pair of column buffers per worker, not per column (each column's sums depend
            // on that column only, so the result does not depend on the split)
            .map_init(
                || (vec![0.0; n], vec![0.0; np * n]),
                |(val, grad), j| {
                    let len = n - j;
                    let mut acc = vec![0.0; 2 * np];
                    let (val, grad) = (&mut val[..len], &mut grad[..np * len]);
                    kernel.corr_grad_column(xc.range(j, len), self.x.row(j), val, grad);
                    let pcol = &linalg::col(pm.as_ref(), j)[j..];
                    let aj = alpha[j];
                    for k in 0..np {
                        let gk = &grad[k * len..(k + 1) * len];
                        // the diagonal once, the strict lower triangle twice (symmetry)
                        let (mut sa, mut sp) = (0.0, 0.0);
                        for ((g, a), p) in gk.iter().zip(&alpha[j..]).zip(pcol).skip(1) {
                            sa += g * a;
                            sp += g * p;
                        }
                        acc[k] = gk[0] * aj * aj + 2.0 * aj * sa;
                        acc[np + k] = gk[0] * pcol[0] + 2.0 * sp;
                    }
                    acc
                },
            )
            .collect();
        let mut grad_a = vec![0.0; np + 1];
        let mut grad_b = vec![0.0; np + 1];
        for part in &parts {
            for k in 0..np {
                grad_a[k] += part[k];
                grad_b[k] += part[np + k];
            }
        }
        // ∂C/∂ln λ = diag(λᵢ), ∂C/∂vₖ = diag(λᵢψᵢₖ).
        let kf = self.psi.len() / n.max(1);
        if kf == 0 {
            // the homoscedastic sums, in the homoscedastic order
            let lambda = lam.first().copied().unwrap_or(0.0);
            grad_a[np] = lambda * linalg::dot(alpha, alpha);
            grad_b[np] = lambda * (0..n).map(|i| pm[(i, i)]).sum::<f64>();
        } else {
            let per_a: Vec<f64> = (0..n).map(|i| lam[i] * alpha[i] * alpha[i]).collect();
            let per_b: Vec<f64> = (0..n).map(|i| lam[i] * pm[(i, i)]).collect();
            grad_a.truncate(np);
            grad_b.truncate(np);
            grad_a.extend(crate::noise::chain(&per_a, self.psi, kf));
            grad_b.extend(crate::noise::chain(&per_b, self.psi, kf));
        }
        self.work.give(pm);
        (grad_a, grad_b)
    }
}
