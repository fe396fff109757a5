//! The intrinsic coregionalization model's exact likelihood on shared inputs, by one
//! eigendecomposition of the kernel matrix: value, plug-in (GLS) β, gradient.
//!
//! With the outputs stacked output-major, y = vec([y_a y_b]) (2n), the covariance is
//! K = B ⊗ R + Σ ⊗ I (R the n×n unit-amplitude kernel matrix, B and Σ 2×2 positive definite).
//! With Σ = SSᵀ (Cholesky), S⁻¹BS⁻ᵀ = UΛUᵀ (2×2) and R = QDQᵀ,
//!
//! ```text
//! K = (S ⊗ I)(U ⊗ Q)(Λ ⊗ D + I)(U ⊗ Q)ᵀ(S ⊗ I)ᵀ,   K⁻¹ = (P ⊗ Q) diag(wᵢₖ) (P ⊗ Q)ᵀ,
//! ```
//!
//! P = S⁻ᵀU, wᵢₖ = 1/(λₖdᵢ + 1), ln|K| = n ln|Σ| + Σᵢₖ ln(λₖdᵢ + 1). So the likelihood costs
//! one O(n³) eigendecomposition of R per kernel hyperparameter value, not a Cholesky of the
//! 2n×2n K (8× the flops of R's), and B and Σ enter through 2×2 algebra and O(n) sums. With
//! the residual r = y − (I₂ ⊗ H)β̂ rotated as Z = QᵀR̂P (R̂ = [r_a r_b], n×2), V = Z ∘ w and the
//! weights α = K⁻¹r as the n×2 matrix A = QVPᵀ:
//!
//! ```text
//! L = −½ Σᵢₖ wᵢₖZᵢₖ² − ½ ln|K| − n ln 2π,
//! ∂L/∂B = ½(AᵀRA − T_R),  T_R = Σₖ pₖpₖᵀ Σᵢ dᵢwᵢₖ,   AᵀRA = P(VᵀDV)Pᵀ,
//! ∂L/∂Σ = ½(AᵀA − T_I),   T_I = Σₖ pₖpₖᵀ Σᵢ wᵢₖ,     AᵀA = P(VᵀV)Pᵀ,
//! ∂L/∂ηⱼ = ½⟨ABAᵀ − Q diag(Σₖ λₖwᵢₖ) Qᵀ, ∂R/∂ηⱼ⟩,
//! ```
//!
//! (symmetric matrix derivatives; pₖ the columns of P, and pₖᵀBpₖ = λₖ). β is plugged in by
//! generalized least squares with the joint covariance, in the same rotated basis: by the
//! envelope theorem it does not enter the gradient.

use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use crate::error::{GpError, Result};
use crate::kernel::{Cols, Kernel, to_columns};
use crate::linalg::{self, Rows};

/// A symmetric 2×2 matrix [[a, b], [b, c]] as its lower triangle `[a, b, c]`.
pub(crate) type Sym2 = [f64; 3];
/// A 2×2 matrix, row-major.
pub(crate) type Mat2 = [[f64; 2]; 2];

/// Lower Cholesky factor of a symmetric 2×2 matrix (`None` when not positive definite).
pub(crate) fn chol2(m: Sym2) -> Option<Mat2> {
    if !m[0].is_finite() || m[0] <= 0.0 {
        return None;
    }
    let l11 = m[0].sqrt();
    let l21 = m[1] / l11;
    let r = m[2] - l21 * l21;
    if !r.is_finite() || r <= 0.0 {
        return None;
    }
    Some([[l11, 0.0], [l21, r.sqrt()]])
}

/// Eigendecomposition of a symmetric 2×2 matrix: (eigenvalues, eigenvectors as columns).
fn eig2(m: Sym2) -> ([f64; 2], Mat2) {
    let (a, b, c) = (m[0], m[1], m[2]);
    let t = 0.5 * (2.0 * b).atan2(a - c);
    let (s, co) = t.sin_cos();
    let u = [[co, -s], [s, co]];
    let quad = |x: f64, y: f64| a * x * x + 2.0 * b * x * y + c * y * y;
    ([quad(co, s), quad(-s, co)], u)
}

fn mul2(x: Mat2, y: Mat2) -> Mat2 {
    let mut o = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            o[i][j] = x[i][0] * y[0][j] + x[i][1] * y[1][j];
        }
    }
    o
}

fn t2(x: Mat2) -> Mat2 {
    [[x[0][0], x[1][0]], [x[0][1], x[1][1]]]
}

/// The full 2×2 form of a [`Sym2`].
pub(crate) fn full2(m: Sym2) -> Mat2 {
    [[m[0], m[1]], [m[1], m[2]]]
}

/// The eigendecomposition R = QDQᵀ of the unit-amplitude kernel matrix of the inputs.
pub(crate) struct Spectral {
    /// Eigenvectors (n×n, columns).
    pub q: Mat<f64>,
    /// Eigenvalues, clamped at 0 (R is positive semi-definite; rounding can make the smallest
    /// slightly negative).
    pub d: Vec<f64>,
}

/// The 2×2 rotation of one (B, Σ): P = S⁻ᵀU and the eigenvalues λ of S⁻¹BS⁻ᵀ.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rotation {
    pub p: Mat2,
    pub lam: [f64; 2],
    /// ln|Σ|.
    pub logdet_sigma: f64,
}

impl Rotation {
    /// The rotation of (B, Σ); errors when either is not positive definite.
    pub fn new(b: Sym2, sigma: Sym2) -> Result<Self> {
        let not_pd = |what: &'static str, m: Sym2| GpError::InvalidParameter {
            name: what.into(),
            value: m[0].min(m[2]),
            reason: "the 2×2 matrix must be positive definite",
        };
        chol2(b).ok_or_else(|| not_pd("B (coregionalization)", b))?;
        let s = chol2(sigma).ok_or_else(|| not_pd("noise covariance", sigma))?;
        let si = [
            [1.0 / s[0][0], 0.0],
            [-s[1][0] / (s[0][0] * s[1][1]), 1.0 / s[1][1]],
        ];
        let bt = mul2(mul2(si, full2(b)), t2(si));
        let (lam, u) = eig2([bt[0][0], 0.5 * (bt[1][0] + bt[0][1]), bt[1][1]]);
        Ok(Self {
            p: mul2(t2(si), u),
            lam: [lam[0].max(0.0), lam[1].max(0.0)],
            logdet_sigma: 2.0 * (s[0][0].ln() + s[1][1].ln()),
        })
    }

    /// wᵢₖ = 1/(λₖdᵢ + 1).
    pub fn weight(&self, k: usize, d: f64) -> f64 {
        1.0 / (self.lam[k] * d + 1.0)
    }
}

/// The problem: inputs, the two outputs' targets and the shared design matrix H (n×p).
pub(crate) struct IcmProblem<'a> {
    pub x: Rows<'a>,
    pub y: [&'a [f64]; 2],
    pub h: MatRef<'a, f64>,
}

/// One evaluation at (kernel, B, Σ).
pub(crate) struct IcmEval {
    pub lml: f64,
    /// β̂ of each output.
    pub beta: [Vec<f64>; 2],
    pub rot: Rotation,
    /// V = Z ∘ w (n×2).
    pub v: Mat<f64>,
    /// A = K⁻¹r as n×2 (column a: output a's block).
    pub alpha: Mat<f64>,
}

/// ∂L with respect to the kernel's η, and the symmetric matrix derivatives ∂L/∂B, ∂L/∂Σ.
pub(crate) struct IcmGradient {
    pub eta: Vec<f64>,
    pub b: Mat2,
    pub sigma: Mat2,
}

impl IcmProblem<'_> {
    /// Points.
    pub fn n(&self) -> usize {
        self.x.len()
    }

    /// The eigendecomposition of the kernel matrix.
    pub fn spectral<K: Kernel>(&self, kernel: &K) -> Result<Spectral> {
        let n = self.n();
        let par = linalg::par();
        let mut r = Mat::<f64>::zeros(n, n);
        linalg::gram_lower(kernel, self.x, r.as_mut());
        let mut q = Mat::<f64>::zeros(n, n);
        let mut s = faer::diag::Diag::<f64>::zeros(n);
        let mut buf = faer::dyn_stack::MemBuffer::new(evd::self_adjoint_evd_scratch::<f64>(
            n,
            ComputeEigenvectors::Yes,
            par,
            Default::default(),
        ));
        evd::self_adjoint_evd(
            r.as_ref(),
            s.as_mut(),
            Some(q.as_mut()),
            par,
            faer::dyn_stack::MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|_| GpError::NonFiniteObjective {
            theta: kernel.log_params(),
        })?;
        let d = s.column_vector().iter().map(|&v| v.max(0.0)).collect();
        Ok(Spectral { q, d })
    }

    /// The likelihood, β̂ and the weights at (B, Σ) on the spectrum of the kernel matrix.
    pub fn evaluate(&self, spec: &Spectral, b: Sym2, sigma: Sym2) -> Result<IcmEval> {
        let n = self.n();
        let p = self.h.ncols();
        let par = linalg::par();
        let rot = Rotation::new(b, sigma)?;
        let pm = rot.p;
        let w: Vec<[f64; 2]> = spec
            .d
            .iter()
            .map(|&d| [rot.weight(0, d), rot.weight(1, d)])
            .collect();
        let yy = Mat::from_fn(n, 2, |i, a| self.y[a][i]);
        let qy = linalg::at_b(spec.q.as_ref(), yy.as_ref(), par);
        // Ẑ = QᵀY P.
        let rotate =
            |m: &Mat<f64>| Mat::from_fn(n, 2, |i, k| m[(i, 0)] * pm[0][k] + m[(i, 1)] * pm[1][k]);
        let mut z = rotate(&qy);
        let mut beta = [Vec::new(), Vec::new()];
        if p > 0 {
            let hh = linalg::at_b(spec.q.as_ref(), self.h, par);
            // F (2p×2p) and the right-hand side of the GLS normal equations.
            let mut f = Mat::<f64>::zeros(2 * p, 2 * p);
            let mut rhs = Mat::<f64>::zeros(2 * p, 1);
            for k in 0..2 {
                let hw = Mat::from_fn(n, p, |i, j| hh[(i, j)] * w[i][k]);
                let g = linalg::at_b(hw.as_ref(), hh.as_ref(), Par::Seq);
                let zk: Vec<f64> = (0..n).map(|i| z[(i, k)]).collect();
                let hz = linalg::at_b(
                    hw.as_ref(),
                    MatRef::from_column_major_slice(&zk, n, 1),
                    Par::Seq,
                );
                for a in 0..2 {
                    for c in 0..2 {
                        let wgt = pm[a][k] * pm[c][k];
                        for i in 0..p {
                            for j in 0..p {
                                f[(a * p + i, c * p + j)] += wgt * g[(i, j)];
                            }
                        }
                    }
                    for i in 0..p {
                        rhs[(a * p + i, 0)] += pm[a][k] * hz[(i, 0)];
                    }
                }
            }
            let lf = linalg::cholesky_basis(f.as_ref())?;
            linalg::solve_lower(lf.as_ref(), rhs.as_mut(), Par::Seq);
            linalg::solve_lower_t(lf.as_ref(), rhs.as_mut(), Par::Seq);
            beta = [
                (0..p).map(|i| rhs[(i, 0)]).collect(),
                (p..2 * p).map(|i| rhs[(i, 0)]).collect(),
            ];
            // Z ← Ẑ − ĤβP.
            let hb = Mat::from_fn(n, 2, |i, a| {
                (0..p).map(|j| hh[(i, j)] * beta[a][j]).sum::<f64>()
            });
            let hbp = rotate(&hb);
            for k in 0..2 {
                for i in 0..n {
                    z[(i, k)] -= hbp[(i, k)];
                }
            }
        }
        let v = Mat::from_fn(n, 2, |i, k| z[(i, k)] * w[i][k]);
        let mut quad = 0.0;
        let mut logdet = n as f64 * rot.logdet_sigma;
        for i in 0..n {
            for k in 0..2 {
                quad += z[(i, k)] * v[(i, k)];
                logdet -= w[i][k].ln();
            }
        }
        let lml = -0.5 * quad - 0.5 * logdet - n as f64 * (2.0 * std::f64::consts::PI).ln();
        if !lml.is_finite() {
            return Err(GpError::NonFiniteObjective { theta: vec![] });
        }
        // A = Q V Pᵀ.
        let qv = {
            let mut out = Mat::<f64>::zeros(n, 2);
            faer::linalg::matmul::matmul(
                out.as_mut(),
                Accum::Replace,
                spec.q.as_ref(),
                v.as_ref(),
                1.0,
                par,
            );
            out
        };
        let alpha = Mat::from_fn(n, 2, |i, a| qv[(i, 0)] * pm[a][0] + qv[(i, 1)] * pm[a][1]);
        Ok(IcmEval {
            lml,
            beta,
            rot,
            v,
            alpha,
        })
    }

    /// The gradient of [`IcmProblem::evaluate`]'s likelihood at the same point.
    pub fn gradient<K: Kernel>(
        &self,
        kernel: &K,
        spec: &Spectral,
        b: Sym2,
        e: &IcmEval,
    ) -> IcmGradient {
        let n = self.n();
        let par = linalg::par();
        let (pm, rot) = (e.rot.p, e.rot);
        // 2×2 pieces.
        let mut vdv = [[0.0; 2]; 2];
        let mut vv = [[0.0; 2]; 2];
        let mut tr = [0.0; 2];
        let mut ti = [0.0; 2];
        for (i, &d) in spec.d.iter().enumerate() {
            for k in 0..2 {
                for l in 0..2 {
                    vdv[k][l] += e.v[(i, k)] * d * e.v[(i, l)];
                    vv[k][l] += e.v[(i, k)] * e.v[(i, l)];
                }
                let wk = rot.weight(k, d);
                tr[k] += d * wk;
                ti[k] += wk;
            }
        }
        let sandwich = |m: Mat2, t: [f64; 2]| {
            let pmp = mul2(mul2(pm, m), t2(pm));
            let mut o = [[0.0; 2]; 2];
            for a in 0..2 {
                for c in 0..2 {
                    let tt: f64 = (0..2).map(|k| pm[a][k] * pm[c][k] * t[k]).sum();
                    o[a][c] = 0.5 * (pmp[a][c] - tt);
                }
            }
            o
        };
        let gb = sandwich(vdv, tr);
        let gs = sandwich(vv, ti);
        // W = ABAᵀ − Q diag(g) Qᵀ, g = Σₖ λₖwᵢₖ.
        let g: Vec<f64> = spec
            .d
            .iter()
            .map(|&d| rot.lam[0] * rot.weight(0, d) + rot.lam[1] * rot.weight(1, d))
            .collect();
        let qg = Mat::from_fn(n, n, |i, j| spec.q[(i, j)] * g[j]);
        let mut wm = Mat::<f64>::zeros(n, n);
        faer::linalg::matmul::matmul(
            wm.as_mut(),
            Accum::Replace,
            qg.as_ref(),
            spec.q.as_ref().transpose(),
            -1.0,
            par,
        );
        drop(qg);
        let bf = full2(b);
        let ab = Mat::from_fn(n, 2, |i, c| {
            e.alpha[(i, 0)] * bf[0][c] + e.alpha[(i, 1)] * bf[1][c]
        });
        faer::linalg::matmul::matmul(
            wm.as_mut(),
            Accum::Add,
            ab.as_ref(),
            e.alpha.as_ref().transpose(),
            1.0,
            par,
        );
        IcmGradient {
            eta: contract(kernel, self.x, wm.as_ref()),
            b: gb,
            sigma: gs,
        }
    }
}

/// ½⟨W, ∂R/∂ηⱼ⟩ for every kernel parameter (W symmetric; its lower triangle is read), by
/// columns in parallel with a sequential total (deterministic whatever the threads).
fn contract<K: Kernel>(kernel: &K, x: Rows<'_>, w: MatRef<'_, f64>) -> Vec<f64> {
    let n = x.len();
    let np = kernel.n_params();
    let xt = to_columns(x.data, x.dim);
    let xc = Cols::new(&xt, x.dim);
    let parts: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map_init(
            || (vec![0.0; n], vec![0.0; np * n]),
            |(val, grad), j| {
                let len = n - j;
                let (val, grad) = (&mut val[..len], &mut grad[..np * len]);
                kernel.corr_grad_column(xc.range(j, len), x.row(j), val, grad);
                let wcol: Vec<f64> = (j..n).map(|i| w[(i, j)]).collect();
                (0..np)
                    .map(|k| {
                        let gk = &grad[k * len..(k + 1) * len];
                        let off: f64 = gk.iter().zip(&wcol).skip(1).map(|(g, v)| g * v).sum();
                        gk[0] * wcol[0] + 2.0 * off
                    })
                    .collect()
            },
        )
        .collect();
    let mut out = vec![0.0; np];
    for part in &parts {
        for (o, v) in out.iter_mut().zip(part) {
            *o += v;
        }
    }
    out.iter().map(|v| 0.5 * v).collect()
}
