"""Real data for chapter 5: aneurysm growth forecasts on the Chichester screening trial.
=====================================================================================

Section 5.5.1 of the dissertation uses a mixed-effects growth curve as the
baseline model of aneurysm growth. As a forecaster it loses to the last value: a population curve
in time since the first scan cannot say how fast a given aneurysm grows next.
Here each patient's **last scan is forecast from the earlier ones**, patients
split by 5-fold GroupKFold (no patient in both the training and the test folds),
on two cohorts of :func:`~sklearn_predmodels.datasets.load_aneurysm_screening`:

* the 113 patients with at least three scans of 30 mm or more (788 scans);
* the whole trial: 606 men with at least three recorded scans (the artificial
  first row at age 60 and the 10 missing diameters removed), time = age.

Forecasters:

* the last value ``d_{j-1}`` (persistence);
* a ridge regression on the last value, the interval and the slope of the
  patient's history (a strong simple baseline);
* :class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth`: the
  dissertation's quadratic population curve with random intercept and slope
  (ML), the patient's random effects from the earlier scans;
* :class:`~sklearn_predmodels.linear_model.NextScanMixedEffects`: the next
  diameter given the last one(s), the interval and the patient's random growth
  rate (which depends on the current diameter), fitted by ML on consecutive
  scans;
* the MASS growth model with its published parameters (no fitting), the same
  conditional forecast on the log scale.

For the mixed models the script prints the 90% predictive-interval coverage and
the Brier score of the probability that the next scan exceeds 55 mm (the repair
threshold), against a logistic regression on the last value, and draws a
reliability (calibration) plot. It also fits the MASS model form to the
Chichester subset and checks
:func:`~sklearn_predmodels.metrics.maximum_diameter_curve` against vmtk on the
real aorta.
"""

import json
import os
import time
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression, Ridge
from sklearn.model_selection import GroupKFold

from sklearn_predmodels.datasets import load_aneurysm_screening, load_vmtk_aorta
from sklearn_predmodels.linear_model import MixedEffectsGrowth, NextScanMixedEffects
from sklearn_predmodels.linear_model._mixed_model import conditional_random_effects
from sklearn_predmodels.metrics import maximum_diameter_curve

# quick mode (SKLEARN_PREDMODELS_QUICK=1) runs the same steps as the full mode
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
# the real data folder: SKLEARN_PREDMODELS_DATA, else ../shared/data beside the checkout
DATA = (
    Path(
        os.environ.get("SKLEARN_PREDMODELS_DATA")
        or Path(__file__).resolve().parents[2] / "shared" / "data"
    )
    / "aaa"
)
N_SPLITS = 5
# the two mixed models, by the key of their forecasts in cross_validate's output
MIXED_MODELS = {"curve": MixedEffectsGrowth, "conditional": NextScanMixedEffects}
THRESHOLD = 55.0  # mm, the repair threshold
Z90 = 1.6448536269514722  # 90% central normal interval: mean +- Z90 sd


def cohorts(data):
    """``{name: (patient, t, d)}``, patients with at least 3 scans, sorted by time."""
    full = data.full
    keep = ~full.artificial
    out = {
        ">= 30 mm subset": (data.patient, data.t, data.diameter),
        "whole trial": (full.patient[keep], full.age[keep], full.target[keep]),
    }
    for name, (patient, t, d) in out.items():
        labels, counts = np.unique(patient, return_counts=True)
        rows = np.isin(patient, labels[counts >= 3])
        out[name] = (patient[rows].astype(np.float64), t[rows], d[rows])
    return out


def history_slope(t, d):
    """Least-squares slope of each history (0 for a single scan)."""
    return np.polyfit(t, d, 1)[0] if len(t) > 1 else 0.0


def ridge_rows(patient, t, d, mask):
    """``[last value, interval, history slope]`` of every scan with >= 2 earlier ones."""
    X, y = [], []
    for p in np.unique(patient[mask]):
        idx = np.flatnonzero(patient == p)
        for k in range(2, len(idx)):
            h = idx[:k]
            X.append([d[h[-1]], t[idx[k]] - t[h[-1]], history_slope(t[h], d[h])])
            y.append(d[idx[k]])
    return np.array(X), np.array(y)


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
    return 10.0 * np.exp(log_d)  # median of the log-normal forecast, in mm


def cross_validate(patient, t, d, mass):
    """Forecast every patient's last scan from the earlier ones (GroupKFold)."""
    X = np.column_stack([patient, t])
    is_last = np.r_[patient[1:] != patient[:-1], True]
    before_last = np.r_[is_last[1:], False]
    position = np.cumsum(is_last) - 1
    n = int(is_last.sum())
    out = {key: np.zeros(n) for key in ("truth", "last", "ridge", "mass", "logit")}
    for key in MIXED_MODELS:
        for suffix in ("", "_sd", "_p"):
            out[key + suffix] = np.zeros(n)
    labels = np.unique(patient)
    for train, test in GroupKFold(n_splits=N_SPLITS).split(labels, groups=labels):
        tr, te = np.isin(patient, labels[train]), np.isin(patient, labels[test])
        hist, new = te & ~is_last, te & is_last
        k = position[new]
        out["truth"][k], out["last"][k] = d[new], d[te & before_last]
        for key, model_class in MIXED_MODELS.items():
            model = model_class().fit(X[tr], d[tr])
            out[key][k], out[key + "_sd"][k] = model.forecast(
                X[hist], d[hist], X[new], return_std=True
            )
            out[key + "_p"][k] = model.forecast_exceedance(
                X[hist], d[hist], X[new], THRESHOLD
            )
        Xr, yr = ridge_rows(patient, t, d, tr)
        ridge = Ridge(alpha=1.0).fit(Xr, yr)
        feats = [
            [
                d[h][-1],
                t[j] - t[h][-1],
                history_slope(t[h], d[h]),
            ]
            for j, h in (
                (j, np.flatnonzero(hist & (patient == patient[j])))
                for j in np.flatnonzero(new)
            )
        ]
        out["ridge"][k] = ridge.predict(np.array(feats))
        # baseline probability: logistic regression on the last value alone
        nxt = tr & np.r_[False, patient[1:] == patient[:-1]]
        prev = np.r_[nxt[1:], False]
        logit = LogisticRegression().fit(d[prev][:, None], d[nxt] > THRESHOLD)
        out["logit"][k] = logit.predict_proba(out["last"][k][:, None])[:, 1]
        # MASS with its published parameters, time since each patient's first scan
        t0 = {p: t[patient == p][0] for p in labels[test]}
        rel = t - np.array([t0.get(p, 0.0) for p in patient])
        group = np.searchsorted(labels[test], patient[hist])
        out["mass"][k] = mass_forecast(
            mass, rel[hist], d[hist], group, len(test), rel[new]
        )
    return out


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def reliability(p, outcome, n_bins=5):
    """Mean predicted probability and observed frequency per probability bin."""
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(p, edges) - 1, 0, n_bins - 1)
    rows = []
    for b in range(n_bins):
        sel = which == b
        if sel.any():
            rows.append((p[sel].mean(), outcome[sel].mean(), int(sel.sum())))
    return np.array(rows)


def report(name, out):
    truth = out["truth"]
    last = rmse(out["last"], truth)
    print(
        f"\n{name}: {len(truth)} patients, each one's last scan from the earlier ones"
    )
    print(f"  {'forecaster':<44} {'RMSE mm':>8} {'vs last':>8}")
    labels = {
        "last": "last value",
        "ridge": "ridge (last, interval, history slope)",
        "mass": "MASS, published parameters (no fit)",
        "curve": "MixedEffectsGrowth (dissertation)",
        "conditional": "NextScanMixedEffects",
    }
    scores = {}
    for key, label in labels.items():
        scores[key] = rmse(out[key], truth)
        print(
            f"  {label:<44} {scores[key]:8.3f} {100 * (scores[key] / last - 1):+7.1f}%"
        )
    exceeds = truth > THRESHOLD
    brier_logit = float(np.mean((out["logit"] - exceeds) ** 2))
    print(
        f"  {'':<44} {'cover90':>8} {'Brier55':>8}   (logistic on last value: "
        f"Brier {brier_logit:.4f}; {int(exceeds.sum())} scans > {THRESHOLD:g} mm)"
    )
    for key in ("curve", "conditional"):
        cover = float(np.mean(np.abs(truth - out[key]) <= Z90 * out[key + "_sd"]))
        brier = float(np.mean((out[key + "_p"] - exceeds) ** 2))
        scores[key + "_coverage"], scores[key + "_brier"] = cover, brier
        print(f"  {labels[key]:<44} {cover:8.3f} {brier:8.4f}")
    scores["logit_brier"] = brier_logit
    gain = 1 - scores["conditional"] / last
    ok = (
        gain >= 0.05
        and 0.85 <= scores["conditional_coverage"] <= 0.95
        and scores["conditional_brier"] < brier_logit
    )
    print(
        f"  NextScanMixedEffects: {100 * gain:.1f}% below the last value, 90% coverage "
        f"{scores['conditional_coverage']:.3f}, Brier {scores['conditional_brier']:.4f} "
        f"vs {brier_logit:.4f}: targets (>= 5%, [0.85, 0.95], below) "
        + ("met" if ok else "NOT met")
    )
    return scores


def fitted_models(data, mass):
    """Fit the three models to all 113 patients, print them; the population curve."""
    # the population quadratic (REFERENCE.md gives the published fit)
    d = data.diameter
    full = MixedEffectsGrowth().fit(data.data, d)
    a0, a1, a2 = full.fixed_effects_
    print(
        f"\nQuadratic mixed model, all 113 patients: D = {a0:.2f} + {a1:.3f} t + "
        f"{a2:.3f} t^2 mm, residual SD {np.sqrt(full.scale_):.2f} mm, "
        f"log L {full.log_likelihood_:.2f}, AIC {full.aic_:.1f}"
    )
    nxt = NextScanMixedEffects().fit(data.data, d)
    g = nxt.fixed_effects_[2:5]
    print(
        "Next-scan model, all 113 patients: growth rate "
        f"{g[0]:.2f} + {g[1]:.3f} x + {g[2]:.4f} x^2 mm/yr at x = d - "
        f"{nxt.last_value_centre_:.1f} mm, random rate SD "
        f"{np.sqrt(nxt.random_effects_cov_[0, 0]):.2f} mm/yr, residual SD "
        f"{np.sqrt(nxt.scale_):.2f} mm"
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
    return a0, a1, a2


def compare_with_vmtk(aorta):
    """maximum_diameter_curve on the real aorta against vmtk's diameters."""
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
    return mdc, mdc_s


def draw_figures(results, data, population, aorta, mdc, mdc_s):
    """Reliability plots of both cohorts; growth curves and the aorta's MDC."""
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        return
    a0, a1, a2 = population
    d = data.diameter
    FIGURES.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (name, (out, _)) in zip(axes, results.items()):
        exceeds = (out["truth"] > THRESHOLD).astype(float)
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls=":", label="perfect")
        for key, label, style in (
            ("conditional_p", "NextScanMixedEffects", "o-"),
            ("curve_p", "MixedEffectsGrowth (dissertation)", "s--"),
            ("logit", "logistic on last value", "^-."),
        ):
            rel = reliability(out[key], exceeds)
            ax.plot(rel[:, 0], rel[:, 1], style, ms=5, label=label)
        ax.set(
            xlabel=f"predicted P(next scan > {THRESHOLD:g} mm)",
            ylabel="observed frequency",
            title=f"{name} ({len(exceeds)} patients)",
            xlim=(0, 1),
            ylim=(0, 1),
        )
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(FIGURES / "ch5_screening_reliability.png", dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    patient, t = data.patient, data.t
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
    print(
        f"\nfigures: {FIGURES / 'ch5_screening_reliability.png'} and "
        f"{FIGURES / 'ch5_screening_real_data.png'}"
    )


def main():
    start = time.perf_counter()
    data = load_aneurysm_screening(DATA / "msm_aneur")
    mass = json.loads((DATA / "growth_parameters.json").read_text())[
        "mass_log_linear_growth_men"
    ]
    print(
        f"Chichester trial: {len(np.unique(data.full.patient))} men, "
        f"{len(data.full.target)} recorded diameters "
        f"({data.full.n_missing_diameter} missing ones, coded 0, dropped by the loader)"
    )
    results = {}
    for name, (patient, t, d) in cohorts(data).items():
        out = cross_validate(patient, t, d, mass)
        results[name] = (out, report(name, out))

    population = fitted_models(data, mass)
    aorta = load_vmtk_aorta(DATA / "vmtk_aorta")
    mdc, mdc_s = compare_with_vmtk(aorta)
    draw_figures(results, data, population, aorta, mdc, mdc_s)
    print(f"\ntotal time {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
