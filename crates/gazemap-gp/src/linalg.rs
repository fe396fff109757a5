//! Dense linear-algebra helpers on column-major `Vec<f64>` buffers, backed by `faer`:
//! Cholesky A = LLᵀ with bounded jitter escalation, triangular solves, the inverse from a
//! Cholesky factor, and the kernel (cross-)covariance matrices built in parallel.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::error::{GpError, Result};
use crate::kernel::{Cols, Kernel, to_columns};

/// Relative jitters tried in turn when a Cholesky factorization fails: 0, then 1e-10 … 1e-6
/// times the mean diagonal. Bounded so that jitter never silently replaces the noise model.
pub const JITTER_LADDER: [f64; 6] = [0.0, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6];

/// Parallelism for large factorizations and products.
pub(crate) fn par() -> Par {
    Par::rayon(0)
}

/// Row-major input points: row `i` is `data[i*dim..(i+1)*dim]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rows<'a> {
    pub data: &'a [f64],
    pub dim: usize,
}

impl<'a> Rows<'a> {
    pub fn new(data: &'a [f64], dim: usize) -> Self {
        debug_assert!(dim > 0 && data.len().is_multiple_of(dim));
        Self { data, dim }
    }
    #[inline]
    pub fn row(&self, i: usize) -> &'a [f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
    #[inline]
    pub fn len(&self) -> usize {
        self.data.len() / self.dim
    }
}

pub(crate) fn view(a: &[f64], nrows: usize, ncols: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(a, nrows, ncols)
}

pub(crate) fn view_mut(a: &mut [f64], nrows: usize, ncols: usize) -> MatMut<'_, f64> {
    MatMut::from_column_major_slice_mut(a, nrows, ncols)
}

/// Fills the lower triangle (and diagonal) of the n×n column-major `out` with ρ(xᵢ, xⱼ),
/// in parallel over columns. The upper triangle is left untouched.
pub(crate) fn gram_lower<K: Kernel>(kernel: &K, x: Rows<'_>, out: &mut [f64]) {
    let n = x.len();
    let xt = to_columns(x.data, x.dim);
    let xc = Cols::new(&xt, x.dim);
    out.par_chunks_mut(n).enumerate().for_each(|(j, col)| {
        kernel.corr_column(xc.range(j, n - j), x.row(j), &mut col[j..]);
    });
}

/// In-place Cholesky of the lower triangle of the n×n column-major `a`; on failure returns the
/// failing minor.
pub(crate) fn cholesky_in_place(
    a: &mut [f64],
    n: usize,
    par: Par,
) -> std::result::Result<(), usize> {
    cholesky_in_place_mat(view_mut(a, n, n), par)
}

/// In-place Cholesky of the lower triangle of the square `a` (the strict upper triangle is left
/// as it was); on failure returns the failing minor.
pub(crate) fn cholesky_in_place_mat(
    a: MatMut<'_, f64>,
    par: Par,
) -> std::result::Result<(), usize> {
    let n = a.nrows();
    assert_eq!(a.ncols(), n, "Cholesky of a non-square matrix");
    let mut buf = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
        n,
        par,
        Default::default(),
    ));
    let stack = MemStack::new(&mut buf);
    match llt::factor::cholesky_in_place(a, Default::default(), par, stack, Default::default()) {
        Ok(_) => Ok(()),
        Err(llt::factor::LltError::NonPositivePivot { index }) => Err(index),
    }
}

/// Builds a matrix with `build(buffer, jitter)` (which must write the lower triangle, adding
/// `jitter` to the diagonal), and factors it, escalating along [`JITTER_LADDER`] (scaled by
/// `diag_scale`). Returns the factor (lower triangle valid) and the relative jitter used.
pub(crate) fn cholesky_with_jitter(
    n: usize,
    diag_scale: f64,
    par: Par,
    mut build: impl FnMut(&mut [f64], f64),
) -> Result<(Vec<f64>, f64)> {
    let mut a = vec![0.0; n * n];
    let mut last_minor = 0;
    for &rel in &JITTER_LADDER {
        build(&mut a, rel * diag_scale);
        match cholesky_in_place(&mut a, n, par) {
            Ok(()) => return Ok((a, rel)),
            Err(minor) => last_minor = minor,
        }
    }
    Err(GpError::NotPositiveDefinite {
        minor: last_minor,
        size: n,
        jitter: JITTER_LADDER[JITTER_LADDER.len() - 1],
    })
}

/// Cholesky of the small p×p matrix A = HᵀC⁻¹H (lower factor, upper zeroed), failing with
/// [`GpError::RankDeficientBasis`] at the first column whose pivot carries less than 1e-10 of its
/// diagonal (Lᵢᵢ² < 1e-10·Aᵢᵢ): a numerically rank-deficient basis is then reported, not
/// silently given huge β.
pub(crate) fn cholesky_basis(a: &[f64], p: usize) -> Result<Vec<f64>> {
    let mut l = a.to_vec();
    cholesky_in_place(&mut l, p, Par::Seq)
        .map_err(|minor| GpError::RankDeficientBasis { minor })?;
    zero_upper(&mut l, p);
    for i in 0..p {
        if l[i * p + i] * l[i * p + i] < 1e-10 * a[i * p + i] {
            return Err(GpError::RankDeficientBasis { minor: i });
        }
    }
    Ok(l)
}

/// Σ log Lᵢᵢ of an n×n factor.
pub(crate) fn half_logdet(l: &[f64], n: usize) -> f64 {
    (0..n).map(|i| l[i * n + i].ln()).sum()
}

/// Solves L X = B in place (B is n×k column-major).
pub(crate) fn solve_lower(l: &[f64], n: usize, b: &mut [f64], k: usize, par: Par) {
    if k == 0 || n == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        view(l, n, n),
        view_mut(b, n, k),
        par,
    );
}

/// Solves Lᵀ X = B in place (B is n×k column-major).
pub(crate) fn solve_lower_t(l: &[f64], n: usize, b: &mut [f64], k: usize, par: Par) {
    if k == 0 || n == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        view(l, n, n).transpose(),
        view_mut(b, n, k),
        par,
    );
}

/// The lower triangle (diagonal included) of (LLᵀ)⁻¹ from the factor L; the strict upper
/// triangle is zero. For callers that read only the lower triangle (the exact gradient's trace
/// terms), it saves the strided copy into the upper triangle a full inverse needs.
pub(crate) fn inverse_lower_from_factor(l: &[f64], n: usize, par: Par) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    let mut buf = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, par));
    let stack = MemStack::new(&mut buf);
    llt::inverse::inverse(view_mut(&mut out, n, n), view(l, n, n), par, stack);
    out
}

/// (LLᵀ)⁻¹ from the lower factor L (square); the full symmetric matrix is returned.
pub(crate) fn inverse_from_factor_mat(l: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let n = l.nrows();
    assert_eq!(l.ncols(), n, "inverse from a non-square factor");
    let mut out = Mat::zeros(n, n);
    let mut buf = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, par));
    let stack = MemStack::new(&mut buf);
    llt::inverse::inverse(out.as_mut(), l, par, stack);
    for j in 0..n {
        for i in j + 1..n {
            out[(j, i)] = out[(i, j)];
        }
    }
    out
}

/// Zeroes the strict upper triangle (so a factor can be stored or multiplied as a full matrix).
pub(crate) fn zero_upper(a: &mut [f64], n: usize) {
    for j in 0..n {
        for v in &mut a[j * n..j * n + j] {
            *v = 0.0;
        }
    }
}

/// C = Aᵀ B for column-major A (r×p) and B (r×q): returns p×q.
pub(crate) fn at_b(a: &[f64], b: &[f64], r: usize, p: usize, q: usize, par: Par) -> Vec<f64> {
    let mut out = vec![0.0; p * q];
    if r == 0 {
        return out;
    }
    faer::linalg::matmul::matmul(
        view_mut(&mut out, p, q),
        faer::Accum::Replace,
        view(a, r, p).transpose(),
        view(b, r, q),
        1.0,
        par,
    );
    out
}

/// Dot product.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs_and_reports_failing_minor() {
        // A = [[4,2,0],[2,5,1],[0,1,3]] (column-major, symmetric)
        let a0 = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];
        let mut a = a0;
        cholesky_in_place(&mut a, 3, Par::Seq).unwrap();
        zero_upper(&mut a, 3);
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| a[k * 3 + i] * a[k * 3 + j]).sum();
                assert!(
                    (v - a0[j * 3 + i]).abs() < 1e-14,
                    "({i},{j}): {v} vs {}",
                    a0[j * 3 + i]
                );
            }
        }
        // indefinite at the second minor
        let mut b = [1.0, 2.0, 2.0, 1.0];
        assert_eq!(cholesky_in_place(&mut b, 2, Par::Seq), Err(1));
    }

    #[test]
    fn jitter_is_bounded_then_not_positive_definite() {
        // [[1, 2], [2, 1]] is indefinite: no bounded jitter helps.
        let e = cholesky_with_jitter(2, 1.0, Par::Seq, |a, j| {
            a.copy_from_slice(&[1.0 + j, 2.0, 2.0, 1.0 + j]);
        })
        .unwrap_err();
        assert_eq!(
            e,
            GpError::NotPositiveDefinite {
                minor: 1,
                size: 2,
                jitter: 1e-6
            }
        );
        // [[1, 1], [1, 1]] is singular but PSD: the smallest jitter rescues it and is reported.
        let (_, jit) = cholesky_with_jitter(2, 1.0, Par::Seq, |a, j| {
            a.copy_from_slice(&[1.0 + j, 1.0, 1.0, 1.0 + j]);
        })
        .unwrap();
        assert_eq!(jit, 1e-10);
    }

    #[test]
    fn inverse_lower_from_factor_is_the_inverse_s_lower_triangle() {
        let a0 = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];
        let mut l = a0;
        cholesky_in_place(&mut l, 3, Par::Seq).unwrap();
        let mut inv = inverse_lower_from_factor(&l, 3, Par::Seq);
        for j in 0..3 {
            for i in 0..j {
                assert_eq!(inv[j * 3 + i], 0.0, "strict upper triangle ({i},{j})");
                inv[j * 3 + i] = inv[i * 3 + j];
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| a0[k * 3 + i] * inv[j * 3 + k]).sum();
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((v - e).abs() < 1e-14);
            }
        }
    }
}
