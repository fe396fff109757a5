//! Fitted models round-trip through JSON and postcard to bitwise-identical predictions, and the
//! JSON exposes the documented keys.

use gazemap_gp::{Basis, BetaMode, GpError, GpModel, GpParams, Inducing, KernelKind, Method};

use crate::util::{faer_mat, synthetic};

fn models() -> Vec<GpModel> {
    let data = synthetic(60, 3, 0.1, 21);
    let mut out = Vec::new();
    for (method, kernel, basis, beta) in [
        (
            Method::Exact,
            KernelKind::SquaredExponential,
            Basis::Linear,
            BetaMode::Plugin,
        ),
        (
            Method::Exact,
            KernelKind::ArdSquaredExponential,
            Basis::Linear,
            BetaMode::Marginal,
        ),
        (
            Method::Exact,
            KernelKind::Matern52,
            Basis::None,
            BetaMode::Plugin,
        ),
        (
            Method::SubsetOfData,
            KernelKind::SquaredExponential,
            Basis::Constant,
            BetaMode::Plugin,
        ),
        (
            Method::Fitc,
            KernelKind::SquaredExponential,
            Basis::Linear,
            BetaMode::Plugin,
        ),
        (
            Method::Vfe,
            KernelKind::SquaredExponential,
            Basis::Linear,
            BetaMode::Plugin,
        ),
        (
            Method::Vfe,
            KernelKind::SquaredExponential,
            Basis::Linear,
            BetaMode::Marginal,
        ),
    ] {
        let m = GpParams::new()
            .method(method)
            .kernel(kernel)
            .basis(basis)
            .beta(beta)
            .subset_size(30)
            .inducing(Inducing::KMeans(10))
            .seed(5)
            .check()
            .unwrap()
            .fit(&data)
            .unwrap();
        out.push(m);
    }
    out
}

#[test]
fn json_and_postcard_round_trip_bitwise() {
    let test = synthetic(33, 3, 0.1, 22);
    let xt = faer_mat(test.x_rows(), 3);
    for m in models() {
        let p0 = m.predict(xt.as_ref()).unwrap();
        let from_json = GpModel::from_json(&m.to_json()).unwrap();
        let from_bin = GpModel::from_bytes(&m.to_bytes()).unwrap();
        assert_eq!(from_json, m, "{:?}", m.method());
        assert_eq!(from_bin, m);
        for loaded in [from_json, from_bin] {
            let p = loaded.predict(xt.as_ref()).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&p.mean), bits(&p0.mean));
            assert_eq!(bits(&p.var), bits(&p0.var));
            assert_eq!(bits(&p.var_latent), bits(&p0.var_latent));
        }
    }
}

#[test]
fn json_exposes_documented_keys() {
    let m = &models()[0];
    let v: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    for key in [
        "format_version",
        "hyperparameters",
        "beta",
        "log_marginal_likelihood",
        "method",
        "basis",
        "kernel",
        "n_train",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    let h = &v["hyperparameters"];
    assert_eq!(h["sigma_f"].as_f64().unwrap(), m.hyperparameters().sigma_f);
    assert_eq!(
        h["length_scale"].as_f64().unwrap(),
        m.hyperparameters().length_scale[0]
    );
    assert_eq!(h["sigma_n"].as_f64().unwrap(), m.hyperparameters().sigma_n);
    assert_eq!(v["method"], "exact");
    assert_eq!(v["basis"], "linear");
    assert_eq!(v["kernel"], "se");
    assert_eq!(v["n_train"], 60);
    assert_eq!(v["beta"].as_array().unwrap().len(), 4);
}

#[test]
fn wrong_format_version_and_garbage_are_errors() {
    let m = &models()[2];
    let mut v: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    v["format_version"] = 99.into();
    let e = GpModel::from_json(&v.to_string()).unwrap_err();
    assert_eq!(
        e,
        GpError::FormatVersion {
            found: 99,
            supported: gazemap_gp::FORMAT_VERSION
        }
    );
    // an unknown key (a typo) is refused
    let mut typo: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    typo["hyperparameters"]["sigma_m"] = 0.1.into();
    assert!(matches!(
        GpModel::from_json(&typo.to_string()),
        Err(GpError::Decode { .. })
    ));
    // a model without centres is refused, not a panic at prediction
    let mut empty: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    for key in ["centers", "weights", "l"] {
        empty["predictor"][key] = serde_json::Value::Array(Vec::new());
    }
    assert!(matches!(
        GpModel::from_json(&empty.to_string()),
        Err(GpError::Decode {
            format: "model",
            ..
        })
    ));
    assert!(matches!(
        GpModel::from_json("{"),
        Err(GpError::Decode { format: "json", .. })
    ));
    assert!(matches!(
        GpModel::from_bytes(&[1, 2, 3]),
        Err(GpError::Decode {
            format: "postcard",
            ..
        })
    ));
}

mod properties {
    use gazemap_gp::{GpModel, GpParams, Hyperparameters};
    use proptest::prelude::*;

    use crate::util::{faer_mat, synthetic};

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// Any fixed-hyperparameter model round-trips through JSON and postcard bitwise.
        #[test]
        fn round_trip_any_hyperparameters(sf in 0.05f64..20.0, ell in 0.05f64..20.0, sn in 1e-3f64..5.0, seed in 0u64..1000) {
            let data = synthetic(15, 2, 0.1, seed);
            let m = GpParams::new().fixed(Hyperparameters::new(sf, ell, sn)).check().unwrap().fit(&data).unwrap();
            let xt = faer_mat(synthetic(5, 2, 0.1, seed + 1).x_rows(), 2);
            let p = m.predict(xt.as_ref()).unwrap();
            for back in [GpModel::from_json(&m.to_json()).unwrap(), GpModel::from_bytes(&m.to_bytes()).unwrap()] {
                let q = back.predict(xt.as_ref()).unwrap();
                prop_assert_eq!(&q, &p);
            }
        }
    }
}

/// Regression, issue 17 defect 6: a binary model with one flipped byte predicted an sd of
/// 1e-79 and a JSON model with a corrupted value was accepted. Every single-bit flip of a
/// binary model is now refused (CRC-32), and so is a JSON model whose stored factor or weights
/// were corrupted.
#[test]
fn corrupted_models_are_refused() {
    let model = &models()[0];
    let bytes = model.to_bytes();
    for i in 0..bytes.len() {
        for bit in [0, 3, 7] {
            let mut b = bytes.clone();
            b[i] ^= 1 << bit;
            match GpModel::from_bytes(&b) {
                Err(GpError::Decode { .. }) => {}
                other => panic!("byte {i} bit {bit}: {other:?}"),
            }
        }
    }
    let e = GpModel::from_bytes(&bytes[..bytes.len() - 1]).unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");
    // JSON: the factor's first diagonal entry negative, a weight that overflows to infinity.
    let json: serde_json::Value = serde_json::from_str(&model.to_json()).unwrap();
    let mut bad = json.clone();
    let l0 = bad["predictor"]["l"][0].as_f64().unwrap();
    bad["predictor"]["l"][0] = serde_json::json!(-l0);
    let e = GpModel::from_json(&bad.to_string()).unwrap_err();
    assert!(e.to_string().contains("diagonal entry 0"), "{e}");
    let text = json
        .to_string()
        .replacen("\"weights\":[", "\"weights\":[1e999,", 1);
    assert!(GpModel::from_json(&text).is_err());
}
