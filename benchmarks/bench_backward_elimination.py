"""BackwardElimination's no-refit path against the refits sklearn's selector needs.

1. The full 128 -> 1 elimination path over GPFieldLocalizer, 100 validation
   positions, 50 x 50 grid: time of the no-refit path, and the cost of the
   ``128 * 129 / 2 - 1 = 8255`` refits that ``SequentialFeatureSelector(direction=
   "backward")`` would run for it, estimated from timed refits at several subset
   sizes (running them all would take hours).
2. A small case run for real both ways (12 features): sklearn's selector, our
   refit path and our no-refit path, with the selected subsets compared.

Run: python benchmarks/bench_backward_elimination.py [--quick] [--write]
"""

import sys
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.feature_selection import SequentialFeatureSelector
from sklearn.metrics import make_scorer
from sklearn.model_selection import PredefinedSplit

from sklearn_predmodels import BackwardElimination, GPFieldLocalizer
from sklearn_predmodels.metrics import localization_rmse

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import Report  # noqa: E402
from bench_gp_field import smooth_fields  # noqa: E402


def full_path(report, Z, S, m, n_learn, n_val, res):
    """The full no-refit path against the estimated cost of the refit path."""
    Z_learn, S_learn, Z_val, S_val = Z[:n_learn], S[:n_learn], Z[n_learn:], S[n_learn:]
    gp = GPFieldLocalizer(grid_resolution=res)
    start = time.perf_counter()
    sel = BackwardElimination(gp).fit(Z_learn, S_learn, X_val=Z_val, y_val=S_val)
    t_path = time.perf_counter() - start
    start = time.perf_counter()
    GPFieldLocalizer(grid_resolution=res).fit(Z_learn, S_learn)
    t_one_fit = time.perf_counter() - start
    # refit cost: sum over steps of (subset size) fits of size k - 1
    sizes = np.unique(np.linspace(1, m, 5).astype(int))
    per_fit = []
    for k in sizes:
        cols = np.arange(k)
        start = time.perf_counter()
        GPFieldLocalizer(grid_resolution=res).fit(Z_learn[:, cols], S_learn).predict(
            Z_val[:, cols]
        )
        per_fit.append(time.perf_counter() - start)
    # fits at size j - 1 happen j times for j = m .. 2
    all_sizes = np.arange(1, m + 1)
    cost = np.interp(all_sizes - 1, sizes, per_fit)
    n_fits = int(np.sum(all_sizes[1:]))
    estimate = float(np.sum(all_sizes[1:] * cost[1:]))
    report.table(
        [
            "task",
            "no-refit path",
            "refit path (what `SequentialFeatureSelector` runs)",
            "ratio",
            "target",
        ],
        [
            [
                f"full {m} -> 1 path, {n_val} validation points, {res} x {res} grid",
                f"{t_path:.2f} s (one GP fit and maps {t_one_fit:.2f} s)",
                f"{n_fits} fits, estimated {estimate:.0f} s from timed fits at sizes "
                f"{sizes.tolist()}",
                f"{estimate / t_path:.0f}x",
                "< 60 s",
            ]
        ],
    )
    report.text(
        f"Kept {sel.n_features_} features; validation RMSE {sel.rmse_path_[-1]:.3f} with "
        f"all, {sel.rmse_path_[sel.n_features_]:.3f} with the kept subset."
    )


def small_case(report, Z, S, n_learn, n_val, quick):
    """A small selection run for real by sklearn's selector and both our paths."""
    k_small, k_keep = (8, 3) if quick else (12, 4)
    Zs = Z[:, :k_small]
    fold = np.r_[-np.ones(n_learn, dtype=int), np.zeros(n_val, dtype=int)]
    split = PredefinedSplit(fold)
    small_gp = GPFieldLocalizer(grid_resolution=25)
    scorer = make_scorer(localization_rmse, greater_is_better=False)
    start = time.perf_counter()
    sfs = SequentialFeatureSelector(
        small_gp,
        n_features_to_select=k_keep,
        direction="backward",
        cv=split,
        scoring=scorer,
    ).fit(Zs, S)
    t_sfs = time.perf_counter() - start
    start = time.perf_counter()
    refit = BackwardElimination(
        small_gp, n_features_to_select=k_keep, cv=split, refit=True
    ).fit(Zs, S)
    t_refit = time.perf_counter() - start
    start = time.perf_counter()
    fast = BackwardElimination(small_gp, n_features_to_select=k_keep, cv=split).fit(
        Zs, S
    )
    t_fast = time.perf_counter() - start
    same = np.array_equal(sfs.support_, fast.support_) and np.array_equal(
        refit.support_, fast.support_
    )
    report.table(
        [f"{k_small} -> {k_keep} features, 25 x 25 grid, run for real", "time [s]"],
        [
            ["`SequentialFeatureSelector(direction='backward')`", f"{t_sfs:.2f}"],
            ["our refit path", f"{t_refit:.2f}"],
            ["our no-refit path", f"{t_fast:.2f} ({t_sfs / t_fast:.1f}x faster)"],
        ],
    )
    report.text(f"Same subset selected by all three: {same}.")


def main():
    quick = "--quick" in sys.argv
    warnings.simplefilter("ignore", ConvergenceWarning)
    report = Report(
        "backward_elimination", "BackwardElimination: no-refit path against refits"
    )
    m, n_learn, n_val, res = (32, 100, 50, 25) if quick else (128, 200, 100, 50)
    Z, S = smooth_fields(n_learn + n_val, m, random_state=0)
    full_path(report, Z, S, m, n_learn, n_val, res)
    small_case(report, Z, S, n_learn, n_val, quick)
    report.finish()


if __name__ == "__main__":
    main()
