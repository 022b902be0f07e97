"""Demo: the mixed-effects growth baseline (seed 5.5.1) on a simulated cohort."""

import time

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


def run(quick=True):
    """Fit MixedEffectsGrowth to a MASS-simulated cohort; print the headlines.

    Returns
    -------
    results : dict
        ``beta1`` and ``sigmaW`` recovered (MASS: 0.0584, 0.0753), ``fit_s``,
        ``rmse_mixed_mm`` and ``rmse_last_mm`` of next-scan forecasts on held-out
        patients, ``sites_fit_s`` (a 221-site curve fit).
    """
    from ..linear_model import MixedEffectsGrowth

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
    forecast = 10 * np.exp(model.forecast(X[hist], logd[hist], X[new]))
    rmse_mixed = float(np.sqrt(np.mean((forecast - truth) ** 2)))
    rmse_last = float(np.sqrt(np.mean((np.array(last) - truth) ** 2)))
    print(
        f"next-scan forecast on {len(test_ids)} held-out patients: RMSE mixed effects "
        f"{rmse_mixed:.2f} mm vs last value {rmse_last:.2f} mm"
    )

    # per-site fit of a 221-site curve (the seed applies the model per site)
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
        "rmse_last_mm": rmse_last,
        "sites_fit_s": sites_fit_s,
    }
