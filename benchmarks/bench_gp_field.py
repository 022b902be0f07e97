"""GPFieldLocalizer fit against a loop of sklearn GaussianProcessRegressor fits.

Fits 128 independent GPs (SE-ARD + white noise) on 200 positions, ours in lockstep
(projected Newton, exact Hessian) and sklearn's one per feature (L-BFGS-B) with the
same kernel, bounds and starting point; prints both times, the ratio and the total
log marginal likelihoods. Then times localizing 500 queries on a 100 x 100 grid.

Run: python benchmarks/bench_gp_field.py [--quick]
"""

import os
import platform
import sys
import time
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from sklearn_predmodels import GPFieldLocalizer


def smooth_fields(n, m, random_state=0):
    """``m`` random smooth fields (random Fourier features) over ``n`` positions."""
    rng = np.random.default_rng(random_state)
    S = rng.uniform(0, 10, size=(n, 2))
    Z = np.empty((n, m))
    for j in range(m):
        scale = rng.uniform(1, 6)
        w = rng.normal(size=(50, 2)) / scale
        b = rng.uniform(0, 2 * np.pi, 50)
        signal = np.sqrt(2 / 50) * np.cos(S @ w.T + b).sum(axis=1)
        Z[:, j] = rng.uniform(0.2, 1) * signal + rng.uniform(0.05, 0.5) * rng.normal(
            size=n
        )
    return (Z - Z.mean(0)) / Z.std(0), S


def sklearn_loop(Z, S):
    """One sklearn GPR per feature, the GPFieldLocalizer's bounds and start."""
    std = Z.std(axis=0)
    extent = np.ptp(S, axis=0)
    lml = np.empty(Z.shape[1])
    for j in range(Z.shape[1]):
        kernel = C(
            (0.8 * std[j]) ** 2, ((1e-3 * std[j]) ** 2, (1e2 * std[j]) ** 2)
        ) * RBF(0.25 * extent, np.c_[1e-2 * extent, 1e2 * extent]) + WhiteKernel(
            (0.4 * std[j]) ** 2, ((1e-3 * std[j]) ** 2, (1e1 * std[j]) ** 2)
        )
        gpr = GaussianProcessRegressor(kernel).fit(S, Z[:, j])
        lml[j] = gpr.log_marginal_likelihood_value_
    return lml


def main():
    quick = "--quick" in sys.argv
    n, m = (100, 16) if quick else (200, 128)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}"
    )
    Z, S = smooth_fields(n, m)
    start = time.perf_counter()
    ours = GPFieldLocalizer(grid_resolution=2).fit(Z, S)
    t_ours = time.perf_counter() - start
    start = time.perf_counter()
    ours_2 = GPFieldLocalizer(grid_resolution=2, n_jobs=2).fit(Z, S)
    t_ours_2 = time.perf_counter() - start
    same = np.allclose(ours_2.hyperparameters_, ours.hyperparameters_, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        start = time.perf_counter()
        lml_sk = sklearn_loop(Z, S)
        t_sk = time.perf_counter() - start
    lml = ours.log_marginal_likelihood_
    print(f"fit {m} GPs on {n} positions:")
    print(f"  ours    {t_ours:8.2f} s  total LML {lml.sum():.6f}  (n_jobs=None)")
    print(f"  ours    {t_ours_2:8.2f} s  n_jobs=2 (2 threads), same optimum: {same}")
    print(f"  sklearn {t_sk:8.2f} s  total LML {lml_sk.sum():.6f}")
    print(
        f"  sklearn/ours {t_sk / t_ours:.2f}x (n_jobs=None), {t_sk / t_ours_2:.2f}x "
        f"(n_jobs=2; target >= 2x); per feature: ours higher by > 1e-6 on "
        f"{int(np.sum(lml > lml_sk + 1e-6))}, lower by > 1e-6 on "
        f"{int(np.sum(lml < lml_sk - 1e-6))} (different local optima)"
    )
    print(f"  load {os.getloadavg()[0]:.2f}")
    # localization of 500 queries on a 100 x 100 grid (maps precomputed at fit)
    res = 30 if quick else 100
    start = time.perf_counter()
    model = GPFieldLocalizer(grid_resolution=res).fit(Z, S)
    t_fit = time.perf_counter() - start
    Zq = Z[np.random.default_rng(1).integers(0, n, 500)]
    model.predict(Zq)  # warm-up
    times = []
    for _ in range(5):
        start = time.perf_counter()
        model.predict(Zq)
        times.append(time.perf_counter() - start)
    print(
        f"fit + maps on {res}x{res} grid {t_fit:.2f} s; localize 500 queries: "
        f"{min(times):.3f} s (target < 0.5 s)"
    )
    # continuous refinement (2.11) from the best grid cell: 100 queries
    model.set_params(refine=True)
    start = time.perf_counter()
    model.predict(Zq[:100])
    print(f"localize 100 queries with refine=True: {time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
    main()
