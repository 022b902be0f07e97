"""DBNRegressor against scikit-learn's MLPRegressor, side by side in one run.

Three cases (``--case``, default all):

``small``
    1,200 windows of 40 inputs -> 40 outputs (one lagged curve of 40 sites),
    hidden units (64, 32): ``DBNRegressor`` with its defaults (early stopping on a
    10% validation split, "auto" batch size, ``n_jobs=None``) against the anchor
    ``TransformedTargetRegressor(make_pipeline(StandardScaler(),
    MLPRegressor((64, 32))), transformer=StandardScaler())`` with its defaults
    (inputs and targets standardised, as the DBN scales both). Target: fit time
    <= 3x the anchor's at >= its test R^2.
``large``
    10,000 windows of 663 inputs -> 221 outputs, (400, 100), defaults.
    Target: < 60 s.
``dissertation``
    The dissertation's training budget (section 5.5.1): pre-train 1 epoch of
    CD-1 on 51,200 artificial windows of 663 inputs, fine-tune exactly 500 epochs
    on 100 labelled windows (221 outputs, batch 16, no early stopping).
    MLPRegressor (logistic units, Adam, batch 16, exactly 500 epochs) gets the
    100 labelled windows only. Target: the whole DBN fit < 120 s.

Both models of a case run in the same process, one after the other, so their
ratio is meaningful on a loaded machine; the load average is printed before and
after. torch and skorch are imported (and one tiny fit run) before any timing.

Run: python benchmarks/bench_dbn.py [--case small|large|dissertation]
     [--n-jobs N] [--seeds K] [--quick]
"""

import argparse
import os
import platform
import time
import warnings

import numpy as np
from sklearn.compose import TransformedTargetRegressor
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import r2_score
from sklearn.neural_network import MLPRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from sklearn_predmodels import DBNRegressor
from sklearn_predmodels.datasets import make_mdc_windows


def smooth_curves(n_series, n_times, rng, n_sites=221):
    """Growing bump-shaped maximum-diameter-like curves, (n_series, n_times, n_sites)."""
    s = np.linspace(0.0, 1.0, n_sites)
    centre = rng.uniform(0.35, 0.65, (n_series, 1, 1))
    width = rng.uniform(0.05, 0.12, (n_series, 1, 1))
    height = rng.uniform(0.5, 1.5, (n_series, 1, 1))
    rate = rng.uniform(0.05, 0.2, (n_series, 1, 1))
    t = np.arange(n_times)[None, :, None]
    bump = np.exp(-0.5 * ((s - centre) / width) ** 2)
    return 2.0 + height * np.exp(rate * t) * bump


def tilted_curves(n_series, n_times, rng, n_sites=40):
    """Curves with a random level, tilt and growing bump: every site varies."""
    s = np.linspace(0.0, 1.0, n_sites)
    base = rng.uniform(1.5, 2.5, (n_series, 1, 1))
    slope = rng.uniform(-0.5, 0.5, (n_series, 1, 1))
    centre = rng.uniform(0.2, 0.8, (n_series, 1, 1))
    width = rng.uniform(0.1, 0.3, (n_series, 1, 1))
    height = rng.uniform(0.5, 1.5, (n_series, 1, 1))
    rate = rng.uniform(0.05, 0.2, (n_series, 1, 1))
    t = np.arange(n_times)[None, :, None]
    bump = np.exp(-0.5 * ((s - centre) / width) ** 2)
    return base + slope * s + height * np.exp(rate * t) * bump


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - start, out


def small_anchor(random_state):
    """The anchor of the small case: MLPRegressor on standardised X and y."""
    return TransformedTargetRegressor(
        make_pipeline(
            StandardScaler(),
            MLPRegressor(hidden_layer_sizes=(64, 32), random_state=random_state),
        ),
        transformer=StandardScaler(),
    )


def mlp_iterations(model):
    """``n_iter_`` of the MLPRegressor inside an anchor."""
    while not isinstance(model, MLPRegressor):
        model = model.regressor_ if hasattr(model, "regressor_") else model[-1]
    return model.n_iter_


def fit_mlp(mlp, X, y):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return mlp.fit(X, y)


def case_small(args):
    rng = np.random.default_rng(0)
    n_train = 240 if not args.quick else 120
    X, y = make_mdc_windows(tilted_curves(n_train, 6, rng), n_lags=1)
    X_test, y_test = make_mdc_windows(tilted_curves(100, 6, rng), n_lags=1)
    print(f"\n[small] {X.shape[0]} windows, {X.shape[1]} -> {y.shape[1]}, (64, 32)")
    print(
        f"{'seed':>4} {'DBN [s]':>8} {'R^2':>7} {'epochs':>6} "
        f"{'MLP [s]':>8} {'R^2':>7} {'iters':>5} {'ratio':>6}"
    )
    ratios, wins = [], 0
    for seed in range(args.seeds):
        dbn = DBNRegressor((64, 32), random_state=seed, n_jobs=args.n_jobs)
        t_dbn, _ = timed(dbn.fit, X, y)
        mlp = small_anchor(seed)
        t_mlp, _ = timed(fit_mlp, mlp, X, y)
        r2_dbn = r2_score(y_test, dbn.predict(X_test))
        r2_mlp = r2_score(y_test, mlp.predict(X_test))
        ratios.append(t_dbn / t_mlp)
        wins += r2_dbn >= r2_mlp
        print(
            f"{seed:4d} {t_dbn:8.2f} {r2_dbn:7.4f} {dbn.n_iter_:6d} "
            f"{t_mlp:8.2f} {r2_mlp:7.4f} {mlp_iterations(mlp):5d} {ratios[-1]:6.2f}"
        )
    print(
        f"time ratio DBN / anchor: median {np.median(ratios):.2f} (target <= 3); "
        f"DBN R^2 >= anchor R^2 on {wins}/{args.seeds} seeds"
    )


def case_large(args):
    rng = np.random.default_rng(1)
    n = 10_000 if not args.quick else 2_000
    X_all, y_all = make_mdc_windows(smooth_curves(n // 10 + 20, 13, rng))
    X, y, X_test, y_test = X_all[:n], y_all[:n], X_all[n:], y_all[n:]
    print(f"\n[large] {X.shape[0]} windows, {X.shape[1]} -> {y.shape[1]}, (400, 100)")
    dbn = DBNRegressor((400, 100), random_state=0, n_jobs=args.n_jobs)
    t_dbn, _ = timed(lambda: dbn.fit(X, y))
    print(
        f"DBN: {t_dbn:.2f} s ({dbn.n_iter_} epochs, batch "
        f"{dbn.net_.batch_size}, {dbn.n_jobs_} threads), test R^2 "
        f"{r2_score(y_test, dbn.predict(X_test)):.4f}, RMSE "
        f"{rmse(dbn.predict(X_test), y_test):.4f} "
        f"(target < 60 s: {'met' if t_dbn < 60 else 'missed'})"
    )
    if args.no_mlp_large:
        return
    mlp = make_pipeline(
        StandardScaler(),
        MLPRegressor(hidden_layer_sizes=(400, 100), random_state=0),
    )
    t_mlp, _ = timed(lambda: fit_mlp(mlp, X, y))
    print(
        f"MLP: {t_mlp:.2f} s ({mlp[-1].n_iter_} iterations), test R^2 "
        f"{r2_score(y_test, mlp.predict(X_test)):.4f}, RMSE "
        f"{rmse(mlp.predict(X_test), y_test):.4f}; ratio DBN / MLP "
        f"{t_dbn / t_mlp:.2f}"
    )


def case_dissertation(args):
    n_pre, n_fine, epochs = (5_120, 100, 50) if args.quick else (51_200, 100, 500)
    rng = np.random.default_rng(0)
    X_pre, _ = make_mdc_windows(smooth_curves(n_pre // 10 + 1, 13, rng))
    X_pre = X_pre[:n_pre]
    X_all, y_all = make_mdc_windows(smooth_curves(40, 8, rng))  # 200 windows
    X, y, X_test, y_test = X_all[:n_fine], y_all[:n_fine], X_all[100:], y_all[100:]
    print(
        f"\n[dissertation] pre-training {X_pre.shape}, fine-tuning {X.shape} -> "
        f"{y.shape[1]} outputs, {epochs} epochs"
    )
    dbn = DBNRegressor(
        (400, 100),
        max_iter=epochs,
        batch_size=16,
        early_stopping=False,
        warm_start=True,
        random_state=0,
        n_jobs=args.n_jobs,
    )
    t_pre, _ = timed(lambda: dbn.pretrain_rbms(X_pre))
    t_fine, _ = timed(lambda: dbn.fit(X, y))
    mlp = MLPRegressor(
        hidden_layer_sizes=(400, 100),
        activation="logistic",
        solver="adam",
        batch_size=16,
        max_iter=epochs,
        tol=0.0,
        n_iter_no_change=np.inf,
        random_state=0,
    )
    t_mlp, _ = timed(lambda: fit_mlp(mlp, X, y))
    print(f"{'':26} {'time [s]':>9} {'test RMSE':>10}")
    print(f"{'DBN pre-train (1 epoch)':26} {t_pre:9.2f}")
    print(
        f"{f'DBN fine-tune ({epochs} ep)':26} {t_fine:9.2f} "
        f"{rmse(dbn.predict(X_test), y_test):10.4f}"
    )
    print(f"{'DBN total':26} {t_pre + t_fine:9.2f}")
    print(
        f"{f'MLPRegressor ({epochs} ep)':26} {t_mlp:9.2f} "
        f"{rmse(mlp.predict(X_test), y_test):10.4f}"
    )
    print(
        f"DBN threads: {dbn.n_jobs_}; target < 120 s for the DBN: "
        f"{'met' if t_pre + t_fine < 120 else 'missed'}"
    )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "--case", choices=["small", "large", "dissertation", "all"], default="all"
    )
    parser.add_argument(
        "--n-jobs",
        type=int,
        default=None,
        help="DBNRegressor's n_jobs, its torch threads (default: None)",
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds of [small]")
    parser.add_argument(
        "--no-mlp-large", action="store_true", help="skip MLPRegressor in [large]"
    )
    parser.add_argument("--quick", action="store_true", help="small sizes")
    args = parser.parse_args()
    import torch  # noqa: F401  (imports outside the timings)

    warm = np.random.default_rng(0).normal(size=(40, 3))
    DBNRegressor((4,), max_iter=2, n_jobs=1).fit(warm, warm[:, 0])
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} logical cores, "
        f"load average {os.getloadavg()[0]:.2f}, DBN n_jobs: {args.n_jobs}"
    )
    runs = {"small": case_small, "large": case_large, "dissertation": case_dissertation}
    cases = list(runs) if args.case == "all" else [args.case]
    for case in cases:
        runs[case](args)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
