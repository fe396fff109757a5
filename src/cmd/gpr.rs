//! `gazemap gpr fit` and `gazemap gpr predict`: a `fitrgp`-like tool over `gazemap-gp` that
//! reads CSV tables by column name and writes models and predictions.
//!
//! A model file is the GP crate's model (JSON, or its compact binary form) plus the names of
//! the input and target columns it was fitted on, so `predict` finds its inputs by name.

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use gazemap_formats::{NumericTable, read_numeric_columns, write_atomic};
use gazemap_gp::faer::MatRef;
use gazemap_gp::{
    Basis, BetaMode, FitEvent, GpError, GpModel, GpParams, Hyperparameters, Inducing, KernelKind,
    Method, NoiseBasis, TrainingData, ValidGpParams, WarmStart,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::cmd::args::flag_of;
use crate::exit::UsageError;

/// `gazemap gpr …`
#[derive(Debug, Args)]
pub struct GprArgs {
    #[command(subcommand)]
    pub command: GprCommand,
}

#[derive(Debug, Subcommand)]
pub enum GprCommand {
    /// Fit a Gaussian-process regression to columns of a CSV file.
    ///
    /// The model is y = h(x)ᵀβ + f(x) + ε with f ~ GP(0, k) and ε ~ N(0, σn²). Hyperparameters
    /// (σf, ℓ, σn) maximize the log marginal likelihood by L-BFGS in log space, started as
    /// MATLAB fitrgp does (ℓ = mean of the column standard deviations of X, σf = σn =
    /// std(y)/√2). With --beta plugin, β is the generalized least-squares estimate and the
    /// likelihood is β-profiled (fitrgp's behaviour); with --beta marginal, β is integrated out
    /// under a vague prior (Rasmussen & Williams §2.7). --basis none with --kernel se is
    /// scikit-learn's GaussianProcessRegressor with ConstantKernel * RBF + WhiteKernel
    /// (normalize_y=False).
    ///
    /// Examples:
    ///   gazemap gpr fit --data train.csv --x x1,x2,x3 --y y --out model.json
    ///   gazemap gpr fit --data big.csv --x a,b --y t --method vfe --inducing 256 --out model.gpm
    ///   gazemap gpr fit --data train.csv --x x1 --y y --fixed sigma_f=1,length_scale=0.5,sigma_n=0.1 --out m.json
    #[command(verbatim_doc_comment)]
    Fit(FitArgs),
    /// Predict with a fitted model: mean, standard deviations and an interval per row.
    ///
    /// Writes the columns mean, sd_latent (of the latent f), sd (of a new observation, with
    /// noise), lower and upper (the central 100(1−α)% interval of a new observation), one row
    /// per input row, in order.
    ///
    /// Example:
    ///   gazemap gpr predict --model model.json --data test.csv --out pred.csv --alpha 0.05
    #[command(verbatim_doc_comment)]
    Predict(PredictArgs),
}

fn parse_warm_start(s: &str) -> Result<WarmStart, String> {
    match s {
        "auto" => Ok(WarmStart::Auto),
        "off" => Ok(WarmStart::Off),
        n => n
            .parse::<usize>()
            .ok()
            .filter(|&k| k >= 2)
            .map(WarmStart::Subset)
            .ok_or_else(|| format!("expected auto, off or a number of rows >= 2, got {n:?}")),
    }
}

/// The GP crate's fitting defaults: the one home of `gpr fit`'s defaults below.
fn gp_defaults() -> ValidGpParams {
    GpParams::default()
        .check()
        .expect("the GP crate's defaults are valid")
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BasisArg {
    /// Zero mean.
    None,
    /// h(x) = 1.
    Constant,
    /// h(x) = [1, x].
    Linear,
}

impl From<BasisArg> for Basis {
    fn from(b: BasisArg) -> Self {
        match b {
            BasisArg::None => Basis::None,
            BasisArg::Constant => Basis::Constant,
            BasisArg::Linear => Basis::Linear,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KernelArg {
    /// Isotropic squared exponential σf² exp(−|x−x'|²/2ℓ²).
    Se,
    /// Squared exponential with one length scale per input (ARD).
    ArdSe,
    /// Matérn 5/2, isotropic.
    Matern52,
}

impl From<KernelArg> for KernelKind {
    fn from(k: KernelArg) -> Self {
        match k {
            KernelArg::Se => KernelKind::SquaredExponential,
            KernelArg::ArdSe => KernelKind::ArdSquaredExponential,
            KernelArg::Matern52 => KernelKind::Matern52,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Exact GP (up to ~10k rows).
    Exact,
    /// Subset of data: an exact GP on an active set of --subset rows (fitrgp's 'sd').
    Sd,
    /// FITC sparse approximation with --inducing points.
    Fitc,
    /// VFE (Titsias 2009) sparse approximation with --inducing points.
    Vfe,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Exact => Method::Exact,
            MethodArg::Sd => Method::SubsetOfData,
            MethodArg::Fitc => Method::Fitc,
            MethodArg::Vfe => Method::Vfe,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BetaArg {
    /// Generalized least squares plug-in (fitrgp).
    Plugin,
    /// Marginalized under a vague prior.
    Marginal,
}

impl From<BetaArg> for BetaMode {
    fn from(b: BetaArg) -> Self {
        match b {
            BetaArg::Plugin => BetaMode::Plugin,
            BetaArg::Marginal => BetaMode::Marginal,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NoiseBasisArg {
    /// One noise level everywhere (the homoscedastic GP).
    Constant,
    /// ln σn²(x) linear in the standardized inputs (d weights).
    Linear,
    /// ln σn²(x) linear and quadratic in the standardized inputs (2d weights).
    Quadratic,
}

impl From<NoiseBasisArg> for NoiseBasis {
    fn from(n: NoiseBasisArg) -> Self {
        match n {
            NoiseBasisArg::Constant => NoiseBasis::Constant,
            NoiseBasisArg::Linear => NoiseBasis::Linear,
            NoiseBasisArg::Quadratic => NoiseBasis::Quadratic,
        }
    }
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Training data: CSV with a header row.
    #[arg(long, value_name = "CSV")]
    pub data: std::path::PathBuf,
    /// Input columns, comma-separated.
    #[arg(long, value_name = "COL,COL,…", value_delimiter = ',', required = true)]
    pub x: Vec<String>,
    /// Target column.
    #[arg(long, value_name = "COL")]
    pub y: String,
    /// Basis functions of the mean.
    #[arg(long, value_enum,
          default_value_t = flag_of(gp_defaults().basis()).expect("the default basis has a flag"))]
    pub basis: BasisArg,
    /// Covariance function.
    #[arg(long, value_enum,
          default_value_t = flag_of(gp_defaults().kernel()).expect("the default kernel has a flag"))]
    pub kernel: KernelArg,
    /// Exact or approximate method.
    #[arg(long, value_enum,
          default_value_t = flag_of(gp_defaults().method()).expect("the default method has a flag"))]
    pub method: MethodArg,
    /// Number of inducing points (fitc, vfe), chosen by seeded k-means++.
    #[arg(long, value_name = "M",
          default_value_t = gp_defaults().inducing().kmeans_count().expect("k-means by default"))]
    pub inducing: usize,
    /// Size of the active set (sd).
    #[arg(long, value_name = "M", default_value_t = gp_defaults().subset_size())]
    pub subset: usize,
    /// How β is handled.
    #[arg(long, value_enum, default_value_t = flag_of(gp_defaults().beta()).expect("the default β mode has a flag"))]
    pub beta: BetaArg,
    /// The log noise variance's basis (heteroscedastic GP, docs/model.md): its weights are
    /// fitted with the kernel.
    #[arg(long, value_enum, default_value_t = flag_of(gp_defaults().noise()).expect("the default noise basis has a flag"))]
    pub noise: NoiseBasisArg,
    /// Fix the hyperparameters instead of fitting them: sigma_f=…,length_scale=…,sigma_n=…
    /// (for ard-se, length_scale=l1:l2:…).
    #[arg(long, value_name = "K=V,…")]
    pub fixed: Option<String>,
    /// Extra optimizer runs from seeded random starts.
    #[arg(long, default_value_t = gp_defaults().restarts())]
    pub restarts: usize,
    /// Start the search from the optimum of a looser search on a seeded random subset:
    /// `auto` (exact fits of ≥ 1500 rows on 500; sparse fits on k = max(10·inducing, rows/10)
    /// when rows ≥ 4k; otherwise none), `off`, or a number of rows. The search on all rows then
    /// applies its usual stopping rules.
    #[arg(long, value_name = "auto|off|N", value_parser = parse_warm_start,
          default_value_t = gp_defaults().warm_start())]
    pub warm_start: WarmStart,
    /// Seed of every random choice (restarts, subsets, k-means++).
    #[arg(long, default_value_t = gp_defaults().seed())]
    pub seed: u64,
    /// Model file to write: .json for JSON, any other extension for the compact binary form.
    #[arg(long, value_name = "FILE")]
    pub out: std::path::PathBuf,
}

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// A model written by `gazemap gpr fit`.
    #[arg(long, value_name = "FILE")]
    pub model: std::path::PathBuf,
    /// Inputs: CSV with a header row holding the model's input columns.
    #[arg(long, value_name = "CSV")]
    pub data: std::path::PathBuf,
    /// Output CSV.
    #[arg(long, value_name = "CSV")]
    pub out: std::path::PathBuf,
    /// Interval level: lower/upper bound the central 100(1−α)% of a new observation.
    #[arg(long, default_value_t = gazemap_gp::DEFAULT_INTERVAL_ALPHA)]
    pub alpha: f64,
}

/// Runs `gazemap gpr …`.
pub fn run(args: &GprArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        GprCommand::Fit(a) => fit(a),
        GprCommand::Predict(a) => predict(a),
    }
}

/// The column names stored beside the GP model.
#[derive(Debug, Serialize, Deserialize)]
struct Columns {
    x_columns: Vec<String>,
    y_column: String,
}

/// Magic bytes of the binary model file.
const BINARY_MAGIC: &[u8; 12] = b"gazemap-gpr\0";

/// A GP error about a row or a column of the training data, said in the CSV's terms: the
/// file, the data row (1 = the first after the header) and the column's name. Other errors
/// pass unchanged; the GP error stays the cause (so the exit code is still bad input).
fn in_csv_terms(e: GpError, path: &Path, x: &[String], y: &str, basis: Basis) -> anyhow::Error {
    let name = |j: usize| x.get(j).map_or("?", String::as_str);
    let file = path.display();
    let text = match &e {
        GpError::ValueTooLarge {
            what,
            row,
            column,
            value,
        } => {
            let column = if what.starts_with("target") {
                y
            } else {
                name(*column)
            };
            format!(
                "{file}: data row {}, column {column:?}: {value:e} is beyond ±1e150, where the kernel's squared distances overflow: rescale the column",
                row + 1
            )
        }
        GpError::ConstantColumn { column, value } => format!(
            "{file}: column {:?} is constant ({value}): with a linear basis the design matrix is rank-deficient; drop the column or use --basis constant",
            name(*column)
        ),
        GpError::RankDeficientBasis { minor } if basis == Basis::Linear && *minor >= 1 => {
            let column = name(minor - 1);
            let before: Vec<&str> = x[..minor - 1].iter().map(String::as_str).collect();
            format!(
                "{file}: column {column:?} is (numerically) a linear combination of the intercept{}{}: the linear basis is rank-deficient; drop one of the collinear columns",
                if before.is_empty() { "" } else { " and " },
                before.join(", ")
            )
        }
        GpError::RankDeficientBasis { .. } => format!(
            "{file}: the basis functions are collinear on these rows (the design matrix is rank-deficient)"
        ),
        _ => return e.into(),
    };
    anyhow::Error::new(e).context(text)
}

fn fit(args: &FitArgs) -> anyhow::Result<ExitCode> {
    gazemap_formats::check_output(&args.out, &[&args.data])?;
    let mut names: Vec<&str> = args.x.iter().map(String::as_str).collect();
    if names.contains(&args.y.as_str()) {
        return Err(UsageError(format!("--y {:?} is also one of the --x columns", args.y)).into());
    }
    if let Some((i, name)) = names
        .iter()
        .enumerate()
        .find(|(i, n)| names[..*i].contains(n))
    {
        return Err(UsageError(format!(
            "--x names the column {name:?} twice (positions {} and {}): give each input column once",
            names.iter().position(|n| n == name).map_or(0, |p| p + 1),
            i + 1
        ))
        .into());
    }
    names.push(&args.y);
    let table = read_numeric_columns(&args.data, &names)?;
    if table.rows() == 0 {
        return Err(UsageError(format!(
            "{}: no data rows after the header: a GP needs training rows",
            args.data.display()
        ))
        .into());
    }
    let d = args.x.len();
    let x: Vec<f64> = (0..table.rows())
        .flat_map(|i| table.row(i)[..d].to_vec())
        .collect();
    let y = table.column(d);
    let basis = Basis::from(args.basis);
    let in_csv_terms = |e: GpError| in_csv_terms(e, &args.data, &args.x, &args.y, basis);
    let data = TrainingData::from_rows(x, d, y).map_err(in_csv_terms)?;

    let mut params = GpParams::new()
        .basis(basis)
        .kernel(args.kernel.into())
        .method(args.method.into())
        .beta(args.beta.into())
        .noise(args.noise.into())
        .inducing(Inducing::KMeans(args.inducing))
        .subset_size(args.subset)
        .restarts(args.restarts)
        .warm_start(args.warm_start)
        .seed(args.seed);
    if let Some(spec) = &args.fixed {
        params = params.fixed(parse_fixed(spec)?);
    }
    let params = params.check().map_err(|e| UsageError(e.to_string()))?;

    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} fitting: {msg} [{elapsed}]")
            .expect("valid template"),
    );
    let mut observer = |event: &FitEvent| match event {
        FitEvent::RunStarted { run, runs } => bar.set_message(format!("run {}/{runs}", run + 1)),
        FitEvent::Iteration {
            run,
            iteration,
            log_marginal_likelihood,
            ..
        } => {
            bar.set_message(format!(
                "run {} iteration {iteration}, log marginal likelihood {log_marginal_likelihood:.6}",
                run + 1
            ));
            bar.tick();
        }
        FitEvent::Stage(stage) => bar.set_message((*stage).to_owned()),
        // Events added later: nothing to show.
        _ => {}
    };
    let model = params
        .fit_observed(&data, &mut observer)
        .map_err(in_csv_terms)?;
    bar.finish_and_clear();

    let columns = Columns {
        x_columns: args.x.clone(),
        y_column: args.y.clone(),
    };
    save_model(&args.out, &model, &columns)?;
    let h = model.hyperparameters();
    let report = model.report();
    let mut stderr = std::io::stderr().lock();
    writeln!(
        stderr,
        "fitted {} rows: sigma_f {:.6} length_scale {:?} sigma_n {:.6}, log marginal likelihood {:.6} ({}, {} iterations)",
        model.n_train(),
        h.sigma_f,
        h.length_scale,
        h.sigma_n,
        model.log_marginal_likelihood(),
        if report.converged {
            "converged"
        } else {
            "NOT converged"
        },
        report.iterations,
    )?;
    if report.jitter > 0.0 {
        // A (near-)noise-free GP interpolates: its kernel matrix is singular to working
        // precision and the jitter that rescued it does not make the predictions sensible.
        writeln!(
            stderr,
            "warning: the kernel matrix was singular to working precision and needed a jitter \
             of {:.1e} (relative) to factor{}; predictions away from the training points may be \
             far off: fit sigma_n instead of fixing it, or fix it at ≥ 1e-6·sigma_f",
            report.jitter,
            if h.sigma_n <= 1e-6 * h.sigma_f {
                format!(" (sigma_n = {} is at or below 1e-6·sigma_f)", h.sigma_n)
            } else {
                String::new()
            }
        )?;
    }
    writeln!(stderr, "wrote {}", args.out.display())?;
    Ok(ExitCode::SUCCESS)
}

fn parse_fixed(spec: &str) -> anyhow::Result<Hyperparameters> {
    let (mut sigma_f, mut length_scale, mut sigma_n) = (None, None, None);
    let bad = |msg: String| UsageError(format!("--fixed {spec:?}: {msg}"));
    for part in spec.split(',') {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| bad(format!("{part:?} is not KEY=VALUE")))?;
        let number = |v: &str| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| bad(format!("{v:?} is not a number")))
        };
        match key.trim() {
            "sigma_f" => sigma_f = Some(number(value)?),
            "sigma_n" => sigma_n = Some(number(value)?),
            "length_scale" => {
                length_scale = Some(
                    value
                        .split(':')
                        .map(number)
                        .collect::<Result<Vec<_>, _>>()?,
                )
            }
            other => {
                return Err(bad(format!(
                    "unknown key {other:?} (expected sigma_f, length_scale, sigma_n)"
                ))
                .into());
            }
        }
    }
    match (sigma_f, length_scale, sigma_n) {
        (Some(sigma_f), Some(length_scale), Some(sigma_n)) => Ok(Hyperparameters {
            sigma_f,
            length_scale,
            sigma_n,
            noise: None,
        }),
        _ => Err(bad("give all of sigma_f, length_scale and sigma_n".to_owned()).into()),
    }
}

fn save_model(path: &Path, model: &GpModel, columns: &Columns) -> anyhow::Result<()> {
    if is_json(path) {
        // The GP model's own keys stay at the top level; the column names are added beside them.
        let mut value: serde_json::Value = serde_json::from_str(&model.to_json())?;
        let object = value
            .as_object_mut()
            .context("the GP model serializes to a JSON object")?;
        object.insert(
            "x_columns".into(),
            serde_json::to_value(&columns.x_columns)?,
        );
        object.insert("y_column".into(), serde_json::to_value(&columns.y_column)?);
        let mut text = serde_json::to_string_pretty(&value)?;
        text.push('\n');
        gazemap_formats::write_text_atomic(path, &text)?;
    } else {
        let header = serde_json::to_vec(columns)?;
        let body = model.to_bytes();
        write_atomic(path, |w| {
            let io = gazemap_formats::write_error(path);
            w.write_all(BINARY_MAGIC).map_err(&io)?;
            w.write_all(&(header.len() as u32).to_le_bytes())
                .map_err(&io)?;
            w.write_all(&header).map_err(&io)?;
            w.write_all(&body).map_err(&io)
        })?;
    }
    Ok(())
}

fn is_json(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

fn load_model(path: &Path) -> anyhow::Result<(GpModel, Columns)> {
    let bytes = gazemap_formats::read_bytes(path)?;
    let bad =
        |msg: String| UsageError(format!("{}: not a gazemap GP model: {msg}", path.display()));
    if let Some(rest) = bytes.strip_prefix(BINARY_MAGIC.as_slice()) {
        let (len, rest) = rest
            .split_first_chunk::<4>()
            .ok_or_else(|| bad("truncated header".into()))?;
        let len = u32::from_le_bytes(*len) as usize;
        if rest.len() < len {
            return Err(bad("truncated header".into()).into());
        }
        let columns: Columns =
            serde_json::from_slice(&rest[..len]).map_err(|e| bad(e.to_string()))?;
        let model = GpModel::from_bytes(&rest[len..]).map_err(|e| bad(e.to_string()))?;
        return Ok((model, columns));
    }
    let text =
        std::str::from_utf8(&bytes).map_err(|_| bad("neither JSON nor the binary form".into()))?;
    let mut value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let object = value
        .as_object_mut()
        .ok_or_else(|| bad("not a JSON object".into()))?;
    let x_columns = object
        .remove("x_columns")
        .ok_or_else(|| bad("no \"x_columns\" key".into()))?;
    let y_column = object
        .remove("y_column")
        .ok_or_else(|| bad("no \"y_column\" key".into()))?;
    let columns = Columns {
        x_columns: serde_json::from_value(x_columns).map_err(|e| bad(e.to_string()))?,
        y_column: serde_json::from_value(y_column).map_err(|e| bad(e.to_string()))?,
    };
    let model = GpModel::from_json(&value.to_string()).map_err(|e| bad(e.to_string()))?;
    Ok((model, columns))
}

fn predict(args: &PredictArgs) -> anyhow::Result<ExitCode> {
    gazemap_formats::check_output(&args.out, &[&args.model, &args.data])?;
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!(UsageError(format!(
            "--alpha {} must be in (0, 1)",
            args.alpha
        )));
    }
    let (model, columns) = load_model(&args.model)?;
    let names: Vec<&str> = columns.x_columns.iter().map(String::as_str).collect();
    let table = read_numeric_columns(&args.data, &names)?;
    let n = table.rows();
    let d = names.len();
    let x = MatRef::from_row_major_slice(table.data(), n, d);
    let prediction = model
        .predict(x)
        .with_context(|| format!("predicting {} rows of {}", n, args.data.display()))?;
    let (lower, upper) = prediction.interval(args.alpha)?;
    let sd_latent = prediction.sd_latent();
    let sd = prediction.sd();
    let mut data = Vec::with_capacity(n * 5);
    for i in 0..n {
        data.extend([prediction.mean[i], sd_latent[i], sd[i], lower[i], upper[i]]);
    }
    let out = NumericTable::new(
        ["mean", "sd_latent", "sd", "lower", "upper"]
            .iter()
            .map(|s| (*s).to_owned())
            .collect(),
        data,
    );
    out.write(&args.out)?;
    writeln!(
        std::io::stderr().lock(),
        "predicted {n} rows; wrote {}",
        args.out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}
