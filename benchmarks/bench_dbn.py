"""DBNRegressor (400, 100) against sklearn's MLPRegressor of the same shape.

The seed's training budget (section 5.5.1): pre-train 1 epoch of CD-1 on 51,200
artificial windows of 663 inputs, fine-tune 500 epochs on 100 labelled windows
(221 outputs). MLPRegressor (logistic units, Adam, same batch size, exactly 500
epochs) gets the 100 labelled windows only, as it cannot pre-train. Target: the
whole DBN fit under 120 s on 2 CPU cores.

Run: python benchmarks/bench_dbn.py [--threads N] [--quick]
"""

import argparse
import os
import platform
import time
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor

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


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument("--quick", action="store_true", help="small sizes")
    args = parser.parse_args()
    n_pre, n_fine, epochs = (5_120, 100, 50) if args.quick else (51_200, 100, 500)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}, torch threads: {args.threads or 'default'}"
    )
    rng = np.random.default_rng(0)
    X_pre, _ = make_mdc_windows(smooth_curves(n_pre // 10 + 1, 13, rng))
    X_pre = X_pre[:n_pre]
    X_all, y_all = make_mdc_windows(smooth_curves(40, 8, rng))  # 200 windows
    X, y, X_test, y_test = X_all[:n_fine], y_all[:n_fine], X_all[100:], y_all[100:]
    print(f"pre-training {X_pre.shape}, fine-tuning {X.shape} -> {y.shape[1]} outputs")

    dbn = DBNRegressor(
        (400, 100),
        max_epochs=epochs,
        batch_size=16,
        warm_start=True,
        random_state=0,
        n_threads=args.threads,
    )
    start = time.perf_counter()
    dbn.pretrain_rbms(X_pre)
    t_pre = time.perf_counter() - start
    start = time.perf_counter()
    dbn.fit(X, y)
    t_fine = time.perf_counter() - start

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
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        mlp.fit(X, y)
    t_mlp = time.perf_counter() - start

    print(f"{'':24} {'time [s]':>9} {'test RMSE':>10}")
    print(f"{'DBN pre-train (1 epoch)':24} {t_pre:9.2f}")
    print(
        f"{f'DBN fine-tune ({epochs} ep)':24} {t_fine:9.2f} {rmse(dbn.predict(X_test), y_test):10.4f}"
    )
    print(f"{'DBN total':24} {t_pre + t_fine:9.2f}")
    print(
        f"{f'MLPRegressor ({epochs} ep)':24} {t_mlp:9.2f} {rmse(mlp.predict(X_test), y_test):10.4f}"
    )
    print(f"fine-tune time ratio MLPRegressor / DBN: {t_mlp / t_fine:.2f}")
    print(
        f"total (with pre-training) ratio MLPRegressor / DBN: {t_mlp / (t_pre + t_fine):.2f}"
    )
    print(f"target < 120 s for the DBN: {'met' if t_pre + t_fine < 120 else 'missed'}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
