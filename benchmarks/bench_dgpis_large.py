"""DGPIS (dissertation chapter 4) on scans of 10,000 points: local scan fields against a subsample.

A simulated patient (the dissertation's patient P1's 7 scan times, 10,000 points per scan; the first 6
for training, the 7th the truth), 40^3 grid, default settings otherwise:
``DGPISRegressor(max_points=10_000)``, whose per-scan fields (~20,000
observations with the pseudo-observations of the dissertation's eq. (4.7)) are
:class:`~sklearn_predmodels.gaussian_process._dgpis_local_field.LocalScanField`
(partition of unity over exact or inducing-point cells), against
``max_points=600`` (exact fields on a subsample). Prints the wall time of
``fit`` and of the forecast ``predict_point_cloud`` of the held-out scan, their
ratio, where the time goes (scan fields, grid moments, EM, the joint
spatio-temporal GP, the level set), and the forecast's accuracy against the
true next scan beside the last scan's (Hausdorff and mean surface distance,
the dissertation's Appendix B). One BLAS thread; the 10,000-point fit runs twice, with
``n_jobs=None`` and ``n_jobs=2`` (threads over the scans' fields), and the
target is checked on the faster.

``--patients N`` adds the first ``N`` patients of ``make_aaa_cohort`` (the
dissertation's Table 4.1 schedules, 10,000 points per scan); ``--quick`` uses 4,000 points per
scan and a 20^3 grid. The joint spatio-temporal GP (4.5)-(4.6) is dense; with the
signed field ``fit`` does not build it (``predict_gp_field`` does) and it conditions
on at most 2,000 observations.

Run: ``python benchmarks/bench_dgpis_large.py [--quick] [--patients N] [--write]``
"""

import collections
import contextlib
import os
import sys
import time

import numpy as np
from _timing import Report
from threadpoolctl import threadpool_limits

from sklearn_predmodels.datasets import make_aaa_cohort, make_aaa_scans
from sklearn_predmodels.gaussian_process import DGPISRegressor, _dgpis_path
from sklearn_predmodels.metrics import hausdorff_distance, mean_surface_distance

QUICK = "--quick" in sys.argv
N_POINTS = 4000 if QUICK else 10_000
GRID = 20 if QUICK else 40
TIMES = [0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10]  # the dissertation's patient P1


def _option(name, default):
    if name in sys.argv:
        return int(sys.argv[sys.argv.index(name) + 1])
    return default


N_PATIENTS = _option("--patients", 0)


@contextlib.contextmanager
def stage_timer():
    """Wall time per fit stage, by wrapping the callables ``_dgpis_path`` uses."""
    times = collections.defaultdict(float)
    saved = []

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            out = fn(*args, **kwargs)
            times[label] += time.perf_counter() - start
            return out

        saved.append((owner, name, fn))
        setattr(owner, name, timed)

    for name, label in [
        ("SpatioTemporalGP", "joint GP"),
        ("scan_field", "scan fields"),
        ("signed_observations", "normals + pseudo-obs"),
        ("fit_hyperparameters", "hyperparameters"),
        ("scan_moments", "grid moments"),
        ("em_diag", "EM"),
        ("forecast_growth", "growth rate"),
    ]:
        wrap(_dgpis_path, name, label)
    wrap(DGPISRegressor, "_level_set", "level set")
    try:
        yield times
    finally:
        for owner, name, fn in reversed(saved):
            setattr(owner, name, fn)


def run(data, max_points, n_jobs=None):
    """Fit on all scans but the last, forecast the last; times and scores."""
    last = len(data.times) - 1
    train = data.points[data.scan_index < last]
    truth = data.points[data.scan_index == last, :3]
    previous = data.points[data.scan_index == last - 1, :3]
    with stage_timer() as stages:
        start = time.perf_counter()
        model = DGPISRegressor(
            grid_shape=GRID, max_points=max_points, n_jobs=n_jobs, random_state=0
        ).fit(train)
        t_fit = time.perf_counter() - start
        start = time.perf_counter()
        pred = model.predict_point_cloud(float(data.times[last]))
        t_pred = time.perf_counter() - start
    stages = dict(stages)
    fields = model._scan_gp
    n_obs = int(np.median([len(f.x) for f in fields]))
    kinds = sorted({type(f).__name__ for f in fields})
    factor = max(int(np.max(getattr(f, "factor_sizes", [len(f.x)]))) for f in fields)
    return dict(
        fit=t_fit,
        forecast=t_pred,
        stages=stages,
        n_obs=n_obs,
        kinds=kinds,
        factor=factor,
        joint=len(model._joint.y),
        msd=mean_surface_distance(pred, truth),
        hausdorff=hausdorff_distance(pred, truth),
        msd_last=mean_surface_distance(previous, truth),
        hausdorff_last=hausdorff_distance(previous, truth),
        load=os.getloadavg()[0],
    )


def main():
    report = Report("dgpis_large", "DGPIS with 10,000 points per scan")
    patients = {"P1": make_aaa_scans(TIMES, n_points=N_POINTS, random_state=0)}
    if N_PATIENTS:
        cohort = make_aaa_cohort(n_points=N_POINTS, random_state=1)
        for pid in list(cohort)[:N_PATIENTS]:
            patients[f"cohort {pid}"] = cohort[pid]
    rows, stage_rows, targets = [], [], {}
    with threadpool_limits(limits=1, user_api="blas"):
        for pid, data in patients.items():
            configs = [(600, None), (N_POINTS, None), (N_POINTS, 2)]
            res = {(mp, nj): run(data, mp, nj) for mp, nj in configs}
            base, big = (
                res[600, None],
                min(
                    (res[N_POINTS, None], res[N_POINTS, 2]),
                    key=lambda r: r["fit"] + r["forecast"],
                ),
            )
            targets[pid] = (big["fit"] + big["forecast"], base["msd"], big["msd"])
            for (mp, nj), r in res.items():
                rows.append(
                    [
                        pid,
                        mp if nj is None else f"{mp}, n_jobs={nj}",
                        r["n_obs"],
                        "/".join(r["kinds"]),
                        r["factor"],
                        r["joint"],
                        f"{r['fit']:.1f}",
                        f"{r['forecast']:.1f}",
                        f"{r['fit'] + r['forecast']:.1f}",
                        f"{(r['fit'] + r['forecast']) / (base['fit'] + base['forecast']):.2f}",
                        f"{r['msd']:.3f}",
                        f"{r['hausdorff']:.2f}",
                        f"{r['msd_last']:.3f}",
                        f"{r['hausdorff_last']:.2f}",
                        f"{r['load']:.1f}",
                    ]
                )
                stage_rows.append(
                    [pid, mp if nj is None else f"{mp}, n_jobs={nj}"]
                    + [
                        f"{r['stages'].get(k, 0.0):.1f}"
                        for k in (
                            "normals + pseudo-obs",
                            "hyperparameters",
                            "joint GP",
                            "scan fields",
                            "grid moments",
                            "EM",
                            "level set",
                        )
                    ]
                )
            print(
                f"{pid}: fit + forecast {big['fit'] + big['forecast']:.1f} s at "
                f"max_points={N_POINTS} (best of n_jobs=None and 2) vs "
                f"{base['fit'] + base['forecast']:.1f} s at 600"
            )
    report.table(
        [
            "patient",
            "max_points",
            "obs / scan",
            "scan field",
            "largest factor",
            "joint GP obs",
            "fit [s]",
            "forecast [s]",
            "total [s]",
            "total / 600's",
            "MSD [mm]",
            "Hausdorff [mm]",
            "last scan MSD",
            "last scan Hausdorff",
            "load",
        ],
        rows,
    )
    met = [
        pid
        for pid, (big_total, base_msd, big_msd) in targets.items()
        if big_total < 60 and big_msd <= base_msd
    ]
    report.text(
        f"Target: `max_points={N_POINTS}` fit + forecast < 60 s with a forecast at "
        "least as accurate (mean surface distance) as `max_points=600`: met on "
        f"{len(met)} of {len(targets)} patients"
        + (f" ({', '.join(met)})" if met else "")
        + ". The cost of a local field grows as the length scales shrink: more "
        "cells, each an exact GP on up to a few thousand observations."
    )
    report.text(
        "Where the time goes (seconds, fit stages and the forecast's level set):"
    )
    report.table(
        [
            "patient",
            "max_points",
            "normals",
            "hyperparameters",
            "joint GP",
            "scan fields",
            "grid moments",
            "EM",
            "level set",
        ],
        stage_rows,
    )
    report.finish()


if __name__ == "__main__":
    main()
