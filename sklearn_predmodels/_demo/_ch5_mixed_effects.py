"""Demo: the mixed-effects growth curve (dissertation 5.5.1) and the next-scan model."""

import os
import time
from pathlib import Path

import numpy as np

# MASS log-linear growth for men (published; shared/data/aaa/growth_parameters.json):
# log(D_cm) = beta0 + b0 + (beta1 + b1) t + e
_MASS = {
    "beta0": 1.271522,
    "beta1": 0.0583881,
    "sigma0": 0.175918,
    "sigma1": 0.036214,
    "rho": 0.426014,
    "sigmaW": 0.075256,
}


def _simulate(n_patients, rng):
    s0, s1, rho = _MASS["sigma0"], _MASS["sigma1"], _MASS["rho"]
    cov = np.array([[s0**2, rho * s0 * s1], [rho * s0 * s1, s1**2]])
    b = rng.multivariate_normal(np.zeros(2), cov, size=n_patients)
    patients, times, logd = [], [], []
    for i in range(n_patients):
        t = np.cumsum(np.r_[0.0, rng.uniform(0.5, 1.5, size=rng.integers(3, 7))])
        mu = _MASS["beta0"] + b[i, 0] + (_MASS["beta1"] + b[i, 1]) * t
        patients.append(np.full(len(t), float(i)))
        times.append(t)
        logd.append(mu + rng.normal(0.0, _MASS["sigmaW"], size=len(t)))
    return np.concatenate(patients), np.concatenate(times), np.concatenate(logd)


def _rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _print_race(title, rmse):
    """One line: each forecaster's RMSE beside the last value, and the winner."""
    best = min(rmse, key=rmse.get)
    cells = ", ".join(f"{name} {value:.2f} mm" for name, value in rmse.items())
    print(f"{title}: RMSE {cells} -> {best} wins")


def _chichester_folder():
    """The Chichester data, if present (env SKLEARN_PREDMODELS_DATA or ../shared)."""
    root = os.environ.get("SKLEARN_PREDMODELS_DATA")
    candidates = [Path(root)] if root else []
    candidates.append(Path(__file__).resolve().parents[3] / "shared" / "data")
    for folder in candidates:
        if (folder / "aaa" / "msm_aneur" / "aneur.csv").is_file():
            return folder / "aaa" / "msm_aneur"
    return None


def _chichester_race():
    """Whole trial, 5-fold GroupKFold: each patient's last scan from the earlier ones."""
    from sklearn.model_selection import GroupKFold

    from ..datasets import load_aneurysm_screening
    from ..linear_model import MixedEffectsGrowth, NextScanMixedEffects

    folder = _chichester_folder()
    if folder is None:
        print("Chichester data not found (set SKLEARN_PREDMODELS_DATA): skipped")
        return {}
    full = load_aneurysm_screening(folder).full
    keep = ~full.artificial
    patient, age, d = full.patient[keep], full.age[keep], full.target[keep]
    labels, counts = np.unique(patient, return_counts=True)
    rows = np.isin(patient, labels[counts >= 3])
    patient, age, d = patient[rows].astype(float), age[rows], d[rows]
    X = np.column_stack([patient, age])
    is_last = np.r_[patient[1:] != patient[:-1], True]
    before = np.r_[is_last[1:], False]
    labels = np.unique(patient)
    models = {"next scan": NextScanMixedEffects, "curve": MixedEffectsGrowth}
    forecasts = {name: np.zeros(len(d)) for name in models}
    for _, test in GroupKFold(n_splits=5).split(labels, groups=labels):
        held = np.isin(patient, labels[test])
        hist, new = held & ~is_last, held & is_last
        for name, out in forecasts.items():
            model = models[name]().fit(X[~held], d[~held])
            out[new] = model.forecast(X[hist], d[hist], X[new])
    rmse = {
        f"mixed effects ({name})": _rmse(out[is_last], d[is_last])
        for name, out in forecasts.items()
    }
    rmse["last value"] = _rmse(d[before], d[is_last])
    _print_race(
        f"Chichester trial next scan, {len(labels)} patients (5-fold GroupKFold)",
        rmse,
    )
    return {
        "chichester_rmse_conditional_mm": rmse["mixed effects (next scan)"],
        "chichester_rmse_curve_mm": rmse["mixed effects (curve)"],
        "chichester_rmse_last_mm": rmse["last value"],
    }


def run(quick=True):
    """Fit the mixed-effects models to a MASS-simulated cohort; print the headlines.

    Returns
    -------
    results : dict
        ``beta1`` and ``sigmaW`` recovered (MASS: 0.0584, 0.0753), ``fit_s``,
        ``rmse_mixed_mm`` (MixedEffectsGrowth), ``rmse_conditional_mm``
        (NextScanMixedEffects) and ``rmse_last_mm`` of next-scan forecasts on
        held-out patients, ``sites_fit_s`` (a 221-site curve fit), and when the
        Chichester data are found ``chichester_rmse_{conditional,curve,last}_mm``
        (whole trial, 5-fold GroupKFold over patients).
    """
    from ..linear_model import MixedEffectsGrowth, NextScanMixedEffects

    rng = np.random.default_rng(0)
    n_patients = 120 if quick else 600
    patient, t, logd = _simulate(n_patients, rng)
    X = np.column_stack([patient, t])
    train = patient < 0.8 * n_patients
    start = time.perf_counter()
    model = MixedEffectsGrowth(degree=1, random_effects="intercept+slope").fit(
        X[train], logd[train]
    )
    fit_s = time.perf_counter() - start
    print(
        f"MASS-simulated cohort, {int(0.8 * n_patients)} patients, {train.sum()} scans: "
        f"growth {model.fixed_effects_[1]:.4f}/yr (MASS 0.0584), residual SD "
        f"{np.sqrt(model.scale_):.4f} (0.0753), fit {fit_s:.3f} s"
    )

    # forecast each held-out patient's last scan from the earlier ones
    test_ids = np.unique(patient[~train])
    hist, new, truth, last = [], [], [], []
    for p in test_ids:
        rows = np.flatnonzero(patient == p)
        hist.extend(rows[:-1])
        new.append(rows[-1])
        truth.append(10 * np.exp(logd[rows[-1]]))
        last.append(10 * np.exp(logd[rows[-2]]))
    truth, last = np.array(truth), np.array(last)
    forecast = 10 * np.exp(model.forecast(X[hist], logd[hist], X[new]))
    conditional = NextScanMixedEffects().fit(X[train], logd[train])
    forecast_c = 10 * np.exp(conditional.forecast(X[hist], logd[hist], X[new]))
    rmse_mixed = _rmse(forecast, truth)
    rmse_conditional = _rmse(forecast_c, truth)
    rmse_last = _rmse(last, truth)
    _print_race(
        f"MASS-simulated next scan, {len(test_ids)} held-out patients",
        {
            "mixed effects (curve, the true model here)": rmse_mixed,
            "mixed effects (next scan)": rmse_conditional,
            "last value": rmse_last,
        },
    )
    real = _chichester_race()

    # per-site fit of a 221-site curve (the dissertation applies the model per site)
    sites = np.linspace(0, 1, 221)
    profile = 1 + 0.4 * np.exp(-((sites - 0.5) ** 2) / 0.02)
    curves = 10 * np.exp(logd)[:, None] * profile[None, :]
    curves += rng.normal(0, 0.5, size=curves.shape)
    start = time.perf_counter()
    per_site = MixedEffectsGrowth().fit(X[train], curves[train])
    sites_fit_s = time.perf_counter() - start
    print(
        f"221-site diameter curves: one vectorised fit of 221 mixed models in "
        f"{sites_fit_s:.2f} s ({per_site.n_iter_} L-BFGS-B iterations)"
    )
    return {
        "beta1": float(model.fixed_effects_[1]),
        "sigmaW": float(np.sqrt(model.scale_)),
        "fit_s": fit_s,
        "rmse_mixed_mm": rmse_mixed,
        "rmse_conditional_mm": rmse_conditional,
        "rmse_last_mm": rmse_last,
        **real,
        "sites_fit_s": sites_fit_s,
    }
