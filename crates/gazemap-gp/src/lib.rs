//! Gaussian-process regression with an explicit basis, fitted by (approximate) marginal
//! likelihood: exact, subset of data, FITC and VFE.
//!
//! **Architecture invariant:** this crate knows nothing of gaze and does no I/O — no files, no
//! printing. Models serialize to strings and bytes; progress goes to a [`FitObserver`].
//!
//! # The model
//!
//! y = h(x)ᵀβ + f(x) + ε, f ~ GP(0, σf² ρ(x, x′)), ε ~ N(0, σn²), with a basis h ([`Basis`]),
//! a unit-amplitude kernel ρ ([`Kernel`], [`KernelKind`]) and β either plugged in by
//! generalized least squares or marginalized under a vague prior ([`BetaMode`]). The noise may
//! depend on the input (heteroscedastic GP): ε(x) ~ N(0, σn²·exp(wᵀψ(x))) with a
//! low-dimensional basis ψ ([`NoiseBasis`]) whose weights w are fitted with the kernel
//! hyperparameters by the same (exact, FITC or VFE) marginal likelihood ([`noise`]).
//!
//! # Overview
//!
//! Options are built with [`GpParams`], checked into [`ValidGpParams`], and fitted to
//! [`TrainingData`] into a [`GpModel`], which predicts and serializes.
//!
//! ```
//! use gazemap_gp::faer::Mat;
//! use gazemap_gp::{Basis, GpModel, GpParams, KernelKind, Method, TrainingData};
//!
//! // 40 points of a noisy linear-plus-smooth function of 2 inputs.
//! let x = Mat::from_fn(40, 2, |i, j| ((i * 7 + j * 3) % 40) as f64 / 10.0 - 2.0);
//! let y: Vec<f64> = (0..40)
//!     .map(|i| 1.0 + 0.5 * x[(i, 0)] + x[(i, 1)].sin() + 0.01 * ((i * 13 % 7) as f64 - 3.0))
//!     .collect();
//! let data = TrainingData::new(x.as_ref(), &y)?;
//!
//! let model = GpParams::new()
//!     .basis(Basis::Linear)                  // the paper's h(x) = [1, x]
//!     .kernel(KernelKind::SquaredExponential)
//!     .method(Method::Exact)
//!     .check()?
//!     .fit(&data)?;
//! assert!(model.report().converged);
//! let h = model.hyperparameters();
//! assert!(h.sigma_f > 0.0 && h.length_scale[0] > 0.0 && h.sigma_n > 0.0);
//!
//! // Batched (parallel) prediction, and the low-latency single-point path.
//! let xt = Mat::from_fn(3, 2, |i, j| 0.3 * (i + j) as f64);
//! let pred = model.predict(xt.as_ref())?;
//! let (lower, upper) = pred.interval(0.05)?;          // 95% interval of a new observation
//! assert!(lower[0] < pred.mean[0] && pred.mean[0] < upper[0]);
//! let one = model.predict_point(&[0.3, 0.6])?; // = row 1 of xt
//! assert!((one.mean - pred.mean[1]).abs() < 1e-12);
//!
//! // Save / load (JSON or compact binary): predictions are bitwise identical.
//! let back = GpModel::from_json(&model.to_json())?;
//! assert_eq!(back.predict(xt.as_ref())?.mean, pred.mean);
//! # Ok::<(), gazemap_gp::GpError>(())
//! ```
//!
//! Fixed hyperparameters skip the optimizer and just evaluate:
//! `GpParams::new().fixed(Hyperparameters::new(sigma_f, length_scale, sigma_n))`; the log
//! marginal likelihood and its gradient at any hyperparameters are
//! [`ValidGpParams::log_marginal_likelihood`].
//!
//! # Parameters
//!
//! | name | default | range | purpose |
//! | --- | --- | --- | --- |
//! | `basis` | `Linear` | `None`, `Constant`, `Linear`, `Custom` | h(x) of the mean; `Custom` takes H from [`TrainingData::with_basis_columns`] |
//! | `kernel` | `SquaredExponential` | `SquaredExponential`, `ArdSquaredExponential`, `Matern52` | correlation ρ |
//! | `beta` | `Plugin` | `Plugin`, `Marginal` | GLS β with β-profiled likelihood (MATLAB `fitrgp`), or β marginalized (R&W §2.7; every method) |
//! | `method` | `Exact` | `Exact`, `SubsetOfData`, `Fitc`, `Vfe` | exact GP (n ≲ 10k) or an approximation |
//! | `fixed` | none | σf > 0, ℓ > 0, σn ≥ 0 | skip the optimizer and evaluate at these values |
//! | `initial` | ℓ₀ = mean column std of X (per column for ARD), σf₀ = σn₀ = std(y)/√2 | > 0 | start of the first optimizer run (MATLAB's defaults) |
//! | `bounds` | ℓ ∈ ℓ₀·[1e-3, 1e3], σf ∈ std(y)·[1e-3, 1e3], σn ∈ std(y)·[1e-4, 1e3] | 0 < lo < hi | box of the search, in log space |
//! | `restarts` | 0 | ≥ 0 | extra runs from seeded uniform starts in the box (like scikit-learn's `n_restarts_optimizer`) |
//! | `seed` | 0 | any | seeds restarts, subsets, k-means++ |
//! | `profile_sigma_f` | `true` | bool | profile σf² out in closed form (exact; see [`fit`]) |
//! | `optim` | 200 iterations, memory 10, gtol 1e-8·max(1, \|f\|) or 1e-7 × initial, ftol 1e-10 | | projected L-BFGS settings ([`OptimOptions`]) |
//! | `subset_size` | 2000 | ≥ 2 | size of the active set for `SubsetOfData` (`fitrgp`'s `ActiveSetSize`) |
//! | `active_set` | `Greedy` | `Random`, `Greedy` | how the subset is chosen |
//! | `inducing` | `KMeans(256)` | `KMeans(m)`, `Given(points)` | inducing points of FITC / VFE |
//! | `noise` | `Constant` | `Constant`, `Linear`, `Quadratic` | basis ψ of the log noise variance ln σn²(x) = ln σn² + wᵀψ(x) on the standardized input ([`noise`]); w in [`Hyperparameters::noise`], \|wₖ\| ≤ `bounds.noise_weight` (default 4) |
//! | `warm_start` | `Auto` | `Auto`, `Off`, `Subset(k)` | start the search from the optimum of a looser search on a seeded random subset ([`WarmStart`]; exact n ≥ 1500 → 500 points, sparse → k = max(10m, n/10) when n ≥ 4k); the search on all data then applies its usual stopping rules |
//!
//! # Semantics against MATLAB `fitrgp` and scikit-learn
//!
//! - `Basis::Linear` + `BetaMode::Plugin` + `Method::Exact` is `fitrgp(..., 'BasisFunction',
//!   'linear', 'KernelFunction', 'squaredexponential', 'FitMethod', 'exact')`: β̂ by GLS, the
//!   β-profiled log likelihood maximized over (σf, ℓ, σn).
//! - `Basis::None` is scikit-learn's `GaussianProcessRegressor(kernel=C*RBF + WhiteKernel,
//!   alpha=0, normalize_y=False)`; the log marginal likelihoods agree to 1e-9 (tested).
//! - Log marginal likelihoods include all constants (−n/2 ln 2π; −(n−p)/2 ln 2π for marginal β).
//! - Gradients are with respect to (ln σf, ln ℓ…, ln σn); scikit-learn's θ uses ln σf², ln σn².
//! - Predictive `var` includes the noise σn² (σn²(x*) with a noise function); `var_latent`
//!   does not. Jitter (bounded, reported
//!   in [`FitReport::jitter`]) is numerical only and is never added to the predictive variance.
//! - Duplicate training points are allowed when the noise is fitted (repeated measurements);
//!   with fixed noise σn/σf < 1e-6 they are a [`GpError::DuplicatePoints`] error.
//!
//! # Modules
//!
//! [`coregional`] (the two-output intrinsic coregionalization model), [`data`] (inputs, basis), [`kernel`] (kernels), [`params`] (options), [`fit`] (fitting),
//! [`model`] (prediction, serialization), [`noise`] (input-dependent noise), [`observer`]
//! (progress), [`optim`] (bounded L-BFGS); the likelihood engines live in the private `exact`,
//! `sparse` and `linalg` modules.

pub mod coregional;
pub mod data;
pub mod error;
pub(crate) mod exact;
pub mod fit;
pub mod kernel;
pub(crate) mod linalg;
pub mod model;
pub mod noise;
pub mod observer;
pub mod optim;
pub mod params;
pub(crate) mod search;
pub(crate) mod sparse;

pub use coregional::{
    ICM_MAX_POINTS, IcmData, IcmHyperparameters, IcmModel, IcmNoise, IcmParams, IcmPrediction,
};
pub use data::{Basis, TrainingData};
pub use error::{GpError, Result};
pub use faer;
pub use fit::{EXACT_MEMORY_LIMIT_BYTES, LmlEvaluation};
pub use kernel::{
    AnyKernel, ArdSquaredExponential, Cols, Kernel, KernelKind, Matern52, SquaredExponential,
    exp_neg, to_columns, vectorized,
};
pub use linalg::JITTER_LADDER;
pub use model::{
    DEFAULT_INTERVAL_ALPHA, FORMAT_VERSION, FitReport, GpModel, PointPrediction, Prediction,
    interval_z, normal_quantile,
};
pub use noise::{NoiseBasis, NoiseFunction};
pub use observer::{FitEvent, FitObserver, Silent};
pub use optim::{OptimOptions, StopReason};
pub use params::{
    ActiveSet, BetaMode, Bounds, GpParams, Hyperparameters, Inducing, Method, ValidGpParams,
    WarmStart,
};
pub use sparse::kmeans_pp;
