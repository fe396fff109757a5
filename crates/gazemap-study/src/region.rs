//! Confidence regions of a predicted gaze distribution and their size on the sphere.
//!
//! The model predicts, per frame, two independent Gaussians θ ~ N(μθ, σθ²) and φ ~ N(μφ, σφ²)
//! (one GP each). A region of level p is
//!
//! - [`RegionKind::Ellipse`] (the primary definition, as the paper's Fig. 5): the joint 2-D
//!   ellipse `dθ² + dφ² ≤ r²` in the normalized distances of Eq. 3, `dθ = (θ − μθ)/σθ`,
//!   `dφ = (φ − μφ)/σφ`, with the χ² radius of 2 degrees of freedom `r² = −2 ln(1 − p)`
//!   (the χ²₂ quantile has this closed form). Under the model it holds the target with
//!   probability p.
//! - [`RegionKind::PerAxis`]: the rectangle of the two per-axis central intervals
//!   `|dθ| ≤ z`, `|dφ| ≤ z`, `z = Φ⁻¹((1 + p)/2)`. Each axis alone covers p; jointly, under the
//!   model, the rectangle covers p² (it is what "the p confidence interval of each GP" gives).
//!
//! **Solid angle.** A region is a set of directions `(θ, φ)` (`docs/conventions.md`); its solid
//! angle is `Ω = ∬ cos φ dθ dφ`, integrated numerically over the region's part of the sphere:
//! φ is clipped to [−π/2, π/2] and a θ-extent beyond 2π counts once. The ellipse is integrated
//! in the substitution `φ = μφ + b sin s` (the chord `2a cos s` then has no square-root end
//! singularity) by Gauss–Legendre quadrature; the rectangle exactly. When the model's angles
//! live in a space that is not the driver-camera frame (the paper's Eq. 1 marker mapping), the
//! physical solid angle is the same integral with the area factor of the map to the camera
//! frame ([`ConfidenceRegion::solid_angle_with`]).
//!
//! **Correlated angles.** A bivariate Gaussian with covariance `Σ` (θ and φ correlated, e.g.
//! the calibrated model of [`crate::conformal`]) has rotated ellipses `ΔᵀΣ⁻¹Δ ≤ q`. They are
//! written as sheared ellipses ([`ConfidenceRegion::from_covariance`]): for each φ the θ-chord
//! is centred at `μθ + k (φ − μφ)`, `k = Σθφ/Σφφ`, with half-width `a √(1 − ((φ − μφ)/b)²)`,
//! `a = √(q (Σθθ − Σθφ²/Σφφ))`, `b = √(q Σφφ)`. The shear moves chords without changing
//! their length, so the same quadrature integrates them (with the area factor evaluated on the
//! moved chord).

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::OnceLock;

use crate::StudyError;

/// How a confidence region is defined.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum RegionKind {
    /// The joint 2-D ellipse with the χ² (2 dof) radius (primary, the default).
    #[default]
    Ellipse,
    /// The rectangle of the per-axis central intervals (joint level p²).
    PerAxis,
}

impl RegionKind {
    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            RegionKind::Ellipse => "ellipse",
            RegionKind::PerAxis => "per_axis",
        }
    }
}

/// The levels of the paper's Table I.
pub const TABLE_LEVELS: [f64; 3] = [0.50, 0.75, 0.95];

fn check_level(level: f64) -> Result<(), StudyError> {
    if level > 0.0 && level < 1.0 {
        Ok(())
    } else {
        Err(StudyError::InvalidLevel { level })
    }
}

/// The radius r of the level-`level` ellipse in normalized distances: `r² = −2 ln(1 − p)`, the
/// χ² quantile of 2 degrees of freedom.
pub fn chi2_2dof_radius(level: f64) -> Result<f64, StudyError> {
    check_level(level)?;
    Ok((-2.0 * (-level).ln_1p()).sqrt())
}

/// The half-width z of the central per-axis interval of level p: `z = Φ⁻¹((1 + p)/2)`.
pub fn per_axis_z(level: f64) -> Result<f64, StudyError> {
    check_level(level)?;
    Ok(gazemap_gp::normal_quantile(0.5 + level / 2.0))
}

/// The normalized distance of Eq. 3 on one axis, `(y − μ)/σ`; for θ the difference is wrapped
/// into (−π, π].
pub fn normalized_distance(truth: f64, mean: f64, sd: f64) -> f64 {
    wrap_angle(truth - mean) / sd
}

/// An angle difference wrapped into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    let w = a.rem_euclid(2.0 * PI);
    if w > PI { w - 2.0 * PI } else { w }
}

/// A predicted gaze distribution: independent Gaussians on θ and φ (radians).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GazeDistribution {
    /// μθ.
    pub theta: f64,
    /// μφ.
    pub phi: f64,
    /// σθ (> 0).
    pub sd_theta: f64,
    /// σφ (> 0).
    pub sd_phi: f64,
}

impl GazeDistribution {
    /// The squared Mahalanobis distance `dθ² + dφ²` of a direction.
    pub fn mahalanobis2(&self, theta: f64, phi: f64) -> f64 {
        let dt = normalized_distance(theta, self.theta, self.sd_theta);
        let dp = normalized_distance(phi, self.phi, self.sd_phi);
        dt * dt + dp * dp
    }

    /// Negative log density of a direction, `−ln N(θ; μθ, σθ²) − ln N(φ; μφ, σφ²)` (nats, per
    /// radian²).
    pub fn neg_log_density(&self, theta: f64, phi: f64) -> f64 {
        0.5 * self.mahalanobis2(theta, phi)
            + (2.0 * PI).ln()
            + self.sd_theta.ln()
            + self.sd_phi.ln()
    }

    /// The region of a kind and level.
    pub fn region(&self, kind: RegionKind, level: f64) -> Result<ConfidenceRegion, StudyError> {
        let k = match kind {
            RegionKind::Ellipse => chi2_2dof_radius(level)?,
            RegionKind::PerAxis => per_axis_z(level)?,
        };
        Ok(ConfidenceRegion {
            kind,
            level,
            theta: self.theta,
            phi: self.phi,
            half_theta: k * self.sd_theta,
            half_phi: k * self.sd_phi,
            shear: 0.0,
        })
    }
}

/// A confidence region in (θ, φ), axis-aligned: an ellipse with semi-axes, or a rectangle with
/// half-widths, `half_theta` and `half_phi` around the centre (radians).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ConfidenceRegion {
    /// Definition.
    pub kind: RegionKind,
    /// Level p.
    pub level: f64,
    /// Centre θ.
    pub theta: f64,
    /// Centre φ.
    pub phi: f64,
    /// Semi-axis (ellipse) or half-width (rectangle) along θ.
    pub half_theta: f64,
    /// Semi-axis (ellipse) or half-width (rectangle) along φ.
    pub half_phi: f64,
    /// Shear of a rotated ellipse: the centre of the θ-chord moves by `shear · (φ − μφ)`
    /// (0 for the axis-aligned regions of independent angles; always 0 for rectangles).
    /// `half_theta` is then the half-chord through the centre, not a principal semi-axis.
    pub shear: f64,
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on Pₙ; accurate to round-off).
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n.div_ceil(2) {
        // Tricomi's initial guess, then Newton.
        let mut z = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * z * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            if n == 1 {
                p0 = 1.0;
                p1 = z;
            }
            dp = n as f64 * (z * p1 - p0) / (z * z - 1.0);
            let dz = p1 / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        x[i] = -z;
        x[n - 1 - i] = z;
        let wi = 2.0 / ((1.0 - z * z) * dp * dp);
        w[i] = wi;
        w[n - 1 - i] = wi;
    }
    (x, w)
}

/// Outer and inner quadrature rules.
struct Rules {
    outer: (Vec<f64>, Vec<f64>),
    inner: (Vec<f64>, Vec<f64>),
}

fn rules() -> &'static Rules {
    static RULES: OnceLock<Rules> = OnceLock::new();
    RULES.get_or_init(|| Rules {
        outer: gauss_legendre(OUTER_NODES),
        inner: gauss_legendre(INNER_NODES),
    })
}

/// Nodes of the outer (φ) rule.
const OUTER_NODES: usize = 32;
/// Nodes of the inner (θ) rule of weighted integrals.
const INNER_NODES: usize = 12;

impl ConfidenceRegion {
    /// The ellipse `ΔᵀΣ⁻¹Δ ≤ q` of a bivariate Gaussian centred at (θ, φ) with covariance
    /// `Σ = [[s_tt, s_tp], [s_tp, s_pp]]` (radians², positive definite), as a sheared ellipse.
    /// `level` is recorded (it is whatever level `q` stands for).
    pub fn from_covariance(
        level: f64,
        theta: f64,
        phi: f64,
        [s_tt, s_tp, s_pp]: [f64; 3],
        q: f64,
    ) -> Self {
        let conditional = (s_tt - s_tp * s_tp / s_pp).max(0.0);
        Self {
            kind: RegionKind::Ellipse,
            level,
            theta,
            phi,
            half_theta: (q * conditional).sqrt(),
            half_phi: (q * s_pp).sqrt(),
            shear: s_tp / s_pp,
        }
    }

    /// Whether a direction lies in the region.
    pub fn contains(&self, theta: f64, phi: f64) -> bool {
        let u = wrap_angle(theta - self.theta - self.shear * (phi - self.phi)) / self.half_theta;
        let v = (phi - self.phi) / self.half_phi;
        match self.kind {
            RegionKind::Ellipse => u * u + v * v <= 1.0,
            RegionKind::PerAxis => u.abs() <= 1.0 && v.abs() <= 1.0,
        }
    }

    /// Solid angle of the region, steradians (the region's angles taken as directions on the
    /// sphere).
    pub fn solid_angle(&self) -> f64 {
        match self.kind {
            RegionKind::PerAxis => {
                let (lo, hi) = self.phi_range();
                let width = (2.0 * self.half_theta).min(2.0 * PI);
                width * (hi.sin() - lo.sin()).max(0.0)
            }
            RegionKind::Ellipse => self.integrate(|_, _| 1.0, true),
        }
    }

    /// Solid angle with an area factor `factor(θ, φ)` (the Jacobian of a map of the sphere onto
    /// itself): `∬ factor · cos φ dθ dφ` over the region.
    pub fn solid_angle_with(&self, factor: impl Fn(f64, f64) -> f64) -> f64 {
        self.integrate(factor, false)
    }

    /// Share of the whole sphere, `Ω / 4π`.
    pub fn sphere_share(solid_angle: f64) -> f64 {
        solid_angle / (4.0 * PI)
    }

    fn phi_range(&self) -> (f64, f64) {
        (
            (self.phi - self.half_phi).max(-FRAC_PI_2),
            (self.phi + self.half_phi).min(FRAC_PI_2),
        )
    }

    /// `∬ f(θ, φ) cos φ dθ dφ`; with `constant` the θ integral is the chord length.
    fn integrate(&self, f: impl Fn(f64, f64) -> f64, constant: bool) -> f64 {
        let r = rules();
        let (a, b) = (self.half_theta, self.half_phi);
        // Outer variable: s with φ = μφ + b sin s (ellipse) or φ itself (rectangle).
        let (s_lo, s_hi) = match self.kind {
            RegionKind::Ellipse => {
                let clip = |phi: f64| ((phi - self.phi) / b).clamp(-1.0, 1.0).asin();
                (clip(-FRAC_PI_2), clip(FRAC_PI_2))
            }
            RegionKind::PerAxis => self.phi_range(),
        };
        if s_hi <= s_lo {
            return 0.0;
        }
        let (hs, ms) = ((s_hi - s_lo) / 2.0, (s_hi + s_lo) / 2.0);
        let mut total = 0.0;
        for (&xs, &ws) in r.outer.0.iter().zip(&r.outer.1) {
            let s = ms + hs * xs;
            let (phi, half, dphi_ds) = match self.kind {
                RegionKind::Ellipse => (self.phi + b * s.sin(), a * s.cos(), b * s.cos()),
                RegionKind::PerAxis => (s, a, 1.0),
            };
            let half = half.min(PI);
            let inner = if constant {
                2.0 * half
            } else {
                r.inner
                    .0
                    .iter()
                    .zip(&r.inner.1)
                    .map(|(&xt, &wt)| {
                        let centre = self.theta + self.shear * (phi - self.phi);
                        wt * f(centre + half * xt, phi)
                    })
                    .sum::<f64>()
                    * half
            };
            total += ws * inner * phi.cos() * dphi_ds;
        }
        total * hs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(what: &str, actual: f64, expected: f64, tol: f64) {
        assert!(
            (actual - expected).abs() <= tol,
            "{what}: expected {expected} ± {tol}, got {actual}"
        );
    }

    /// J₁ by its power series (converges for every x; plenty for x ≤ 3).
    fn bessel_j1(x: f64) -> f64 {
        let mut term = x / 2.0;
        let mut sum = term;
        for k in 1..40 {
            term *= -(x * x / 4.0) / (k as f64 * (k + 1) as f64);
            sum += term;
        }
        sum
    }

    #[test]
    fn radii_match_scipy() {
        // scipy.stats.chi2.ppf(p, 2) ** 0.5 and scipy.stats.norm.ppf((1 + p) / 2), SciPy 1.17.1:
        // p = 0.5: 1.1774100225154747, 0.6744897501960817
        // p = 0.75: 1.6651092223153954, 1.1503493803760079
        // p = 0.95: 2.447746830680816, 1.959963984540054
        let pinned = [
            (0.5, 1.177_410_022_515_474_7, 0.674_489_750_196_081_7),
            (0.75, 1.665_109_222_315_395_4, 1.150_349_380_376_007_9),
            (0.95, 2.447_746_830_680_816, 1.959_963_984_540_054),
        ];
        for (p, r, z) in pinned {
            close("chi2 radius", chi2_2dof_radius(p).unwrap(), r, 1e-13);
            close("per-axis z", per_axis_z(p).unwrap(), z, 1e-11);
        }
        assert!(matches!(
            chi2_2dof_radius(1.0),
            Err(StudyError::InvalidLevel { .. })
        ));
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w) = gauss_legendre(OUTER_NODES);
        close("sum of weights", w.iter().sum(), 2.0, 1e-13);
        // ∫ x^62 over [−1, 1] = 2/63 (degree 2n − 2).
        let i: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(62)).sum();
        close("x^62", i, 2.0 / 63.0, 1e-13);
    }

    #[test]
    fn ellipse_solid_angle_matches_the_closed_form() {
        // Unclipped ellipse centred at φ = c with semi-axes a (θ) and b (φ):
        // Ω = ∫ 2ab cos²s cos(c + b sin s) ds = 2π a J₁(b) cos c (the odd part vanishes).
        for (c, a, b) in [
            (0.0, 0.01, 0.02),
            (0.3, 0.2, 0.1),
            (-0.5, 0.8, 0.6),
            (0.1, 2.0, 1.2),
        ] {
            let region = ConfidenceRegion {
                kind: RegionKind::Ellipse,
                level: 0.95,
                theta: 0.4,
                phi: c,
                half_theta: a,
                half_phi: b,
                shear: 0.0,
            };
            let expected = 2.0 * PI * a * bessel_j1(b) * c.cos();
            close(
                "ellipse Ω",
                region.solid_angle(),
                expected,
                1e-12 * expected.max(1e-3),
            );
            // With a unit area factor the weighted integral is the same.
            close(
                "weighted ellipse Ω",
                region.solid_angle_with(|_, _| 1.0),
                expected,
                1e-11 * expected.max(1e-3),
            );
        }
        // Small regions: Ω ≈ π a b cos c, to first order (the next term is O(b²) relative).
        let small = ConfidenceRegion {
            kind: RegionKind::Ellipse,
            level: 0.5,
            theta: 0.0,
            phi: 0.2,
            half_theta: 1e-3,
            half_phi: 2e-3,
            shear: 0.0,
        };
        let flat = PI * 2e-6 * 0.2f64.cos();
        close("small Ω", small.solid_angle(), flat, 1e-5 * flat);
    }

    #[test]
    fn rectangle_and_clipping() {
        let rect = ConfidenceRegion {
            kind: RegionKind::PerAxis,
            level: 0.5,
            theta: 0.0,
            phi: 0.1,
            half_theta: 0.2,
            half_phi: 0.3,
            shear: 0.0,
        };
        let exact = 0.4 * ((0.4f64).sin() - (-0.2f64).sin());
        close("rectangle Ω", rect.solid_angle(), exact, 1e-15);
        close(
            "weighted rectangle Ω",
            rect.solid_angle_with(|_, _| 1.0),
            exact,
            1e-13,
        );
        // A huge ellipse covers the sphere once: Ω ≤ 4π, and → 4π.
        let huge = ConfidenceRegion {
            kind: RegionKind::Ellipse,
            level: 0.95,
            theta: 0.0,
            phi: 0.0,
            half_theta: 1e3,
            half_phi: 1e3,
            shear: 0.0,
        };
        close("whole sphere", huge.solid_angle(), 4.0 * PI, 1e-4);
        assert!(huge.solid_angle() <= 4.0 * PI + 1e-12);
    }

    #[test]
    fn rotated_ellipses_hold_their_mass_and_integrate_right() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        // Samples of a correlated bivariate Gaussian (ρ = −0.8, σθ = 0.05, σφ = 0.02): the
        // share inside the χ²₂ ellipse of level p is p within 4 binomial standard errors.
        let (st, sp, rho) = (0.05, 0.02, -0.8);
        let cov = [st * st, rho * st * sp, sp * sp];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 40_000;
        let samples: Vec<(f64, f64)> = (0..n)
            .map(|_| {
                let (a, b): (f64, f64) = (
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                (
                    0.3 + st * a,
                    -0.1 + sp * (rho * a + (1.0 - rho * rho).sqrt() * b),
                )
            })
            .collect();
        for p in [0.5, 0.75, 0.95] {
            let q = chi2_2dof_radius(p).unwrap().powi(2);
            let e = ConfidenceRegion::from_covariance(p, 0.3, -0.1, cov, q);
            let inside = samples.iter().filter(|(t, f)| e.contains(*t, *f)).count();
            let share = inside as f64 / n as f64;
            let se = (p * (1.0 - p) / n as f64).sqrt();
            close("mass inside the rotated ellipse", share, p, 4.0 * se);
        }
        // Solid angle of a large rotated ellipse against a brute-force grid of ΔᵀΣ⁻¹Δ ≤ q
        // (cos φ weights, 2000² cells), and the area factor on the moved chord.
        let big = [0.3f64.powi(2), 0.6 * 0.3 * 0.2, 0.2f64.powi(2)];
        let q = chi2_2dof_radius(0.95).unwrap().powi(2);
        let e = ConfidenceRegion::from_covariance(0.95, 0.2, 0.4, big, q);
        let det = big[0] * big[2] - big[1] * big[1];
        let (m, h) = (2000, 1.5);
        let mut grid = 0.0;
        let mut weighted = 0.0;
        let step = 2.0 * h / m as f64;
        for i in 0..m {
            let dp = -h + step * (i as f64 + 0.5);
            for j in 0..m {
                let dt = -h + step * (j as f64 + 0.5);
                let s = (big[2] * dt * dt - 2.0 * big[1] * dt * dp + big[0] * dp * dp) / det;
                if s <= q {
                    let w = (0.4 + dp).cos() * step * step;
                    grid += w;
                    weighted += w * (1.0 + (0.2 + dt));
                }
            }
        }
        close("rotated ellipse Ω", e.solid_angle(), grid, 2e-3 * grid);
        close(
            "rotated ellipse weighted Ω",
            e.solid_angle_with(|t, _| 1.0 + t),
            weighted,
            2e-3 * weighted,
        );
    }

    #[test]
    fn containment_follows_the_definitions() {
        let d = GazeDistribution {
            theta: 0.1,
            phi: -0.05,
            sd_theta: 0.02,
            sd_phi: 0.04,
        };
        let e = d.region(RegionKind::Ellipse, 0.95).unwrap();
        let r = chi2_2dof_radius(0.95).unwrap();
        // On each axis, just inside and just outside the radius.
        assert!(e.contains(0.1 + 0.999 * r * 0.02, -0.05));
        assert!(!e.contains(0.1 + 1.001 * r * 0.02, -0.05));
        assert!(e.contains(0.1, -0.05 - 0.999 * r * 0.04));
        // A corner of the box is outside the ellipse but inside the box.
        let b = d.region(RegionKind::PerAxis, 0.95).unwrap();
        let z = per_axis_z(0.95).unwrap();
        assert!(b.contains(0.1 + 0.99 * z * 0.02, -0.05 + 0.99 * z * 0.04));
        assert!(!e.contains(0.1 + 0.99 * z * 0.02, -0.05 + 0.99 * z * 0.04));
        // Containment agrees with the Mahalanobis distance.
        let m2 = d.mahalanobis2(0.13, -0.01);
        assert_eq!(e.contains(0.13, -0.01), m2 <= r * r);
        close("wrap", wrap_angle(3.0 * PI + 0.1), -PI + 0.1, 1e-12);
    }
}
