//! Criterion benches of gazemap-gp on seeded data: kernel evaluation (value, value+gradient;
//! pairwise and the vectorized column forms),
//! one exact likelihood-with-gradient evaluation, an exact fit, VFE evaluation, and
//! prediction (batch and single point).
//!
//! `CARGO_TARGET_DIR=target-gp cargo bench -p gazemap-gp`

use criterion::{Criterion, criterion_group, criterion_main};
use gazemap_gp::faer::Mat;
use gazemap_gp::{
    AnyKernel, Basis, Cols, GpParams, Hyperparameters, Inducing, Kernel, KernelKind, Method,
    TrainingData, to_columns,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(n: usize, d: usize, seed: u64) -> TrainingData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<f64> = (0..n * d).map(|_| rng.random_range(-2.0..2.0)).collect();
    let y = x
        .chunks(d)
        .map(|r| r[0].sin() + 0.5 * (2.0 * r[1]).cos() + 0.1 * rng.random::<f64>())
        .collect();
    TrainingData::from_rows(x, d, y).unwrap()
}

fn kernels(c: &mut Criterion) {
    let x = data(1000, 6, 1);
    let rows: Vec<&[f64]> = x.x_rows().chunks(6).collect();
    for (name, k) in [
        (
            "se",
            AnyKernel::new(KernelKind::SquaredExponential, &[1.3]).unwrap(),
        ),
        (
            "ard-se",
            AnyKernel::new(
                KernelKind::ArdSquaredExponential,
                &[1.0, 1.1, 1.2, 1.3, 1.4, 1.5],
            )
            .unwrap(),
        ),
        (
            "matern52",
            AnyKernel::new(KernelKind::Matern52, &[1.3]).unwrap(),
        ),
    ] {
        c.bench_function(&format!("kernel/{name}/eval 1000x1000"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                for a in &rows {
                    for bb in &rows {
                        s += k.eval(a, bb);
                    }
                }
                s
            })
        });
        let cols = to_columns(x.x_rows(), 6);
        let xc = Cols::new(&cols, 6);
        let mut out = vec![0.0; 1000];
        let mut grad = vec![0.0; 1000 * k.n_params()];
        c.bench_function(&format!("kernel/{name}/corr_column 1000x1000"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                for a in &rows {
                    k.corr_column(xc, a, &mut out);
                    s += out[0];
                }
                s
            })
        });
        c.bench_function(&format!("kernel/{name}/corr_grad_column 1000x1000"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                for a in &rows {
                    k.corr_grad_column(xc, a, &mut out, &mut grad);
                    s += out[0] + grad[0];
                }
                s
            })
        });
        let mut g = vec![0.0; k.n_params()];
        c.bench_function(&format!("kernel/{name}/eval_grad 1000x1000"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                for a in &rows {
                    for bb in &rows {
                        s += k.eval_grad(a, bb, &mut g) + g[0];
                    }
                }
                s
            })
        });
    }
}

fn exact(c: &mut Criterion) {
    let d = data(1000, 6, 2);
    let h = Hyperparameters::new(1.0, 1.5, 0.1);
    let p = GpParams::new().basis(Basis::None).check().unwrap();
    c.bench_function("exact/lml+grad n=1000", |b| {
        b.iter(|| p.log_marginal_likelihood(&d, &h).unwrap())
    });
    let small = data(300, 6, 3);
    let mut g = c.benchmark_group("exact/fit");
    g.sample_size(10);
    g.bench_function("n=300", |b| b.iter(|| p.fit(&small).unwrap()));
    g.finish();
}

fn sparse(c: &mut Criterion) {
    let d = data(20000, 6, 4);
    let h = Hyperparameters::new(1.0, 1.5, 0.1);
    let p = GpParams::new()
        .basis(Basis::None)
        .method(Method::Vfe)
        .inducing(Inducing::KMeans(256))
        .check()
        .unwrap();
    let mut g = c.benchmark_group("vfe");
    g.sample_size(10);
    g.bench_function("lml+grad n=20000 m=256 (incl. k-means)", |b| {
        b.iter(|| p.log_marginal_likelihood(&d, &h).unwrap())
    });
    g.finish();
    let model = GpParams::new()
        .basis(Basis::None)
        .method(Method::Vfe)
        .inducing(Inducing::KMeans(256))
        .fixed(h)
        .check()
        .unwrap()
        .fit(&d)
        .unwrap();
    let t = data(10000, 6, 5);
    let xt = Mat::from_fn(10000, 6, |i, j| t.x_rows()[i * 6 + j]);
    c.bench_function("predict/vfe m=256 batch of 10000", |b| {
        b.iter(|| model.predict(xt.as_ref()).unwrap())
    });
    let pt = &t.x_rows()[..6];
    c.bench_function("predict/vfe m=256 single point", |b| {
        b.iter(|| model.predict_point(pt).unwrap())
    });
}

criterion_group!(benches, kernels, exact, sparse);
criterion_main!(benches);
