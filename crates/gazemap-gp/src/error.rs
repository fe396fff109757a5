//! The crate's single error type, [`GpError`]: every way a fit, an evaluation, a prediction or a
//! model load can fail, with the data a user needs to find the cause.

use thiserror::Error;

/// Everything that can go wrong in this crate.
///
/// Indices are 0-based: `row` is the training (or test) point, `column` the input dimension.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GpError {
    /// An input value is NaN or infinite.
    #[error("input X has a non-finite value {value} at row {row}, column {column}")]
    NonFiniteInput {
        /// Row of the offending value.
        row: usize,
        /// Column of the offending value.
        column: usize,
        /// The value itself (NaN or ±∞).
        value: f64,
    },
    /// A value so large that the arithmetic on it overflows (the kernel squares input
    /// differences, the likelihood squares targets): larger in magnitude than
    /// [`MAX_MAGNITUDE`](crate::data::MAX_MAGNITUDE). Finite, but not usable as it is.
    #[error(
        "{what} has the value {value} at row {row}, column {column}: beyond ±1e150 its squares overflow; rescale the column"
    )]
    ValueTooLarge {
        /// "input X" or "target y".
        what: &'static str,
        /// Row of the offending value.
        row: usize,
        /// Column of the offending value (0 for the target).
        column: usize,
        /// The value itself.
        value: f64,
    },
    /// A target value is NaN or infinite.
    #[error("target y has a non-finite value {value} at row {row}")]
    NonFiniteTarget {
        /// Row of the offending value.
        row: usize,
        /// The value itself (NaN or ±∞).
        value: f64,
    },
    /// A user-supplied basis value is NaN or infinite.
    #[error("basis matrix H has a non-finite value {value} at row {row}, column {column}")]
    NonFiniteBasis {
        /// Row of the offending value.
        row: usize,
        /// Column of the offending value.
        column: usize,
        /// The value itself.
        value: f64,
    },
    /// Two arrays that must agree in length (or width) do not.
    #[error("dimension mismatch for {what}: expected {expected}, got {actual}")]
    DimensionMismatch {
        /// What was being compared (e.g. "rows of X vs length of y").
        what: &'static str,
        /// The size that was required.
        expected: usize,
        /// The size that was given.
        actual: usize,
    },
    /// Not enough training points to estimate the basis coefficients (or anything at all).
    #[error(
        "{n} training points are too few: need more than {needed} (basis has {needed} functions)"
    )]
    TooFewPoints {
        /// Number of training points given.
        n: usize,
        /// Number of points needed at least (exclusive bound: `n` must be larger).
        needed: usize,
    },
    /// All targets are equal, so there is nothing to fit (std(y) = 0).
    #[error("all targets equal {value}: std(y) = 0, nothing to fit")]
    ConstantTarget {
        /// The common value.
        value: f64,
    },
    /// An input column has zero spread, which makes the linear basis rank-deficient (and carries
    /// no information for the kernel).
    #[error(
        "input column {column} is constant (value {value}); with a linear basis H is rank-deficient"
    )]
    ConstantColumn {
        /// The constant column.
        column: usize,
        /// Its value.
        value: f64,
    },
    /// The basis matrix H (or HᵀK⁻¹H) is singular: the basis coefficients are not identifiable.
    #[error("the basis matrix is rank-deficient (HᵀK⁻¹H not positive definite at minor {minor})")]
    RankDeficientBasis {
        /// The leading minor of HᵀK⁻¹H that failed.
        minor: usize,
    },
    /// Two training points coincide while the noise is (fixed at) practically zero, so the
    /// covariance matrix is singular.
    #[error(
        "training rows {first} and {second} are identical while the noise ratio sigma_n/sigma_f = {noise_ratio:e} is fixed at ~0; the covariance is singular (let the noise be fitted, or remove duplicates)"
    )]
    DuplicatePoints {
        /// First row of the pair.
        first: usize,
        /// Second row (identical to `first`).
        second: usize,
        /// The fixed noise ratio σn/σf.
        noise_ratio: f64,
    },
    /// The covariance matrix is not numerically positive definite even after the largest jitter.
    #[error(
        "covariance matrix not positive definite: Cholesky failed at leading minor {minor} of {size} even with jitter {jitter:e} (relative to the diagonal)"
    )]
    NotPositiveDefinite {
        /// 0-based index of the leading minor whose pivot was not positive.
        minor: usize,
        /// Size of the matrix.
        size: usize,
        /// The last (largest) relative jitter tried.
        jitter: f64,
    },
    /// A hyperparameter or option is outside its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Name of the parameter.
        name: String,
        /// The value given.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
    /// An exact factorization would need more memory than [`crate::EXACT_MEMORY_LIMIT_BYTES`]:
    /// refused before allocating (an allocation that large aborts the process instead of
    /// failing).
    #[error(
        "an exact GP on {n} points needs about {:.1} GB (two dense {n}×{n} matrices), more than \
         the limit of {:.1} GB: use a sparse method (VFE or FITC) or a subset of at most \
         {max_points} points",
        *bytes as f64 / 1e9,
        *limit as f64 / 1e9
    )]
    TooLarge {
        /// Number of points of the exact problem.
        n: usize,
        /// Estimated bytes.
        bytes: u64,
        /// The limit, bytes.
        limit: u64,
        /// The largest exact problem within the limit.
        max_points: usize,
    },
    /// The requested combination of options is not supported.
    #[error("unsupported configuration: {0}")]
    Unsupported(String),
    /// Prediction with a user-supplied basis needs the basis rows of the test points.
    #[error(
        "the model has a user-supplied basis with {columns} columns; pass the test points' basis rows"
    )]
    BasisRowsRequired {
        /// Number of basis columns the model expects.
        columns: usize,
    },
    /// A serialized model could not be decoded.
    #[error("could not decode model ({format}): {message}")]
    Decode {
        /// "json" or "postcard".
        format: &'static str,
        /// The decoder's message.
        message: String,
    },
    /// A serialized model has a format version this build cannot read.
    #[error(
        "model format version {found} is not supported (this build reads versions 2 to {supported})"
    )]
    FormatVersion {
        /// Version found in the data.
        found: u32,
        /// Version this build writes and reads.
        supported: u32,
    },
    /// The objective became non-finite during optimization at the given log-parameters.
    #[error("objective is not finite at log-hyperparameters {theta:?}")]
    NonFiniteObjective {
        /// Log-hyperparameters at which it happened.
        theta: Vec<f64>,
    },
}

impl GpError {
    /// True when the error is about the data or options given (the caller can fix the input),
    /// false for numerical failures of a valid problem (not positive definite after the
    /// bounded jitter, a non-finite objective). Command-line tools map the first to exit code 2.
    pub fn is_bad_input(&self) -> bool {
        match self {
            GpError::NonFiniteInput { .. }
            | GpError::ValueTooLarge { .. }
            | GpError::NonFiniteTarget { .. }
            | GpError::NonFiniteBasis { .. }
            | GpError::DimensionMismatch { .. }
            | GpError::TooFewPoints { .. }
            | GpError::ConstantTarget { .. }
            | GpError::ConstantColumn { .. }
            | GpError::RankDeficientBasis { .. }
            | GpError::DuplicatePoints { .. }
            | GpError::InvalidParameter { .. }
            | GpError::TooLarge { .. }
            | GpError::Unsupported(_)
            | GpError::BasisRowsRequired { .. }
            | GpError::Decode { .. }
            | GpError::FormatVersion { .. } => true,
            GpError::NotPositiveDefinite { .. } | GpError::NonFiniteObjective { .. } => false,
        }
    }
}

/// Shorthand for `Result<T, GpError>`.
pub type Result<T> = std::result::Result<T, GpError>;
