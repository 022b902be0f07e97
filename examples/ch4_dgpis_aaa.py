"""Chapter 4: predicting the 3-D shape of a growing AAA with DGPIS (seed Table 4.2).

A simulated 7-patient cohort with the seed's scan times (Table 4.1): maximal
diameters grow as the MASS model with patient random effects, the surface is the
real CT aorta of ``shared/data/aaa/vmtk_aorta`` deformed by a growing bulge (or a
parametric aorta when that file is absent). For each patient the last scan is
held out; the model is trained on the previous ones ("Full") or on the last
three of them ("Last-3", patients with 5 scans or more, as in the seed) and
predicts the held-out surface. The error is the Hausdorff distance (Appendix B
eq. (6)) between the predicted and the true point cloud. Two baselines the seed
argues against: "no growth" (the last training scan as the prediction) and the
spatio-temporal GP alone extrapolated to the test time (section 4.2.5).

Figures: field cross-sections over time (Fig. 4.2), predicted vs true surface
(Fig. 4.5), sampled surfaces as a confidence region (Fig. 4.6) and the growth
rate field A(x) (Fig. 4.9).
"""

import os
import time
from pathlib import Path

import numpy as np

from sklearn_predmodels.datasets import make_aaa_cohort
from sklearn_predmodels.datasets._aaa_scans import SEED_SCAN_TIMES
from sklearn_predmodels.gaussian_process import DGPISRegressor
from sklearn_predmodels.metrics import hausdorff_distance

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
CT = (
    Path(__file__).resolve().parents[1].parent
    / "shared/data/aaa/vmtk_aorta/aorta-surface.stl"
)

if QUICK:
    schedule = {pid: SEED_SCAN_TIMES[pid] for pid in ("P5", "P3")}
    settings = dict(grid_shape=20, n_subsample=150, max_points=250, max_iter=5)
    n_points, n_draws = 300, 5
else:
    schedule = dict(SEED_SCAN_TIMES)
    settings = dict(grid_shape=40, n_subsample=400, max_points=1000, max_iter=20)
    n_points, n_draws = 2000, 100

geometry = CT if CT.exists() else "parametric"
print(f"geometry: {geometry if geometry == 'parametric' else geometry.name}")
cohort = make_aaa_cohort(schedule, geometry=geometry, n_points=n_points, random_state=0)


def split(data, last_k=None):
    n = len(data.times)
    train = data.scan_index < n - 1
    test = data.points[data.scan_index == n - 1, :3]
    prev = data.points[data.scan_index == n - 2, :3]
    return data.points[train], test, prev, data.times[-1]


rows = []
fitted = {}
start = time.perf_counter()
for pid, data in cohort.items():
    X_train, test_pts, last_pts, t_test = split(data)
    row = {"pid": pid, "n_scans": len(data.times)}
    for label, last_k in (("Full", None), ("Last-3", 3)):
        if last_k is not None and len(data.times) < 5:
            row[label] = np.nan
            continue
        model = DGPISRegressor(last_k_scans=last_k, random_state=0, **settings)
        model.fit(X_train)
        pred = model.predict_point_cloud(t_test)
        row[label] = hausdorff_distance(pred, test_pts)
        if label == "Full":
            fitted[pid] = model
            hp = model.hyperparameters_
            # (sigma_f, sigma_t, sigma_1..3, sigma_eps)
            row["sigma_t_days"] = hp[1] * 365.25
            row["length_scales"] = hp[2:-1]
            # the seed's Jaccard-matched test threshold (Appendix B), for contrast
            model.set_params(test_threshold="jaccard")
            row["Jaccard"] = hausdorff_distance(
                model.predict_point_cloud(t_test), test_pts
            )
            # the GP alone extrapolated to t_test; the Jaccard rule gives it a
            # surface even where its mean has relaxed towards the prior
            gp_mean, _ = model.predict_gp_field(t_test)
            gp_pred = model.predict_point_cloud(field=gp_mean)
            row["GP"] = (
                hausdorff_distance(gp_pred, test_pts) if len(gp_pred) else np.inf
            )
            model.set_params(test_threshold="train")
            row["no growth"] = hausdorff_distance(last_pts, test_pts)
            # no growth at the same grid resolution: the last training field
            last_field, _ = model.predict_field(model.scan_times_[-1])
            row["last field"] = hausdorff_distance(
                model.predict_point_cloud(field=last_field), test_pts
            )
            row["D_last_mm"] = data.max_diameters[-1]
    rows.append(row)
    print(
        f"{pid}: {row['n_scans']} scans, Hausdorff Full {row['Full']:.2f} mm, "
        f"Last-3 {row['Last-3']:.2f} mm, Jaccard {row['Jaccard']:.2f} mm, "
        f"GP {row['GP']:.2f} mm, last field {row['last field']:.2f} mm, "
        f"no growth {row['no growth']:.2f} mm"
    )
elapsed = time.perf_counter() - start

print("\nTable 4.2 (simulated cohort; seed: 10.30 +- 3.64 mm over 7 patients)")
print(
    f"{'ID':4s} {'scans':>5s} {'sigma_t (days)':>14s} {'sigma_1..3 (mm)':>24s} "
    f"{'Full':>7s} {'Last-3':>7s} {'Jaccard':>7s} {'GP':>7s} {'lastfld':>7s} "
    f"{'no grow':>8s}"
)
for r in rows:
    ls = ", ".join(f"{v:.2f}" for v in r["length_scales"])
    print(
        f"{r['pid']:4s} {r['n_scans']:5d} {r['sigma_t_days']:14.1f} {ls:>24s} "
        f"{r['Full']:7.2f} {r['Last-3']:7.2f} {r['Jaccard']:7.2f} {r['GP']:7.2f} "
        f"{r['last field']:7.2f} {r['no growth']:8.2f}"
    )
full = np.array([r["Full"] for r in rows])
last3 = np.array([r["Last-3"] for r in rows])
gp = np.array([r["GP"] for r in rows])
nog = np.array([r["no growth"] for r in rows])
print(
    f"Full:      mean {full.mean():.2f} mm, std {full.std(ddof=1) if len(full) > 1 else 0:.2f} mm"
)
if np.any(np.isfinite(last3)):
    print(
        f"Last-3:    mean {np.nanmean(last3):.2f} mm over {np.sum(np.isfinite(last3))} patients"
    )
print(
    f"Jaccard:   mean {np.mean([r['Jaccard'] for r in rows]):.2f} mm (seed's test threshold)"
)
print(f"GP alone:  mean {np.mean(gp):.2f} mm")
lastf = np.array([r["last field"] for r in rows])
print(f"last field (no growth, same grid): mean {lastf.mean():.2f} mm")
print(f"no growth (last scan's points): mean {nog.mean():.2f} mm")
print(
    f"DGPIS beats no-growth (points) for {np.sum(full < nog)}/{len(rows)} patients, "
    f"no-growth on the same grid for {np.sum(full < lastf)}/{len(rows)}, and the "
    f"GP extrapolation for {np.sum(full < gp)}/{len(rows)}."
)
for name, base in (
    ("no growth (points)", nog),
    ("no growth (grid)", lastf),
    ("GP", gp),
):
    verdict = "holds" if full.mean() < base.mean() else "does NOT hold"
    print(f"claim 'DGPIS beats {name} on average': {verdict}")
print(f"fit + predict time: {elapsed:.1f} s for {len(rows)} patients")

# uncertainty (4.4.2): the predictive variance grows with the horizon, the GP's does not
pid0 = rows[0]["pid"]
model = fitted[pid0]
t_last = model.scan_times_[-1]
for h in (0.5, 1.0, 2.0):
    v_dyn = model.predict_field(t_last + h)[1].mean()
    v_gp = model.predict_gp_field(t_last + h)[1].mean()
    print(f"{pid0}: horizon {h:.1f} y: mean variance DGPIS {v_dyn:.4f}, GP {v_gp:.4f}")

try:
    import matplotlib.pyplot as plt
except ImportError:  # pragma: no cover
    plt = None
if plt is not None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    data = cohort[pid0]
    axis = int(np.argmax(model._extent))
    mid = model._shape[axis] // 2
    # Fig. 4.2: cross-sections of the field over time
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.4))
    for ax, t in zip(
        axes, (model.scan_times_[0], model.scan_times_[-1], data.times[-1])
    ):
        mean, _ = model.predict_field(t)
        im = ax.imshow(np.take(mean, mid, axis=axis).T, origin="lower", cmap="viridis")
        ax.contour(np.take(mean, mid, axis=axis).T, [model.threshold_], colors="w")
        ax.set_title(f"t = {t:.2f} y")
    fig.colorbar(im, ax=axes.tolist())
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
