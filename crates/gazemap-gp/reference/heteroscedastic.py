#!/usr/bin/env python3
"""Reference values for the heteroscedastic (per-point noise) test of gazemap-gp.

Writes crates/gazemap-gp/tests/data/heteroscedastic.json (run from anywhere):

    pip install scikit-learn==1.9.1 numpy
    python3 crates/gazemap-gp/reference/heteroscedastic.py

scikit-learn's GaussianProcessRegressor takes a per-point noise variance as `alpha=` (an
array added to the diagonal of the training covariance). With a fixed kernel
(optimizer=None) it gives the log marginal likelihood of K + diag(alpha) and the latent
predictive mean and standard deviation (alpha is not added at test points). The noise here is
the Rust noise function sigma_n^2 * exp(w . psi(z)), z = (x - center) / scale, quadratic basis
psi = (z_0, z_1, z_0^2/2, z_1^2/2); the Rust test rebuilds it from the same numbers.
"""

import json
import os

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "tests", "data", "heteroscedastic.json")

SIGMA_F, LENGTH, SIGMA_N = 0.9, 0.7, 0.1
CENTER, SCALE = np.array([0.1, -0.2]), np.array([1.5, 0.8])
WEIGHTS = np.array([0.8, -0.5, 0.3, 0.0])


def noise_var(X):
    z = (X - CENTER) / SCALE
    psi = np.hstack([z, 0.5 * z * z])
    return SIGMA_N**2 * np.exp(psi @ WEIGHTS)


def main():
    rng = np.random.default_rng(2017)
    X = rng.uniform(-2.0, 2.0, size=(30, 2))
    alpha = noise_var(X)
    y = np.sin(X[:, 0]) + 0.5 * np.cos(X[:, 1]) + np.sqrt(alpha) * rng.normal(size=30)
    Xt = np.array([[0.0, 0.0], [1.2, -0.7], [-1.9, 1.5]])
    kernel = ConstantKernel(SIGMA_F**2, "fixed") * RBF(LENGTH, "fixed")
    gp = GaussianProcessRegressor(kernel, alpha=alpha, optimizer=None, normalize_y=False)
    gp.fit(X, y)
    mean, sd = gp.predict(Xt, return_std=True)
    out = {
        "generator": "crates/gazemap-gp/reference/heteroscedastic.py",
        "sklearn_version": sklearn.__version__,
        "numpy_version": np.__version__,
        "x": X.ravel().tolist(),
        "y": y.tolist(),
        "x_test": Xt.ravel().tolist(),
        "lml": gp.log_marginal_likelihood_value_,
        "mean": mean.tolist(),
        "sd_latent": sd.tolist(),
    }
    with open(OUT, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
