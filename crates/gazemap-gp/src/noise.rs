//! Input-dependent (heteroscedastic) noise: the log noise variance as a linear function of a
//! low-dimensional basis of the input, ln σn²(x) = ln σn² + wᵀψ(x) ([`NoiseBasis`],
//! [`NoiseFunction`]), and the per-point noise ratios the likelihood engines use.
//!
//! **Formulation.** ψ(x) is built on the standardized input z = (x − c)/s (centre c and scale s
//! the training mean and standard deviation per column, fixed at the first fit and stored with
//! the weights): nothing for [`NoiseBasis::Constant`], z for [`NoiseBasis::Linear`], z and ½z²
//! for [`NoiseBasis::Quadratic`]. ψ(c) = 0, so σn is the noise standard deviation at the
//! centre of the data, and w = 0 is the homoscedastic GP exactly. The weights w are fitted
//! jointly with the kernel hyperparameters by maximizing the (exact, or VFE / FITC) marginal
//! likelihood with K + diag(σn²(xᵢ)): in the engines' unit-amplitude form the noise ratio of
//! point i is λᵢ = λ·exp(wᵀψ(xᵢ)), λ = σn²/σf², so σf² is still profiled in closed form and
//! the gradient in w is Σᵢ ψ(xᵢ)·∂L/∂ln λᵢ.
//!
//! **Why a basis and not a second GP.** The most-likely heteroscedastic GP of Kersting et al.
//! (2007) alternates a GP fit with a GP on the log squared residuals and is not guaranteed to
//! converge; the variational heteroscedastic GP of Lázaro-Gredilla & Titsias (2011) needs a
//! second set of inducing-point variational parameters. A smooth parametric log-variance is a
//! single, monotone marginal-likelihood maximization through the same search and the same
//! sparse bound, cheap at prediction (a dot product), and for noise that grows with how far the
//! input is from the centre (the driver turning the head) a quadratic basis already has the
//! right shape. Its limit: the log-variance cannot have more structure than the basis.

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};
use crate::linalg::Rows;

/// The basis ψ of the log noise variance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum NoiseBasis {
    /// One noise level everywhere (the homoscedastic GP).
    #[default]
    Constant,
    /// ln σn²(x) = ln σn² + Σₖ wₖ zₖ (d weights).
    Linear,
    /// ln σn²(x) = ln σn² + Σₖ wₖ zₖ + Σₖ w_{d+k} zₖ²/2 (2d weights): noise that grows (or
    /// shrinks) away from the centre in both directions.
    Quadratic,
}

impl NoiseBasis {
    /// Number of weights for inputs of dimension `dim` (the constant is σn itself).
    pub fn n_weights(self, dim: usize) -> usize {
        match self {
            NoiseBasis::Constant => 0,
            NoiseBasis::Linear => dim,
            NoiseBasis::Quadratic => 2 * dim,
        }
    }

    /// The name used on command lines and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            NoiseBasis::Constant => "constant",
            NoiseBasis::Linear => "linear",
            NoiseBasis::Quadratic => "quadratic",
        }
    }
}

impl std::str::FromStr for NoiseBasis {
    type Err = GpError;
    /// Parses `constant`, `linear` or `quadratic`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "constant" => Ok(Self::Constant),
            "linear" => Ok(Self::Linear),
            "quadratic" => Ok(Self::Quadratic),
            other => Err(GpError::Unsupported(format!(
                "unknown noise basis {other:?} (expected constant, linear or quadratic)"
            ))),
        }
    }
}

/// A fitted (or given) log-noise function: ln σn²(x) = ln σn² + wᵀψ((x − c)/s). σn itself is
/// [`crate::Hyperparameters::sigma_n`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseFunction {
    /// The basis ψ.
    pub basis: NoiseBasis,
    /// Centre c of the standardization (one value per input column).
    pub center: Vec<f64>,
    /// Scale s of the standardization (one positive value per input column).
    pub scale: Vec<f64>,
    /// The weights w ([`NoiseBasis::n_weights`] values).
    pub weights: Vec<f64>,
}

impl NoiseFunction {
    /// The function of `basis` with zero weights (homoscedastic) and the standardization of the
    /// row-major points `x` (`dim` columns): mean and standard deviation per column (a constant
    /// column gets scale 1).
    pub fn standardized(basis: NoiseBasis, x: &[f64], dim: usize) -> Self {
        let n = (x.len() / dim.max(1)).max(1) as f64;
        let mut center = vec![0.0; dim];
        for row in x.chunks_exact(dim) {
            for (c, v) in center.iter_mut().zip(row) {
                *c += v / n;
            }
        }
        let mut var = vec![0.0; dim];
        for row in x.chunks_exact(dim) {
            for ((s, v), c) in var.iter_mut().zip(row).zip(&center) {
                *s += (v - c) * (v - c) / n;
            }
        }
        let scale = var
            .iter()
            .map(|&v| if v > 0.0 { v.sqrt() } else { 1.0 })
            .collect();
        NoiseFunction {
            basis,
            center,
            scale,
            weights: vec![0.0; basis.n_weights(dim)],
        }
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.center.len()
    }

    /// ψ(x) into `out` ([`NoiseBasis::n_weights`] values).
    pub fn features_into(&self, x: &[f64], out: &mut [f64]) {
        let d = self.dim();
        debug_assert_eq!(x.len(), d);
        for k in 0..d {
            let z = (x[k] - self.center[k]) / self.scale[k];
            match self.basis {
                NoiseBasis::Constant => {}
                NoiseBasis::Linear => out[k] = z,
                NoiseBasis::Quadratic => {
                    out[k] = z;
                    out[d + k] = 0.5 * z * z;
                }
            }
        }
    }

    /// wᵀψ(x): ln σn²(x) − ln σn².
    pub fn log_multiplier(&self, x: &[f64]) -> f64 {
        if self.weights.is_empty() {
            return 0.0;
        }
        let mut f = vec![0.0; self.weights.len()];
        self.features_into(x, &mut f);
        f.iter().zip(&self.weights).map(|(a, b)| a * b).sum()
    }

    /// σn²(x)/σn² = exp(wᵀψ(x)).
    pub fn multiplier(&self, x: &[f64]) -> f64 {
        self.log_multiplier(x).exp()
    }

    /// The n×K feature matrix (column-major) of the row-major points `x`.
    pub(crate) fn feature_matrix(&self, x: Rows<'_>) -> Vec<f64> {
        let n = x.len();
        let kf = self.weights.len();
        let mut out = vec![0.0; n * kf];
        let mut f = vec![0.0; kf];
        for i in 0..n {
            self.features_into(x.row(i), &mut f);
            for (k, v) in f.iter().enumerate() {
                out[k * n + i] = *v;
            }
        }
        out
    }

    /// Checks shapes and finiteness against inputs of dimension `dim`.
    pub fn check(&self, dim: usize) -> Result<()> {
        let bad = |name: &str, value: f64, reason| GpError::InvalidParameter {
            name: name.into(),
            value,
            reason,
        };
        if self.center.len() != dim || self.scale.len() != dim {
            return Err(GpError::DimensionMismatch {
                what: "columns of the noise function's standardization vs input dimension",
                expected: dim,
                actual: self.center.len(),
            });
        }
        if self.weights.len() != self.basis.n_weights(dim) {
            return Err(GpError::DimensionMismatch {
                what: "number of noise weights for this noise basis and input dimension",
                expected: self.basis.n_weights(dim),
                actual: self.weights.len(),
            });
        }
        if let Some(c) = self.center.iter().find(|v| !v.is_finite()) {
            return Err(bad("noise.center", *c, "must be finite"));
        }
        if let Some(s) = self.scale.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(bad("noise.scale", *s, "must be finite and > 0"));
        }
        if let Some(w) = self.weights.iter().find(|v| !v.is_finite()) {
            return Err(bad("noise.weights", *w, "must be finite"));
        }
        Ok(())
    }
}

/// The per-point noise ratios λᵢ = λ·exp(Σₖ vₖ ψᵢₖ) of an n×K column-major feature matrix
/// (λ everywhere when K = 0, bit for bit the homoscedastic value).
pub(crate) fn point_ratios(lambda: f64, psi: &[f64], n: usize, v: &[f64]) -> Vec<f64> {
    let mut lam = vec![lambda; n];
    if v.is_empty() {
        return lam;
    }
    debug_assert_eq!(psi.len(), n * v.len());
    let mut e = vec![0.0; n];
    for (k, vk) in v.iter().enumerate() {
        for (ei, p) in e.iter_mut().zip(&psi[k * n..(k + 1) * n]) {
            *ei += vk * p;
        }
    }
    for (l, ei) in lam.iter_mut().zip(e) {
        *l *= ei.exp();
    }
    lam
}

/// The gradient over (ln λ, v) from per-point derivatives gᵢ = ∂L/∂ln λᵢ: (Σ gᵢ, Σ gᵢψᵢₖ…).
pub(crate) fn chain(g: &[f64], psi: &[f64], kf: usize) -> Vec<f64> {
    let n = g.len();
    let mut out = Vec::with_capacity(1 + kf);
    out.push(g.iter().sum());
    for k in 0..kf {
        out.push(
            g.iter()
                .zip(&psi[k * n..(k + 1) * n])
                .map(|(a, b)| a * b)
                .sum(),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_vanish_at_the_centre_and_parse() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let f = NoiseFunction::standardized(NoiseBasis::Quadratic, &x, 2);
        assert_eq!(f.center, [2.0, 3.0]);
        assert_eq!(f.weights.len(), 4);
        let mut out = [1.0; 4];
        f.features_into(&[2.0, 3.0], &mut out);
        assert_eq!(out, [0.0; 4]);
        assert_eq!("linear".parse::<NoiseBasis>().unwrap(), NoiseBasis::Linear);
        assert!("cubic".parse::<NoiseBasis>().is_err());
        assert_eq!(point_ratios(0.5, &[], 3, &[]), [0.5; 3]);
        assert!(f.check(2).is_ok() && f.check(3).is_err());
    }
}
