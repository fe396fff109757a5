//! The input-dependent noise (`gazemap_gp::noise`): finite differences of every new gradient
//! (exact, VFE, FITC; the noise weights and the kernel parameters; repeated inducing points),
//! the reduction to the homoscedastic GP, recovery of a known noise function, a scikit-learn
//! reference at fixed per-point noise, and the model file round trip.

use gazemap_gp::faer::Mat;
use gazemap_gp::{
    Basis, BetaMode, GpModel, GpParams, Hyperparameters, Inducing, KernelKind, Method, NoiseBasis,
    NoiseFunction, TrainingData, WarmStart,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::util::{assert_close, synthetic, vec_f64};

/// A noise function on `data` with given weights (standardization from the data).
fn noise_fn(basis: NoiseBasis, data: &TrainingData, weights: &[f64]) -> NoiseFunction {
    let mut f = NoiseFunction::standardized(basis, data.x_rows(), data.dim());
    assert_eq!(f.weights.len(), weights.len());
    f.weights = weights.to_vec();
    f
}

/// Central differences (step 1e-5) of the LML over (ln σf, ln ℓ…, ln σn, w…) against the
/// analytic gradient, to `rel` of the largest entry.
fn check_fd_noise(
    params: GpParams,
    data: &TrainingData,
    h: &Hyperparameters,
    what: &str,
    rel: f64,
) {
    let p = params.check().unwrap();
    let ev = p.log_marginal_likelihood(data, h).unwrap();
    let k = h.length_scale.len();
    let f = h.noise.clone().expect("a noise function");
    let mut u = vec![h.sigma_f.ln()];
    u.extend(h.length_scale.iter().map(|l| l.ln()));
    u.push(h.sigma_n.ln());
    u.extend_from_slice(&f.weights);
    assert_eq!(ev.gradient.len(), u.len(), "{what}: gradient layout");
    let at = |u: &[f64]| {
        let hh = Hyperparameters {
            sigma_f: u[0].exp(),
            length_scale: u[1..=k].iter().map(|e| e.exp()).collect(),
            sigma_n: u[k + 1].exp(),
            noise: Some(NoiseFunction {
                weights: u[k + 2..].to_vec(),
                ..f.clone()
            }),
        };
        p.log_marginal_likelihood(data, &hh).unwrap().value
    };
    let scale = ev.gradient.iter().fold(1.0f64, |m, g| m.max(g.abs()));
    for j in 0..u.len() {
        let step = 1e-5;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[j] += step;
        um[j] -= step;
        let fd = (at(&up) - at(&um)) / (2.0 * step);
        assert!(
            (fd - ev.gradient[j]).abs() <= rel * scale,
            "{what}: d/dθ[{j}] finite difference {fd:.10e} vs analytic {:.10e}",
            ev.gradient[j]
        );
    }
}

fn hetero_hyper(data: &TrainingData, basis: NoiseBasis, kernel: KernelKind) -> Hyperparameters {
    let d = data.dim();
    let length_scale = match kernel {
        KernelKind::ArdSquaredExponential => (0..d).map(|k| 0.8 + 0.3 * k as f64).collect(),
        _ => vec![1.1],
    };
    let w: Vec<f64> = (0..basis.n_weights(d))
        .map(|k| 0.4 * ((k as f64 * 1.7).sin()))
        .collect();
    Hyperparameters {
        sigma_f: 0.9,
        length_scale,
        sigma_n: 0.2,
        noise: Some(noise_fn(basis, data, &w)),
    }
}

#[test]
fn heteroscedastic_gradients_match_finite_differences() {
    let data = synthetic(40, 2, 0.1, 21);
    for method in [Method::Exact, Method::Vfe, Method::Fitc] {
        for noise in [NoiseBasis::Linear, NoiseBasis::Quadratic] {
            for (kernel, basis, beta) in [
                (
                    KernelKind::SquaredExponential,
                    Basis::None,
                    BetaMode::Plugin,
                ),
                (
                    KernelKind::ArdSquaredExponential,
                    Basis::Linear,
                    BetaMode::Plugin,
                ),
                (KernelKind::Matern52, Basis::Linear, BetaMode::Marginal),
            ] {
                let params = GpParams::new()
                    .method(method)
                    .kernel(kernel)
                    .basis(basis)
                    .beta(beta)
                    .noise(noise)
                    .inducing(Inducing::KMeans(10))
                    .seed(5);
                check_fd_noise(
                    params,
                    &data,
                    &hetero_hyper(&data, noise, kernel),
                    &format!("{method:?} {noise:?} {kernel:?} {basis:?} {beta:?}"),
                    1e-6,
                );
            }
        }
    }
}

/// As the homoscedastic check of the same name: repeated inducing points (K_m singular up to
/// jitter) with per-point noise.
#[test]
fn heteroscedastic_gradients_with_repeated_inducing_points_match_finite_differences() {
    let data = synthetic(50, 3, 0.1, 23);
    let mut z = data.x_rows()[..8 * 3].to_vec();
    z.extend_from_slice(&data.x_rows()[..3 * 3]); // three exact repeats
    for method in [Method::Vfe, Method::Fitc] {
        for beta in [BetaMode::Plugin, BetaMode::Marginal] {
            let params = GpParams::new()
                .method(method)
                .basis(Basis::Linear)
                .beta(beta)
                .noise(NoiseBasis::Quadratic)
                .inducing(Inducing::Given(z.clone()));
            let h = hetero_hyper(&data, NoiseBasis::Quadratic, KernelKind::SquaredExponential);
            let ev = params
                .clone()
                .check()
                .unwrap()
                .log_marginal_likelihood(&data, &h)
                .unwrap();
            assert!(ev.jitter > 0.0, "repeated inducing points need jitter");
            check_fd_noise(
                params,
                &data,
                &h,
                &format!("{method:?} {beta:?} repeated"),
                1e-6,
            );
        }
    }
}

/// With zero weights (ψ contributes nothing) the LML, its gradient and the predictions of the
/// heteroscedastic code path are the homoscedastic GP's at the same hyperparameters, for every
/// method. (The constant basis takes the homoscedastic path itself, which the scikit-learn
/// references of `reference.rs` pin.)
#[test]
fn zero_weights_and_the_constant_basis_reduce_to_the_homoscedastic_gp() {
    let data = synthetic(60, 3, 0.1, 25);
    let xt = Mat::from_fn(7, 3, |i, j| 0.4 * i as f64 - 1.2 + 0.1 * j as f64);
    for method in [Method::Exact, Method::Vfe, Method::Fitc] {
        let base = GpParams::new()
            .method(method)
            .inducing(Inducing::KMeans(12))
            .seed(2);
        let homo = Hyperparameters::new(0.9, 1.1, 0.2);
        let zero = homo
            .clone()
            .with_noise(noise_fn(NoiseBasis::Linear, &data, &[0.0; 3]));
        let a = base.clone().check().unwrap();
        let b = base.clone().noise(NoiseBasis::Linear).check().unwrap();
        let ea = a.log_marginal_likelihood(&data, &homo).unwrap();
        let eb = b.log_marginal_likelihood(&data, &zero).unwrap();
        let what = format!("{method:?}");
        assert_close(&format!("{what} lml"), &[eb.value], &[ea.value], 1e-10, 0.0);
        assert_close(
            &format!("{what} grad"),
            &eb.gradient[..3],
            &ea.gradient,
            1e-9,
            1e-10,
        );
        let ma = a
            .clone()
            .params()
            .clone()
            .fixed(homo.clone())
            .check()
            .unwrap();
        let mb = b.params().clone().fixed(zero.clone()).check().unwrap();
        let (pa, pb) = (
            ma.fit(&data).unwrap().predict(xt.as_ref()).unwrap(),
            mb.fit(&data).unwrap().predict(xt.as_ref()).unwrap(),
        );
        assert_close(&format!("{what} mean"), &pb.mean, &pa.mean, 1e-10, 1e-12);
        assert_close(&format!("{what} var"), &pb.var, &pa.var, 1e-10, 1e-12);
    }
}

/// y = sin(x) + ε with σn(x) = exp(−2.8 + 0.25x + 0.3x²) on x ∈ [−2, 2] (0.06 at the centre,
/// 0.12 at −2, 0.33 at +2): the fitted σn(x) (quadratic basis, the truth in its class) follows
/// the truth. Each squared residual is a scaled χ²₁ draw, so the fitted ln σn²(x) of p = 3
/// weights has a standard error of about √(2p/n) = 0.1 at n = 600 (twice that at the ends of
/// the range): a tolerance of 20% on σn (0.36 on ln σn²) is 3–4 standard errors. The
/// homoscedastic fit misses by a factor > 2 at one end or the other.
#[test]
fn recovers_a_known_noise_function() {
    let n = 600;
    let mut rng = ChaCha8Rng::seed_from_u64(2017);
    let truth = |x: f64| (-2.8 + 0.25 * x + 0.3 * x * x).exp();
    let x: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|&x| {
            // Box–Muller
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            let e = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
            x.sin() + truth(x) * e
        })
        .collect();
    let data = TrainingData::from_rows(x, 1, y).unwrap();
    let fitted = |noise, method| {
        GpParams::new()
            .basis(Basis::Linear)
            .method(method)
            .noise(noise)
            .inducing(Inducing::KMeans(20))
            .warm_start(WarmStart::Off)
            .check()
            .unwrap()
            .fit(&data)
            .unwrap()
    };
    for method in [Method::Exact, Method::Vfe] {
        let m = fitted(NoiseBasis::Quadratic, method);
        assert!(m.report().converged, "{method:?}: {:?}", m.report());
        let h = m.hyperparameters();
        for i in 0..=40 {
            let x = -2.0 + 0.1 * i as f64;
            let sd = h.noise_var_at(&[x]).sqrt();
            assert!(
                (sd / truth(x) - 1.0).abs() < 0.2,
                "{method:?} x = {x:.1}: fitted σn {sd:.4} vs {:.4} (weights {:?})",
                truth(x),
                h.noise
            );
        }
        // The predictive variance carries σn²(x*).
        let p = m.predict_point(&[1.5]).unwrap();
        assert!((p.var - p.var_latent - h.noise_var_at(&[1.5])).abs() < 1e-15);
        let homo = fitted(NoiseBasis::Constant, method);
        let s = homo.hyperparameters().sigma_n;
        assert!(
            s / truth(0.0) > 2.0 || truth(2.0) / s > 2.0,
            "{method:?}: {s}"
        );
        assert!(m.log_marginal_likelihood() > homo.log_marginal_likelihood() + 50.0);
    }
}

/// scikit-learn 1.9.1, `GaussianProcessRegressor(kernel=ConstantKernel(0.81) * RBF(0.7),
/// alpha=σn²(xᵢ), optimizer=None, normalize_y=False)` on the data of
/// `crates/gazemap-gp/reference/heteroscedastic.py`, which wrote the pinned numbers
/// (`tests/data/heteroscedastic.json`): the LML
/// (`log_marginal_likelihood_value_`) and the latent mean and standard deviation
/// (`predict(return_std=True)`: scikit-learn does not add `alpha` at test points) at three
/// test points. σn²(x) = 0.01·exp(0.8 z₀ − 0.5 z₁ + 0.3 z₀²/2), z = (x − c)/s with the c, s
/// below.
#[test]
fn per_point_noise_matches_scikit_learn() {
    let r: serde_json::Value =
        serde_json::from_str(include_str!("data/heteroscedastic.json")).expect("valid fixture");
    let (x, y, xt) = (vec_f64(&r["x"]), vec_f64(&r["y"]), vec_f64(&r["x_test"]));
    let (lml, mean, sd) = (
        r["lml"].as_f64().unwrap(),
        vec_f64(&r["mean"]),
        vec_f64(&r["sd_latent"]),
    );
    let data = TrainingData::from_rows(x, 2, y).unwrap();
    let f = NoiseFunction {
        basis: NoiseBasis::Quadratic,
        center: vec![0.1, -0.2],
        scale: vec![1.5, 0.8],
        weights: vec![0.8, -0.5, 0.3, 0.0],
    };
    let h = Hyperparameters::new(0.9, 0.7, 0.1).with_noise(f);
    let params = GpParams::new()
        .basis(Basis::None)
        .kernel(KernelKind::SquaredExponential)
        .noise(NoiseBasis::Quadratic)
        .fixed(h.clone())
        .check()
        .unwrap();
    let ev = params.log_marginal_likelihood(&data, &h).unwrap();
    assert_close("lml vs sklearn", &[ev.value], &[lml], 1e-10, 0.0);
    let model = params.fit(&data).unwrap();
    let xt = Mat::from_fn(xt.len() / 2, 2, |i, j| xt[2 * i + j]);
    let p = model.predict(xt.as_ref()).unwrap();
    assert_close("mean vs sklearn", &p.mean, &mean, 1e-9, 1e-12);
    assert_close("sd vs sklearn", &p.sd_latent(), &sd, 1e-8, 1e-12);
}

/// The noise function travels in both encodings; a version-2 file (before noise functions)
/// still loads, as a homoscedastic model.
#[test]
fn noise_function_round_trips_and_version_2_files_load() {
    let data = synthetic(40, 2, 0.1, 27);
    let h = hetero_hyper(&data, NoiseBasis::Linear, KernelKind::SquaredExponential);
    let model = GpParams::new()
        .noise(NoiseBasis::Linear)
        .fixed(h.clone())
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
    let xt = Mat::from_fn(5, 2, |i, j| 0.3 * i as f64 - (j as f64));
    let p = model.predict(xt.as_ref()).unwrap();
    let back = GpModel::from_json(&model.to_json()).unwrap();
    assert_eq!(back.hyperparameters(), &h);
    assert_eq!(back.predict(xt.as_ref()).unwrap(), p);
    let back = GpModel::from_bytes(&model.to_bytes()).unwrap();
    assert_eq!(back.predict(xt.as_ref()).unwrap(), p);

    // A homoscedastic model written as version 2: no `noise` key in JSON, and in postcard the
    // same bytes without the trailing `None` tag (and the version varint 2).
    let homo = GpParams::new()
        .fixed(Hyperparameters::new(0.9, 1.1, 0.2))
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&homo.to_json()).unwrap();
    v["format_version"] = 2.into();
    v.as_object_mut().unwrap().remove("noise");
    let old = GpModel::from_json(&v.to_string()).unwrap();
    assert_eq!(
        old.predict(xt.as_ref()).unwrap(),
        homo.predict(xt.as_ref()).unwrap()
    );
    let bytes = homo.to_bytes();
    let mut payload = bytes[..bytes.len() - 4].to_vec();
    assert_eq!((payload[0], payload.last()), (3, Some(&0)));
    payload[0] = 2;
    payload.pop();
    let crc = crc32fast::hash(&payload);
    payload.extend_from_slice(&crc.to_le_bytes());
    let old = GpModel::from_bytes(&payload).unwrap();
    assert_eq!(
        old.predict(xt.as_ref()).unwrap(),
        homo.predict(xt.as_ref()).unwrap()
    );
    assert!(old.hyperparameters().noise.is_none());
}

/// A noise function of the wrong basis or shape is refused with a clear error.
#[test]
fn inconsistent_noise_options_are_errors() {
    let data = synthetic(20, 2, 0.1, 29);
    let h = hetero_hyper(&data, NoiseBasis::Linear, KernelKind::SquaredExponential);
    assert!(
        GpParams::new()
            .noise(NoiseBasis::Quadratic)
            .fixed(h.clone())
            .check()
            .is_err()
    );
    let mut bad = h.clone();
    bad.noise.as_mut().unwrap().weights.push(1.0);
    let err = GpParams::new()
        .noise(NoiseBasis::Linear)
        .fixed(bad)
        .check()
        .unwrap()
        .fit(&data)
        .unwrap_err();
    assert!(err.to_string().contains("noise weights"), "{err}");
}
