//! The two-output intrinsic coregionalization model (`coregional`): central finite differences
//! of the joint log marginal likelihood's gradient, a dense 2n×2n reference (a direct
//! Cholesky of B ⊗ R + Σ ⊗ I built here) of the likelihood, β̂ and the predictive 2×2
//! covariance for a general B and Σ, the reduction to two independent exact GPs (the crate's
//! own, pinned against scikit-learn in `reference.rs`) when B and Σ are diagonal, and the
//! recovery of known signal and noise correlations from synthetic data.

use gazemap_gp::faer::prelude::Solve;
use gazemap_gp::faer::{Mat, Side};
use gazemap_gp::{
    AnyKernel, Basis, GpParams, Hyperparameters, IcmData, IcmHyperparameters, IcmNoise, IcmParams,
    Kernel, KernelKind, Method,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::util::assert_close;

/// n seeded inputs in [−2, 2]^d and two correlated smooth outputs with correlated noise.
fn two_outputs(n: usize, d: usize, seed: u64) -> (Mat<f64>, Vec<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = Mat::from_fn(n, d, |_, _| rng.random_range(-2.0..2.0));
    let mut ya = Vec::new();
    let mut yb = Vec::new();
    for i in 0..n {
        let s: f64 = (0..d)
            .map(|j| (x[(i, j)] * (1.0 + 0.4 * j as f64)).sin())
            .sum();
        let e1: f64 = rng.random::<f64>() - 0.5;
        let e2: f64 = rng.random::<f64>() - 0.5;
        ya.push(0.4 + 0.3 * x[(i, 0)] + s + 0.2 * e1);
        yb.push(-0.2 + 0.6 * s + 0.1 * x[(i, d - 1)] + 0.15 * (0.6 * e1 + 0.8 * e2));
    }
    (x, ya, yb)
}

fn general_hyper(d: usize) -> IcmHyperparameters {
    IcmHyperparameters {
        length_scale: (0..d).map(|j| 0.9 + 0.3 * j as f64).collect(),
        b: [0.8, 0.35, 0.5],
        noise: [0.02, -0.006, 0.015],
    }
}

#[test]
fn the_gradient_matches_central_differences() {
    for (kernel, noise, basis) in [
        (
            KernelKind::SquaredExponential,
            IcmNoise::Full,
            Basis::Linear,
        ),
        (
            KernelKind::ArdSquaredExponential,
            IcmNoise::Full,
            Basis::Constant,
        ),
        (KernelKind::Matern52, IcmNoise::Diagonal, Basis::None),
    ] {
        let d = 2;
        let (x, ya, yb) = two_outputs(40, d, 3);
        let data = IcmData::new(x.as_ref(), [&ya, &yb]).unwrap();
        let params = IcmParams {
            kernel,
            noise,
            basis,
            ..IcmParams::default()
        };
        let mut h = general_hyper(d);
        h.length_scale.truncate(kernel.n_length_scales(d));
        if noise == IcmNoise::Diagonal {
            h.noise[1] = 0.0;
        }
        let (_, grad) = params.log_marginal_likelihood(&data, &h).unwrap();
        let theta = params.to_log_params(&h).unwrap();
        let n_eta = h.length_scale.len();
        let step = 1e-5;
        let fd: Vec<f64> = (0..theta.len())
            .map(|j| {
                let at = |delta: f64| {
                    let mut t = theta.clone();
                    t[j] += delta;
                    let hh = params.from_log_params(&t, n_eta);
                    params.log_marginal_likelihood(&data, &hh).unwrap().0
                };
                (at(step) - at(-step)) / (2.0 * step)
            })
            .collect();
        assert_close(
            &format!("∂L/∂θ ({kernel:?}, {noise:?}, {basis:?})"),
            &grad,
            &fd,
            1e-6,
            1e-6,
        );
    }
}

/// The dense reference: K = B ⊗ R + Σ ⊗ I (2n×2n, output-major), its Cholesky factor, β̂ by
/// GLS, the log likelihood and the predictive covariance at `xs`.
struct Dense {
    lml: f64,
    beta: Vec<f64>,
    mean: Vec<[f64; 2]>,
    cov: Vec<[f64; 3]>,
}

fn dense(x: &Mat<f64>, y: [&[f64]; 2], h: &IcmHyperparameters, xs: &Mat<f64>) -> Dense {
    let (n, d) = (x.nrows(), x.ncols());
    let kernel = AnyKernel::new(KernelKind::ArdSquaredExponential, &h.length_scale).unwrap();
    let row = |m: &Mat<f64>, i: usize| (0..d).map(|j| m[(i, j)]).collect::<Vec<f64>>();
    let b = [[h.b[0], h.b[1]], [h.b[1], h.b[2]]];
    let s = [[h.noise[0], h.noise[1]], [h.noise[1], h.noise[2]]];
    let k = Mat::from_fn(2 * n, 2 * n, |i, j| {
        let (a, ii, c, jj) = (i / n, i % n, j / n, j % n);
        b[a][c] * kernel.eval(&row(x, ii), &row(x, jj)) + if ii == jj { s[a][c] } else { 0.0 }
    });
    let llt = k.llt(Side::Lower).unwrap();
    let lmat = llt.L();
    let logdet: f64 = (0..2 * n).map(|i| 2.0 * lmat[(i, i)].ln()).sum();
    // linear basis per output: H_joint = I₂ ⊗ [1, x]
    let p = d + 1;
    let hj = Mat::from_fn(2 * n, 2 * p, |i, j| {
        let (a, ii, c, jj) = (i / n, i % n, j / p, j % p);
        if a != c {
            0.0
        } else if jj == 0 {
            1.0
        } else {
            x[(ii, jj - 1)]
        }
    });
    let yj = Mat::from_fn(2 * n, 1, |i, _| y[i / n][i % n]);
    let kih = llt.solve(&hj);
    let kiy = llt.solve(&yj);
    let f = hj.transpose() * &kih;
    let beta = f.llt(Side::Lower).unwrap().solve(hj.transpose() * &kiy);
    let r = &yj - &hj * &beta;
    let alpha = llt.solve(&r);
    let quad = (r.transpose() * &alpha)[(0, 0)];
    let lml = -0.5 * quad - 0.5 * logdet - n as f64 * (2.0 * std::f64::consts::PI).ln();
    let mut mean = Vec::new();
    let mut cov = Vec::new();
    for t in 0..xs.nrows() {
        let xt = row(xs, t);
        // cross-covariance (2n×2): column c = Cov(y, f_c(x*))
        let kx = Mat::from_fn(2 * n, 2, |i, c| {
            b[i / n][c] * kernel.eval(&row(x, i % n), &xt)
        });
        let m = kx.transpose() * &alpha;
        let v = kx.transpose() * llt.solve(&kx);
        let hrow = |c: usize| {
            beta[(c * p, 0)]
                + (0..d)
                    .map(|j| xt[j] * beta[(c * p + 1 + j, 0)])
                    .sum::<f64>()
        };
        mean.push([hrow(0) + m[(0, 0)], hrow(1) + m[(1, 0)]]);
        let rho = kernel.eval(&xt, &xt);
        let c = |a: usize, c: usize| b[a][c] * rho - v[(a, c)] + s[a][c];
        cov.push([c(0, 0), c(0, 1), c(1, 1)]);
    }
    Dense {
        lml,
        beta: (0..2 * p).map(|i| beta[(i, 0)]).collect(),
        mean,
        cov,
    }
}

#[test]
fn a_general_b_matches_the_dense_joint_covariance() {
    let d = 2;
    let (x, ya, yb) = two_outputs(30, d, 11);
    // 300 inputs: the batched prediction's blocks of 128, the last one partial.
    let (xs, _, _) = two_outputs(300, d, 12);
    let h = general_hyper(d);
    let data = IcmData::new(x.as_ref(), [&ya, &yb]).unwrap();
    let params = IcmParams {
        kernel: KernelKind::ArdSquaredExponential,
        fixed: Some(h.clone()),
        ..IcmParams::default()
    };
    let reference = dense(&x, [&ya, &yb], &h, &xs);
    let (lml, _) = params.log_marginal_likelihood(&data, &h).unwrap();
    assert_close("L", &[lml], &[reference.lml], 1e-10, 1e-9);
    let model = params.fit(&data).unwrap();
    let beta: Vec<f64> = model.beta().iter().flatten().copied().collect();
    assert_close("β̂", &beta, &reference.beta, 1e-8, 1e-9);
    let pred = model.predict(xs.as_ref()).unwrap();
    let flat = |v: &[[f64; 2]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    assert_close(
        "mean",
        &flat(&pred.mean),
        &flat(&reference.mean),
        1e-8,
        1e-9,
    );
    let flat3 = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    assert_close(
        "2×2 covariance",
        &flat3(&pred.cov),
        &flat3(&reference.cov),
        1e-8,
        1e-10,
    );
    // the latent covariance is the observation's minus Σ, and positive definite
    for (c, l) in pred.cov.iter().zip(&pred.cov_latent) {
        assert_close(
            "Σ",
            &[c[0] - l[0], c[1] - l[1], c[2] - l[2]],
            &h.noise,
            1e-12,
            1e-14,
        );
        assert!(
            l[0] > 0.0 && l[0] * l[2] > l[1] * l[1],
            "latent covariance {l:?}"
        );
    }
}

#[test]
fn diagonal_b_and_noise_are_two_independent_exact_gps() {
    let d = 2;
    let (x, ya, yb) = two_outputs(50, d, 5);
    let (xs, _, _) = two_outputs(7, d, 6);
    let (ell, sf, sn) = (1.1, [0.9, 0.6], [0.12, 0.08]);
    let h = IcmHyperparameters {
        length_scale: vec![ell],
        b: [sf[0] * sf[0], 0.0, sf[1] * sf[1]],
        noise: [sn[0] * sn[0], 0.0, sn[1] * sn[1]],
    };
    let data = IcmData::new(x.as_ref(), [&ya, &yb]).unwrap();
    for noise in [IcmNoise::Full, IcmNoise::Diagonal] {
        let params = IcmParams {
            noise,
            fixed: Some(h.clone()),
            ..IcmParams::default()
        };
        let (lml, _) = params.log_marginal_likelihood(&data, &h).unwrap();
        let model = params.fit(&data).unwrap();
        let pred = model.predict(xs.as_ref()).unwrap();
        let mut total = 0.0;
        for (a, y) in [&ya, &yb].into_iter().enumerate() {
            let single = gazemap_gp::TrainingData::new(x.as_ref(), y).unwrap();
            let gp = GpParams::new()
                .basis(Basis::Linear)
                .kernel(KernelKind::SquaredExponential)
                .method(Method::Exact)
                .fixed(Hyperparameters::new(sf[a], ell, sn[a]))
                .check()
                .unwrap();
            total += gp
                .log_marginal_likelihood(&single, &Hyperparameters::new(sf[a], ell, sn[a]))
                .unwrap()
                .value;
            let m = gp.fit(&single).unwrap();
            let p = m.predict(xs.as_ref()).unwrap();
            assert_close("β̂", &model.beta()[a], m.beta(), 1e-9, 1e-10);
            let mean: Vec<f64> = pred.mean.iter().map(|v| v[a]).collect();
            assert_close("mean", &mean, &p.mean, 1e-9, 1e-10);
            let var: Vec<f64> = pred.cov.iter().map(|v| v[2 * a]).collect();
            assert_close("variance", &var, &p.var, 1e-9, 1e-12);
        }
        assert_close("L = L_a + L_b", &[lml], &[total], 1e-11, 1e-9);
        assert!(
            pred.cov.iter().all(|c| c[1].abs() < 1e-12),
            "no cross-covariance"
        );
    }
}

#[test]
fn a_known_signal_and_noise_correlation_is_recovered() {
    // f = L_B g (g two independent GP draws of ℓ = 0.8), ε ~ N(0, Σ), n = 300 in 1-D.
    let n = 300;
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let x = Mat::from_fn(n, 1, |_, _| rng.random_range(-3.0..3.0));
    let kernel = AnyKernel::new(KernelKind::SquaredExponential, &[0.8]).unwrap();
    let r = Mat::from_fn(n, n, |i, j| {
        kernel.eval(&[x[(i, 0)]], &[x[(j, 0)]]) + if i == j { 1e-8 } else { 0.0 }
    });
    let lr = r.llt(Side::Lower).unwrap().L().to_owned();
    let mut normal = || {
        // Box–Muller
        let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random::<f64>());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    };
    let z = Mat::from_fn(n, 2, |_, _| normal());
    let g = &lr * &z;
    let (rho_b, rho_n) = (0.8f64, -0.5f64);
    let (sa, sb) = (1.0, 0.7);
    let (na, nb) = (0.15, 0.1);
    let mut ya = Vec::new();
    let mut yb = Vec::new();
    for i in 0..n {
        let (e1, e2) = (normal(), normal());
        let fa = sa * g[(i, 0)];
        let fb = sb * (rho_b * g[(i, 0)] + (1.0 - rho_b * rho_b).sqrt() * g[(i, 1)]);
        ya.push(fa + na * e1);
        yb.push(fb + nb * (rho_n * e1 + (1.0 - rho_n * rho_n).sqrt() * e2));
    }
    let data = IcmData::new(x.as_ref(), [&ya, &yb]).unwrap();
    let model = IcmParams {
        basis: Basis::Constant,
        ..IcmParams::default()
    }
    .fit(&data)
    .unwrap();
    assert!(model.report().converged, "{:?}", model.report());
    let h = model.hyperparameters();
    // Tolerances: the sampling spread of a correlation from 2 latent draws over [−3, 3]
    // (≈ 7 length scales) and from 300 noise pairs (≈ 0.05).
    assert!((h.signal_correlation() - rho_b).abs() < 0.15, "{h:?}");
    assert!((h.noise_correlation() - rho_n).abs() < 0.12, "{h:?}");
    assert!((h.noise[0].sqrt() / na - 1.0).abs() < 0.2, "{h:?}");
    assert!((h.noise[2].sqrt() / nb - 1.0).abs() < 0.2, "{h:?}");
    assert!((h.length_scale[0] / 0.8 - 1.0).abs() < 0.3, "{h:?}");
    // The fit is at least as likely as the truth.
    let truth = IcmHyperparameters {
        length_scale: vec![0.8],
        b: [sa * sa, sa * sb * rho_b, sb * sb],
        noise: [na * na, na * nb * rho_n, nb * nb],
    };
    let params = IcmParams {
        basis: Basis::Constant,
        ..IcmParams::default()
    };
    let at_truth = params.log_marginal_likelihood(&data, &truth).unwrap().0;
    assert!(model.report().log_marginal_likelihood >= at_truth - 1e-6);
    // With the length scale kept at the truth's, B and Σ alone are searched: ℓ stays exactly,
    // the likelihood is at least the truth's, and no higher than the joint search's.
    let kept = IcmParams {
        basis: Basis::Constant,
        initial: Some(IcmHyperparameters {
            b: [0.5, 0.0, 0.5],
            noise: [0.05, 0.0, 0.05],
            ..truth.clone()
        }),
        fix_length_scale: true,
        ..IcmParams::default()
    }
    .fit(&data)
    .unwrap();
    let k = kept.hyperparameters();
    assert_eq!(k.length_scale, vec![0.8]);
    let lml = kept.report().log_marginal_likelihood;
    assert!(lml >= at_truth - 1e-6, "{lml} {at_truth}");
    assert!(lml <= model.report().log_marginal_likelihood + 1e-6);
    assert!((k.noise_correlation() - rho_n).abs() < 0.12, "{k:?}");
}

#[test]
fn bad_hyperparameters_and_a_custom_basis_are_refused() {
    let (x, ya, yb) = two_outputs(20, 1, 1);
    let data = IcmData::new(x.as_ref(), [&ya, &yb]).unwrap();
    let mut h = general_hyper(1);
    h.b = [1.0, 2.0, 1.0]; // not positive definite
    let e = IcmParams::default()
        .log_marginal_likelihood(&data, &h)
        .unwrap_err();
    assert!(e.to_string().contains("positive definite"), "{e}");
    assert!(e.is_bad_input());
    let e = IcmParams {
        basis: Basis::Custom,
        ..IcmParams::default()
    }
    .fit(&data)
    .unwrap_err();
    assert!(e.to_string().contains("user-supplied basis"), "{e}");
    let short = [1.0, 2.0];
    assert!(IcmData::new(x.as_ref(), [&ya, &short]).is_err());
}
