//! Sparse approximations with m inducing points Z: FITC (Snelson & Ghahramani 2006) and VFE
//! (Titsias 2009) — the problem and its streamed row blocks (here), the forward pass and
//! posterior ([`forward`]), the gradient ([`gradient`]), the inducing points ([`inducing`]),
//! and fitting through the shared search ([`crate::search::fit_likelihood`]).
//!
//! **Memory.** The n×m cross-correlation is never stored: the data are streamed in row blocks
//! that accumulate the m×m sufficient statistics (forward pass) and contract the gradient
//! weights (backward pass). Memory is O(m² + block·m), time O(n·m²) per evaluation.
//!
//! **Cost.** Per row block of b rows, the forward pass evaluates R_blkᵀ (m×b, kernel columns
//! over Z, the layout of the solve: no transposed copy), solves V = L_m⁻¹R_blkᵀ (m²b/2
//! multiply-adds) and accumulates A Aᵀ (m²b/2, lower triangle); the backward pass forms
//! R_blk T (m²b) and contracts it with ∂R_blk. The solve is what the positive-definite
//! formulation costs over the former Φ = R_mnΛ⁻¹R_nm (whose forward pass was the m²b/2 of Φ
//! alone); a searched fit makes no final forward pass, as its best evaluation keeps the
//! predictor's factors.
//!
//! **Formulas** (unit amplitude, as in [`crate::exact`]; K_m = R_mm + jitter = L_m L_mᵀ,
//! Q = R_nm K_m⁻¹ R_mn):
//!
//! ```text
//! C̃ = Q + Λ,   Λᵢ = λᵢ (VFE)   or   Λᵢ = λᵢ + 1 − Qᵢᵢ (FITC),   λᵢ = λ·exp(vᵀψᵢ)
//! V = L_m⁻¹ R_mn,  A = V Λ^{-1/2}  (per row block),   B̂ = I + A Aᵀ = L_B L_Bᵀ
//! B = K_m + R_mn Λ⁻¹ R_nm = L_m B̂ L_mᵀ
//! ln|C̃| = ln|B̂| + Σ ln Λᵢ,   uᵀC̃⁻¹v = uᵀΛ⁻¹v − (V Λ⁻¹u)ᵀ B̂⁻¹ (V Λ⁻¹v)
//! VFE bound: L_VFE = ln N(y | Hβ, s·C̃) − Σᵢ(1 − Qᵢᵢ)/(2λᵢ)
//! ```
//!
//! λᵢ is the noise ratio of point i: λ for one noise level, λ·exp(vᵀψ(xᵢ)) with an
//! input-dependent noise function ([`crate::noise`]; Titsias's bound with the per-point noise
//! Λ = diag(σn²(xᵢ)), still PD by construction through A = V Λ^{-1/2}). The gradient in ln λ
//! and v is Σᵢ (1, ψᵢ)·∂L/∂ln λᵢ with ∂L/∂ln λᵢ = λᵢ(αᵢ²/s − dᵢ + ‖tᵢ‖²)/2 (+ (1 − Qᵢᵢ)/(2λᵢ)
//! for VFE, from the trace term); the VFE G_nm row i is scaled by λ/λᵢ.
//!
//! **Definiteness.** B̂ is accumulated as I plus a sum of A_blk A_blkᵀ over the row blocks, so it
//! is positive definite by construction however ill-conditioned K_m is (GPflow's SGPR/FITC
//! formulation). The former B̂ = I + L_m⁻¹ Φ L_m⁻ᵀ, formed from Φ = R_mn Λ⁻¹ R_nm, could lose its
//! definiteness in round-off and fail its Cholesky.
//!
//! β is plugged in by GLS with C̃, or marginalized (then −½ ln|HᵀC̃⁻¹H| joins L and the
//! exponent of s is n − p, as in [`crate::exact`]). With α = C̃⁻¹r and γ = B⁻¹R_mnΛ⁻¹r (which is
//! also K_m⁻¹R_mnα, as R_mnα = K_m γ), the gradient is a contraction of ∂R_nm with G_nm and of
//! ∂R_mm with G_mm, where G_nm = α γᵀ/s − Λ⁻¹R_nmB⁻¹ + diag(c) R_nm K_m⁻¹ and
//! G_mm = −γγᵀ/(2s) + ½(K_m⁻¹ − B⁻¹) − ½ Σᵢ cᵢ WᵢWᵢᵀ (Wᵢ = K_m⁻¹R_mn,ᵢ),
//! with cᵢ = 1/λ for VFE (from the trace term) and cᵢ = dᵢ − αᵢ²/s for FITC
//! (dᵢ = (C̃⁻¹)ᵢᵢ, from ∂Λᵢ = −∂Qᵢᵢ). Marginal β adds the same terms for each column tₖ of
//! T = C̃⁻¹H L_A⁻ᵀ (L_A L_Aᵀ = HᵀC̃⁻¹H) with weight 1 instead of 1/s. The 1/s part and the rest
//! are contracted separately, so one pass gives ∂L/∂θ = A/s + B for every s (σf² profiled).
//! No explicit K_m⁻¹ is formed: K_m⁻¹ − B⁻¹ = L_m⁻ᵀ(I − B̂⁻¹)L_m⁻¹ (I − B̂⁻¹ is well conditioned,
//! not a difference of two large inverses), R K_m⁻¹ and R B⁻¹ come from triangular solves with
//! L_m of V and B̂⁻¹V. Kernels must have unit diagonal (all built-ins do).
//!
//! **Round-off.** q = rᵀC̃⁻¹r is re-evaluated in the backward pass as
//! min_u ‖r − R_nm u‖²_Λ⁻¹ + uᵀK_m u at u = γ: stationary in γ, so the errors of γ (B is often
//! ill-conditioned) enter only to second order; the Woodbury difference S − ΞᵀΞ cancels two
//! numbers ~50× larger than q and made the objective noisy at 1e-8 relative, which stalled line
//! searches. tr(K_m⁻¹Φ) = tr(B̂ − I) is the sum of squares of A.

mod forward;
mod gradient;
mod inducing;

use faer::{Mat, MatMut, MatRef, Par};

use crate::data::TrainingData;
use crate::error::Result;
use crate::exact::CoreEval;
use crate::kernel::{AnyKernel, Cols, Kernel, to_columns};
use crate::linalg::Rows;
use crate::model::{GpModel, Predictor};
use crate::observer::{FitEvent, FitObserver};
use crate::params::{BetaMode, GpParams, Method};
use crate::search::{
    Fitted, Likelihood, fit_likelihood, noise_features, noise_template, warm_start_subset,
};

pub(crate) use inducing::inducing_points;
pub use inducing::kmeans_pp;

/// Rows per streamed block.
const BLOCK: usize = 256;
/// The data are split into this many contiguous chunks, reduced in order: the sums do not
/// depend on the number of threads.
const CHUNKS: usize = 16;

/// A sparse problem: data, design, inducing points.
pub(crate) struct SparseProblem<'a> {
    pub x: Rows<'a>,
    /// The same points dimension-major (for the vectorized kernel columns).
    pub xc: Cols<'a>,
    pub y: &'a [f64],
    /// The design H, n×p.
    pub h: MatRef<'a, f64>,
    pub z: Rows<'a>,
    /// The inducing points dimension-major (m·dim), for the kernel columns over Z of one
    /// data point: the forward pass writes R_blkᵀ (m×b) directly, column by column.
    pub zt: Vec<f64>,
    pub fitc: bool,
    /// Plug-in or marginal β (marginal only matters with a basis).
    pub beta_mode: BetaMode,
    /// The noise features ψ(xᵢ), n×K column-major (K = 0: homoscedastic).
    pub psi: &'a [f64],
}

/// What a sparse model predicts from: L_m, L_B and the weights γ.
pub(crate) struct SparseFactors {
    pub l_m: Mat<f64>,
    pub l_b: Mat<f64>,
    pub gamma: Vec<f64>,
    /// (G = L_m⁻¹R_mnC̃⁻¹H m×p, L_A p×p) for marginal β.
    pub marginal: Option<(Mat<f64>, Mat<f64>)>,
}

impl<'a> SparseProblem<'a> {
    /// The problem of `data` for `params`: its design `h` (n×p column-major, from
    /// [`TrainingData::design`]), its points dimension-major in `xt` ([`to_columns`]) and the
    /// inducing points `z` (row-major).
    fn new(
        params: &GpParams,
        data: &'a TrainingData,
        xt: &'a [f64],
        h: &'a [f64],
        p: usize,
        z: &'a [f64],
        psi: &'a [f64],
    ) -> Self {
        SparseProblem {
            psi,
            x: data.rows(),
            xc: Cols::new(xt, data.dim()),
            y: data.y(),
            h: MatRef::from_column_major_slice(h, data.n(), p),
            z: Rows::new(z, data.dim()),
            zt: to_columns(z, data.dim()),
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
    fn p(&self) -> usize {
        self.h.ncols()
    }

    /// R_blk (b×m) and ∂R_blk/∂ηₖ (`dr[k]`, b×m) for rows `start..start+b`; `tmp` holds
    /// n_params·b values.
    fn block_corr_grad<K: Kernel>(
        &self,
        kernel: &K,
        start: usize,
        mut out: MatMut<'_, f64>,
        dr: &mut [Mat<f64>],
        tmp: &mut [f64],
    ) {
        let b = out.nrows();
        let np = kernel.n_params();
        let xb = self.xc.range(start, b);
        for j in 0..self.m() {
            let col = out
                .as_mut()
                .col_mut(j)
                .try_as_col_major_mut()
                .expect("contiguous");
            kernel.corr_grad_column(xb, self.z.row(j), col.as_slice_mut(), &mut tmp[..np * b]);
            for (k, d) in dr.iter_mut().enumerate() {
                d.col_as_slice_mut(j)[..b].copy_from_slice(&tmp[k * b..(k + 1) * b]);
            }
        }
    }

    /// R_blkᵀ (m×b) for rows `start..start+b` into `out` (m×b): column i is the kernel column
    /// of point `start + i` over the inducing points, the same values as the
    /// columns of [`SparseProblem::block_corr_grad`] (the squared distance is symmetric in its two points), in
    /// the layout the triangular solve of [`SparseProblem::whiten`] takes without a transposed
    /// copy.
    fn block_corr_t<K: Kernel>(&self, kernel: &K, start: usize, mut out: MatMut<'_, f64>) {
        let zc = Cols::new(&self.zt, self.xc.dim());
        for i in 0..out.ncols() {
            let col = out
                .as_mut()
                .col_mut(i)
                .try_as_col_major_mut()
                .expect("contiguous");
            kernel.corr_column(zc, self.x.row(start + i), col.as_slice_mut());
        }
    }

    /// V = L_m⁻¹R_blkᵀ in place (`v` holds R_blkᵀ, m×b, on entry) and Λᵢ (into `lam`) from the
    /// block's noise ratios λᵢ (`lam_pt`): λᵢ (VFE) or λᵢ + 1 − ‖Vᵢ‖² (FITC).
    fn whiten(
        &self,
        lam_pt: &[f64],
        l_m: MatRef<'_, f64>,
        mut v: MatMut<'_, f64>,
        lam: &mut [f64],
    ) {
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l_m, v.as_mut(), Par::Seq);
        lam.copy_from_slice(lam_pt);
        if !self.fitc {
            return;
        }
        for (i, li) in lam.iter_mut().enumerate() {
            let q = v.as_ref().col(i).squared_norm_l2();
            // Qᵢᵢ ≤ 1 up to round-off; keep Λᵢ ≥ λᵢ.
            *li += (1.0 - q).max(0.0);
        }
    }

    /// Chunk ranges.
    fn chunks(&self) -> Vec<(usize, usize)> {
        let n = self.n();
        let per = n.div_ceil(CHUNKS).max(1);
        (0..n).step_by(per).map(|s| (s, (s + per).min(n))).collect()
    }
}

/// X ← X L⁻ᵀ for an r×p X and a p×p lower factor L (i.e. L Xᵀ ← Xᵀ solved).
fn right_solve_lower_t(l: MatRef<'_, f64>, x: MatMut<'_, f64>) {
    if x.nrows() == 0 || x.ncols() == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, x.transpose_mut(), Par::Seq);
}

/// L⁻ᵀ X L⁻¹ for a symmetric m×m X and a lower factor L (two triangular solves; symmetric
/// result).
fn sandwich_inv_t(l: MatRef<'_, f64>, x: MatRef<'_, f64>) -> Mat<f64> {
    let mut y = x.to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        l.transpose(),
        y.as_mut(),
        Par::Seq,
    );
    // (L⁻ᵀX)L⁻¹ = (L⁻ᵀ (L⁻ᵀX)ᵀ)ᵀ, and the result is symmetric.
    let mut z = y.transpose().to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        l.transpose(),
        z.as_mut(),
        Par::Seq,
    );
    z
}

impl Likelihood for SparseProblem<'_> {
    type Factors = SparseFactors;
    fn points(&self) -> usize {
        self.n()
    }
    fn evaluate(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
        grad: bool,
        factors: bool,
    ) -> Result<(CoreEval, Option<SparseFactors>)> {
        self.eval(kernel, lambda, v, grad, factors)
    }
    /// Value and gradient in one evaluation (the gradient's backward pass needs the forward
    /// pass's B̂, and q is re-evaluated there), keeping the predictor's factors: they are m×m
    /// and computed anyway, so the search's best evaluation also serves as the final one (no
    /// final forward pass over the data).
    fn evaluate_value(
        &self,
        kernel: &AnyKernel,
        lambda: f64,
        v: &[f64],
    ) -> Result<(CoreEval, Option<SparseFactors>)> {
        self.eval(kernel, lambda, v, true, true)
    }
}

/// Likelihood pieces at (kernel, λ) with the gradient (for `log_marginal_likelihood`).
pub(crate) fn evaluate_at(
    params: &GpParams,
    data: &TrainingData,
    kernel: &AnyKernel,
    lambda: f64,
    psi: &[f64],
    v: &[f64],
) -> Result<CoreEval> {
    let (h, p) = data.design(params.basis)?;
    let z = inducing_points(params, data)?;
    let xt = to_columns(data.x_rows(), data.dim());
    let prob = SparseProblem::new(params, data, &xt, &h, p, &z, psi);
    Ok(prob.eval(kernel, lambda, v, true, false)?.0)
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
    let template = noise_template(params, data);
    let psi = noise_features(template.as_ref(), data);
    let prob = SparseProblem::new(params, data, &xt, &h, p, &z, &psi);
    // Warm start: the same inducing points, a subset of the rows.
    let sub = warm_start_subset(params, data, Some(prob.m()));
    // A subset whose design the basis rejects (e.g. a column constant on the subset only)
    // just means no warm start.
    let sub_design = sub.as_ref().and_then(|d| d.design(params.basis).ok());
    let sub_xt = sub.as_ref().map(|d| to_columns(d.x_rows(), d.dim()));
    let sub_psi = sub.as_ref().map(|d| noise_features(template.as_ref(), d));
    let sub_prob = sub
        .as_ref()
        .zip(sub_design.as_ref())
        .zip(sub_xt.as_ref())
        .zip(sub_psi.as_ref())
        .map(|(((d, (h, p)), xt), psi)| SparseProblem::new(params, d, xt, h, *p, &z, psi));
    let Fitted {
        hyper,
        kernel,
        report,
        core,
        factors,
    } = fit_likelihood(params, data, &prob, sub_prob.as_ref(), observer)?;
    let s = hyper.sigma_f * hyper.sigma_f;
    let SparseFactors {
        l_m,
        l_b,
        gamma,
        marginal,
    } = factors;
    let predictor = Predictor {
        kernel,
        centers_cols: Predictor::columns(&z, data.dim()),
        centers: z,
        dim: data.dim(),
        weights: gamma,
        sigma_f2: s,
        noise_var: hyper.sigma_n * hyper.sigma_n,
        noise: hyper.noise.clone(),
        basis: params.basis,
        beta: core.beta.clone(),
        l: l_m,
        l_b: Some(l_b),
        marginal,
    };
    predictor.assert_shapes();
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
