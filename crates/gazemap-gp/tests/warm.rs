//! The warm start: the search on all data, started from a subset's optimum, ends at the same
//! optimum as the cold search (same LML to 1e-6 relative, hyperparameters to 1% — the
//! likelihood is flat there), for the exact and the sparse methods, and the report says so.

use gazemap_gp::{Basis, BetaMode, GpModel, GpParams, Inducing, Method, WarmStart};

use crate::util::synthetic;

fn fit(method: Method, beta: BetaMode, warm: WarmStart) -> GpModel {
    let data = synthetic(400, 3, 0.1, 41);
    GpParams::new()
        .method(method)
        .basis(Basis::Linear)
        .beta(beta)
        .inducing(Inducing::KMeans(60))
        .warm_start(warm)
        .seed(2)
        .check()
        .unwrap()
        .fit(&data)
        .unwrap()
}

#[test]
fn warm_and_cold_starts_reach_the_same_optimum() {
    for (method, beta) in [
        (Method::Exact, BetaMode::Plugin),
        (Method::Exact, BetaMode::Marginal),
        (Method::Vfe, BetaMode::Plugin),
        (Method::Fitc, BetaMode::Marginal),
    ] {
        let cold = fit(method, beta, WarmStart::Off);
        let warm = fit(method, beta, WarmStart::Subset(100));
        let what = format!("{method:?} {beta:?}");
        assert_eq!(cold.report().warm_start_points, 0, "{what}");
        assert_eq!(warm.report().warm_start_points, 100, "{what}");
        assert!(warm.report().warm_start_evaluations > 0, "{what}");
        assert!(warm.report().converged && cold.report().converged, "{what}");
        let (lc, lw) = (
            cold.log_marginal_likelihood(),
            warm.log_marginal_likelihood(),
        );
        // Both stop at the optimizer's tolerances (or, for the sparse methods, where round-off
        // in the objective ends the line search, ~1e-7 relative); the optimum is flat, so the
        // LMLs agree far better than the hyperparameters. 1e-6·|LML| is the bar for
        // "the same optimum" against scikit-learn.
        assert!(
            (lc - lw).abs() <= 1e-6 * lc.abs().max(1.0),
            "{what}: LML cold {lc} vs warm {lw}"
        );
        let (hc, hw) = (cold.hyperparameters(), warm.hyperparameters());
        for (a, b) in [
            (hc.sigma_f, hw.sigma_f),
            (hc.length_scale[0], hw.length_scale[0]),
            (hc.sigma_n, hw.sigma_n),
        ] {
            assert!((a / b).ln().abs() < 1e-2, "{what}: {hc:?} vs {hw:?}");
        }
        // The auto policy leaves data this small alone.
        assert_eq!(
            fit(method, beta, WarmStart::Auto)
                .report()
                .warm_start_points,
            0
        );
    }
}
