"""DGPIS (dissertation chapter 4) timings: ours against pykalman, side by side.

1. Full pipeline, the dissertation's patient P1's 7 scans x 2,000 points (6 for training), 40^3
   grid, the example's settings (``max_points=600``): fit +
   ``predict_point_cloud`` (the forecast of the held-out scan), diagonal and
   block (8^3 blocks of 5^3 sites) covariance; and the dissertation's unsigned
   pipeline (``field="unsigned"``, ``max_points=1000``) side by side; wall time
   and peak traced memory (numpy allocations, via tracemalloc). One BLAS
   thread (two oversubscribe a shared 2-core machine).
2. EM on the grid: our vectorised em_diagonal over all 64,000 sites against
   pykalman's EM on independent 1-D filters (timed on a subset, scaled).
3. EM on one 125-site block with full covariance: em_block vs pykalman.

Run: ``python benchmarks/bench_dgpis.py`` (``--quick`` for a smaller grid).
"""

import os
import platform
import sys
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from sklearn_predmodels.datasets import make_aaa_scans
from sklearn_predmodels.filtering import em_block, em_diagonal
from sklearn_predmodels.gaussian_process import DGPISRegressor

QUICK = "--quick" in sys.argv
GRID = 20 if QUICK else 40
TIMES = [0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10]  # the dissertation's patient P1


def timed(fn):
    tracemalloc.start()
    start = time.perf_counter()
    out = fn()
    elapsed = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1] / 2**30
    tracemalloc.stop()
    return out, elapsed, peak


def pipeline(covariance, field="signed"):
    data = make_aaa_scans(TIMES, n_points=2000, random_state=0)
    train = data.points[data.scan_index < len(TIMES) - 1]
    extra = (
        dict(max_points=600)
        if field == "signed"
        else dict(field="unsigned", growth="em", forecast_origin="smoothed")
    )

    def run():
        model = DGPISRegressor(
            grid_shape=GRID,
            covariance=covariance,
            block_size=5,
            random_state=0,
            **extra,
        ).fit(train)
        pts = model.predict_point_cloud(TIMES[-1])
        return model, pts

    (model, pts), elapsed, peak = timed(run)
    print(
        f"pipeline {field:8s} {covariance:5s}: {elapsed:7.1f} s, peak traced memory "
        f"{peak:.2f} GiB, {model.n_iter_} EM iterations, {len(pts)} surface points"
    )
    return elapsed


def em_grid():
    import pykalman

    rng = np.random.default_rng(0)
    n_sites, times = GRID**3, np.asarray(TIMES[:-1], float)
    y = (
        1.0
        + np.outer(times, rng.normal(0, 0.05, n_sites))
        + 0.02 * rng.normal(size=(len(times), n_sites))
    )
    r = np.full((len(times), n_sites), 0.02**2)
    _, ours, _ = timed(
        lambda: em_diagonal(
            y, r, times, initial_mean=1.0, initial_var=1.0, n_iter=20, tol=None
        )
    )
    # pykalman: unit gaps only (its transition offset is constant per step), so
    # it runs the same model on equally spaced times, one site at a time
    n_sub = 50
    start = time.perf_counter()
    for i in range(n_sub):
        kf = pykalman.KalmanFilter(
            transition_matrices=[[1.0]],
            observation_matrices=[[1.0]],
            observation_covariance=[[r[0, i]]],
            transition_covariance=[[1e-3]],
            transition_offsets=[0.0],
            initial_state_mean=[1.0],
            initial_state_covariance=[[1.0]],
            em_vars=["transition_covariance", "transition_offsets"],
        )
        kf.em(y[:, i : i + 1], n_iter=20)
    theirs = (time.perf_counter() - start) / n_sub * n_sites
    print(
        f"EM diag, {n_sites} sites x {len(times)} scans x 20 iterations: ours "
        f"{ours:.2f} s, pykalman (1-D filters, {n_sub} timed, scaled) {theirs:.1f} s, "
        f"ratio {theirs / ours:.0f}x"
    )


def em_one_block():
    import pykalman

    rng = np.random.default_rng(1)
    m, n_times = 125, 6
    g = rng.normal(size=(m, m))
    r = g @ g.T / m * 1e-3 + 1e-4 * np.eye(m)
    y = (
        1.0
        + np.outer(np.arange(n_times), rng.normal(0, 0.05, m))
        + 0.01 * rng.normal(size=(n_times, m))
    )
    times = np.arange(n_times, dtype=float)
    _, ours, _ = timed(
        lambda: em_block(
            y,
            np.broadcast_to(r, (n_times, m, m))[None],
            times,
            initial_mean=np.ones(m),
            initial_cov=np.eye(m),
            n_iter=5,
            tol=None,
        )
    )
    kf = pykalman.KalmanFilter(
        transition_matrices=np.eye(m),
        observation_matrices=np.eye(m),
        observation_covariance=r,
        transition_covariance=1e-3 * np.eye(m),
        transition_offsets=np.zeros(m),
        initial_state_mean=np.ones(m),
        initial_state_covariance=np.eye(m),
        em_vars=["transition_covariance", "transition_offsets"],
    )
    start = time.perf_counter()
    kf.em(y, n_iter=5)
    theirs = time.perf_counter() - start
    print(
        f"EM one block, {m} sites x {n_times} scans x 5 iterations: ours {ours:.2f} s, "
        f"pykalman {theirs:.2f} s, ratio {theirs / ours:.1f}x"
    )


if __name__ == "__main__":
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}"
    )
    print(f"load average before: {os.getloadavg()}")
    with threadpool_limits(limits=1, user_api="blas"):
        em_grid()
        em_one_block()
        pipeline("diag")
        pipeline("diag", field="unsigned")
        if "--block" in sys.argv:
            pipeline("block")
    print(f"load average after: {os.getloadavg()}")
