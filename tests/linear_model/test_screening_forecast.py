"""Next-scan forecasts of the Chichester screening trial (dissertation 5.5.1).

Each patient's last scan is forecast from the earlier ones, patients split by
GroupKFold: NextScanMixedEffects beats the last value by at least 10% RMSE (5% is
the requirement), its 90% intervals cover between 0.85 and 0.95 of the held-out
scans, and its 55 mm exceedance probability has a lower Brier score than a
logistic regression on the last value. The dissertation's population curve
(MixedEffectsGrowth) loses to the last value on the whole trial.
"""

import numpy as np
import pytest
from _paths import shared_data
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold

from sklearn_predmodels.datasets import load_aneurysm_screening
from sklearn_predmodels.linear_model import MixedEffectsGrowth, NextScanMixedEffects

Z90 = 1.6448536269514722  # 90% central normal interval: mu +- Z90 sd


def _cohort(which):
    data = load_aneurysm_screening(shared_data("aaa", "msm_aneur"))
    if which == "subset":
        patient, t, d = data.patient, data.t, data.diameter
    else:  # the whole trial, without the artificial first rows at age 60
        keep = ~data.full.artificial
        patient, t, d = (
            data.full.patient[keep],
            data.full.age[keep],
            data.full.target[keep],
        )
    labels, counts = np.unique(patient, return_counts=True)
    keep = np.isin(patient, labels[counts >= 3])
    return patient[keep].astype(float), t[keep], d[keep]


def _consecutive(patient):
    """Masks of each patient's last scan and of the scan just before it."""
    last = np.r_[patient[1:] != patient[:-1], True]
    return last, np.r_[last[1:], False]


def _cross_validate(patient, t, d, model_class, n_splits=5):
    X = np.column_stack([patient, t])
    is_last, before_last = _consecutive(patient)
    out = {
        k: np.zeros(is_last.sum())
        for k in ("mean", "sd", "p55", "last", "truth", "logit")
    }
    position = np.cumsum(is_last) - 1  # index of each patient's forecast
    labels = np.unique(patient)
    for train, test in GroupKFold(n_splits=n_splits).split(labels, groups=labels):
        tr = np.isin(patient, labels[train])
        te = np.isin(patient, labels[test])
        model = model_class().fit(X[tr], d[tr])
        hist, new = te & ~is_last, te & is_last
        k = position[new]
        out["mean"][k], out["sd"][k] = model.forecast(
            X[hist], d[hist], X[new], return_std=True
        )
        out["p55"][k] = model.forecast_exceedance(X[hist], d[hist], X[new], 55.0)
        out["last"][k] = d[te & before_last]
        out["truth"][k] = d[new]
        # baseline: logistic regression of "next scan > 55 mm" on the last value
        nxt = tr & np.r_[False, patient[1:] == patient[:-1]]
        prev = np.r_[nxt[1:], False]
        logit = LogisticRegression().fit(d[prev][:, None], d[nxt] > 55.0)
        out["logit"][k] = logit.predict_proba(out["last"][k][:, None])[:, 1]
    return out


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize(
    "which, n_patients, rmse_last, rmse_model",
    [("subset", 113, 4.221, 3.723), ("full", 606, 2.502, 2.212)],
)
def test_next_scan_model_beats_last_value_calibrated(
    which, n_patients, rmse_last, rmse_model
):
    patient, t, d = _cohort(which)
    assert len(np.unique(patient)) == n_patients
    out = _cross_validate(patient, t, d, NextScanMixedEffects)
    truth = out["truth"]
    last, model = _rmse(out["last"], truth), _rmse(out["mean"], truth)
    assert last == pytest.approx(rmse_last, abs=1e-3)
    assert model == pytest.approx(rmse_model, abs=0.01)
    assert model <= 0.90 * last  # >= 10% below the last value (5% required)
    coverage = np.mean(np.abs(truth - out["mean"]) <= Z90 * out["sd"])
    assert 0.85 <= coverage <= 0.95
    exceeds = truth > 55.0
    brier = np.mean((out["p55"] - exceeds) ** 2)
    brier_logit = np.mean((out["logit"] - exceeds) ** 2)
    assert brier < brier_logit
    # probabilities agree with the predictive normal
    assert np.all((out["p55"] > 0.5) == (out["mean"] > 55.0))


def test_growth_curve_loses_to_last_value_on_whole_trial():
    """The population curve in time (dissertation 5.5.1) is the wrong model to forecast."""
    patient, t, d = _cohort("full")
    out = _cross_validate(patient, t, d, MixedEffectsGrowth)
    assert _rmse(out["mean"], out["truth"]) > 1.2 * _rmse(out["last"], out["truth"])
