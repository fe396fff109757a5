//! Central finite differences of every analytic gradient: each kernel × basis × β mode, and
//! each sparse method, through the public `log_marginal_likelihood`.

use gazemap_gp::{
    Basis, BetaMode, GpParams, Hyperparameters, Inducing, KernelKind, Method, TrainingData,
};

use crate::util::synthetic;

/// Perturbs (ln σf, ln ℓ…, ln σn) and compares the central difference (step 1e-5, error
/// O(h²) ≈ 1e-10 relative) with the analytic gradient to 1e-6 relative to the largest entry.
pub fn check_fd(params: GpParams, data: &TrainingData, h: &Hyperparameters, what: &str) {
    check_fd_within(params, data, h, what, 1e-6);
}

/// [`check_fd`] with a given relative tolerance.
pub fn check_fd_within(
    params: GpParams,
    data: &TrainingData,
    h: &Hyperparameters,
    what: &str,
    rel: f64,
) {
    let p = params.check().unwrap();
    let ev = p.log_marginal_likelihood(data, h).unwrap();
    let mut u = vec![h.sigma_f.ln()];
    u.extend(h.length_scale.iter().map(|l| l.ln()));
    u.push(h.sigma_n.ln());
    let k = h.length_scale.len();
    let at = |u: &[f64]| {
        let hh = Hyperparameters {
            sigma_f: u[0].exp(),
            length_scale: u[1..=k].iter().map(|e| e.exp()).collect(),
            sigma_n: u[k + 1].exp(),
            noise: None,
        };
        p.log_marginal_likelihood(data, &hh).unwrap().value
    };
    let scale = ev.gradient.iter().fold(1.0f64, |m, g| m.max(g.abs()));
    for j in 0..u.len() {
        let step = 1e-5;
        let mut up = u.clone();
        up[j] += step;
        let mut um = u.clone();
        um[j] -= step;
        let fd = (at(&up) - at(&um)) / (2.0 * step);
        assert!(
            (fd - ev.gradient[j]).abs() <= rel * scale,
            "{what}: d/dθ[{j}] finite difference {fd:.10e} vs analytic {:.10e}",
            ev.gradient[j]
        );
    }
}

fn hyper(kernel: KernelKind, d: usize) -> Hyperparameters {
    let length_scale = match kernel {
        KernelKind::ArdSquaredExponential => (0..d).map(|k| 0.8 + 0.3 * k as f64).collect(),
        _ => vec![1.1],
    };
    Hyperparameters {
        sigma_f: 0.9,
        length_scale,
        sigma_n: 0.2,
        noise: None,
    }
}

#[test]
fn exact_gradients_match_finite_differences() {
    let data = synthetic(50, 3, 0.1, 11);
    for kernel in [
        KernelKind::SquaredExponential,
        KernelKind::ArdSquaredExponential,
        KernelKind::Matern52,
    ] {
        for (basis, beta) in [
            (Basis::None, BetaMode::Plugin),
            (Basis::Constant, BetaMode::Plugin),
            (Basis::Linear, BetaMode::Plugin),
            (Basis::Constant, BetaMode::Marginal),
            (Basis::Linear, BetaMode::Marginal),
        ] {
            let params = GpParams::new().kernel(kernel).basis(basis).beta(beta);
            check_fd(
                params,
                &data,
                &hyper(kernel, 3),
                &format!("exact {kernel:?} {basis:?} {beta:?}"),
            );
        }
    }
}

#[test]
fn user_basis_columns_gradient_and_equivalence_to_linear() {
    let data = synthetic(40, 2, 0.1, 12);
    let x = data.x_rows().to_vec();
    let h =
        gazemap_gp::faer::Mat::from_fn(40, 3, |i, j| if j == 0 { 1.0 } else { x[i * 2 + j - 1] });
    let custom = data.clone().with_basis_columns(h.as_ref()).unwrap();
    let hp = hyper(KernelKind::SquaredExponential, 2);
    for beta in [BetaMode::Plugin, BetaMode::Marginal] {
        let a = GpParams::new()
            .basis(Basis::Custom)
            .beta(beta)
            .check()
            .unwrap();
        let b = GpParams::new()
            .basis(Basis::Linear)
            .beta(beta)
            .check()
            .unwrap();
        let ea = a.log_marginal_likelihood(&custom, &hp).unwrap();
        let eb = b.log_marginal_likelihood(&data, &hp).unwrap();
        crate::util::assert_close("custom = linear lml", &[ea.value], &[eb.value], 1e-12, 0.0);
        crate::util::assert_close(
            "custom = linear grad",
            &ea.gradient,
            &eb.gradient,
            1e-10,
            1e-12,
        );
        check_fd(
            GpParams::new().basis(Basis::Custom).beta(beta),
            &custom,
            &hp,
            "custom basis",
        );
    }
}

#[test]
fn sparse_gradients_match_finite_differences() {
    let data = synthetic(60, 3, 0.1, 13);
    for method in [Method::Fitc, Method::Vfe] {
        for kernel in [
            KernelKind::SquaredExponential,
            KernelKind::ArdSquaredExponential,
            KernelKind::Matern52,
        ] {
            for (basis, beta) in [
                (Basis::None, BetaMode::Plugin),
                (Basis::Linear, BetaMode::Plugin),
                (Basis::Linear, BetaMode::Marginal),
            ] {
                let params = GpParams::new()
                    .method(method)
                    .kernel(kernel)
                    .basis(basis)
                    .beta(beta)
                    .inducing(Inducing::KMeans(12))
                    .seed(3);
                check_fd(
                    params,
                    &data,
                    &hyper(kernel, 3),
                    &format!("{method:?} {kernel:?} {basis:?} {beta:?}"),
                );
            }
        }
    }
}

/// With inducing points that repeat (K_m singular up to jitter), the gradient must
/// differentiate the same jittered K_m that the value uses: VFE's λ-derivative once missed
/// jitter·tr(B⁻¹), ≈ ½ per repeated point (~4e-3 of the largest entry here). With the
/// formulation that keeps B̂ = I + AAᵀ positive definite by construction and the gradient going
/// through the triangular factors (no explicit K_m⁻¹ of condition ~1e10), both methods reach the
/// 1e-6 of every other finite-difference check (VFE needed 2e-5 before, and FITC's value was too
/// noisy to check at all).
#[test]
fn gradients_with_repeated_inducing_points_match_finite_differences() {
    let data = synthetic(60, 3, 0.1, 17);
    let mut z = data.x_rows()[..10 * 3].to_vec();
    z.extend_from_slice(&data.x_rows()[..3 * 3]); // three exact repeats
    for method in [Method::Vfe, Method::Fitc] {
        for (basis, beta) in [
            (Basis::Linear, BetaMode::Plugin),
            (Basis::Linear, BetaMode::Marginal),
        ] {
            let params = GpParams::new()
                .method(method)
                .basis(basis)
                .beta(beta)
                .inducing(Inducing::Given(z.clone()));
            let h = hyper(KernelKind::SquaredExponential, 3);
            let ev = params
                .clone()
                .check()
                .unwrap()
                .log_marginal_likelihood(&data, &h)
                .unwrap();
            assert!(ev.jitter > 0.0, "repeated inducing points need jitter");
            check_fd(
                params,
                &data,
                &h,
                &format!("{method:?} {beta:?} with repeated inducing points"),
            );
        }
    }
}
