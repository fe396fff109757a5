//! Bad input gets a clear error carrying the data, never a panic or a NaN.

use gazemap_gp::{Basis, GpError, GpParams, Hyperparameters, TrainingData};

use crate::util::{faer_mat, synthetic};

#[test]
fn non_finite_inputs_and_targets_name_row_and_column() {
    let mut x = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
    x[3] = f64::NAN;
    let e = TrainingData::from_rows(x, 2, vec![1.0, 2.0, 3.0]).unwrap_err();
    assert!(
        matches!(e, GpError::NonFiniteInput { row: 1, column: 1, value } if value.is_nan()),
        "{e}"
    );
    let e =
        TrainingData::from_rows(vec![0.0, 1.0, 2.0], 1, vec![1.0, f64::INFINITY, 3.0]).unwrap_err();
    assert_eq!(
        e,
        GpError::NonFiniteTarget {
            row: 1,
            value: f64::INFINITY
        }
    );
    // via faer, too
    let m = faer_mat(&[0.0, f64::NEG_INFINITY], 1);
    let e = TrainingData::new(m.as_ref(), &[0.0, 1.0]).unwrap_err();
    assert!(matches!(
        e,
        GpError::NonFiniteInput {
            row: 1,
            column: 0,
            ..
        }
    ));
}

#[test]
fn mismatched_dimensions() {
    let e = TrainingData::from_rows(vec![0.0; 6], 2, vec![0.0; 4]).unwrap_err();
    assert_eq!(
        e,
        GpError::DimensionMismatch {
            what: "length of y vs rows of X",
            expected: 3,
            actual: 4
        }
    );
    // prediction with the wrong number of columns
    let data = synthetic(20, 2, 0.1, 1);
    let model = GpParams::new()
        .fixed(Hyperparameters::new(1.0, 1.0, 0.1))
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
    let e = model.predict(faer_mat(&[0.0; 6], 3).as_ref()).unwrap_err();
    assert!(
        matches!(
            e,
            GpError::DimensionMismatch {
                expected: 2,
                actual: 3,
                ..
            }
        ),
        "{e}"
    );
    let e = model.predict_point(&[0.0, f64::NAN]).unwrap_err();
    assert!(matches!(
        e,
        GpError::NonFiniteInput {
            row: 0,
            column: 1,
            ..
        }
    ));
    // ARD with the wrong number of length scales
    let e = GpParams::new()
        .kernel(gazemap_gp::KernelKind::ArdSquaredExponential)
        .fixed(Hyperparameters::new(1.0, 1.0, 0.1))
        .check()
        .unwrap()
        .fit(&data)
        .unwrap_err();
    assert!(
        matches!(
            e,
            GpError::DimensionMismatch {
                expected: 2,
                actual: 1,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn fewer_points_than_basis_functions() {
    // linear basis in 3-D has 4 functions: 4 points are too few
    let data = synthetic(4, 3, 0.1, 2);
    let e = GpParams::new().check().unwrap().fit(&data).unwrap_err();
    assert_eq!(e, GpError::TooFewPoints { n: 4, needed: 4 });
}

#[test]
fn constant_column_with_linear_basis() {
    let data = synthetic(10, 2, 0.1, 3);
    let mut x = data.x_rows().to_vec();
    for i in 0..10 {
        x[i * 2 + 1] = 2.5;
    }
    let data = TrainingData::from_rows(x, 2, data.y().to_vec()).unwrap();
    let e = GpParams::new().check().unwrap().fit(&data).unwrap_err();
    assert_eq!(
        e,
        GpError::ConstantColumn {
            column: 1,
            value: 2.5
        }
    );
    // without the linear basis a constant column is harmless
    GpParams::new()
        .basis(Basis::Constant)
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
}

#[test]
fn duplicate_points_error_with_zero_noise_but_fit_with_noise() {
    let data = synthetic(12, 2, 0.1, 4);
    let mut x = data.x_rows().to_vec();
    x[10] = x[4];
    x[11] = x[5];
    let data = TrainingData::from_rows(x, 2, data.y().to_vec()).unwrap();
    let e = GpParams::new()
        .fixed(Hyperparameters::new(1.0, 1.0, 0.0))
        .check()
        .unwrap()
        .fit(&data)
        .unwrap_err();
    assert!(
        matches!(
            e,
            GpError::DuplicatePoints {
                first: 2,
                second: 5,
                ..
            }
        ),
        "{e}"
    );
    // with (fitted) noise, duplicates are ordinary repeated measurements
    let m = GpParams::new().check().unwrap().fit(&data).unwrap();
    assert!(m.log_marginal_likelihood().is_finite());
}

#[test]
fn constant_target_and_invalid_parameters() {
    let data = TrainingData::from_rows(vec![0.0, 1.0, 2.0, 3.0], 1, vec![2.0; 4]).unwrap();
    let e = GpParams::new()
        .basis(Basis::None)
        .check()
        .unwrap()
        .fit(&data)
        .unwrap_err();
    assert_eq!(e, GpError::ConstantTarget { value: 2.0 });
    let e = GpParams::new()
        .fixed(Hyperparameters::new(-1.0, 1.0, 0.1))
        .check()
        .unwrap_err();
    assert!(
        matches!(e, GpError::InvalidParameter { ref name, .. } if name == "sigma_f"),
        "{e}"
    );
}

#[test]
fn near_singular_covariance_is_rescued_by_reported_jitter() {
    // Zero noise and a huge length scale: R is numerically rank one. Bounded jitter rescues the
    // factorization and the report says how much was needed.
    let data = synthetic(30, 1, 0.1, 5);
    let m = GpParams::new()
        .basis(Basis::None)
        .fixed(Hyperparameters::new(1.0, 1e6, 0.0))
        .check()
        .unwrap()
        .fit(&data)
        .unwrap();
    assert!(
        m.report().jitter > 0.0 && m.report().jitter <= 1e-6,
        "{}",
        m.report().jitter
    );
    assert!(m.log_marginal_likelihood().is_finite());
}

#[test]
fn rank_deficient_user_basis() {
    let data = synthetic(20, 2, 0.1, 6);
    let h = gazemap_gp::faer::Mat::from_fn(20, 2, |_, _| 1.0);
    let data = data.with_basis_columns(h.as_ref()).unwrap();
    let e = GpParams::new()
        .basis(Basis::Custom)
        .fixed(Hyperparameters::new(1.0, 1.0, 0.1))
        .check()
        .unwrap()
        .fit(&data)
        .err()
        .unwrap();
    assert_eq!(e, GpError::RankDeficientBasis { minor: 1 });
}

/// Regression, issue 17 defect 5: an exact GP on 65 000 rows aborted the process on a 34 GB
/// allocation; it is now refused before allocating, with the size and the remedy, and so is a
/// subset of data that large. The largest exact problem within 16 GiB is 32 768 points.
#[test]
fn an_exact_problem_too_large_for_memory_is_refused_before_allocating() {
    let n = 65_000;
    let x: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
    let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
    let data = TrainingData::from_rows(x, 1, y).unwrap();
    let e = GpParams::new().check().unwrap().fit(&data).unwrap_err();
    assert!(
        matches!(
            e,
            GpError::TooLarge {
                n: 65_000,
                max_points: 32_768,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.is_bad_input());
    let text = e.to_string();
    assert!(text.contains("67.6 GB") && text.contains("VFE"), "{text}");
    let e = GpParams::new()
        .method(gazemap_gp::Method::SubsetOfData)
        .subset_size(40_000)
        .check()
        .unwrap()
        .fit(&data)
        .unwrap_err();
    assert!(matches!(e, GpError::TooLarge { n: 40_000, .. }), "{e}");
}
