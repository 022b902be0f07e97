"""MixedEffectsGrowth and NextScanMixedEffects against statsmodels MixedLM.

Also the published dietox figures, the predictive distributions and the scales.
"""

import os
import pickle
import warnings

import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.linear_model import MixedEffectsGrowth, NextScanMixedEffects
from sklearn_predmodels.linear_model._mixed_effects import _fixed_design
from sklearn_predmodels.linear_model._mixed_model import (
    profiled_deviance,
    sufficient_statistics,
)

statsmodels = pytest.importorskip("statsmodels")
pd = pytest.importorskip("pandas")
smf = pytest.importorskip("statsmodels.formula.api")


@pytest.fixture(scope="module")
def dietox():
    path = os.path.join(
        os.path.dirname(statsmodels.__file__), "regression/tests/results/dietox.csv"
    )
    if not os.path.exists(path):
        pytest.skip("statsmodels' dietox.csv is missing")
    return pd.read_csv(path)


def _xy(frame):
    return frame[["Pig", "Time"]].to_numpy(float), frame["Weight"].to_numpy(float)


def _statsmodels_fit(frame, formula, re_formula, reml):
    model = smf.mixedlm(formula, frame, groups=frame["Pig"], re_formula=re_formula)
    return model.fit(reml=reml)


@pytest.mark.parametrize(
    "reml, published_llf, published_aic",
    [(False, -2125.9006, 4265.80), (True, -2131.2340, None)],
)
def test_dietox_intercept_slope_quadratic(dietox, reml, published_llf, published_aic):
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(reml=reml).fit(X, y)
    ref = _statsmodels_fit(dietox, "Weight ~ Time + I(Time**2)", "~Time", reml)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    assert abs(ours.log_likelihood_ - published_llf) < 1e-3
    if published_aic is not None:
        assert abs(ours.aic_ - ref.aic) < 2e-3
        assert abs(ours.aic_ - published_aic) < 5e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-5)
    np.testing.assert_allclose(ours.random_effects_cov_, ref.cov_re.values, rtol=1e-3)
    np.testing.assert_allclose(ours.scale_, ref.scale, rtol=1e-4)
    # standard errors of the fixed effects
    np.testing.assert_allclose(
        np.sqrt(np.diag(ours.fixed_effects_cov_)), ref.bse_fe.values, rtol=1e-3
    )
    # BLUPs of every pig, in the order of ours.groups_
    blups = np.array([ref.random_effects[g].values for g in ours.groups_])
    np.testing.assert_allclose(ours.random_effects_, blups, rtol=1e-3, atol=1e-4)


def test_dietox_random_intercept_reml_published(dietox):
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(degree=1, random_effects="intercept", reml=True).fit(X, y)
    assert abs(ours.log_likelihood_ - (-2404.7753)) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, [15.724, 6.943], atol=1e-3)
    assert abs(ours.random_effects_cov_[0, 0] - 40.394) < 2e-3
    assert abs(ours.scale_ - 11.3669) < 1e-3
    ref = _statsmodels_fit(dietox, "Weight ~ Time", None, True)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3


def test_dietox_dissertation_model_and_covariate(dietox):
    """The dissertation's random effects on t and t^2 only, and a covariate column."""
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(random_effects="slope+quadratic").fit(X, y)
    ref = _statsmodels_fit(
        dietox, "Weight ~ Time + I(Time**2)", "0 + Time + I(Time**2)", False
    )
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-4)

    Xc = np.column_stack([X, dietox["Cu"].to_numpy(float)])
    ours = MixedEffectsGrowth().fit(Xc, y)
    ref = _statsmodels_fit(dietox, "Weight ~ Time + I(Time**2) + Cu", "~Time", False)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-4)


def test_profiled_deviance_gradient():
    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(15), 6)
    t = rng.uniform(0, 2, size=90)
    y = 3 + rng.normal(size=15)[groups] + (1 + 0.3 * rng.normal(size=15)[groups]) * t
    y = y + 0.3 * rng.normal(size=90)
    Xf = _fixed_design(t, np.zeros((90, 0)), 2)
    stats = sufficient_statistics(Xf, np.c_[y, 2 * y**2], groups, 15, (0, 1))
    theta = np.array([[1.2, 0.3, 0.8], [0.5, -0.2, 0.4]])
    for reml in (False, True):
        dev, grad, _ = profiled_deviance(theta, stats, reml=reml)
        numeric = np.zeros_like(theta)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1e-6
            up = profiled_deviance(theta + e, stats, reml=reml, gradient=False)[0]
            down = profiled_deviance(theta - e, stats, reml=reml, gradient=False)[0]
            numeric[:, k] = (up - down) / 2e-6
        np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


def test_multi_output_equals_separate_fits(dietox):
    X, y = _xy(dietox)
    rng = np.random.default_rng(1)
    Y = np.column_stack([y, 0.5 * y + rng.normal(size=len(y)), np.log(y)])
    joint = MixedEffectsGrowth().fit(X, Y)
    assert joint.fixed_effects_.shape == (3, 3)
    assert joint.random_effects_.shape == (3, len(joint.groups_), 2)
    assert joint.predict(X).shape == Y.shape
    for j in range(3):
        alone = MixedEffectsGrowth().fit(X, Y[:, j])
        assert abs(alone.log_likelihood_ - joint.log_likelihood_[j]) < 1e-6
        np.testing.assert_allclose(
            alone.fixed_effects_, joint.fixed_effects_[j], rtol=1e-6
        )
        np.testing.assert_allclose(
            alone.predict(X), joint.predict(X)[:, j], rtol=1e-5, atol=1e-6
        )


def test_predictions_seen_and_unseen_groups(dietox):
    X, y = _xy(dietox)
    model = MixedEffectsGrowth().fit(X, y)
    t = np.array([3.0, 3.0])
    pig = model.groups_[0]
    pred = model.predict(np.column_stack([[pig, -1.0], t]))
    a0, a1, a2 = model.fixed_effects_
    b0, b1 = model.random_effects_[0]
    assert pred[0] == pytest.approx(a0 + b0 + (a1 + b1) * 3 + a2 * 9)
    assert pred[1] == pytest.approx(a0 + a1 * 3 + a2 * 9)  # unseen: fixed effects
    fixed = model.predict(np.column_stack([[pig, pig], t]), random_effects=False)
    assert fixed == pytest.approx([pred[1], pred[1]])
    # the BLUPs improve the fit on the training data
    resid_blup = np.sqrt(np.mean((model.predict(X) - y) ** 2))
    resid_fixed = np.sqrt(np.mean((model.predict(X, random_effects=False) - y) ** 2))
    assert resid_blup < 0.5 * resid_fixed


def test_float_labels_and_invariances(dietox):
    X, y = _xy(dietox)
    base = MixedEffectsGrowth().fit(X, y)
    # relabel the pigs with arbitrary floats: identical fit
    labels, inverse = np.unique(X[:, 0], return_inverse=True)
    new = np.random.default_rng(0).uniform(-1e3, 1e3, size=len(labels))
    X2 = X.copy()
    X2[:, 0] = new[inverse]
    other = MixedEffectsGrowth().fit(X2, y)
    assert abs(other.log_likelihood_ - base.log_likelihood_) < 1e-8
    np.testing.assert_allclose(other.predict(X2), base.predict(X), rtol=1e-6)
    # rows shuffled: identical fit
    order = np.random.default_rng(1).permutation(len(y))
    shuffled = MixedEffectsGrowth().fit(X[order], y[order])
    np.testing.assert_allclose(shuffled.predict(X), base.predict(X), rtol=1e-6)
    # inputs untouched, pickle round trip
    X_copy, y_copy = X.copy(), y.copy()
    MixedEffectsGrowth().fit(X, y)
    np.testing.assert_array_equal(X, X_copy)
    np.testing.assert_array_equal(y, y_copy)
    restored = pickle.loads(pickle.dumps(base))
    np.testing.assert_array_equal(restored.predict(X), base.predict(X))


def test_bad_input():
    X = np.column_stack([np.repeat([0.0, 1.0, 2.0], 4), np.tile(np.arange(4.0), 3)])
    y = X[:, 1] ** 2 + np.arange(12) % 3
    with pytest.raises(ValueError, match=r"1 feature\(s\)"):
        MixedEffectsGrowth().fit(X[:, :1], y)
    with pytest.raises(ValueError, match="degree=1"):
        MixedEffectsGrowth(degree=1, random_effects="slope+quadratic").fit(X, y)
    with pytest.raises(ValueError, match="sample"):
        MixedEffectsGrowth().fit(X[:3], y[:3])
    X_flat = X.copy()
    X_flat[:, 1] = np.tile([0.0, 1.0], 6)
    with pytest.raises(ValueError, match="rank deficient"):
        MixedEffectsGrowth().fit(X_flat, y)
    with pytest.raises(ValueError, match="random_effects"):
        MixedEffectsGrowth(random_effects="bogus").fit(X, y)


def test_verbose_logs_progress(dietox, caplog):
    import logging

    X, y = _xy(dietox)
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        MixedEffectsGrowth(verbose=1).fit(X, y)
    assert any("deviance" in r.getMessage() for r in caplog.records)


def test_chichester_quadratic_growth_reference():
    """REFERENCE.md: D = 38.65 + 1.955 t + 0.160 t^2 mm, residual SD about 3.2 mm."""
    from sklearn_predmodels.datasets import load_aneurysm_screening

    data = load_aneurysm_screening(shared_data("aaa", "msm_aneur"))
    model = MixedEffectsGrowth(random_effects="intercept+slope").fit(
        data.data, data.target
    )
    np.testing.assert_allclose(model.fixed_effects_, [38.65, 1.955, 0.160], atol=6e-3)
    assert abs(np.sqrt(model.scale_) - 3.2) < 0.1
    # per-patient linear slopes: median 1.91 mm/yr
    slopes = [
        np.polyfit(data.t[data.patient == p], data.diameter[data.patient == p], 1)[0]
        for p in np.unique(data.patient)
    ]
    assert abs(np.median(slopes) - 1.91) < 0.01


def test_forecast_equals_blup_of_fit(dietox):
    """With the whole history of a seen pig, forecast reproduces fit's BLUP."""
    X, y = _xy(dietox)
    model = MixedEffectsGrowth().fit(X, y)
    pig = model.groups_[3]
    rows = X[:, 0] == pig
    X_new = np.column_stack([[pig, pig, 1e6], [13.0, 14.0, 13.0]])
    np.testing.assert_allclose(
        model.forecast(X[rows], y[rows], X_new)[:2], model.predict(X_new)[:2], rtol=1e-6
    )
    # a group with no history gets the fixed effects
    assert model.forecast(X[rows], y[rows], X_new)[2] == pytest.approx(
        model.predict(X_new)[2]
    )
    # a pig left out of the fit: its first 6 weeks forecast week 12 better than
    # the population curve does
    held = model.groups_[10]
    rows = X[:, 0] == held
    others = MixedEffectsGrowth().fit(X[~rows], y[~rows])
    hist = rows & (X[:, 1] <= 6)
    last = rows & (X[:, 1] == 12)
    err_forecast = abs(others.forecast(X[hist], y[hist], X[last])[0] - y[last][0])
    err_fixed = abs(others.predict(X[last])[0] - y[last][0])
    assert err_forecast < err_fixed
    with pytest.raises(ValueError, match="target"):
        model.forecast(X[rows], np.c_[y[rows], y[rows]], X_new)


def test_forecast_history_length_mismatch_is_a_clear_error():
    X = np.column_stack([np.repeat([0.0, 1.0, 2.0], 4), np.tile(np.arange(4.0), 3)])
    y = X[:, 1] ** 2 + np.arange(12) % 3
    model = MixedEffectsGrowth().fit(X, y)
    with pytest.raises(ValueError, match="one row per row of X_history"):
        model.forecast(X[:5], y[:4], X[:2])


def test_single_group_reduces_to_ordinary_least_squares():
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(6.0), 3)
    y = 40 + 2 * t + 0.1 * t**2 + rng.normal(0, 0.5, t.size)
    model = MixedEffectsGrowth().fit(np.column_stack([np.zeros(t.size), t]), y)
    # one group: its random effects are confounded with the fixed ones -> Sigma_b = 0
    assert np.abs(model.random_effects_cov_).max() < 1e-8
    np.testing.assert_allclose(
        model.fixed_effects_, np.polyfit(t, y, 2)[::-1], rtol=1e-6
    )
    resid = y - np.polyval(np.polyfit(t, y, 2), t)
    np.testing.assert_allclose(model.scale_, np.mean(resid**2), rtol=1e-6)


# --------------------------------------------------------------------------- #
# Predictive uncertainty (curve design)                                        #
# --------------------------------------------------------------------------- #


def test_forecast_std_equals_gaussian_conditioning(dietox):
    """Mean and SD of a new scan: conditioning the marginal normal of the model.

    With the fitted parameters, ``y = X beta + Z b + e`` makes the history and a
    new scan jointly normal; the conditional mean is the BLUP forecast and the
    conditional variance plus ``x' Cov(beta) x`` the forecast variance.
    """
    X, y = _xy(dietox)
    pig = np.unique(X[:, 0])[5]
    rows = X[:, 0] == pig
    model = MixedEffectsGrowth().fit(X[~rows], y[~rows])
    hist = rows & (X[:, 1] <= 6)
    X_new = np.array([[pig, 9.0], [pig, 12.0], [-5.0, 12.0]])
    mean, sd = model.forecast(X[hist], y[hist], X_new, return_std=True)

    beta, G, s2 = model.fixed_effects_, model.random_effects_cov_, model.scale_
    t_h, t_n = X[hist, 1], X_new[:, 1]
    Xh, Xn = (
        _fixed_design(t_h, np.zeros((len(t_h), 0)), 2),
        _fixed_design(t_n, np.zeros((3, 0)), 2),
    )
    Zh, Zn = np.c_[np.ones_like(t_h), t_h], np.c_[np.ones(3), t_n]
    V = Zh @ G @ Zh.T + s2 * np.eye(len(t_h))
    C = Zn[:2] @ G @ Zh.T
    cond_mean = Xn[:2] @ beta + C @ np.linalg.solve(V, y[hist] - Xh @ beta)
    cond_var = (
        np.diag(Zn[:2] @ G @ Zn[:2].T)
        + s2
        - np.einsum("ij,ji->i", C, np.linalg.solve(V, C.T))
    )
    fixed_var = np.einsum("ip,pr,ir->i", Xn, model.fixed_effects_cov_, Xn)
    np.testing.assert_allclose(mean[:2], cond_mean, rtol=1e-9)
    np.testing.assert_allclose(sd[:2] ** 2, cond_var + fixed_var[:2], rtol=1e-7)
    # a pig without history: the prior random effects
    prior_var = Zn[2] @ G @ Zn[2] + s2 + fixed_var[2]
    assert sd[2] ** 2 == pytest.approx(prior_var, rel=1e-9)
    assert mean[2] == pytest.approx(Xn[2] @ beta)
    # forecast_exceedance is the normal tail of the same mean and SD
    from scipy.stats import norm

    for threshold in (60.0, 90.0):
        p = model.forecast_exceedance(X[hist], y[hist], X_new, threshold)
        np.testing.assert_allclose(p, norm.sf(threshold, mean, sd), rtol=1e-10)
    p_mean = model.forecast_exceedance(X[hist], y[hist], X_new[:1], threshold=mean[0])
    assert p_mean[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="threshold"):
        model.forecast_exceedance(X[hist], y[hist], X_new, threshold=np.nan)
    with pytest.raises(TypeError, match="threshold"):
        model.forecast_exceedance(X[hist], y[hist], X_new)  # no default


def test_predict_std_equals_forecast_from_the_training_scans(dietox):
    """predict(return_std=True) conditions on each group's scans seen in fit."""
    X, y = _xy(dietox)
    model = MixedEffectsGrowth().fit(X, y)
    pig = model.groups_[3]
    X_new = np.array([[pig, 13.0], [pig, 14.0], [1e6, 13.0]])
    mean, sd = model.predict(X_new, return_std=True)
    f_mean, f_sd = model.forecast(X, y, X_new, return_std=True)
    np.testing.assert_allclose(mean, f_mean, rtol=1e-6)
    np.testing.assert_allclose(sd, f_sd, rtol=1e-5)
    np.testing.assert_array_equal(mean, model.predict(X_new))
    # the population curve: the prior random effects
    _, prior_sd = model.predict(X_new, random_effects=False, return_std=True)
    assert prior_sd[0] > sd[0] and prior_sd[2] == pytest.approx(sd[2])
    from scipy.stats import norm

    np.testing.assert_allclose(
        model.predict_exceedance(X_new, 90.0), norm.sf(90.0, mean, sd), rtol=1e-10
    )


def test_forecast_std_multi_output_matches_single(dietox):
    X, y = _xy(dietox)
    Y = np.column_stack([y, 2.0 * y + 3.0])
    joint = MixedEffectsGrowth().fit(X, Y)
    hist = X[:, 1] <= 4
    mean, sd = joint.forecast(X[hist], Y[hist], X[~hist][:5], return_std=True)
    assert mean.shape == sd.shape == (5, 2)
    single = MixedEffectsGrowth().fit(X, y)
    m1, s1 = single.forecast(X[hist], y[hist], X[~hist][:5], return_std=True)
    np.testing.assert_allclose(mean[:, 0], m1, rtol=1e-6)
    np.testing.assert_allclose(sd[:, 0], s1, rtol=1e-5)
    # an affine response: SD doubles (the model is equivariant)
    np.testing.assert_allclose(sd[:, 1], 2.0 * sd[:, 0], rtol=1e-4)


# --------------------------------------------------------------------------- #
# NextScanMixedEffects                                                         #
# --------------------------------------------------------------------------- #


def _simulate_next_scan(n_patients=300, seed=0):
    """Next-scan model with a random growth rate on irregular schedules."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_patients):
        n = rng.integers(3, 8)
        t = np.cumsum(np.r_[0.0, rng.uniform(0.3, 2.0, n - 1)])
        rate_i = rng.normal(0.0, 0.5)
        d = [rng.uniform(30, 50)]
        for j in range(1, n):
            dt = t[j] - t[j - 1]
            x = d[-1] - 40.0
            d.append(d[-1] + (2.0 + 0.05 * x + rate_i) * dt + rng.normal(0, 1.0))
        rows.extend((i, t[j], d[j]) for j in range(n))
    a = np.array(rows)
    return a[:, :2], a[:, 2]


def test_next_scan_recovers_simulated_parameters_and_calibrates():
    X, y = _simulate_next_scan()
    train = X[:, 0] < 240
    model = NextScanMixedEffects(degree=1).fit(X[train], y[train])
    a0, a1, g0, g1, c = model.fixed_effects_
    centre = model.last_value_centre_
    # rate at x = d - centre: g0 + g1 x, simulated 2 + 0.05 (d - 40)
    assert g0 + g1 * (40.0 - centre) == pytest.approx(2.0, abs=0.15)
    assert g1 == pytest.approx(0.05, abs=0.02)
    assert abs(a0) < 0.5 and abs(a1) < 0.05 and abs(c) < 0.1
    assert np.sqrt(model.scale_) == pytest.approx(1.0, abs=0.1)
    assert np.sqrt(model.random_effects_cov_[0, 0]) == pytest.approx(0.5, abs=0.15)
    # each held-out patient's last scan from the earlier ones
    test = ~train
    last = np.r_[X[1:, 0] != X[:-1, 0], True]
    hist, new = test & ~last, test & last
    mean, sd = model.forecast(X[hist], y[hist], X[new], return_std=True)
    coverage = np.mean(np.abs(y[new] - mean) <= 1.6449 * sd)
    assert 0.8 <= coverage <= 0.98  # 60 patients: binomial SD 0.04
    prev = np.r_[last[1:], False] & test
    assert np.sqrt(np.mean((mean - y[new]) ** 2)) < np.sqrt(
        np.mean((y[prev] - y[new]) ** 2)
    )


def test_next_scan_forecast_by_hand():
    """forecast = last + the documented design @ fixed_effects_ + z'b (the BLUP)."""
    X, y = _simulate_next_scan(120, seed=1)
    model = NextScanMixedEffects().fit(X, y)
    beta, tau2, s2 = model.fixed_effects_, model.random_effects_cov_, model.scale_
    centre = model.last_value_centre_
    # a new patient: scans at 0, 1, 2.5; forecast at 4
    t_h, d_h = np.array([0.0, 1.0, 2.5]), np.array([41.0, 43.5, 46.0])
    X_h = np.column_stack([np.full(3, 7e3), t_h])

    def row(last, delta, dt):
        x = last - centre
        return np.r_[1.0, x, dt, dt * x, dt * x**2, delta]

    F = np.array([row(41.0, 0.0, 1.0), row(43.5, 41.0 - 43.5, 1.5)])
    r = d_h[1:] - d_h[:-1] - F @ beta
    z = F[:, 2]  # random growth rate: the dt column
    V = tau2[0, 0] * np.outer(z, z) + s2 * np.eye(2)
    b = tau2[0, 0] * z @ np.linalg.solve(V, r)
    b_var = tau2[0, 0] - tau2[0, 0] ** 2 * z @ np.linalg.solve(V, z)
    f = row(46.0, 43.5 - 46.0, 1.5)
    expected = 46.0 + f @ beta + f[2] * b
    var = s2 + f[2] ** 2 * b_var + f @ model.fixed_effects_cov_ @ f
    mean, sd = model.forecast(X_h, d_h, [[7e3, 4.0]], return_std=True)
    assert mean[0] == pytest.approx(expected, rel=1e-10)
    assert sd[0] == pytest.approx(np.sqrt(var), rel=1e-8)
    # scans given in any order, and a query before every scan: first-scan mean
    order = [2, 0, 1]
    again = model.forecast(X_h[order], d_h[order], [[7e3, 4.0], [7e3, -1.0]])
    assert again[0] == pytest.approx(expected, rel=1e-10)
    assert again[1] == pytest.approx(model.first_scan_mean_)
    # predict: one-step forecasts from the training scans before each row
    first = np.r_[True, X[1:, 0] != X[:-1, 0]]
    pred = model.predict(X)
    np.testing.assert_allclose(pred[first], model.first_scan_mean_)
    assert np.sqrt(np.mean((pred - y)[~first] ** 2)) < 1.1 * np.sqrt(model.scale_)


def test_next_scan_equal_intervals_and_two_scans():
    """Confounded columns (equal intervals; no delta with 2 scans) get 0."""
    rng = np.random.default_rng(0)
    g = np.repeat(np.arange(40.0), 4)
    t = np.tile(np.arange(4.0), 40)
    y = 40 + rng.normal(0, 3, 40)[g.astype(int)] + 2 * t + rng.normal(0, 0.5, 160)
    model = NextScanMixedEffects().fit(np.c_[g, t], y)
    assert model.fixed_effects_[0] == 0.0 and model.fixed_effects_[1] == 0.0
    assert model.fixed_effects_[2] + model.fixed_effects_[3] * (
        40 - model.last_value_centre_
    ) == pytest.approx(2.0, abs=0.3)
    g2, t2 = np.repeat(np.arange(80.0), 2), rng.uniform(0, 3, 160)
    y2 = 40 + 2 * t2 + rng.normal(0, 0.5, 160)
    model = NextScanMixedEffects().fit(np.c_[g2, t2], y2)
    assert model.fixed_effects_[5] == 0.0
    with pytest.raises(ValueError, match="random_effects with 'offset'"):
        NextScanMixedEffects(random_effects="offset").fit(np.c_[g, t], y)


def test_next_scan_bad_input_and_pickle():
    X, y = _simulate_next_scan(40)
    with pytest.raises(ValueError, match="one response"):
        NextScanMixedEffects().fit(X, np.c_[y, y])
    single = np.c_[np.arange(12.0), np.arange(12.0)]
    with pytest.raises(ValueError, match="consecutive scans"):
        NextScanMixedEffects().fit(single, np.arange(12.0))
    with pytest.raises(ValueError, match="degree >= 1"):
        NextScanMixedEffects(degree=0, random_effects="rate+rate_x").fit(X, y)
    with pytest.raises(ValueError, match="random_effects"):
        NextScanMixedEffects(random_effects="slope").fit(X, y)
    model = NextScanMixedEffects().fit(X, y)
    assert not model.__sklearn_tags__().target_tags.multi_output
    mean, sd = model.predict(X, return_std=True)
    np.testing.assert_array_equal(mean, model.predict(X))
    assert np.all(sd > 0)
    from scipy.stats import norm

    np.testing.assert_allclose(
        model.predict_exceedance(X, 45.0), norm.sf(45.0, mean, sd), rtol=1e-10
    )
    f_mean, f_sd = model.forecast(X, y, X[:5], return_std=True)
    np.testing.assert_allclose(
        model.forecast_exceedance(X, y, X[:5], 45.0), norm.sf(45.0, f_mean, f_sd)
    )
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(restored.predict(X), model.predict(X))
    X_copy, y_copy = X.copy(), y.copy()
    model.forecast(X, y, X, return_std=True)
    np.testing.assert_array_equal(X, X_copy)
    np.testing.assert_array_equal(y, y_copy)


# --------------------------------------------------------------------------- #
# Groups as metadata                                                           #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "Model", [MixedEffectsGrowth, NextScanMixedEffects], ids=lambda cls: cls.__name__
)
def test_groups_argument_equals_group_column(dietox, Model):
    X, y = _xy(dietox)
    in_X = Model().fit(X, y)
    routed = Model().fit(X[:, 1:], y, groups=X[:, 0])
    assert not routed.groups_in_X_ and in_X.groups_in_X_
    assert routed.n_features_in_ == 1
    np.testing.assert_allclose(routed.fixed_effects_, in_X.fixed_effects_, rtol=1e-8)
    np.testing.assert_allclose(routed.random_effects_, in_X.random_effects_, atol=1e-8)
    np.testing.assert_allclose(
        routed.predict(X[:, 1:], groups=X[:, 0]), in_X.predict(X), rtol=1e-8
    )
    hist = X[:, 1] <= 6
    a = in_X.forecast(X[hist], y[hist], X[~hist], return_std=True)
    b = routed.forecast(
        X[hist, 1:],
        y[hist],
        X[~hist, 1:],
        groups_history=X[hist, 0],
        groups=X[~hist, 0],
        return_std=True,
    )
    np.testing.assert_allclose(a, b, rtol=1e-8)
    with pytest.raises(ValueError, match="groups_history"):
        routed.forecast(X[hist, 1:], y[hist], X[~hist, 1:], groups=X[~hist, 0])
    with pytest.raises(ValueError, match="groups must be 1-D"):
        Model().fit(X[:, 1:], y, groups=X[:5, 0])
    with pytest.raises(ValueError, match="numeric"):
        Model().fit(
            X[:, 1:], y, groups=np.char.add("pig", X[:, 0].astype(int).astype(str))
        )
    with pytest.raises(ValueError, match="fitted with the groups in X"):
        in_X.predict(X, groups=X[:, 0])


def test_groups_routing_pipeline_and_grid_search(dietox):
    """``set_fit_request(groups=True)``: groups reach fit in Pipeline and GridSearchCV."""
    import sklearn
    from sklearn.model_selection import GridSearchCV, GroupKFold, cross_validate
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import FunctionTransformer

    X, y = _xy(dietox)
    t, g = X[:, 1:], X[:, 0]
    with sklearn.config_context(enable_metadata_routing=True):
        est = MixedEffectsGrowth().set_fit_request(groups=True)
        pipe = make_pipeline(FunctionTransformer(), est).fit(t, y, groups=g)
        direct = MixedEffectsGrowth().fit(t, y, groups=g)
        np.testing.assert_allclose(
            pipe[-1].random_effects_, direct.random_effects_, rtol=1e-8
        )
        search = GridSearchCV(
            make_pipeline(FunctionTransformer(), est),
            {"mixedeffectsgrowth__random_effects": ["intercept", "intercept+slope"]},
            cv=GroupKFold(n_splits=3),
        ).fit(t, y, groups=g)
        # every fold fitted with the groups: BLUPs exist for the training pigs
        best = search.best_estimator_[-1]
        assert len(best.groups_) == len(np.unique(g))
        q = {"intercept": 1, "intercept+slope": 2}[best.random_effects]
        assert best.random_effects_cov_.shape == (q, q)
        # the split kept pigs apart: scores equal a manual GroupKFold loop
        scores = cross_validate(
            MixedEffectsGrowth().set_fit_request(groups=True),
            t,
            y,
            params={"groups": g},
            cv=GroupKFold(n_splits=3),
        )["test_score"]
    manual = []
    for train, test in GroupKFold(n_splits=3).split(t, y, groups=g):
        m = MixedEffectsGrowth().fit(t[train], y[train], groups=g[train])
        manual.append(m.score(t[test], y[test]))  # new pigs: population curve
    np.testing.assert_allclose(scores, manual, rtol=1e-10)
    # the group-column convention still works without routing
    assert MixedEffectsGrowth().fit(X, y).groups_in_X_


# --------------------------------------------------------------------------- #
# Extreme scales                                                               #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "Model", [MixedEffectsGrowth, NextScanMixedEffects], ids=lambda cls: cls.__name__
)
@pytest.mark.parametrize("factor", [1e-120, 1e-8, 1e9, 1e120])
def test_response_scale_free(dietox, Model, factor):
    X, y = _xy(dietox)
    base = Model().fit(X, y)
    scaled = Model().fit(X, y * factor)
    np.testing.assert_allclose(scaled.predict(X), factor * base.predict(X), rtol=1e-6)
    np.testing.assert_allclose(scaled.scale_, factor**2 * base.scale_, rtol=1e-6)
    n = len(y) - (len(np.unique(X[:, 0])) if Model is NextScanMixedEffects else 0)
    assert scaled.log_likelihood_ == pytest.approx(
        base.log_likelihood_ - n * np.log(factor), rel=1e-8
    )
    hist = X[:, 1] <= 6
    m0, s0 = base.forecast(X[hist], y[hist], X[~hist], return_std=True)
    m1, s1 = scaled.forecast(X[hist], factor * y[hist], X[~hist], return_std=True)
    np.testing.assert_allclose(m1, factor * m0, rtol=1e-6)
    np.testing.assert_allclose(s1, factor * s0, rtol=1e-5)


@pytest.mark.parametrize(
    "Model", [MixedEffectsGrowth, NextScanMixedEffects], ids=lambda cls: cls.__name__
)
@pytest.mark.parametrize("factor", [1e-200, 1e300])
def test_response_out_of_range_is_named(dietox, Model, factor):
    X, y = _xy(dietox)
    with pytest.raises(ValueError, match="y is out of range"):
        Model().fit(X, y * factor)


def test_time_scale(dietox):
    X, y = _xy(dietox)
    base = MixedEffectsGrowth().fit(X, y)
    for factor in (1e-50, 1e50):
        Xs = X.copy()
        Xs[:, 1] *= factor
        scaled = MixedEffectsGrowth().fit(Xs, y)
        np.testing.assert_allclose(scaled.predict(Xs), base.predict(X), rtol=1e-6)
    Xs = X.copy()
    Xs[:, 1] *= 1e200  # t**2 overflows
    with pytest.raises(ValueError, match="t is out of range"):
        MixedEffectsGrowth().fit(Xs, y)
    # the next-scan model uses intervals only: any time unit
    cond = NextScanMixedEffects().fit(X, y)
    Xs[:, 1] = X[:, 1] * 1e200
    cond_s = NextScanMixedEffects().fit(Xs, y)
    np.testing.assert_allclose(cond_s.predict(Xs), cond.predict(X), rtol=1e-6)


def _pair_frame(X, y):
    frame = pd.DataFrame({"g": X[:, 0], "t": X[:, 1], "y": y}).sort_values(["g", "t"])
    frame["last"] = frame.groupby("g")["y"].shift(1)
    frame["prev"] = frame.groupby("g")["y"].shift(2)
    frame["dt"] = frame["t"] - frame.groupby("g")["t"].shift(1)
    pairs = frame.dropna(subset=["last"]).copy()
    pairs["x"] = pairs["last"] - pairs["last"].mean()
    pairs["delta"] = (pairs["prev"] - pairs["last"]).fillna(0.0)
    pairs["inc"] = pairs["y"] - pairs["last"]
    return pairs


@pytest.mark.parametrize("data", ["irregular", "dietox"])
def test_next_scan_equals_mixedlm_on_the_pair_design(dietox, data):
    """NextScanMixedEffects is MixedLM on the documented consecutive-pair design.

    dietox is weighed weekly: with equal intervals [1, x] is confounded with
    [dt, dt x] and the model drops them (coefficients 0); MixedLM is given the
    design without them.
    """
    X, y = _simulate_next_scan(150, seed=3) if data == "irregular" else _xy(dietox)
    model = NextScanMixedEffects().fit(X, y)
    pairs = _pair_frame(X, y)
    assert model.last_value_centre_ == pytest.approx(pairs["last"].mean())
    terms = "dt + dt:x + dt:I(x**2) + delta"
    formula = f"inc ~ x + {terms}" if data == "irregular" else f"inc ~ 0 + {terms}"
    # dietox's random rate is on the boundary (variance 0): Nelder-Mead gets there
    options = (
        {} if data == "irregular" else {"method": ["nm", "lbfgs"], "maxiter": 5000}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = smf.mixedlm(formula, pairs, groups=pairs["g"], re_formula="0 + dt").fit(
            reml=False, **options
        )
    beta = model.fixed_effects_ if data == "irregular" else model.fixed_effects_[2:]
    if data == "dietox":
        assert model.fixed_effects_[0] == model.fixed_effects_[1] == 0.0
    assert abs(model.log_likelihood_ - ref.llf) < 1e-3
    np.testing.assert_allclose(beta, ref.fe_params.values, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(
        model.random_effects_cov_, ref.cov_re.values, rtol=1e-3, atol=1e-6
    )
    np.testing.assert_allclose(model.scale_, ref.scale, rtol=1e-4)
