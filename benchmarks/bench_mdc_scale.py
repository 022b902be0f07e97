"""MDCForecaster's scale model: ours (log-growth ridge) against the dissertation's GP.

The scale model predicts the next curve's maximum ``v = max f_{t+1}`` from the
recent maxima ``u`` and the scan intervals (the dissertation's section 5.2). Windows come from
the growth-and-remodeling simulator through a PCM surrogate of the maximum
diameter, on irregular schedules drawn like the Chichester trial's
(``make_scan_schedules``), with 0.05 cm measurement noise.

1. Cost: fit + predict time and peak traced memory (``tracemalloc``, numpy's
   allocations included) at 1k, 10k and 100k windows for ours; the dissertation's GP
   (``gp_scale_estimator``) at the sizes it survives. Both in this run.
2. Choice by cross-validation: 5-fold GroupKFold (groups = simulated patients)
   RMSE of the next maximum for the candidates: the last maximum (persistence),
   the dissertation's GP on ``u``, a GP on ``(u, intervals)``, and the ridge on the log
   growth with and without the intervals, and without its quadratic terms (on
   1,000 windows, 500 with --quick, where the GPs run).

Run: python benchmarks/bench_mdc_scale.py [--quick]
"""

import sys
import time
import tracemalloc
import warnings

import numpy as np
from _timing import Report
from scipy import stats
from sklearn.base import BaseEstimator, clone
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.linear_model import RidgeCV
from sklearn.model_selection import GroupKFold

from sklearn_predmodels.datasets import (
    make_mdc_windows,
    make_scan_schedules,
    resample_mdc_times,
    simulate_mdc_growth,
)
from sklearn_predmodels.neural_network import gp_scale_estimator
from sklearn_predmodels.neural_network._mdc_scale import (
    _LogGrowthRidge,
    growth_features,
)
from sklearn_predmodels.surrogate import PCMSurrogate

QUICK = "--quick" in sys.argv
CV_SIZE = 500 if QUICK else 1_000
DISTRIBUTIONS = [
    stats.uniform(0.6, 0.3),
    stats.uniform(1.0, 2.0),
    stats.uniform(9.0, 4.0),
]
GRID = np.arange(0.0, 14.01, 0.25)


def scale_windows(n_windows, seed=0):
    """``(u, intervals)`` rows, next maxima and patient groups from the simulator."""
    rng = np.random.default_rng(seed)
    pcm = PCMSurrogate(DISTRIBUTIONS, order=3)
    nodes = pcm.collocation_points()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        runs = simulate_mdc_growth(nodes, GRID).max(axis=2)
    pcm.fit(nodes, runs)
    n_sets = n_windows // 3 + 10
    gammas = np.column_stack(
        [d.rvs(size=n_sets, random_state=rng) for d in DISTRIBUTIONS]
    )
    peaks = pcm.predict(gammas)[:, :, None]
    times = make_scan_schedules(
        n_sets, 8, start=rng.uniform(1, 8, n_sets), random_state=rng
    )
    keep = [t[t <= GRID[-1]] for t in times]
    peaks = resample_mdc_times(peaks, GRID, np.minimum(times, GRID[-1]))
    series = [
        peaks[i, : len(k)] + 0.05 * rng.standard_normal((len(k), 1))
        for i, k in enumerate(keep)
    ]
    ok = [i for i, k in enumerate(keep) if len(k) >= 4]
    X, y, groups, _ = make_mdc_windows(
        [series[i] for i in ok], times=[keep[i] for i in ok], return_groups=True
    )
    return X[:n_windows], y[:n_windows, 0], groups[:n_windows]


def cost(model, X, y):
    """Fit + predict wall time (s) and peak traced memory (MB)."""
    tracemalloc.start()
    start = time.perf_counter()
    model = clone(model).fit(X, y)
    model.predict(X)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return seconds, peak


def gp_with_intervals():
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(
        np.ones(6), (1e-2, 1e3)
    ) + WhiteKernel(1e-2, (1e-6, 1e1))
    return GaussianProcessRegressor(kernel=kernel, normalize_y=True)


class _LinearOnly(BaseEstimator):
    """The default scale model's growth features without their pairwise products."""

    def fit(self, X, y):
        F = growth_features(X[:, :3], X[:, 3:])
        self.mean_, self.std_ = F.mean(0), F.std(0) + 1e-12
        target = np.log(y / X[:, 2])
        self.ridge_ = RidgeCV(alphas=np.logspace(-6, 4, 21))
        self.ridge_.fit((F - self.mean_) / self.std_, target)
        return self

    def predict(self, X):
        F = (growth_features(X[:, :3], X[:, 3:]) - self.mean_) / self.std_
        return X[:, 2] * np.exp(self.ridge_.predict(F))


class _Persistence:
    def fit(self, X, y):
        return self

    def predict(self, X):
        return X[:, 2]


def cv_rmse(model, X, y, groups):
    errors = []
    for train, test in GroupKFold(5).split(X, y, groups):
        m = (
            model.fit(X[train], y[train])
            if isinstance(model, _Persistence)
            else clone(model).fit(X[train], y[train])
        )
        errors.append((m.predict(X[test]) - y[test]) ** 2)
    return float(np.sqrt(np.mean(np.concatenate(errors))))


def main():
    warnings.filterwarnings("ignore", module="sklearn.gaussian_process")
    report = Report("mdc_scale", "MDCForecaster scale model")
    sizes = [1_000, 10_000] if QUICK else [1_000, 10_000, 100_000]
    gp_sizes = [500] if QUICK else [500, 1_000]
    rows = []
    data = {n: scale_windows(n) for n in sorted(set(sizes + gp_sizes + [CV_SIZE]))}
    for n in sizes:
        X, y, _ = data[n]
        seconds, peak = cost(_LogGrowthRidge(3), X, y)
        rows.append(
            ["log-growth ridge (default)", f"{n:,}", f"{seconds:.3f}", f"{peak:.1f}"]
        )
    for n in gp_sizes:
        X, y, _ = data[n]
        seconds, peak = cost(gp_scale_estimator(), X[:, :3], y)
        rows.append(
            ["dissertation's GP on u", f"{n:,}", f"{seconds:.2f}", f"{peak:.1f}"]
        )
    report.text(
        "Fit + predict of the scale model alone (inputs `[u, intervals]`, 6 columns); "
        "peak memory traced by tracemalloc. The dissertation's GP is O(n^3) time and O(n^2) "
        "memory (its gradient holds n x n x n_hyperparameters); at 10,000 windows it "
        "was killed at 7.2 GB, so it runs here at the sizes it survives."
    )
    report.table(["scale model", "windows", "time (s)", "peak memory (MB)"], rows)

    X, y, groups = data[CV_SIZE]
    candidates = [
        ("persistence (last maximum)", _Persistence(), slice(None)),
        ("dissertation's GP on u", gp_scale_estimator(), slice(0, 3)),
        ("GP (ARD) on (u, intervals)", gp_with_intervals(), slice(None)),
        ("log-growth ridge without intervals", _LogGrowthRidge(3), slice(0, 3)),
        ("log-growth ridge, linear terms only", _LinearOnly(), slice(None)),
        ("log-growth ridge with intervals (default)", _LogGrowthRidge(3), slice(None)),
    ]
    cv_rows = []
    for name, model, cols in candidates:
        start = time.perf_counter()
        rmse = cv_rmse(model, X[:, cols], y, groups)
        cv_rows.append([name, f"{10 * rmse:.3f}", f"{time.perf_counter() - start:.1f}"])
    report.text(
        "Choice of the default by 5-fold GroupKFold (groups: simulated patients) on "
        f"{CV_SIZE:,} windows: RMSE of the next maximum diameter (mm)."
    )
    report.table(["candidate", "CV RMSE (mm)", "time (s)"], cv_rows)
    report.finish()


if __name__ == "__main__":
    main()
