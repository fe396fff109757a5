//! Dense linear-algebra helpers on faer matrices (`Mat` / `MatRef` / `MatMut`, so every
//! factor carries its shape and a mismatch panics instead of reading the wrong numbers):
//! Cholesky A = LLᵀ with bounded jitter escalation, triangular solves, the inverse from a
//! Cholesky factor, and the kernel correlation matrix built in parallel.

use std::sync::Mutex;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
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

/// Fills the lower triangle (and diagonal) of the square `out` (n×n, n = the number of points)
/// with ρ(xᵢ, xⱼ), in parallel over columns. The strict upper triangle is left untouched.
pub(crate) fn gram_lower<K: Kernel>(kernel: &K, x: Rows<'_>, out: MatMut<'_, f64>) {
    let n = x.len();
    assert_eq!(
        (out.nrows(), out.ncols()),
        (n, n),
        "Gram matrix of {n} points"
    );
    let xt = to_columns(x.data, x.dim);
    let xc = Cols::new(&xt, x.dim);
    out.par_col_iter_mut().enumerate().for_each(|(j, col)| {
        let col = col
            .try_as_col_major_mut()
            .expect("a dense matrix's columns are contiguous")
            .as_slice_mut();
        kernel.corr_column(xc.range(j, n - j), x.row(j), &mut col[j..]);
    });
}

/// In-place Cholesky of the lower triangle of the square `a` (the strict upper triangle is left
/// as it was); on failure returns the failing minor.
pub(crate) fn cholesky_in_place(a: MatMut<'_, f64>, par: Par) -> std::result::Result<(), usize> {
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

/// Builds an n×n matrix with `build(matrix, jitter)` (which must write the lower triangle,
/// adding `jitter` to the diagonal), and factors it, escalating along [`JITTER_LADDER`] (scaled
/// by `diag_scale`). Returns the lower factor (strict upper triangle zero) and the relative
/// jitter used.
pub(crate) fn cholesky_with_jitter(
    n: usize,
    diag_scale: f64,
    par: Par,
    build: impl FnMut(MatMut<'_, f64>, f64),
) -> Result<(Mat<f64>, f64)> {
    let mut scratch = Scratch::default();
    cholesky_with_jitter_into(Mat::zeros(n, n), diag_scale, par, &mut scratch, build)
        .map_err(|(e, _)| e)
}

/// [`cholesky_with_jitter`] in the given square buffer `a` (its previous content is
/// irrelevant: `build` overwrites the lower triangle, the strict upper triangle is zeroed),
/// with the factorization's scratch from `scratch`; on failure the buffer is handed back with
/// the error, so that a caller reusing buffers keeps it.
pub(crate) fn cholesky_with_jitter_into(
    mut a: Mat<f64>,
    diag_scale: f64,
    par: Par,
    scratch: &mut Scratch,
    mut build: impl FnMut(MatMut<'_, f64>, f64),
) -> std::result::Result<(Mat<f64>, f64), (GpError, Mat<f64>)> {
    let n = a.nrows();
    assert_eq!(a.ncols(), n, "Cholesky of a non-square matrix");
    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default());
    let mut last_minor = 0;
    for &rel in &JITTER_LADDER {
        build(a.as_mut(), rel * diag_scale);
        let stack = scratch.stack(req);
        match llt::factor::cholesky_in_place(
            a.as_mut(),
            Default::default(),
            par,
            stack,
            Default::default(),
        ) {
            Ok(_) => {
                zero_upper(a.as_mut());
                return Ok((a, rel));
            }
            Err(llt::factor::LltError::NonPositivePivot { index }) => last_minor = index,
        }
    }
    Err((
        GpError::NotPositiveDefinite {
            minor: last_minor,
            size: n,
            jitter: JITTER_LADDER[JITTER_LADDER.len() - 1],
        },
        a,
    ))
}

/// Process-wide cache of large square buffers (exact GPs' n×n factors and inverses), shared by
/// every fit of the process: the buffers of a finished fit (and of a dropped model's factor)
/// serve the next fit instead of going back to the allocator. glibc keeps freed blocks just
/// under its 32 MiB mmap cap (a 2000×2000 matrix is 32 MB) in its heaps and per-thread arenas,
/// so churning them across the 64 fits of a `paper` evaluation raised its peak RSS far above
/// the live memory; with the cache, the peak is what the fits running at once need.
static SQUARE_POOL: Mutex<Vec<Mat<f64>>> = Mutex::new(Vec::new());
/// At most this many cached buffers, and only matrices of at least `POOLED_MIN_ELEMENTS`
/// elements (smaller ones are cheap to allocate and come from the allocator's small bins).
const SQUARE_POOL_MAX: usize = 8;
const POOLED_MIN_ELEMENTS: usize = 1 << 17;
/// Cached scratch buffers (faer's inverse needs an n×n temporary), at most this many.
static SCRATCH_POOL: Mutex<Vec<(MemBuffer, StackReq)>> = Mutex::new(Vec::new());
const SCRATCH_POOL_MAX: usize = 4;

/// An n×n matrix of arbitrary content from the cache (zeros when none fits): the caller
/// overwrites what it reads.
pub(crate) fn take_square(n: usize) -> Mat<f64> {
    if n * n >= POOLED_MIN_ELEMENTS {
        let mut pool = SQUARE_POOL.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = pool.iter().position(|m| m.nrows() == n && m.ncols() == n) {
            return pool.swap_remove(i);
        }
    }
    Mat::zeros(n, n)
}

/// Hands a square matrix to the cache (dropped when small, not square, or the cache is full;
/// when full, the oldest buffer makes room, so that the cache follows the current size).
pub(crate) fn give_square(m: Mat<f64>) {
    if m.nrows() != m.ncols() || m.nrows() * m.ncols() < POOLED_MIN_ELEMENTS {
        return;
    }
    let mut pool = SQUARE_POOL.lock().unwrap_or_else(|e| e.into_inner());
    if pool.len() >= SQUARE_POOL_MAX {
        pool.remove(0);
    }
    pool.push(m);
}

/// A reusable scratch buffer for faer's factorizations and inverses, grown on demand (faer's
/// inverse needs an n×n temporary: 32 MB at n = 2000, which an exact fit would otherwise
/// allocate at every gradient).
#[derive(Default)]
pub(crate) struct Scratch {
    buf: Option<(MemBuffer, StackReq)>,
}

impl Scratch {
    /// A stack of at least `req`, reusing the buffer when it is large enough (or a cached one
    /// of a finished fit).
    pub fn stack(&mut self, req: StackReq) -> &mut MemStack {
        if self.buf.is_none() {
            let mut pool = SCRATCH_POOL.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(i) = pool.iter().position(|(_, have)| have.or(req) == *have) {
                self.buf = Some(pool.swap_remove(i));
            }
        }
        let grow = match &self.buf {
            Some((_, have)) => have.or(req) != *have,
            None => true,
        };
        if grow {
            let have = self.buf.take().map_or(req, |(_, have)| have.or(req));
            self.buf = Some((MemBuffer::new(have), have));
        }
        let (buf, _) = self.buf.as_mut().expect("allocated above");
        MemStack::new(buf)
    }
}

impl Drop for Scratch {
    /// A large scratch buffer goes to the process-wide cache for the next fit.
    fn drop(&mut self) {
        if let Some((buf, have)) = self.buf.take()
            && have.size_bytes() >= POOLED_MIN_ELEMENTS * 8
        {
            let mut pool = SCRATCH_POOL.lock().unwrap_or_else(|e| e.into_inner());
            if pool.len() >= SCRATCH_POOL_MAX {
                pool.remove(0);
            }
            pool.push((buf, have));
        }
    }
}

/// Cholesky of the small p×p matrix A = HᵀC⁻¹H (lower factor, upper zeroed), failing with
/// [`GpError::RankDeficientBasis`] at the first column whose pivot carries less than 1e-10 of its
/// diagonal (Lᵢᵢ² < 1e-10·Aᵢᵢ): a numerically rank-deficient basis is then reported, not
/// silently given huge β.
pub(crate) fn cholesky_basis(a: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let p = a.nrows();
    let mut l = a.to_owned();
    cholesky_in_place(l.as_mut(), Par::Seq)
        .map_err(|minor| GpError::RankDeficientBasis { minor })?;
    zero_upper(l.as_mut());
    for i in 0..p {
        if l[(i, i)] * l[(i, i)] < 1e-10 * a[(i, i)] {
            return Err(GpError::RankDeficientBasis { minor: i });
        }
    }
    Ok(l)
}

/// Σ log Lᵢᵢ of a square factor.
pub(crate) fn half_logdet(l: MatRef<'_, f64>) -> f64 {
    assert_eq!(
        l.nrows(),
        l.ncols(),
        "log-determinant of a non-square factor"
    );
    (0..l.nrows()).map(|i| l[(i, i)].ln()).sum()
}

/// Solves L X = B in place (L n×n lower, B n×k).
pub(crate) fn solve_lower(l: MatRef<'_, f64>, b: MatMut<'_, f64>, par: Par) {
    check_solve(l, b.as_ref());
    if b.ncols() == 0 || b.nrows() == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, b, par);
}

/// Solves Lᵀ X = B in place (L n×n lower, B n×k).
pub(crate) fn solve_lower_t(l: MatRef<'_, f64>, b: MatMut<'_, f64>, par: Par) {
    check_solve(l, b.as_ref());
    if b.ncols() == 0 || b.nrows() == 0 {
        return;
    }
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), b, par);
}

fn check_solve(l: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    assert!(
        l.nrows() == l.ncols() && l.nrows() == b.nrows(),
        "triangular solve: factor {}×{}, right-hand sides {}×{}",
        l.nrows(),
        l.ncols(),
        b.nrows(),
        b.ncols()
    );
}

/// The lower triangle (diagonal included) of (LLᵀ)⁻¹ from the square lower factor L; the strict
/// upper triangle is zero. For callers that read only the lower triangle (the exact gradient's
/// trace terms), it saves the strided copy into the upper triangle a full inverse needs.
pub(crate) fn inverse_lower_from_factor(l: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let n = l.nrows();
    let mut out = Mat::zeros(n, n);
    inverse_lower_into(out.as_mut(), l, par, &mut Scratch::default());
    out
}

/// [`inverse_lower_from_factor`] into the square `out` (any previous content is overwritten:
/// the lower triangle by the inverse, the strict upper triangle by zeros), with the inverse's
/// n×n temporary from `scratch`.
pub(crate) fn inverse_lower_into(
    mut out: MatMut<'_, f64>,
    l: MatRef<'_, f64>,
    par: Par,
    scratch: &mut Scratch,
) {
    let n = l.nrows();
    assert_eq!(l.ncols(), n, "inverse from a non-square factor");
    assert_eq!(
        (out.nrows(), out.ncols()),
        (n, n),
        "inverse of a {n}×{n} factor into a {}×{} matrix",
        out.nrows(),
        out.ncols()
    );
    let stack = scratch.stack(llt::inverse::inverse_scratch::<f64>(n, par));
    llt::inverse::inverse(out.as_mut(), l, par, stack);
    zero_upper(out);
}

/// (LLᵀ)⁻¹ from the square lower factor L; the full symmetric matrix is returned.
pub(crate) fn inverse_from_factor(l: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = inverse_lower_from_factor(l, par);
    let n = out.nrows();
    for j in 0..n {
        for i in j + 1..n {
            out[(j, i)] = out[(i, j)];
        }
    }
    out
}

/// Zeroes the strict upper triangle (so a factor can be stored or multiplied as a full matrix).
pub(crate) fn zero_upper(mut a: MatMut<'_, f64>) {
    for j in 0..a.ncols() {
        for i in 0..j.min(a.nrows()) {
            a[(i, j)] = 0.0;
        }
    }
}

/// Aᵀ B for A r×p and B r×q (the same rows; a mismatch panics): p×q.
pub(crate) fn at_b(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    assert_eq!(
        a.nrows(),
        b.nrows(),
        "AᵀB: A has {} rows, B {}",
        a.nrows(),
        b.nrows()
    );
    let mut out = Mat::zeros(a.ncols(), b.ncols());
    if a.nrows() == 0 {
        return out;
    }
    faer::linalg::matmul::matmul(
        out.as_mut(),
        faer::Accum::Replace,
        a.transpose(),
        b,
        1.0,
        par,
    );
    out
}

/// Dot product of two slices of the same length (a mismatch panics).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "dot product of unequal lengths");
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The contiguous storage of column `j` of a dense matrix.
#[inline]
pub(crate) fn col(a: MatRef<'_, f64>, j: usize) -> &[f64] {
    a.col(j)
        .try_as_col_major()
        .expect("a dense matrix's columns are contiguous")
        .as_slice()
}

#[cfg(test)]
mod tests {
    use super::*;

    const A0: [f64; 9] = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];

    fn a0() -> Mat<f64> {
        // A = [[4,2,0],[2,5,1],[0,1,3]] (symmetric)
        MatRef::from_column_major_slice(&A0, 3, 3).to_owned()
    }

    #[test]
    fn cholesky_reconstructs_and_reports_failing_minor() {
        let mut a = a0();
        cholesky_in_place(a.as_mut(), Par::Seq).unwrap();
        zero_upper(a.as_mut());
        let llt = &a * a.transpose();
        for i in 0..3 {
            for j in 0..3 {
                let v = llt[(i, j)];
                assert!(
                    (v - A0[j * 3 + i]).abs() < 1e-14,
                    "({i},{j}): {v} vs {}",
                    A0[j * 3 + i]
                );
            }
        }
        // indefinite at the second minor
        let mut b = MatRef::from_column_major_slice(&[1.0, 2.0, 2.0, 1.0], 2, 2).to_owned();
        assert_eq!(cholesky_in_place(b.as_mut(), Par::Seq), Err(1));
    }

    #[test]
    fn jitter_is_bounded_then_not_positive_definite() {
        // [[1, 2], [2, 1]] is indefinite: no bounded jitter helps.
        let e = cholesky_with_jitter(2, 1.0, Par::Seq, |mut a, j| {
            a.copy_from(MatRef::from_column_major_slice(
                &[1.0 + j, 2.0, 2.0, 1.0 + j],
                2,
                2,
            ));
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
        let (l, jit) = cholesky_with_jitter(2, 1.0, Par::Seq, |mut a, j| {
            a.copy_from(MatRef::from_column_major_slice(
                &[1.0 + j, 1.0, 1.0, 1.0 + j],
                2,
                2,
            ));
        })
        .unwrap();
        assert_eq!(jit, 1e-10);
        assert_eq!(l[(0, 1)], 0.0, "the factor's strict upper triangle is zero");
    }

    #[test]
    fn inverse_lower_from_factor_is_the_inverse_s_lower_triangle() {
        let mut l = a0();
        cholesky_in_place(l.as_mut(), Par::Seq).unwrap();
        let mut inv = inverse_lower_from_factor(l.as_ref(), Par::Seq);
        for j in 0..3 {
            for i in 0..j {
                assert_eq!(inv[(i, j)], 0.0, "strict upper triangle ({i},{j})");
                inv[(i, j)] = inv[(j, i)];
            }
        }
        assert_eq!(inv, inverse_from_factor(l.as_ref(), Par::Seq));
        let eye = a0() * &inv;
        for i in 0..3 {
            for j in 0..3 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((eye[(i, j)] - e).abs() < 1e-14);
            }
        }
    }

    /// Shapes are checked: a right-hand side with the wrong number of rows, or a product of
    /// matrices with different row counts, is a panic, not a silently wrong number.
    #[test]
    #[should_panic(expected = "triangular solve")]
    fn solve_with_a_wrong_shape_panics() {
        let l = Mat::<f64>::identity(3, 3);
        let mut b = Mat::<f64>::zeros(4, 1);
        solve_lower(l.as_ref(), b.as_mut(), Par::Seq);
    }

    #[test]
    #[should_panic(expected = "AᵀB")]
    fn product_with_a_wrong_shape_panics() {
        at_b(
            Mat::<f64>::zeros(3, 2).as_ref(),
            Mat::<f64>::zeros(4, 1).as_ref(),
            Par::Seq,
        );
    }
}
