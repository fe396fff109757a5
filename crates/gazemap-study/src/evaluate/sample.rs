//! Which training frames of a fold measure the train split ([`TrainSample`]: all, or a seeded
//! random sample) and the sample's binomial standard error.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Default size of the per-fold random sample of training frames that measures the train split:
/// the binomial standard error of a fold's 95% train coverage near 0.93 is then
/// √(0.93 · 0.07 / 5000) ≈ 0.36 percentage points, and that of Table I's mean over 16 folds
/// about 0.09 points, below the table's last digit.
pub const DEFAULT_TRAIN_SAMPLE: usize = 5000;

/// Which training frames of a fold measure the train split (coverage, NLPD, angular error,
/// Fig. 5's training points). Fitting always uses every training frame the preset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainSample {
    /// Every training frame.
    All,
    /// A random sample of this many training frames per fold (every frame when the fold has
    /// no more, or with 0), drawn without replacement and seeded by the model seed, the phase and the
    /// fold: the same for any number of threads.
    Random(usize),
}

impl Default for TrainSample {
    /// [`TrainSample::Random`] of [`DEFAULT_TRAIN_SAMPLE`] frames.
    fn default() -> Self {
        TrainSample::Random(DEFAULT_TRAIN_SAMPLE)
    }
}

impl std::fmt::Display for TrainSample {
    /// `all`, or the sample size (the command line's `--train-sample` value).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrainSample::All => f.write_str("all"),
            TrainSample::Random(n) => write!(f, "{n}"),
        }
    }
}

impl TrainSample {
    /// The indices (sorted) of the frames of a fold's `n` training frames that are measured.
    /// `stream` distinguishes the folds of a phase and the phases.
    pub fn indices(self, n: usize, seed: u64, stream: u64) -> Vec<usize> {
        match self {
            TrainSample::Random(m) if m > 0 && m < n => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ TRAIN_SAMPLE_SALT);
                rng.set_stream(stream);
                let mut idx = rand::seq::index::sample(&mut rng, n, m).into_vec();
                idx.sort_unstable();
                idx
            }
            _ => (0..n).collect(),
        }
    }
}

/// Separates the train sample's random stream from the model's (subsets, k-means++).
const TRAIN_SAMPLE_SALT: u64 = 0x7472_6169_6e5f_7361;

/// Binomial standard error of a coverage `c` measured on `n` of `total` frames drawn without
/// replacement: `√(c(1 − c)/n · (total − n)/(total − 1))`; 0 when every frame is measured.
pub fn sample_standard_error(c: f64, n: usize, total: usize) -> f64 {
    if n == 0 || n >= total {
        return 0.0;
    }
    let fpc = (total - n) as f64 / (total - 1) as f64;
    (c * (1.0 - c) / n as f64 * fpc).sqrt()
}
