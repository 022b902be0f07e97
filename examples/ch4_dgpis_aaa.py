"""Chapter 4: forecasting the 3-D shape of a growing AAA with DGPIS (dissertation Table 4.2).
==========================================================================================

A simulated 7-patient cohort with the dissertation's scan times (Table 4.1): a
parametric infrarenal aorta (trunk, fusiform bulge, iliac bifurcation, capped)
whose maximal diameter grows as the MASS model with patient random effects.
For each patient the last scan is held out and forecast from the previous
ones; :func:`~sklearn_predmodels.gaussian_process.evaluate_surface_forecast`
scores the forecast beside reusing the last scan, the same model with
``A = 0`` and the spatio-temporal GP alone extrapolated (section 4.2.5):
mean surface distance, Hausdorff distance (Appendix B eq. (6)) and the error
of the maximum diameter (largest inscribed-sphere diameter along the
centerline, :func:`~sklearn_predmodels.metrics.maximum_diameter_curve`, on the
true meshes and on ``predict_mesh``). Two cohorts: MASS growth (realistic:
the bulge radius grows 0.15-3 mm over the last gap) and fast growth (the last
four scans, the growth rate scaled so the bulge radius grows 3.5 mm over the
last gap). First, the sampling floor: with the target scan among the training
scans, the surface beside a fresh sample of the true surface, per patient.
Fitted sigma_t is printed in days as in Table 4.2, with any hyperparameter
that ended at a bound.

Figures: field cross-sections over time (Fig. 4.2), predicted vs true surface
(Fig. 4.5), sampled surfaces as a confidence region (Fig. 4.6) and the growth
rate field A(x) (Fig. 4.9).
"""

import os
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh
from sklearn.exceptions import ConvergenceWarning
from threadpoolctl import threadpool_limits

from sklearn_predmodels.datasets import make_aaa_cohort
from sklearn_predmodels.datasets._aaa_scans import (
    PATIENT_SCAN_TIMES,
    fast_growth_scales,
)
from sklearn_predmodels.gaussian_process import (
    DGPISRegressor,
    evaluate_surface_forecast,
)
from sklearn_predmodels.metrics import hausdorff_distance, mean_surface_distance

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
# small dense factorisations: one BLAS thread (two oversubscribe a shared machine)
threadpool_limits(limits=1, user_api="blas")

if QUICK:
    # two patients at the full number of points on a 24^3 grid (about a minute)
    pids = ("P5", "P7")
    settings = dict(grid_shape=24, subsample=300, max_points=400, max_iter=10)
    floor_points = 1000
    n_points, n_draws = 2000, 20
else:
    pids = tuple(PATIENT_SCAN_TIMES)
    settings = dict(grid_shape=40, subsample=400, max_points=600, max_iter=20)
    # the floor at the default max_points: with 600 of 2,000 points a flat
    # cap holds too few points and its level set domes beyond it (user guide)
    floor_points = 1000
    n_points, n_draws = 2000, 100


def fit(train, **overrides):
    """Fit with the example's settings; the names of parameters at a bound."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = DGPISRegressor(random_state=0, **{**settings, **overrides}).fit(train)
    at_bound = sorted(
        {
            str(w.message).split()[4]
            for w in caught
            if issubclass(w.category, ConvergenceWarning)
        }
    )
    return model, at_bound


def sampling_floor(cohort):
    """Target scan in training: the surface beside a fresh sample of the truth."""
    print(
        f"\nsampling floor ({n_points} points per scan, the last scan in training, "
        f"max_points={floor_points}; ratio = DGPIS / fresh sample, target <= 1.15)"
    )
    print(
        f"{'patient':8s} {'mean dist':>9s} {'fresh':>6s} {'ratio':>6s} "
        f"{'Hausdorff':>9s} {'fresh':>6s} {'ratio':>6s}"
    )
    ratios = []
    for pid, data in cohort.items():
        n = len(data.times)
        test = data.points[data.scan_index == n - 1, :3]
        model, _ = fit(data.points, max_points=floor_points)
        pred = model.predict_point_cloud(data.times[-1])
        fresh, _ = trimesh.sample.sample_surface(data.meshes[-1], n_points, seed=1)
        fresh = fresh + 0.5 * np.random.default_rng(1).standard_normal(fresh.shape)
        m, mf = mean_surface_distance(pred, test), mean_surface_distance(fresh, test)
        h, hf = hausdorff_distance(pred, test), hausdorff_distance(fresh, test)
        ratios.append((m / mf, h / hf))
        print(
            f"{pid:8s} {m:9.3f} {mf:6.3f} {m / mf:6.3f} {h:9.2f} {hf:6.2f} {h / hf:6.3f}",
            flush=True,
        )
    worst = np.max(ratios, axis=0)
    print(
        f"worst ratio: mean distance {worst[0]:.3f}, Hausdorff {worst[1]:.3f}; "
        f"claim 'within 1.15x of the floor on every patient': "
        f"{'holds' if worst.max() <= 1.15 else 'does NOT hold'}"
    )


def run_cohort(label, schedule, growth_scale):
    cohort = make_aaa_cohort(
        schedule, n_points=n_points, growth_scale=growth_scale, random_state=0
    )
    rows, models = [], {}
    for pid, data in cohort.items():
        start = time.perf_counter()
        n = len(data.times)
        train = data.points[data.scan_index < n - 1]
        test = data.points[data.scan_index == n - 1, :3]
        last = data.points[data.scan_index == n - 2, :3]
        model, at_bound = fit(train)
        scores = evaluate_surface_forecast(
            model,
            data.times[-1],
            test,
            last,
            true_mesh=data.meshes[-1],
            last_mesh=data.meshes[-2],
        )
        row = {
            "pid": pid,
            "growth_mm": (data.max_diameters[-1] - data.max_diameters[-2]) / 2,
            "hyperparameters": model.hyperparameters_,
            "at_bound": at_bound,
            "seconds": time.perf_counter() - start,
            **scores,
        }
        rows.append(row)
        models[pid] = (model, data)
        dg, ls = scores["dgpis"], scores["last_scan"]
        print(
            f"{label} {pid}: bulge +{row['growth_mm']:.2f} mm; mean surface distance "
            f"DGPIS {dg['mean_distance']:.3f} mm, last scan {ls['mean_distance']:.3f}, "
            f"A=0 {scores['zero_growth']['mean_distance']:.3f}, ST-GP "
            f"{scores['st_gp']['mean_distance']:.3f}; Hausdorff DGPIS "
            f"{dg['hausdorff']:.2f}, last {ls['hausdorff']:.2f}; max diameter true "
            f"{scores['true_max_diameter']:.1f}, DGPIS {dg['max_diameter']:.1f}, last "
            f"{ls['max_diameter']:.1f} mm; coverage {dg['coverage']:.3f}; "
            f"{row['seconds']:.0f} s",
            flush=True,
        )
    return rows, models


def summary(label, rows):
    def col(method, metric):
        return np.array([r[method][metric] for r in rows])

    ids = " ".join(f"{r['pid']:>6s}" for r in rows)
    print(f"\n{label}: {'':32s} {ids}   mean")
    lines = [
        ("mean surface distance, DGPIS", "dgpis", "mean_distance", 3),
        ("mean surface distance, last", "last_scan", "mean_distance", 3),
        ("mean surface distance, A = 0", "zero_growth", "mean_distance", 3),
        ("mean surface distance, ST-GP", "st_gp", "mean_distance", 3),
        ("Hausdorff, DGPIS", "dgpis", "hausdorff", 2),
        ("Hausdorff, last scan", "last_scan", "hausdorff", 2),
        ("max-diameter error, DGPIS", "dgpis", "max_diameter_error", 2),
        ("max-diameter error, last", "last_scan", "max_diameter_error", 2),
        ("coverage of the 95% band", "dgpis", "coverage", 3),
    ]
    for name, method, metric, digits in lines:
        v = col(method, metric)
        cells = " ".join(f"{x:6.{digits}f}" for x in v)
        print(f"{label}: {name:32s} {cells} {np.nanmean(v):6.{digits}f}")
    dg, ls = col("dgpis", "mean_distance"), col("last_scan", "mean_distance")
    hd, hl = col("dgpis", "hausdorff"), col("last_scan", "hausdorff")
    wins = int(np.sum(dg < ls))
    print(
        f"{label}: DGPIS beats the last scan on {wins}/{len(rows)} patients; cohort mean "
        f"surface distance {dg.mean():.3f} vs {ls.mean():.3f} mm "
        f"({100 * (1 - dg.mean() / ls.mean()):.1f}% lower); worst ratio "
        f"{np.max(dg / ls):.3f}; Hausdorff {hd.mean():.2f} vs {hl.mean():.2f} mm: "
        f"{'DGPIS' if hd.mean() < hl.mean() else 'the last scan'} wins "
        f"({int(np.sum(hd < hl))}/{len(rows)}); slowest patient "
        f"{max(r['seconds'] for r in rows):.0f} s"
    )
    return dg, ls, wins


def hyperparameter_table(rows):
    print("\nfitted hyperparameters (MASS cohort; sigma_t in days as in Table 4.2)")
    for r in rows:
        sf, st, *ls, sn = r["hyperparameters"]
        ls_txt = ", ".join(f"{v:.1f}" for v in ls)
        print(
            f"  {r['pid']}: sigma_f {sf:.2f}, sigma_t {st * 365.25:.0f} days, "
            f"sigma_1..3 [{ls_txt}] mm, sigma_eps {sn:.2f} mm; at a bound: "
            f"{', '.join(r['at_bound']) or 'none'}"
        )


schedule = {pid: PATIENT_SCAN_TIMES[pid] for pid in pids}
sampling_floor(make_aaa_cohort(schedule, n_points=n_points, random_state=0))
real_rows, fitted = run_cohort("MASS", schedule, 1.0)
dg, ls, _ = summary("MASS", real_rows)
holds = np.all(dg <= 1.05 * ls) and dg.mean() < ls.mean()
print(
    f"claim 'MASS growth: <= 1.05x the last scan on every patient, lower on average': "
    f"{'holds' if holds else 'does NOT hold'}"
)
hyperparameter_table(real_rows)

# fast growth: the last four scans of each patient (shifted to start at 0),
# the growth rate scaled so that the bulge radius grows 3.5 mm over the last gap
fast_schedule = {p: list(np.subtract(v[-4:], v[-4])) for p, v in schedule.items()}
fast_rows, _ = run_cohort(
    "fast", fast_schedule, fast_growth_scales(fast_schedule, random_state=0)
)
dg, ls, wins = summary("fast", fast_rows)
d_dg = np.mean([r["dgpis"]["max_diameter_error"] for r in fast_rows])
d_ls = np.mean([r["last_scan"]["max_diameter_error"] for r in fast_rows])
need = int(np.ceil(6 / 7 * len(fast_rows)))
holds = wins >= need and dg.mean() <= 0.8 * ls.mean() and d_dg < d_ls
print(
    f"claim 'fast growth: DGPIS beats the last scan on >= {need}/{len(fast_rows)}, "
    f"mean distance >= 20% lower, max-diameter error lower': "
    f"{'holds' if holds else 'does NOT hold'}"
)

# uncertainty (4.4.2): the predictive variance grows with the horizon, the GP's does not
pid0 = real_rows[0]["pid"]
model, data = fitted[pid0]
t_last = model.scan_times_[-1]
for h in (0.5, 1.0, 2.0):
    v_dyn = np.mean(model.predict_field(t_last + h, return_std=True)[1] ** 2)
    print(f"{pid0}: horizon {h:.1f} y: mean variance DGPIS {v_dyn:.4f}")
v_gp = np.mean(model.predict_gp_field(t_last + 2.0, return_std=True)[1] ** 2)
print(f"{pid0}: horizon 2.0 y: mean variance of the GP alone {v_gp:.4f} (bounded)")

try:
    import matplotlib.pyplot as plt

    from sklearn_predmodels.plotting import SurfaceSectionDisplay
except ImportError:  # pragma: no cover
    plt = None
if plt is not None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    axis = int(np.argmax([np.ptp(g) for g in model.grid_]))  # the long axis
    mid = len(model.grid_[axis]) // 2
    true_last = data.points[data.scan_index == len(data.times) - 1, :3]
    # Fig. 4.2: cross-sections of the field over time, with the +-2 sd band and,
    # at the predicted time, the true points of that scan
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
    for ax, t in zip(
        axes, (model.scan_times_[0], model.scan_times_[-1], data.times[-1])
    ):
        SurfaceSectionDisplay.from_estimator(
            model,
            t,
            slice_axis=axis,
            slice_value=float(model.grid_[axis][mid]),
            points=true_last if t == data.times[-1] else None,
            ax=ax,
        )
    fig.savefig(FIGURES / "ch4_field_sections.png", dpi=80)
    plt.close(fig)
    # Fig. 4.5: predicted vs true point cloud
    pred = model.predict_point_cloud(data.times[-1])
    true = data.points[data.scan_index == len(data.times) - 1, :3]
    other = [r for r in range(3) if r != axis]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.scatter(true[:, other[0]], true[:, axis], s=1, c="r", label="true")
    ax.scatter(pred[:, other[0]], pred[:, axis], s=1, c="k", label="predicted")
    ax.legend()
    fig.savefig(FIGURES / "ch4_predicted_vs_true.png", dpi=80)
    plt.close(fig)
    # Fig. 4.6: confidence region from sampled surfaces
    surfaces = model.sample_surfaces(data.times[-1], n_draws, random_state=0)
    fig, ax = plt.subplots(figsize=(5, 5))
    for s in surfaces:
        ax.scatter(s[:, other[0]], s[:, axis], s=1, c="b", alpha=0.02)
    ax.scatter(true[:, other[0]], true[:, axis], s=1, c="r")
    fig.savefig(FIGURES / "ch4_confidence_region.png", dpi=80)
    plt.close(fig)
    # Fig. 4.9: the growth-rate field A(x)
    fig, ax = plt.subplots(figsize=(5, 4))
    im = ax.imshow(
        np.take(model.growth_rate_, mid, axis=axis).T, origin="lower", cmap="RdBu"
    )
    fig.colorbar(im, ax=ax, label="A(x) per year")
    fig.savefig(FIGURES / "ch4_growth_rate.png", dpi=80)
    plt.close(fig)
    print(f"figures saved to {FIGURES}")
