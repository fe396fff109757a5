//! Progress reaches the observer: run starts, iterations with the current LML, stages.

use gazemap_gp::{FitEvent, GpParams};

use crate::util::synthetic;

#[test]
fn observer_sees_runs_iterations_and_stages() {
    let data = synthetic(40, 2, 0.1, 51);
    let mut events = Vec::new();
    let mut obs = |e: &FitEvent| events.push(e.clone());
    let model = GpParams::new()
        .restarts(1)
        .seed(2)
        .check()
        .unwrap()
        .fit_observed(&data, &mut obs)
        .unwrap();
    let runs = events
        .iter()
        .filter(|e| matches!(e, FitEvent::RunStarted { runs: 2, .. }))
        .count();
    assert_eq!(runs, 2);
    let lmls: Vec<f64> = events
        .iter()
        .filter_map(|e| match e {
            FitEvent::Iteration {
                run: 0,
                log_marginal_likelihood,
                ..
            } => Some(*log_marginal_likelihood),
            _ => None,
        })
        .collect();
    assert!(!lmls.is_empty());
    // accepted steps never decrease the likelihood
    assert!(lmls.windows(2).all(|w| w[1] >= w[0]), "{lmls:?}");
    // An exact fit takes its final factors from the search's best evaluation.
    assert!(events.contains(&FitEvent::Stage("final factors from the search")));
    assert!(!events.contains(&FitEvent::Stage("final factorization")));
    assert!(model.report().runs == 2);
}

/// The factors an exact fit keeps from its search predict as those of a separate final
/// factorization at the fitted hyperparameters (a fixed-hyperparameter fit, which factors once).
#[test]
fn factors_from_the_search_predict_as_a_final_factorization() {
    let data = synthetic(60, 3, 0.1, 7);
    let fitted = GpParams::new().check().unwrap().fit(&data).unwrap();
    let fixed = GpParams::new()
        .fixed(fitted.hyperparameters().clone())
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
    let x: Vec<f64> = (0..30).map(|i| (i as f64 * 0.37).sin()).collect();
    let x = gazemap_gp::faer::MatRef::from_row_major_slice(&x, 10, 3);
    let (a, b) = (fitted.predict(x).unwrap(), fixed.predict(x).unwrap());
    for i in 0..10 {
        assert!((a.mean[i] - b.mean[i]).abs() < 1e-10 * (1.0 + b.mean[i].abs()));
        assert!((a.var[i] - b.var[i]).abs() < 1e-10 * b.var[i]);
    }
}
