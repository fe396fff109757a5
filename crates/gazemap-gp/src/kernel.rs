//! Covariance kernels: the [`Kernel`] trait (value and gradient with respect to the
//! log-hyperparameters) and the three built-in stationary kernels, plus [`AnyKernel`], the
//! serializable choice among them that fitted models store.
//!
//! Kernels here are *correlation* functions with unit amplitude, ρ(x, x) = 1. The signal
//! variance σf² multiplies them outside, k(x, x') = σf² ρ(x, x'), so that it can be profiled
//! out of the likelihood in closed form (see the crate docs).

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};

/// A unit-amplitude stationary correlation function ρ(a, b) with log-parametrized
/// hyperparameters η (e.g. η = log ℓ).
///
/// Implementors precompute whatever `set_log_params` allows, because `eval` runs n² times per
/// likelihood evaluation.
pub trait Kernel: Clone + Send + Sync {
    /// Number of log-hyperparameters η.
    fn n_params(&self) -> usize;
    /// Current log-hyperparameters η.
    fn log_params(&self) -> Vec<f64>;
    /// Set the log-hyperparameters; `eta.len() == self.n_params()`.
    fn set_log_params(&mut self, eta: &[f64]);
    /// Names of the hyperparameters, in the order of [`Kernel::log_params`] (before the log).
    fn param_names(&self) -> Vec<String>;
    /// ρ(a, b).
    fn eval(&self, a: &[f64], b: &[f64]) -> f64;
    /// ρ(a, b), writing ∂ρ/∂η into `grad` (length [`Kernel::n_params`]).
    fn eval_grad(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64;
    /// ∂ρ/∂η given `value = ρ(a, b)` already computed; kernels override it to skip the
    /// transcendental function (the default re-evaluates).
    #[inline]
    fn grad_from_value(&self, a: &[f64], b: &[f64], value: f64, grad: &mut [f64]) {
        let _ = value;
        self.eval_grad(a, b, grad);
    }
    /// `out[i] = ρ(xᵢ, c)` for every point of `x` (`out.len() ≥ x.len()`). The built-ins
    /// override it with a vectorized form; the default loops over [`Kernel::eval_grad`].
    fn corr_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64]) {
        pairwise_column(self, x, c, out, None);
    }
    /// [`Kernel::corr_column`] plus ∂ρ/∂ηⱼ into `grad[j·len + i]` (len = `x.len()`).
    fn corr_grad_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64], grad: &mut [f64]) {
        pairwise_column(self, x, c, out, Some(grad));
    }
}

/// The column forms by pairwise calls: the trait's defaults, and the fallback of an ARD kernel
/// whose length scales do not match the points' dimension (paired as far as they go, as `eval`).
fn pairwise_column<K: Kernel>(
    k: &K,
    x: Cols<'_>,
    c: &[f64],
    out: &mut [f64],
    mut grad: Option<&mut [f64]>,
) {
    let (len, np) = (x.len(), k.n_params());
    let mut p = vec![0.0; x.dim];
    let mut g = vec![0.0; np];
    for i in 0..len {
        for (d, pd) in p.iter_mut().enumerate() {
            *pd = x.coord(d)[i];
        }
        out[i] = k.eval_grad(&p, c, &mut g);
        if let Some(gr) = grad.as_deref_mut() {
            for (j, gj) in g.iter().enumerate() {
                gr[j * len + i] = *gj;
            }
        }
    }
}

/// exp(−u) for u ≥ 0 (0 beyond u = 700, where exp(−u) < 1e-304), evaluated in Rust.
///
/// Why not `f64::exp`: profiling the sparse fits showed glibc's `exp` taking ~120 ns per call
/// when interleaved with faer's AVX-512 matrix kernels (≈ 70% of the run time; the same call
/// costs ~5 ns in isolation) — an SSE/AVX transition penalty. This version stays in the
/// caller's instruction encoding and is branch-free, so that loops over it vectorize (see
/// [`Cols`]): Cody–Waite reduction x = k·ln 2 + r, |r| ≤ ln 2 / 2 (k rounded to nearest by the
/// 1.5·2⁵² shift), a degree-13 Taylor polynomial for e^r (truncation < 1e-17 relative;
/// Estrin's scheme), and 2^k from the exponent bits. Accuracy: a few ulp (tested against
/// `f64::exp`).
#[inline(always)]
pub fn exp_neg(u: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has 11 trailing zero bits, so k·LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // Adding 1.5·2⁵² rounds to an integer held in the low mantissa bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let x = -u.min(701.0);
    let shifted = x * LOG2E + SHIFT;
    let kf = shifted - SHIFT;
    let k = (shifted.to_bits() as i64).wrapping_sub(SHIFT.to_bits() as i64);
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    // e^r = Σ_{j≤13} r^j/j!, by Estrin's scheme (pairs, then powers r², r⁴, r⁸): a short
    // dependency chain instead of Horner's 13 sequential steps.
    const C: [f64; 14] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let p1213 = C[12] + C[13] * r;
    let q0 = p01 + p23 * r2;
    let q1 = p45 + p67 * r2;
    let q2 = p89 + p1011 * r2;
    let lo = q0 + q1 * r4;
    let hi = q2 + p1213 * r4;
    let p = lo + hi * r8;
    // k ≥ −1012 here, so 2^k is a normal number.
    let v = p * f64::from_bits((k.wrapping_add(1023) as u64) << 52);
    let v = if u > 700.0 { 0.0 } else { v };
    if u.is_nan() { f64::NAN } else { v }
}

/// Points stored dimension-major — coordinate k of point i at `data[k·stride + start + i]`,
/// for `len` points — the layout in which the block forms of the kernels
/// ([`Kernel::corr_column`]) vectorize: their loops run over points, with SIMD dispatched at
/// run time (AVX2/AVX-512 where the CPU has them, via `pulp`).
#[derive(Debug, Clone, Copy)]
pub struct Cols<'a> {
    data: &'a [f64],
    stride: usize,
    start: usize,
    len: usize,
    dim: usize,
}

impl<'a> Cols<'a> {
    /// A view of all points of a dimension-major buffer of `dim` coordinates.
    ///
    /// # Panics
    /// If `data.len()` is not a multiple of `dim` (a programming error: [`to_columns`] makes
    /// such buffers).
    pub fn new(data: &'a [f64], dim: usize) -> Self {
        assert!(
            dim == 0 || data.len().is_multiple_of(dim),
            "a dimension-major buffer holds dim values per point"
        );
        let stride = data.len().checked_div(dim).unwrap_or(0);
        Self {
            data,
            stride,
            start: 0,
            len: stride,
            dim,
        }
    }
    /// Points `start..start + len` of this view.
    pub fn range(self, start: usize, len: usize) -> Self {
        assert!(start + len <= self.len, "point range out of bounds");
        Self {
            start: self.start + start,
            len,
            ..self
        }
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Number of coordinates per point.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Coordinate k of the points (for kernels implemented outside this crate).
    #[inline(always)]
    pub fn coord(&self, k: usize) -> &'a [f64] {
        let o = k * self.stride + self.start;
        &self.data[o..o + self.len]
    }
}

/// Runs `f` under the best SIMD instruction set the CPU has (pulp's run-time dispatch), with
/// `f`'s body compiled for it: `f` is called through `FnMut`, the closure's own function, which
/// an `#[inline(always)]` closure inlines into pulp's target-feature function. (pulp's own
/// closure path calls `FnOnce::call_once`, a shim that is not inlined, so the kernels' loops
/// ran as baseline SSE2 code.) The arithmetic is the same either way: no FMA contraction.
/// Public for the loops of other crates over struct-of-arrays data (the zone masses' boundary
/// points); `f` must be `#[inline(always)]` and loop over slices.
#[inline(always)]
pub fn vectorized<R>(f: impl FnMut() -> R) -> R {
    struct Op<F>(F);
    impl<R, F: FnMut() -> R> pulp::WithSimd for Op<F> {
        type Output = R;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(mut self, _simd: S) -> R {
            (self.0)()
        }
    }
    pulp::Arch::new().dispatch(Op(f))
}

/// `out[i] = |xᵢ − c|²` for every point of `x`, vectorized (k-means and other distance scans).
pub(crate) fn sq_dist_column(x: Cols<'_>, c: &[f64], out: &mut [f64]) {
    vectorized(
        #[inline(always)]
        || sq_dist_into(x, c, &[1.0], out, None),
    );
}

/// Dimension-major copy of row-major points (`x.len() = n·dim`), for [`Cols::new`].
pub fn to_columns(x: &[f64], dim: usize) -> Vec<f64> {
    let n = x.len().checked_div(dim).unwrap_or(0);
    let mut out = vec![0.0; x.len()];
    for i in 0..n {
        for k in 0..dim {
            out[k * n + i] = x[i * dim + k];
        }
    }
    out
}

/// `out[i] = Σₖ ((xₖᵢ − cₖ)·sₖ)²` with sₖ = `inv_l[k]` (or `inv_l[0]` for every k), and, with
/// `per_dim`, each term into `per_dim[k·len + i]`. Runs inside a SIMD dispatch.
#[inline(always)]
fn sq_dist_into(
    x: Cols<'_>,
    c: &[f64],
    inv_l: &[f64],
    out: &mut [f64],
    per_dim: Option<&mut [f64]>,
) {
    let len = x.len();
    let out = &mut out[..len];
    out.fill(0.0);
    let il = |k: usize| if inv_l.len() == 1 { inv_l[0] } else { inv_l[k] };
    match per_dim {
        None => {
            for (k, &ck) in c.iter().enumerate().take(x.dim) {
                let s = il(k);
                for (o, &xv) in out.iter_mut().zip(x.coord(k)) {
                    // difference first, then scale: no cancellation for large coordinates
                    let t = (xv - ck) * s;
                    *o += t * t;
                }
            }
        }
        Some(pd) => {
            for (k, &ck) in c.iter().enumerate().take(x.dim) {
                let s = il(k);
                let pk = &mut pd[k * len..(k + 1) * len];
                for ((o, p), &xv) in out.iter_mut().zip(pk.iter_mut()).zip(x.coord(k)) {
                    let t = (xv - ck) * s;
                    *p = t * t;
                    *o += t * t;
                }
            }
        }
    }
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Isotropic squared exponential, ρ = exp(−|a − b|² / 2ℓ²); η = [log ℓ].
#[derive(Debug, Clone, PartialEq)]
pub struct SquaredExponential {
    length_scale: f64,
    half_inv_l2: f64,
}

impl SquaredExponential {
    /// A squared-exponential kernel with length scale `length_scale > 0`.
    pub fn new(length_scale: f64) -> Self {
        Self {
            length_scale,
            half_inv_l2: 0.5 / (length_scale * length_scale),
        }
    }
    /// The length scale ℓ.
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }
}

impl Kernel for SquaredExponential {
    fn n_params(&self) -> usize {
        1
    }
    fn log_params(&self) -> Vec<f64> {
        vec![self.length_scale.ln()]
    }
    fn set_log_params(&mut self, eta: &[f64]) {
        *self = Self::new(eta[0].exp());
    }
    fn param_names(&self) -> Vec<String> {
        vec!["length_scale".into()]
    }
    #[inline]
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        exp_neg(sq_dist(a, b) * self.half_inv_l2)
    }
    #[inline]
    fn eval_grad(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let u = sq_dist(a, b) * self.half_inv_l2;
        let v = exp_neg(u);
        // ∂/∂log ℓ of exp(−r²/2ℓ²) = exp(·) · r²/ℓ² = 2u·v
        grad[0] = 2.0 * u * v;
        v
    }
    #[inline]
    fn grad_from_value(&self, a: &[f64], b: &[f64], value: f64, grad: &mut [f64]) {
        grad[0] = 2.0 * sq_dist(a, b) * self.half_inv_l2 * value;
    }
    fn corr_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64]) {
        let h = self.half_inv_l2;
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &[1.0], out, None);
                for o in &mut out[..x.len()] {
                    *o = exp_neg(*o * h);
                }
            },
        );
    }
    fn corr_grad_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64], grad: &mut [f64]) {
        let h = self.half_inv_l2;
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &[1.0], out, None);
                for (o, g) in out[..x.len()].iter_mut().zip(&mut grad[..x.len()]) {
                    let u = *o * h;
                    let v = exp_neg(u);
                    *o = v;
                    *g = 2.0 * u * v;
                }
            },
        );
    }
}

/// Squared exponential with one length scale per input dimension (automatic relevance
/// determination), ρ = exp(−½ Σₖ (aₖ − bₖ)² / ℓₖ²); η = [log ℓ₁, …, log ℓ_d].
#[derive(Debug, Clone, PartialEq)]
pub struct ArdSquaredExponential {
    length_scales: Vec<f64>,
    inv_l: Vec<f64>,
}

impl ArdSquaredExponential {
    /// An ARD squared-exponential kernel with the given positive length scales, one per input
    /// dimension.
    pub fn new(length_scales: Vec<f64>) -> Self {
        let inv_l = length_scales.iter().map(|l| 1.0 / l).collect();
        Self {
            length_scales,
            inv_l,
        }
    }
    /// The length scales ℓₖ.
    pub fn length_scales(&self) -> &[f64] {
        &self.length_scales
    }
}

impl Kernel for ArdSquaredExponential {
    fn n_params(&self) -> usize {
        self.length_scales.len()
    }
    fn log_params(&self) -> Vec<f64> {
        self.length_scales.iter().map(|l| l.ln()).collect()
    }
    fn set_log_params(&mut self, eta: &[f64]) {
        *self = Self::new(eta.iter().map(|e| e.exp()).collect());
    }
    fn param_names(&self) -> Vec<String> {
        (0..self.length_scales.len())
            .map(|k| format!("length_scale[{k}]"))
            .collect()
    }
    #[inline]
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let mut s = 0.0;
        for ((x, y), il) in a.iter().zip(b).zip(&self.inv_l) {
            let t = (x - y) * il;
            s += t * t;
        }
        exp_neg(0.5 * s)
    }
    #[inline]
    fn eval_grad(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let mut s = 0.0;
        for (k, ((x, y), il)) in a.iter().zip(b).zip(&self.inv_l).enumerate() {
            let t = (x - y) * il;
            grad[k] = t * t;
            s += t * t;
        }
        let v = exp_neg(0.5 * s);
        for g in grad.iter_mut() {
            *g *= v;
        }
        v
    }
    #[inline]
    fn grad_from_value(&self, a: &[f64], b: &[f64], value: f64, grad: &mut [f64]) {
        for (k, ((x, y), il)) in a.iter().zip(b).zip(&self.inv_l).enumerate() {
            let t = (x - y) * il;
            grad[k] = t * t * value;
        }
    }
    fn corr_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64]) {
        if self.inv_l.len() != x.dim {
            // a kernel built for another dimension: as `eval` does, pair what there is
            return pairwise_column(self, x, c, out, None);
        }
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &self.inv_l, out, None);
                for o in &mut out[..x.len()] {
                    *o = exp_neg(0.5 * *o);
                }
            },
        );
    }
    fn corr_grad_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64], grad: &mut [f64]) {
        if self.inv_l.len() != x.dim {
            return pairwise_column(self, x, c, out, Some(grad));
        }
        let len = x.len();
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &self.inv_l, out, Some(grad));
                for o in &mut out[..len] {
                    *o = exp_neg(0.5 * *o);
                }
                for gk in grad[..self.inv_l.len() * len].chunks_exact_mut(len) {
                    for (g, v) in gk.iter_mut().zip(&out[..len]) {
                        *g *= v;
                    }
                }
            },
        );
    }
}

/// Isotropic Matérn ν = 5/2, ρ = (1 + s + s²/3) e^(−s) with s = √5 |a − b| / ℓ; η = [log ℓ].
#[derive(Debug, Clone, PartialEq)]
pub struct Matern52 {
    length_scale: f64,
    sqrt5_inv_l: f64,
}

impl Matern52 {
    /// A Matérn 5/2 kernel with length scale `length_scale > 0`.
    pub fn new(length_scale: f64) -> Self {
        Self {
            length_scale,
            sqrt5_inv_l: 5f64.sqrt() / length_scale,
        }
    }
    /// The length scale ℓ.
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }
}

impl Kernel for Matern52 {
    fn n_params(&self) -> usize {
        1
    }
    fn log_params(&self) -> Vec<f64> {
        vec![self.length_scale.ln()]
    }
    fn set_log_params(&mut self, eta: &[f64]) {
        *self = Self::new(eta[0].exp());
    }
    fn param_names(&self) -> Vec<String> {
        vec!["length_scale".into()]
    }
    #[inline]
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let s = sq_dist(a, b).sqrt() * self.sqrt5_inv_l;
        (1.0 + s + s * s / 3.0) * exp_neg(s)
    }
    #[inline]
    fn eval_grad(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let s = sq_dist(a, b).sqrt() * self.sqrt5_inv_l;
        let e = exp_neg(s);
        // dρ/ds = −(s/3)(1 + s)e^(−s) and ds/dlog ℓ = −s.
        grad[0] = s * s * (1.0 + s) * e / 3.0;
        (1.0 + s + s * s / 3.0) * e
    }
    #[inline]
    fn grad_from_value(&self, a: &[f64], b: &[f64], value: f64, grad: &mut [f64]) {
        let s = sq_dist(a, b).sqrt() * self.sqrt5_inv_l;
        // e^(−s) = ρ / (1 + s + s²/3)
        let e = value / (1.0 + s + s * s / 3.0);
        grad[0] = s * s * (1.0 + s) * e / 3.0;
    }
    fn corr_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64]) {
        let q = self.sqrt5_inv_l;
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &[1.0], out, None);
                for o in &mut out[..x.len()] {
                    let s = o.sqrt() * q;
                    *o = (1.0 + s + s * s / 3.0) * exp_neg(s);
                }
            },
        );
    }
    fn corr_grad_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64], grad: &mut [f64]) {
        let q = self.sqrt5_inv_l;
        vectorized(
            #[inline(always)]
            || {
                sq_dist_into(x, c, &[1.0], out, None);
                for (o, g) in out[..x.len()].iter_mut().zip(&mut grad[..x.len()]) {
                    let s = o.sqrt() * q;
                    let e = exp_neg(s);
                    *g = s * s * (1.0 + s) * e / 3.0;
                    *o = (1.0 + s + s * s / 3.0) * e;
                }
            },
        );
    }
}

/// Which kernel family; the name used in options and in serialized models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum KernelKind {
    /// Isotropic squared exponential (the paper's kernel; the default). Serialized as `"se"`.
    #[default]
    #[serde(rename = "se")]
    SquaredExponential,
    /// Squared exponential with one length scale per input (ARD). Serialized as `"ard-se"`.
    #[serde(rename = "ard-se")]
    ArdSquaredExponential,
    /// Isotropic Matérn 5/2. Serialized as `"matern52"`.
    #[serde(rename = "matern52")]
    Matern52,
}

impl KernelKind {
    /// Number of length scales for inputs of dimension `dim`.
    pub fn n_length_scales(self, dim: usize) -> usize {
        match self {
            KernelKind::ArdSquaredExponential => dim,
            _ => 1,
        }
    }
}

impl std::str::FromStr for KernelKind {
    type Err = GpError;
    /// Parses `se`, `ard-se` or `matern52`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "se" => Ok(Self::SquaredExponential),
            "ard-se" => Ok(Self::ArdSquaredExponential),
            "matern52" => Ok(Self::Matern52),
            other => Err(GpError::Unsupported(format!(
                "unknown kernel {other:?} (expected se, ard-se or matern52)"
            ))),
        }
    }
}

/// One of the built-in kernels with its length scales: what the fitting code and fitted models
/// use. Dispatch is a `match` per evaluation, which is negligible next to the `exp`.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyKernel {
    /// See [`SquaredExponential`].
    SquaredExponential(SquaredExponential),
    /// See [`ArdSquaredExponential`].
    ArdSquaredExponential(ArdSquaredExponential),
    /// See [`Matern52`].
    Matern52(Matern52),
}

impl AnyKernel {
    /// Builds a kernel of `kind` with the given length scales (one, or one per dimension for
    /// ARD); checks that they are finite and positive.
    pub fn new(kind: KernelKind, length_scales: &[f64]) -> Result<Self> {
        for &l in length_scales {
            if !(l.is_finite() && l > 0.0) {
                return Err(GpError::InvalidParameter {
                    name: "length_scale".into(),
                    value: l,
                    reason: "must be finite and > 0",
                });
            }
        }
        let single = || -> Result<f64> {
            if length_scales.len() == 1 {
                Ok(length_scales[0])
            } else {
                Err(GpError::DimensionMismatch {
                    what: "number of length scales of an isotropic kernel",
                    expected: 1,
                    actual: length_scales.len(),
                })
            }
        };
        Ok(match kind {
            KernelKind::SquaredExponential => {
                Self::SquaredExponential(SquaredExponential::new(single()?))
            }
            KernelKind::Matern52 => Self::Matern52(Matern52::new(single()?)),
            KernelKind::ArdSquaredExponential => {
                Self::ArdSquaredExponential(ArdSquaredExponential::new(length_scales.to_vec()))
            }
        })
    }
    /// The kernel family.
    pub fn kind(&self) -> KernelKind {
        match self {
            Self::SquaredExponential(_) => KernelKind::SquaredExponential,
            Self::ArdSquaredExponential(_) => KernelKind::ArdSquaredExponential,
            Self::Matern52(_) => KernelKind::Matern52,
        }
    }
    /// The length scales (one entry for isotropic kernels).
    pub fn length_scales(&self) -> Vec<f64> {
        match self {
            Self::SquaredExponential(k) => vec![k.length_scale()],
            Self::ArdSquaredExponential(k) => k.length_scales().to_vec(),
            Self::Matern52(k) => vec![k.length_scale()],
        }
    }
}

impl Kernel for AnyKernel {
    fn n_params(&self) -> usize {
        match self {
            Self::SquaredExponential(k) => k.n_params(),
            Self::ArdSquaredExponential(k) => k.n_params(),
            Self::Matern52(k) => k.n_params(),
        }
    }
    fn log_params(&self) -> Vec<f64> {
        match self {
            Self::SquaredExponential(k) => k.log_params(),
            Self::ArdSquaredExponential(k) => k.log_params(),
            Self::Matern52(k) => k.log_params(),
        }
    }
    fn set_log_params(&mut self, eta: &[f64]) {
        match self {
            Self::SquaredExponential(k) => k.set_log_params(eta),
            Self::ArdSquaredExponential(k) => k.set_log_params(eta),
            Self::Matern52(k) => k.set_log_params(eta),
        }
    }
    fn param_names(&self) -> Vec<String> {
        match self {
            Self::SquaredExponential(k) => k.param_names(),
            Self::ArdSquaredExponential(k) => k.param_names(),
            Self::Matern52(k) => k.param_names(),
        }
    }
    #[inline]
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        match self {
            Self::SquaredExponential(k) => k.eval(a, b),
            Self::ArdSquaredExponential(k) => k.eval(a, b),
            Self::Matern52(k) => k.eval(a, b),
        }
    }
    #[inline]
    fn eval_grad(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        match self {
            Self::SquaredExponential(k) => k.eval_grad(a, b, grad),
            Self::ArdSquaredExponential(k) => k.eval_grad(a, b, grad),
            Self::Matern52(k) => k.eval_grad(a, b, grad),
        }
    }
    #[inline]
    fn grad_from_value(&self, a: &[f64], b: &[f64], value: f64, grad: &mut [f64]) {
        match self {
            Self::SquaredExponential(k) => k.grad_from_value(a, b, value, grad),
            Self::ArdSquaredExponential(k) => k.grad_from_value(a, b, value, grad),
            Self::Matern52(k) => k.grad_from_value(a, b, value, grad),
        }
    }
    fn corr_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64]) {
        match self {
            Self::SquaredExponential(k) => k.corr_column(x, c, out),
            Self::ArdSquaredExponential(k) => k.corr_column(x, c, out),
            Self::Matern52(k) => k.corr_column(x, c, out),
        }
    }
    fn corr_grad_column(&self, x: Cols<'_>, c: &[f64], out: &mut [f64], grad: &mut [f64]) {
        match self {
            Self::SquaredExponential(k) => k.corr_grad_column(x, c, out, grad),
            Self::ArdSquaredExponential(k) => k.corr_grad_column(x, c, out, grad),
            Self::Matern52(k) => k.corr_grad_column(x, c, out, grad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kmeans_of_nothing_is_nothing() {
        assert!(crate::sparse::kmeans_pp(&[], 3, 4, 5, 0).is_empty());
        assert!(crate::sparse::kmeans_pp(&[1.0, 2.0], 2, 0, 5, 0).is_empty());
        assert!(crate::sparse::kmeans_pp(&[1.0, 2.0], 0, 3, 5, 0).is_empty());
    }

    #[test]
    fn exp_neg_matches_std_exp() {
        let mut worst: f64 = 0.0;
        for i in 0..=700_000 {
            let u = i as f64 * 1e-3 + (i % 7) as f64 * 1.3e-4;
            if u > 700.0 {
                break;
            }
            let (a, e) = (exp_neg(u), (-u).exp());
            worst = worst.max(((a - e) / e).abs());
        }
        assert!(
            worst <= 4.0 * f64::EPSILON,
            "worst relative error {worst:e}"
        );
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(701.0), 0.0);
        assert!(exp_neg(f64::NAN).is_nan());
    }

    /// Central finite differences of ρ against `eval_grad`, for each kernel, at a few pairs.
    #[test]
    fn kernel_gradients_match_finite_differences() {
        let a = [0.3, -1.2, 0.7];
        let b = [1.1, 0.4, -0.2];
        let kernels = [
            AnyKernel::new(KernelKind::SquaredExponential, &[0.8]).unwrap(),
            AnyKernel::new(KernelKind::ArdSquaredExponential, &[0.5, 1.3, 2.0]).unwrap(),
            AnyKernel::new(KernelKind::Matern52, &[1.7]).unwrap(),
        ];
        for k in kernels {
            let eta = k.log_params();
            let mut g = vec![0.0; k.n_params()];
            let v = k.eval_grad(&a, &b, &mut g);
            assert!((v - k.eval(&a, &b)).abs() < 1e-15);
            let mut g2 = vec![0.0; k.n_params()];
            k.grad_from_value(&a, &b, v, &mut g2);
            for (x, y) in g.iter().zip(&g2) {
                assert!(
                    (x - y).abs() <= 1e-15 * x.abs().max(1e-300),
                    "grad_from_value {x} vs {y}"
                );
            }
            for j in 0..eta.len() {
                let h = 1e-6;
                let mut kp = k.clone();
                let mut e = eta.clone();
                e[j] += h;
                kp.set_log_params(&e);
                let fp = kp.eval(&a, &b);
                e[j] -= 2.0 * h;
                kp.set_log_params(&e);
                let fm = kp.eval(&a, &b);
                let fd = (fp - fm) / (2.0 * h);
                assert!(
                    (fd - g[j]).abs() < 1e-8,
                    "{:?} param {j}: fd {fd} vs analytic {}",
                    k.kind(),
                    g[j]
                );
            }
            // unit amplitude
            assert_eq!(k.eval(&a, &a), 1.0);
        }
    }

    /// The vectorized column forms agree with the scalar `eval` / `eval_grad` (to a few ulp:
    /// the order of the squared-distance sums and FMA contraction may differ), including a
    /// sub-range of the points and far-apart points where ρ underflows to 0.
    #[test]
    fn column_forms_match_scalar_forms() {
        let dim = 3;
        let rows: Vec<f64> = (0..37 * dim)
            .map(|i| ((i * 7919) % 101) as f64 / 25.0 - 2.0 + if i > 100 { 60.0 } else { 0.0 })
            .collect();
        let c = [0.4, -0.9, 1.3];
        check_columns(&rows, dim, &c);
        // far from the origin relative to ℓ: the difference must come before the scaling
        let far: Vec<f64> = rows.iter().map(|v| v + 1e7).collect();
        check_columns(&far, dim, &[1e7 + 0.4, 1e7 - 0.9, 1e7 + 1.3]);
    }

    fn check_columns(rows: &[f64], dim: usize, c: &[f64]) {
        let cols = to_columns(rows, dim);
        let x = Cols::new(&cols, dim).range(3, 31);
        for k in [
            AnyKernel::new(KernelKind::SquaredExponential, &[0.8]).unwrap(),
            AnyKernel::new(KernelKind::ArdSquaredExponential, &[0.5, 1.3, 2.0]).unwrap(),
            AnyKernel::new(KernelKind::Matern52, &[1.7]).unwrap(),
        ] {
            let np = k.n_params();
            let mut v = vec![0.0; 31];
            let mut v2 = vec![0.0; 31];
            let mut g = vec![0.0; 31 * np];
            k.corr_column(x, c, &mut v);
            k.corr_grad_column(x, c, &mut v2, &mut g);
            let mut gs = vec![0.0; np];
            for i in 0..31 {
                let p = &rows[(3 + i) * dim..(4 + i) * dim];
                let e = k.eval_grad(p, c, &mut gs);
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * b.abs().max(1e-300);
                assert!(
                    close(v[i], e) && close(v2[i], e),
                    "{:?} {i}: {} {} vs {e}",
                    k.kind(),
                    v[i],
                    v2[i]
                );
                for j in 0..np {
                    assert!(close(g[j * 31 + i], gs[j]), "{:?} grad {i} {j}", k.kind());
                }
            }
        }
    }
}
