//! The standard normal quantile Φ⁻¹ and the z of a central interval, for the predictive
//! intervals (std has no `erf`): Acklam's approximation refined by one Halley step on an
//! accurate Φ.

use crate::error::{GpError, Result};

/// The α of the predictive intervals unless one is given: the central 95% (`gazemap gpr
/// predict --alpha`).
pub const DEFAULT_INTERVAL_ALPHA: f64 = 0.05;

/// z with P(|Z| ≤ z) = 1 − α for a standard normal Z.
pub fn interval_z(alpha: f64) -> Result<f64> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(GpError::InvalidParameter {
            name: "alpha".into(),
            value: alpha,
            reason: "must be in (0, 1)",
        });
    }
    // Through the lower tail: 1 − α/2 rounds to 1 for α < 1e-16 (the quantile was NaN then).
    Ok(-normal_quantile(alpha / 2.0))
}

/// Standard normal quantile Φ⁻¹(p), p ∈ (0, 1): Acklam's rational approximation (relative error
/// < 1.2e-9) refined by one Halley step on an accurate Φ (series / continued fraction; std has
/// no `erf`). Accurate to ~1e-12 (tested against SciPy's `norm.ppf`).
pub fn normal_quantile(p: f64) -> f64 {
    if p > 0.5 {
        // 1 − p is exact here (Sterbenz), and the lower tail of Φ is computed accurately.
        return -normal_quantile(1.0 - p);
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let plow = 0.02425;
    let x = if p < plow {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - plow {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step: e = Φ(x) − p.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Standard normal CDF by the Taylor series of erf for |x| < 3 and the continued fraction of
/// the Mills ratio beyond (each accurate to ~1e-14 relative in its range).
fn normal_cdf(x: f64) -> f64 {
    if x.abs() < 3.0 {
        // Φ(x) = ½ + φ(x)·Σ x^(2k+1)/(1·3·…·(2k+1))
        let mut term = x;
        let mut sum = x;
        let x2 = x * x;
        let mut k = 1.0;
        while term.abs() > 1e-17 * sum.abs() {
            term *= x2 / (2.0 * k + 1.0);
            sum += term;
            k += 1.0;
        }
        0.5 + sum * (-x2 / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt()
    } else {
        // Lentz continued fraction for the Mills ratio.
        let t = x.abs();
        let mut f = t;
        for k in (1..200).rev() {
            f = t + k as f64 / f;
        }
        let tail = (-t * t / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt() / f;
        if x > 0.0 { 1.0 - tail } else { tail }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned standard normal quantiles (scipy.stats.norm.ppf, SciPy 1.17).
    #[test]
    fn normal_quantile_matches_scipy() {
        for (p, z) in [
            (0.975, 1.959963984540054),
            (0.5, 0.0),
            (0.995, 2.5758293035489004),
            (0.01, -2.3263478740408408),
            (0.999999, 4.753424308817087),
        ] {
            let q = normal_quantile(p);
            assert!(
                (q - z).abs() <= 1e-12 * z.abs().max(1.0),
                "p={p}: {q} vs {z}"
            );
        }
    }

    /// Regression, issue 17 defect 6: `gpr predict --alpha 1e-17` wrote NaN bounds, because
    /// 1 − α/2 rounds to 1. Pinned: `scipy.stats.norm.isf(p)`, SciPy 1.17.1.
    #[test]
    fn interval_z_is_accurate_in_the_far_tails() {
        for (alpha, z) in [
            (1e-17, 8.573944076720883),
            (2e-300, 37.0470962993612),
            (2e-10, 6.361340902404056),
        ] {
            let q = interval_z(alpha).unwrap();
            assert!((q - z).abs() <= 1e-11 * z, "alpha={alpha}: {q} vs {z}");
        }
    }
}
