"""Real data for chapter 5: aneurysm growth forecasts on the Chichester screening trial.

Seed section 5.5 compares a mixed-effects growth model (5.5.1) with a Gaussian
process scale model on real maximum diameters. Here, on the 113 Chichester
patients with at least three scans of 30 mm or more (788 ultrasound scans), each
patient's next maximum diameter is forecast from the earlier scans with

* MixedEffectsGrowth (quadratic fixed effects, random intercept and slope, ML),
  its patient's random effects estimated from that patient's earlier scans only;
* the GP scale model: sklearn's GaussianProcessRegressor on
  ``[d_{j-3}, d_{j-2}, d_{j-1}, t_j - t_{j-1}]`` (the seed's three last maxima,
  plus the gap to the forecast scan, which varies here), predicting the increment
  ``d_j - d_{j-1}``;
* the MASS growth model with its published parameters (no fitting), the same
  conditional forecast on the log scale;
* the last value ``d_{j-1}`` as a baseline.

Patients are split by GroupKFold: no patient is in both the training and the
test folds. Every scan with at least three earlier scans is forecast. The script
also fits the MASS model form (log-linear, random intercept and slope) to the
Chichester data and prints it beside the published MASS parameters, and checks
:func:`~sklearn_predmodels.metrics.maximum_diameter_curve` against vmtk on the
real aorta.
"""

import json
import os
import time
from pathlib import Path

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.model_selection import GroupKFold

from sklearn_predmodels.datasets import load_aneurysm_screening, load_vmtk_aorta
from sklearn_predmodels.linear_model import MixedEffectsGrowth
from sklearn_predmodels.linear_model._mixed_effects import conditional_random_effects
from sklearn_predmodels.metrics import maximum_diameter_curve

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "aaa"
N_SPLITS = 5
N_LAGS = (
    3  # forecasts need this many earlier scans (the seed's [f_{t-2}, f_{t-1}, f_t])
)


def forecast_rows(patient, t, d):
    """Indices of the scans to forecast: those with >= N_LAGS earlier scans."""
    rows = []
    for p in np.unique(patient):
        idx = np.flatnonzero(patient == p)
        rows.extend(idx[N_LAGS:])
    return np.array(rows)


def history(patient, rows, pseudo_offset=0):
    """Earlier scans of each forecast row, each history as its own pseudo-group."""
    hist_index, hist_group = [], []
    for k, j in enumerate(rows):
        earlier = np.flatnonzero(
            (patient == patient[j]) & (np.arange(len(patient)) < j)
        )
        hist_index.extend(earlier)
        hist_group.extend([pseudo_offset + k] * len(earlier))
    return np.array(hist_index), np.array(hist_group, dtype=np.float64)


def gp_features(patient, t, d, rows):
    """``[d_{j-3}, d_{j-2}, d_{j-1}, t_j - t_{j-1}]`` and the increment target."""
    lags = np.column_stack([d[rows - k] for k in range(N_LAGS, 0, -1)])
    gap = t[rows] - t[rows - 1]
    return np.column_stack([lags, gap]), d[rows] - d[rows - 1]


def mass_forecast(mass, t_hist, d_hist, group, n_groups, t_new):
    """MASS model, published parameters: log(D_cm) = b0 + B0 + (b1 + B1) t + e."""
    s0, s1, rho = mass["sigma0"], mass["sigma1"], mass["rho"]
    cov = np.array([[s0**2, rho * s0 * s1], [rho * s0 * s1, s1**2]])[None]
    Z = np.column_stack([np.ones_like(t_hist), t_hist])
    resid = np.log(d_hist / 10.0) - (mass["beta0"] + mass["beta1_per_year"] * t_hist)
    b = conditional_random_effects(
        Z, resid[:, None], group, n_groups, cov, np.array([mass["sigmaW"] ** 2])
    )[0]
    log_d = mass["beta0"] + b[:, 0] + (mass["beta1_per_year"] + b[:, 1]) * t_new
    # median of the log-normal forecast, in mm
    return 10.0 * np.exp(log_d)


def main():
    start = time.perf_counter()
    data = load_aneurysm_screening(DATA / "msm_aneur")
    mass = json.loads((DATA / "growth_parameters.json").read_text())[
        "mass_log_linear_growth_men"
    ]
    patient, t, d = data.patient, data.t, data.diameter
    rows = forecast_rows(patient, t, d)
    print(
        f"Chichester subset: {len(np.unique(patient))} patients, {len(d)} scans; "
        f"{len(rows)} scans forecast from >= {N_LAGS} earlier scans"
    )

    preds = {name: np.zeros(len(rows)) for name in ("last", "mixed", "gp", "mass")}
    splitter = GroupKFold(n_splits=N_SPLITS)
    for fold, (train_idx, test_idx) in enumerate(
        splitter.split(rows, groups=patient[rows])
    ):
        test_rows = rows[test_idx]
        train_patients = np.unique(patient[rows[train_idx]])
        train_scans = np.isin(patient, train_patients)

        # mixed effects: fit on the training patients' scans, forecast from history
        me = MixedEffectsGrowth().fit(data.data[train_scans], d[train_scans])
        hist_index, hist_group = history(patient, test_rows, pseudo_offset=1e6)
        X_hist = np.column_stack([hist_group, t[hist_index]])
        X_new = np.column_stack([1e6 + np.arange(len(test_rows)), t[test_rows]])
        preds["mixed"][test_idx] = me.forecast(X_hist, d[hist_index], X_new)

        # GP scale model on the last three maxima and the time gap
        train_rows = rows[train_idx]
        if QUICK:  # a subset keeps the quick run short
            keep = np.random.default_rng(fold).permutation(len(train_rows))[:100]
            train_rows = train_rows[np.sort(keep)]
        Xg, yg = gp_features(patient, t, d, train_rows)
        kernel = (
            ConstantKernel() * RBF(np.ones(Xg.shape[1]), (1e-2, 1e3)) + WhiteKernel()
        )
        gp = GaussianProcessRegressor(
            kernel,
            normalize_y=True,
            n_restarts_optimizer=0 if QUICK else 3,
            random_state=fold,
        ).fit(Xg, yg)
        Xt, _ = gp_features(patient, t, d, test_rows)
        preds["gp"][test_idx] = d[test_rows - 1] + gp.predict(Xt)

        # MASS, published parameters; last value
        group = (hist_group - 1e6).astype(int)
        preds["mass"][test_idx] = mass_forecast(
            mass, t[hist_index], d[hist_index], group, len(test_rows), t[test_rows]
        )
        preds["last"][test_idx] = d[test_rows - 1]

    truth = d[rows]
    names = {
        "last": "last value d_{j-1}",
        "mixed": "MixedEffectsGrowth (ML, quad.)",
        "gp": "GP scale model",
        "mass": "MASS (published, no fit)",
    }
    print(f"\nNext-scan forecast error, {N_SPLITS}-fold patient-split CV (mm):")
    print(f"  {'model':<32} {'RMSE':>6} {'MAE':>6}")
    rmse = {}
    for key, label in names.items():
        err = preds[key] - truth
        rmse[key] = float(np.sqrt(np.mean(err**2)))
        print(f"  {label:<32} {rmse[key]:6.2f} {np.mean(np.abs(err)):6.2f}")
    gain = 100 * (1 - rmse["mixed"] / rmse["last"])
    print(f"  mixed effects vs last value: {gain:+.1f}% RMSE")
    print(
        "  seed's claim that the mixed-effects model is a strong growth baseline: "
        + ("holds" if rmse["mixed"] < rmse["last"] else "does not hold")
        + f" here (mixed {rmse['mixed']:.2f} mm vs last value {rmse['last']:.2f} mm, "
        f"GP {rmse['gp']:.2f} mm)"
    )

    # the population quadratic (REFERENCE: 38.65 + 1.955 t + 0.160 t^2, SD 3.2)
    full = MixedEffectsGrowth().fit(data.data, d)
    a0, a1, a2 = full.fixed_effects_
    print(
        f"\nQuadratic mixed model, all 113 patients: D = {a0:.2f} + {a1:.3f} t + "
        f"{a2:.3f} t^2 mm, residual SD {np.sqrt(full.scale_):.2f} mm, "
        f"log L {full.log_likelihood_:.2f}, AIC {full.aic_:.1f}"
    )
    # the MASS model form fitted to Chichester
    log_model = MixedEffectsGrowth(degree=1, random_effects="intercept+slope").fit(
        data.data, np.log(d / 10.0)
    )
    cov = log_model.random_effects_cov_
    s0, s1 = np.sqrt(np.diag(cov))
    print("MASS log-linear model, published vs fitted to Chichester:")
    fitted = {
        "beta0": log_model.fixed_effects_[0],
        "beta1_per_year": log_model.fixed_effects_[1],
        "sigma0": s0,
        "sigma1": s1,
        "rho": cov[0, 1] / (s0 * s1),
        "sigmaW": np.sqrt(log_model.scale_),
    }
    for key, value in fitted.items():
        print(f"  {key:<15} MASS {mass[key]:9.5f}   Chichester {value:9.5f}")
    print(
        f"  population growth: MASS {100 * np.expm1(mass['beta1_per_year']):.1f}%/yr, "
        f"Chichester {100 * np.expm1(fitted['beta1_per_year']):.1f}%/yr (these "
        "patients are followed from their first scan of >= 30 mm)"
    )

    # maximum diameter curve on the real aorta against vmtk
    aorta = load_vmtk_aorta(DATA / "vmtk_aorta")
    branch = aorta.centerline.branches[0]
    ends = aorta.centerline.points[branch[[0, -1]]]
    mdc, _, mdc_s = maximum_diameter_curve(
        aorta.mesh, source=ends[0], target=ends[1], return_centerline=True
    )
    err = np.abs(mdc - aorta.diameter[0])
    print(
        "\nmaximum_diameter_curve vs vmtk, aorta main branch (221 samples): median "
        f"|error| {np.median(err):.2f} mm, 90th percentile {np.percentile(err, 90):.2f} "
        f"mm, max {err.max():.2f} mm (target: median <= 1 mm: "
        + ("met" if np.median(err) <= 1.0 else "NOT met")
        + ")"
    )

    try:
        import matplotlib.pyplot as plt
    except ImportError:
        plt = None
    if plt is not None:
        FIGURES.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for p in np.unique(patient)[:8]:
            sel = patient == p
            axes[0].plot(t[sel], d[sel], "o-", ms=3, lw=1)
        tt = np.linspace(0, t.max(), 50)
        axes[0].plot(tt, a0 + a1 * tt + a2 * tt**2, "k--", lw=2, label="population")
        axes[0].set(xlabel="years since first scan >= 30 mm", ylabel="diameter (mm)")
        axes[0].legend()
        axes[1].plot(aorta.s[0], aorta.diameter[0], "k", label="vmtk")
        axes[1].plot(mdc_s, mdc, "b--", label="maximum_diameter_curve")
        axes[1].set(xlabel="arclength (mm)", ylabel="MIS diameter (mm)")
        axes[1].legend()
        fig.tight_layout()
        fig.savefig(FIGURES / "ch5_screening_real_data.png", dpi=100)
        plt.close(fig)
    print(f"\ntotal time {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
