//! Fitting options: the [`GpParams`] builder, its [`GpParams::check`] into [`ValidGpParams`],
//! and the option enums ([`BetaMode`], [`Method`], [`ActiveSet`], [`Inducing`]) and
//! [`Hyperparameters`] / [`Bounds`] types.

use serde::{Deserialize, Serialize};

use crate::data::Basis;
use crate::error::{GpError, Result};
use crate::kernel::KernelKind;
use crate::noise::{NoiseBasis, NoiseFunction};
use crate::optim::OptimOptions;

/// How the basis coefficients β are handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BetaMode {
    /// β̂ = (HᵀK⁻¹H)⁻¹HᵀK⁻¹y plugged in; the likelihood is β-profiled (MATLAB `fitrgp`).
    #[default]
    Plugin,
    /// β integrated out under a vague Gaussian prior (Rasmussen & Williams §2.7): the
    /// likelihood is the restricted one (eq. 2.45) and the predictive variance gains
    /// Rᵀ(HᵀK⁻¹H)⁻¹R, R = h(x*) − HᵀK⁻¹k*. Exact and subset-of-data methods only.
    Marginal,
}

impl std::str::FromStr for BetaMode {
    type Err = GpError;
    /// Parses `plugin` or `marginal`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "plugin" => Ok(Self::Plugin),
            "marginal" => Ok(Self::Marginal),
            other => Err(GpError::Unsupported(format!(
                "unknown beta mode {other:?} (expected plugin or marginal)"
            ))),
        }
    }
}

/// Which approximation (if any) fits and predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum Method {
    /// Exact GP: O(n³) time, O(n²) memory; up to ~10k points.
    #[default]
    Exact,
    /// Subset of data (`fitrgp`'s `sd`): an exact GP on an active set of `subset_size` points.
    #[serde(rename = "sd")]
    SubsetOfData,
    /// Fully independent training conditional (Snelson & Ghahramani 2006) with inducing points.
    Fitc,
    /// Variational free energy (Titsias 2009) with inducing points.
    Vfe,
}

impl std::str::FromStr for Method {
    type Err = GpError;
    /// Parses `exact`, `sd`, `fitc` or `vfe`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "exact" => Ok(Self::Exact),
            "sd" => Ok(Self::SubsetOfData),
            "fitc" => Ok(Self::Fitc),
            "vfe" => Ok(Self::Vfe),
            other => Err(GpError::Unsupported(format!(
                "unknown method {other:?} (expected exact, sd, fitc or vfe)"
            ))),
        }
    }
}

/// How the subset of data is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ActiveSet {
    /// A seeded uniform random subset.
    Random,
    /// Greedy maximum-variance (differential-entropy) selection with the hyperparameters of a
    /// fit on a random subset, then a refit on the selected set (cf. `fitrgp`'s
    /// `ActiveSetMethod = 'entropy'`).
    #[default]
    Greedy,
}

/// Where the inducing points of FITC and VFE come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Inducing {
    /// `m` centres by seeded k-means++ seeding followed by 5 Lloyd iterations.
    KMeans(usize),
    /// Given points, row-major (m·d values).
    Given(Vec<f64>),
}

impl Default for Inducing {
    fn default() -> Self {
        Inducing::KMeans(256)
    }
}

impl Inducing {
    /// The number of k-means++ centres, or `None` for given points.
    pub fn kmeans_count(&self) -> Option<usize> {
        match self {
            Inducing::KMeans(m) => Some(*m),
            Inducing::Given(_) => None,
        }
    }
}

/// Where the hyperparameter search starts when no initial hyperparameters are given.
///
/// A search on all data from the MATLAB-like defaults spends most of its evaluations getting
/// near the optimum; the same likelihood on a seeded random subset gets there at a fraction of
/// the cost. The search on all data then starts from the subset's optimum with the same stopping
/// rules as without a warm start (the relative-gradient rule is then relative to the gradient
/// at the warm start, so in practice stricter), so the result is a (local) optimum of the full
/// likelihood either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WarmStart {
    /// Exact fits of n ≥ 1500 points warm-start on 500; sparse fits on max(10·m, n/10) points
    /// when n is at least 4 times that; otherwise no warm start.
    #[default]
    Auto,
    /// Always start from the defaults (or the given initial values) on all data.
    Off,
    /// Warm-start on a random subset of this many points (when fewer than n).
    Subset(usize),
}

impl std::fmt::Display for WarmStart {
    /// `auto`, `off`, or the subset's number of points (the `gazemap gpr fit --warm-start`
    /// spelling).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WarmStart::Auto => f.write_str("auto"),
            WarmStart::Off => f.write_str("off"),
            WarmStart::Subset(k) => write!(f, "{k}"),
        }
    }
}

/// The hyperparameters in natural units.
#[derive(Debug, Clone, PartialEq)]
pub struct Hyperparameters {
    /// Signal standard deviation σf (k(x, x) = σf²).
    pub sigma_f: f64,
    /// Length scale(s) ℓ: one value, or one per input dimension for ARD.
    pub length_scale: Vec<f64>,
    /// Noise standard deviation σn (with an input-dependent noise function: at the centre of
    /// its standardization, where ψ = 0).
    pub sigma_n: f64,
    /// The input-dependent noise σn²(x) = σn²·exp(wᵀψ(x)), or `None` for one noise level
    /// (see [`crate::noise`]).
    pub noise: Option<NoiseFunction>,
}

impl Hyperparameters {
    /// Isotropic hyperparameters (homoscedastic).
    pub fn new(sigma_f: f64, length_scale: f64, sigma_n: f64) -> Self {
        Self {
            sigma_f,
            length_scale: vec![length_scale],
            sigma_n,
            noise: None,
        }
    }

    /// The same hyperparameters with the input-dependent noise function `noise`.
    pub fn with_noise(mut self, noise: NoiseFunction) -> Self {
        self.noise = Some(noise);
        self
    }

    /// The noise variance at input `x`: σn²·exp(wᵀψ(x)) (σn² without a noise function).
    pub fn noise_var_at(&self, x: &[f64]) -> f64 {
        let s2 = self.sigma_n * self.sigma_n;
        match &self.noise {
            Some(f) => s2 * f.multiplier(x),
            None => s2,
        }
    }

    /// The weights of the noise function (empty when homoscedastic).
    pub(crate) fn noise_weights(&self) -> &[f64] {
        self.noise.as_ref().map_or(&[], |f| &f.weights)
    }

    pub(crate) fn check(&self, allow_zero_noise: bool) -> Result<()> {
        let bad = |name: &str, value: f64, reason| GpError::InvalidParameter {
            name: name.into(),
            value,
            reason,
        };
        if !(self.sigma_f.is_finite() && self.sigma_f > 0.0) {
            return Err(bad("sigma_f", self.sigma_f, "must be finite and > 0"));
        }
        let noise_ok = if allow_zero_noise {
            self.sigma_n >= 0.0
        } else {
            self.sigma_n > 0.0
        };
        if !(self.sigma_n.is_finite() && noise_ok) {
            return Err(bad(
                "sigma_n",
                self.sigma_n,
                "must be finite and >= 0 (> 0 when fitted)",
            ));
        }
        if self.length_scale.is_empty() {
            return Err(bad(
                "length_scale",
                f64::NAN,
                "at least one length scale is needed",
            ));
        }
        for &l in &self.length_scale {
            if !(l.is_finite() && l > 0.0) {
                return Err(bad("length_scale", l, "must be finite and > 0"));
            }
        }
        Ok(())
    }
}

/// Box bounds for the optimizer, as multiples of the data-driven defaults (see the table in the
/// crate docs): `length_scale` relative to ℓ₀ (the initial length scale), `sigma_f` and
/// `sigma_n` relative to std(y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// (lower, upper) factor on ℓ₀.
    pub length_scale: (f64, f64),
    /// (lower, upper) factor on std(y).
    pub sigma_f: (f64, f64),
    /// (lower, upper) factor on std(y).
    pub sigma_n: (f64, f64),
    /// Bound W on each weight of the noise function, |wₖ| ≤ W (features of the standardized
    /// input, see [`crate::noise`]).
    pub noise_weight: f64,
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            length_scale: (1e-3, 1e3),
            sigma_f: (1e-3, 1e3),
            sigma_n: (1e-4, 1e3),
            noise_weight: 4.0,
        }
    }
}

/// Unchecked fitting options (builder). See the crate docs for the parameter table.
#[derive(Debug, Clone, PartialEq)]
pub struct GpParams {
    pub(crate) basis: Basis,
    pub(crate) kernel: KernelKind,
    pub(crate) beta: BetaMode,
    pub(crate) method: Method,
    pub(crate) fixed: Option<Hyperparameters>,
    pub(crate) initial: Option<Hyperparameters>,
    pub(crate) bounds: Bounds,
    pub(crate) restarts: usize,
    pub(crate) seed: u64,
    pub(crate) profile_sigma_f: bool,
    pub(crate) optim: OptimOptions,
    pub(crate) noise: NoiseBasis,
    pub(crate) subset_size: usize,
    pub(crate) active_set: ActiveSet,
    pub(crate) inducing: Inducing,
    pub(crate) warm_start: WarmStart,
}

impl Default for GpParams {
    fn default() -> Self {
        Self {
            basis: Basis::Linear,
            kernel: KernelKind::SquaredExponential,
            beta: BetaMode::Plugin,
            method: Method::Exact,
            fixed: None,
            initial: None,
            bounds: Bounds::default(),
            restarts: 0,
            seed: 0,
            profile_sigma_f: true,
            optim: OptimOptions::default(),
            subset_size: 2000,
            active_set: ActiveSet::Greedy,
            inducing: Inducing::default(),
            warm_start: WarmStart::default(),
            noise: NoiseBasis::Constant,
        }
    }
}

impl GpParams {
    /// The defaults: linear basis, isotropic SE, plug-in β, exact, fitted hyperparameters.
    pub fn new() -> Self {
        Self::default()
    }
    /// Basis h(x) of the mean.
    pub fn basis(mut self, basis: Basis) -> Self {
        self.basis = basis;
        self
    }
    /// Kernel family.
    pub fn kernel(mut self, kernel: KernelKind) -> Self {
        self.kernel = kernel;
        self
    }
    /// Plug-in or marginalized β.
    pub fn beta(mut self, beta: BetaMode) -> Self {
        self.beta = beta;
        self
    }
    /// Exact or approximate method.
    pub fn method(mut self, method: Method) -> Self {
        self.method = method;
        self
    }
    /// Fix all hyperparameters: no optimization, the model is evaluated at these values.
    pub fn fixed(mut self, h: Hyperparameters) -> Self {
        self.fixed = Some(h);
        self
    }
    /// Initial hyperparameters of the (first) optimization instead of the data-driven defaults.
    pub fn initial(mut self, h: Hyperparameters) -> Self {
        self.initial = Some(h);
        self
    }
    /// Optimizer bounds (relative factors, see [`Bounds`]).
    pub fn bounds(mut self, b: Bounds) -> Self {
        self.bounds = b;
        self
    }
    /// Number of extra optimizer runs from seeded random starts in the bounds.
    pub fn restarts(mut self, r: usize) -> Self {
        self.restarts = r;
        self
    }
    /// Seed of every random choice (restarts, subsets, k-means++).
    pub fn seed(mut self, s: u64) -> Self {
        self.seed = s;
        self
    }
    /// Profile σf² out of the likelihood in closed form (default `true`).
    pub fn profile_sigma_f(mut self, on: bool) -> Self {
        self.profile_sigma_f = on;
        self
    }
    /// Optimizer settings.
    pub fn optim(mut self, o: OptimOptions) -> Self {
        self.optim = o;
        self
    }
    /// Size of the subset of data (`Method::SubsetOfData`).
    pub fn subset_size(mut self, m: usize) -> Self {
        self.subset_size = m;
        self
    }
    /// How the subset of data is selected.
    pub fn active_set(mut self, a: ActiveSet) -> Self {
        self.active_set = a;
        self
    }
    /// Inducing points for FITC / VFE.
    pub fn inducing(mut self, i: Inducing) -> Self {
        self.inducing = i;
        self
    }

    /// Warm start of the hyperparameter search (ignored with fixed or initial hyperparameters).
    pub fn warm_start(mut self, w: WarmStart) -> Self {
        self.warm_start = w;
        self
    }

    /// The basis of the log noise variance ([`crate::noise`]; default
    /// [`NoiseBasis::Constant`], the homoscedastic GP). Its weights are fitted with the other
    /// hyperparameters, or taken from the fixed / initial hyperparameters' noise function.
    pub fn noise(mut self, basis: NoiseBasis) -> Self {
        self.noise = basis;
        self
    }

    /// Checks the options that do not depend on the data.
    pub fn check(self) -> Result<ValidGpParams> {
        let bad = |name: &str, value: f64, reason| GpError::InvalidParameter {
            name: name.into(),
            value,
            reason,
        };
        if let Some(h) = &self.fixed {
            h.check(true)?;
        }
        if let Some(h) = &self.initial {
            h.check(false)?;
        }
        for (name, (lo, hi)) in [
            ("bounds.length_scale", self.bounds.length_scale),
            ("bounds.sigma_f", self.bounds.sigma_f),
            ("bounds.sigma_n", self.bounds.sigma_n),
        ] {
            if !(lo > 0.0 && hi.is_finite() && lo < hi) {
                return Err(bad(name, lo, "need 0 < lower < upper < ∞"));
            }
        }
        if !(self.bounds.noise_weight.is_finite() && self.bounds.noise_weight > 0.0) {
            return Err(bad(
                "bounds.noise_weight",
                self.bounds.noise_weight,
                "need 0 < W < ∞",
            ));
        }
        for h in [&self.fixed, &self.initial].into_iter().flatten() {
            if let Some(f) = &h.noise
                && f.basis != self.noise
            {
                return Err(GpError::Unsupported(format!(
                    "the hyperparameters' noise function has the {} basis but the options ask \
                     for {}",
                    f.basis.as_str(),
                    self.noise.as_str()
                )));
            }
        }
        if self.optim.max_iter == 0 || self.optim.memory == 0 {
            return Err(bad("optim.max_iter/memory", 0.0, "must be >= 1"));
        }
        if self.method == Method::SubsetOfData && self.subset_size < 2 {
            return Err(bad("subset_size", self.subset_size as f64, "must be >= 2"));
        }
        if let Inducing::KMeans(m) = self.inducing
            && m == 0
        {
            return Err(bad("inducing", 0.0, "need at least one inducing point"));
        }
        Ok(ValidGpParams(self))
    }
}

/// Checked options; [`ValidGpParams::fit`] fits a model with them.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGpParams(pub(crate) GpParams);

impl ValidGpParams {
    /// The options.
    pub fn params(&self) -> &GpParams {
        &self.0
    }
    /// Basis h(x) of the mean.
    pub fn basis(&self) -> Basis {
        self.0.basis
    }
    /// Kernel family.
    pub fn kernel(&self) -> KernelKind {
        self.0.kernel
    }
    /// Plug-in or marginalized β.
    pub fn beta(&self) -> BetaMode {
        self.0.beta
    }
    /// Exact or approximate method.
    pub fn method(&self) -> Method {
        self.0.method
    }
    /// Fixed hyperparameters (no optimization), if any.
    pub fn fixed(&self) -> Option<&Hyperparameters> {
        self.0.fixed.as_ref()
    }
    /// Initial hyperparameters of the search, if given (else the data-driven defaults).
    pub fn initial(&self) -> Option<&Hyperparameters> {
        self.0.initial.as_ref()
    }
    /// Optimizer bounds.
    pub fn bounds(&self) -> Bounds {
        self.0.bounds
    }
    /// Extra optimizer runs from seeded random starts.
    pub fn restarts(&self) -> usize {
        self.0.restarts
    }
    /// Seed of every random choice.
    pub fn seed(&self) -> u64 {
        self.0.seed
    }
    /// Whether σf² is profiled out of the likelihood.
    pub fn profiles_sigma_f(&self) -> bool {
        self.0.profile_sigma_f
    }
    /// Optimizer settings.
    pub fn optim(&self) -> OptimOptions {
        self.0.optim
    }
    /// Size of the subset of data (`Method::SubsetOfData`).
    pub fn subset_size(&self) -> usize {
        self.0.subset_size
    }
    /// How the subset of data is selected.
    pub fn active_set(&self) -> ActiveSet {
        self.0.active_set
    }
    /// Inducing points of FITC / VFE.
    pub fn inducing(&self) -> &Inducing {
        &self.0.inducing
    }
    /// Warm start of the hyperparameter search.
    pub fn warm_start(&self) -> WarmStart {
        self.0.warm_start
    }
    /// The basis of the log noise variance.
    pub fn noise(&self) -> NoiseBasis {
        self.0.noise
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_read_back_through_the_getters() {
        let d = GpParams::default();
        let v = d.clone().check().expect("the defaults are valid");
        assert_eq!(v.params(), &d);
        assert_eq!(
            (v.basis(), v.kernel(), v.beta(), v.method()),
            (d.basis, d.kernel, d.beta, d.method)
        );
        assert_eq!(
            (v.restarts(), v.seed(), v.subset_size(), v.warm_start()),
            (d.restarts, d.seed, d.subset_size, d.warm_start)
        );
        assert_eq!(v.inducing().kmeans_count(), Some(256));
        assert_eq!(Inducing::Given(vec![0.0]).kmeans_count(), None);
        let shown =
            [WarmStart::Auto, WarmStart::Off, WarmStart::Subset(500)].map(|w| w.to_string());
        assert_eq!(shown, ["auto", "off", "500"]);
        assert!(v.fixed().is_none() && v.initial().is_none() && v.profiles_sigma_f());
        assert_eq!((v.bounds(), v.active_set()), (d.bounds, d.active_set));
        assert_eq!(v.optim().max_iter, d.optim.max_iter);
    }
}
