//! The prediction state every method shares ([`Predictor`]: centres, weights, β and the
//! triangular factors as shaped faer matrices) and the prediction of one block of points (the
//! formulas are in [`super`]).

use faer::{Mat, MatMut, MatRef, Par};

use crate::data::Basis;
use crate::kernel::{AnyKernel, Cols, Kernel, to_columns};
use crate::linalg::{self, Rows};

/// Block size of batched prediction.
pub(crate) const BLOCK: usize = 128;

/// The prediction state shared by every method (see the module docs of [`super`] for the
/// formulas). With m centres and p basis functions: `l` and `l_b` are m×m, `marginal` holds G
/// (m×p) and L_A (p×p).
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
    /// The input-dependent noise: the noise variance at x is `noise_var`·exp(wᵀψ(x)).
    pub noise: Option<crate::noise::NoiseFunction>,
    pub basis: Basis,
    pub beta: Vec<f64>,
    /// m×m lower factor L.
    pub l: Mat<f64>,
    /// m×m lower factor L_B (sparse methods).
    pub l_b: Option<Mat<f64>>,
    /// (G m×p, L_A p×p) for marginal β.
    pub marginal: Option<(Mat<f64>, Mat<f64>)>,
}

impl Drop for Predictor {
    /// A large factor's storage goes to the process-wide cache of square buffers, where the
    /// next exact fit takes it (see [`linalg::give_square`]).
    fn drop(&mut self) {
        linalg::give_square(std::mem::replace(&mut self.l, Mat::new()));
    }
}

impl Predictor {
    /// The dimension-major copy of row-major centres, for `centers_cols`.
    pub fn columns(centers: &[f64], dim: usize) -> Vec<f64> {
        to_columns(centers, dim)
    }
    pub(super) fn m(&self) -> usize {
        self.weights.len()
    }
    pub(super) fn p(&self) -> usize {
        self.beta.len()
    }
    /// The noise variance at the point `x`.
    pub(super) fn noise_var_at(&self, x: &[f64]) -> f64 {
        match &self.noise {
            Some(f) => self.noise_var * f.multiplier(x),
            None => self.noise_var,
        }
    }

    /// Checks that the factors have the shapes of m centres and p basis functions (a model
    /// assembled or decoded with a wrong shape panics here, in a test, rather than predicting
    /// from the wrong numbers).
    pub(crate) fn assert_shapes(&self) {
        let (m, p) = (self.m(), self.p());
        assert_eq!(self.centers.len(), m * self.dim, "centres vs weights");
        assert_eq!((self.l.nrows(), self.l.ncols()), (m, m), "factor L");
        if let Some(l_b) = &self.l_b {
            assert_eq!((l_b.nrows(), l_b.ncols()), (m, m), "factor L_B");
        }
        if let Some((g, l_a)) = &self.marginal {
            assert_eq!((g.nrows(), g.ncols()), (m, p), "marginal-β G");
            assert_eq!((l_a.nrows(), l_a.ncols()), (p, p), "marginal-β L_A");
        }
    }

    /// Predicts a block of points (row-major), sequential inside; `h_custom` is the block's
    /// b×p user basis (row-major) for `Basis::Custom`.
    pub(super) fn predict_block(
        &self,
        x: Rows<'_>,
        h_custom: &[f64],
        out: (&mut [f64], &mut [f64]),
    ) {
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
        let basis_row = |t: usize, hrow: &mut [f64]| {
            let hc = if self.basis == Basis::Custom {
                &h_custom[t * p..(t + 1) * p]
            } else {
                &[][..]
            };
            self.basis.eval_into(x.row(t), hc, hrow);
        };
        for t in 0..b {
            basis_row(t, &mut hrow);
            mean[t] =
                linalg::dot(&hrow, &self.beta) + linalg::dot(&v[t * m..(t + 1) * m], &self.weights);
        }
        linalg::solve_lower(
            self.l.as_ref(),
            MatMut::from_column_major_slice_mut(&mut v, m, b),
            Par::Seq,
        );
        let mut acc: Vec<f64> = (0..b)
            .map(|t| {
                let c = &v[t * m..(t + 1) * m];
                1.0 - linalg::dot(c, c)
            })
            .collect();
        if let Some((g, l_a)) = &self.marginal {
            // R = h* − Gᵀv (p×b), then |L_A⁻¹R|².
            let mut r = linalg::at_b(
                g.as_ref(),
                MatRef::from_column_major_slice(&v, m, b),
                Par::Seq,
            );
            for t in 0..b {
                basis_row(t, &mut hrow);
                for k in 0..p {
                    r[(k, t)] = hrow[k] - r[(k, t)];
                }
            }
            linalg::solve_lower(l_a.as_ref(), r.as_mut(), Par::Seq);
            for (t, a) in acc.iter_mut().enumerate() {
                let c = linalg::col(r.as_ref(), t);
                *a += linalg::dot(c, c);
            }
        }
        if let Some(l_b) = &self.l_b {
            linalg::solve_lower(
                l_b.as_ref(),
                MatMut::from_column_major_slice_mut(&mut v, m, b),
                Par::Seq,
            );
            for (t, a) in acc.iter_mut().enumerate() {
                let c = &v[t * m..(t + 1) * m];
                *a += linalg::dot(c, c);
            }
        }
        for (vl, a) in var_latent.iter_mut().zip(acc) {
            *vl = (self.sigma_f2 * a).max(0.0);
        }
    }
}
