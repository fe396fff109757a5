#!/usr/bin/env python3
"""Side-by-side benchmark: scikit-learn 1.9 vs gazemap-gp (release build), same data, one run.

    pip install scikit-learn==1.9.1 numpy scipy
    python3 bench/gp/compare.py            # from the repository root
    python3 bench/gp/compare.py --quick    # smaller sizes

Builds `crates/gazemap-gp/examples/gp_bench.rs` and the `gazemap` binary in release mode
(CARGO_TARGET_DIR defaults to target-gp), writes seeded data as CSV to a temporary directory,
and prints one line per benchmark with both timings and the ratio (sklearn time / ours).

The first line is the in-process engine; the second is `gazemap gpr fit` as a user runs it (a
new process: start, CSV parsing, the fit, the model file written) beside a Python process doing
what a user's script does (start, import, np.loadtxt of the CSV, fit, pickle.dump of the model)
and beside that script's `fit` alone (timed inside it), each best of 3, at an equal optimum (the
LML of both is printed). The problem is the same for both: n = 2000, d = 6, zero mean, isotropic
squared-exponential kernel times a signal variance plus white noise, maximum likelihood from the
same default start (scikit-learn: σf² = 1, ℓ = 1, σn² = 0.1, its L-BFGS-B; gazemap: its own
data-derived start and warm start), no restarts on either side. numpy runs its OpenBLAS threads
on every core, with OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE removed from the script's environment
(see the machine notes: they slow a current numpy); the kernel OpenBLAS picked is printed.

    python3 bench/gp/compare.py --cli-only --gazemap /path/to/gazemap   # only the process line
"""

import argparse
import re
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
TARGET = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target-gp"))
BIN = os.path.join(TARGET, "release", "examples", "gp_bench")
GAZEMAP = os.path.join(TARGET, "release", "gazemap")

SKLEARN_SCRIPT = """
import pickle, sys, time
import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
d = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1)
X, y = d[:, :-1], d[:, -1]
kern = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(0.1, (1e-5, 1e5))
t = time.perf_counter()
gp = GaussianProcessRegressor(kernel=kern, alpha=0.0, random_state=0).fit(X, y)
fit_t = time.perf_counter() - t
with open(sys.argv[2], "wb") as f:
    pickle.dump(gp, f)
print(gp.log_marginal_likelihood_value_, fit_t)
"""

SKLEARN_ENV = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}


def sklearn_script(script, csv, out):
    """The user's Python script as a process: (wall time of the process, fit time inside, LML)."""
    t = time.perf_counter()
    p = subprocess.run([sys.executable, script, csv, out], check=True, capture_output=True,
                       text=True, env=SKLEARN_ENV)
    wall = time.perf_counter() - t
    lml, fit_t = map(float, p.stdout.split())
    return wall, fit_t, lml


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def cli_comparison(n, tmp, p):
    """`gazemap gpr fit` vs the scikit-learn script, both as processes, best of 3 each,
    interleaved (so that a change of load hits both)."""
    script = os.path.join(tmp, "fit.py")
    with open(script, "w") as f:
        f.write(SKLEARN_SCRIPT)
    gazemap_runs, sk = [], []
    for _ in range(3):
        gazemap_runs.append(gpr_fit_cli(p, os.path.join(tmp, "m.gpm"), 6))
        sk.append(sklearn_script(script, p, os.path.join(tmp, "m.pkl")))
    sk_wall = min(r[0] for r in sk)
    sk_fit = min(r[1] for r in sk)
    sk_lml = sk[0][2]
    cli_t = min(r[0] for r in gazemap_runs)
    cli_lml = gazemap_runs[0][1]
    print(
        f"gazemap gpr fit (process, CSV, fit, model file; best of 3) n={n} d=6: {cli_t:.3f} s "
        f"(LML {cli_lml:.6f}, all runs {', '.join(f'{r[0]:.3f}' for r in gazemap_runs)}); "
        f"sklearn script (process, import, loadtxt, fit, pickle; best of 3) {sk_wall:.3f} s "
        f"(all runs {', '.join(f'{r[0]:.3f}' for r in sk)}), its fit alone {sk_fit:.3f} s "
        f"(LML {sk_lml:.6f}, LML diff {cli_lml - sk_lml:+.2e}); "
        f"speed-up {sk_wall / cli_t:.2f}x vs the script, {sk_fit / cli_t:.2f}x vs fit alone"
    )


def gpr_fit_cli(csv, out, d):
    """`gazemap gpr fit` as a user runs it: wall time of the whole process and its LML."""
    cols = ",".join(f"x{k}" for k in range(d))
    cmd = [GAZEMAP, "gpr", "fit", "--data", csv, "--x", cols, "--y", "y", "--basis", "none",
           "--kernel", "se", "--restarts", "0", "--out", out]
    t = time.perf_counter()
    p = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    m = re.findall(r"fitted .*log marginal likelihood (-?[0-9.]+)", p.stderr)
    return wall, float(m[-1]) if m else float("nan"), p.stderr


def data(n, d, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    f = np.sin(X[:, 0]) + 0.5 * np.cos(2 * X[:, 1]) + 0.3 * X[:, 2] * X[:, 3] + 0.2 * X[:, 4] - 0.1 * X[:, 5] ** 2
    return X, f + 0.1 * rng.normal(size=n)


def write_csv(path, X, y):
    d = X.shape[1]
    header = ",".join([f"x{k}" for k in range(d)] + ["y"])
    np.savetxt(path, np.column_stack([X, y]), delimiter=",", header=header, comments="", fmt="%.17g")


def ours(*args):
    out = subprocess.run([BIN, *map(str, args)], check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cli-only", action="store_true",
                    help="only `gazemap gpr fit` vs the scikit-learn script (no build)")
    ap.add_argument("--gazemap", help="the gazemap binary to time (default: the release build)")
    a = ap.parse_args()
    global GAZEMAP
    if a.gazemap:
        GAZEMAP = os.path.abspath(a.gazemap)
    print(f"load average before: {loadavg()}")
    try:
        from threadpoolctl import threadpool_info
        blas = [(i["internal_api"], i.get("architecture"), i["num_threads"]) for i in threadpool_info()]
    except ImportError:
        blas = "threadpoolctl not installed"
    print(f"scikit-learn {sklearn.__version__}, numpy {np.__version__}, {os.cpu_count()} cores, BLAS {blas}")
    n_exact = 500 if a.quick else 2000
    if a.cli_only:
        with tempfile.TemporaryDirectory() as tmp:
            X, y = data(n_exact, 6, 0)
            p = os.path.join(tmp, "exact.csv")
            write_csv(p, X, y)
            cli_comparison(n_exact, tmp, p)
        print(f"load average after: {loadavg()}")
        return 0
    subprocess.run(
        ["cargo", "build", "--release", "-p", "gazemap-gp", "--example", "gp_bench"],
        cwd=ROOT, check=True, env={**os.environ, "CARGO_TARGET_DIR": TARGET},
    )
    subprocess.run(
        ["cargo", "build", "--release", "--bin", "gazemap"],
        cwd=ROOT, check=True, env={**os.environ, "CARGO_TARGET_DIR": TARGET},
    )
    n_vfe = 20000 if a.quick else 100000
    with tempfile.TemporaryDirectory() as tmp:
        # 1. exact ML-II fit, zero mean, SE + noise
        X, y = data(n_exact, 6, 0)
        p = os.path.join(tmp, "exact.csv")
        write_csv(p, X, y)
        kern = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(0.1, (1e-5, 1e5))
        t = time.perf_counter()
        gp = GaussianProcessRegressor(kernel=kern, alpha=0.0, random_state=0).fit(X, y)
        sk_t = time.perf_counter() - t
        sk_lml = gp.log_marginal_likelihood_value_
        r = ours("exact", p)
        print(
            f"exact fit n={n_exact} d=6: sklearn {sk_t:.3f} s (LML {sk_lml:.6f}), "
            f"gazemap {r['seconds']:.3f} s (LML {r['lml']:.6f}, {r['evaluations']} evals); "
            f"speed-up {sk_t / r['seconds']:.2f}x, LML diff {r['lml'] - sk_lml:+.2e}"
        )
        # 1b. the same fit as a user runs both: a process each, CSV to model file
        cli_comparison(n_exact, tmp, p)
        # 2. Cholesky n=4000
        n = 2000 if a.quick else 4000
        u = np.arange(n) / n
        A = np.exp(-((u[:, None] - u[None, :]) ** 2) * 50.0) + 0.1 * np.eye(n)
        np_t = float("inf")
        for _ in range(3):  # best of 3 (the first call pays thread-pool start-up)
            t = time.perf_counter()
            np.linalg.cholesky(A)
            np_t = min(np_t, time.perf_counter() - t)
        np_gf = n**3 / 3 / np_t / 1e9
        r = max((ours("chol", n) for _ in range(3)), key=lambda v: v["gflops"])
        print(f"cholesky n={n}: numpy {np_gf:.1f} GFLOP/s, gazemap/faer {r['gflops']:.1f} GFLOP/s; ratio {r['gflops'] / np_gf:.2f}x")
        # 3. VFE fit (no sklearn counterpart)
        X, y = data(n_vfe, 6, 1)
        p = os.path.join(tmp, "vfe.csv")
        write_csv(p, X, y)
        r = ours("vfe", p, 512)
        print(f"VFE fit n={n_vfe} m=512 d=6: gazemap {r['fit_seconds']:.2f} s ({r['evaluations']} evals, bound {r['lml']:.3f})")
        # 4. prediction with m=256
        Xt, yt = data(200000, 6, 2)
        pt = os.path.join(tmp, "test.csv")
        write_csv(pt, Xt, yt)
        Xs, ys = data(20000, 6, 3)
        ps = os.path.join(tmp, "small.csv")
        write_csv(ps, Xs, ys)
        r = ours("predict", ps, 256, pt)
        gps = GaussianProcessRegressor(kernel=gp.kernel_, optimizer=None, alpha=0.0).fit(X[:256], y[:256])
        t = time.perf_counter()
        gps.predict(Xt, return_std=True)
        sk_pps = len(Xt) / (time.perf_counter() - t)
        print(
            f"predict m=256 (mean+var): gazemap {r['predict_points_per_second']:.0f} points/s "
            f"(sklearn exact GP on 256 points: {sk_pps:.0f} points/s, ratio {r['predict_points_per_second'] / sk_pps:.2f}x); "
            f"single point {r['single_point_microseconds']:.1f} us"
        )
    print(f"load average after: {loadavg()}")


if __name__ == "__main__":
    sys.exit(main())
