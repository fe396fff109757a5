//! Against scikit-learn 1.9.1 and NumPy closed forms (values in tests/data/reference.json, from
//! reference/generate.py): LML and gradient to 1e-9 relative, predictive mean and sd to 1e-8,
//! and the optimized LML no worse than scikit-learn's optimum.

use gazemap_gp::{Basis, BetaMode, GpParams, Hyperparameters, KernelKind, TrainingData};
use serde_json::Value;

use crate::util::{assert_close, faer_mat, reference, rows_f64, vec_f64};

fn check_cases(data: &Value, cases: &Value) {
    let (x, d) = rows_f64(&data["x"]);
    let y = vec_f64(&data["y"]);
    let (xt, _) = rows_f64(&data["x_test"]);
    let train = TrainingData::from_rows(x, d, y).unwrap();
    for case in cases.as_array().unwrap() {
        let kernel: KernelKind = case["kernel"].as_str().unwrap().parse().unwrap();
        let basis: Basis = case["basis"].as_str().unwrap().parse().unwrap();
        let beta: BetaMode = case["beta_mode"].as_str().unwrap().parse().unwrap();
        let h = Hyperparameters {
            sigma_f: case["sigma_f"].as_f64().unwrap(),
            length_scale: vec_f64(&case["length_scale"]),
            sigma_n: case["sigma_n"].as_f64().unwrap(),
            noise: None,
        };
        let name = format!("{kernel:?}/{basis:?}/{beta:?}");
        let params = GpParams::new()
            .basis(basis)
            .kernel(kernel)
            .beta(beta)
            .fixed(h.clone())
            .check()
            .unwrap();
        let ev = params.log_marginal_likelihood(&train, &h).unwrap();
        assert_close(
            &format!("{name} lml"),
            &[ev.value],
            &[case["lml"].as_f64().unwrap()],
            1e-9,
            0.0,
        );
        let g_ref = vec_f64(&case["grad"]);
        let gscale = g_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert_close(
            &format!("{name} gradient"),
            &ev.gradient,
            &g_ref,
            1e-9,
            1e-9 * gscale,
        );
        if let Some(b) = case.get("beta") {
            assert_close(&format!("{name} beta"), &ev.beta, &vec_f64(b), 1e-8, 1e-10);
        }
        let model = params.fit(&train).unwrap();
        assert_close(
            &format!("{name} model lml"),
            &[model.log_marginal_likelihood()],
            &[case["lml"].as_f64().unwrap()],
            1e-9,
            0.0,
        );
        let pred = model.predict(faer_mat(&xt, d).as_ref()).unwrap();
        assert_close(
            &format!("{name} mean"),
            &pred.mean,
            &vec_f64(&case["mean"]),
            1e-8,
            1e-10,
        );
        assert_close(
            &format!("{name} sd"),
            &pred.sd(),
            &vec_f64(&case["sd"]),
            1e-8,
            1e-10,
        );
        assert_close(
            &format!("{name} sd_latent"),
            &pred.sd_latent(),
            &vec_f64(&case["sd_latent"]),
            1e-8,
            1e-10,
        );
        // the single-point path agrees with the batch path
        for (t, row) in xt.chunks(d).enumerate() {
            let pp = model.predict_point(row).unwrap();
            assert_close(
                &format!("{name} point mean"),
                &[pp.mean],
                &[pred.mean[t]],
                1e-12,
                1e-14,
            );
            assert_close(
                &format!("{name} point var"),
                &[pp.var],
                &[pred.var[t]],
                1e-12,
                1e-14,
            );
        }
    }
}

#[test]
fn zero_mean_kernels_match_sklearn() {
    let r = reference();
    check_cases(&r["sklearn_data"], &r["sklearn_cases"]);
}

#[test]
fn linear_basis_plugin_and_marginal_match_numpy() {
    let r = reference();
    check_cases(&r["basis_data"], &r["basis_cases"]);
}

#[test]
fn optimized_lml_is_at_least_sklearns() {
    let r = reference();
    let (x, d) = rows_f64(&r["optimum_data"]["x"]);
    let y = vec_f64(&r["optimum_data"]["y"]);
    let train = TrainingData::from_rows(x, d, y).unwrap();
    let sk = r["optimum"]["lml"].as_f64().unwrap();
    for profile in [true, false] {
        let model = GpParams::new()
            .basis(Basis::None)
            .profile_sigma_f(profile)
            .restarts(2)
            .seed(7)
            .check()
            .unwrap()
            .fit(&train)
            .unwrap();
        let lml = model.log_marginal_likelihood();
        assert!(
            lml >= sk - 1e-6 * sk.abs(),
            "profile={profile}: our optimum {lml:.12} < sklearn's {sk:.12} (report {:?})",
            model.report()
        );
        assert!(model.report().converged, "{:?}", model.report());
        let h = model.hyperparameters();
        assert_close(
            "sigma_f",
            &[h.sigma_f],
            &[r["optimum"]["sigma_f"].as_f64().unwrap()],
            1e-3,
            0.0,
        );
        assert_close(
            "length_scale",
            &h.length_scale,
            &[r["optimum"]["length_scale"].as_f64().unwrap()],
            1e-3,
            0.0,
        );
        assert_close(
            "sigma_n",
            &[h.sigma_n],
            &[r["optimum"]["sigma_n"].as_f64().unwrap()],
            1e-3,
            0.0,
        );
    }
}

/// y = 2 + 3x₀ − x₁ exactly: GLS recovers β exactly at any hyperparameters, and a fit (whose
/// residual is zero, so σf and σn run to their lower bounds) still returns it.
#[test]
fn linear_basis_recovers_beta_on_exactly_linear_data() {
    let data = crate::util::synthetic(50, 2, 0.0, 41);
    let x = data.x_rows().to_vec();
    let y: Vec<f64> = x.chunks(2).map(|r| 2.0 + 3.0 * r[0] - r[1]).collect();
    let data = TrainingData::from_rows(x, 2, y).unwrap();
    let truth = [2.0, 3.0, -1.0];
    for beta in [BetaMode::Plugin, BetaMode::Marginal] {
        let fixed = GpParams::new()
            .beta(beta)
            .fixed(Hyperparameters::new(1.0, 0.7, 0.1))
            .check()
            .unwrap()
            .fit(&data)
            .unwrap();
        assert_close("beta (fixed)", fixed.beta(), &truth, 1e-10, 1e-10);
        let fitted = GpParams::new()
            .beta(beta)
            .check()
            .unwrap()
            .fit(&data)
            .unwrap();
        assert_close("beta (fitted)", fitted.beta(), &truth, 1e-8, 1e-8);
        assert!(fitted.log_marginal_likelihood().is_finite());
    }
}
